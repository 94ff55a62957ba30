"""Ground-truth safety bookkeeping: collisions, area exits and the closest approach to obstacles.

One place, one tolerance, for every way the simulator is driven (the MAVLink
vehicle checks each telemetry tick, the in-process harness each step end).
A collision is *entering* an obstacle sphere (being inside for several checks
counts once); an area exit is *leaving* the box by more than
:data:`AREA_TOLERANCE` (float rounding of a position on a face is not an exit).
"""

from __future__ import annotations

import math

import numpy as np

from companion.config import AreaParams
from sim_vehicle.world import World, clearance

__all__ = ["AREA_TOLERANCE", "SafetyMonitor"]

#: m: a position this far outside a face still counts as inside the area
AREA_TOLERANCE = 1e-6


class SafetyMonitor:
    """Counts collisions and area exits of a vehicle in ``world`` within ``area``.

    Read-only attributes: ``collisions``, ``area_exits`` (counts of entering an
    obstacle / leaving the area) and ``min_clearance`` (m, the least distance
    to an obstacle surface seen so far; inf without obstacles).
    """

    def __init__(self, world: World, area: AreaParams) -> None:
        self.world = world
        self.lo = np.asarray(area.origin, dtype=float) - AREA_TOLERANCE
        self.hi = np.asarray(area.origin, dtype=float) + np.asarray(area.size, dtype=float) \
            + AREA_TOLERANCE
        self.collisions = 0
        self.area_exits = 0
        self.min_clearance = math.inf
        self._inside_obstacle = False
        self._outside = False

    def check(self, position: np.ndarray) -> list[str]:
        """Fold in the vehicle at NED ``position`` (m); a description of each new event."""
        p = np.asarray(position, dtype=float)
        texts = []
        c = clearance(p, self.world)
        self.min_clearance = min(self.min_clearance, c)
        inside = c < 0.0
        if inside and not self._inside_obstacle:
            self.collisions += 1
            texts.append(f"COLLISION #{self.collisions} with an obstacle at "
                         f"({p[0]:.0f}, {p[1]:.0f}, {p[2]:.0f})")
        self._inside_obstacle = inside
        outside = bool(np.any(p < self.lo) or np.any(p > self.hi))
        if outside and not self._outside:
            self.area_exits += 1
            texts.append(f"LEFT THE AREA (#{self.area_exits}) at ({p[0]:.0f}, {p[1]:.0f}, "
                         f"{p[2]:.0f})")
        self._outside = outside
        return texts
