"""The simulated optical camera: close-range confirmation of a suspected target (section 7).

Section 6 step 4 and section 7: the AUV approaches a suspected target and
"confirm[s] the target at close range through ... an optical camera". The paper
gives no range; ours is ``SuspectParams.confirm_distance`` (default 10 m).

Rules (interpretation):

* The camera can look at a query point (a suspect's position) only when the
  vehicle is within ``confirm_distance`` of it; farther, there is no verdict.
* When it can look, the verdict is *confirmed* if some real target lies within
  ``confirm_distance`` of the vehicle, and then its position is that target's
  true position (the camera localises it; the nearest one if several); else it
  is *nothing there* at the query point. The camera makes no errors and
  obstacles do not block its view.
"""

from __future__ import annotations

import math

import numpy as np

from companion.observations import Verdict
from sim_vehicle.world import World, as_point

__all__ = ["Camera"]


class Camera:
    """Close-range camera over ``world`` with range ``confirm_distance`` (m)."""

    def __init__(self, world: World, confirm_distance: float) -> None:
        if not (isinstance(confirm_distance, (int, float)) and confirm_distance > 0
                and math.isfinite(confirm_distance)):
            raise ValueError(f"confirm_distance must be a number > 0 m, got {confirm_distance!r}")
        self.world = world
        self.confirm_distance = float(confirm_distance)

    def verdict(
        self, vehicle_pos: np.ndarray, query_pos: np.ndarray, time: float
    ) -> Verdict | None:
        """The verdict on ``query_pos`` from ``vehicle_pos`` (NED m) at ``time`` (s), or None."""
        v = as_point(vehicle_pos, "vehicle position")
        q = as_point(query_pos, "query position")
        if np.linalg.norm(q - v) > self.confirm_distance:
            return None
        d = np.linalg.norm(self.world.targets - v, axis=1)
        if d.size and d.min() <= self.confirm_distance:
            return Verdict(time=float(time), position=self.world.targets[int(d.argmin())].copy(),
                           confirmed=True)
        return Verdict(time=float(time), position=q, confirmed=False)

    def target_index(self, position: np.ndarray, tolerance: float = 0.01) -> int | None:
        """Index of the world target at NED ``position`` (within ``tolerance`` m), or None.

        For bookkeeping: which target a confirmed verdict's position is (the
        tolerance absorbs float32 transport over MAVLink).
        """
        d = np.linalg.norm(self.world.targets - as_point(position), axis=1)
        if d.size and d.min() <= tolerance:
            return int(d.argmin())
        return None
