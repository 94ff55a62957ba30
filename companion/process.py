"""The companion process: the search core driven over MAVLink (the product's imperative shell).

It mirrors :func:`companion.runner.run_trial` with the vehicle on the other
end of a MAVLink link instead of the simulator's models in-process:

1. wait for the autopilot's HEARTBEAT and take its system id (component 191,
   heartbeats ``MAV_TYPE_ONBOARD_CONTROLLER`` / ``MAV_AUTOPILOT_INVALID`` at
   1 Hz of vehicle time); apply any ``PARAM_SET``; switch to GUIDED and arm
   (each COMMAND_ACK checked: :class:`~companion.link.CommandDenied` /
   :class:`~companion.link.LinkTimeout` otherwise);
2. for each sonar scan (``AUV_SONAR_SCAN`` + its contacts, assembled by
   :class:`~companion.link.ScanAssembler`): call :meth:`Searcher.step` with the
   scan, last step's camera verdict and the vehicle's position; send the
   camera request, if any, then the setpoint (``SET_POSITION_TARGET_LOCAL_NED``,
   ``MAV_FRAME_LOCAL_NED``, type_mask 0x0DF8) stamped with the scan's
   ``time_boot_ms`` — in ``--lockstep`` that setpoint is the step's answer;
3. stop when the searcher is done (hold there, or switch to SURFACE) or after
   ``max_steps`` steps.

**Which position where.** The *map* always uses the scan's own sensor pose
(``AUV_SONAR_SCAN.x/y/z``): it says which volume was looked at, and the
contacts were placed from that same pose. The *planner* (the ``position`` of
:class:`StepInput`: heading, approach distance, potential field) uses, by
default (``planner_pose="scan"``), that same sensor pose too, so the planner's
clearance to obstacles is measured in the frame the obstacle contacts were
measured in; the software vehicle's sensor pose is its true position, which is
also what the batch runner uses, so the two give the same mission.
``planner_pose="filter"`` plans from the fused estimate of
``LOCAL_POSITION_NED`` instead (:class:`~companion.estimation.PoseFilter`,
predicted to the scan's time and clipped into the area — near the start
corner an estimate can lie a few decimetres outside the box, which the maps
cannot index), for sonar drivers that stamp a raw, noisy pose.

**Latency (real time only).** A setpoint that reaches the vehicle during a step
is flown from the next step (ArduSub likewise flies from where it is when the
target arrives). Planning each step from where the vehicle *is* would then
lose half the speed (measured: 398 m in 400 steps at ``--speedup 20``
instead of ~800 m). Outside lockstep the planner therefore plans from the
last setpoint sent — where the vehicle will be when the new setpoint starts
to be flown — as long as the vehicle is tracking: its position (scan pose or
estimate, as above) within ``TRACKING_TOLERANCE`` of the setpoint before last.
Otherwise (a failsafe stopped it, a command was not flown) it plans from the
position itself. In lockstep the vehicle waits for each answer, so there is
no latency and the planner uses the position as it is.
Either way the filter runs on every position report: it gives the hold
position of the watchdog and of a step whose scan was incomplete, and its
statistics (reports fused, outliers gated) are in the result.

**Time.** Everything is vehicle time (``time_boot_ms``): the step's time, the
1 Hz heartbeat, the watchdog. Only waits for a dead link are wall-clock
(``timeout``, ``link_timeout``), since in lockstep the vehicle's clock stops
while it waits for us.

**Watchdog.** When no scan or no position report has arrived for ``watchdog``
vehicle seconds while searching, the companion holds: it sends the latest
position estimate as the setpoint (once per vehicle second) and a STATUSTEXT;
the first new scan resumes the search. (ArduSub holds a position-only target
for ever when setpoints stop, so the vehicle's own failsafe is not enough.)

**Pilot takes over.** While the vehicle is not in GUIDED or not armed (a
ground station switched it), the search is paused: no searcher steps, no
setpoints; in lockstep each step is answered with ``AUV_STEP_DONE``.

**Incomplete scans** (contacts lost on the link) step the searcher without a
scan, so the map never reads a lost contact as "nothing there". A scan is
finished as incomplete when the next summary or later telemetry arrives, or
in lockstep after ``resend`` wall seconds with nothing received.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.config import MissionConfig
from companion.dialect import mavlink
from companion.estimation.pose_filter import PoseFilter, PoseFilterParams
from companion.link import (
    AssembledScan,
    Commands,
    LinkTimeout,
    MessageCache,
    ScanAssembler,
    Transport,
    verdict_from_msg,
)
from companion.link.codec import ned
from companion.link.statustext import StatusTextAssembler
from companion.observations import Verdict
from companion.strategies import STRATEGIES, Searcher, StepInput

__all__ = ["CompanionOptions", "CompanionResult", "StepRecord", "Companion", "run_companion",
           "COMPANION_COMPONENT"]

COMPANION_COMPONENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
AUTOPILOT = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
SENSORS = mavlink.MAV_COMP_ID_PERIPHERAL  # 158
GUIDED = 4  # ArduSub custom_mode
#: m: off the setpoint before last by at most this, the vehicle is taken to be tracking the setpoints
TRACKING_TOLERANCE = 1.0


@dataclass(frozen=True)
class CompanionOptions:
    """How to run the companion.

    ``connect``: pymavlink connection string; ``sysid``: the vehicle's system id
    (None: the first autopilot heartbeat's); ``lockstep``: answer every step;
    ``tlog``: telemetry log to write; ``max_steps``: stop after this many steps
    (None: the mission's ``max_steps``); ``planner_pose``: ``"scan"`` or
    ``"filter"`` (see the module docstring); ``watchdog``: vehicle s without
    scan or pose before holding; ``on_done``: ``"hold"`` or ``"surface"``;
    ``params``: PARAM_SETs to apply first; ``timeout``: wall s for each command
    answer and for the first heartbeat; ``link_timeout``: wall s without any
    message before giving up; ``resend``: wall s between command resends;
    ``signing_key``: MAVLink 2 signing key (32 bytes; :mod:`companion.link.signing`).
    """

    connect: str
    strategy: str = "paper"
    sysid: int | None = None
    lockstep: bool = False
    tlog: Path | None = None
    max_steps: int | None = None
    planner_pose: str = "scan"
    watchdog: float = 3.0
    on_done: str = "hold"
    params: tuple[tuple[str, float], ...] = ()
    pose_filter: PoseFilterParams = field(default_factory=PoseFilterParams)
    timeout: float = 10.0
    link_timeout: float = 30.0
    resend: float = 0.5
    signing_key: bytes | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise ValueError(f"unknown strategy {self.strategy!r} (known: {', '.join(STRATEGIES)})")
        if self.planner_pose not in ("scan", "filter"):
            raise ValueError(f"planner_pose must be 'scan' or 'filter', got {self.planner_pose!r}")
        if self.on_done not in ("hold", "surface"):
            raise ValueError(f"on_done must be 'hold' or 'surface', got {self.on_done!r}")
        if not self.watchdog > 0:
            raise ValueError(f"watchdog must be > 0 s, got {self.watchdog}")


@dataclass(frozen=True)
class StepRecord:
    """One step: index, vehicle time (ms), planner position and setpoint (NED m), mode, request."""

    step: int
    time_ms: int
    position: np.ndarray
    setpoint: np.ndarray
    mode: str
    camera_request: np.ndarray | None


@dataclass
class CompanionResult:
    """What one MAVLink mission did, as the companion saw it."""

    sysid: int
    steps: int = 0
    end: str = ""
    records: list[StepRecord] = field(default_factory=list)
    found: list[list[float]] = field(default_factory=list)
    false_suspects: int = 0
    coverage: float = 0.0
    incomplete_scans: int = 0
    lost_scans: int = 0
    lost_contacts: int = 0
    pose_accepted: int = 0
    pose_rejected: int = 0
    pose_resets: int = 0
    watchdog_trips: int = 0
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
            "watchdog_trips": self.watchdog_trips, "messages_sent": self.sent,
            "messages_received": self.received,
        }


class Companion:
    """One companion session over one link (see the module docstring); :meth:`run` it once."""

    def __init__(self, cfg: MissionConfig, opts: CompanionOptions,
                 on_step: Callable[[int, Searcher], None] | None = None) -> None:
        limit = cfg.mission.max_steps if opts.max_steps is None else opts.max_steps
        self.cfg, self.opts, self.limit, self.on_step = cfg, opts, limit, on_step
        self.searcher = STRATEGIES[opts.strategy](cfg)
        self.filter = PoseFilter(opts.pose_filter)
        self.assembler = ScanAssembler()
        self.texts = StatusTextAssembler()
        self.cache = MessageCache()
        self.link = Transport(opts.connect, system=opts.sysid or 1, component=COMPANION_COMPONENT,
                              tlog=opts.tlog, signing_key=opts.signing_key)
        self.link.listeners += [self.cache.update, self._on_message]
        self.cmd: Commands | None = None
        self.result = CompanionResult(sysid=0)
        self.scans: deque[AssembledScan] = deque()
        self.sent_setpoints: deque[np.ndarray] = deque(maxlen=2)
        self.verdict: Verdict | None = None
        self.request_id = 0
        self.step = 0
        self.guided = False
        self.last_scan_ms: int | None = None
        self.started_ms = 0
        self.holding = False
        self._last_hold_s = -1
        self._last_beat_s = -1

    # --- incoming --------------------------------------------------------------------------

    def _on_message(self, msg: Any) -> None:
        """Listener: fold each vehicle message into the filter, the assembler, the state."""
        if not self.result.sysid:
            self._adopt(msg)
        sysid = self.result.sysid
        if not sysid or msg.get_srcSystem() != sysid:
            return
        comp, kind = msg.get_srcComponent(), msg.get_type()
        if comp == AUTOPILOT and kind == "LOCAL_POSITION_NED":
            self.filter.update(msg.time_boot_ms / 1000.0, ned(msg))
        elif comp == AUTOPILOT and kind == "HEARTBEAT":
            self.guided = (msg.custom_mode == GUIDED
                           and bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED))
        elif comp == SENSORS and kind in ("AUV_SONAR_SCAN", "AUV_SONAR_CONTACT"):
            self.scans.extend(self.assembler.add(msg))
        elif comp == SENSORS and kind == "AUV_CAMERA_VERDICT" and msg.request_id == self.request_id:
            self.verdict = verdict_from_msg(msg)
        elif kind == "STATUSTEXT" and (text := self.texts.add(msg)) is not None:
            self.result.statustexts.append((self.cache.now_ms or 0, msg.severity, text))

    def _adopt(self, msg: Any) -> None:
        """Take the system id of the first autopilot HEARTBEAT (of ``opts.sysid`` if given)."""
        if (msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == AUTOPILOT
                and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID
                and self.opts.sysid in (None, msg.get_srcSystem())):
            sysid = msg.get_srcSystem()
            self.result.sysid = sysid
            self.link.set_system(sysid)
            self.cache.system = sysid
            self.cmd = Commands(self.link, target_system=sysid, resend=self.opts.resend)

    # --- outgoing --------------------------------------------------------------------------

    def _heartbeat(self) -> None:
        """Our HEARTBEAT once per vehicle second."""
        now = self.cache.now
        sec = -1 if now is None else int(now)
        if self.cmd is not None and sec > self._last_beat_s:
            self._last_beat_s = sec
            self.cmd.heartbeat()

    def _text(self, text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> None:
        assert self.cmd is not None
        self.cmd.statustext(text=text, severity=severity)

    # --- the session -----------------------------------------------------------------------

    def connect(self) -> None:
        """Wait for the autopilot's heartbeat, apply the PARAM_SETs, GUIDED, arm."""
        o = self.opts
        self.link.wait_for(lambda _m: self.cmd is not None, o.timeout, "autopilot HEARTBEAT")
        assert self.cmd is not None
        self.cmd.heartbeat()
        for name, value in o.params:
            self.cmd.param_set(name=name, value=value, timeout=o.timeout)
        self.cmd.set_mode("GUIDED", timeout=o.timeout)
        self.cmd.arm(timeout=o.timeout)
        self.guided = True
        self.started_ms = self.cache.now_ms or 0

    def run(self) -> CompanionResult:
        """Connect, search until done or ``max_steps``, close the link; the result."""
        try:
            self.connect()
            self._loop()
        finally:
            self._finish_result()
            self.link.close()
        return self.result

    def _loop(self) -> None:
        last_rx = time.monotonic()
        while not self.result.end:
            msgs = self.link.pump(0.05)
            if msgs:
                last_rx = time.monotonic()
            elif time.monotonic() - last_rx > self.opts.link_timeout:
                raise LinkTimeout(f"nothing from the vehicle for {self.opts.link_timeout:g} s")
            quiet = time.monotonic() - last_rx > self.opts.resend
            self._flush_stale_scan(quiet)
            self._heartbeat()
            while self.scans and not self.result.end:
                self._on_scan(self.scans.popleft())
            if self.opts.lockstep and quiet and self.last_scan_ms is None:
                self._kick()
                last_rx = time.monotonic()
            self._watchdog()

    def _kick(self) -> None:
        """Lockstep, no scan yet: the step's scan went out before we listened; answer that step.

        The vehicle then flies the step without a setpoint (it stays) and sends
        the next step's scan.
        """
        assert self.cmd is not None
        self.cmd.step_done(time_ms=self.cache.now_ms or 0)

    def _flush_stale_scan(self, quiet: bool) -> None:
        """Finish a scan whose contacts are overdue (see the module docstring)."""
        p = self.assembler.pending_time_ms
        if p is None:
            return
        if (self.cache.now_ms or 0) > p or (self.opts.lockstep and quiet):
            self.scans.extend(self.assembler.flush())

    def _on_scan(self, a: AssembledScan) -> None:
        """One step: the searcher's decision for this scan, sent to the vehicle."""
        assert self.cmd is not None
        if self.holding:
            self.holding = False
            self._text("companion: scans back, search resumed", mavlink.MAV_SEVERITY_INFO)
        self.last_scan_ms = a.time_ms
        if not a.complete:
            self.result.incomplete_scans += 1
        if not self.guided:
            if self.opts.lockstep:
                self.cmd.step_done(time_ms=a.time_ms)
            return
        t = a.time_ms / 1000.0
        pos = self._planner_position(a, t)
        att = self.cache.latest("ATTITUDE")
        out = self.searcher.step(StepInput(step=self.step, time=t, position=pos, scan=a.scan,
                                           verdict=self.verdict,
                                           yaw=None if att is None else float(att.msg.yaw)))
        self.verdict = None
        for event in out.events:  # suspects approached, targets confirmed, ...: live on the GCS
            self._text(f"companion: {event}", mavlink.MAV_SEVERITY_INFO)
        if out.confirm_request is not None:
            self.request_id = (self.request_id + 1) & 0xFFFF
            self.cmd.camera_request(request_id=self.request_id, position=out.confirm_request,
                                    time_ms=a.time_ms)
        self.result.records.append(StepRecord(self.step, a.time_ms, pos, out.setpoint,
                                              out.mode.value, out.confirm_request))
        self.step += 1
        if self.on_step is not None:
            self.on_step(self.step - 1, self.searcher)
        if out.done:
            self.result.end = "done"
            self._stop(out.setpoint, a.time_ms)
            return
        self.cmd.setpoint(position=out.setpoint, time_ms=a.time_ms)
        self.sent_setpoints.append(out.setpoint)
        if self.step >= self.limit:
            self.result.end = "max_steps"

    def _planner_position(self, a: AssembledScan, t: float) -> np.ndarray:
        """The position the planner plans this step from (NED m; see the module docstring)."""
        pos = a.position
        if (self.opts.planner_pose == "filter" or not a.complete) and self.filter.initialised:
            area = self.cfg.area
            lo = np.asarray(area.origin, dtype=float)
            pos = np.clip(self.filter.position_at(t), lo, lo + np.asarray(area.size, dtype=float))
        sp = self.sent_setpoints
        if not self.opts.lockstep and len(sp) >= 2 and \
                float(np.linalg.norm(pos - sp[-2])) <= TRACKING_TOLERANCE:
            return sp[-1]
        return pos

    def _stop(self, hold: np.ndarray, time_ms: int) -> None:
        """End of search: hold at ``hold`` or surface (answering the step in lockstep)."""
        assert self.cmd is not None
        if self.opts.on_done == "surface":
            self.cmd.set_mode("SURFACE", timeout=self.opts.timeout)
            if self.opts.lockstep:
                self.cmd.step_done(time_ms=time_ms)
            self._text("companion: search done, surfacing", mavlink.MAV_SEVERITY_INFO)
        else:
            self.cmd.setpoint(position=hold, time_ms=time_ms)
            self._text("companion: search done, holding", mavlink.MAV_SEVERITY_INFO)

    def _watchdog(self) -> None:
        """Hold at the estimate when scans or poses are older than ``watchdog`` vehicle s."""
        now = self.cache.now
        if now is None or not self.guided or self.result.end or self.cmd is None:
            return
        start = self.started_ms / 1000.0
        scan_t = start if self.last_scan_ms is None else self.last_scan_ms / 1000.0
        pose_t = start if self.filter.last_fix is None else max(self.filter.last_fix, start)
        stale = now - min(scan_t, pose_t)
        if stale <= self.opts.watchdog:
            return
        if not self.holding:
            self.holding = True
            self.result.watchdog_trips += 1
            what = "scan" if scan_t < pose_t else "position"
            self._text(f"companion: no {what} for {stale:.1f} s, holding")
        if int(now) > self._last_hold_s:
            self._last_hold_s = int(now)
            hold = self.filter.position if self.filter.initialised else self._last_position()
            self.cmd.setpoint(position=hold, time_ms=self.cache.now_ms or 0)

    def _last_position(self) -> np.ndarray:
        """The last step's position, else the mission's start (no estimate at all yet)."""
        if self.result.records:
            return self.result.records[-1].position
        return np.asarray(self.cfg.area.start, dtype=float)

    def _finish_result(self) -> None:
        r, s, f, a = self.result, self.searcher, self.filter, self.assembler
        r.steps = self.step
        r.end = r.end or "stopped"
        r.found = [np.round(p, 2).tolist() for p in s.found]
        r.false_suspects = s.tracker.false_suspects
        r.coverage = float(s.maps.coverage)
        r.lost_scans, r.lost_contacts = a.lost_scans, a.lost_contacts
        r.pose_accepted, r.pose_rejected, r.pose_resets = f.accepted, f.rejected, f.resets
        r.sent, r.received = self.link.sent, self.link.received


def run_companion(cfg: MissionConfig, opts: CompanionOptions,
                  on_step: Callable[[int, Searcher], None] | None = None) -> CompanionResult:
    """Run one companion session (see :class:`Companion`) and return what it did."""
    return Companion(cfg, opts, on_step).run()
