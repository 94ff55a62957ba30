"""Covering lanes: the fewest straight lanes whose sonar tubes cover the area, and two searches.

A sonar of range R flown along a straight line sees a tube of radius R around
it. Lanes along east therefore cover the area when every point of the area's
north-down cross-section lies within the coverage radius ``r`` (a little less
than R, so that the tube's edge is seen from more than a few scan positions)
of some lane. The 36-lane lawnmower of section 7.2's comparison spaces lanes on a
square grid at sqrt(2) R; a staggered (hexagon-like) layout needs fewer
lanes for the same worst-case distance. :func:`covering_layout` searches the
staggered layouts (rows in depth; lanes per row alternating between two
counts; rows and lanes centred in their share of the section or spread to its
edges) and keeps the one with the fewest lanes whose worst point, on a fine
lattice of the section, is within ``r`` (ties: the smaller worst distance).

* ``hexlanes`` (:class:`HexLaneSearch`): that layout flown as a fixed pattern,
  boustrophedon through rows from the start's depth, each lane end to end
  (``LANE_END_MARGIN`` inside the east faces). The strongest lane baseline.
* ``tour`` (:class:`TourSearch`): the same lanes, cut into segments of about
  one cell, flown as the maps say. Each sample point of the status map
  (section 3.5) belongs to the segment whose lane is nearest and whose east
  extent holds it; a segment is done once ``DONE_FRACTION`` of its points have
  been seen (by any scan: a detour to a suspect, a neighbouring lane) or once
  it has been flown. At each decision the vehicle carries on along its lane
  while the next segment is not done; otherwise it goes to the entry of the
  run of not-done segments with the most probability left per metre
  (``sum w p`` of the run's unseen points: Eq. 16-17's map weighted by the
  mission's prior density ``w``, :mod:`companion.prior`, over the distance to
  its entry plus its length), among the segments the prior makes likelier,
  while any of them is not done; then (and always without a prior) the next
  lane is the pattern's next one with anything left (its nearer run).

  Faces: lanes end ``TOUR_END_MARGIN`` inside the east/west faces, where the
  turns between lanes see most of the face beyond. The outermost east/west
  layer of sample points stands for the volume out to its face, so such a
  point counts as seen only once a scan had its foot on the face in range
  (the status map's own test, a point in view, would let a target at the face
  go unseen), and a lane's end segment is not done while its share of the face
  is not; flying a lane end outwards, or entering a lane at its end, the
  vehicle flies on to the nearest point of the lane from which that share is in
  range (no nearer the face than ``LANE_END_MARGIN``), reached as soon as it is.

  Once every segment is done, the end game: first the cells still at least as
  likely as the prior (seen too briefly for a suspect to form: a small area
  seen whole by the first scan), each visited ``ENDGAME_VISITS`` times at most;
  then the sample points not seen (the gaps the done fraction let through),
  each gone for once, the one with the most unseen points within sonar range
  per metre of getting there first, until it is seen. The mission ends when
  every target is confirmed or nothing is left to see.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from companion import kernels
from companion.config import MissionConfig
from companion.prior import density
from companion.strategies.base import Searcher, StepInput, StepOutput
from companion.strategies.patterns import WaypointSearch, layer_order

__all__ = ["COVER_FRACTION", "covering_layout", "lane_rows", "HexLaneSearch", "TourSearch"]

COVER_FRACTION = 0.95
"""The coverage radius as a fraction of the sonar range R (see the module docstring)."""

LANE_END_MARGIN = 20.0
"""m: the fixed pattern's lanes end this far inside the east/west faces (the sonar sees the
rest from the lane end: sqrt(R^2 - 20^2) = 98 m of a 100 m sonar is beyond the coverage radius)."""

FACE_FOOT_SPACING = 5.0
"""m: the spacing of the feet on the east/west faces whose range decides that a face is seen."""

TOUR_END_MARGIN = 50.0
"""m: the tour's lanes end this far inside the east/west faces; where the turns have not seen
the face beyond, a lane is flown on as far as its share of the face needs (chosen on Table 3
seeds 0-9 among 20-80 m)."""

DONE_FRACTION = 0.7
"""A tour segment is done once this fraction of its sample points has been seen (the end game
sees the rest if need be; chosen on Table 3 seeds 0-9 among 0.5-0.97)."""

ENDGAME_VISITS = 2
"""Once every segment is done, cells still at least as likely as the prior are visited, each
at most this often, before the tour gives up on the targets it has not found."""

_SWEEP_CANDIDATES = 512  # unseen points the end game weighs as its next goal at most
_LATTICE = 81  # points per side of the cross-section lattice the worst distance is measured on


def _spread(count: int, size: float, edge: float | None) -> list[float]:
    """``count`` offsets in [0, size]: centred in equal shares (``edge`` None) or from ``edge``
    to ``size - edge`` evenly."""
    if edge is None or count == 1:
        return [(i + 0.5) * size / count for i in range(count)]
    return [float(v) for v in np.linspace(edge, size - edge, count)]


def _worst(points: np.ndarray, lanes: np.ndarray) -> float:
    """The largest distance (m) from one of ``points`` (n, 2) to its nearest lane (m, 2)."""
    return float(np.sqrt(((points[:, None, :] - lanes[None, :, :]) ** 2).sum(axis=-1).min(axis=1).max()))


@lru_cache(maxsize=32)
def covering_layout(width: float, height: float,
                    radius: float) -> tuple[tuple[tuple[float, float], ...], ...]:
    """Rows (down order) of lanes (north, down offsets in m from the section's corner) covering
    a ``width`` (north) x ``height`` (down) section within ``radius``; see the module docstring.
    """
    if not (width > 0 and height > 0 and radius > 0):
        raise ValueError("the section and the radius must be > 0 m")

    def lattice(n: int) -> np.ndarray:
        return np.stack(np.meshgrid(np.linspace(0, width, n), np.linspace(0, height, n),
                                    indexing="ij"), axis=-1).reshape(-1, 2)

    coarse, fine = lattice(_LATTICE // 4 + 1), lattice(_LATTICE)  # coarse: a lower bound, to prune
    candidates = []
    for rows in range(1, math.ceil(height / radius) + 2):
        for row_edge in (None, radius / 2):
            downs = _spread(rows, height, row_edge)
            for a in range(1, math.ceil(width / radius) + 2):
                for b in (a, a + 1):
                    for edges in ((None, None), (None, 0.2 * radius), (0.2 * radius, None)):
                        layout = tuple(
                            tuple((n, d) for n in _spread(a if i % 2 == 0 else b, width, edges[i % 2]))
                            for i, d in enumerate(downs))
                        candidates.append((sum(len(r) for r in layout), layout))
    candidates.sort(key=lambda c: c[0])
    best: tuple[int, float, tuple] | None = None
    for total, layout in candidates:
        if best is not None and total > best[0]:
            break
        lanes = np.array([p for row in layout for p in row])
        if _worst(coarse, lanes) > radius:
            continue
        worst = _worst(fine, lanes)
        if worst <= radius and (best is None or worst < best[1]):
            best = (total, worst, layout)
    assert best is not None  # one lane per radius in both directions always covers
    return best[2]


def lane_rows(cfg: MissionConfig, grid) -> list[list[np.ndarray]]:
    """The covering layout of ``cfg``'s area as NED lane axes: rows of (north, down) points."""
    lo, size = grid.lo, grid.hi - grid.lo
    layout = covering_layout(float(size[0]), float(size[2]), COVER_FRACTION * cfg.sonar.range)
    return [[np.array([lo[0] + n, 0.0, lo[2] + d]) for n, d in row] for row in layout]


def _lane_ends(grid, margin: float) -> tuple[float, float]:
    lo, hi = float(grid.lo[1]), float(grid.hi[1])
    margin = min(margin, (hi - lo) / 2)
    return lo + margin, hi - margin


def lane_order(cfg: MissionConfig, grid) -> list[np.ndarray]:
    """The covering lanes (NED points: north, 0, down) in the pattern's order: rows from the
    start's depth outwards, each row's lanes boustrophedon."""
    rows = lane_rows(cfg, grid)
    start = np.asarray(cfg.area.start, dtype=float)
    first = int(np.argmin([abs(row[0][2] - start[2]) for row in rows]))
    return [lane for j, r in enumerate(layer_order(len(rows), first))
            for lane in sorted(rows[r], key=lambda p: p[0], reverse=j % 2 == 1)]


def hexlane_waypoints(cfg: MissionConfig, grid) -> list[np.ndarray]:
    """Lane ends of the covering layout in :func:`lane_order`, each lane the other way."""
    east = _lane_ends(grid, LANE_END_MARGIN)
    pts: list[np.ndarray] = []
    for i, lane in enumerate(lane_order(cfg, grid)):
        pts.extend(np.array([lane[0], e, lane[2]]) for e in (east[::-1] if i % 2 else east))
    return pts


class HexLaneSearch(WaypointSearch):
    """The covering layout flown end to end (see the module docstring)."""

    name = "hexlanes"
    rejoin_track = True

    def pattern(self) -> list[np.ndarray]:
        return hexlane_waypoints(self.cfg, self.grid)


class TourSearch(Searcher):
    """The covering lanes in segments, flown as the maps say (see the module docstring)."""

    name = "tour"
    replan_after_detour = True

    def __init__(self, cfg: MissionConfig) -> None:
        super().__init__(cfg)
        self.axes = np.array([[a[0], a[2]] for a in lane_order(cfg, self.grid)])  # north, down
        e0, e1 = _lane_ends(self.grid, TOUR_END_MARGIN)
        self.n_seg = max(1, math.ceil((e1 - e0) / cfg.area.cell))
        #: east coordinate of segment boundaries 0..n_seg (the lane ends outermost)
        self.bounds = np.linspace(e0, e1, self.n_seg + 1)
        lattice = self.sonar.lattice
        cells = np.arange(self.grid.n_cells)
        points = lattice.sample_points(cells)
        lane = np.empty(len(points), dtype=np.int64)
        for i in range(0, len(points), 65536):  # bounded memory on fine grids
            d2 = ((points[i:i + 65536, None, :][..., [0, 2]] - self.axes[None, :, :]) ** 2).sum(-1)
            lane[i:i + 65536] = d2.argmin(axis=1)
        inner = np.searchsorted(self.bounds[1:-1], points[:, 1], side="right")
        #: segment id (lane * n_seg + k) of every status-map sample point, in flat (cell, sample)
        self.segment_of = lane * self.n_seg + inner
        self.cell_of = np.repeat(cells, lattice.per_cell)
        #: each sample point's weight in the probability left: the mission's prior density
        self.weight = density(cfg.prior, points)
        size = np.bincount(self.segment_of, minlength=len(self.axes) * self.n_seg)
        #: unseen points a segment may keep and be done (:data:`DONE_FRACTION`)
        self.allowed = (1.0 - DONE_FRACTION) * np.maximum(size, 1)
        self.flown = np.zeros(size.size, dtype=bool)
        #: sample points a prior makes likelier than the least likely (see :meth:`_left`)
        self.raised = self.weight > self.weight.min()
        #: (lane, segment k, direction): the goal is the far end of segment k in direction
        #: (+1 east, -1 west), or, when ``entering``, the near end of segment k + direction
        self.course: tuple[int, int, int] | None = None
        self.entering = False
        #: flying on past a lane end towards the face (:meth:`_reach`)
        self.reaching = False
        self.endgame_visits = np.zeros(self.grid.n_cells, dtype=np.int64)
        self.points = points
        # the outermost east/west layer of points stands for the volume out to its face, which
        # short lane ends do not always see: such a point counts as seen once a scan had every
        # foot of its patch of the face in range (feet FACE_FOOT_SPACING apart, each in the
        # share of the lane nearest to it)
        east = points[:, 1]
        outer = np.isclose(east, east.min()) | np.isclose(east, east.max())
        self.face = np.flatnonzero(outer)
        spacing = cfg.area.cell / self.sonar.lattice.s
        q = max(1, math.ceil(spacing / FACE_FOOT_SPACING))
        sub = ((np.arange(q) + 0.5) / q - 0.5) * spacing
        offsets = np.stack(np.meshgrid(sub, sub, indexing="ij"), -1).reshape(-1, 2)
        middle = (self.grid.lo[1] + self.grid.hi[1]) / 2
        near_lo = east[self.face] < middle
        self.foot_of = np.repeat(np.arange(len(self.face)), len(offsets))
        self.feet = points[self.face][self.foot_of]
        self.feet[:, [0, 2]] += np.tile(offsets, (len(self.face), 1))
        self.feet[:, 1] = np.where(near_lo[self.foot_of], self.grid.lo[1], self.grid.hi[1])
        foot_lane = np.empty(len(self.feet), dtype=np.int64)
        for i in range(0, len(self.feet), 65536):
            nd = self.feet[i:i + 65536][:, [0, 2]]
            foot_lane[i:i + 65536] = ((nd[:, None, :] - self.axes[None]) ** 2).sum(-1).argmin(axis=1)
        #: each face foot's segment: the end, on its side, of the lane nearest to it
        self.foot_seg = foot_lane * self.n_seg + np.where(near_lo[self.foot_of], 0, self.n_seg - 1)
        self.foot_seen = np.zeros(len(self.feet), dtype=bool)
        self.face_seen = np.zeros(len(self.face), dtype=bool)
        self._feet_per_point = len(offsets)
        self._patch_centre = np.arange(len(self.face)) * len(offsets) + len(offsets) // 2
        self._patch_radius = spacing  # a patch's feet are within this of its middle foot
        #: the face feet (indices into :attr:`feet`) a reach past a lane end is for
        self.reach_feet: np.ndarray | None = None
        #: sample points the end game has gone to see (each once); the one it is going to
        self.sought = np.zeros(len(points), dtype=bool)
        self.seeking: int | None = None

    def step(self, inp: StepInput) -> StepOutput:
        out = super().step(inp)  # validates the input before anything changes
        scan, r = inp.scan, self.sonar.range
        if scan is not None and min(scan.position[1] - self.grid.lo[1],
                                    self.grid.hi[1] - scan.position[1]) <= r:  # a face in range
            p = scan.position
            # the face points whose patch may be in range, then their feet (in patch order)
            d = np.linalg.norm(self.feet[self._patch_centre] - p, axis=1)
            near = np.flatnonzero((d <= r + self._patch_radius) & ~self.face_seen)
            if near.size:
                per = self._feet_per_point
                feet = (near[:, None] * per + np.arange(per)).reshape(-1)
                self.foot_seen[feet[np.linalg.norm(self.feet[feet] - p, axis=1) <= r]] = True
                self.face_seen[near] = self.foot_seen[feet].reshape(-1, per).all(axis=1)
        return out

    def _reach(self, lane: int, k: int, direction: int) -> np.ndarray | None:
        """Past the end of ``lane`` towards the face ``direction`` points at (segment ``k``
        the last that way: a lane end flown outwards, or the way into a lane at its end): the
        nearest point of the lane from which every face foot of the lane's share that no scan
        has had in range is within sonar range (no nearer the face than
        :data:`LANE_END_MARGIN`); None when there is none or ``k`` is not the lane's end."""
        if k != (self.n_seg - 1 if direction > 0 else 0):
            return None
        mine = ~self.foot_seen & (self.foot_seg == lane * self.n_seg + k)
        if not mine.any():
            return None
        feet = self.feet[mine]
        lateral2 = ((feet[:, [0, 2]] - self.axes[lane]) ** 2).sum(axis=1)
        r = self.sonar.range - 2.0 * self.cfg.planner.arrive_distance  # where the vehicle may pass
        depth = np.sqrt(np.maximum(r ** 2 - lateral2, 0.0))
        lo, hi = self.grid.lo[1] + LANE_END_MARGIN, self.grid.hi[1] - LANE_END_MARGIN
        short = self.cfg.goal_radius  # a lane end counts as reached this far short of it
        if direction > 0:
            east = min(float((feet[:, 1] - depth).max()), hi)
            beyond = east > self.bounds[-1] - short
        else:
            east = max(float((feet[:, 1] + depth).min()), lo)
            beyond = east < self.bounds[0] + short
        if not beyond:
            return None
        self.reach_feet = np.flatnonzero(mine)
        n, d = self.axes[lane]
        return np.array([n, east, d])

    def _seen_points(self) -> np.ndarray:
        """(n,) bool: the status map's seen sample points but face points whose foot no scan
        has had in range."""
        seen = self.maps.status.seen.reshape(-1).copy()
        seen[self.face[~self.face_seen]] = False
        return seen

    def _point(self, lane: int, boundary: int) -> np.ndarray:
        n, d = self.axes[lane]
        return np.array([n, self.bounds[boundary], d])

    def _left(self) -> tuple[np.ndarray, np.ndarray | None]:
        """(done, probability left) per segment, shaped (lanes, segments).

        While some segment not done keeps more than its allowance of unseen points the prior
        makes likelier than the least likely (:attr:`raised`), only such segments count as
        not done and the probability left (cumulative along each lane, a leading 0) weighs
        the runs: the likely volume first. Otherwise (always without a prior) the probability
        left is None and the rest is flown in the pattern's order."""
        seen = self._seen_points()
        kern = kernels.compiled()
        count = (np.bincount(self.segment_of, weights=~seen, minlength=self.flown.size)
                 if kern is None else kern.count_false(seen, self.segment_of, self.flown.size))
        feet = np.bincount(self.foot_seg[~self.foot_seen], minlength=self.flown.size)
        done = self.flown | ((count <= self.allowed) & (feet == 0))  # a lane's end: its face too
        if not self.raised.any():
            return done.reshape(len(self.axes), self.n_seg), None
        unseen = ~seen
        likely = np.bincount(self.segment_of, weights=unseen & self.raised,
                             minlength=self.flown.size) > self.allowed
        if not (likely & ~done).any():
            return done.reshape(len(self.axes), self.n_seg), None
        mass = np.bincount(self.segment_of, weights=unseen * self.weight * self.maps.p[self.cell_of],
                           minlength=self.flown.size).reshape(len(self.axes), self.n_seg)
        done = (done | ~likely).reshape(mass.shape)
        return done, np.concatenate([np.zeros((len(mass), 1)), np.cumsum(mass, axis=1)], axis=1)

    def _entries(self, lane: int, done: np.ndarray, mass: np.ndarray | None,
                 position: np.ndarray):
        """(score, lane, first segment, direction) of each way into each run of not-done
        segments of ``lane``: probability left per metre of getting there and flying it with a
        prior (``mass``: cumulative, :meth:`_left`), else minus the metres (the nearer end of
        the run)."""
        row, k = done[lane], 0
        while k < self.n_seg:
            if row[k]:
                k += 1
                continue
            end = k
            while end + 1 < self.n_seg and not row[end + 1]:
                end += 1
            # into the run at either end; with a prior also at any segment inside it, flying to
            # the run's end from there (the likely part of a long run first)
            starts = (k,) if mass is None else range(k, end + 1)
            for j in starts:
                for first, last, direction in ((j, end, 1), (k + end - j, k, -1)):
                    lo, hi = min(first, last), max(first, last)
                    entry = first if direction > 0 else first + 1
                    cost = math.dist(self._point(lane, entry), position) + \
                        float(self.bounds[hi + 1] - self.bounds[lo])
                    score = -cost if mass is None else (mass[lane, hi + 1] - mass[lane, lo]) / cost
                    yield (float(score), lane, first, direction)
            k = end + 1

    def next_goal(self, step: int, position: np.ndarray) -> np.ndarray | None:
        self.reach_feet = None
        if self.course is not None and not self.entering and not self.detoured:
            lane, k, direction = self.course
            if not self.reaching:
                reach = self._reach(lane, k, direction)
                if reach is not None:  # on along the lane until the face beyond is in range
                    self.reaching = True
                    return reach
            self.flown[lane * self.n_seg + k] = True
        self.reaching = False
        detoured, self.detoured = self.detoured, False
        done, mass = self._left()
        lanes: list[int] = []
        open_lanes = [int(i) for i in np.flatnonzero(~done.all(axis=1))]
        if mass is not None:  # every way in is weighed at every segment end, going on along it too
            lanes = open_lanes
        elif self.course is not None:
            lane, k, direction = self.course
            nxt = k + direction
            if not detoured and 0 <= nxt < self.n_seg and not done[lane, nxt]:
                self.course, self.entering = (lane, nxt, direction), False
                return self._point(lane, nxt + (direction > 0))
            # what is left of this lane, else the pattern's next lane with something left
            lanes = [lane] if not done[lane].all() else open_lanes[:1]
        else:
            lanes = open_lanes[:1]
        best = max((e for lane in lanes for e in self._entries(lane, done, mass, position)),
                   default=None)
        if best is None:
            self.course = None
            return self._endgame(position)
        _, lane, first, direction = best
        entry = self._point(lane, first + (direction < 0))
        if mass is not None and float(np.linalg.norm(entry - position)) <= self.cfg.goal_radius:
            # going on along the lane, or next to its way in: no stop at the entry
            self.course, self.entering = (lane, first, direction), False
            return self._point(lane, first + (direction > 0))
        # the entry point first (nothing flown on the way there; at a lane end, as near the face
        # as its unseen feet need), then the segment's far end
        self.course, self.entering = (lane, first - direction, direction), True
        reach = self._reach(lane, first, -direction)
        return entry if reach is None else reach

    def goal_reached(self, position: np.ndarray) -> bool:
        """Reached as usual, or, going to see an unseen sample point, once it has been seen
        (a face point: once a scan had its foot in range too)."""
        if self.reach_feet is not None:  # a reach: once its feet are in range, or at its point
            if self.foot_seen[self.reach_feet].all() or (
                    self.goal is not None
                    and float(np.linalg.norm(position - self.goal)) <= self.cfg.planner.arrive_distance):
                self.reach_feet = None
                return True
            return False
        k = self.seeking
        if k is not None and self.maps.status.seen.reshape(-1)[k]:
            i = int(np.searchsorted(self.face, k))
            if i == len(self.face) or self.face[i] != k or self.face_seen[i]:
                return True
        return super().goal_reached(position)

    def _endgame(self, position: np.ndarray) -> np.ndarray | None:
        """Every segment done: the centre of the likeliest cell still at least as likely as the
        prior (contacts raised it, no suspect formed yet), discounted by distance as the paper
        strategy's watchdog does; then each sample point never seen (the gaps the done fraction
        let through), nearest first, until it is seen; None when there is none (the maps are
        sure)."""
        self.seeking = None
        p = self.maps.p
        likely = (p >= self.cfg.probability.p0) & (self.endgame_visits < ENDGAME_VISITS)
        likely &= ~self.maps.confirmed
        if not likely.any():
            return self._unseen(position)
        cells = np.flatnonzero(likely)
        centres = self.grid.centre(self.grid.unflat(cells))
        d = np.linalg.norm(centres - position, axis=1)
        k = int(np.argmax(p[cells] / (1.0 + d / (2.0 * self.sonar.range))))
        self.endgame_visits[cells[k]] += 1
        return centres[k]

    def _unseen(self, position: np.ndarray) -> np.ndarray | None:
        """The unseen sample point (not yet gone for) with the most unseen points within sonar
        range of it per metre of getting there (at most ``_SWEEP_CANDIDATES`` weighed, against
        at most eight times as many)."""
        left = np.flatnonzero(~self._seen_points() & ~self.sought & ~self.maps.confirmed[self.cell_of])
        if not left.size:
            return None
        cand = left[::-(-left.size // _SWEEP_CANDIDATES)]
        pool = left[::-(-left.size // (8 * _SWEEP_CANDIDATES))]
        r = self.sonar.range
        near = np.count_nonzero(np.linalg.norm(self.points[cand, None, :] - self.points[None, pool, :],
                                               axis=2) <= r, axis=1)
        score = near / (np.linalg.norm(self.points[cand] - position, axis=1) + r)
        k = int(cand[np.argmax(score)])
        self.sought[k], self.seeking = True, k
        return self.points[k]
