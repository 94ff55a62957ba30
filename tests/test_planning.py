"""Path planning (paper section 5): turn limits Eq. 29-32, APF Eq. 33-35, obstacle map, planner."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.config import PlannerParams
from companion.geometry import Grid
from companion.observations import Contact, ContactKind
from companion.planning.apf import (
    attraction_force,
    attraction_potential,
    repulsion_force,
    repulsion_potential,
    surface_distance,
    total_force,
)
from companion.planning.obstacles import ObstacleMap
from companion.planning.planner import Planner
from companion.planning.turn_limits import (
    azimuth,
    elevation,
    from_angles,
    limit_direction,
    turn_ok,
)

P = PlannerParams()
L = P.speed * P.step
GRID = Grid((0.0, 0.0, 0.0), (800.0, 800.0, 800.0), 100.0)
TABLE1 = [
    ((30, 108, 104), 16),
    ((52, 100, 40), 12),
    ((564, 456, 345), 10),
    ((324, 675, 456), 26),
    ((630, 110, 650), 16),
]


def d(alpha: float, gamma: float) -> np.ndarray:
    return np.array(from_angles(alpha, gamma))


def angles(v: np.ndarray) -> tuple[float, float]:
    t = tuple(float(x) for x in v)
    return azimuth(t), elevation(t)


def obstacle_map(spheres) -> ObstacleMap:
    om = ObstacleMap()
    om.add_contacts(
        [Contact(np.array(c, dtype=float), 1.0, ContactKind.OBSTACLE, float(r)) for c, r in spheres]
    )
    return om


def fly(planner, om, start, goal, max_steps, heading=None, check=None):
    """Fly until the (effective) goal is reached or max_steps; returns (position, heading, steps).

    ``check(p, q, h)`` runs on every step.
    """
    p = np.asarray(start, dtype=float)
    h = None if heading is None else np.asarray(heading, dtype=float)
    for n in range(max_steps):
        if n and planner.reached(p, planner.effective_goal):
            return p, h, n
        q = planner.step(p, h, goal, om)
        if check is not None:
            check(p, q, h)
        if np.hypot(*(q - p)[:2]) > 1e-3 or (h is None and np.linalg.norm(q - p) > 1e-9):
            h = q - p  # a purely vertical move keeps the heading, as the searcher's does
        p = q
    return p, h, max_steps


def safe_check(om):
    """Per-step hard guarantees: inside the area, step <= L, safety spheres, turn limits."""

    def check(p, q, h):
        assert GRID.contains(q)
        assert np.linalg.norm(q - p) <= L + 1e-9
        centres, radii = om.obstacles
        if len(radii):
            dq = np.linalg.norm(centres - q, axis=1)
            dp = np.linalg.norm(centres - p, axis=1)
            bad = dq < radii + P.safety_margin
            assert np.all(dp[bad] < radii[bad] + P.safety_margin), "entered a safety sphere"
            assert np.all(dq[bad] > dp[bad]), "clearance did not increase inside a safety sphere"

    return check


# -- turn limits, Eq. 29-32 -----------------------------------------------------------------


@pytest.mark.parametrize("turn", [29.0, 30.0])
def test_direct_turn_up_to_30_degrees(turn):
    out = limit_direction(d(0, 0), d(turn, 0), P)
    assert np.allclose(out, d(turn, 0))
    assert turn_ok(d(0, 0), out, P)


def test_31_degree_turn_steps_10_degrees_in_azimuth():
    out = limit_direction(d(0, 0), d(31, 0), P)
    assert angles(out) == pytest.approx((10.0, 0.0), abs=1e-9)
    assert not turn_ok(d(0, 0), d(31, 0), P)


def test_azimuth_turn_goes_the_short_way_across_180():
    out = limit_direction(d(170, 0), d(-100, 0), P)  # 90 deg to the left, through 180
    assert angles(out)[0] == pytest.approx(180.0, abs=1e-9) or angles(out)[0] == pytest.approx(
        -180.0, abs=1e-9
    )


def test_elevation_steps_5_degrees_and_remaining_small_angles():
    # theta = 45 deg from elevation alone: one 5 deg elevation step, no azimuth change
    out = limit_direction(d(0, -20), d(0, 25), P)
    assert angles(out) == pytest.approx((0.0, -15.0), abs=1e-9)
    # large turn in both: 10 deg azimuth and 5 deg elevation
    out = limit_direction(d(0, 0), d(90, 20), P)
    assert angles(out) == pytest.approx((10.0, 5.0), abs=1e-9)
    # remaining small angles are turned completely ("|a2 - a1| / 10" rows)
    out = limit_direction(d(0, 0), d(90, 3), P)
    assert angles(out) == pytest.approx((10.0, 3.0), abs=1e-9)
    out = limit_direction(d(0, -28), d(7, 28), P)
    assert angles(out) == pytest.approx((7.0, -23.0), abs=1e-9)


@pytest.mark.parametrize("prev", [None, (1, 0, 0), (0, 1, 0.2), (0, 0, 1)])
def test_45_degree_climb_becomes_a_vertical_move(prev):
    up = limit_direction(prev, d(40, 45), P)
    assert np.allclose(up, (0, 0, -1))
    down = limit_direction(prev, d(200, -60), P)
    assert np.allclose(down, (0, 0, 1))
    assert turn_ok(prev, up, P) and turn_ok(prev, down, P)


def test_climb_limit_in_turn_ok():
    assert turn_ok(d(0, 0), d(0, 30), P)
    assert not turn_ok(d(0, 0), d(0, 31), P)
    assert not turn_ok(None, d(0, -45), P)
    assert turn_ok(d(0, 20), (0, 0, -1), P)
    # after a vertical move any azimuth is allowed, within the climb limit
    assert turn_ok((0, 0, 1), d(135, -30), P)
    assert not turn_ok((0, 0, 1), d(135, -40), P)
    # one Eq. 30-32 step but no more (with a direct-turn cone narrower than the step box)
    narrow = PlannerParams(direct_turn=5.0)
    assert turn_ok(d(0, 0), d(10, 5), narrow) and turn_ok(d(0, 0), d(-10, -5), narrow)
    assert not turn_ok(d(0, 0), d(11, 0), narrow) and not turn_ok(d(0, 0), d(0, 6), narrow)
    assert np.allclose(limit_direction(d(0, 0), d(40, 20), narrow), d(10, 5))
    assert not turn_ok(d(0, 20), d(-90, -20), P)


def test_turn_limit_input_errors():
    with pytest.raises(ValueError):
        limit_direction(d(0, 0), (0, 0, 0), P)
    with pytest.raises(ValueError):
        limit_direction((math.nan, 0, 0), d(0, 0), P)
    with pytest.raises(ValueError):
        turn_ok(d(0, 0), (1, 2), P)


unit_vectors = st.tuples(
    st.floats(-180, 180), st.floats(-90, 90)
).map(lambda ag: d(*ag))
band_vectors = st.tuples(st.floats(-180, 180), st.floats(-30, 30)).map(lambda ag: d(*ag))


@settings(max_examples=300, deadline=None)
@given(unit_vectors, unit_vectors)
def test_limit_direction_is_unit_and_turn_ok(prev, wanted):
    out = limit_direction(prev, wanted, P)
    assert np.linalg.norm(out) == pytest.approx(1.0)
    assert turn_ok(prev, out, P)


@settings(max_examples=200, deadline=None)
@given(band_vectors, band_vectors)
def test_repeated_limited_turns_reach_the_wanted_direction(prev, wanted):
    # 180 deg at 10 deg a step, the last 30 deg direct: at most 16 steps
    v = prev
    for _ in range(16):
        v = limit_direction(v, wanted, P)
    assert np.allclose(v, wanted, atol=1e-9)


# -- APF, Eq. 33-35 -------------------------------------------------------------------------


def test_attraction_eq_33_34():
    p, g = (1.0, 2.0, 3.0), (4.0, 6.0, 3.0)
    k = 2.5
    assert attraction_potential(p, g, k) == pytest.approx(0.5 * k * 25.0)
    f = attraction_force(p, g, k)
    assert np.allclose(f, (7.5, 10.0, 0.0))
    assert np.linalg.norm(f) == pytest.approx(k * 5.0)


def test_repulsion_eq_35_values():
    c, r = (100.0, 100.0, 100.0), 16.0
    pos = (100.0 + 16.0 + 5.0 + 10.0, 100.0, 100.0)  # rho = 10 m beyond the safety surface
    assert surface_distance(pos, c, r, P.safety_margin) == pytest.approx(10.0)
    expected = 0.5 * 16.0**1.3 * 1e5 * (1 / 10 - 1 / 30) ** 2
    assert repulsion_potential(pos, c, r, P) == pytest.approx(expected)
    f = repulsion_force(pos, c, r, P)
    assert f[0] == pytest.approx(16.0**1.3 * 1e5 * (1 / 10 - 1 / 30) / 100)
    assert f[1] == 0.0 and f[2] == 0.0
    far = (100.0 + 16.0 + 5.0 + 30.5, 100.0, 100.0)
    assert repulsion_potential(far, c, r, P) == 0.0
    assert np.all(repulsion_force(far, c, r, P) == 0.0)
    edge = (100.0 + 16.0 + 5.0 + 30.0 - 1e-9, 100.0, 100.0)
    assert repulsion_potential(edge, c, r, P) == pytest.approx(0.0, abs=1e-6)  # continuous
    # a bigger obstacle repels more at the same rho (r^1.3)
    pos2 = (100.0 + 32.0 + 5.0 + 10.0, 100.0, 100.0)
    assert repulsion_potential(pos2, c, 32.0, P) == pytest.approx(expected * 2.0**1.3)


def test_repulsion_inside_the_safety_sphere_is_finite_and_outward():
    c = (0.0, 0.0, 0.0)
    f = repulsion_force((3.0, 0.0, 0.0), c, 10.0, P)
    assert np.isfinite(f).all() and f[0] > 0
    f0 = repulsion_force(c, c, 10.0, P)
    assert f0[2] < 0 and f0[0] == 0 and f0[1] == 0
    with pytest.raises(ValueError):
        repulsion_force((3.0, 0.0, 0.0), c, -1.0, P)


@settings(max_examples=100, deadline=None)
@given(
    st.floats(0.5, 25.0), st.floats(1.0, 30.0), unit_vectors, st.floats(0.0, 40.0)
)
def test_repulsion_force_is_minus_the_gradient(rho, r, u, k):
    c = np.array([10.0, 20.0, 30.0])
    pos = c + u * (r + P.safety_margin + rho)
    params = PlannerParams(k_rep=1.0 + k)
    h = 1e-5
    grad = np.array(
        [
            (
                repulsion_potential(pos + h * e, c, r, params)
                - repulsion_potential(pos - h * e, c, r, params)
            )
            / (2 * h)
            for e in np.eye(3)
        ]
    )
    f = repulsion_force(pos, c, r, params)
    assert np.allclose(f, -grad, rtol=1e-4, atol=1e-6 * (1 + np.abs(f).max()))


def test_total_force_sums_attraction_and_repulsions():
    om = obstacle_map(TABLE1)
    pos, goal = (40.0, 80.0, 70.0), (500.0, 500.0, 500.0)
    expected = attraction_force(pos, goal, P.k_att) + sum(
        repulsion_force(pos, c, r, P) for c, r in zip(*om.obstacles, strict=True)
    )
    assert np.allclose(total_force(pos, goal, om.obstacles, P), expected)
    with pytest.raises(ValueError):
        total_force(pos, goal, (np.zeros((2, 3)), np.ones(3)), P)


# -- obstacle map ---------------------------------------------------------------------------


def test_obstacle_map_merges_and_ignores_targets():
    om = ObstacleMap()
    assert om.clearance((0, 0, 0)) == math.inf and not om.blocks((0, 0, 0), 5.0)
    used = om.add_contacts(
        [
            Contact(np.array([100.0, 0, 0]), 2.0, ContactKind.OBSTACLE, 10.0),
            Contact(np.array([0.0, 0, 0]), 2.0, ContactKind.TARGET, 50.0),
            Contact(np.array([104.0, 0, 0]), 2.0, ContactKind.OBSTACLE, 12.0),  # same one
            Contact(np.array([130.0, 0, 0]), 2.0, ContactKind.OBSTACLE, 5.0),  # 28 > 12 + 5: new
        ]
    )
    assert used == 3 and len(om) == 2
    centres, radii = om.obstacles
    assert np.allclose(centres, [[102.0, 0, 0], [130.0, 0, 0]])
    assert np.allclose(radii, [12.0, 5.0])
    assert om.sightings == (2, 1)
    assert om.clearance((102.0, 20.0, 0.0)) == pytest.approx(8.0)
    assert om.blocks((102.0, 16.0, 0.0), 5.0) and not om.blocks((102.0, 18.0, 0.0), 5.0)
    # the nearest of two touching obstacles takes the sighting
    om.add_contacts([Contact(np.array([125.0, 0, 0]), 2.0, ContactKind.OBSTACLE, 12.0)])
    assert om.sightings == (2, 2)


def test_obstacle_map_bad_contact_leaves_map_unchanged():
    om = obstacle_map([((0, 0, 0), 5)])
    before = om.spheres
    with pytest.raises(ValueError):
        om.add_contacts(
            [
                Contact(np.array([50.0, 0, 0]), 1.0, ContactKind.OBSTACLE, 3.0),
                Contact(np.array([60.0, 0, 0]), 1.0, ContactKind.OBSTACLE, -1.0),
            ]
        )
    with pytest.raises(ValueError):
        om.add_contacts([Contact(np.array([math.inf, 0, 0]), 1.0, ContactKind.OBSTACLE, 3.0)])
    assert om.spheres == before


# -- planner --------------------------------------------------------------------------------


def test_step_length_and_exact_goal():
    pl = Planner(P, GRID)
    om = ObstacleMap()
    q = pl.step((100, 100, 100), None, (400, 100, 100), om)
    assert np.allclose(q, (102, 100, 100))
    q = pl.step((100, 100, 100), (1, 0, 0), (101.5, 100, 100), om)
    assert np.allclose(q, (101.5, 100, 100))
    assert pl.reached(q, (101.5, 100, 100)) and not pl.reached((100, 100, 100), (110, 100, 100))


@pytest.mark.parametrize("dz", [-12.0, 0.0, 7.0])
def test_goals_near_and_behind_are_reached_without_orbiting(dz):
    """Goals inside the turning circle (11.5 m) would be orbited for ever by a plain limited turn."""
    om = ObstacleMap()
    worst = 0
    for x in np.linspace(-25, 25, 11):
        for y in np.linspace(-25, 25, 11):
            pl = Planner(P, GRID)
            goal = (400 + x, 400 + y, 400 + dz)
            _, _, n = fly(pl, om, (400, 400, 400), goal, 120, heading=(1, 0, 0))
            worst = max(worst, n)
    assert worst < 120


def test_planner_input_errors():
    pl = Planner(P, GRID)
    om = ObstacleMap()
    with pytest.raises(ValueError):
        pl.step((-1, 0, 0), None, (10, 10, 10), om)
    with pytest.raises(ValueError):
        pl.step((1, 1, 1), None, (math.nan, 10, 10), om)
    with pytest.raises(ValueError):
        pl.step((1, 1, 1), (0, 0, 0), (10, 10, 10), om)


@pytest.mark.parametrize(
    "start,heading",
    [((0, 0, 0), (-1, 0, 0)), ((0, 0, 0), (0, -1, -0.5)), ((800, 800, 800), (1, 1, 0)),
     ((800, 400, 0), (1, 0, 0)), ((400, 400, 800), (0, 0, 1))],
)
def test_heading_at_a_face_stays_inside(start, heading):
    pl = Planner(P, GRID)
    om = obstacle_map([((20, 20, 20), 5)])
    fly(pl, om, start, (400, 400, 400), 50, heading=heading, check=safe_check(om))


sphere_st = st.tuples(
    st.tuples(st.floats(50, 350), st.floats(50, 350), st.floats(50, 350)), st.floats(0.0, 30.0)
)


@settings(max_examples=50, deadline=None)
@given(st.lists(sphere_st, min_size=0, max_size=4),
       st.lists(st.tuples(st.floats(0, 400), st.floats(0, 400), st.floats(0, 400)), min_size=1,
                max_size=20),
       st.floats(0.0, 10.0))
def test_safety_sphere_query_one_point_and_many(spheres, points, margin):
    """One inside-a-safety-sphere rule: strictly closer than radius + margin to the centre."""
    om = obstacle_map(spheres)
    P = np.array(points)
    many = om.blocked(P, margin)
    assert many.tolist() == [om.blocks(p, margin) for p in P]
    for p, hit in zip(P, many, strict=True):
        inside = om.containing(p, margin)
        assert bool(inside) == hit
        assert all(np.linalg.norm(p - np.array(s[:3])) < s[3] + margin for s in inside)


def test_safety_sphere_surface_is_outside():
    om = obstacle_map([((100, 100, 100), 10)])
    assert om.containing((100, 114.9, 100), 5.0) == [(100.0, 100.0, 100.0, 10.0)]
    assert om.containing((100, 115.0, 100), 5.0) == [] and not om.blocks((100, 115, 100), 5.0)
    assert om.blocked(np.array([[100, 114.9, 100], [100, 115, 100]]), 5.0).tolist() == [True, False]
    assert not ObstacleMap().blocked(np.zeros((3, 3)), 5.0).any()
    with pytest.raises(ValueError):
        om.blocked(np.zeros((2, 3)), -1.0)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(sphere_st, min_size=0, max_size=5),
    st.tuples(st.floats(0, 400), st.floats(0, 400), st.floats(0, 400)),
    st.tuples(st.floats(0, 400), st.floats(0, 400), st.floats(0, 400)),
    st.one_of(st.none(), unit_vectors),
)
def test_hard_guarantees_over_random_layouts(spheres, start, goal, heading):
    grid = Grid((0.0, 0.0, 0.0), (400.0, 400.0, 400.0), 100.0)
    pl = Planner(P, grid)
    om = obstacle_map(spheres)
    p = np.array(start)
    h = heading
    for _ in range(80):
        q = pl.step(p, h, goal, om)
        assert grid.contains(q)
        assert np.linalg.norm(q - p) <= L + 1e-9
        for (c, r) in zip(*om.obstacles, strict=True):
            R = r + P.safety_margin
            dq, dp = np.linalg.norm(q - c), np.linalg.norm(p - c)
            if dq < R:
                assert dp < R and dq > dp
        if np.linalg.norm(q - p) > 1e-9:
            ok = turn_ok(h, q - p, P)
            if not ok:
                assert pl.turn_violations > 0
            h = q - p
        p = q


def test_obstacle_discovered_late_increases_clearance():
    pl = Planner(P, GRID)
    om = obstacle_map([((200, 203, 200), 10)])  # vehicle at 3 m from the centre
    p, h = np.array([200.0, 200, 200]), np.array([0.0, 1, 0])
    last = om.clearance(p)
    for _ in range(20):
        q = pl.step(p, h, (200, 600, 200), om)
        assert om.clearance(q) > last or om.clearance(q) >= P.safety_margin
        last = om.clearance(q)
        h, p = q - p, q
    assert om.clearance(p) >= P.safety_margin


@settings(max_examples=25, deadline=None)
@given(
    st.floats(5.0, 40.0),
    unit_vectors,
    st.floats(30.0, 300.0),
    st.floats(20.0, 150.0),
    st.one_of(st.none(), unit_vectors),
    st.floats(-3.0, 3.0),
)
def test_goal_behind_a_sphere_is_reached(r, u, before, after, heading, jitter):
    """Start, sphere centre and goal on one line (the APF local minimum), from random starts."""
    c = np.array([400.0, 400.0, 400.0])
    u = np.asarray(u)
    perp = np.cross(u, [0.3, 0.5, 0.8])
    perp = perp / np.linalg.norm(perp)
    start = GRID.clamp(c - u * (r + P.safety_margin + before) + jitter * perp)
    goal = GRID.clamp(c + u * (r + P.safety_margin + after))
    om = obstacle_map([(c, r)])
    pl = Planner(P, GRID)
    budget = int(np.linalg.norm(goal - start) / L * 3 + 200)
    p, _, n = fly(pl, om, start, goal, budget, heading=heading, check=safe_check(om))
    assert n < budget, f"stalled at {p}"


def test_goal_inside_a_safety_radius_stops_at_the_closest_safe_point():
    om = obstacle_map([((400, 400, 400), 20)])
    pl = Planner(P, GRID)
    goal = (400.0, 410.0, 400.0)  # inside the obstacle itself
    p = np.array([400.0, 100.0, 400.0])
    h = None
    safe_point = np.array([400.0, 400.0 + 25.0, 400.0])
    for _ in range(600):
        q = pl.step(p, h, goal, om)
        safe_check(om)(p, q, h)
        if np.linalg.norm(q - p) > 1e-9:
            h = q - p
        p = q
        if np.allclose(p, safe_point, atol=1e-4):
            break
    assert pl.unreachable
    assert np.allclose(p, safe_point, atol=1e-4)


def test_goal_between_two_obstacles_is_reached():
    om = obstacle_map([((400, 380, 400), 12), ((400, 420, 400), 12)])
    pl = Planner(P, GRID)
    goal = (400.0, 400.0, 400.0)  # 8 m gap between the safety spheres' surfaces? 40-34 = 6 m
    start = (200.0, 400.0, 400.0)
    p, _, n = fly(pl, om, start, goal, int(200 / L * 3 + 200), check=safe_check(om))
    assert pl.reached(p, goal) and not pl.unreachable


def test_table1_obstacles_never_entered():
    """Section 7.1: Table 1 obstacles, 800 m cube, start (0, 0, 0), a tour of far goals."""
    om = obstacle_map(TABLE1)
    pl = Planner(P, GRID)
    goals = [(50, 120, 70), (700, 700, 700), (564, 456, 330), (324, 675, 500), (630, 110, 620),
             (40, 110, 110), (0, 0, 0), (750, 50, 750)]
    p, h = np.zeros(3), None
    check = safe_check(om)

    def tracking(p, q, hh):
        check(p, q, hh)
        assert om.clearance(q) >= P.safety_margin - 1e-9

    for g in goals:
        start = p
        budget = int(np.linalg.norm(np.asarray(g) - start) / L * 3 + 200)
        p, h, n = fly(pl, om, p, g, budget, heading=h, check=tracking)
        assert n < budget, f"goal {g} not reached, stuck at {p}"
    assert pl.turn_violations == 0 and pl.holds == 0


def test_reset_clears_escape_state():
    om = obstacle_map([((400, 400, 400), 20)])
    pl = Planner(P, GRID)
    pl.step((400, 100, 400), None, (400, 410, 400), om)
    assert pl.unreachable
    pl.reset()
    assert not pl.unreachable and not pl.escaping


def fly_keeping_heading(planner, om, p, h, goal, max_steps):
    """As the searcher flies: a purely vertical move keeps the heading. Returns (p, h, steps)."""
    for n in range(max_steps):
        if planner.reached(p, goal):
            return p, h, n
        q = planner.step(p, h, goal, om)
        assert GRID.contains(q)
        assert turn_ok(h, q - p, P)
        move = q - p
        if np.hypot(move[0], move[1]) > 1e-9:
            h = move
        p = q
    return p, h, max_steps


@pytest.mark.parametrize("face", ["north", "east", "south", "west", "corner"])
@pytest.mark.parametrize("approach", [0.0, 20.0, 60.0])
@pytest.mark.parametrize("dz", [0.0, -40.0])
def test_goal_behind_after_running_at_a_wall_is_reached(face, approach, dz):
    """Regression: a vehicle that ran at a wall could end where every turn-limited
    horizontal move left the area, and then only climbed and dived there (Table 3
    trials stalled for 40,000 steps at an east face)."""
    wall = {"north": (800, 400), "east": (400, 800), "south": (0, 400), "west": (400, 0),
            "corner": (800, 800)}[face]
    inward = np.array([400.0, 400.0]) - wall
    inward /= np.linalg.norm(inward)
    a = math.radians(approach)
    out = -np.array([inward[0] * math.cos(a) - inward[1] * math.sin(a),
                     inward[0] * math.sin(a) + inward[1] * math.cos(a)])
    start = np.array([*np.clip(np.array(wall) - 120 * out, 0.0, 800.0), 300.0])
    goal1 = np.array([*np.clip(start[:2] + 200 * out, 0.0, 800.0), 300.0])
    pl = Planner(P, GRID)
    om = ObstacleMap()
    p, h, n = fly_keeping_heading(pl, om, start, np.array([*out, 0.0]), goal1, 200)
    assert n < 200
    # the goal is now behind, slightly to one side
    goal2 = np.array([*(p[:2] + 50 * inward + 10 * out[::-1]), p[2] + dz])
    goal2 = np.clip(goal2, 0.0, 800.0)
    _, _, n = fly_keeping_heading(pl, om, p, h, goal2, 300)
    assert n < 300


def test_climbing_at_a_wall_turns_away_instead_of_climbing_and_diving():
    """Regression (Table 3, paper seed 39): 5 mm from the west wall, climbing 24 deg and
    heading 15 deg into it, the state was roomy but no turn-limited horizontal move was,
    and the safety step chose vertical moves for ever."""
    pl = Planner(P, GRID)
    p = np.array([513.2584621540348, 0.004932330816276642, 750.0960884544363])
    h = np.array([0.8803962223204006, -0.2321847927371, -0.41351265246132174])
    goal = np.array([650.0, 150.0, 750.0])
    q = pl.step(p, h, goal, ObstacleMap())
    assert np.hypot(*(q - p)[:2]) > 1.0
    _, _, n = fly_keeping_heading(pl, ObstacleMap(), p, h, goal, 300)
    assert n < 300


def test_result_is_exactly_inside_the_area():
    """Regression: a move along the surface came out at z = -4e-17 and the vehicle's fence
    rejected it as outside the area (the companion then re-sent it for ever)."""
    pl = Planner(P, GRID)
    p, h = np.zeros(3), np.array([1.0, 0.0, 0.0])
    for _ in range(40):
        q = pl.step(p, h, (50.0, 50.0, 50.0), ObstacleMap())
        assert np.all(q >= GRID.lo) and np.all(q <= GRID.hi)
        if np.linalg.norm(q - p) > 1e-9:
            h = q - p
        p = q


def test_facing_a_wall_head_on_turns_on_the_spot_instead_of_climbing_and_diving():
    """Regression (a real-time resumed mission on missions/small): a lagging link let the
    vehicle drift 0.5 m out of the west face and back, heading straight out of the area. No
    turn-limited horizontal move stayed inside, and the safety step climbed and dived there
    for the remaining 5,800 steps."""
    grid = Grid((0.0, 0.0, 0.0), (300.0, 300.0, 300.0), 100.0)
    pl = Planner(P, grid)
    p = np.array([5.27912855, 3.81186874e-05, 74.3863907])
    h = np.array([-0.0359931, -0.97443315, 0.22177588])
    goal = np.array([50.0, 20.0, 75.0])
    q = pl.step(p, h, goal, ObstacleMap())
    assert grid.contains(q) and np.hypot(*(q - p)[:2]) > 1.0 and pl.turn_violations == 1
    for _ in range(100):
        if np.hypot(*(q - p)[:2]) > 1e-9:
            h = q - p
        p = q
        if pl.reached(p, goal):
            break
        q = pl.step(p, h, goal, ObstacleMap())
        assert grid.contains(q)
    assert pl.reached(p, goal) and pl.turn_violations == 1


@pytest.mark.parametrize("heading,jitter", [((0, 0, 1), 0.0), ((0, 0, 1), 0.5), ((-1, -1, 0), 0.5)])
def test_a_blocked_climb_turns_on_the_spot_instead_of_climbing_and_diving(heading, jitter):
    """Regression (Table 3 seed 1 on a 32-lane layout): approaching a target behind a Table 1
    obstacle, the wanted climb was steeper than the climb limit, so a vertical move up; the
    sphere blocked it, every turn-limited horizontal move headed into the sphere, and the safety
    step dived. The vehicle climbed and dived 2 m for 32,000 steps; the suspect's position,
    tracked anew every step (``jitter``), also kept the stall detector from ever firing."""
    om = obstacle_map([((564, 456, 345), 10)])
    goal = np.array([556.7, 440.9, 332.0])
    rng = np.random.default_rng(0)
    pl, p, h = Planner(P, GRID), np.array([577.4, 464.6, 354.4]), np.array(heading, float)
    for _ in range(100):
        if np.linalg.norm(p - goal) <= 8.0:  # the camera's confirmation reach
            break
        q = pl.step(p, h, goal + rng.normal(0.0, jitter, 3), om)
        assert not om.containing(tuple(q), P.safety_margin)
        if np.hypot(*(q - p)[:2]) > 1e-3:
            h = q - p
        p = q
    assert np.linalg.norm(p - goal) <= 8.0


def test_between_a_sphere_above_and_one_below_facing_away_the_vehicle_turns_and_goes():
    """Found in a lane pattern's mission (the prior benchmark, tightlanes, seed 28): the sonar's
    estimates of Table 1's Obj1 and Obj2, the vehicle between them heading away from its goal.
    The force flipped between steep climb and dive, each a pure vertical move that keeps the
    heading, and escape mode ended at once because the straight line to the goal was clear: it
    climbed and dived 2 m for 60,000 steps. Escape now lasts until a step's progress is made."""
    om = obstacle_map([((51.98, 99.91, 39.85), 14.92), ((29.83, 107.83, 104.21), 19.16)])
    start, goal = (47.31, 98.95, 71.44), (61.34, 780.0, 66.67)
    pl = Planner(P, GRID)
    budget = int(np.linalg.norm(np.subtract(goal, start)) / L * 1.5)
    p, _, n = fly(pl, om, start, goal, budget, heading=(-0.9057, 0.4152, -0.0856),
                  check=safe_check(om))
    assert n < budget, f"stuck at {p}"
