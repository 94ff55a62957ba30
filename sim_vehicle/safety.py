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
from companion.kernels import compiled
from sim_vehicle.world import World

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
        return self.check_many(np.asarray(position, dtype=float).reshape(1, 3))

    def check_many(self, positions: np.ndarray) -> list[str]:
        """Fold in the vehicle at each NED position (m) of ``positions`` (n, 3), in order, as
        ``n`` calls of :meth:`check` would (the same counts, clearance and descriptions) in
        one pass over the obstacles; ValueError unless they are finite."""
        ps = np.asarray(positions, dtype=float)
        if ps.ndim != 2 or ps.shape[1] != 3 or not np.isfinite(ps).all():
            raise ValueError(f"positions must be (n, 3) finite numbers, got {positions!r}")
        if not len(ps):
            return []
        w = self.world
        kern = compiled()
        if kern is not None:  # the same in one compiled pass
            c, outside = kern.safety_pass(ps, w.obstacle_centres, w.obstacle_radii, self.lo,
                                          self.hi)
        else:  # as sim_vehicle.world.clearance, for every position at once
            c = (np.linalg.norm(w.obstacle_centres[None, :, :] - ps[:, None, :], axis=2)
                 - w.obstacle_radii).min(axis=1, initial=math.inf)
            outside = (ps < self.lo).any(axis=1) | (ps > self.hi).any(axis=1)
        clearance = c.tolist()
        self.min_clearance = min(self.min_clearance, *clearance)
        # the events, in order, on plain values (a step has a few to a few dozen positions)
        texts = []
        was_in, was_out = self._inside_obstacle, self._outside
        for i, (gap, out) in enumerate(zip(clearance, outside.tolist(), strict=True)):
            now_in = gap < 0.0
            enters, leaves = now_in and not was_in, out and not was_out
            if enters or leaves:
                x, y, z = ps[i].tolist()
                if enters:
                    self.collisions += 1
                    texts.append(f"COLLISION #{self.collisions} with an obstacle at "
                                 f"({x:.0f}, {y:.0f}, {z:.0f})")
                if leaves:
                    self.area_exits += 1
                    texts.append(f"LEFT THE AREA (#{self.area_exits}) at "
                                 f"({x:.0f}, {y:.0f}, {z:.0f})")
            was_in, was_out = now_in, out
        self._inside_obstacle, self._outside = was_in, was_out
        return texts
