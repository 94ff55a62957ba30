"""Covering lanes: the fewest straight lanes whose sonar tubes cover the area, and two searches.

A sonar of range R flown along a straight line sees a tube of radius R around
it. Lanes along east therefore cover the area when every point of the area's
north-down cross-section lies within the coverage radius ``r`` (a little less
than R, so that the tube's edge is seen from more than a few scan positions)
of some lane. The 36-lane lawnmower of section 7.2's comparison spaces lanes on a
square grid at sqrt(2) R; a staggered (hexagon-like) layout needs fewer
lanes for the same worst-case distance (:mod:`~companion.strategies.layouts`).

* ``hexlanes`` (:class:`HexLaneSearch`): that layout flown as a fixed pattern,
  boustrophedon through rows from the start's depth, each lane end to end
  (``LANE_END_MARGIN`` inside the east faces).
* ``tightlanes`` (:class:`TightLaneSearch`): the tour's lanes (below) flown the same way, in the
  tour's order: a fixed pattern on lanes placed at R, not 0.95 R, the strongest lane baseline
  measured.
* ``tour`` (:class:`TourSearch`): lanes placed freely at ``TOUR_FRACTION`` of the range
  (:func:`~companion.strategies.layouts.tight_layout`: 30 for the 800 m cube where the staggered
  layout at 0.95 R has 33), in the shortest lane-to-lane order found from the start
  (:func:`~companion.strategies.layouts.lane_path`), ending ``TOUR_END_FRACTION`` of the range
  inside the east faces when the number of targets is known and there is no prior (else as the
  patterns' lanes),
  cut into segments of ``SEGMENT_FRACTION`` of the sonar range, flown as the maps say. Each sample
  point of the status map (section 3.5) belongs to the segment whose lane is
  nearest and whose east extent holds it; a segment is done once it has been
  flown, or once ``DONE_FRACTION`` of its points have been seen by any scan (a
  detour to a suspect, a neighbouring lane, the sonar looking ahead) and none
  of its points in the area's outer layer is unseen: beyond the outer layer no
  other lane's scans reach, so a hole left there would stay a hole (with a prior a point
  counts as seen only once ``PRIOR_LOOKS`` scans had it within ``PRIOR_REACH`` of the range, and
  a segment holding likely points is done only once all of them are: the likely region's
  neighbours are flown late, and a sliver its lanes left would wait for them). At each
  decision the vehicle carries on along its lane while the next segment is not
  done (steering at the far end of the run of not-done segments ahead, so that
  it flies the lane straight); otherwise it goes to the entry of the
  run of not-done segments (in a mission that must see everything, reached only near the
  lane's axis too, ``ENTRY_REACH``: the turn from one lane's end to the next then sees the
  faces between them) with the most probability left per metre
  (``sum w p`` of the run's unseen points: Eq. 16-17's map weighted by the
  mission's prior density ``w``, :mod:`companion.prior`, over the distance to
  its entry plus its length). Without a prior the next lane is the pattern's
  next one in that order with anything left (its nearer run); with one, the likely volume
  comes first, and an unseen point that a done segment left (a hole) competes with the runs,
  scored as the end game scores it (below), so that a likely region's holes are not all left
  to the very end. A mission with no known number of targets (it must see everything) does
  not choose per metre: it flies whole lanes, those mostly in the likely volume first
  (``LIKELY_LANE_SHARE``), then the rest, each group in the shortest lane order (the choice per
  metre flies the likely parts of many lanes and leaves the rest of each a trip of its own at
  the end: the prior benchmark's box over the world with no targets, ``--only prior``, seeds
  0-3, took 18,340 steps that way and 13,426 this way). Once
  every segment is done, the cells still at least as likely as the prior (seen
  too briefly for a suspect to form: a small area seen whole by the first scan)
  are visited (``ENDGAME_VISITS`` times at most), then the sample points no
  scan has seen (holes the done rule left, or that obstacles kept out of
  range; with a known number of targets, also the outer points whose foot on
  the face no scan has had in range), each gone for once, the most unseen
  prior weight nearby per metre first; the mission ends when every target is
  confirmed or nothing likely or unseen is left.
"""

from __future__ import annotations

import math

import numpy as np

from companion import kernels
from companion.config import MissionConfig
from companion.geometry import View
from companion.observations import Scan
from companion.prior import density
from companion.strategies.base import Searcher, StepInput, StepOutput
from companion.strategies.layouts import covering_layout, lane_path, tight_layout
from companion.strategies.patterns import WaypointSearch, layer_order

__all__ = ["COVER_FRACTION", "TOUR_FRACTION", "TOUR_END_FRACTION", "PRIOR_LOOKS", "PRIOR_REACH",
           "LIKELY_LANE_SHARE", "ENTRY_REACH",
           "lane_rows", "tour_lanes", "HexLaneSearch",
           "TightLaneSearch", "TourSearch"]

COVER_FRACTION = 0.95
"""The coverage radius as a fraction of the sonar range R (see the module docstring)."""

TOUR_FRACTION = 1.0
"""The tour's coverage radius as a fraction of R: every point of the section within the sonar's
reach of a lane, exactly. A fixed pattern needs the margin of :data:`COVER_FRACTION` (a tube's
edge is seen from few scan positions and a miss there stays a miss); the tour's end game goes
back for what its maps have not seen, so its lanes may lie as far apart as the sonar reaches."""

LANE_END_MARGIN = 20.0
"""m: the fixed patterns' lanes end this far inside the east faces (the sonar sees the rest)."""

TOUR_END_FRACTION = 0.4
"""The tour's lanes end this fraction of the sonar range R inside the east faces (40 m for
R = 100 m; the vehicle turns once within the goal radius of a lane's end, 25 m earlier). From
there the sonar reaches the face within about 0.76 R of the lane; the rest of the face lies
between neighbouring lanes, which the crossing from one lane's end to the next flies past, and
what that misses is the end game's. Measured (Table 3, mean steps to all 15; the benchmark's
Table 3 trials with this constant changed, no shipped command sweeps it), seeds 0-39: 0.2 R
(the fixed patterns' margin) 13,199, max 14,347; 0.35 R 12,812, max 13,952; 0.4 R 12,784,
max 13,933; 0.45 R 12,622, max 15,784; 0.5 R 12,680, max 16,093 (the end game's trips back
grow the tail). Seeds 40-99, not used to choose it: 0.2 R 13,122, 0.4 R 12,731. Not with a
prior: the runs are then taken in the order of their probability, not lane after lane, and no
crossing flies past what the short ends leave (the benchmark's prior trials, seeds 0-19, with
this choice changed and nothing else, no shipped command sweeps it; at commit 4bb5620: mean
step at which a target is found 3,519 at 0.4 R, 3,115 at :data:`LANE_END_MARGIN`, the latter
the page's ``--only prior`` at commit 889fb6f). Only with
a known number of targets (``[mission] expected_targets``), which ends the mission once they
are found: a mission that must see everything before it ends flies the last of each face in
any case, and flies it cheapest in passing, at :data:`LANE_END_MARGIN` (the stress world with
no targets at all, ``--only stress``: 13,218 steps at 20 m, 16,700 at 0.4 R at commit f986bef,
the end game going back for every sliver of the faces the lanes left)."""

DONE_FRACTION = 0.9
"""A tour segment is done once this fraction of its sample points has been seen (and none of
its outer-layer points is unseen); with a prior, a segment holding likely points (prior weight
above the area's least) only once all of them have been."""

PRIOR_LOOKS = 3
"""With a prior, a sample point counts as seen once this many scans had it within
:data:`PRIOR_REACH` (three hits make a real target a suspect, :mod:`companion.decision.suspects`)."""

PRIOR_REACH = 0.85
"""With a prior, the reach (fraction of the sonar range R) within which a scan counts towards
:data:`PRIOR_LOOKS`: a target lies anywhere between the lattice's sample points, up to
``h sqrt(3) / 2`` (22 m at 100 m cells) from the nearest, so a point seen at the edge of range
says little of the volume around it. Without a prior the neighbouring lanes are flown next and
fly past what a lane's edge left; with one the likely region is flown first and its neighbours
late, and a target in a sliver its lanes left was found only at the end (up to step 33,396).
Measured on the benchmark's prior trials (``--only prior``'s trials, seeds 0-39; mean step at
which a target is found; no shipped command sweeps these): seen once at R, likely segments done
at 90 % (the rule before) 3,045; five looks at R 2,988, and likely segments done only whole
2,947; three looks within 0.85 R 2,879, and done whole 2,844 (these constants); 0.8 R 2,928.
Seeds 40-79, not used to choose them: 3,181 before, 3,089 with them. The end game's holes are
the status map's unseen points (2,846 and 3,094, the page's ``--only prior``: going back for
every point short of three looks made a mission that must see everything fly to its step
limit)."""

LIKELY_LANE_SHARE = 0.5
"""With a prior and no known number of targets (the mission must see everything), the lanes whose
share of likely points is at least this fraction of the largest lane's share are flown first,
whole, lane after lane (:meth:`TourSearch._likely_first`); then the others. Choosing runs per
metre instead, as with a known number of targets, flies the likely parts of many lanes and
leaves the rest of each a trip of its own. Measured on the stress world with no targets, told
the prior benchmark's box (``--only prior``'s rows for it, seeds 0-3), steps to the end: per
metre until no likely point was left, then lane after lane (the rule before) 18,340; likely
lanes first 13,426 (not told: 13,215; both before :data:`ENTRY_REACH`). The price is the likely
targets' discovery: on the prior trials (seeds 0-7) with no known number of targets (``--only
prior``'s last line; the rule before: the same trials at commit d42cfac), mean step at which a
target is found 3,190 before, 3,944 with this rule (3,962 with :data:`ENTRY_REACH` too), and
the step the last is found 13,246 before, 11,166 with it (11,189). Every lane holding some
likely point first (a share above 0; seeds 0-1 of the world with no targets, 0-7 of the
trials): 13,498 steps to the end, targets found at 4,371 on average."""

ENTRY_REACH = 0.125
"""In a mission that must see everything (no known number of targets), a way into a lane is
reached only once the vehicle is also within this fraction of the sonar range R of the lane's
axis, as well as within the goal radius of the entry (12.5 m at R = 100 m, where the goal
radius of 100 m cells is 25 m; where the goal radius is the smaller, it alone counts): the
vehicle comes onto the lane before it turns along it, instead of cutting the corner from the
last lane's end, and its turn at a lane's end sees the faces there as it passes (before, it
turned at the goal radius and then flew on into the lane's last 20 m segment and back to see
them). Measured on the stress world with no targets (the benchmark's stress trials with this
constant changed; no shipped command sweeps it), mean steps to the end, seeds 0-3: 1.0 (the
goal radius: the rule before) 13,215; 0.11 13,230; 0.12 13,169; 0.125 13,164 (seeds 4-7:
13,168; tightlanes 13,183 and 13,184); 0.135 13,144; 0.145 13,138; 0.15 13,527; 0.2 13,615: the
turns' geometry is sensitive to it, and 0.125 lies inside the range that works. On the lane's
axis at any distance along it instead, at half the goal radius: 13,171 (seeds 0-7), but at 10 m
cells (a 5 m goal radius) that made the same world 16,842 steps against 14,220 (here the rule
is the goal radius's there). With targets and no known number of them (Table 3 worlds, seeds
0-15, steps until the last is found): 13,376 before, 13,362 with it; the dense obstacle field,
seeds 0-3: 13,488 and 13,506; ``missions/small`` over the world with no targets, seeds 0-3: 891
and 891 (tightlanes 891). Only there: with a known number of targets the lanes end short of the
faces and the end game sees what the crossings leave (Table 3, seeds 0-99, with the axis rule
at 12 m, any distance along: 12,873 against 12,691)."""

SEGMENT_FRACTION = 0.2
"""A tour segment's length as a fraction of the sonar range R (20 m for R = 100 m). Short
segments let the tour turn as soon as the rest of a lane is seen. Measured when the tour flew
the 33 staggered lanes: mean steps to all 15 on Table 3, seeds 10-49, with the outer-layer rule
on lattice points alone (the benchmark's Table 3 trials with this constant changed; no shipped
command sweeps it): 0.18 R 13,447, 0.2 R 13,469, 0.22 R 13,642, 0.3 R 13,684; one-cell segments
without the rule (the tour before it) 13,771. With the faces' feet (:class:`TourSearch`) 0.2 R
gives 13,809: the lattice alone lost a target 0.9 m from a face in 1 of 100 trials."""

_SWEEP_CANDIDATES = 512  # unseen points weighed as the end game's next goal, at most

ENDGAME_VISITS = 2
"""Once every segment is done, cells still at least as likely as the prior are visited, each
at most this often, before the tour gives up on the targets it has not found."""

def lane_rows(cfg: MissionConfig, grid) -> list[list[np.ndarray]]:
    """The covering layout of ``cfg``'s area as NED lane axes: rows of (north, down) points."""
    lo, size = grid.lo, grid.hi - grid.lo
    layout = covering_layout(float(size[0]), float(size[2]), COVER_FRACTION * cfg.sonar.range)
    return [[np.array([lo[0] + n, 0.0, lo[2] + d]) for n, d in row] for row in layout]


def _lane_ends(grid, margin: float = LANE_END_MARGIN) -> tuple[float, float]:
    lo, hi = float(grid.lo[1]), float(grid.hi[1])
    margin = min(margin, (hi - lo) / 2)
    return lo + margin, hi - margin


def tour_lanes(cfg: MissionConfig, grid) -> np.ndarray:
    """The tour's lanes (n, 2: north, down) in flying order: :func:`tight_layout` at
    :data:`TOUR_FRACTION` of R, ordered by :func:`lane_path` from the start."""
    lo, size = grid.lo, grid.hi - grid.lo
    layout = tight_layout(float(size[0]), float(size[2]), TOUR_FRACTION * cfg.sonar.range)
    lanes = np.array(layout) + lo[[0, 2]]
    return lanes[lane_path(lanes, np.asarray(cfg.area.start, dtype=float)[[0, 2]])]


def lane_order(cfg: MissionConfig, grid) -> list[np.ndarray]:
    """The covering lanes (NED points: north, 0, down) in the pattern's order: rows from the
    start's depth outwards, each row's lanes boustrophedon."""
    rows = lane_rows(cfg, grid)
    start = np.asarray(cfg.area.start, dtype=float)
    first = int(np.argmin([abs(row[0][2] - start[2]) for row in rows]))
    return [lane for j, r in enumerate(layer_order(len(rows), first))
            for lane in sorted(rows[r], key=lambda p: p[0], reverse=j % 2 == 1)]


def _end_to_end(lanes: list[np.ndarray], grid) -> list[np.ndarray]:
    """Lane ends of ``lanes`` (NED points: north, 0, down) in order, each lane the other way."""
    east = _lane_ends(grid)
    pts: list[np.ndarray] = []
    for i, lane in enumerate(lanes):
        pts.extend(np.array([lane[0], e, lane[2]]) for e in (east[::-1] if i % 2 else east))
    return pts


def hexlane_waypoints(cfg: MissionConfig, grid) -> list[np.ndarray]:
    """Lane ends of the covering layout in :func:`lane_order`, each lane the other way."""
    return _end_to_end(lane_order(cfg, grid), grid)


class HexLaneSearch(WaypointSearch):
    """The covering layout flown end to end (see the module docstring)."""

    name = "hexlanes"
    rejoin_track = True

    def pattern(self) -> list[np.ndarray]:
        return hexlane_waypoints(self.cfg, self.grid)


class TightLaneSearch(WaypointSearch):
    """The tour's lanes (:func:`tour_lanes`) flown end to end as a fixed pattern."""

    name = "tightlanes"
    rejoin_track = True

    def pattern(self) -> list[np.ndarray]:
        return _end_to_end([np.array([n, 0.0, d]) for n, d in tour_lanes(self.cfg, self.grid)],
                           self.grid)


class TourSearch(Searcher):
    """The covering lanes in segments, flown as the maps say (see the module docstring)."""

    name = "tour"
    replan_after_detour = True

    def __init__(self, cfg: MissionConfig) -> None:
        super().__init__(cfg)
        self.axes = tour_lanes(cfg, self.grid)  # north, down
        # a known number of targets ends the mission once they are found: the last of a face
        # is left to the crossings and the end game; else the search must see it all anyway
        short = cfg.mission.expected_targets and not cfg.prior
        #: no known number of targets: the search must see everything (:data:`ENTRY_REACH`)
        self.see_all = not cfg.mission.expected_targets
        margin = TOUR_END_FRACTION * cfg.sonar.range if short else LANE_END_MARGIN
        e0, e1 = _lane_ends(self.grid, margin)
        self.n_seg = max(1, math.ceil((e1 - e0) / (SEGMENT_FRACTION * cfg.sonar.range)))
        #: east coordinate of segment boundaries 0..n_seg (the lane ends outermost)
        self.bounds = np.linspace(e0, e1, self.n_seg + 1)
        lattice = self.sonar.lattice
        cells = np.arange(self.grid.n_cells)
        points = lattice.sample_points(cells)
        #: the status map's sample points, flat (cell, sample), and those the end game went to
        self.points, self.sought = points, np.zeros(len(points), dtype=bool)
        #: the unseen point the end game goes for: its goal is reached once a scan has seen it
        self.seeking: int | None = None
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
        #: unseen points a segment may keep and be done (:data:`DONE_FRACTION`; with a prior
        #: none, in a segment holding likely points)
        self.allowed = (1.0 - DONE_FRACTION) * np.maximum(size, 1)
        # the likely points: prior weight above the area's least
        likely = self.weight > self.weight.min()
        self.allowed[np.bincount(self.segment_of, weights=likely, minlength=size.size) > 0] = 0.0
        #: with a prior, scans that had each point within :data:`PRIOR_REACH` (counted up to
        #: :data:`PRIOR_LOOKS`), and the points that count as seen
        self.looks = np.zeros(len(points) if cfg.prior else 0, dtype=np.uint8)
        self.looked = np.zeros(len(points) if cfg.prior else 0, dtype=bool)
        self.flown = np.zeros(size.size, dtype=bool)
        #: the points of the area's outer layer (nearer a face than the lattice spacing), and
        #: their feet: each moved onto the faces it is near. An outer point counts as seen
        #: only once a scan also had its foot in range (the status map's lattice test says
        #: nothing of the last metres before a face).
        lo, hi = self.grid.lo, self.grid.hi
        self.outer = np.flatnonzero(np.minimum(points - lo, hi - points).min(axis=1) < lattice.h)
        out = points[self.outer]
        self.feet = np.where(out - lo < lattice.h, lo, np.where(hi - out < lattice.h, hi, out))
        self.foot_seen = np.zeros(len(self.outer), dtype=bool)
        # the feet in cubic buckets of the sonar range's side, sorted by bucket (flat, the last
        # axis fastest): a scan checks the feet of the buckets around it, not every foot
        self._side = float(cfg.sonar.range)
        self._buckets = np.floor((hi - lo) / self._side).astype(np.int64) + 1
        ids = np.ravel_multi_index(self._bucket_of(self.feet).T, self._buckets)
        self._by_bucket = np.argsort(ids, kind="stable")
        self._bucket_start = np.searchsorted(ids[self._by_bucket],
                                             np.arange(int(np.prod(self._buckets)) + 1))
        #: with a prior and a known number of targets, runs are chosen by probability per
        #: metre (``weighing``); else lane after lane in ``order``: with a prior (a mission
        #: that must see everything) the likely lanes first (:meth:`_likely_first`)
        self.prior = bool(cfg.prior)
        self.weighing = self.prior and not self.see_all
        self.order = (self._likely_first(likely) if self.prior and not self.weighing
                      else np.arange(len(self.axes)))
        #: (lane, segment k, direction): the goal is the far end of segment k in direction
        #: (+1 east, -1 west), or, when ``entering``, the near end of segment k + direction
        self.course: tuple[int, int, int] | None = None
        self.entering = False
        #: along a lane, the far end of the run of not-done segments ahead (where to steer)
        self.run_end: np.ndarray | None = None
        self.endgame_visits = np.zeros(self.grid.n_cells, dtype=np.int64)

    def _likely_first(self, likely: np.ndarray) -> np.ndarray:
        """The lanes whose share of ``likely`` points (bool, flat (cell, sample)) is at least
        :data:`LIKELY_LANE_SHARE` of the largest share, in the shortest order from the start
        (:func:`lane_path`), then the others in the shortest order from the last of them."""
        lane = self.segment_of // self.n_seg
        n = len(self.axes)
        share = np.bincount(lane, weights=likely, minlength=n) / np.bincount(lane, minlength=n)
        if not share.max() > 0:
            return np.arange(n)
        first = np.flatnonzero(share >= LIKELY_LANE_SHARE * share.max())
        first = first[lane_path(self.axes[first], np.asarray(self.cfg.area.start)[[0, 2]])]
        rest = np.setdiff1d(np.arange(n), first)
        if not len(rest):
            return first
        return np.concatenate([first, rest[lane_path(self.axes[rest], self.axes[first[-1]])]])

    def _point(self, lane: int, boundary: int) -> np.ndarray:
        n, d = self.axes[lane]
        return np.array([n, self.bounds[boundary], d])

    def _seen(self) -> np.ndarray:
        """(n,) bool, flat (cell, sample): the sample points that count as seen: the status
        map's, or with a prior those :data:`PRIOR_LOOKS` scans had within :data:`PRIOR_REACH`."""
        return self.looked if self.prior else self.maps.status.seen.reshape(-1)

    def observed(self, scan: Scan, view: View) -> None:
        """With a prior, count the scan's look at each point of ``view`` within reach."""
        if not self.prior or not len(view.cells):
            return
        flat = view.cells * self.sonar.lattice.per_cell + view.samples
        off = view.points - np.asarray(scan.position, dtype=float)
        near = flat[(np.einsum("ij,ij->i", off, off) <= (PRIOR_REACH * self.sonar.range) ** 2)
                    & ~self.looked[flat]]
        self.looks[near] += 1
        self.looked[near[self.looks[near] >= PRIOR_LOOKS]] = True

    def _left(self) -> tuple[np.ndarray, np.ndarray | None]:
        """(done, probability left) per segment, shaped (lanes, segments); the probability left
        (cumulative along each lane, a leading 0) only while runs are chosen per metre
        (``weighing``: with a prior)."""
        seen = self._seen()
        kern = kernels.compiled()
        count = (np.bincount(self.segment_of, weights=~seen, minlength=self.flown.size)
                 if kern is None else kern.count_false(seen, self.segment_of, self.flown.size))
        holes = np.bincount(self.segment_of[self.outer], weights=~(seen[self.outer] & self.foot_seen),
                            minlength=self.flown.size)
        done = (self.flown | ((count <= self.allowed) & (holes == 0))).reshape(len(self.axes),
                                                                              self.n_seg)
        if not self.weighing:
            return done, None
        mass = (np.bincount(self.segment_of, weights=~seen * self.weight * self.maps.p[self.cell_of],
                            minlength=self.flown.size) if kern is None else
                kern.unseen_mass(seen, self.segment_of, self.weight, self.maps.p, self.cell_of,
                                 self.flown.size)).reshape(done.shape)
        return done, np.concatenate([np.zeros((len(mass), 1)), np.cumsum(mass, axis=1)], axis=1)

    def _best_entry(self, lanes: list[int], done: np.ndarray, mass: np.ndarray | None,
                    position: np.ndarray) -> tuple[float, int, int, int] | None:
        """The best (score, lane, first segment, direction) of the ways into the runs of
        not-done segments of ``lanes``: into a run at either end, flying to its other end; while
        runs are chosen per metre (``mass`` given) also at any segment inside it, flying to the
        run's end from there (the likely part of a long run first). Scored by the probability
        left per metre of getting there and flying it (``mass``: cumulative, :meth:`_left`),
        else by minus the metres (the nearer end of the run); ties go to the highest (lane, first, direction).
        None when ``lanes`` have no run."""
        rows = np.asarray(lanes, dtype=np.int64)
        d = done[rows]
        idx = np.arange(self.n_seg)
        # each segment's run: from after the last done segment before it to before the next
        start = np.maximum.accumulate(np.where(d, idx, -1), axis=1) + 1
        stop = np.minimum.accumulate(np.where(d, idx, self.n_seg)[:, ::-1], axis=1)[:, ::-1] - 1
        r, f = np.nonzero(~d)
        if not r.size:
            return None
        k, e = start[r, f], stop[r, f]
        every = mass is not None  # per metre every way in, else each run's two ends
        east, west = every | (f == k), every | (f == e)
        # east: enter at f's west boundary, fly f..e; west: enter at f's east boundary, fly k..f
        entry = np.concatenate([f[east], f[west] + 1])
        lo = np.concatenate([f[east], k[west]])
        hi = np.concatenate([e[east], f[west]])
        lane = rows[np.concatenate([r[east], r[west]])]
        first = np.concatenate([f[east], f[west]])
        direction = np.concatenate([np.ones(east.sum(), dtype=np.int64),
                                    -np.ones(west.sum(), dtype=np.int64)])
        at = np.stack([self.axes[lane, 0], self.bounds[entry], self.axes[lane, 1]], axis=1)
        cost = np.sqrt(((at - position) ** 2).sum(axis=1)) + (self.bounds[hi + 1] - self.bounds[lo])
        score = -cost if mass is None else (mass[lane, hi + 1] - mass[lane, lo]) / cost
        best = np.flatnonzero(score == score.max())
        b = best[np.lexsort((direction[best], first[best], lane[best]))[-1]]
        return float(score[b]), int(lane[b]), int(first[b]), int(direction[b])

    def _bucket_of(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) int: the feet's bucket (clipped into the area's) of each NED point (n, 3)."""
        b = np.floor((points - self.grid.lo) / self._side).astype(np.int64)
        return np.clip(b, 0, self._buckets - 1)

    def step(self, inp: StepInput) -> StepOutput:
        out = super().step(inp)
        if inp.scan is not None:
            self._see_feet(inp.position, inp.scan.range)
        return out

    def _see_feet(self, position: np.ndarray, reach: float) -> None:
        """Mark the feet within ``reach`` of ``position`` seen, looking only at the buckets a
        foot in reach can lie in (a foot ``reach`` away is at most ``ceil(reach / side)``
        buckets away on each axis); none when every face is out of reach (feet lie on faces)."""
        lo, hi = self.grid.lo, self.grid.hi
        kern = kernels.compiled()
        if kern is not None:
            kern.feet_in_reach(self.feet, self.foot_seen, self._by_bucket, self._bucket_start,
                               self._buckets, lo, hi, self._side,
                               np.asarray(position, dtype=float), float(reach))
            return
        if min(float((position - lo).min()), float((hi - position).min())) > reach:
            return
        k, b = math.ceil(reach / self._side), self._bucket_of(position[None, :])[0]
        first, last = np.maximum(b - k, 0), np.minimum(b + k, self._buckets - 1)
        start, n = self._bucket_start, self._buckets
        # per (north, east) bucket, its down buckets first..last are one run of the sorted feet
        runs = [self._by_bucket[start[(i * n[1] + j) * n[2] + first[2]]:
                                start[(i * n[1] + j) * n[2] + last[2] + 1]]
                for i in range(first[0], last[0] + 1) for j in range(first[1], last[1] + 1)]
        near = np.concatenate(runs)
        near = near[~self.foot_seen[near]]
        d = self.feet[near] - position
        self.foot_seen[near[np.einsum("ij,ij->i", d, d) <= reach ** 2]] = True

    def _unseen_points(self) -> np.ndarray:
        """(n,) bool: the status map's unseen sample points, and outer points whose foot no scan
        has had in range."""
        unseen = ~self.maps.status.seen.reshape(-1)
        unseen[self.outer[~self.foot_seen]] = True
        return unseen

    def steer_point(self) -> np.ndarray:
        """Along a lane, the far end of the run ahead: the vehicle flies the lane straight, as
        a pattern does, not bending towards each segment end it decides at."""
        return self.run_end if self.run_end is not None else super().steer_point()

    def goal_reached(self, position: np.ndarray) -> bool:
        if self.run_end is not None and self.goal is not None and self.course is not None:
            # steering at the run's far end, the vehicle need not come within the goal radius
            # of a segment end: passing it along the lane, that near the axis, reaches it
            off = position - self.goal
            if self.course[2] * off[1] >= 0 and math.hypot(off[0], off[2]) <= self.cfg.goal_radius:
                return True
        if self.seeking is not None and self.maps.status.seen.reshape(-1)[self.seeking]:
            foot = np.searchsorted(self.outer, self.seeking)  # its foot too, if it has one
            if foot == len(self.outer) or self.outer[foot] != self.seeking or self.foot_seen[foot]:
                return True
        reached = super().goal_reached(position)
        if reached and self.see_all and self.entering and self.course is not None \
                and not self.planner.unreachable:
            # a way in: near the lane's axis too (a goal the planner moved out of an obstacle:
            # as any goal)
            n, d = self.axes[self.course[0]]
            return math.hypot(position[0] - n, position[2] - d) <= ENTRY_REACH * self.cfg.sonar.range
        return reached

    def _along(self, lane: int, k: int, direction: int, done: np.ndarray) -> np.ndarray:
        """Fly segment ``k`` of ``lane`` in ``direction``: its far end is the goal; the planner
        steers at the far end of the run of not-done segments it begins."""
        self.course, self.entering = (lane, k, direction), False
        last = k
        while 0 <= last + direction < self.n_seg and not done[lane, last + direction]:
            last += direction
        self.run_end = self._point(lane, last + (direction > 0))
        return self._point(lane, k + (direction > 0))

    def next_goal(self, step: int, position: np.ndarray) -> np.ndarray | None:
        self.seeking, self.run_end = None, None
        if self.course is not None and not self.entering and not self.detoured:
            lane, k, _ = self.course
            self.flown[lane * self.n_seg + k] = True
        detoured, self.detoured = self.detoured, False
        done, mass = self._left()
        lanes: list[int] = []
        open_lanes = [int(i) for i in self.order if not done[i].all()]
        if self.weighing:  # every way in is weighed at every segment end, going on along the lane too
            lanes = open_lanes
        elif self.course is not None:
            lane, k, direction = self.course
            nxt = k + direction
            if not detoured and 0 <= nxt < self.n_seg and not done[lane, nxt]:
                return self._along(lane, nxt, direction, done)
            # what is left of this lane, else the pattern's next lane with something left
            lanes = [lane] if not done[lane].all() else open_lanes[:1]
        else:
            lanes = open_lanes[:1]
        best = self._best_entry(lanes, done, mass, position)
        if best is None:
            self.course = None
            return self._endgame(position)
        if self.weighing:  # a hole a done segment left competes with the runs, per metre
            hole = self._hole(position, among=done.reshape(-1)[self.segment_of])
            if hole is not None and hole[0] > best[0]:
                return self._seek(hole[1])
        _, lane, first, direction = best
        entry = self._point(lane, first + (direction < 0))
        if self.weighing and float(np.linalg.norm(entry - position)) <= self.cfg.goal_radius:
            # going on along the lane, or next to its way in: no stop at the entry
            return self._along(lane, first, direction, done)
        # the entry point first (nothing flown on the way there), then the segment's far end
        self.course, self.entering = (lane, first - direction, direction), True
        return entry

    def _endgame(self, position: np.ndarray) -> np.ndarray | None:
        """Every segment done: the centre of the likeliest cell still at least as likely as the
        prior (contacts raised it, no suspect formed yet), discounted by distance as the paper
        strategy's watchdog does; else an unseen sample point (:meth:`_unseen`); None when there
        is neither (the maps are sure)."""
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

    def _hole(self, position: np.ndarray,
              among: np.ndarray | None = None) -> tuple[float, int] | None:
        """(score, flat index) of the unseen sample point (not gone for yet; of ``among``'s
        points only, when given) with the most prior weight unseen within sonar range of it per
        metre of getting there (``sum w p`` over the distance plus R; at most
        ``_SWEEP_CANDIDATES`` points weighed, and counted); None when there is none."""
        unseen = (self._unseen_points() if self.cfg.mission.expected_targets
                  else ~self.maps.status.seen.reshape(-1))
        mask = unseen & ~self.sought
        if among is not None:
            mask &= among
        left = np.flatnonzero(mask)
        if not left.size:
            return None
        left = left[::-(-left.size // _SWEEP_CANDIDATES)]
        pts, r = self.points[left], self.sonar.range
        wp = self.weight[left] * self.maps.p[self.cell_of[left]]
        near = (np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2) <= r) @ wp
        score = near / (np.linalg.norm(pts - position, axis=1) + r)
        k = int(np.argmax(score))
        return float(score[k]), int(left[k])

    def _seek(self, point: int) -> np.ndarray:
        """Go for the sample point ``point``: reached once a scan has seen it (and its foot)."""
        self.course, self.seeking = None, point
        self.sought[point] = True
        return self.points[point]

    def _unseen(self, position: np.ndarray) -> np.ndarray | None:
        """The end game's last goals: the best :meth:`_hole`; None when there is none."""
        hole = self._hole(position)
        return None if hole is None else self._seek(hole[1])
