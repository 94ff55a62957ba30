"""Constant-velocity Kalman filter fusing the vehicle's position reports (filterpy).

The autopilot's ``LOCAL_POSITION_NED`` reports are noisy (by an amount the
message does not say), now and then wildly wrong (an acoustic-positioning
multipath jump), sometimes missing, and their timestamps are not to be
trusted blindly (a reboot restarts the clock, a corrupt field says 49 days).
This filter keeps an estimate of the vehicle's NED position and velocity from
them:

* it **predicts** with a constant-velocity model over the time between the
  reports' own vehicle timestamps (``time_boot_ms``), never the companion's
  wall clock, so it behaves the same at real time, ``--speedup`` and lockstep;
* it **updates** with each report whose Mahalanobis distance to the
  prediction is inside a chi-square gate, and **rejects** the others as
  outliers (the state is then just the prediction);
* it **learns the reports' noise** from the accepted reports themselves
  (below), unless a report carries its own variance;
* a dropout (no report) is nothing to do: the next report predicts over the
  longer interval;
* when the last ``follow_after`` outliers agree with each other (a fresh
  start from the first fuses the others through the gate) the filter follows
  them at once (a real jump of the vehicle's position source, e.g. a USBL fix
  after a long outage, or a turn the model missed); random outliers do not
  agree; after ``reset_after`` consecutive outliers it restarts from the
  latest one whatever they are (it must not lock itself out for ever);
* a report it cannot use is **dropped, counted by reason**
  (:attr:`PoseFilter.rejections`) and changes no state: a non-finite time or
  position (``nonfinite``), a reported variance that is not > 0
  (``variance``), the time the state is already at (``repeat``, a duplicated
  message), a time before it (``backward``) or more than ``max_dt`` after it
  (``future``). A single bad timestamp thus neither moves the filter's clock
  nor shuts out the reports after it; ``clock_reset_after`` backward/future
  reports in a row are a real clock jump (the vehicle rebooted, or its
  position source was silent for longer than ``max_dt``) and the filter
  restarts from the latest one.

State (filterpy layout, column vectors)::

    x = [n, e, d, vn, ve, vd]^T      (m, m/s; NED, z down)

Equations (Bar-Shalom, Li, Kirubarajan, *Estimation with Applications to
Tracking and Navigation*, 2001, sec. 6.3.3, discrete white-noise
acceleration, as filterpy's ``Q_discrete_white_noise``; Labbe, *Kalman and
Bayesian Filters in Python*, ch. 6-8)::

    F(dt) = [[I, dt I], [0, I]]                      (6x6)
    Q(dt) = q [[dt^4/4 I, dt^3/2 I], [dt^3/2 I, dt^2 I]]
    H     = [I 0]                                    (3x6)
    R     = diag(r_n, r_e, r_d)                      (3x3, per-axis report variance)

    predict:  x = F x              P = F P F' + Q
    innovate: y = z - H x          S = H P H' + R
    gate:     d^2 = y' S^-1 y  <=  gate     (chi-square, 3 degrees of freedom;
                                              a NaN d^2 is outside the gate)
    update:   K = P H' S^-1        x = x + K y
              P = (I - K H) P (I - K H)' + K R K'       (Joseph form)

Report noise and process noise, learnt online (covariance matching: Mehra,
*Approaches to adaptive filtering*, IEEE Trans. Automatic Control 17, 1972,
here as a stochastic approximation with fading memory). The model's axes are
independent (``F``, ``Q``, ``R`` and so ``P`` and ``S`` are per axis), so
each axis ``i`` has its report variance ``r_i`` and acceleration variance
``q_i``; ``Q(dt)`` above is per axis with ``q = q_i``. After each accepted
update without a reported variance, with the innovation ``y`` and its
covariance ``S`` of that update::

    l_i = y_i^2 / S_ii - 1                      (0 on average when S is right)
    r_i <- r_i (1 + a l_i)                      a = 1 / min(n, memory)
    q_i <- q_i (1 + a l_i (1 - r_i / S_ii))
    r_i <- clip(r_i, sigma_min^2, sigma_max^2)   q_i <- clip(q_i, q_min, q_max)

``n`` counts the samples, the priors ``sigma^2`` and ``q`` being the first,
so the estimate is first the running mean of its samples, then an
exponentially fading one. Both settle where ``E[y_i^2 / S_ii] = 1``, i.e.
where the mean ``d^2`` is 3: the filter's own consistency. ``q_i`` moves by
the prediction's share of ``S`` (long gaps, turns) and hardly when the report
noise dominates; the multiplicative form keeps both positive (``l_i >= -1``
and ``a <= 1/2``), where the additive innovation form
``r <- r + a (y y' - H P H' - r)`` goes negative from a too large start and
then gates good reports out. Outliers do not enter (only gated reports do),
nor does the first update after a start (its ``S`` is the start's velocity
guess ``sigma_v0``, not ``q``);
the estimates are kept across restarts (a position jump is no news about the
noise). A report's own variance (scalar or per axis, e.g. the diagonal of
ODOMETRY's ``pose_covariance``), clipped to the same bounds, is used as
``R`` for that report instead and changes no estimate; a NaN variance means
"unknown" (the MAVLink convention) and the estimate is used.

Restarts from one report are tentative: until such a state (the first one
included) has fused a second report, a single outlier restarts it again from
that report, so a start on an outlier costs one report, not ``reset_after``.

The pure functions :func:`cv_model`, :func:`gated_update`, :func:`start_state`,
:func:`matched_noise` and :func:`report_noise` are the math; :class:`PoseFilter`
is the stateful object over a ``filterpy.kalman.KalmanFilter``. Neither has sockets, clocks or
globals.

Note for filterpy 2.x: measurement vectors are not reshaped for you; ``z``
must be a ``(3, 1)`` column or the state is silently broadcast to ``(6, 3)``.
Everything here reshapes ``z`` before calling filterpy.
"""

# ruff: noqa: N803, N806  (the textbook letters F, P, Q, H, R, S, K are kept)

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from filterpy.kalman import predict as kf_predict
from filterpy.kalman import update as kf_update
from numpy.typing import ArrayLike

__all__ = ["PoseFilterParams", "PoseFilter", "cv_model", "gated_update", "start_state",
           "matched_noise", "report_noise", "H", "CHI2_3DOF_999"]

#: chi-square 99.9 % quantile, 3 degrees of freedom: a 3-D innovation beyond it is an outlier
CHI2_3DOF_999 = 16.266

#: measurement matrix: the reports measure position only
H = np.hstack([np.eye(3), np.zeros((3, 3))])


@dataclass(frozen=True)
class PoseFilterParams:
    """Filter tuning.

    ``sigma``: prior 1-sigma error of one position report per axis (m), where
    the online estimate starts (it halves at most per report at first, and
    grows as fast as the reports pass the gate: a start in the middle of the
    expected range converges within tens of reports either way);
    ``sigma_min``, ``sigma_max``: bounds of the estimated (or reported)
    1-sigma (m); equal bounds fix the report noise at that value;
    ``q``: prior variance of the (piecewise constant) acceleration between
    two reports (m^2/s^4), per axis; ``q_min``, ``q_max`` its bounds (equal:
    fixed) — the software vehicle changes velocity by up to ~1 m/s at a step
    start (a 30 deg turn at 2 m/s) and not at all on a straight leg; below
    ``q_min = 1`` with exact reports (``sigma_min = 0.1``) such a turn falls
    outside the gate;
    ``memory``: reports the noise estimates average over (fading memory);
    ``gate``: Mahalanobis d^2 above which a report is an outlier;
    ``reset_after``: consecutive outliers after which the filter restarts
    from the latest report;
    ``follow_after``: consecutive outliers that agree with each other (a
    fresh start from the first fuses the others) after which the filter
    follows them at once (a real jump, or a turn the model missed);
    ``max_dt``: a report more than this after the state's time (s) is a bad
    timestamp, not a dropout;
    ``clock_reset_after``: consecutive backward or future reports after which
    the filter restarts from the latest one;
    ``sigma_v0``: initial 1-sigma velocity uncertainty (m/s).
    """

    sigma: float = 1.0
    sigma_min: float = 0.1
    sigma_max: float = 10.0
    q: float = 1.0
    q_min: float = 1.0
    q_max: float = 20.0
    memory: int = 100
    gate: float = CHI2_3DOF_999
    reset_after: int = 8
    follow_after: int = 3
    max_dt: float = 10.0
    clock_reset_after: int = 4
    sigma_v0: float = 2.0

    def __post_init__(self) -> None:
        for name in ("sigma", "sigma_min", "sigma_max", "q", "q_min", "q_max", "gate", "max_dt",
                     "sigma_v0"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"pose filter: {name} must be finite and > 0, got {value}")
        for lo, mid, hi in (("sigma_min", "sigma", "sigma_max"), ("q_min", "q", "q_max")):
            if not getattr(self, lo) <= getattr(self, mid) <= getattr(self, hi):
                raise ValueError(f"pose filter: need {lo} <= {mid} <= {hi}, got "
                                 f"{getattr(self, lo)}, {getattr(self, mid)}, {getattr(self, hi)}")
        for name, least in (("memory", 1), ("reset_after", 1), ("follow_after", 2),
                            ("clock_reset_after", 1)):
            if getattr(self, name) < least:
                raise ValueError(f"pose filter: {name} must be >= {least}, got {getattr(self, name)}")


@lru_cache(maxsize=64)
def _unit_model(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(F, Q for a unit acceleration variance) over ``dt`` s, read-only: the reports of a
    stream mostly come at a few fixed intervals, so each pair is built once."""
    F = np.eye(6)
    F[:3, 3:] = dt * np.eye(3)
    # filterpy's block form with the state ordered by derivative: [n e d vn ve vd]
    Q = Q_discrete_white_noise(dim=2, dt=dt, var=1.0, block_size=3, order_by_dim=False)
    F.flags.writeable = Q.flags.writeable = False
    return F, Q


def cv_model(dt: float, q: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(F, Q) of the constant-velocity model over ``dt`` s, acceleration variance ``q``
    (m^2/s^4, one for all axes or one per axis); ``F`` is read-only."""
    F, Q = _unit_model(float(dt))
    # Q only couples an axis' position with its own velocity, so per-axis variances scale
    # its blocks
    s = np.empty(6)
    s[:3] = s[3:] = np.asarray(q, dtype=float)  # one for all axes or one per axis, twice
    np.sqrt(s, out=s)
    return F, Q * np.outer(s, s)


def gated_update(
    x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray, gate: float
) -> tuple[np.ndarray, np.ndarray, float, bool]:
    """One gated measurement update: ``(x, P, d2, accepted)``.

    ``x`` (6, 1) and ``P`` (6, 6) are the prior; ``z`` is a position (3,) or
    (3, 1); when the squared Mahalanobis distance ``d2`` of the innovation
    exceeds ``gate``, or is NaN, the prior is returned unchanged.
    """
    z = np.asarray(z, dtype=float).reshape(3, 1)
    # y = z - H x ;  S = H P H' + R ;  d^2 = y' S^-1 y  (H x and H P H' are the position rows)
    y = z - x[:3]
    S = P[:3, :3] + R
    d2 = float((y.T @ np.linalg.solve(S, y))[0, 0])
    if not d2 <= gate:  # so that a NaN is an outlier too
        return x, P, d2, False
    x, P = kf_update(x, P, z, R, H)
    return x, P, d2, True


def matched_noise(
    r: np.ndarray, q: np.ndarray, y: np.ndarray, s: np.ndarray, a: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis report and acceleration variances ``(r, q)`` after one accepted report whose
    innovation was ``y`` (3,) with variances ``s = diag(S)`` (3,), sample weight ``a`` in
    (0, 1/2]; not yet clipped (see the module docstring)."""
    lam = y**2 / s - 1.0
    return r * (1.0 + a * lam), q * (1.0 + a * lam * (1.0 - r / s))


def start_state(z: ArrayLike, R: np.ndarray, sigma_v0: float) -> tuple[np.ndarray, np.ndarray]:
    """``(x, P)`` of a start at the report ``z`` (m) of variance ``R`` (3, 3), velocity unknown
    (zero, 1-sigma ``sigma_v0`` m/s)."""
    x = np.vstack([np.asarray(z, dtype=float).reshape(3, 1), np.zeros((3, 1))])
    return x, np.diag([*np.diag(R), *[sigma_v0**2] * 3])


def report_noise(var: ArrayLike | None, p: PoseFilterParams) -> np.ndarray | None:
    """``R`` (3, 3) from a report's own variance (m^2, a scalar or one per axis), clipped to
    ``p``'s bounds; None when it is None or NaN (unknown); ValueError when it is not finite
    and > 0."""
    if var is None:
        return None
    v = np.asarray(var, dtype=float).reshape(-1)
    if v.size not in (1, 3):
        raise ValueError(f"pose filter: a variance is a scalar or one per axis, got {v.size} values")
    if np.isnan(v).any():
        return None
    if not (np.isfinite(v) & (v > 0)).all():
        raise ValueError(f"pose filter: a variance must be finite and > 0, got {v}")
    return np.diag(np.clip(np.broadcast_to(v, (3,)), p.sigma_min**2, p.sigma_max**2))


class PoseFilter:
    """Stateful pose fuser around ``filterpy.kalman.KalmanFilter`` (see the module docstring).

    Attributes (read-only for callers):

    ``kf``          the filterpy filter (``kf.x`` (6, 1), ``kf.P`` (6, 6), ``kf.R`` the
                    report noise estimate as a (3, 3) matrix, ...)
    ``noise``       the per-axis report variance estimate (m^2), shape (3,)
    ``accel``       the per-axis acceleration variance estimate (m^2/s^4), shape (3,)
    ``time``        vehicle time (s) the state refers to; None before the first report
    ``last_fix``    vehicle time (s) of the last accepted (or reset) report; None before
    ``accepted``    reports fused (the first, initialising one included)
    ``rejections``  reports not fused, by reason: ``outlier``, ``nonfinite``, ``variance``,
                    ``repeat``, ``backward``, ``future`` (see the module docstring)
    ``rejected``    the outliers among them (``rejections["outlier"]``)
    ``resets``, ``clock_resets``   restarts after a position jump, after a clock jump
    ``last_d2``     Mahalanobis d^2 of the latest gated report
    """

    def __init__(self, params: PoseFilterParams | None = None) -> None:
        p = self.params = params or PoseFilterParams()
        self.kf = KalmanFilter(dim_x=6, dim_z=3)
        self.kf.H = H.copy()
        self.noise = np.full(3, p.sigma**2)
        self.accel = np.full(3, p.q)
        self.kf.R = np.diag(self.noise)
        self._samples = 1  # the priors count as one sample of the estimates
        self.time: float | None = None
        self.last_fix: float | None = None
        self.accepted = self.resets = self.clock_resets = 0
        self.rejections: Counter[str] = Counter()
        self.last_d2 = 0.0
        self._streak = self._clock_streak = 0
        self._fused = 0  # reports fused since the last (re)start
        #: the latest reports gated out in a row (t, z, R), at most follow_after of them
        self._gated: list[tuple[float, np.ndarray, np.ndarray | None]] = []

    @property
    def initialised(self) -> bool:
        return self.time is not None

    @property
    def rejected(self) -> int:
        """Reports gated out as outliers."""
        return self.rejections["outlier"]

    @property
    def position(self) -> np.ndarray:
        """Estimated NED position (m) at :attr:`time`, shape (3,)."""
        return self.kf.x[:3, 0].copy()

    @property
    def velocity(self) -> np.ndarray:
        """Estimated NED velocity (m/s) at :attr:`time`, shape (3,)."""
        return self.kf.x[3:, 0].copy()

    def position_at(self, t: float) -> np.ndarray:
        """Predicted NED position (m) at vehicle time ``t`` (s), state unchanged."""
        if self.time is None:
            raise RuntimeError("pose filter has no report yet")
        if not math.isfinite(t):
            raise ValueError(f"pose filter: time must be finite, got {t}")
        F, Q = cv_model(max(t - self.time, 0.0), self.accel)
        x, _ = kf_predict(self.kf.x, self.kf.P, F, Q)
        return x[:3, 0].copy()

    def reset(self, t: float, z: ArrayLike, R: np.ndarray | None = None) -> None:
        """Start over at position ``z`` (m) at vehicle time ``t`` (s), velocity unknown (zero).

        ``R`` (3, 3) is that report's variance (default: the noise estimate).
        """
        self.kf.x, self.kf.P = start_state(z, self.kf.R if R is None else R, self.params.sigma_v0)
        self.time = self.last_fix = t
        self._streak = self._clock_streak = 0
        self._fused = 1
        self._gated = []

    def follows(self, t: float) -> bool:
        """Whether a report stamped ``t`` (s) is on the filter's clock (within ``max_dt`` of it)."""
        return self.time is None or abs(t - self.time) <= self.params.max_dt

    def restart_clock(self, t: float, z: ArrayLike) -> None:
        """The caller knows the vehicle's clock jumped to ``t`` (s; its own clock checks believed
        it): start over there at ``z`` (counted in ``clock_resets``) instead of waiting for
        ``clock_reset_after`` reports."""
        self.clock_resets += 1
        self.reset(t, np.asarray(z, dtype=float).reshape(3))

    def predict(self, t: float) -> None:
        """Advance the state to vehicle time ``t`` (s); a time not in (time, time + max_dt] is ignored."""
        if self.time is None or not self.time < t <= self.time + self.params.max_dt:
            return
        F, Q = cv_model(t - self.time, self.accel)
        self.kf.predict(F=F, Q=Q)
        self.time = t

    def update(self, t: float, z: ArrayLike, var: ArrayLike | None = None) -> bool:
        """Fuse the report ``z`` (NED m) stamped ``t`` (vehicle s); True when accepted.

        ``var`` (m^2, optional): the report's own variance, a scalar or one per
        axis; None or NaN: use the online estimate. The first report
        initialises the filter; a report the filter cannot use is counted in
        :attr:`rejections` and changes no state (False); an outlier leaves the
        prediction (False). See the module docstring for the restarts.
        """
        z = np.asarray(z, dtype=float).reshape(3)
        if not (math.isfinite(t) and np.isfinite(z).all()):
            return self._reject("nonfinite")
        try:
            R = report_noise(var, self.params)
        except ValueError:
            return self._reject("variance")
        if self.time is None:
            self.reset(t, z, R)
            self.accepted += 1
            return True
        if t == self.time:
            return self._reject("repeat")
        if not self.time < t <= self.time + self.params.max_dt:
            self._reject("backward" if t < self.time else "future")
            self._clock_streak += 1
            if self._clock_streak >= self.params.clock_reset_after:
                self.clock_resets += 1
                self.reset(t, z, R)
            return False
        self._clock_streak = 0
        self.predict(t)
        kf = self.kf
        x, P, self.last_d2, ok = gated_update(kf.x, kf.P, z, kf.R if R is None else R, self.params.gate)
        track = None
        if not ok:
            n = self.params.follow_after
            self._gated = [*self._gated[1 - n:], (t, z, R)]
            track = self._track(self._gated) if len(self._gated) == n else None
            if track is not None:  # they agree with each other, not with the state: follow them
                self.resets += 1
                self.reset(*self._gated[0])
                x, P, self.last_d2 = track
                self.time, self._fused, ok = t, n - 1, True
        if ok:
            if R is None and self._fused > 1 and track is None:  # not from a fresh start
                self._learn(z)
            kf.x, kf.P = x, P
            self.accepted += 1
            self.last_fix = t
            self._streak = 0
            self._fused += 1
            self._gated = []
            return True
        self._reject("outlier")
        self._streak += 1
        if self._streak >= (self.params.reset_after if self._fused > 1 else 1):
            self.resets += 1
            self.reset(t, z, R)
        return False

    def _track(self, reports: list[tuple[float, np.ndarray, np.ndarray | None]]
               ) -> tuple[np.ndarray, np.ndarray, float] | None:
        """``(x, P, d2)`` of a fresh start at the first of ``reports`` (t, z, R) that fuses all the
        others through the gate, or None when one of them is gated out."""
        p = self.params
        t0, z0, R0 = reports[0]
        x, P = start_state(z0, self.kf.R if R0 is None else R0, p.sigma_v0)
        d2 = 0.0
        for t, z, R in reports[1:]:
            F, Q = cv_model(t - t0, self.accel)
            x, P = kf_predict(x, P, F, Q)
            x, P, d2, ok = gated_update(x, P, z, self.kf.R if R is None else R, p.gate)
            if not ok:
                return None
            t0 = t
        return x, P, d2

    def _reject(self, reason: str) -> bool:
        self.rejections[reason] += 1
        return False

    def _learn(self, z: np.ndarray) -> None:
        """One sample of the noise estimates from the prior in ``kf`` (see the module docstring)."""
        p, kf = self.params, self.kf
        y = z - kf.x[:3, 0]  # as in gated_update
        s = np.diag(kf.P)[:3] + self.noise
        self._samples = min(self._samples + 1, p.memory)
        r, q = matched_noise(self.noise, self.accel, y, s, 1.0 / self._samples)
        self.noise = np.clip(r, p.sigma_min**2, p.sigma_max**2)
        self.accel = np.clip(q, p.q_min, p.q_max)
        kf.R = np.diag(self.noise)
