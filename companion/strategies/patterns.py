"""Fixed search patterns, the baselines of section 7.2: full coverage and lawnmower.

Both fly a precomputed list of waypoints with the same planner, suspect
tracker and approach-and-confirm detour as the paper's method
(:class:`~companion.strategies.base.Searcher`): when a suspect appears the
vehicle detours to confirm it, then resumes the pattern at the waypoint it was
flying to.

* ``coverage`` (section 7.2, Fig. 14): every cell centre, layer by layer
  starting from the start's layer (the paper's "bottom", z = 0, is our
  down = 0 face since its z maps to our down), boustrophedon within a layer,
  100 m between layers.
* ``lawnmower``: straight lanes along east, spaced at most sqrt(2) * R apart
  in north and down so that the R-spheres swept along neighbouring lanes
  cover the cross-section (36 lanes for the 800 m cube at R = 100 m);
  lanes end ``lane_end_margin`` inside the east faces.
"""

from __future__ import annotations

import math

import numpy as np

from companion.config import MissionConfig
from companion.strategies.base import Searcher

__all__ = ["WaypointSearch", "CoverageSearch", "LawnmowerSearch", "coverage_waypoints",
           "lawnmower_waypoints"]


def _serpentine(rows: list[list[np.ndarray]]) -> list[np.ndarray]:
    """Join rows of points, reversing every other row (boustrophedon)."""
    out: list[np.ndarray] = []
    for i, row in enumerate(rows):
        out.extend(row if i % 2 == 0 else row[::-1])
    return out


def layer_order(n: int, first: int) -> list[int]:
    """Layers from the start's layer outwards: first..n-1 then first-1..0."""
    return list(range(first, n)) + list(range(first - 1, -1, -1))


def coverage_waypoints(cfg: MissionConfig, grid) -> list[np.ndarray]:
    """Every cell centre, layer by layer from the start's layer, serpentine in each layer."""
    m, n, k = grid.shape
    k0 = int(grid.ned_to_index(cfg.area.start)[2])
    pts: list[np.ndarray] = []
    for j, layer in enumerate(layer_order(k, k0)):
        rows = [[grid.centre((a, b, layer)) for b in range(n)] for a in range(m)]
        if j % 2:
            rows = rows[::-1]
        pts.extend(_serpentine(rows))
    return pts


def lawnmower_waypoints(cfg: MissionConfig, grid, lane_end_margin: float = 20.0) -> list[np.ndarray]:
    """Lane ends of straight east-going lanes spaced <= sqrt(2) R in north and down."""
    spacing = math.sqrt(2.0) * cfg.sonar.range
    lo, hi = grid.lo, grid.hi
    size = hi - lo

    def offsets(axis: int) -> list[float]:
        count = max(1, math.ceil(size[axis] / spacing - 1e-9))
        return [lo[axis] + (i + 0.5) * size[axis] / count for i in range(count)]

    east = (lo[1] + min(lane_end_margin, size[1] / 2), hi[1] - min(lane_end_margin, size[1] / 2))
    norths, downs = offsets(0), offsets(2)
    start = np.asarray(cfg.area.start, dtype=float)
    first = int(np.argmin([abs(d - start[2]) for d in downs]))
    pts: list[np.ndarray] = []
    for j, layer in enumerate(layer_order(len(downs), first)):
        order = norths if j % 2 == 0 else norths[::-1]
        rows = [[np.array([nn, e, downs[layer]]) for e in east] for nn in order]
        pts.extend(_serpentine(rows))
    return pts


class WaypointSearch(Searcher):
    """Fly a fixed list of waypoints; done when the list is exhausted."""

    def __init__(self, cfg: MissionConfig, waypoints: list[np.ndarray] | None = None) -> None:
        super().__init__(cfg)
        self.waypoints = waypoints if waypoints is not None else self.pattern()
        self.next_index = 0

    def pattern(self) -> list[np.ndarray]:
        """The strategy's waypoint list."""
        raise NotImplementedError

    def next_goal(self, step: int, position: np.ndarray) -> np.ndarray | None:
        if self.next_index >= len(self.waypoints):
            return None
        wp = self.waypoints[self.next_index]
        self.next_index += 1
        return np.asarray(wp, dtype=float)


class CoverageSearch(WaypointSearch):
    """The full-coverage baseline of section 7.2."""

    name = "coverage"

    def pattern(self) -> list[np.ndarray]:
        return coverage_waypoints(self.cfg, self.grid)


class LawnmowerSearch(WaypointSearch):
    """Straight lanes spaced sqrt(2) R apart."""

    name = "lawnmower"

    def pattern(self) -> list[np.ndarray]:
        return lawnmower_waypoints(self.cfg, self.grid)
