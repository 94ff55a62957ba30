"""The pose filter: hand-checked numbers, the pure functions beside the class, a property."""

# ruff: noqa: N806  (textbook letters)

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import predict as kf_predict
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.estimation.pose_filter import H, PoseFilter, PoseFilterParams, cv_model, gated_update


def test_cv_model_by_hand():
    F, Q = cv_model(0.5, 2.0)
    assert F[0, 3] == F[1, 4] == F[2, 5] == 0.5 and np.trace(F) == 6
    # q [[dt^4/4, dt^3/2], [dt^3/2, dt^2]] per axis with q = 2, dt = 0.5
    assert Q[0, 0] == pytest.approx(0.03125) and Q[0, 3] == pytest.approx(0.125)
    assert Q[3, 3] == pytest.approx(0.5) and Q[0, 1] == 0.0 and Q[0, 4] == 0.0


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


def test_outlier_gated_then_reset_after_a_persistent_jump():
    f = PoseFilter()
    t = _moving(f, 40)
    before = f.accepted
    assert not f.update(t + 0.25, np.array([2.0 * (t + 0.25) + 20.0, 5.0, 0.0]))
    assert f.rejected == 1 and f.accepted == before
    assert f.position == pytest.approx([2.0 * (t + 0.25), 0.0, 0.0], abs=1e-3)  # the prediction
    # the jump persists: after reset_after rejections in a row the filter believes it
    for k in range(2, f.params.reset_after + 1):
        tk = t + 0.25 * k
        f.update(tk, np.array([2.0 * tk + 20.0, 5.0, 0.0]))
    assert f.resets == 1 and f.position == pytest.approx([2.0 * tk + 20.0, 5.0, 0.0])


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
        F, Q = cv_model(t - f.time, f.params.q)
        x_prior, P_prior = kf_predict(f.kf.x, f.kf.P, F, Q)
        ok = f.update(t, z)
        P = f.kf.P
        assert f.kf.x.shape == (6, 1)
        np.testing.assert_allclose(P, P.T, atol=1e-9)
        assert np.all(np.linalg.eigvalsh(P) > 0)
        if ok:
            assert np.trace(H @ P @ H.T) <= np.trace(H @ P_prior @ H.T) + 1e-9
        elif f.resets == 0:
            np.testing.assert_allclose(f.kf.x, x_prior, atol=1e-9)
