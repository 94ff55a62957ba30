"""The companion process: the mission executive over MAVLink (the product's imperative shell).

:class:`Companion` joins three pieces and adds nothing of its own: the
searcher of the chosen strategy, the :class:`~companion.executive.MavlinkBackend`
(set-up, observations, setpoints over the link) and the
:class:`~companion.executive.MissionExecutive` that drives one with the
other, exactly as the in-process harness drives it over the simulator. See
those modules for what happens when.

It adds the two things a process that may die has to do:

* **checkpoints** (:mod:`companion.checkpoint`): with a
  :class:`~companion.checkpoint.CheckpointPolicy`, the search resumes from its
  checkpoint when there is one of the same mission, and a checkpoint is
  written every ``every`` steps and at the end, however the mission ends;
* **stopping**: a ``KeyboardInterrupt`` (SIGINT, and SIGTERM as the command
  line maps it) while the search runs ends the mission as "stopped", applies
  the ``on_exit`` action — ``hold`` where the vehicle is (default: the
  vehicle stays in GUIDED holding a position target, where a pilot or the
  vehicle's own failsafes can take it over), ``surface`` (SURFACE mode) or
  ``disarm`` — and returns the result as any other ending does. A ground
  station's abort (:mod:`companion.control`) ends the mission as "aborted"
  and applies the same ``on_exit`` action.

A ground station's parameter set reaches the search through :meth:`Companion._retune`:
the new mission is handed to the searcher's components
(:func:`companion.control.retune`) and the watchdog to the executive.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from companion.checkpoint import Checkpoint, CheckpointPolicy, fingerprint, save
from companion.cli_args import ON_EXIT
from companion.config import MissionConfig
from companion.control import Tuning, retune
from companion.estimation.pose_filter import PoseFilter
from companion.executive import CompanionOptions, MavlinkBackend, MissionExecutive, MissionRecord
from companion.executive.backend import Severity
from companion.link import LinkError
from companion.strategies import STRATEGIES, Searcher

__all__ = ["CompanionOptions", "CompanionResult", "Companion", "run_companion", "matched_speed",
           "ON_EXIT"]


@dataclass
class CompanionResult(MissionRecord):
    """What one MAVLink mission did, as the companion saw it: the mission and the link."""

    sysid: int = 0
    lost_scans: int = 0
    lost_contacts: int = 0
    scan_resyncs: int = 0
    pose_accepted: int = 0
    pose_rejected: int = 0
    pose_resets: int = 0
    reboots: int = 0
    resumed_at: int | None = None
    planned_speed: float = 0.0
    statustexts: list[tuple[int, int, str]] = field(default_factory=list)
    rejected: dict[str, int] = field(default_factory=dict)
    sent: int = 0
    received: int = 0

    @property
    def path_length(self) -> float:
        """Length (m) of the polyline through the step positions."""
        if len(self.records) < 2:
            return 0.0
        p = np.array([r.position for r in self.records])
        return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())

    def summary(self) -> dict:
        """The headline figures (JSON-able)."""
        return {
            "sysid": self.sysid, "steps": self.steps, "end": self.end,
            "planned_speed": self.planned_speed,
            "targets_confirmed": len(self.found), "false_suspects": self.false_suspects,
            "coverage": round(self.coverage, 4), "path_m": round(self.path_length, 1),
            "incomplete_scans": self.incomplete_scans, "lost_scans": self.lost_scans,
            "backlog_scans": self.backlog_scans,
            "lost_contacts": self.lost_contacts, "scan_resyncs": self.scan_resyncs,
            "pose_accepted": self.pose_accepted,
            "pose_rejected": self.pose_rejected, "pose_resets": self.pose_resets,
            "watchdog_trips": self.watchdog_trips, "vehicle_reboots": self.reboots,
            "paused_steps": self.paused_steps, "resumed_at_step": self.resumed_at,
            "messages_sent": self.sent,
            "messages_received": self.received, "rejected": self.rejected,
        }


def matched_speed(cfg: MissionConfig, vehicle_speed: float | None) -> MissionConfig:
    """``cfg`` with the planned speed lowered to what the vehicle can fly (its ``WPNAV_SPEED``).

    The planner's step (speed x step time) then follows the vehicle: a step the
    vehicle cannot fly would be flown short, every step, and the plan (turn
    limits, arrival) would be about a vehicle that is not there. The mission's
    speed stays the upper bound.
    """
    if vehicle_speed is None or not 0 < vehicle_speed < cfg.planner.speed:
        return cfg
    return dataclasses.replace(cfg, planner=dataclasses.replace(cfg.planner, speed=vehicle_speed))


class Companion:
    """One companion session over one link; :meth:`run` it once.

    The link opens at construction, so a vehicle started afterwards is heard
    from its first message. The searcher is made before the vehicle is engaged
    (its set-up can take seconds) and made again once connected if the mission as
    flown differs, with the planned speed matched to the vehicle
    (:func:`matched_speed`) or a ground station's parameters: ``cfg`` is the
    mission as flown — unless it is resumed from ``checkpoint`` (see the module
    docstring; a checkpoint of another mission raises
    :class:`~companion.checkpoint.CheckpointError` here, before the link is
    opened). ``on_exit``: one of :data:`ON_EXIT`.
    """

    def __init__(self, cfg: MissionConfig, opts: CompanionOptions,
                 on_step: Callable[[int, Searcher], None] | None = None, *,
                 checkpoint: CheckpointPolicy | None = None, on_exit: str = "hold") -> None:
        if on_exit not in ON_EXIT:
            raise ValueError(f"on_exit must be one of {ON_EXIT}, got {on_exit!r}")
        self.resumed = None if checkpoint is None else checkpoint.resume(cfg, opts.strategy)
        self.cfg, self.opts, self.on_step = cfg, opts, on_step
        self.policy, self.on_exit = checkpoint, on_exit
        self.fingerprint = fingerprint(cfg, opts.strategy)
        self.executive: MissionExecutive | None = None
        self.backend = MavlinkBackend(cfg, opts)

    @property
    def filter(self) -> PoseFilter:
        """The backend's pose filter (a new one after a vehicle reboot)."""
        return self.backend.filter

    def run(self) -> CompanionResult:
        """Connect, search until done, ``max_steps`` or stopped, close the link; the result."""
        b, o = self.backend, self.opts
        r = self.resumed
        try:
            # the strategy's set-up (the tour's lane layout: seconds on a machine's first
            # mission over a section) is done before the vehicle is engaged, not while it
            # waits in GUIDED for its first setpoint and the link goes unread
            ready = STRATEGIES[o.strategy](self.cfg) if r is None else None
            b.connect()
            # the mission as flown: any parameter a ground station set already, the vehicle's speed
            self.cfg = b.cfg = matched_speed(b.control.tuning.cfg, b.vehicle_speed())
            limit = self.cfg.mission.max_steps if o.max_steps is None else o.max_steps
            if r is not None and self.policy is not None:
                self.searcher = r.searcher
                if r.pose_filter is not None:
                    b.filter = r.pose_filter
                b.say(f"companion: resumed at step {r.record.steps} from {self.policy.path}",
                      Severity.INFO)
            elif ready is not None and ready.cfg == self.cfg:
                self.searcher = ready
            else:  # flown otherwise than planned (the set-up itself is remembered: fast again)
                self.searcher = STRATEGIES[o.strategy](self.cfg)
            self.executive = MissionExecutive(self.searcher, b, max_steps=limit,
                                              watchdog=o.watchdog, on_done=o.on_done,
                                              on_step=self._on_step,
                                              record=None if r is None else r.record,
                                              hold_signals=True)
            b.control.searcher, b.control.on_tuning = self.searcher, self._retune
            self._retune(dataclasses.replace(b.control.tuning, cfg=self.cfg))
            try:
                if self.executive.run().end == "aborted":
                    self._stop("aborted by the ground station")
            except KeyboardInterrupt:
                self._stop("stopped")
        finally:
            if self.executive is not None:
                self._checkpoint()
            b.close()
        rec = self.executive.record
        f, a = b.filter, b.assembler
        return CompanionResult(
            **{k.name: getattr(rec, k.name) for k in dataclasses.fields(MissionRecord)},
            sysid=b.sysid, lost_scans=a.lost_scans, lost_contacts=a.lost_contacts,
            scan_resyncs=a.resyncs,
            pose_accepted=f.accepted, pose_rejected=f.rejected, pose_resets=f.resets,
            reboots=b.reboots, resumed_at=None if self.resumed is None else self.resumed.record.steps,
            planned_speed=self.cfg.planner.speed, statustexts=b.statustexts,
            rejected=b.rejections.as_dict(), sent=b.link.sent, received=b.link.received)

    def _on_step(self, step: int, searcher: Searcher) -> None:
        if self.policy is not None and (step + 1) % self.policy.every == 0:
            self._checkpoint()
        if self.on_step is not None:
            self.on_step(step, searcher)

    def _checkpoint(self) -> None:
        if self.policy is None or self.executive is None:
            return
        save(self.policy.path, Checkpoint(
            self.fingerprint, self.opts.strategy, self.searcher, self.executive.record,
            self.backend.filter))

    def _retune(self, tuning: Tuning) -> None:
        """A ground station's parameter set: the searcher and the executive carry on with it."""
        self.backend.control.tuning = tuning
        self.cfg = self.backend.cfg = tuning.cfg
        retune(self.searcher, tuning.cfg)
        if self.executive is not None:
            self.executive.watchdog = tuning.live.watchdog

    def _stop(self, why: str) -> None:
        """Stopped (``why``) mid-search: tell the vehicle the ``on_exit`` action (best effort: the
        vehicle may be the reason we stop)."""
        b, wait = self.backend, min(self.opts.timeout, 2.0)
        if b.cmd is None:
            return
        try:
            if self.on_exit == "hold":
                b.hold(b.cache.now or 0.0)
            elif self.on_exit == "surface":
                b.cmd.set_mode("SURFACE", timeout=wait)
            else:
                b.cmd.disarm(timeout=wait)
            b.say(f"companion: {why}, vehicle told to {self.on_exit}", Severity.WARNING)
        except LinkError as exc:
            print(f"companion: {why}; {self.on_exit} not confirmed: {exc}", file=sys.stderr)


def run_companion(cfg: MissionConfig, opts: CompanionOptions,
                  on_step: Callable[[int, Searcher], None] | None = None, *,
                  checkpoint: CheckpointPolicy | None = None,
                  on_exit: str = "hold") -> CompanionResult:
    """Run one companion session (see :class:`Companion`) and return what it did."""
    return Companion(cfg, opts, on_step, checkpoint=checkpoint, on_exit=on_exit).run()
