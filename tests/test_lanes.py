"""Covering lanes: the staggered layout, the hexlanes pattern and the map-driven tour."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from companion.config import MissionConfig
from companion.observations import Scan
from companion.prior import PriorRegion
from companion.strategies import HexLaneSearch, LawnmowerSearch, TightLaneSearch, TourSearch
from companion.strategies.base import StepInput
from companion.strategies.lanes import (
    COVER_FRACTION,
    ENDGAME_VISITS,
    ENTRY_REACH,
    LANE_END_MARGIN,
    PRIOR_LOOKS,
    PRIOR_REACH,
    TOUR_END_FRACTION,
    hexlane_waypoints,
)
from companion.strategies.layouts import covering_layout
from tests.test_strategies import _fly


def _worst(layout, width: float, height: float) -> float:
    pts = np.stack(np.meshgrid(np.linspace(0, width, 161), np.linspace(0, height, 161)),
                   -1).reshape(-1, 2)
    lanes = np.array([p for row in layout for p in row])
    return float(np.linalg.norm(pts[:, None, :] - lanes[None], axis=2).min(axis=1).max())


@pytest.mark.parametrize(("width", "height"), [(800.0, 800.0), (300.0, 300.0), (200.0, 40.0)])
def test_the_layout_covers_the_section_within_the_radius(width, height):
    r = COVER_FRACTION * 100.0
    layout = covering_layout(width, height, r)
    assert _worst(layout, width, height) <= r + 1.0  # a finer lattice than the search's
    lanes = [p for row in layout for p in row]
    assert all(0 <= n <= width and 0 <= d <= height for n, d in lanes)


def test_the_staggered_layout_needs_fewer_lanes_than_the_lawnmower():
    cfg = MissionConfig()
    hexl = hexlane_waypoints(cfg, HexLaneSearch(cfg).grid)
    lawn = LawnmowerSearch(cfg).waypoints
    assert len(hexl) // 2 == 33 < len(lawn) // 2 == 36
    ends = {round(float(w[1]), 6) for w in hexl}
    assert ends == {LANE_END_MARGIN, 800.0 - LANE_END_MARGIN}
    # each lane flown end to end, the next one the other way, the first from the start's depth
    for a, b in zip(hexl[0::2], hexl[1::2], strict=True):
        assert a[0] == b[0] and a[2] == b[2]
    assert hexl[0][1] < hexl[1][1] and hexl[2][1] > hexl[3][1]
    assert hexl[0][2] == min(w[2] for w in hexl)


def _small() -> MissionConfig:
    cfg = MissionConfig()
    area = dataclasses.replace(cfg.area, size=(200.0, 200.0, 200.0))
    return dataclasses.replace(cfg, area=area,
                               mission=dataclasses.replace(cfg.mission, expected_targets=0))


def test_the_tour_skips_what_the_maps_have_seen():
    cfg = _small()
    t = TourSearch(cfg)
    lane0 = (t.segment_of // t.n_seg) == 0
    first = t.segment_of % t.n_seg == 0
    seen = t.maps.status.seen.reshape(-1)
    seen[lane0 & ~first] = True  # all of lane 0 but its first segment was seen (a detour, say)
    t.foot_seen[:] = True  # the faces too
    goal = t.next_goal(0, np.asarray(cfg.area.start, dtype=float))
    assert goal.tolist() == t._point(0, 0).tolist()  # into lane 0's first segment
    t.goal = goal
    far = t.next_goal(1, goal)  # at the entry: on to the segment's far end
    assert far.tolist() == t._point(0, 1).tolist()
    nxt = t.next_goal(2, far)  # lane 0 is done: the next lane in the pattern's order
    assert [nxt[0], nxt[2]] == t.axes[1].tolist()


def test_the_tour_ends_by_itself_in_an_empty_world_no_longer_than_the_lanes():
    cfg = _small()
    tour, lanes = TourSearch(cfg), HexLaneSearch(cfg)
    steps = _fly(tour, cfg, 5000, cfg.area.start)
    assert tour.mode.value == "done" and steps < 5000
    assert tour.maps.coverage == 1.0
    # the same lanes, cut at segment ends (a step more at a segment end, at most)
    assert steps <= 1.01 * _fly(lanes, cfg, 5000, cfg.area.start)


def test_a_segment_with_an_unseen_outer_point_is_not_done_by_other_scans():
    t = TourSearch(_small())
    seg0 = t.segment_of == 0  # lane 0's first segment: it holds points of the west face
    seen = t.maps.status.seen.reshape(-1)
    outer = np.zeros(seen.size, dtype=bool)
    outer[t.outer] = True
    hole = np.flatnonzero(seg0 & outer)[0]
    seen[:] = True
    done, _ = t._left()
    on_faces = np.bincount(t.segment_of[t.outer], minlength=done.size).reshape(done.shape) > 0
    assert not done[on_faces].any()  # every point seen, but no scan had the faces in range
    t.foot_seen[:] = True
    seen[hole] = False  # one unseen point of many: within DONE_FRACTION, but on the face
    assert t.allowed[0] >= 1
    done, _ = t._left()
    assert not done[0, 0] and done.sum() == done.size - 1
    seen[hole], seen[np.flatnonzero(seg0 & ~outer)[0]] = True, False  # an inner one instead
    done, _ = t._left()
    assert done.all()


def test_the_end_game_goes_for_unseen_points_until_a_scan_has_seen_them():
    cfg = _small()
    t = TourSearch(cfg)
    t.flown[:] = True  # every segment flown, one point still unseen (an obstacle kept it out)
    seen = t.maps.status.seen.reshape(-1)
    seen[:] = True
    seen[123] = False
    t.foot_seen[:] = True
    t.endgame_visits[:] = ENDGAME_VISITS  # no likely cell left to go to either
    here = np.asarray(cfg.area.start, dtype=float)
    t.goal = t.next_goal(0, here)
    assert t.goal.tolist() == t.points[123].tolist()
    assert not t.goal_reached(here)
    seen[123] = True  # seen from afar: reached, and nothing is left
    assert t.goal_reached(here)
    assert t.next_goal(1, here) is None


@pytest.mark.parametrize("reach", [100.0, 30.0, 250.0])
def test_a_scan_marks_exactly_the_feet_within_its_reach(reach):
    """The feet are looked up by bucket (a step's cost follows the scan, not the faces): the
    marks are those of checking every foot, for reaches within and beyond a bucket's side."""
    cfg = MissionConfig()  # a 600 m cube: six buckets a side, and a quicker layout
    t = TourSearch(dataclasses.replace(cfg, area=dataclasses.replace(cfg.area,
                                                                    size=(600.0, 600.0, 600.0))))
    rng = np.random.default_rng(3)
    near_a_face = rng.uniform(0.0, 600.0, (60, 3))  # one axis within the reach of a face
    axis, depth = rng.integers(0, 3, 60), rng.uniform(-5.0, reach, 60)
    near_a_face[np.arange(60), axis] = np.where(rng.random(60) < 0.5, depth, 600.0 - depth)
    seen = np.zeros(len(t.feet), dtype=bool)
    for p in [*near_a_face, np.array([300.0, 300.0, 300.0]), np.array([0.0, 0.0, 0.0])]:
        t._see_feet(p, reach)
        seen |= np.linalg.norm(t.feet - p, axis=1) <= reach
        np.testing.assert_array_equal(t.foot_seen, seen)
    assert seen.any() and not seen.all()


def test_the_tight_lanes_fly_the_tours_lanes_end_to_end_in_its_order():
    cfg = _small()
    tight, tour = TightLaneSearch(cfg), TourSearch(cfg)
    ends = tight.waypoints
    assert len(ends) == 2 * len(tour.axes)
    for i, (a, b) in enumerate(zip(ends[0::2], ends[1::2], strict=True)):
        assert [a[0], a[2]] == [b[0], b[2]] == tour.axes[i].tolist()
        assert (a[1] < b[1]) == (i % 2 == 0)  # each lane the other way
    # the pattern flies its lanes to LANE_END_MARGIN from the faces, and so does a tour that
    # must see everything before it ends; one that knows how many targets to find turns earlier
    assert {a[1] for a in ends} == {LANE_END_MARGIN, 200.0 - LANE_END_MARGIN}
    assert tour.bounds[[0, -1]].tolist() == [LANE_END_MARGIN, 200.0 - LANE_END_MARGIN]
    counted = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission, expected_targets=3))
    margin = TOUR_END_FRACTION * cfg.sonar.range
    assert TourSearch(counted).bounds[[0, -1]].tolist() == [margin, 200.0 - margin]
    # with a prior the runs are not flown lane after lane: no crossing sees what short ends leave
    told = dataclasses.replace(counted, prior=(PriorRegion(16.0, lo=(0.0, 0.0, 0.0),
                                                           hi=(100.0, 200.0, 100.0)),))
    assert TourSearch(told).bounds[[0, -1]].tolist() == [LANE_END_MARGIN, 200.0 - LANE_END_MARGIN]


def test_with_a_prior_a_likely_hole_a_done_segment_left_comes_before_an_unlikely_run():
    """A likely point left unseen in a done segment competes with the runs per metre: near and
    likely, it is gone for first; with no prior the same hole waits for the end game."""
    cfg = _small()
    cfg = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission, expected_targets=3))
    box = PriorRegion(16.0, lo=(0.0, 0.0, 0.0), hi=(200.0, 100.0, 200.0))
    for prior, first in (((box,), True), ((), False)):
        t = TourSearch(dataclasses.replace(cfg, prior=prior))
        seen = t._seen()  # with a prior the tour's own record, else the status map's
        likely = t.weight > 1 if prior else t.points[:, 1] < 100.0
        seen[likely] = True  # the likely half seen ...
        hole = int(np.flatnonzero(likely)[len(np.flatnonzero(likely)) // 2])
        seen[t.segment_of == t.segment_of[hole]] = False  # ... but for a segment flown past
        t.foot_seen[:] = True
        t.flown[t.segment_of[hole]] = True
        goal = t.next_goal(0, t.points[hole] + [0.0, 30.0, 0.0])
        assert (t.seeking is not None) is first
        assert (t.segment_of[t.seeking] == t.segment_of[hole]) if first else t.course is not None
        assert goal.tolist() == t.points[t.seeking].tolist() if first else goal[1] >= 100.0


def _told(cfg: MissionConfig) -> MissionConfig:
    """``cfg`` told the west half is likely, with a known number of targets (runs per metre)."""
    return dataclasses.replace(cfg, prior=(PriorRegion(16.0, lo=(0.0, 0.0, 0.0),
                                                       hi=(200.0, 100.0, 200.0)),),
                               mission=dataclasses.replace(cfg.mission, expected_targets=3))


def test_with_a_prior_a_point_counts_as_seen_after_three_scans_had_it_well_within_range():
    """The status map marks a point seen by one scan at the edge of range; with a prior the
    tour counts it only once PRIOR_LOOKS scans had it within PRIOR_REACH of their position."""
    cfg = _small()
    here = np.array([100.0, 100.0, 100.0])
    for told in (False, True):
        t = TourSearch(_told(cfg) if told else cfg)
        near = np.linalg.norm(t.points - here, axis=1) <= PRIOR_REACH * cfg.sonar.range
        for k in range(PRIOR_LOOKS):
            t.step(StepInput(step=k, time=float(k), position=here,
                             scan=Scan(float(k), here, cfg.sonar.range)))
            status = t.maps.status.seen.reshape(-1)
            assert status[np.linalg.norm(t.points - here, axis=1) <= cfg.sonar.range].all()
            if not told:
                np.testing.assert_array_equal(t._seen(), status)
            elif k < PRIOR_LOOKS - 1:
                assert not t._seen().any()
            else:
                np.testing.assert_array_equal(t._seen(), near)
        assert near.any() and not near.all()


def test_with_a_prior_a_segment_holding_likely_points_is_done_only_when_all_are_seen():
    cfg = _small()
    t = TourSearch(_told(cfg))
    seen, t.foot_seen[:] = t._seen(), True
    seen[:] = True
    done, _ = t._left()
    assert done.all()
    inner = np.ones(len(t.points), dtype=bool)
    inner[t.outer] = False  # (an unseen outer point keeps any segment open)
    likely = np.flatnonzero(inner & (t.weight > 1))
    unlikely = np.flatnonzero(inner & (np.bincount(t.segment_of, weights=t.weight > 1,
                                                   minlength=t.flown.size)[t.segment_of] == 0))
    for point, stays_done in ((likely[len(likely) // 2], False),
                              (unlikely[len(unlikely) // 2], True)):
        seen[point] = False  # one unseen point: within DONE_FRACTION, but not in a likely one
        done, _ = t._left()
        assert bool(done.reshape(-1)[t.segment_of[point]]) is stays_done
        assert done.sum() == done.size - (not stays_done)
        seen[point] = True


def _entries_by_hand(t: TourSearch, lanes, done, mass, position):
    """Every way into every run, one at a time (the rule :meth:`TourSearch._best_entry` applies
    to all at once)."""
    for lane in lanes:
        k = 0
        while k < t.n_seg:
            if done[lane, k]:
                k += 1
                continue
            end = k
            while end + 1 < t.n_seg and not done[lane, end + 1]:
                end += 1
            for j in range(k, end + 1) if mass is not None else (k,):
                for first, last, direction in ((j, end, 1), (k + end - j, k, -1)):
                    lo, hi = min(first, last), max(first, last)
                    at = t._point(lane, first if direction > 0 else first + 1)
                    cost = float(np.linalg.norm(at - position)) + t.bounds[hi + 1] - t.bounds[lo]
                    score = -cost if mass is None else (mass[lane, hi + 1] - mass[lane, lo]) / cost
                    yield (float(score), lane, first, direction)
            k = end + 1


@pytest.mark.parametrize("told", [False, True])
def test_the_best_way_into_a_run_is_the_best_of_every_way_in_one_at_a_time(told):
    cfg = _small()
    t = TourSearch(_told(cfg) if told else cfg)
    rng = np.random.default_rng(5)
    for trial in range(40):
        seen = t._seen()
        seen[:] = rng.random(seen.size) < rng.uniform(0.0, 1.0)
        t.flown[:] = rng.random(t.flown.size) < 0.3
        done, mass = t._left()
        lanes = sorted(rng.choice(len(t.axes), rng.integers(1, len(t.axes) + 1), replace=False))
        here = rng.uniform(0.0, 200.0, 3)
        want = max(_entries_by_hand(t, lanes, done, mass, here), default=None)
        got = t._best_entry([int(i) for i in lanes], done, mass, here)
        if want is None:
            assert got is None
        else:
            assert got[1:] == want[1:] and got[0] == pytest.approx(want[0], rel=1e-12), trial


@pytest.mark.parametrize("expected", [0, 3])
def test_with_a_prior_a_mission_that_must_see_everything_flies_the_likely_lanes_first(expected):
    """A told mission with no known number of targets flies whole lanes, those in the likely
    volume first, each group in the shortest order (from the start, then from the last likely
    lane); one that ends at its last target chooses its runs per metre."""
    far = PriorRegion(16.0, lo=(100.0, 0.0, 0.0), hi=(200.0, 200.0, 200.0))  # north half
    cfg = dataclasses.replace(_small(), prior=(far,))
    cfg = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission,
                                                               expected_targets=expected))
    t = TourSearch(cfg)
    assert t.axes.tolist() == [[50.0, 50.0], [150.0, 50.0], [150.0, 150.0], [50.0, 150.0]]
    assert t.weighing is bool(expected)
    goal = t.next_goal(0, np.asarray(cfg.area.start, dtype=float))
    if expected:
        assert t.order.tolist() == [0, 1, 2, 3]  # the unused pattern order
        assert goal[0] == 150.0  # per metre: into the likely half
    else:
        assert t.order.tolist() == [1, 2, 3, 0]  # the north lanes, then the nearer of the rest
        assert [goal[0], goal[2]] == [150.0, 50.0]  # lane 1, at its nearer end
        assert goal[1] == t.bounds[0]


@pytest.mark.parametrize("expected", [0, 3])
def test_a_way_into_a_lane_is_reached_on_the_lanes_axis_when_the_mission_must_see_everything(
        expected):
    """With no known number of targets a way in is reached only within the goal radius of the
    entry point and near the lane's axis (ENTRY_REACH of the sonar range); with a known number
    of targets within the goal radius, as any goal."""
    cfg = _small()
    cfg = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission,
                                                               expected_targets=expected))
    t = TourSearch(cfg)
    t.goal = t.next_goal(0, np.asarray(cfg.area.start, dtype=float))
    assert t.entering
    r, reach = cfg.goal_radius, ENTRY_REACH * cfg.sonar.range
    assert reach < r
    beside = t.goal + [0.0, 0.0, 0.5 * (reach + r)]  # within the goal radius, off the axis
    assert t.goal_reached(beside) is bool(expected)
    assert t.goal_reached(t.goal + [0.0, 0.5 * r, 0.9 * reach])  # near the axis, in the radius
    assert not t.goal_reached(t.goal + [0.0, 1.2 * r, 0.0])  # on the axis, farther along it
    t.planner.unreachable = True  # the planner moved the way in out of an obstacle: as any goal
    assert t.goal_reached(beside)
