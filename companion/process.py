"""The companion process: the mission executive over MAVLink (the product's imperative shell).

:class:`Companion` joins three pieces and adds nothing of its own: the
searcher of the chosen strategy, the :class:`~companion.executive.MavlinkBackend`
(set-up, observations, setpoints over the link) and the
:class:`~companion.executive.MissionExecutive` that drives one with the
other, exactly as the in-process harness drives it over the simulator. See
those modules for what happens when.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from companion.config import MissionConfig
from companion.estimation.pose_filter import PoseFilter
from companion.executive import CompanionOptions, MavlinkBackend, MissionExecutive, MissionRecord
from companion.strategies import STRATEGIES, Searcher

__all__ = ["CompanionOptions", "CompanionResult", "Companion", "run_companion", "matched_speed"]


@dataclass
class CompanionResult(MissionRecord):
    """What one MAVLink mission did, as the companion saw it: the mission and the link."""

    sysid: int = 0
    lost_scans: int = 0
    lost_contacts: int = 0
    pose_accepted: int = 0
    pose_rejected: int = 0
    pose_resets: int = 0
    reboots: int = 0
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
            "lost_contacts": self.lost_contacts, "pose_accepted": self.pose_accepted,
            "pose_rejected": self.pose_rejected, "pose_resets": self.pose_resets,
            "watchdog_trips": self.watchdog_trips, "vehicle_reboots": self.reboots,
            "paused_steps": self.paused_steps, "messages_sent": self.sent,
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
    from its first message. The searcher is made once connected, with the
    planned speed matched to the vehicle (:func:`matched_speed`): ``cfg`` is the
    mission as flown.
    """

    def __init__(self, cfg: MissionConfig, opts: CompanionOptions,
                 on_step: Callable[[int, Searcher], None] | None = None) -> None:
        self.cfg, self.opts, self.on_step = cfg, opts, on_step
        self.backend = MavlinkBackend(cfg, opts)

    @property
    def filter(self) -> PoseFilter:
        """The backend's pose filter (a new one after a vehicle reboot)."""
        return self.backend.filter

    def run(self) -> CompanionResult:
        """Connect, search until done or ``max_steps``, close the link; the result."""
        b, o = self.backend, self.opts
        try:
            b.connect()
            self.cfg = b.cfg = matched_speed(self.cfg, b.vehicle_speed())
            limit = self.cfg.mission.max_steps if o.max_steps is None else o.max_steps
            self.searcher = STRATEGIES[o.strategy](self.cfg)
            self.executive = MissionExecutive(self.searcher, b, max_steps=limit,
                                              watchdog=o.watchdog, on_done=o.on_done,
                                              on_step=self.on_step)
            self.executive.run()
        finally:
            b.close()
        r = self.executive.record
        f, a = b.filter, b.assembler
        return CompanionResult(
            **{k.name: getattr(r, k.name) for k in dataclasses.fields(MissionRecord)},
            sysid=b.sysid, lost_scans=a.lost_scans, lost_contacts=a.lost_contacts,
            pose_accepted=f.accepted, pose_rejected=f.rejected, pose_resets=f.resets,
            reboots=b.reboots, planned_speed=self.cfg.planner.speed,
            statustexts=b.statustexts, rejected=b.rejections.as_dict(), sent=b.link.sent,
            received=b.link.received)


def run_companion(cfg: MissionConfig, opts: CompanionOptions,
                  on_step: Callable[[int, Searcher], None] | None = None) -> CompanionResult:
    """Run one companion session (see :class:`Companion`) and return what it did."""
    return Companion(cfg, opts, on_step).run()
