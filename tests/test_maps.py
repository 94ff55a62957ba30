"""Perception maps (section 3, Eq. 11-24): equations by hand, properties, trap checks."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.config import (
    AreaParams,
    AttractionParams,
    MissionConfig,
    ProbabilityParams,
    RevisitParams,
    SonarParams,
    StatusParams,
)
from companion.geometry import NEIGHBOUR_OFFSETS, Grid, SampleLattice, View
from companion.maps.attraction import (
    AttractionMap,
    corner_index,
    diffuse_source,
    select_source,
    source_cells,
)
from companion.maps.diffusion import neighbour_sum, neighbour_weights, shunting_step
from companion.maps.perception import PerceptionMaps
from companion.maps.probability import (
    ProbabilityMap,
    bayes_detect,
    bayes_miss,
    cell_q,
    p_max,
    p_of_q,
    q_of_p,
    revisit_lower_bound,
    uncertainty,
    update_detect,
    update_miss,
)
from companion.maps.revisit import RevisitMap
from companion.maps.status import StatusMap
from companion.observations import Contact, ContactKind, Scan
from companion.sonar_model import SonarModel

PD, PF = 0.9, 0.1
GRID = Grid((0.0, 0.0, 0.0), (800.0, 800.0, 800.0), 100.0)
SONAR = SonarModel.from_config(MissionConfig())  # GRID, 25 m sample spacing, R = 100 m


def maps(cell: float = 100.0, spacing: float = 25.0, **tables) -> PerceptionMaps:
    area = AreaParams(cell=cell)
    sonar = SonarParams(sample_spacing=spacing)
    return PerceptionMaps(MissionConfig(area=area, sonar=sonar, **tables))


def scan(pos, contacts=()) -> Scan:
    return Scan.of(0.0, np.asarray(pos, dtype=float), 100.0,
                   tuple(Contact(np.asarray(c, dtype=float), 2.0) for c in contacts))


def one_cell_view(cell: int, samples) -> View:
    s = np.asarray(samples, dtype=np.int64)
    return View(cells=np.full(s.size, cell, dtype=np.int64), samples=s, points=np.zeros((s.size, 3)))


# --- pure functions, Eq. 11-18, 22 -------------------------------------------------------------


def test_hand_values():
    assert q_of_p(0.5) == 0.0
    assert q_of_p(0.1) == pytest.approx(math.log(9.0))
    assert q_of_p(0.0) == math.inf and q_of_p(1.0) == -math.inf
    assert p_of_q(-math.inf) == 1.0 and p_of_q(math.inf) == 0.0 and p_of_q(2000.0) == 0.0
    # Eq. 16/17: ln(1/9) and ln 9 with pd = 0.9, pf = 0.1
    assert update_detect(0.0, PD, PF) == pytest.approx(-2.1972245773)
    assert update_miss(0.0, PD, PF) == pytest.approx(2.1972245773)
    # Eq. 11/12 from 0.5: 0.45/0.5 = 0.9 and 0.05/0.5 = 0.1
    assert bayes_detect(0.5, PD, PF) == pytest.approx(0.9)
    assert bayes_miss(0.5, PD, PF) == pytest.approx(0.1)
    assert p_max(PD, PF) == pytest.approx(0.9)
    assert uncertainty(q_of_p(0.5), 1.0) == 1.0
    # Eq. 18 at p = 0.1: exp(-ln 9) = 1/9
    assert uncertainty(q_of_p(0.1), 1.0) == pytest.approx(1.0 / 9.0)
    # Eq. 22: inner 0.1/(0.1+0.9) = 0.1; outer 0.01/(0.01 + 0.9*0.9) = 1/82
    assert revisit_lower_bound(PD, PF) == pytest.approx(1.0 / 82.0)
    assert revisit_lower_bound(0.8, 0.2) == pytest.approx(0.04 / (0.04 + 0.64))


@pytest.mark.parametrize("bad", [
    lambda: q_of_p(1.5), lambda: q_of_p(-0.1), lambda: p_of_q(math.nan),
    lambda: bayes_miss(0.5, 0.4, 0.1), lambda: p_max(0.9, 0.6), lambda: uncertainty(0.0, 0.0),
])
def test_pure_functions_reject_bad_input(bad):
    with pytest.raises(ValueError):
        bad()


@given(st.floats(1e-6, 1 - 1e-6), st.floats(0.51, 0.99), st.floats(0.01, 0.49))
def test_log_odds_agree_with_bayes(p, pd, pf):
    q = q_of_p(p)
    assert p_of_q(q) == pytest.approx(p, rel=1e-9, abs=1e-12)
    assert p_of_q(update_detect(q, pd, pf)) == pytest.approx(bayes_detect(p, pd, pf), abs=1e-9)
    assert p_of_q(update_miss(q, pd, pf)) == pytest.approx(bayes_miss(p, pd, pf), abs=1e-9)


def test_cell_q_mixture_by_hand():
    # half the points at ln 9, half at 0: mean likelihood ratio (9 + 1)/2 = 5 -> Q = -ln 5
    L = np.array([[math.log(9.0), 0.0], [-5000.0, -5000.0]])
    q = cell_q(L, 0.0)
    assert q[0] == pytest.approx(-math.log(5.0))
    assert q[1] == pytest.approx(5000.0)  # no underflow to ln 0


# --- probability map -----------------------------------------------------------------------------


FACES = np.array([(0, 0, 0), (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1)])


def literal_run(seq):
    """The paper's Eq. 16/17 per cell centre, bounded by Eq. 14."""
    q = np.zeros(GRID.n_cells)
    centres = GRID.centre(GRID.unflat(np.arange(GRID.n_cells)))
    q_floor = q_of_p(p_max(PD, PF))
    for pos, contacts in seq:
        seen = np.flatnonzero(((centres - pos) ** 2).sum(axis=1) <= 100.0**2)
        hit = {GRID.flat(GRID.index_of(c)) for c in contacts}
        for a in seen:
            q[a] = update_detect(q[a], PD, PF) if a in hit else update_miss(q[a], PD, PF)
            q[a] = max(q[a], q_floor)
    return q


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 7), st.integers(0, 7), st.integers(0, 7),
                          st.integers(0, 8)), min_size=1, max_size=12))
def test_one_point_per_cell_is_the_paper_literal_update(moves):
    m = maps(spacing=100.0)
    assert m.lattice.per_cell == 1
    seq = []
    for a, b, c, hit in moves:
        pos = GRID.centre((a, b, c))
        nb = GRID.centre(np.clip(np.array([a, b, c]) + FACES[hit % 6], 0, 7))
        contacts = [nb + 10.0] if hit < 6 else []
        seq.append((pos, contacts))
        m.observe(scan(pos, contacts), len(seq))
    np.testing.assert_allclose(m.q, literal_run(seq), atol=1e-9)


def test_map_applies_eq_16_17_functions():
    """With one point per cell, a fully seen cell's Q moves exactly as update_miss says."""
    m = maps(spacing=100.0)
    pos = GRID.centre((3, 3, 3))
    a = GRID.flat((3, 3, 3))
    q = 0.0
    for step in range(3):
        m.observe(scan(pos), step)
        q = update_miss(q, PD, PF)
        assert m.q[a] == q
    pm = m.probability
    assert (pm.l_hit, pm.l_miss) == (-update_detect(0.0, PD, PF), -update_miss(0.0, PD, PF))


def test_partly_seen_cell_keeps_its_uncertainty():
    pm = ProbabilityMap(SONAR, ProbabilityParams())
    for _ in range(40):
        pm.update(one_cell_view(10, range(32)), np.empty(0, dtype=np.int64))  # half seen
        pm.update(one_cell_view(20, range(64)), np.empty(0, dtype=np.int64))  # fully seen
    # half seen: lambda -> ln(1/2), Q -> ln 2, mu -> 1/2, p -> 1/3
    assert pm.mu[10] >= 0.4 and pm.mu[10] == pytest.approx(0.5, abs=1e-6)
    assert pm.p[10] == pytest.approx(1.0 / 3.0, abs=1e-6)
    assert pm.mu[20] < 1e-12
    assert pm.is_empty(20) and not pm.is_empty(10)


def test_partly_seen_cells_through_the_sonar_geometry():
    m = maps()
    pos = np.array([350.0, 350.0, 350.0])
    for step in range(30):
        m.observe(scan(pos), step)
    frac = m.seen_fraction
    inview = np.flatnonzero(frac > 0)
    # Q = -ln(1 - f) per cell with p0 = 0.5, so mu = 1 - f after many misses
    np.testing.assert_allclose(m.mu[inview], 1.0 - frac[inview], atol=1e-9)
    assert (frac[inview] < 1).any()


def test_detection_bounded_by_p_max_then_confirm_and_reject():
    m = maps(spacing=100.0)
    pos = GRID.centre((3, 3, 3))
    target = GRID.centre((3, 3, 4))
    a = GRID.flat((3, 3, 4))
    m.observe(scan(pos, [target]), 0)
    assert m.p[a] == pytest.approx(0.9)
    m.observe(scan(pos, [target]), 1)
    assert m.p[a] == pytest.approx(0.9)  # Eq. 14: never above p_max
    # Eq. 13 read as one more miss: Eq. 12 from 0.9 gives 0.5
    m.reject(a)
    assert m.p[a] == pytest.approx(0.5)
    m.reject(a)
    assert m.p[a] == pytest.approx(0.1)
    total = m.total_uncertainty
    m.confirm(a)
    assert (m.p[a], m.q[a], m.mu[a]) == (1.0, -math.inf, 0.0)
    assert m.total_uncertainty == pytest.approx(total - 1.0 / 9.0)
    m.observe(scan(pos), 2)
    assert m.p[a] == 1.0 and m.mu[a] == 0.0
    with pytest.raises(ValueError):
        m.reject(a)
    with pytest.raises(ValueError):
        m.confirm(GRID.n_cells)


def test_contact_out_of_view_is_attributed_to_nothing():
    m = maps(spacing=100.0)
    far = GRID.flat((7, 7, 7))
    m.observe(scan(GRID.centre((0, 0, 0)), [GRID.centre((7, 7, 7)), [-50.0, 0.0, 0.0]]), 0)
    assert m.p[far] == 0.5
    assert m.p[GRID.flat((0, 0, 0))] == pytest.approx(0.1)


@pytest.mark.parametrize("bad", [
    scan([math.nan, 0.0, 0.0]),
    scan([10.0, 10.0, 10.0], [[math.inf, 0.0, 0.0]]),
    Scan(time=0.0, position=np.zeros(3), range=-1.0),
    Scan(time=0.0, position=np.zeros(2), range=100.0),
])
def test_bad_scan_changes_nothing(bad):
    m = maps()
    m.observe(scan([200.0, 200.0, 200.0]), 0)
    before = (m.p.copy(), m.status.seen.copy(), m.total_uncertainty)
    with pytest.raises(ValueError):
        m.observe(bad, 1)
    np.testing.assert_array_equal(m.p, before[0])
    np.testing.assert_array_equal(m.status.seen, before[1])
    assert m.total_uncertainty == before[2]


def test_a_scan_holds_its_contacts_as_arrays_and_gives_them_back():
    contacts = (Contact(np.array([1.0, 2.0, 3.0]), 2.0),
                Contact(np.array([4.0, 5.0, 6.0]), 1.0, ContactKind.OBSTACLE, 7.0),
                Contact(np.array([8.0, 9.0, 10.0]), 2.5))
    s = Scan.of(1.0, np.zeros(3), 100.0, contacts)
    assert s.points.shape == (3, 3) and s.kinds.tolist() == [0, 1, 0]
    assert [(c.position.tolist(), c.sigma, c.kind, c.radius) for c in s.contacts] == [
        (c.position.tolist(), c.sigma, c.kind, c.radius) for c in contacts]
    assert [c.position.tolist() for c in s.obstacles] == [[4.0, 5.0, 6.0]]
    assert s.targets.tolist() == [[1.0, 2.0, 3.0], [8.0, 9.0, 10.0]]
    assert not s.targets.flags.writeable
    empty = Scan(1.0, np.zeros(3), 100.0)
    assert empty.points.shape == (0, 3) and empty.contacts == () and empty.targets.shape == (0, 3)


@pytest.mark.parametrize(("columns", "match"), [
    ({"points": np.zeros((2, 2))}, "points"),
    ({"points": np.zeros(6)}, "points"),
    ({"sigmas": np.ones(3)}, "sigmas"),
    ({"radii": np.zeros((2, 1))}, "radii"),
    ({"kinds": np.array([0, 2])}, "ContactKind"),
])
def test_a_scan_with_ill_shaped_contact_columns_is_refused(columns, match):
    good = {"points": np.zeros((2, 3)), "sigmas": np.ones(2), "kinds": np.zeros(2, dtype=int),
            "radii": np.zeros(2)}
    Scan(0.0, np.zeros(3), 100.0, **good)
    with pytest.raises(ValueError, match=match):
        Scan(0.0, np.zeros(3), 100.0, **(good | columns))


def test_shorter_reported_range_sees_less():
    full, short = maps(), maps()
    pos = [400.0, 400.0, 400.0]
    full.observe(scan(pos), 0)
    short.observe(Scan(time=0.0, position=np.array(pos), range=50.0), 0)
    assert short.status.seen.sum() < full.status.seen.sum()
    assert short.status.seen.sum() > 0


positions = st.tuples(*[st.floats(0.0, 800.0)] * 3)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(positions, st.lists(positions, max_size=3), st.booleans()),
                min_size=1, max_size=10))
def test_map_invariants(steps):
    m = maps()
    prev_counts = m.status.counts.copy()
    pm = p_max(PD, PF)
    for step, (pos, contacts, confirm) in enumerate(steps):
        before = m.p.copy()
        cells = m.observe(scan(pos, contacts), step).cells_in_view()
        in_view = m.lattice.in_view(np.asarray(pos)).cells_in_view()
        np.testing.assert_array_equal(cells, in_view)
        untouched = np.setdiff1d(np.arange(GRID.n_cells), in_view)
        np.testing.assert_array_equal(m.p[untouched], before[untouched])
        if confirm and cells.size:
            m.confirm(int(cells[0]))
        assert np.all((m.p >= 0) & (m.p <= 1))
        assert np.all(m.p[~m.probability.confirmed] <= pm + 1e-12)
        assert m.total_uncertainty == pytest.approx(m.mu.sum(), abs=1e-9)
        assert np.all(m.status.counts >= prev_counts)
        assert m.status.n_searched == m.searched.sum()
        prev_counts = m.status.counts.copy()


# --- status map ----------------------------------------------------------------------------------


def test_status_fraction_and_coverage():
    lat = SampleLattice(GRID, 25.0, 100.0)
    sm = StatusMap(lat, StatusParams(searched_fraction=0.5))
    sm.update(one_cell_view(3, range(31)))
    assert sm.seen_fraction[3] == pytest.approx(31 / 64) and not sm.searched[3]
    assert list(sm.update(one_cell_view(3, range(20, 32)))) == [3]
    assert sm.counts[3] == 32 and sm.searched[3]
    assert sm.coverage == pytest.approx(1 / 512)
    assert sm.update(one_cell_view(3, range(32))).size == 0  # nothing new
    with pytest.raises(ValueError):
        sm.update(one_cell_view(3, [64]))
    assert sm.counts[3] == 32


# --- shunting diffusion, Eq. 21 ------------------------------------------------------------------


def test_weights_and_one_step_by_hand():
    w = neighbour_weights(0.1)
    assert w.sum() == pytest.approx(0.1)
    inv_sum = 6 + 12 / math.sqrt(2) + 8 / math.sqrt(3)
    face = 0.1 / inv_sum
    u = np.zeros((3, 3, 3))
    inputs = np.zeros_like(u)
    inputs[1, 1, 1] = 1.0
    # Eq. 21 from u = 0: du = B * I at the input cell only
    u1 = shunting_step(u, inputs, 0.2, 1.0, 0.1, 1.0)
    assert u1[1, 1, 1] == pytest.approx(1.0) and u1.sum() == pytest.approx(1.0)
    # second step: a face neighbour gets (B - 0) * w_face * 1; the centre -0.2 + 0 * (1 + 0)
    u2 = shunting_step(u1, inputs, 0.2, 1.0, 0.1, 1.0)
    assert u2[1, 1, 2] == pytest.approx(face)
    assert u2[0, 0, 0] == pytest.approx(face / math.sqrt(3))
    assert u2[1, 1, 1] == pytest.approx(0.8)
    # the neighbour sum at a corner sees only its 7 in-array neighbours
    assert neighbour_sum(np.ones((3, 3, 3)), np.ones(26))[0, 0, 0] == 7.0


def test_clamp_and_bad_input():
    u = np.zeros((4, 4, 4))
    mask = np.zeros(u.shape, dtype=bool)
    mask[0, 0, 0] = True
    out = shunting_step(u, 0.0, 0.01, 3.0, 0.15, 1.0, mask, 3.0)
    assert out[0, 0, 0] == 3.0
    for bad in (dict(dt=0.0), dict(u=np.zeros((4, 4))), dict(weights=np.ones(5)),
                dict(clamp_mask=mask)):
        kw = dict(u=u, inputs=0.0, A=0.2, B=1.0, mu=0.1, dt=1.0) | bad
        with pytest.raises(ValueError):
            shunting_step(**kw)


def run_release(weights, dt=0.02, on=20.0, off=40.0):
    u = np.zeros((5, 5, 5))
    inputs = np.zeros_like(u)
    inputs[2, 2, 2] = 1.0
    for _ in range(int(on / dt)):
        u = shunting_step(u, inputs, 0.2, 1.0, 0.1, dt, weights=weights)
    peak = u.max()
    for _ in range(int(off / dt)):
        u = shunting_step(u, 0.0, 0.2, 1.0, 0.1, dt, weights=weights)
    return peak, u


def test_literal_weights_saturate_ours_decay():
    _, literal = run_release(np.ones(26))  # the paper's w_kl = 1: 26 neighbours
    assert literal.min() > 0.9  # a permanent plateau near B without any input
    peak, ours = run_release(None)
    assert peak > 0.5
    assert ours.max() < 0.02  # B mu - A = -0.1: e^-4 of the peak after 40 steps


# --- attraction sources --------------------------------------------------------------------------


def ascend(values: np.ndarray, grid: Grid, start) -> tuple[int, ...]:
    v = values.reshape(grid.shape)
    c = np.asarray(start)
    while True:
        nb = c + NEIGHBOUR_OFFSETS
        nb = nb[grid.in_bounds(nb)]
        vals = v[tuple(nb.T)]
        if vals.max() <= v[tuple(c)]:
            return tuple(int(x) for x in c)
        c = nb[np.argmax(vals)]


def test_source_cells_literal_eq20():
    s = source_cells((8, 8, 8), 2)
    assert len(s) == 8 and set(s[:, 0]) == {1, 5}  # 1-indexed 2 and M-2 = 6
    assert len(source_cells((1, 1, 1), 2)) == 1  # clipped and deduplicated
    assert source_cells((2, 3, 1), 2).tolist() == [[0, 0, 0], [0, 1, 0], [1, 0, 0], [1, 1, 0]]


def test_the_sources_stay_where_the_paper_has_them_whatever_the_cell():
    """``corner_offset`` is in metres: 150 m is the paper's cell 2 of 8 and cell 16 of 80."""
    assert corner_index(150.0, 100.0) == 2 and corner_index(150.0, 10.0) == 16
    for cell in (100.0, 50.0, 10.0):
        grid = Grid((0.0, 0.0, 0.0), (800.0, 800.0, 800.0), cell)
        low = AttractionMap(grid, AttractionParams()).sources.min(axis=0)
        assert np.all(np.abs(grid.centre(low) - 150.0) <= cell / 2)


def test_select_source_rules():
    far, near = np.array([300.0, 100.0]), np.array([100.0, 300.0])
    assert select_source(np.array([20, 20]), far, None, 13) == 1  # tie -> nearest
    assert select_source(np.array([20, 20]), near, None, 13) == 0
    assert select_source(np.array([14, 30]), far, 0, 13) == 0  # keep the active one
    assert select_source(np.array([12, 30]), far, 0, 13) == 1
    assert select_source(np.array([12, 12]), far, 1, 13) is None


EARLY = AttractionParams(min_coverage=0.0)  # sources active from the start


def test_attraction_only_from_the_middle_stage():
    """Section 3.3: sources attract in the middle and late stages (cov >= 50 %)."""
    am = AttractionMap(GRID, AttractionParams())
    searched = np.zeros(GRID.n_cells, dtype=bool)
    searched[: GRID.n_cells // 2 - 1] = True
    am.update(searched, np.zeros(3))
    assert am.active is None and not am.values.any()
    searched[: GRID.n_cells // 2] = True
    am.update(searched, np.zeros(3))
    assert am.active is not None


def test_attraction_gradient_and_switch():
    am = AttractionMap(GRID, EARLY)
    searched = np.zeros(GRID.n_cells, dtype=bool)
    assert am.update(searched, np.zeros(3))
    first = am.active
    src = tuple(GRID.unflat(first))
    assert am.values[first] == 3.0
    assert am.values.min() > 0  # the front reached every cell
    for start in np.ndindex(GRID.shape):
        assert ascend(am.values, GRID, start) == src
    assert not am.update(searched, np.zeros(3))  # unchanged while activatable
    centres = GRID.centre(GRID.unflat(np.arange(GRID.n_cells)))
    around = np.linalg.norm(centres - GRID.centre(src), axis=1) <= EARLY.influence
    searched[around] = True  # everything the active source could still draw the vehicle to
    assert am.update(searched, np.zeros(3))
    assert am.active not in (None, first)
    assert ascend(am.values, GRID, (0, 0, 0)) == tuple(GRID.unflat(am.active))
    assert am.update(np.ones(GRID.n_cells, dtype=bool), np.zeros(3))
    assert am.active is None and not am.values.any()
    with pytest.raises(ValueError):
        am.update(searched[:5], np.zeros(3))


def test_attraction_disabled_and_fine_grid_gradient():
    off = AttractionMap(GRID, AttractionParams(enabled=False))
    assert not off.update(np.zeros(GRID.n_cells, dtype=bool), np.zeros(3)) and off.active is None
    fine = Grid((0.0, 0.0, 0.0), (800.0, 800.0, 800.0), 25.0)
    am = AttractionMap(fine, EARLY)
    assert am.factor == 4
    am.update(np.zeros(fine.n_cells, dtype=bool), np.zeros(3))
    src = tuple(fine.unflat(am.active))
    assert am.values[am.active] == 3.0
    rng = np.random.default_rng(1)
    for start in rng.integers(0, 32, size=(10, 3)):
        assert ascend(am.values, fine, start) == src


def test_coarse_transient_equals_fine_when_factor_one():
    p = AttractionParams()
    field = diffuse_source((8, 8, 8), np.array([1, 5, 1]), p, 1)
    u = np.zeros((8, 8, 8))
    mask = np.zeros(u.shape, dtype=bool)
    mask[1, 5, 1] = True
    u[mask] = 3.0
    for _ in range(8):
        u = shunting_step(u, 0.0, p.A, p.B, p.mu, 1.0, mask, 3.0)
    np.testing.assert_allclose(field, u)


# --- revisit pheromone ---------------------------------------------------------------------------


def test_revisit_only_above_coverage_and_fades_after_visit():
    rm = RevisitMap(SONAR, RevisitParams(), window=4)
    c = GRID.flat((4, 4, 4))
    p = np.zeros(GRID.n_cells)
    p[c] = 0.1  # one miss from 0.5: inside Eq. 22
    seen = np.ones(GRID.n_cells, dtype=np.int64)
    for step in range(30):
        rm.advance(step, c, p, seen, 0.4)
    assert not rm.values.any()  # below min_coverage
    for step in range(30, 60):
        rm.advance(step, c, p, seen, 0.6)
    peak = rm.values[c]
    assert peak > 0.5 and rm.values[GRID.flat((4, 4, 5))] > 0
    rm.visit(c, 60)
    rm.advance(110, c, p, seen, 0.6)  # 50 steps, no release within T_v
    assert rm.values.max() < 0.01 * peak


def test_revisit_release_rule():
    rm = RevisitMap(SONAR, RevisitParams())
    p = np.full(GRID.n_cells, 0.3)
    p[0], p[1], p[2] = 1.0 / 82.0, 0.5, 0.01
    seen = np.ones(GRID.n_cells, dtype=np.int64)
    seen[3] = 0
    rm.visit(4, 0)
    rm.advance(5, 0, p, seen, 0.9)
    v = rm.values
    assert v[0] > 0.9  # lower bound is inclusive; one Euler step from 0 gives B * I
    assert v[1] < 0.1 and v[2] < 0.1 and v[3] < 0.1 and v[4] < 0.1
    with pytest.raises(ValueError):
        rm.advance(4, 0, p, seen, 0.9)  # time runs backwards
    with pytest.raises(ValueError):
        rm.visit(0, 3)


# --- the facade ----------------------------------------------------------------------------------


def test_perception_maps_end_to_end():
    m = maps(attraction=EARLY)
    assert m.total_uncertainty == 512 and m.coverage == 0.0
    m.observe(scan([50.0, 50.0, 50.0], [[60.0, 60.0, 60.0]]), 0)
    obstacle = Contact(np.array([400.0, 400.0, 400.0]), 1.0, ContactKind.OBSTACLE, 5.0)
    m.observe(Scan.of(0.0, np.array([420.0, 400.0, 400.0]), 100.0, (obstacle,)), 1)
    assert m.p[GRID.flat((4, 4, 4))] < 0.5  # obstacles are not target contacts
    m.decide_update(1, np.array([50.0, 50.0, 50.0]))
    assert m.attraction_active and m.attraction_values.shape == (512,)
    assert m.revisit_values.shape == (512,) and not m.revisit_values.any()
    assert m.revisit_upper == 1.0 and not m.confirmed.any()
    assert m.searched.dtype == bool and m.seen_fraction.max() <= 1.0
    with pytest.raises(ValueError):
        m.decide_update(2, np.array([math.nan, 0.0, 0.0]))


@pytest.mark.parametrize("cell", [100.0, 10.0])
def test_observe_runs_on_coarse_and_fine_grids(cell):
    m = maps(cell=cell, revisit=dataclasses.replace(RevisitParams(), min_coverage=0.0),
             attraction=EARLY)
    for step, x in enumerate(np.linspace(20.0, 780.0, 5)):
        pos = np.array([x, 400.0, 300.0])
        view = m.observe(scan(pos, [pos + 30.0]), step)
        assert view.cells.size > 0
        m.decide_update(step, pos)
    assert m.total_uncertainty < m.grid.n_cells
    assert m.attraction_map.active is not None


def test_revisit_window_forgets_what_it_left():
    rm = RevisitMap(SONAR, RevisitParams(), window=4)
    p = np.full(GRID.n_cells, 0.02)  # inside Eq. 22: 1/82 <= 0.02 < 0.5
    seen = np.ones(GRID.n_cells, dtype=np.int64)
    rm.advance(0, GRID.flat((0, 0, 0)), p, seen, 0.9)
    rm.advance(50, GRID.flat((0, 0, 0)), p, seen, 0.9)
    assert rm.values[GRID.flat((1, 1, 1))] > 0.5
    rm.advance(51, GRID.flat((7, 7, 7)), p, seen, 0.9)
    assert rm.values[GRID.flat((1, 1, 1))] == 0.0  # left the +-4 window: forgotten, not frozen
    assert rm.values[GRID.flat((6, 6, 6))] > 0.5
    rm.advance(52, GRID.flat((7, 7, 7)), p, seen, 0.3)  # below min_coverage: all zero again
    assert not rm.values.any()


def test_observe_records_the_visit_and_returns_the_view():
    m = maps()
    pos = np.array([450.0, 450.0, 450.0])
    view = m.observe(scan(pos), 7)
    assert view.cells.shape == view.samples.shape == (view.points.shape[0],)
    assert m.revisit_map.last_visit[GRID.flat((4, 4, 4))] == 7
    m.observe(scan([-50.0, 0.0, 0.0]), 8)  # outside the area: no visit, still a valid scan
    assert m.revisit_map.last_visit.max() == 7
    m.decide_update(9, pos)
    with pytest.raises(ValueError):
        m.observe(scan(pos), 8)  # earlier than the last decision: nothing changes
    assert m.revisit_map.last_visit[GRID.flat((4, 4, 4))] == 9
