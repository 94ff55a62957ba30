"""Pose filter accuracy and consistency over noise x outliers x dropouts.

    python benchmarks/pose_filter.py        # prints the results section (markdown)

The path is the software vehicle's own kinematics (:func:`sim_vehicle.kinematics.step_toward`,
the default motion limits: 2 m/s, 30 deg direct turns, 30 deg climb) flying a lawnmower of
150 m legs with depth changes, 1 s steps, positions in between linear as the vehicle's
telemetry is; reports come at 4 Hz as the vehicle sends them. Each report is the true
position plus N(0, noise^2) per axis, or, with the outlier rate, a gross error of exactly
``OUTLIER_M`` in a random direction, or, with the dropout rate, missing.

Per cell (one seed each, the same path):

* raw RMSE: the good reports (those truth marks as not outliers) against the true position;
* fused RMSE: the filter's estimate right after each of those same reports (so both are
  measured at the same instants; the estimate at the outliers' instants is in ``fused_all``);
* NIS: the mean Mahalanobis d^2 of the accepted updates and the 95 % band of the mean of that
  many chi2(3) draws, ``[chi2.ppf(0.025, 3N), chi2.ppf(0.975, 3N)] / N``;
* the filter's rejections by reason and its restarts; and, for contrast, the fused RMSE of the
  same filter with the noise fixed as it was before it was learnt online: report sigma 0.5 m,
  acceleration variance 2 m^2/s^4 (:data:`FIXED`).
"""

from __future__ import annotations

import itertools
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.stats import chi2  # type: ignore[import-untyped]  # (filterpy depends on scipy)

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from companion.estimation.pose_filter import PoseFilter, PoseFilterParams  # noqa: E402
from sim_vehicle.kinematics import VehicleState, step_toward  # noqa: E402
from sim_vehicle.truth import MotionTruth  # noqa: E402

RATE = 4.0  # Hz, the software vehicle's LOCAL_POSITION_NED stream
OUTLIER_M = 50.0
NOISES = (0.5, 1.0, 2.0)
OUTLIERS = (0.01, 0.05, 0.20)
DROPOUTS = (0.0, 0.20, 0.50)
DURATION = 600.0  # s of mission per cell
FIXED = PoseFilterParams(sigma=0.5, sigma_min=0.5, sigma_max=0.5, q=2.0, q_min=2.0, q_max=2.0)


def lawnmower(legs: int, length: float = 150.0, spacing: float = 30.0) -> list[np.ndarray]:
    """Waypoints of a lawnmower of ``legs`` legs, each leg 10 m deeper or shallower than the last."""
    pts = []
    for k in range(legs):
        depth = 20.0 + 10.0 * (k % 3)
        east = spacing * k
        ends = (0.0, length) if k % 2 == 0 else (length, 0.0)
        pts += [np.array([n, east, depth]) for n in ends]
    return pts


def trajectory(duration: float, limits: MotionTruth | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(report times (s), true NED positions (m)) at :data:`RATE` over ``duration`` s."""
    limits = limits or MotionTruth()
    steps = int(np.ceil(duration / limits.step))
    waypoints = iter(lawnmower(legs=1 + int(duration * limits.speed / 150.0)))
    goal = next(waypoints)
    state = VehicleState(position=np.array([0.0, 0.0, 20.0]))
    path = [state.position]
    for _ in range(steps):
        while np.linalg.norm(goal - state.position) < 1e-6:
            goal = next(waypoints)
        state = step_toward(state, goal, limits.step, limits)
        path.append(state.position)
    nodes = np.arange(len(path)) * limits.step
    times = np.arange(int(duration * RATE)) / RATE
    truth = np.column_stack([np.interp(times, nodes, np.array(path)[:, i]) for i in range(3)])
    return times, truth


@dataclass(frozen=True)
class Reports:
    """What the vehicle sends: times (s), positions (m), and which of them truth calls outliers."""

    times: np.ndarray
    truth: np.ndarray
    positions: np.ndarray
    outlier: np.ndarray


def reports(times: np.ndarray, truth: np.ndarray, noise: float, outliers: float, dropouts: float,
            rng: np.random.Generator) -> Reports:
    """Noisy reports of ``truth`` with the given outlier and dropout rates (see the module docstring)."""
    n = len(times)
    kept = rng.random(n) >= dropouts
    bad = rng.random(n) < outliers
    err = rng.normal(0.0, noise, size=(n, 3))
    jump = rng.normal(size=(n, 3))
    err[bad] = OUTLIER_M * jump[bad] / np.linalg.norm(jump[bad], axis=1, keepdims=True)
    return Reports(times[kept], truth[kept], (truth + err)[kept], bad[kept])


def rmse(err: np.ndarray) -> float:
    """Root mean square of the 3-D error vectors ``err`` (n, 3)."""
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def nis_band(n: int) -> tuple[float, float]:
    """95 % band of the mean of ``n`` chi2(3) values."""
    return float(chi2.ppf(0.025, 3 * n) / n), float(chi2.ppf(0.975, 3 * n) / n)


def evaluate(r: Reports, params: PoseFilterParams | None = None) -> dict:
    """Run a filter over ``r``: RMSEs, NIS, rejections (see the module docstring)."""
    f = PoseFilter(params)
    est = np.empty_like(r.positions)
    d2 = []
    for k, (t, z) in enumerate(zip(r.times, r.positions, strict=True)):
        if f.update(float(t), z) and f.accepted > 1:  # the first report initialises: no d^2
            d2.append(f.last_d2)
        est[k] = f.position
    good = ~r.outlier
    lo, hi = nis_band(len(d2))
    nis = float(np.mean(d2))
    return {"reports": len(r.times), "raw": rmse(r.positions[good] - r.truth[good]),
            "fused": rmse(est[good] - r.truth[good]), "fused_all": rmse(est - r.truth),
            "nis": nis, "band": [lo, hi], "nis_ok": lo <= nis <= hi, "updates": len(d2),
            "rejections": dict(f.rejections), "resets": f.resets, "clock_resets": f.clock_resets,
            "sigma": np.sqrt(f.noise).tolist()}


def cell(noise: float, outliers: float, dropouts: float, duration: float = DURATION,
         seed: int = 0) -> dict:
    """One grid cell: the adaptive filter and the fixed-noise one on the same reports."""
    times, truth = trajectory(duration)
    r = reports(times, truth, noise, outliers, dropouts, np.random.default_rng(seed))
    out = evaluate(r)
    out["fixed"] = evaluate(r, FIXED)["fused"]
    out["outliers_sent"] = int(r.outlier.sum())
    return out


def section(duration: float = DURATION) -> tuple[str, dict]:
    """The results section (markdown) and its raw figures."""
    raw: dict = {}
    rows = []
    grid = itertools.product(NOISES, OUTLIERS, DROPOUTS)
    for seed, (noise, out_rate, drop) in enumerate(grid):
        c = cell(noise, out_rate, drop, duration, seed)
        raw[f"noise {noise} outliers {out_rate} dropouts {drop}"] = c
        rej = c["rejections"]
        rows.append(
            f"| {noise} | {100 * out_rate:.0f} % | {100 * drop:.0f} % | {c['raw']:.3f} | "
            f"{c['fused']:.3f} | {c['fixed']:.3f} | {c['nis']:.3f} | "
            f"{c['band'][0]:.3f}-{c['band'][1]:.3f} | {c['updates']} | "
            f"{c['outliers_sent']} / {rej.get('outlier', 0)} | {c['resets']} | "
            f"{'/'.join(f'{s:.2f}' for s in c['sigma'])} |")
    worst = max(c["fused"] / c["raw"] for c in raw.values())
    nis_ok = sum(c["nis_ok"] for c in raw.values())
    text = "\n".join([
        f"Pose filter (`companion.estimation.PoseFilter`, default parameters): {duration:.0f} s "
        f"of the software vehicle's kinematics on a lawnmower (2 m/s, 30 deg turns, depth "
        f"changes), reports at {RATE:.0f} Hz with N(0, noise^2) per axis, outliers "
        f"{OUTLIER_M:.0f} m in a random direction, dropouts; one seed per cell "
        f"(`python benchmarks/pose_filter.py`). RMSE (3-D, m) of the raw good reports and of the "
        f"fused estimate at the same instants (outliers excluded from both); *fixed 0.5 m* is the "
        f"same filter with the noise fixed (report sigma 0.5 m, q = 2 m^2/s^4, the former "
        f"defaults). NIS: mean d^2 of the accepted "
        f"updates and the 95 % band of the mean of that many chi2(3) values.",
        "",
        "| noise (m) | outliers | dropouts | raw RMSE | fused RMSE | fixed 0.5 m | NIS mean | "
        "NIS 95 % band | updates | outliers sent / gated | restarts | learnt sigma n/e/d (m) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        f"Worst fused / raw RMSE ratio {worst:.3f}; NIS mean inside its band in {nis_ok} of "
        f"{len(raw)} cells.",
    ])
    return text, raw


if __name__ == "__main__":
    print(section()[0])
