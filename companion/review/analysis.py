"""What a mission did, computed from its log: the figures of the review report.

A plain function of a :class:`~companion.review.tlog.MissionLog` (and, when
given, the mission file's configuration); no I/O.

Interpretations
---------------
* The **track** is the sonar's sensor pose of every scan (``AUV_SONAR_SCAN``
  x, y, z): the pose the map and the planner used in flight. The vehicle's
  own ``LOCAL_POSITION_NED`` reports are shown beside it; they carry the
  navigation noise.
* **Obstacles** are what the sonar reported, merged as the companion merges
  them (:class:`~companion.planning.obstacles.ObstacleMap`); the clearance is
  the track's distance to those estimated surfaces. Ground truth is not in a
  log.
* **Turn violations** (with the mission): moves of the track that break the
  turn and climb limits of Eq. 29-32 relative to the last horizontal move
  (a purely vertical move keeps the heading, as the vehicle's yaw does),
  checked with :func:`~companion.planning.turn_limits.turn_ok`; moves shorter
  than 1 cm (a hold) are skipped.
* **Setpoint miss**: for each setpoint, the distance from it to the track
  pose of the first scan after it. In lockstep a feasible setpoint is flown
  exactly (0 m); in real time it includes one step of latency.
* With the mission configuration, the complete scans are **replayed** into a
  fresh :class:`~companion.maps.perception.PerceptionMaps` (the probability
  map of Eq. 11-17 and the status map of Eq. 23-24) with the camera's
  verdicts folded in as in flight (confirm: p = 1; nothing: Eq. 13). This
  gives the coverage and the total uncertainty (Eq. 18 with k = 1, the
  paper's Table 6 figure) every ``every`` scans, and the fraction of each
  column of cells (north, east; mean over depth) the sonar has seen, and the
  centre (NED m) of the cell each logged gain decision chose.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from companion.config import MissionConfig
from companion.geometry import Grid
from companion.maps.perception import PerceptionMaps
from companion.observations import KIND_OBSTACLE, KIND_TARGET
from companion.planning.obstacles import ObstacleMap
from companion.planning.turn_limits import turn_ok
from companion.review.tlog import Look, MissionLog

__all__ = ["Review", "review", "area_box"]

#: float32 wire positions: a pose this far outside the area still counts as inside (m).
_AREA_TOL = 1e-3


@dataclass
class Review:
    """The review's figures (see the module notes); distances in m, times in s."""

    scans: int
    incomplete_scans: int
    lost_scans: int
    setpoints: int
    duration: float
    path_length: float
    max_speed: float
    times: np.ndarray
    track: np.ndarray
    confirmed: list[tuple[float, np.ndarray]]
    looks_nothing: int
    looks_out_of_range: int
    looks_unanswered: int
    target_contacts: int
    obstacle_contacts: int
    obstacles: np.ndarray
    min_clearance: float | None
    setpoint_miss_median: float | None
    setpoint_miss_max: float | None
    area_exits: int | None = None
    turn_violations: int | None = None
    max_speed_limit: float | None = None
    safety_margin: float | None = None
    curve: list[tuple[int, float, float]] = field(default_factory=list)
    top_view: np.ndarray | None = None
    decision_centres: np.ndarray | None = None

    def summary(self) -> dict:
        """The headline figures (JSON-able)."""
        out = {
            "scans": self.scans, "incomplete_scans": self.incomplete_scans,
            "lost_scans": self.lost_scans, "setpoints": self.setpoints,
            "duration_s": round(self.duration, 1), "path_m": round(self.path_length, 1),
            "max_speed_mps": round(self.max_speed, 3),
            "targets_confirmed": len(self.confirmed),
            "confirmed": [{"time_s": t, "position": [round(float(x), 2) for x in p]}
                          for t, p in self.confirmed],
            "looks_nothing": self.looks_nothing, "looks_out_of_range": self.looks_out_of_range,
            "looks_unanswered": self.looks_unanswered,
            "target_contacts": self.target_contacts, "obstacle_contacts": self.obstacle_contacts,
            "obstacles": [[round(float(x), 2) for x in s] for s in self.obstacles],
            "min_clearance_m": None if self.min_clearance is None else round(self.min_clearance, 2),
            "setpoint_miss_median_m": _round(self.setpoint_miss_median),
            "setpoint_miss_max_m": _round(self.setpoint_miss_max),
            "area_exits": self.area_exits, "turn_violations": self.turn_violations,
        }
        if self.curve:
            out["coverage"] = round(self.curve[-1][1], 4)
            out["total_uncertainty"] = round(self.curve[-1][2], 3)
            out["curve"] = [{"scan": s, "coverage": round(c, 4), "total_uncertainty": round(u, 3)}
                            for s, c, u in self.curve]
        return out


def _round(x: float | None, nd: int = 3) -> float | None:
    return None if x is None else round(x, nd)


def _clearance(track: np.ndarray, spheres: np.ndarray) -> float | None:
    """Smallest distance (m) from a track pose to an obstacle surface; None without either."""
    if len(track) == 0 or len(spheres) == 0:
        return None
    d = np.linalg.norm(track[:, None, :] - spheres[None, :, :3], axis=2) - spheres[None, :, 3]
    return float(d.min())


def _setpoint_miss(times: np.ndarray, track: np.ndarray, setpoints: np.ndarray) -> np.ndarray:
    """Distance from each setpoint to the first track pose after it (see module notes)."""
    if len(setpoints) == 0 or len(times) == 0:
        return np.zeros(0)
    nxt = np.searchsorted(times, setpoints[:, 0], side="right")
    ok = nxt < len(times)
    return np.linalg.norm(track[nxt[ok]] - setpoints[ok, 1:], axis=1)


def _turn_violations(track: np.ndarray, cfg: MissionConfig) -> int:
    """Moves of ``track`` that break Eq. 29-32 (see the module notes)."""
    heading, bad = None, 0
    for move in np.diff(track, axis=0):
        if float(np.linalg.norm(move)) < 0.01:
            continue
        if heading is not None and not turn_ok(heading, move, cfg.planner):
            bad += 1
        if float(np.hypot(move[0], move[1])) > 1e-3 or heading is None:
            heading = move
    return bad


def _judged(lk: Look) -> np.ndarray:
    """Where the camera judged the answered look ``lk`` (the log sets it with the result)."""
    if lk.judged is None:
        raise ValueError(f"camera look {lk.request_id} has the result {lk.result!r} but no position")
    return lk.judged


def _replay(log: MissionLog, cfg: MissionConfig, every: int,
            on_progress: Callable[[float], None] | None) -> tuple[list, np.ndarray]:
    """Coverage and total uncertainty every ``every`` complete scans; the seen fraction per column."""
    maps = PerceptionMaps(cfg)
    grid = maps.grid
    verdicts = sorted(((lk.time, lk) for lk in log.looks if lk.result in ("confirmed", "nothing")),
                      key=lambda x: x[0])
    vi, curve, step = 0, [(0, maps.coverage, maps.total_uncertainty)], 0
    scans = [a.scan for a in log.scans if a.scan is not None]
    for scan in scans:
        while vi < len(verdicts) and verdicts[vi][0] <= scan.time:
            lk = verdicts[vi][1]
            where = _judged(lk) if lk.result == "confirmed" else lk.position
            if grid.contains(where):
                cell = int(grid.ned_to_flat(where))
                (maps.confirm if lk.result == "confirmed" else maps.reject)(cell)
            vi += 1
        maps.observe(scan, step)
        step += 1
        if step % every == 0 or step == len(scans):
            curve.append((step, maps.coverage, maps.total_uncertainty))
            if on_progress is not None:
                on_progress(step / len(scans))
    return curve, maps.seen_fraction.reshape(grid.shape).mean(axis=2)


def area_box(cfg: MissionConfig) -> tuple[np.ndarray, np.ndarray]:
    """The area's low and high NED corners (m)."""
    lo = np.asarray(cfg.area.origin, dtype=float)
    return lo, lo + np.asarray(cfg.area.size, dtype=float)


def review(log: MissionLog, cfg: MissionConfig | None = None, every: int = 600,
           on_progress: Callable[[float], None] | None = None) -> Review:
    """The figures of one mission's log (see the module notes); ``on_progress(fraction)``
    now and then during the map replay."""
    if every < 1:
        raise ValueError(f"every must be >= 1 scan, got {every}")
    times = np.array([a.time_ms / 1000.0 for a in log.scans])
    track = np.array([a.position for a in log.scans], dtype=float).reshape(-1, 3)
    steps = np.linalg.norm(np.diff(track, axis=0), axis=1)
    dts = np.diff(times)
    speed = float((steps[dts > 0] / dts[dts > 0]).max()) if np.any(dts > 0) else 0.0
    scans = [a.scan for a in log.scans if a.scan is not None]
    kinds = np.concatenate([s.kinds for s in scans]) if scans else np.empty(0, dtype=np.int64)
    om = ObstacleMap()
    om.add_contacts(c for s in scans for c in s.obstacles)
    spheres = np.array(om.spheres, dtype=float).reshape(-1, 4)
    miss = _setpoint_miss(times, track, log.setpoints)
    results = [lk.result for lk in log.looks]
    r = Review(
        scans=len(log.scans),
        incomplete_scans=sum(a.scan is None for a in log.scans),
        lost_scans=log.lost_scans,
        setpoints=len(log.setpoints),
        duration=float(times[-1] - times[0]) if len(times) else 0.0,
        path_length=float(steps.sum()),
        max_speed=speed,
        times=times,
        track=track,
        confirmed=[(lk.time, _judged(lk)) for lk in log.looks if lk.result == "confirmed"],
        looks_nothing=results.count("nothing"),
        looks_out_of_range=results.count("out of range"),
        looks_unanswered=results.count(None),
        target_contacts=int((kinds == KIND_TARGET).sum()),
        obstacle_contacts=int((kinds == KIND_OBSTACLE).sum()),
        obstacles=spheres,
        min_clearance=_clearance(track, spheres),
        setpoint_miss_median=float(np.median(miss)) if len(miss) else None,
        setpoint_miss_max=float(miss.max()) if len(miss) else None,
    )
    if cfg is not None:
        lo, hi = area_box(cfg)
        outside = np.any((track < lo - _AREA_TOL) | (track > hi + _AREA_TOL), axis=1)
        r.area_exits = int(outside.sum())
        r.max_speed_limit = cfg.planner.speed
        r.safety_margin = cfg.planner.safety_margin
        r.turn_violations = _turn_violations(track, cfg)
        r.curve, r.top_view = _replay(log, cfg, every, on_progress)
        grid = Grid(tuple(cfg.area.origin), tuple(cfg.area.size), cfg.area.cell)
        cells = np.array([d.cell for _, d in log.decisions], dtype=float).reshape(-1, 3)
        r.decision_centres = grid.centre(cells)
    return r
