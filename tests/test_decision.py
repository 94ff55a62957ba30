"""Search gain function (Eq. 25-28) and the suspect tracker."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.config import GainParams, MissionConfig
from companion.decision.gain import (
    TERMS,
    WEIGHT_ORDER,
    SearchGain,
    Situation,
    attraction_gain,
    exploration_gain,
    phase_rows,
    phase_weights,
    revisit_gain,
    steering_cost,
    uncertainty_gain,
)
from companion.decision.suspects import SuspectTracker, nearest_within
from companion.geometry import NEIGHBOUR_OFFSETS, Grid, ball_offsets
from companion.observations import Contact, ContactKind, Scan
from companion.sonar_model import SonarModel
from companion.strategies import PaperSearch

GRID = Grid((0.0, 0.0, 0.0), (800.0, 800.0, 800.0), 100.0)
SONAR = SonarModel.from_config(MissionConfig())  # the same 800 m cube of 100 m cells, R = 100 m
PHI = ball_offsets(1.0)


def test_phi_is_seven_cells_for_paper_grid():
    assert len(PHI) == 7


def test_uncertainty_gain_is_phi_mean_and_clips_at_faces():
    mu = np.ones(GRID.n_cells)
    mu[GRID.flat((3, 3, 3))] = 0.0
    g = uncertainty_gain(mu, GRID, np.array([(3, 3, 3), (0, 0, 0), (3, 3, 4)]), PHI)
    assert g[0] == pytest.approx(6 / 7)
    assert g[1] == pytest.approx(4 / 7)  # 4 in-area cells of phi: a corner scores less
    assert g[2] == pytest.approx(6 / 7)


def test_exploration_gain_counts_unsearched_fraction():
    searched = np.zeros(GRID.n_cells, dtype=bool)
    searched[GRID.flat((0, 0, 0))] = True
    g = exploration_gain(searched, GRID, np.array([(0, 0, 0), (5, 5, 5)]), PHI)
    assert g[0] == pytest.approx(3 / 4)
    assert g[1] == pytest.approx(1.0)


def test_steering_cost_is_one_for_a_direction_change():
    moves = np.array([(1, 0, 0), (1, 1, 0)])
    assert steering_cost(moves, np.array([1, 0, 0])).tolist() == [0.0, 1.0]
    assert steering_cost(moves, None).tolist() == [0.0, 0.0]


def test_attraction_gain_relative_to_best_candidate():
    att = np.zeros(10)
    att[[2, 3]] = [1e-8, 4e-8]
    assert attraction_gain(att, np.array([2, 3, 4]), True).tolist() == [0.25, 1.0, 0.0]
    assert attraction_gain(att, np.array([2, 3]), False).tolist() == [0.0, 0.0]


def test_registry_holds_each_term_by_name():
    """Each behaviour is found by name and is the pure function of its equation."""
    assert tuple(TERMS) == WEIGHT_ORDER == (
        "uncertainty", "exploration", "steering", "attraction", "revisit")
    assert {n: (t.symbol, t.sign) for n, t in TERMS.items()} == {
        "uncertainty": ("I_A", 1.0), "exploration": ("I_B", 1.0), "steering": ("I_C", -1.0),
        "attraction": ("I_D", 1.0), "revisit": ("I_E", 1.0)}
    rng = np.random.default_rng(3)
    n = GRID.n_cells
    cells = np.array([(0, 0, 0), (3, 4, 5), (7, 7, 6)])
    flat = np.asarray(GRID.flat(cells))
    s = Situation(
        grid=GRID, cells=cells, moves=np.array([(1, 0, 0), (0, 1, 0), (1, 1, 1)]), flat=flat,
        phi=PHI, previous_move=np.array([1, 0, 0]), mu=rng.random(n), searched=rng.random(n) < 0.5,
        attraction=rng.random(n), attraction_active=True, pheromone=rng.random(n), revisit_b=2.0,
    )
    expect = {
        "uncertainty": uncertainty_gain(s.mu, GRID, cells, PHI),
        "exploration": exploration_gain(s.searched, GRID, cells, PHI),
        "steering": np.array([0.0, 1.0, 1.0]),
        "attraction": attraction_gain(s.attraction, flat, True),
        "revisit": s.pheromone[flat] / 2.0,
    }
    for name, values in expect.items():
        np.testing.assert_array_equal(TERMS[name].score(s), values)
    np.testing.assert_array_equal(revisit_gain(s.pheromone, flat, 2.0), expect["revisit"])


def test_weight_rows_by_name_from_the_mission_rows():
    p = GainParams(early=(1, 2, 3, 4, 5))
    early, mid, late = phase_rows(p)
    assert early == {"uncertainty": 1.0, "exploration": 2.0, "steering": 3.0,
                     "attraction": 4.0, "revisit": 5.0}
    assert mid == dict(zip(WEIGHT_ORDER, GainParams().mid, strict=True))
    assert late["steering"] == 0.0 and late["revisit"] == 0.3
    assert phase_rows(p)[1]["attraction"] == 0.4  # phase_weights' (1 + cov) does not stick


@pytest.mark.parametrize(
    ("cov", "row", "wd"), [(0.0, 0, 0.1), (0.49, 0, 0.1), (0.5, 1, 0.6), (0.79, 1, 0.716), (0.8, 2, 0.72)]
)
def test_phase_rows_of_eq25(cov, row, wd):
    r, w = phase_weights(cov, GainParams())
    assert r == row
    assert set(w) == set(TERMS)
    assert w["attraction"] == pytest.approx(wd)
    assert w["uncertainty"] == (0.6 if row == 0 else 0.4)
    if row == 2:
        assert w["steering"] == 0.0  # third row has no steering term


def _evaluate(gain, cell, prev=None, move=None, blocked=None, mu=None):
    n = GRID.n_cells
    return gain.evaluate(
        cell=cell, previous_cell=prev, previous_move=move,
        mu=np.ones(n) if mu is None else mu, searched=np.zeros(n, bool), coverage=0.0,
        attraction=np.zeros(n), attraction_active=False, pheromone=np.zeros(n),
        blocked=blocked or (lambda pts: np.zeros(len(pts), bool)),
    )


def test_decision_never_returns_to_previous_cell_and_stays_in_area():
    gain = SearchGain(GainParams(), SONAR, 1.0)
    d = _evaluate(gain, (0, 0, 0), prev=(1, 0, 0), move=np.array([-1, 0, 0]))
    assert len(d.candidates) == 6  # 7 in-area neighbours of a corner, minus the previous
    assert not any(tuple(c) == (1, 0, 0) for c in d.candidates)
    assert GRID.in_bounds(d.candidates).all()


def test_decision_prefers_uncertain_and_skips_blocked():
    gain = SearchGain(GainParams(), SONAR, 1.0)
    idx = GRID.unflat(np.arange(GRID.n_cells))
    mu = (idx[:, 0] >= 5).astype(float)  # only the cells north of m = 4 are uncertain
    d = _evaluate(gain, (4, 4, 4), mu=mu, move=np.array([1, 0, 0]))
    assert d.cell == (5, 4, 4)  # ties on I_A are broken by the steering cost
    assert d.candidates[:, 0].max() == 5 and d.terms[d.chosen, 0] == pytest.approx(6 / 7)
    block = GRID.centre((5, 4, 4))
    d = _evaluate(gain, (4, 4, 4), mu=mu, move=np.array([1, 0, 0]),
                  blocked=lambda pts: np.linalg.norm(pts - block, axis=1) < 1)
    assert d.cell != (5, 4, 4)
    assert d.gain[d.blocked].tolist() == [0.0]
    assert tuple(d.contributions()) == d.names == tuple(TERMS)


def test_decision_keeps_terms_by_name_and_contributions_sum_to_its_gain():
    gain = SearchGain(GainParams(), SONAR, 1.0)
    d = _evaluate(gain, (4, 4, 4), move=np.array([1, 0, 0]))
    steer = d.terms[:, d.names.index("steering")]
    np.testing.assert_array_equal(steer, steering_cost(d.moves, np.array([1, 0, 0])))
    assert d.weights[d.names.index("steering")] == -GainParams().early[2]  # a cost: minus
    r = d.record(17)
    assert (r.step, r.cell, r.phase) == (17, d.cell, 0)
    assert r.gain == d.gain[d.chosen]
    assert dict(r.contributions) == d.contributions()
    assert sum(r.contributions.values()) == pytest.approx(r.gain)
    assert r.contributions["uncertainty"] == pytest.approx(0.6)  # wA * I_A, all uncertain
    assert r.contributions["steering"] == 0.0 and str(r.contributions["steering"]) == "0.0"


def test_paper_search_keeps_a_bounded_log_of_its_gain_decisions():
    class Small(PaperSearch):
        decision_log_size = 5

    s = Small(MissionConfig())
    assert s.last_decision is None and s.decisions == 0
    pos = np.array([50.0, 50.0, 50.0])
    for k in range(30):  # no scans: no progress, so the watchdog steps in now and then
        goal = s.next_goal(10 * k, pos)
        last = s.last_decision
        if last is not None and last.step == 10 * k:  # a gain decision
            assert s.grid.index_of(goal) == last.cell
            assert sum(last.contributions.values()) == pytest.approx(last.gain)
        pos = goal
    assert s.decisions == 30 and s.stall_goals >= 1  # the watchdog's decisions leave no record
    assert len(s.decision_log) == 5 and s.decision_log[-1] is s.last_decision
    steps = [r.step for r in s.decision_log]
    assert steps == sorted(steps) and len(set(steps)) == 5
    assert all(tuple(r.contributions) == tuple(TERMS) and r.phase == 0 for r in s.decision_log)


def _tracker():
    cfg = MissionConfig()
    sonar = SonarModel.from_config(cfg)
    return cfg, sonar.lattice, SuspectTracker(cfg, sonar)


def _targets(*points):
    """One scan's TARGET contact positions (k, 3), as :attr:`Scan.targets` gives them."""
    return Scan.of(0.0, np.zeros(3), 100.0,
                   tuple(Contact(np.asarray(p, float), 2.0, ContactKind.TARGET) for p in points)).targets


def test_repeated_contacts_make_a_suspect_single_ones_do_not():
    cfg, lat, tr = _tracker()
    pos = np.array([400.0, 400.0, 400.0])
    view = lat.in_view(pos)
    target = np.array([450.0, 420.0, 410.0])
    tr.observe(_targets(target), view, 0, pos, 100.0)
    assert tr.nearest_suspect(pos) is None
    for k in range(1, 3):
        tr.observe(_targets(target + k * 0.5), view, k, pos, 100.0)
    s = tr.nearest_suspect(pos)
    assert s is not None and np.linalg.norm(s.position - target) < 2.0


def test_misses_erase_a_cluster_and_old_clusters_are_forgotten():
    cfg, lat, tr = _tracker()
    pos = np.array([400.0, 400.0, 400.0])
    view = lat.in_view(pos)
    tr.observe(_targets([450, 420, 410]), view, 0, pos, 100.0)
    for k in range(1, 5):
        tr.observe(_targets(), view, k, pos, 100.0)
    assert len(tr) == 0  # one hit, then misses: below the prior, forgotten
    t = np.array([450.0, 420.0, 410.0])
    tr.observe(_targets(t), view, 10, pos, 100.0)
    tr.observe(_targets(t), view, 11, pos, 100.0)
    far = np.array([50.0, 50.0, 50.0])  # the cluster is out of view from here: no misses
    tr.observe(_targets(), lat.in_view(far), 12, far, 100.0)
    assert len(tr) == 1
    tr.observe(_targets(), lat.in_view(far), 11 + cfg.suspect.forget_after + 1, far, 100.0)
    assert len(tr) == 0


def test_confirmed_cluster_absorbs_later_contacts():
    cfg, lat, tr = _tracker()
    pos = np.array([400.0, 400.0, 400.0])
    view = lat.in_view(pos)
    t = np.array([450.0, 420.0, 410.0])
    for k in range(3):
        tr.observe(_targets(t), view, k, pos, 100.0)
    s = tr.nearest_suspect(pos)
    tr.confirm(s.id, t)
    for k in range(3, 8):
        tr.observe(_targets(t + 3.0), view, k, pos, 100.0)
    assert len(tr) == 1 and tr.nearest_suspect(pos) is None and tr.n_confirmed == 1


@settings(max_examples=60, deadline=None)
@given(
    cell=st.tuples(*[st.integers(0, 7)] * 3),
    prev=st.sampled_from([tuple(int(v) for v in o) for o in NEIGHBOUR_OFFSETS]),
    seed=st.integers(0, 2**16),
    cov=st.floats(0, 1),
    blocked_share=st.floats(0, 1),
)
def test_any_decision_is_an_allowed_neighbour(cell, prev, seed, cov, blocked_share):
    """Fig. 4: one of the 26 neighbours, inside the area, never the previous cell, never a
    blocked cell while an unblocked one exists; gain 0 for blocked cells (section 4.1)."""
    rng = np.random.default_rng(seed)
    n = GRID.n_cells
    gain = SearchGain(GainParams(), SONAR, 1.0)
    previous = tuple(int(a + b) for a, b in zip(cell, prev, strict=True))
    previous = previous if GRID.in_bounds(np.array(previous)) else None
    block_mask = rng.random(n) < blocked_share

    def blocked(pts):
        return block_mask[np.asarray(GRID.flat(np.array([GRID.index_of(p) for p in pts])))]

    d = gain.evaluate(
        cell=cell, previous_cell=previous, previous_move=np.array(prev) * -1,
        mu=rng.random(n), searched=rng.random(n) < 0.5, coverage=cov,
        attraction=rng.random(n), attraction_active=bool(seed % 2), pheromone=rng.random(n),
        blocked=blocked,
    )
    assert d is not None
    chosen = np.array(d.cell)
    assert GRID.in_bounds(chosen) and np.abs(chosen - np.array(cell)).max() == 1
    assert previous is None or d.cell != previous
    if not d.blocked.all():
        assert not d.blocked[d.chosen]
    assert np.all(d.gain[d.blocked] == 0.0)
    assert d.gain[d.chosen] == pytest.approx(d.terms[d.chosen] @ d.weights) or d.blocked[d.chosen]
    r = d.record(0)
    assert r.phase == phase_weights(cov, GainParams())[0]
    assert sum(r.contributions.values()) == pytest.approx(r.gain, abs=1e-12) or d.blocked[d.chosen]


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 60), st.integers(1, 200), st.floats(0.5, 40.0), st.integers(0, 2**31))
def test_nearest_within_hashed_equals_dense(k, n, reach, seed):
    """The spatial hash (large scans) finds what one dense matrix product finds."""
    rng = np.random.default_rng(seed)
    C = rng.uniform(0.0, 100.0, (n, 3))
    P = np.vstack([rng.uniform(0.0, 100.0, (k, 3)), C[: min(n, 5)] + rng.normal(0, 1, (min(n, 5), 3))])
    jd, dd = nearest_within(P, C, reach, dense_pairs=10**9)
    jh, dh = nearest_within(P, C, reach, dense_pairs=0)
    np.testing.assert_array_equal(jd, jh)
    np.testing.assert_allclose(dd, dh, rtol=1e-9, atol=1e-9)
    brute = np.linalg.norm(P[:, None] - C[None], axis=2)
    best = brute.argmin(axis=1)
    expect = np.where(brute[np.arange(len(P)), best] <= reach, best, -1)
    np.testing.assert_array_equal(jh, expect)
