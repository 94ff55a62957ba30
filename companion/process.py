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
from companion.executive import CompanionOptions, MavlinkBackend, MissionExecutive, MissionRecord
from companion.strategies import STRATEGIES, Searcher

__all__ = ["CompanionOptions", "CompanionResult", "Companion", "run_companion"]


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
    statustexts: list[tuple[int, int, str]] = field(default_factory=list)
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
            "targets_confirmed": len(self.found), "false_suspects": self.false_suspects,
            "coverage": round(self.coverage, 4), "path_m": round(self.path_length, 1),
            "incomplete_scans": self.incomplete_scans, "lost_scans": self.lost_scans,
            "lost_contacts": self.lost_contacts, "pose_accepted": self.pose_accepted,
            "pose_rejected": self.pose_rejected, "pose_resets": self.pose_resets,
            "watchdog_trips": self.watchdog_trips, "vehicle_reboots": self.reboots,
            "paused_steps": self.paused_steps, "messages_sent": self.sent,
            "messages_received": self.received,
        }


class Companion:
    """One companion session over one link; :meth:`run` it once.

    The link opens at construction, so a vehicle started afterwards is heard
    from its first message. ``filter`` is the backend's pose filter.
    """

    def __init__(self, cfg: MissionConfig, opts: CompanionOptions,
                 on_step: Callable[[int, Searcher], None] | None = None) -> None:
        self.cfg, self.opts = cfg, opts
        self.searcher = STRATEGIES[opts.strategy](cfg)
        self.backend = MavlinkBackend(cfg, opts)
        limit = cfg.mission.max_steps if opts.max_steps is None else opts.max_steps
        self.executive = MissionExecutive(self.searcher, self.backend, max_steps=limit,
                                          watchdog=opts.watchdog, on_done=opts.on_done,
                                          on_step=on_step)
        self.filter = self.backend.filter

    def run(self) -> CompanionResult:
        """Connect, search until done or ``max_steps``, close the link; the result."""
        b = self.backend
        try:
            b.connect()
            self.executive.run()
        finally:
            b.close()
        r = self.executive.record
        f, a = b.filter, b.assembler
        return CompanionResult(
            **{k.name: getattr(r, k.name) for k in dataclasses.fields(MissionRecord)},
            sysid=b.sysid, lost_scans=a.lost_scans, lost_contacts=a.lost_contacts,
            pose_accepted=f.accepted, pose_rejected=f.rejected, pose_resets=f.resets,
            reboots=b.reboots,
            statustexts=b.statustexts, sent=b.link.sent, received=b.link.received)


def run_companion(cfg: MissionConfig, opts: CompanionOptions,
                  on_step: Callable[[int, Searcher], None] | None = None) -> CompanionResult:
    """Run one companion session (see :class:`Companion`) and return what it did."""
    return Companion(cfg, opts, on_step).run()
