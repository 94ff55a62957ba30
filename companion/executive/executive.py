"""The mission executive: the one state machine that turns a vehicle's scans into setpoints.

It drives a :class:`~companion.strategies.Searcher` (maps, suspects, planner:
the paper's section 6 loop) over any :class:`~companion.executive.backend.Backend`
— the MAVLink link or the simulator in-process — so the two give the same
mission step for step. For each observation from the backend:

1. **paused** — the vehicle is not engaged (a pilot switched it out of GUIDED
   or disarmed it): no search step, the step is answered with
   :meth:`Backend.skip_step`;
2. **search step** — the searcher folds in the scan (None when it was
   incomplete) and any scans that waited behind it (``Observation.earlier``:
   the backend fell behind; counted as ``backlog_scans``), the camera verdict
   and the position, and returns a setpoint
   and perhaps a camera request; a gain decision taken at the step is
   handed to :meth:`Backend.explain` (the log's decision explanation); its events (suspect approached, target
   confirmed, ...) go to the operator;
3. **camera** — a request is sent before the setpoint, so its verdict can
   come back with the next scan;
4. **ending** — the search is done (``expected_targets`` confirmed, nothing
   left to search): :meth:`Backend.finish` with the ``on_done`` action and no
   setpoint for the step; or the step limit is reached after the step's
   setpoint was sent; or the backend ends the mission itself;
5. **watchdog** — when the backend reports no scan or position for
   ``watchdog`` vehicle seconds (:class:`Stale`), the vehicle is told to hold
   where it is (a position-only target is held for ever by ArduSub, so the
   vehicle's own failsafe may never fire) and the operator is told once; the
   next scan resumes the search;
6. **abort** — the backend raises :class:`~companion.executive.backend.MissionAborted`
   (a ground station aborted the mission): the mission ends as "aborted",
   and whoever runs the executive gives the vehicle its on-exit action.

The total uncertainty (Eq. 18) is sampled every :data:`UNCERTAINTY_EVERY`
steps before the step (Table 6), and once more at the step limit when it
falls on a sample.
"""

from __future__ import annotations

import signal
import threading
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from types import FrameType
from typing import Any

import numpy as np

from companion.executive.backend import Backend, MissionAborted, Observation, Severity, Stale
from companion.strategies import Searcher, StepInput

__all__ = ["UNCERTAINTY_EVERY", "RESUME_WINDOW", "ON_DONE", "StepRecord", "MissionRecord", "MissionExecutive"]

#: Table 6 samples the total uncertainty every 600 steps.
UNCERTAINTY_EVERY = 600
#: vehicle s: an observation this much older than a resumed record's last step is from a vehicle
#: clock started again, not the step taken before the restart
RESUME_WINDOW = 60.0
#: What the vehicle does when the search is done.
ON_DONE = ("hold", "surface")


@dataclass(frozen=True)
class StepRecord:
    """One step: index, vehicle time (s), planner position and setpoint (NED m), mode, request."""

    step: int
    time: float
    position: np.ndarray
    setpoint: np.ndarray
    mode: str
    camera_request: np.ndarray | None

    def __getstate__(self) -> tuple:
        """Pickled with plain floats, not an array each: a checkpoint holds every step's record,
        and an array each made it ten times slower to write (343 ms at 12,000 steps)."""
        req = self.camera_request
        return (self.step, self.time, self.position.tolist(), self.setpoint.tolist(), self.mode,
                None if req is None else req.tolist())

    def __setstate__(self, state: tuple) -> None:
        step, t, position, setpoint, mode, req = state
        for name, value in (("step", step), ("time", t), ("position", np.array(position)),
                            ("setpoint", np.array(setpoint)), ("mode", mode),
                            ("camera_request", None if req is None else np.array(req))):
            object.__setattr__(self, name, value)


@dataclass
class MissionRecord:
    """What one mission did, as the companion saw it.

    ``end``: "done" (the search ended itself), "max_steps", "vehicle" (the
    backend ended it), "aborted" (the operator aborted it) or "stopped"
    (interrupted); ``last_time``: vehicle time
    (s) of the last search step; ``found``: confirmed target
    positions (NED m); ``unseen``: the status map's sample points never in
    view at the end; ``uncertainty``: total uncertainty every
    :data:`UNCERTAINTY_EVERY` steps; ``backlog_scans``: scans folded in
    without a step of their own (they waited behind a newer one);
    ``records``: every step (when kept);
    ``core_seconds``: wall time of each search step (when timed).
    """

    steps: int = 0
    last_time: float | None = None
    end: str = ""
    found: list[list[float]] = field(default_factory=list)
    false_suspects: int = 0
    coverage: float = 0.0
    unseen: int = 0
    uncertainty: list[float] = field(default_factory=list)
    incomplete_scans: int = 0
    backlog_scans: int = 0
    paused_steps: int = 0
    watchdog_trips: int = 0
    stall_goals: int = 0
    turn_violations: int = 0
    records: list[StepRecord] = field(default_factory=list)
    core_seconds: list[float] = field(default_factory=list)


_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class _StopSignals:
    """SIGINT and SIGTERM held back while a step is taken: a stop request (a handler raising
    KeyboardInterrupt) lands between two steps, never half-way through the maps' update (where,
    inside a compiled kernel, it would also surface as a SystemError). For the whole run (a
    context manager) the handlers in place are swapped for one that passes a signal on to them
    at once between steps and, within a step (``stepping``), notes it for :meth:`step_done` to
    pass on. A signal mask would not do: numpy's BLAS threads take a signal the main thread
    blocks. Swapped once a run, not at every step (four system calls). Off the main thread,
    where Python runs no handler, or unless ``enabled``, nothing is held."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled and threading.current_thread() is threading.main_thread()
        self.stepping = False
        self._old: dict[int, Any] = {}
        self._caught: list[tuple[int, FrameType | None]] = []

    def __enter__(self) -> _StopSignals:
        if self.enabled:
            self._old = {s: signal.signal(s, self._on_signal) for s in _STOP_SIGNALS}
        return self

    def __exit__(self, *exc: object) -> None:
        for s, handler in self._old.items():
            if signal.getsignal(s) == self._on_signal:  # not replaced meanwhile (a handler
                signal.signal(s, handler)               # may have set SIG_DFL for a second one)

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        if self.stepping:
            self._caught.append((signum, frame))
        else:
            self._pass_on(signum, frame)

    def _pass_on(self, signum: int, frame: FrameType | None) -> None:
        handler = self._old[signal.Signals(signum)]
        if callable(handler):
            handler(signum, frame)
        elif handler != signal.SIG_IGN:  # the default action (None: a handler not from Python)
            signal.signal(signum, signal.SIG_DFL)
            signal.raise_signal(signum)

    def step_done(self) -> None:
        """The step has ended: pass on the first stop request it held (later ones add
        nothing)."""
        self.stepping = False
        if self._caught:
            signum, frame = self._caught[0]
            self._caught.clear()
            self._pass_on(signum, frame)


class MissionExecutive:
    """Runs one mission of ``searcher`` over ``backend`` (see the module docstring).

    ``max_steps``: search steps before giving up; ``watchdog``: vehicle s
    without scan or position before holding; ``on_done``: "hold" or
    "surface"; ``record_steps``: keep a :class:`StepRecord` per step;
    ``timing``: keep each search step's wall time; ``on_step(step, searcher)``:
    called after every search step (progress display, checkpoints, tests);
    ``record``: the record of the mission so far, to carry on a search resumed
    from a checkpoint (its step count, counters and samples go on from there).
    ``hold_signals``: hold SIGINT/SIGTERM back while a step is taken (:class:`_StopSignals`;
    a process whose stop handler raises, as the companion's).
    A resumed mission skips (answers without a search step) observations not
    newer than the record's last step — the scan the vehicle sends again
    because the step was taken just before the crash — unless they are more
    than :data:`RESUME_WINDOW` s older: that is a vehicle clock started again
    (a reboot), and the search simply carries on.
    """

    def __init__(
        self, searcher: Searcher, backend: Backend, *, max_steps: int, watchdog: float = 3.0,
        on_done: str = "hold", record_steps: bool = True, timing: bool = False,
        on_step: Callable[[int, Searcher], None] | None = None,
        record: MissionRecord | None = None, hold_signals: bool = False,
    ) -> None:
        if not max_steps >= 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        if not watchdog > 0:
            raise ValueError(f"watchdog must be > 0 s, got {watchdog}")
        if on_done not in ON_DONE:
            raise ValueError(f"on_done must be one of {ON_DONE}, got {on_done!r}")
        self.searcher, self.backend = searcher, backend
        self.max_steps, self.watchdog, self.on_done = max_steps, watchdog, on_done
        self.record_steps, self.timing, self.on_step = record_steps, timing, on_step
        self.hold_signals = hold_signals
        self.record = MissionRecord() if record is None else replace(record, end="")
        self._resumed_after = self.record.last_time
        self.holding = False

    def run(self) -> MissionRecord:
        """Run until the mission ends; the record (also when the backend raises)."""
        try:
            with _StopSignals(self.hold_signals) as signals:
                while not self.record.end:
                    try:
                        obs = self.backend.next_observation(self.watchdog)
                    except MissionAborted:
                        self.record.end = "aborted"
                        break
                    if obs is None:
                        self.record.end = "vehicle"
                    elif isinstance(obs, Stale):
                        self._hold(obs)
                    else:
                        signals.stepping = True
                        try:
                            self._step(obs)
                        finally:
                            signals.step_done()
        finally:
            self._close()
        return self.record

    def _sample_uncertainty(self) -> None:
        if self.record.steps % UNCERTAINTY_EVERY == 0:
            self.record.uncertainty.append(round(float(self.searcher.maps.total_uncertainty), 3))

    def _step(self, obs: Observation) -> None:
        r, b = self.record, self.backend
        if self.holding:
            self.holding = False
            b.say("companion: scans back, search resumed", Severity.INFO)
        r.incomplete_scans += (obs.scan is None) + sum(s is None for s in obs.earlier)
        if self._taken_before_restart(obs.time):
            b.skip_step(obs.time)
            return
        # waiting scans taken before the restart are in the maps already
        earlier = tuple(s for s in obs.earlier
                        if s is not None and not self._taken_before_restart(s.time))
        self._resumed_after = None
        if not obs.engaged:
            r.paused_steps += 1
            b.skip_step(obs.time)
            return
        self._sample_uncertainty()
        step = r.steps
        t0 = _time.perf_counter() if self.timing else 0.0
        out = self.searcher.step(StepInput(step=step, time=obs.time, position=obs.position,
                                           scan=obs.scan, verdict=obs.verdict, yaw=obs.yaw,
                                           earlier=earlier))
        r.backlog_scans += len(earlier)
        if self.timing:
            r.core_seconds.append(_time.perf_counter() - t0)
        decision = self.searcher.last_decision
        if decision is not None and decision.step == step:
            b.explain(decision, obs.time)
        for event in out.events:  # suspects approached, targets confirmed, ...: live on the GCS
            b.say(f"companion: {event}", Severity.INFO)
        if out.confirm_request is not None:
            b.request_camera(out.confirm_request, obs.time)
        if self.record_steps:
            r.records.append(StepRecord(step, obs.time, obs.position, out.setpoint, out.mode.value,
                                        out.confirm_request))
        r.steps += 1
        r.last_time = obs.time
        if self.on_step is not None:
            self.on_step(step, self.searcher)
        if out.done:
            r.end = "done"
            b.finish("done", out.setpoint, obs.time, self.on_done)
            return
        b.send_setpoint(out.setpoint, obs.time)
        if r.steps >= self.max_steps:
            r.end = "max_steps"
            self._sample_uncertainty()
            b.finish("max_steps", None, obs.time, self.on_done)

    def _taken_before_restart(self, t: float) -> bool:
        """A resumed mission's observation at ``t`` was stepped before the restart (see the
        class docstring)."""
        after = self._resumed_after
        return after is not None and after - RESUME_WINDOW < t <= after

    def _hold(self, stale: Stale) -> None:
        if not self.holding:
            self.holding = True
            self.record.watchdog_trips += 1
            self.backend.say(f"companion: no {stale.what} for {stale.age:.1f} s, holding",
                             Severity.WARNING)
        self.backend.hold(stale.time)

    def _close(self) -> None:
        r, s = self.record, self.searcher
        r.end = r.end or "stopped"
        r.found = [np.round(p, 2).tolist() for p in s.found]
        r.false_suspects = s.tracker.false_suspects
        r.coverage = float(s.maps.coverage)
        r.unseen = int(s.maps.status.seen.size - s.maps.status.counts.sum())
        r.stall_goals = s.stall_goals
        r.turn_violations = s.planner.turn_violations
