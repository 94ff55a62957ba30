"""The sensor component's behaviour: sonar scans and camera verdicts from a given pose.

No sockets: the node feeds in the sensor position (the simulation's ground
truth, or in ``--sensors-only`` mode the position the external autopilot
reports) and sends what comes out. Scans are numbered from 0.
"""

from __future__ import annotations

import numpy as np

from companion.config import AreaParams
from companion.observations import Scan, Verdict
from sim_vehicle.camera import Camera
from sim_vehicle.sonar import SimSonar
from sim_vehicle.truth import Truth
from sim_vehicle.world import World

__all__ = ["SensorSuite"]


class SensorSuite:
    """Sonar (:class:`SimSonar`) and camera (:class:`Camera`) over one world.

    ``scan_id`` is the id the next scan gets; ``truth`` the sonar and camera in use.
    """

    def __init__(self, truth: Truth, area: AreaParams, world: World,
                 rng: np.random.Generator) -> None:
        self.world = world
        self.area = area
        self.rng = rng
        self.scan_id = 0
        self.configure(truth)

    def configure(self, truth: Truth) -> None:
        """Use ``truth``'s sonar and camera from now on (after a PARAM_SET)."""
        self.truth = truth
        self.sonar = SimSonar(truth.sonar, self.area, self.world)
        self.camera = Camera(self.world, truth.camera.range)

    def scan(self, position: np.ndarray, time: float) -> tuple[int, Scan]:
        """The next scan from NED ``position`` at vehicle ``time`` (s), with its id."""
        scan = self.sonar.scan(position, time, self.rng)
        self.scan_id += 1
        return self.scan_id - 1, scan

    def verdict(self, position: np.ndarray, query: np.ndarray, time: float) -> Verdict | None:
        """The camera's verdict on NED ``query`` from ``position``; None when out of range."""
        return self.camera.verdict(position, query, time)
