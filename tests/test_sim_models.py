"""Simulation models: world files, random targets, sonar (Eq. 3, 7-8), camera, kinematics (Eq. 2)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.config import AreaParams, MissionConfig, SonarParams
from companion.geometry import Grid
from companion.mission import load_mission
from companion.observations import ContactKind
from companion.params import ConfigError
from sim_vehicle.camera import Camera
from sim_vehicle.kinematics import STEER_MIN, VehicleState, step_toward, step_velocity, yaw_rate_limit
from sim_vehicle.safety import SafetyMonitor
from sim_vehicle.sonar import MIN_OBSTACLE_RADIUS, SimSonar
from sim_vehicle.truth import MotionTruth, Truth
from sim_vehicle.world import World, clearance, collision, load_world, random_targets

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
AREA = AreaParams()
PLANNER = MotionTruth()  # the vehicle's true limits (by default the mission's planner values)


def _sonar(cfg: MissionConfig, world: World) -> SimSonar:
    """The simulated sonar exactly as ``cfg`` believes it to be."""
    return SimSonar(Truth.of(cfg).sonar, cfg.area, world)


def make_world(targets=(), centres=(), radii=()) -> World:
    return World(np.array(targets, dtype=float), np.array(centres, dtype=float),
                 np.array(radii, dtype=float))


# --- world files ------------------------------------------------------------------------------

def test_every_shipped_mission_and_world_loads():
    missions = sorted(MISSIONS.glob("*.mission.toml"))
    worlds = sorted(MISSIONS.glob("*.world.toml"))
    assert len(missions) >= 4 and len(worlds) >= 4
    for m in missions:
        load_mission(m)
    for w in worlds:
        load_world(w, AREA)


def test_paper_scenarios_match_the_tables():
    w71 = load_world(MISSIONS / "paper_7_1.world.toml", AREA)
    assert w71.targets.shape == (15, 3)
    assert w71.targets[1].tolist() == [476, 169, 238]  # Tar2: the table's z, not the text's
    assert w71.obstacle_radii.tolist() == [16, 12, 10, 26, 16]
    w73 = load_world(MISSIONS / "paper_7_3.world.toml", AREA)
    assert w73.targets.shape == (9, 3) and w73.targets[4].tolist() == [680, 645, 655]
    np.testing.assert_array_equal(w73.obstacle_centres, w71.obstacle_centres)
    assert load_mission(MISSIONS / "paper_7_3.mission.toml").mission.expected_targets == 9
    fine = load_mission(MISSIONS / "fine_10m.mission.toml")
    assert fine.area.cell == 10.0 and Grid(fine.area.origin, fine.area.size, 10.0).n_cells == 80**3
    whole = load_world(MISSIONS / "paper_table3.world.toml", AREA)
    inner = load_world(MISSIONS / "paper_table3_inner.world.toml", AREA)
    assert whole.random.count == 15 and whole.random.region is None
    assert inner.random.region == ((134, 157, 236), (608, 605, 679))
    drawn = inner.draw_targets(np.random.default_rng(3), AREA).targets
    assert drawn.shape == (15, 3)
    assert np.all(drawn >= [134, 157, 236]) and np.all(drawn <= [608, 605, 679])


OBST = "[[obstacles]]\ncenter = [30, 108, 104]\nradius = 16\n"


@pytest.mark.parametrize(
    "text, field, message",
    [
        ("[[obstacles]]\ncenter = [1, 2, 3]\n", "obstacles[0].radius", "missing"),
        ("[[obstacles]]\ncenter = [1, 2, 3]\nradius = -4\n", "obstacles[0].radius", "> 0"),
        ("[[obstacles]]\ncenter = [1, 2]\nradius = 4\n", "obstacles[0].center", "3 numbers"),
        (OBST + "[[targets]]\nposition = [1, 2, 3]\n[[targets]]\nposition = 'x'\n",
         "targets[1].position", "must be 3 numbers"),
        ("[[targets]]\nposition = [10, 10, 900]\n", "targets[0].position", "outside the area"),
        (OBST + "[[targets]]\nposition = [30, 110, 100]\n", "targets[0].position",
         "inside an obstacle"),
        ("[[targets]]\nposition = [1, 2, 3]\nsize = 2\n", "targets[0].size", "unknown field"),
        ("wrecks = 3\n", "wrecks", "unknown key"),
        ("name = 7\n", "name", "must be a string"),
        ("[random_targets]\ncount = 0\n", "count", ">= 1"),
        ("[random_targets]\nlo = [0, 0, 0]\n", "[random_targets]", "both lo and hi"),
        ("[random_targets]\nlo = [0, 0, 0]\nhi = [900, 10, 10]\n", "[random_targets]",
         "outside the area"),
        ("[[targets]]\nposition = [1, 2, 3]\n[random_targets]\ncount = 2\n", "random_targets",
         "not both"),
        ("targets = 3\n", "targets", "array of tables"),
        ("[[targets]\n", "", "not valid TOML"),
    ],
)
def test_bad_world_file_gives_one_clear_line(tmp_path, text, field, message):
    path = tmp_path / "x.world.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_world(path, AREA)
    line = str(err.value)
    assert line.startswith(str(path))
    assert field in line and message in line
    assert "\n" not in line and "Traceback" not in line


def test_world_arrays_are_validated_and_read_only():
    w = make_world([[1, 2, 3]], [[50, 50, 50]], [5])
    with pytest.raises(ValueError):
        w.targets[0, 0] = 9.0
    with pytest.raises(ValueError, match="radii"):
        make_world(centres=[[1, 2, 3]], radii=[-1])
    with pytest.raises(ValueError, match="one radius per"):
        make_world(centres=[[1, 2, 3]], radii=[1, 2])
    with pytest.raises(ValueError, match="shape"):
        make_world(targets=[1, 2, 3, 4, 5, 6])
    w2 = w.with_targets(np.array([[7.0, 8, 9], [1, 1, 1]]))
    assert w2.targets.shape == (2, 3) and w.targets.shape == (1, 3)
    np.testing.assert_array_equal(w2.obstacle_centres, w.obstacle_centres)


def test_collision_and_clearance():
    w = make_world(centres=[[100, 100, 100], [300, 100, 100]], radii=[10, 20])
    assert collision([100, 100, 105], w) and not collision([100, 100, 111], w)
    assert clearance([100, 100, 100], w) == pytest.approx(-10)
    assert clearance([200, 100, 100], w) == pytest.approx(80)
    assert clearance([0, 0, 0], make_world()) == math.inf and not collision([0, 0, 0], make_world())
    with pytest.raises(ValueError):
        clearance([1, 2], w)


def test_safety_checks_in_one_pass_count_as_one_at_a_time():
    """SafetyMonitor.check_many over chunks of a path gives what check gives point by point: the
    same events in the same order, and the least clearance that world.clearance gives."""
    w = make_world(centres=[[100, 129, 100], [200, 157, 100]], radii=[10, 20])
    area = AreaParams(origin=(0.0, 0.0, 0.0), size=(300.0, 300.0, 300.0))
    t = np.linspace(0.0, 1.0, 400)[:, None]
    # in and out of both spheres, then out of the area by its top face and back, twice
    path = np.vstack([[-5.0, 100, 100] + t * [250, 70, 0], [245.0, 170, 100] - t * [0, 0, 110],
                      [245.0, 170, -10] + t * [0, 0, 20], [245.0, 170, 10] - t * [0, 0, 20]])
    one, batched = SafetyMonitor(w, area), SafetyMonitor(w, area)
    texts = [text for p in path for text in one.check(p)]
    cuts = np.sort(np.random.default_rng(3).choice(len(path), 40, replace=False))
    assert [text for chunk in np.split(path, cuts) for text in batched.check_many(chunk)] == texts
    assert (one.collisions, one.area_exits) == (batched.collisions, batched.area_exits) == (2, 3)
    assert one.min_clearance == batched.min_clearance == min(clearance(p, w) for p in path) < 0
    with pytest.raises(ValueError):
        batched.check_many(np.array([[1.0, 2.0, math.nan]]))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), count=st.integers(1, 40),
       clear=st.floats(0, 30), region=st.booleans())
def test_random_targets_respect_obstacles_region_and_cells(seed, count, clear, region):
    w = load_world(MISSIONS / "paper_7_1.world.toml", AREA)
    box = ((134, 157, 236), (608, 605, 679)) if region else None
    t = random_targets(np.random.default_rng(seed), count, AREA, w, region=box,
                       min_clearance=clear, one_per_cell_of=100.0, min_separation=5.0)
    assert t.shape == (count, 3)
    lo, hi = (np.array(box[0]), np.array(box[1])) if region else (0.0, 800.0)
    assert np.all(t >= lo) and np.all(t <= hi)
    d = np.linalg.norm(t[:, None] - w.obstacle_centres[None], axis=2)
    assert np.all(d > w.obstacle_radii + clear)
    cells = {tuple(c) for c in np.floor(t / 100.0).astype(int)}
    assert len(cells) == count
    pair = np.linalg.norm(t[:, None] - t[None], axis=2) + np.eye(count) * 1e9
    assert pair.min() >= 5.0
    again = random_targets(np.random.default_rng(seed), count, AREA, w, region=box,
                           min_clearance=clear, one_per_cell_of=100.0, min_separation=5.0)
    np.testing.assert_array_equal(t, again)


def test_random_targets_reject_impossible_requests():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="could place only"):
        random_targets(rng, 513, AREA, make_world(), one_per_cell_of=100.0)
    with pytest.raises(ValueError, match="inside the area"):
        random_targets(rng, 1, AREA, make_world(), region=((0, 0, 0), (900, 10, 10)))
    with pytest.raises(ValueError, match="count"):
        random_targets(rng, 2.5, AREA, make_world())


# --- sonar ------------------------------------------------------------------------------------

CFG = MissionConfig()
R = CFG.sonar.range


def cell_of(grid: Grid, points: np.ndarray) -> np.ndarray:
    return np.array([grid.flat(grid.index_of(p)) for p in points], dtype=np.int64)


def test_real_target_detected_at_rate_pd_and_its_cell_gives_no_false_contact():
    target = np.array([350.0, 350.0, 350.0])
    sonar = _sonar(CFG, make_world([target]))
    grid, rng = sonar.grid, np.random.default_rng(1)
    own = grid.flat(grid.index_of(target))
    n, hits = 3000, 0
    for i in range(n):
        scan = sonar.scan([350.0, 350.0, 290.0], float(i), rng)
        pos = np.array([c.position for c in scan.contacts]).reshape(-1, 3)
        near = np.linalg.norm(pos - target, axis=1) < 10.0
        assert near.sum() <= 1
        hits += int(near.sum())
        assert np.count_nonzero(cell_of(grid, pos) == own) == near.sum()
    assert hits / n == pytest.approx(CFG.sonar.pd, abs=0.03)


def test_false_contacts_rate_pf_and_lie_in_the_seen_part_of_their_cell():
    sonar = _sonar(CFG, make_world())
    grid, rng = sonar.grid, np.random.default_rng(2)
    cells_seen = contacts = 0
    for i in range(1500):
        p = rng.uniform(0, 800, size=3)
        scan = sonar.scan(p, float(i), rng)
        view = set(sonar.lattice.in_view(p).cells_in_view().tolist())
        pos = np.array([c.position for c in scan.contacts]).reshape(-1, 3)
        assert all(c.kind == ContactKind.TARGET for c in scan.contacts)
        assert np.all(np.linalg.norm(pos - p, axis=1) <= R)
        cells = cell_of(grid, pos)
        assert set(cells.tolist()) <= view and len(set(cells.tolist())) == len(cells)
        cells_seen += len(view)
        contacts += len(pos)
    assert contacts / cells_seen == pytest.approx(CFG.sonar.pf, abs=0.006)


def test_no_detection_beyond_range_but_its_cell_still_gives_false_contacts():
    target = np.array([350.0, 350.0, 350.0])
    sonar = _sonar(CFG, make_world([target]))
    grid, rng = sonar.grid, np.random.default_rng(3)
    p = np.array([350.0, 350.0, 240.0])  # 110 m from the target; its cell is partly in view
    own = grid.flat(grid.index_of(target))
    assert own in sonar.lattice.in_view(p).cells_in_view()
    n, in_own = 2000, 0
    for i in range(n):
        pos = np.array([c.position for c in sonar.scan(p, float(i), rng).contacts]).reshape(-1, 3)
        assert np.all(np.linalg.norm(pos - target, axis=1) > 9.0)
        in_own += int(np.count_nonzero(cell_of(grid, pos) == own))
    assert in_own / n == pytest.approx(CFG.sonar.pf, abs=0.03)


def test_obstacle_contacts():
    w = make_world(centres=[[350, 350, 460], [350, 350, 80], [350, 350, 200]],
                   radii=[20.0, 8.0, 0.6])
    cfg = dataclasses.replace(CFG, sonar=SonarParams(pf=1e-9))
    sonar, rng = _sonar(cfg, w), np.random.default_rng(4)
    p = np.array([350.0, 350.0, 350.0])  # surfaces 90 m, 262 m, 150 m - 0.6 m away
    n, far_hits, radii = 2000, 0, []
    for i in range(n):
        obs = [c for c in sonar.scan(p, float(i), rng).contacts if c.kind == ContactKind.OBSTACLE]
        assert len(obs) <= 1
        for c in obs:
            assert np.linalg.norm(c.position - [350, 350, 460]) < 10
            assert c.sigma == cfg.sonar.position_sigma
            radii.append(c.radius)
        far_hits += len(obs)
    assert far_hits / n == pytest.approx(cfg.sonar.pd, abs=0.03)
    assert np.mean(radii) == pytest.approx(20.0, abs=0.1)
    small = _sonar(cfg, w)  # the 0.6 m sphere, seen from 40 m: floored radii
    r_small = [c.radius for i in range(300)
               for c in small.scan([350, 350, 240], float(i), rng).contacts
               if c.kind == ContactKind.OBSTACLE and c.position[2] > 150]
    assert min(r_small) == MIN_OBSTACLE_RADIUS and len(r_small) > 200


def test_scan_is_deterministic_and_copies_its_inputs():
    sonar = _sonar(CFG, load_world(MISSIONS / "paper_7_1.world.toml", AREA))
    p = np.array([400.0, 300.0, 350.0])
    a = sonar.scan(p, 12.0, np.random.default_rng(9))
    b = sonar.scan(p, 12.0, np.random.default_rng(9))
    c = sonar.scan(p, 12.0, np.random.default_rng(10))
    key = [(k.kind, k.position.tolist(), k.radius) for k in a.contacts]
    assert key == [(k.kind, k.position.tolist(), k.radius) for k in b.contacts]
    assert key != [(k.kind, k.position.tolist(), k.radius) for k in c.contacts]
    p[0] = 0.0
    assert a.position.tolist() == [400.0, 300.0, 350.0] and a.time == 12.0 and a.range == R
    with pytest.raises(ValueError):
        sonar.scan([1.0, float("nan"), 2.0], 0.0, np.random.default_rng(0))
    with pytest.raises(ValueError):
        sonar.scan(p, float("inf"), np.random.default_rng(0))


def test_fine_grid_scan_is_vectorised_and_keeps_one_contact_per_cell():
    cfg = load_mission(MISSIONS / "fine_10m.mission.toml")
    sonar, rng = _sonar(cfg, make_world()), np.random.default_rng(5)
    p = np.array([400.0, 400.0, 400.0])
    view = set(sonar.lattice.in_view(p).cells_in_view().tolist())
    assert len(view) > 3000
    total = 0
    for i in range(40):
        pos = np.array([c.position for c in sonar.scan(p, float(i), rng).contacts])
        cells = cell_of(sonar.grid, pos)
        assert len(set(cells.tolist())) == len(cells) and set(cells.tolist()) <= view
        assert np.all(np.linalg.norm(pos - p, axis=1) <= R)
        total += len(pos)
    assert total / (40 * len(view)) == pytest.approx(cfg.sonar.pf, abs=0.01)


# --- camera -----------------------------------------------------------------------------------

def test_camera_verdict_rules():
    cam = Camera(make_world([[100, 100, 100], [300, 300, 300]]), confirm_distance=10.0)
    assert cam.verdict([100, 100, 130], [100, 100, 100], 5.0) is None  # too far to look
    v = cam.verdict([100, 100, 108], [101, 99, 104], 5.0)
    assert v.confirmed and v.position.tolist() == [100, 100, 100] and v.time == 5.0
    empty = cam.verdict([200, 200, 200], [205, 200, 200], 6.0)
    assert not empty.confirmed and empty.position.tolist() == [205, 200, 200]
    # the query is close but the target 15 m from the vehicle: nothing seen
    assert not cam.verdict([300, 300, 315], [300, 300, 308], 7.0).confirmed
    assert cam.target_index([300, 300, 300.001]) == 1
    assert cam.target_index([300, 300, 301]) is None
    assert cam.target_index(v.position) == 0
    with pytest.raises(ValueError):
        Camera(make_world(), 0.0)
    with pytest.raises(ValueError):
        cam.verdict([1, 2], [1, 2, 3], 0.0)


# --- kinematics -------------------------------------------------------------------------------

def test_yaw_rate_limit_allows_every_direct_turn_of_the_planner():
    assert math.degrees(yaw_rate_limit(PLANNER)) == pytest.approx(34.778, abs=1e-3)
    flat = dataclasses.replace(PLANNER, max_climb=0.0)
    assert math.degrees(yaw_rate_limit(flat)) == pytest.approx(30.0)


angles = st.floats(-math.pi, math.pi)


@settings(max_examples=200, deadline=None)
@given(psi=angles, az=st.floats(-30, 30), climb=st.floats(-30, 30),
       x=st.floats(-500, 500), length=st.floats(0.0, 2.0))
def test_feasible_step_is_reached_exactly(psi, az, climb, x, length):
    s = VehicleState(np.array([x, 20.0, 300.0]), psi=psi)
    a, g = psi + math.radians(az), math.radians(climb)
    sp = s.position + length * np.array([math.cos(g) * math.cos(a), math.cos(g) * math.sin(a),
                                         math.sin(g)])
    out = step_toward(s, sp, PLANNER.step, PLANNER)
    np.testing.assert_array_equal(out.position, sp)
    assert out.speed <= PLANNER.speed + 1e-9


@settings(max_examples=200, deadline=None)
@given(psi=angles, target=st.tuples(*[st.floats(-300, 300)] * 3), dt=st.floats(0.1, 2.0))
def test_limits_are_never_exceeded(psi, target, dt):
    s = VehicleState(np.zeros(3), psi=psi)
    out = step_toward(s, np.array(target), dt, PLANNER)
    move = out.position - s.position
    assert np.linalg.norm(move) <= PLANNER.speed * dt * (1 + 1e-9)
    assert out.speed <= PLANNER.speed * (1 + 1e-9)
    h = np.hypot(move[0], move[1])
    if h > STEER_MIN:  # smaller offsets count as vertical moves
        assert abs(math.degrees(math.atan2(move[2], h))) <= PLANNER.max_climb + 1e-6
        turn = math.atan2(move[1], move[0]) - out.psi
        assert math.remainder(turn, 2 * math.pi) == pytest.approx(0.0, abs=1e-6)
    assert abs(out.r) <= yaw_rate_limit(PLANNER) + 1e-9
    np.testing.assert_allclose([out.u * dt, out.w * dt], [h, move[2]], atol=1e-9)
    assert np.linalg.norm(np.array(target) - out.position) <= np.linalg.norm(target) + 1e-9


def fly(s: VehicleState, sp, limit: int = 1000) -> tuple[VehicleState, int]:
    for n in range(1, limit + 1):
        s = step_toward(s, np.asarray(sp, dtype=float), PLANNER.step, PLANNER)
        if np.array_equal(s.position, sp):
            return s, n
    raise AssertionError("setpoint not reached")


@settings(max_examples=40, deadline=None)
@given(psi=angles, az=angles, climb=st.floats(-30, 30))
def test_far_setpoint_takes_about_distance_over_step(psi, az, climb):
    g = math.radians(climb)
    sp = np.array([400.0, 400.0, 400.0]) + 200.0 * np.array(
        [math.cos(g) * math.cos(az), math.cos(g) * math.sin(az), math.sin(g)])
    _, n = fly(VehicleState(np.array([400.0, 400.0, 400.0]), psi=psi), sp)
    assert 100 <= n <= 108  # 100 steps of 2 m, plus at most a turn of 180 deg at 34.8 deg/step


def test_straight_far_setpoint_takes_exactly_100_steps():
    s, n = fly(VehicleState(np.zeros(3)), [200.0, 0.0, 0.0])
    assert n == 100 and s.u == pytest.approx(2.0) and s.r == 0.0


def test_steep_moves_are_vertical_until_the_climb_angle_is_met():
    s, n = fly(VehicleState(np.array([0.0, 0.0, 100.0]), psi=1.0), [0.0, 0.0, 80.0])
    assert n == 10 and s.psi == 1.0 and s.u == 0.0 and s.w == pytest.approx(-2.0)
    _, n = fly(VehicleState(np.array([0.0, 0.0, 100.0])), [1e-12, 0.0, 80.0])  # no nm stall
    assert n == 10
    first = step_toward(VehicleState(np.zeros(3)), np.array([10.0, 0.0, 50.0]), 1.0, PLANNER)
    assert first.position[:2].tolist() == [0.0, 0.0] and first.w == pytest.approx(2.0)


def test_velocity_setpoint_and_bad_input():
    s = step_velocity(VehicleState(np.zeros(3)), np.array([1.0, 0.0, 0.5]), 1.0, PLANNER)
    np.testing.assert_allclose(s.position, [1.0, 0.0, 0.5])
    fast = step_velocity(VehicleState(np.zeros(3)), np.array([5.0, 0.0, 0.0]), 1.0, PLANNER)
    assert fast.speed == pytest.approx(2.0)
    with pytest.raises(ValueError, match="dt"):
        step_toward(VehicleState(np.zeros(3)), np.ones(3), 0.0, PLANNER)
    with pytest.raises(ValueError, match="setpoint"):
        step_toward(VehicleState(np.zeros(3)), np.array([1.0, math.nan, 0.0]), 1.0, PLANNER)
    with pytest.raises(ValueError):
        VehicleState(np.zeros(3), psi=math.inf)


def test_float32_rounding_of_a_vertical_setpoint_does_not_yaw_the_vehicle():
    """Over MAVLink a setpoint straight below is float32: a few 1e-5 m off horizontally."""
    s = VehicleState(np.array([789.123456789, 456.987654321, 300.0]), psi=1.0)
    sp = np.asarray(s.position + [0.0, 0.0, 2.0], dtype=np.float32).astype(float)
    assert 0 < np.hypot(*(sp - s.position)[:2]) < STEER_MIN
    out = step_toward(s, sp, PLANNER.step, PLANNER)
    assert out.psi == pytest.approx(1.0) and out.r == 0.0
    np.testing.assert_array_equal(out.position, sp)


@settings(max_examples=300, deadline=None)
@given(psi=angles, start=st.tuples(*[st.floats(0, 10)] * 3), target=st.tuples(*[st.floats(0, 10)] * 3))
def test_a_turn_beyond_the_limit_never_swings_wide_of_the_setpoint(psi, start, target):
    """Regression (a real-time mission whose link lagged): heading north-east by the west face
    and sent a setpoint behind it, the vehicle turned through west and, moving along the
    projection, left the area by 0.5 m. Whatever the heading, a step ends between where the
    vehicle was and its setpoint on every axis, so inside any box holding both."""
    s = VehicleState(np.array(start), psi=psi)
    out = step_toward(s, np.array(target), PLANNER.step, PLANNER)
    lo, hi = np.minimum(start, target), np.maximum(start, target)
    assert np.all(out.position >= lo - 1e-9) and np.all(out.position <= hi + 1e-9)


def test_a_setpoint_behind_by_the_face_is_turned_to_on_the_spot():
    s = VehicleState(np.array([7.28, 0.59, 0.34]), psi=math.radians(20.0))
    out = step_toward(s, np.array([3.43, 0.29, 0.2]), PLANNER.step, PLANNER)
    assert out.position[1] >= 0.29 - 1e-9
    s = out
    for _ in range(10):
        s = step_toward(s, np.array([3.43, 0.29, 0.2]), PLANNER.step, PLANNER)
        assert s.position[1] >= 0.29 - 1e-9
    np.testing.assert_array_equal(s.position, [3.43, 0.29, 0.2])
