"""The pose filter: hand-checked numbers, the pure functions beside the class, a property;
bad reports (non-finite, bad times, bad variances) dropped by reason without a trace; the
restarts; and accuracy and consistency on the benchmark's path (benchmarks/pose_filter.py)."""

# ruff: noqa: N806  (textbook letters)

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import predict as kf_predict
from hypothesis import given, settings
from hypothesis import strategies as st

from benchmarks.pose_filter import FIXED, cell, evaluate, reports, trajectory
from companion.estimation.pose_filter import H, PoseFilter, PoseFilterParams, cv_model, gated_update


def test_cv_model_by_hand():
    F, Q = cv_model(0.5, 2.0)
    assert F[0, 3] == F[1, 4] == F[2, 5] == 0.5 and np.trace(F) == 6
    # q [[dt^4/4, dt^3/2], [dt^3/2, dt^2]] per axis with q = 2, dt = 0.5
    assert Q[0, 0] == pytest.approx(0.03125) and Q[0, 3] == pytest.approx(0.125)
    assert Q[3, 3] == pytest.approx(0.5) and Q[0, 1] == 0.0 and Q[0, 4] == 0.0
    # the model of an interval is built once: F is shared, read-only; Q is the caller's own
    F2, Q2 = cv_model(0.5, [2.0, 4.0, 8.0])
    assert F2 is F and not F.flags.writeable
    assert Q2[1, 1] == pytest.approx(2 * Q[1, 1]) and Q2[5, 2] == pytest.approx(4 * Q[5, 2])
    Q2 += 1.0
    assert cv_model(0.5, 2.0)[1][0, 0] == Q[0, 0]


def test_second_report_by_hand():
    f = PoseFilter(PoseFilterParams(sigma=0.5, q=2.0, sigma_v0=2.0))
    assert f.update(0.0, np.zeros(3))
    # prior after dt = 1: Ppp = 0.25 + 4 + 2/4 = 4.75, Ppv = 4 + 2/2 = 5, Pvv = 4 + 2 = 6
    # S = 4.75 + 0.25 = 5, K = (0.95, 1.0), d^2 = 1/5
    assert f.update(1.0, np.array([1.0, 0.0, 0.0]))
    assert f.kf.x.shape == (6, 1)
    assert f.position == pytest.approx([0.95, 0.0, 0.0])
    assert f.velocity == pytest.approx([1.0, 0.0, 0.0])
    assert f.last_d2 == pytest.approx(0.2)
    # posterior: Ppp = 4.75 - 4.75^2/5, Ppv = 5 - 4.75, Pvv = 6 - 25/5
    assert f.kf.P[0, 0] == pytest.approx(0.2375)
    assert f.kf.P[0, 3] == pytest.approx(0.25)
    assert f.kf.P[3, 3] == pytest.approx(1.0)
    assert f.position_at(3.0) == pytest.approx([2.95, 0.0, 0.0])
    assert f.time == 1.0  # position_at does not move the state


def test_class_matches_pure_functions():
    f = PoseFilter()
    f.update(0.0, [1.0, 2.0, 3.0])
    x, P = f.kf.x.copy(), f.kf.P.copy()
    F, Q = cv_model(0.25, f.params.q)
    x, P = kf_predict(x, P, F, Q)
    x, P, d2, ok = gated_update(x, P, np.array([1.5, 2.0, 3.0]), f.kf.R, f.params.gate)
    assert f.update(0.25, np.array([[1.5], [2.0], [3.0]]))  # a column works as well as a (3,)
    assert ok and f.last_d2 == pytest.approx(d2)
    np.testing.assert_allclose(f.kf.x, x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(f.kf.P, P, rtol=1e-12, atol=1e-12)


def _moving(f: PoseFilter, n: int, v=(2.0, 0.0, 0.0), dt=0.25) -> float:
    t = 0.0
    for k in range(n):
        t = k * dt
        f.update(t, np.asarray(v) * t)
    return t


def test_outlier_gated_then_a_persistent_jump_followed():
    f = PoseFilter()
    t = _moving(f, 40)
    before = f.accepted
    assert not f.update(t + 0.25, np.array([2.0 * (t + 0.25) + 20.0, 5.0, 0.0]))
    assert f.rejected == 1 and f.accepted == before
    assert f.position == pytest.approx([2.0 * (t + 0.25), 0.0, 0.0], abs=1e-3)  # the prediction
    # the jump persists: follow_after reports in a row agree with each other, not with the
    # filter, and the last of them is fused into a fresh start from the first
    n = f.params.follow_after
    for k in range(2, n):
        assert not f.update(t + 0.25 * k, np.array([2.0 * (t + 0.25 * k) + 20.0, 5.0, 0.0]))
    tk = t + 0.25 * n
    assert f.update(tk, np.array([2.0 * tk + 20.0, 5.0, 0.0]))
    assert f.resets == 1 and f.rejected == n - 1 and f.time == tk
    assert f.position == pytest.approx([2.0 * tk + 20.0, 5.0, 0.0], abs=0.1)
    assert f.update(tk + 0.25, np.array([2.0 * (tk + 0.25) + 20.0, 5.0, 0.0]))


def test_reset_after_consecutive_outliers_that_agree_with_nothing():
    f = PoseFilter()
    t = _moving(f, 40)
    n = f.params.reset_after
    for k in range(1, n + 1):  # far from the filter and 40 m from each other
        tk = t + 0.25 * k
        assert not f.update(tk, np.array([2.0 * tk + 20.0 * (-1) ** k, 5.0, 0.0]))
        assert f.resets == (k == n)
    assert f.rejected == n and f.position == pytest.approx([2.0 * tk + 20.0, 5.0, 0.0])
    assert f.time == tk and f.velocity == pytest.approx(np.zeros(3))


def test_a_start_on_an_outlier_costs_one_report():
    f = PoseFilter()
    assert f.update(0.0, [50.0, 0.0, 0.0])  # an outlier first: believed, nothing else to go by
    assert not f.update(0.25, [0.5, 0.0, 0.0])  # the first good report: restart from it at once
    assert f.resets == 1 and f.position == pytest.approx([0.5, 0.0, 0.0])
    assert f.update(0.5, [1.0, 0.0, 0.0]) and f.rejected == 1


def test_dropouts_predict_and_stale_reports_are_ignored():
    f = PoseFilter()
    t = _moving(f, 20)
    assert f.update(t + 2.0, np.array([2.0 * (t + 2.0), 0.0, 0.0]))  # 2 s of dropouts: still in gate
    assert f.position == pytest.approx([2.0 * (t + 2.0), 0.0, 0.0], abs=1e-2)
    assert not f.update(t, np.zeros(3))  # older than the state
    with pytest.raises(RuntimeError):
        PoseFilter().position_at(0.0)
    with pytest.raises(ValueError):
        PoseFilterParams(sigma=0.0)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0.01, 2.0), st.floats(-50, 50), st.floats(-50, 50),
                          st.floats(-50, 50)), min_size=2, max_size=30))
def test_property_covariance_stays_valid(reports):
    """Any report sequence: x stays (6, 1), P symmetric positive definite; an accepted report
    never increases the position variance, a rejected one leaves the prediction."""
    f = PoseFilter()
    t = 0.0
    for dt, *z in reports:
        t += dt
        if not f.initialised:
            f.update(t, z)
            continue
        F, Q = cv_model(t - f.time, f.accel)
        x_prior, P_prior = kf_predict(f.kf.x, f.kf.P, F, Q)
        resets = f.resets
        ok = f.update(t, z)
        P = f.kf.P
        assert f.kf.x.shape == (6, 1)
        np.testing.assert_allclose(P, P.T, atol=1e-9)
        assert np.all(np.linalg.eigvalsh(P) > 0)
        assert np.all(f.noise > 0) and np.all(f.accel > 0)
        if f.resets > resets:
            continue
        if ok:
            assert np.trace(H @ P @ H.T) <= np.trace(H @ P_prior @ H.T) + 1e-9
        else:
            np.testing.assert_allclose(f.kf.x, x_prior, atol=1e-9)


def _snapshot(f: PoseFilter) -> tuple:
    return (f.kf.x.copy(), f.kf.P.copy(), f.noise.copy(), f.accel.copy(), f.time, f.last_fix,
            f.accepted, f.resets, f.clock_resets)


def _unchanged(f: PoseFilter, snap: tuple) -> None:
    for a, b in zip(_snapshot(f), snap, strict=True):
        np.testing.assert_array_equal(a, b)


def test_non_finite_reports_are_dropped_by_reason_and_leave_no_trace():
    f = PoseFilter()
    t = _moving(f, 20)
    snap = _snapshot(f)
    bad = [(t + 0.25, [np.nan, 0.0, 0.0]), (t + 0.25, [0.0, np.inf, 0.0]),
           (float("nan"), [2.0 * t, 0.0, 0.0]), (float("inf"), [2.0 * t, 0.0, 0.0]),
           (t + 0.25, [2.0 * t, 0.0, -np.inf])]
    for tk, z in bad:
        assert not f.update(tk, z)
    assert f.rejections == {"nonfinite": len(bad)}
    _unchanged(f, snap)
    assert f.update(t + 0.25, [2.0 * (t + 0.25), 0.0, 0.0])  # and the next good report is fused
    assert np.isfinite(f.kf.x).all() and np.isfinite(f.kf.P).all()
    with pytest.raises(ValueError):
        f.position_at(float("nan"))
    f.predict(float("nan"))  # ignored
    assert np.isfinite(f.kf.x).all()


def test_the_gate_rejects_a_nan_distance():
    x, P = np.zeros((6, 1)), np.eye(6)
    x2, P2, d2, ok = gated_update(x, P, np.array([np.nan, 0.0, 0.0]), np.eye(3), 16.0)
    assert np.isnan(d2) and not ok and x2 is x and P2 is P


def test_far_future_backward_and_repeated_times_do_not_move_the_clock():
    f = PoseFilter()
    t = _moving(f, 20)
    snap = _snapshot(f)
    assert not f.update((2**32 - 1) / 1000.0, [2.0 * t, 0.0, 0.0])  # time_boot_ms 2^32 - 1
    assert not f.update(t - 1.0, [2.0 * (t - 1.0), 0.0, 0.0])
    assert not f.update(t, [2.0 * t + 0.3, 0.0, 0.0])  # the state's own time: a duplicate
    assert f.rejections == {"future": 1, "backward": 1, "repeat": 1}
    _unchanged(f, snap)
    for k in range(1, 9):  # the reports after them are fused as if nothing had happened
        assert f.update(t + 0.25 * k, [2.0 * (t + 0.25 * k), 0.0, 0.0])
    assert f.clock_resets == 0


def test_a_clock_jump_restarts_the_filter_from_the_latest_report():
    f = PoseFilter()
    t = _moving(f, 400)  # 100 s of vehicle time, then the vehicle reboots: its clock restarts
    n = f.params.clock_reset_after
    for k in range(1, n + 1):
        assert not f.update(0.25 * k, [2.0 * t, 0.0, 0.0])
        assert f.clock_resets == (k == n)
    assert f.rejections == {"backward": n} and f.time == 0.25 * n
    assert f.update(0.25 * (n + 1), [2.0 * t, 0.0, 0.0])
    # a silence longer than max_dt likewise: the reports after it are all "future" until the restart
    t1 = f.time + f.params.max_dt + 5.0
    for k in range(n):
        f.update(t1 + 0.25 * k, [2.0 * t, 0.0, 0.0])
    assert f.clock_resets == 2 and f.time == t1 + 0.25 * (n - 1)


def test_a_reported_variance_is_used_for_that_report_and_bad_ones_dropped():
    f, g = PoseFilter(), PoseFilter()
    for h in (f, g):
        _moving(h, 20)
    noise, t = f.noise.copy(), f.time + 0.25
    z = np.array([2.0 * t + 0.4, 0.1, 0.0])
    F, Q = cv_model(0.25, f.accel)
    x, P = kf_predict(f.kf.x, f.kf.P, F, Q)
    x, P, _, ok = gated_update(x, P, z, np.diag([0.04, 0.09, 0.01]), f.params.gate)
    assert ok and f.update(t, z, var=[0.04, 0.09, 0.01])
    np.testing.assert_allclose(f.kf.x, x, atol=1e-12)
    np.testing.assert_allclose(f.kf.P, P, atol=1e-12)
    np.testing.assert_array_equal(f.noise, noise)  # the online estimate is for reports without one
    assert g.update(t, z, var=float("nan"))  # NaN: unknown, the estimate is used and learns
    assert not np.array_equal(g.noise, noise)
    snap = _snapshot(f)
    for var in (-1.0, 0.0, [1.0, np.inf, 1.0]):
        assert not f.update(t + 0.25, z, var=var)
    assert f.rejections == {"variance": 3}
    _unchanged(f, snap)


def test_the_report_noise_is_learnt():
    """2 m reports, 5 % outliers: the estimate starts at 1 m and ends near 2 m on every axis."""
    times, truth = trajectory(300.0)
    r = reports(times, truth, 2.0, 0.05, 0.2, np.random.default_rng(3))
    f = PoseFilter()
    for t, z in zip(r.times, r.positions, strict=True):
        f.update(float(t), z)
    assert np.sqrt(f.noise) == pytest.approx([2.0] * 3, rel=0.15)


@pytest.mark.parametrize("noise, outliers, dropouts", [(2.0, 0.05, 0.2), (0.5, 0.2, 0.5),
                                                       (1.0, 0.01, 0.0)])
def test_fused_beats_raw_and_is_consistent(noise, outliers, dropouts):
    """The acceptance on a subset of the benchmark's grid (5 min each instead of 10)."""
    c = cell(noise, outliers, dropouts, duration=300.0, seed=5)
    assert c["fused"] <= c["raw"]
    assert c["band"][0] <= c["nis"] <= c["band"][1]
    assert c["rejections"]["outlier"] >= c["outliers_sent"]


def test_a_fixed_half_metre_noise_is_worse_than_the_raw_reports_at_2_m():
    """What the learnt noise buys: the same reports with the noise fixed at 0.5 m."""
    times, truth = trajectory(300.0)
    r = reports(times, truth, 2.0, 0.05, 0.2, np.random.default_rng(5))
    fixed = evaluate(r, FIXED)
    assert fixed["fused"] > fixed["raw"] and fixed["nis"] > fixed["band"][1]
