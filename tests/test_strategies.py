"""Search strategies: the end-game watchdog of the paper strategy and the baseline patterns."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.config import MissionConfig
from companion.geometry import View
from companion.observations import Contact, Scan
from companion.strategies import CoverageSearch, LawnmowerSearch, PaperSearch, StepInput
from companion.strategies.patterns import coverage_waypoints, lawnmower_waypoints
from harness.runner import run_mission
from sim_vehicle.kinematics import VehicleState, step_toward
from sim_vehicle.sonar import SimSonar
from sim_vehicle.truth import Truth
from sim_vehicle.world import World

EMPTY = World(targets=np.zeros((0, 3)), obstacle_centres=np.zeros((0, 3)),
              obstacle_radii=np.zeros(0))


class _Stop(Exception):
    pass


def _fly(searcher, cfg, steps, start, stop=None):
    """Fly ``searcher`` from ``start`` in an empty world for at most ``steps``; the steps it took."""
    def check(step, s):
        if stop is not None and stop(s):
            raise _Stop(step + 1)
    at_start = dataclasses.replace(cfg, area=dataclasses.replace(cfg.area, start=tuple(start)))
    try:
        rec, _ = run_mission(searcher, at_start, EMPTY, seed=0, max_steps=steps, on_step=check)
    except _Stop as stopped:
        return stopped.args[0]
    return rec.steps


def _grid_view(s, but=()) -> View:
    """A :class:`View` of every sample point of every cell of ``s``'s grid except ``but``."""
    cells = np.setdiff1d(np.arange(s.grid.n_cells), np.asarray(but, dtype=np.int64))
    per = s.sonar.lattice.per_cell
    return View(cells=np.repeat(cells, per), samples=np.tile(np.arange(per), len(cells)),
                points=np.zeros((len(cells) * per, 3)))


def _known_empty(s, but=(), searched=False) -> None:
    """Through the maps' own updates: every cell except ``but`` seen empty by 28 scans
    (Eq. 17 per point, Q ~ 61.5: p ~ 1e-27); with ``searched``, every cell, ``but`` too,
    fully seen (coverage 1)."""
    view = _grid_view(s, but)
    for _ in range(28):
        s.maps.probability.update(view, np.empty(0, dtype=np.int64))
    if searched:
        s.maps.status.update(_grid_view(s))


def test_end_game_does_not_cycle_the_watchdog_sends_the_vehicle_to_what_is_left():
    """End-game cycling (a literal-reading trap): at cov >= 80 % with nothing uncertain nearby, Eq. 25's
    third row has no steering cost and equal gains everywhere; the vehicle must still go and
    look at the one uncertain cell left, 500 m away."""
    cfg = MissionConfig()
    s = PaperSearch(cfg)
    maps = s.maps
    far = s.grid.flat((7, 7, 7))
    _known_empty(s, but=[far], searched=True)  # every cell confidently empty, but one
    assert maps.coverage == 1.0 and maps.mu[far] == 1.0
    assert maps.total_uncertainty == pytest.approx(1.0)
    steps = _fly(s, cfg, 4000, (50.0, 50.0, 50.0), stop=lambda x: x.maps.mu[far] < 0.05)
    assert maps.mu[far] < 0.05, "the last uncertain cell was never looked at"
    # at most: the watchdog's 12 decisions of ~50 steps, then twice the direct flight of 606 steps
    assert steps < 12 * 50 + 2 * 606


def test_watchdog_fires_after_decisions_without_progress():
    """After stall_decisions decisions that neither raised the coverage nor lowered the total
    uncertainty, the next goal is the most uncertain cell; new coverage is progress."""
    cfg = MissionConfig()
    n = cfg.gain.stall_decisions
    target = (7, 0, 3)
    s = PaperSearch(cfg)
    _known_empty(s, but=[s.grid.flat(target)], searched=True)  # nothing to gain near the start
    _fly(s, cfg, 3000, (50.0, 50.0, 50.0), stop=lambda x: x.stall_goals > 0)
    assert s.stall_goals == 1 and s.decisions == n + 1
    assert s.goal_cell == target
    fresh = PaperSearch(cfg)
    _known_empty(fresh, but=[fresh.grid.flat(target)])  # nothing searched: coverage grows
    _fly(fresh, cfg, 3000, (50.0, 50.0, 50.0), stop=lambda x: x.decisions > n + 1)
    assert fresh.decisions == n + 2 and fresh.stall_goals == 0


def test_paper_search_ends_when_nothing_is_uncertain():
    cfg = MissionConfig()
    s = PaperSearch(cfg)
    _known_empty(s)
    assert s.maps.total_uncertainty < cfg.gain.done_uncertainty
    steps = _fly(s, cfg, 2000, (50.0, 50.0, 50.0))
    assert steps < 2000 and s.mode.value == "done"


def test_coverage_pattern_visits_every_cell_centre_layer_by_layer():
    cfg = MissionConfig()
    s = CoverageSearch(cfg)
    wps = coverage_waypoints(cfg, s.grid)
    assert len(wps) == 512
    centres = {tuple(np.round(w, 6)) for w in wps}
    assert len(centres) == 512
    downs = [w[2] for w in wps]
    assert downs[:64] == [50.0] * 64 and downs[-64:] == [750.0] * 64  # from the start layer
    steps = [np.linalg.norm(b - a) for a, b in zip(wps, wps[1:], strict=False)]
    assert max(steps) <= 100.0 + 1e-9  # neighbouring centres, no long transits


def test_lawnmower_lanes_cover_the_cross_section():
    cfg = MissionConfig()
    s = LawnmowerSearch(cfg)
    wps = np.array(lawnmower_waypoints(cfg, s.grid))
    assert len(wps) == 72  # 36 lanes, two ends each
    lanes = {(round(w[0], 3), round(w[2], 3)) for w in wps}
    assert len(lanes) == 36
    norths = sorted({n for n, _ in lanes})
    gaps = np.diff(norths)
    assert gaps.max() <= math.sqrt(2) * cfg.sonar.range + 1e-9
    # every point of the cross-section is within R of some lane
    grid = np.stack(np.meshgrid(np.linspace(0, 800, 41), np.linspace(0, 800, 41)), -1).reshape(-1, 2)
    lane_xy = np.array(sorted(lanes))
    d = np.linalg.norm(grid[:, None, :] - lane_xy[None, :, :], axis=2).min(axis=1)
    assert d.max() <= cfg.sonar.range


def test_bad_input_is_rejected_without_changing_state():
    cfg = MissionConfig()
    s = PaperSearch(cfg)
    pos = np.array([10.0, 10.0, 10.0])
    sonar = SimSonar(Truth.of(cfg).sonar, cfg.area, EMPTY)
    s.step(StepInput(0, 0.0, pos, sonar.scan(pos, 0.0, np.random.default_rng(0))))
    before = (s.maps.total_uncertainty, s.heading, s.last_position.copy(), len(s.tracker))
    bad_scan = Scan.of(1.0, pos, 100.0, (Contact(np.array([np.nan, 0.0, 0.0]), 2.0),))
    for inp in (StepInput(1, 1.0, np.array([np.nan, 0.0, 0.0])),
                StepInput(1, 1.0, pos + 2.0, bad_scan),
                StepInput(1, 1.0, pos + 2.0, None, earlier=(bad_scan,))):
        with pytest.raises(ValueError):
            s.step(inp)
        after = (s.maps.total_uncertainty, s.heading, s.last_position, len(s.tracker))
        assert after[0] == before[0] and after[1] is before[1] and after[3] == before[3]
        assert np.array_equal(after[2], before[2])


def test_scans_that_waited_are_folded_in_before_the_step_and_never_planned_from():
    """A companion behind real time steps the newest scan with the ones that waited behind it
    as ``earlier``: the maps, the obstacle map and the tracker end as after stepping each
    scan, and the setpoint is planned from the newest scan's position."""
    cfg = MissionConfig()
    world = World(targets=np.array([[60.0, 20.0, 20.0]]),
                  obstacle_centres=np.array([[20.0, 60.0, 20.0]]), obstacle_radii=np.array([8.0]))
    sonar = SimSonar(Truth.of(cfg).sonar, cfg.area, world)
    rng = np.random.default_rng(3)
    at = [np.array([40.0 + 2.0 * k, 30.0, 20.0]) for k in range(3)]
    scans = [sonar.scan(p, float(k), rng) for k, p in enumerate(at)]
    assert len(scans[0].targets) and len(scans[0].obstacles)
    behind, one_by_one = PaperSearch(cfg), PaperSearch(cfg)
    out = behind.step(StepInput(0, 2.0, at[2], scans[2], earlier=tuple(scans[:2])))
    for k, (p, scan) in enumerate(zip(at, scans, strict=True)):
        one_by_one.step(StepInput(k, float(k), p, scan))
    assert np.array_equal(behind.maps.q, one_by_one.maps.q)
    assert np.array_equal(behind.maps.status.counts, one_by_one.maps.status.counts)
    assert len(behind.obstacles) == len(one_by_one.obstacles) > 0
    assert np.array_equal(behind.tracker.pos, one_by_one.tracker.pos) and len(behind.tracker)
    assert np.array_equal(behind.tracker.hits, one_by_one.tracker.hits)
    reach = cfg.planner.speed * cfg.planner.step
    assert np.linalg.norm(out.setpoint - at[2]) <= reach + 1e-9
    assert np.array_equal(behind.last_position, at[2])


def test_first_move_is_turn_limited_from_the_reported_yaw():
    """At the start the heading is the vehicle's yaw, so the first setpoint is flown exactly."""
    cfg = MissionConfig()
    pos = np.array([400.0, 400.0, 400.0])
    for yaw in (0.0, 2.0, -2.5):
        out = PaperSearch(cfg).step(StepInput(step=0, time=0.0, position=pos, yaw=yaw))
        assert np.linalg.norm(out.setpoint - pos) > 1.0
        truth = Truth.of(cfg).motion  # the vehicle flies as the mission believes
        flown = step_toward(VehicleState(pos, psi=yaw), out.setpoint, truth.step, truth)
        np.testing.assert_array_equal(flown.position, out.setpoint)
    with pytest.raises(ValueError, match="yaw"):
        PaperSearch(cfg).step(StepInput(step=0, time=0.0, position=pos, yaw=float("nan")))
