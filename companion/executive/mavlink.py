"""The MAVLink backend: the executive's vehicle is an autopilot and a sonar on a MAVLink link.

**Set-up** (:meth:`MavlinkBackend.connect`): wait for the autopilot's
HEARTBEAT and take its system id (we are component 191, heartbeats
``MAV_TYPE_ONBOARD_CONTROLLER`` / ``MAV_AUTOPILOT_INVALID`` at 1 Hz of vehicle
time, in lockstep at most 10 Hz of wall time); apply any ``PARAM_SET``; then engage.

**Engaging** is a small state machine driven by what the vehicle says, never
a one-shot request: GUIDED is asked for only once the vehicle has a position
estimate (a ``LOCAL_POSITION_NED``, or a sonar scan, which carries the
vehicle's pose: ArduSub refuses GUIDED until its EKF has a position, ~41 s
after boot) or ``timeout`` wall seconds after connecting without one (then
the vehicle's refusal says what it is waiting for), then arming. A refusal is not an error: it is told to the
operator (STATUSTEXT) and retried after a backoff (1, 2, 4, then every 8 s
of vehicle time, or of wall time if that passes first), while the link is
served as usual (in lockstep the steps are answered, so the vehicle's clock
goes on). A request left unanswered is retried the same way, but
:data:`ENGAGE_UNANSWERED` in a row end the run with the
:class:`~companion.link.LinkTimeout`: a vehicle that hears us answers, even
to say no.
The same happens after the vehicle **rebooted** — its ``time_boot_ms`` went
back to near boot in several timed messages in a row (a late or duplicated
message is not a reboot; :class:`~companion.link.MessageCache`), or its heartbeats stopped for
:data:`HEARTBEAT_LOSS` wall seconds — : the link state (clock, pose filter,
scan assembly) starts again, the vehicle is taken back to GUIDED and armed,
and the *same* search carries on. A vehicle switched out of GUIDED or
disarmed *without* a reboot is a pilot taking over: the search pauses and
the companion does not fight the pilot; it resumes when the pilot gives
GUIDED and arming back.

**The vehicle falls silent** (a USB serial port re-enumerates, a TCP peer or a
UDP router restarts): after ``link_timeout`` wall seconds without a message of
the vehicle's system the companion says so (log, and STATUSTEXT on the links
still up), keeps its search state and waits; the transport reopens a TCP or
serial link that closed (:class:`~companion.link.Transport`, with backoff). No
engage request is sent meanwhile. When the vehicle is heard again, that is
said too, and the state machine above takes it back: a vehicle that rebooted
is re-engaged as after any reboot, one that kept GUIDED and armed is flown on
— the same search either way. Only ``give_up_after`` wall seconds of silence
(None: never, the default; a service would restart the companion anyway, and
waiting keeps the maps) end the run with :class:`~companion.link.LinkTimeout`.

**Nothing is acted on unchecked.** Every message from the vehicle's system
is checked before it reaches the clock, the pose filter, the scan assembler
or the engage state: the component it must come from (:data:`SOURCES`: the
autopilot's telemetry from 1, the sonar's and camera's from 158), its fields
(:func:`~companion.link.codec.check_fields`: finite, within the area and the
sonar's reach, a sane range, radius and contact count; a heartbeat of
another vehicle type than the one adopted), for a contact that it can belong
to a scan (:meth:`~companion.link.ScanAssembler.contact_fault`) and for a
camera verdict that it answers the request outstanding, and last its stamp
(:meth:`~companion.link.MessageCache.admit`: not far in the vehicle clock's
future, not behind its stream's last stamp), so that a message refused for
its content never moves the clock. A message that fails is dropped and
counted per reason in ``rejections`` (``"KIND:reason"``), told to the
vehicle (STATUSTEXT) and the log at most once per reason every
:data:`~companion.link.statustext.REPORT_INTERVAL` s; it changes nothing
else. Messages of other systems are routed, never acted on.

**Observations.** Each sonar scan (``AUV_SONAR_SCAN`` + its contacts,
assembled by :class:`~companion.link.ScanAssembler`: contacts matched to their
scan by id whatever order they arrive in, duplicates applied once) is one
step. In real time, scans that arrived while a step was being taken (a
companion that fell behind: a slow computer, a stall, ``--speedup``) are not
stepped one by one, each planned from an ever older pose: the newest is the
step, and the others are folded into the maps before it, oldest first
(``Observation.earlier``, counted as ``backlog_scans``). In lockstep the
vehicle waits for each step's answer, so each scan is a step. A scan whose
contacts did not all arrive is finished as incomplete once it is a second of
vehicle time old, or in lockstep after ``resend`` wall
seconds with nothing received; it steps the search without a scan. A scan
that arrives late is still used, with its own pose and time.

**Which position where.** The *map* always uses the scan's own sensor pose
(``AUV_SONAR_SCAN.x/y/z``): it says which volume was looked at, and the
contacts were placed from that same pose. The *planner* uses, by default
(``planner_pose="scan"``), that same sensor pose too, so its clearance to
obstacles is measured in the frame the obstacle contacts were measured in;
the software vehicle's sensor pose is its true position, which is also what
the in-process backend uses, so the two give the same mission.
``planner_pose="filter"`` plans from the fused estimate of
``LOCAL_POSITION_NED`` instead (:class:`~companion.estimation.PoseFilter`,
predicted to the scan's time and clipped into the area), for sonar drivers
that stamp a raw, noisy pose; an incomplete scan always uses the estimate.

**Latency (real time only).** A setpoint that reaches the vehicle during a
step is flown from the next step (ArduSub likewise flies from where it is when
the target arrives). Planning each step from where the vehicle *is* would then
lose half the speed (measured: 398 m in 400 steps at ``--speedup 20`` instead
of ~800 m). Outside lockstep the planner therefore plans from the last
setpoint sent — where the vehicle will be when the new setpoint starts to be
flown — as long as the vehicle is tracking: its position within
``TRACKING_TOLERANCE`` of the setpoint before last. Otherwise (a failsafe
stopped it, a command was not flown) it plans from the position itself. In
lockstep the vehicle waits for each answer, so there is no latency.

**Streams in lockstep.** A lockstep vehicle sends its telemetry in one burst
per step, after the answer; nothing of it can be acted on before the next
scan, and a vehicle second passes in a few wall milliseconds. So a lockstep
companion asks (``MAV_CMD_SET_MESSAGE_INTERVAL``, whenever it engages the
vehicle: a rebooted vehicle starts with its own rates) for the position once
per planner step instead of the software vehicle's 4 Hz, and for the attitude
and the streams it does not use (global position, system status and time)
every :data:`LOCKSTEP_SLOW_STEPS` steps (still tens of times per wall second
for a ground station; the attitude's yaw is read only while the vehicle has
not moved yet, and a vehicle sends a stream whose rate was just set at once,
so the first scan after engaging comes with one); and it sends its own
heartbeat and live values once per vehicle second but at most every
:data:`LOCKSTEP_BEAT_WALL` wall s (ten times a second: ground stations time
links out in wall seconds). Each step then carries well under half the
messages (measured on ``missions/small``: 18.3 -> 4.2 to the companion, 6.0
-> 1.1 to the vehicle). The search does not change: the planner and the map
use the scan's own pose, and the watchdog's pose age stays below a step. A
vehicle that refuses a rate (or does not stream that message) keeps its own;
that is said in the log.

**Setpoints** carry velocity feed-forward (type_mask 0x0DC0): the planned
position at the end of the coming step, with the step's planned velocity
(``(setpoint - position) / [planner] step``). A real ArduSub then follows one
moving target instead of restarting its waypoint leg from rest at each new
position target (bare 1 Hz position targets 2 m apart crawl at ~0.3 m/s);
the software vehicle flies to exactly that position over the step.
``setpoint_velocity=False`` (``--position-only``) sends bare positions, for
autopilots that do not take velocity. The watchdog's and the end's holds are
position-only (hold still there).

**Time.** Everything is vehicle time (``time_boot_ms``): the step's time, the
1 Hz heartbeat, the staleness the watchdog acts on. Only waits for a dead link
are wall-clock (``timeout``, ``link_timeout``), since in lockstep the vehicle's
clock stops while it waits for us.

**Lockstep over a lossy link.** Every step's answer (setpoint or
``AUV_STEP_DONE``) is idempotent (the vehicle takes the latest time it was
answered) and is sent again when the vehicle sends that step's scan again
(it does while it waits: our answer was lost) or the link has been quiet for
``resend`` wall seconds, at most every :data:`ANSWER_AGAIN` s.

**Pilot takes over.** While the vehicle is not in GUIDED or not armed, the
observations say so (``engaged`` False); the executive then answers each step
with :meth:`skip_step` (``AUV_STEP_DONE`` in lockstep).

**Ground stations** (:mod:`companion.control`): requests to our component are
served by :class:`~companion.control.GroundControl` before any other check
(they come from another system), and what it was asked is carried out here,
between two pumps of the link: a *start* (``wait_start``: nothing is engaged
before it) lets the engaging begin; a *pause* holds the vehicle where it is
and, until the *continue*, the observations say ``engaged`` False — the same
path as a pilot's take-over, so no search step is taken and each step is
answered with :meth:`skip_step`; an *abort* raises
:class:`~companion.executive.backend.MissionAborted`. The live values go out
with our heartbeat, once per vehicle second.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.config import MissionConfig
from companion.control import ABORT, PAUSE, START, GroundControl, LiveParams, Tuning
from companion.decision.gain import DecisionRecord
from companion.dialect import mavlink
from companion.estimation.pose_filter import PoseFilter, PoseFilterParams
from companion.executive.backend import MissionAborted, Observation, Severity, Stale
from companion.executive.executive import ON_DONE
from companion.link import (
    AssembledScan,
    CommandDenied,
    Commands,
    LinkTimeout,
    MessageCache,
    ScanAssembler,
    Transport,
    verdict_from_msg,
)
from companion.link.cache import NO_CLOCK, REBOOT
from companion.link.codec import FieldLimits, check_fields, ned
from companion.link.commands import GUIDED
from companion.link.statustext import Rejections, StatusTextAssembler
from companion.link.transport import LOCKSTEP_SPIN
from companion.observations import Verdict
from companion.strategies import DEFAULT_STRATEGY, STRATEGIES

__all__ = ["CompanionOptions", "MavlinkBackend", "COMPANION_COMPONENT", "TRACKING_TOLERANCE",
           "field_limits"]

log = logging.getLogger(__name__)

COMPANION_COMPONENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
AUTOPILOT = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
SENSORS = mavlink.MAV_COMP_ID_PERIPHERAL  # 158
#: m: off the setpoint before last by at most this, the vehicle is taken to be tracking the setpoints
TRACKING_TOLERANCE = 1.0
#: ms: how far behind the last one a sensor frame's stamp may be (frames reordered by jitter);
#: the autopilot's own streams may not go back at all
SENSOR_LATE_MS = 10_000
#: contacts a scan may hold beyond one (false) contact per cell: the real targets and obstacles
CONTACT_SLACK = 256
#: the component each message the companion acts on must come from
SOURCES = {"LOCAL_POSITION_NED": AUTOPILOT, "ATTITUDE": AUTOPILOT, "AUV_SONAR_SCAN": SENSORS,
           "AUV_SONAR_CONTACT": SENSORS, "AUV_SONAR_CONTACTS": SENSORS,
           "AUV_CAMERA_VERDICT": SENSORS}
#: wall s without an autopilot heartbeat after which the vehicle is taken to be lost (it may reboot)
HEARTBEAT_LOSS = 3.0
#: s between attempts to engage (vehicle or wall time, whichever passes first): doubling
#: from the first, up to the last
ENGAGE_BACKOFF = (1.0, 8.0)
#: wall s: a lockstep answer is sent again at most this often
ANSWER_AGAIN = 0.1
#: vehicle s: a position + velocity target is a moving point until the vehicle's setpoint-loss
#: failsafe (ArduPilot's GUIDED stops following one 3 s after the last); the feed-forward velocity
#: never carries it out of the area within this horizon (MavlinkBackend._inside)
FEED_FORWARD_HORIZON = 3.0
#: wall s: in lockstep, a step the vehicle keeps asking for (its scan comes again and again) that
#: yields no observation this long is a stuck exchange: said, and the scan assembly resynced
LOCKSTEP_STUCK = 3.0
#: planner steps between two messages of the streams a lockstep companion does not use
LOCKSTEP_SLOW_STEPS = 10
#: lockstep: the interval (planner steps) asked for each stream (see the module docstring)
LOCKSTEP_STREAMS = {mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1,
                    mavlink.MAVLINK_MSG_ID_ATTITUDE: LOCKSTEP_SLOW_STEPS,
                    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: LOCKSTEP_SLOW_STEPS,
                    mavlink.MAVLINK_MSG_ID_SYS_STATUS: LOCKSTEP_SLOW_STEPS,
                    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: LOCKSTEP_SLOW_STEPS}
#: wall s: in lockstep, our heartbeat and live values go at most this often
LOCKSTEP_BEAT_WALL = 0.1
#: engage requests in a row left unanswered before giving up (a vehicle that refuses says so;
#: one that never answers does not hear us: a signing key or a one-way link)
ENGAGE_UNANSWERED = 3


@dataclass(frozen=True)
class CompanionOptions:
    """How to run the companion.

    ``connect``: pymavlink connection string, or several (routed:
    :class:`~companion.link.Transport`); ``baud``: serial baud rate where a
    device string does not carry one; ``sysid``: the vehicle's system id
    (None: the first autopilot heartbeat's); ``lockstep``: answer every step;
    ``tlog``: telemetry log to write; ``max_steps``: stop after this many steps
    (None: the mission's ``max_steps``); ``planner_pose``: ``"scan"`` or
    ``"filter"`` (see the module docstring); ``watchdog``: vehicle s without
    scan or pose before holding; ``on_done``: ``"hold"`` or ``"surface"``;
    ``params``: PARAM_SETs to apply first; ``timeout``: wall s for each command
    answer and for the first heartbeat; ``link_timeout``: wall s without a message
    of the vehicle before it is said to be silent; ``give_up_after``: wall s of silence
    before giving up (None: never); ``resend``: wall s between command resends;
    ``signing_key``: MAVLink 2 signing key (32 bytes; :mod:`companion.link.signing`);
    ``setpoint_velocity``: send the planned velocity as feed-forward with each setpoint;
    ``wait_start``: engage the vehicle and search only once a ground station sends
    ``MAV_CMD_MISSION_START`` (:mod:`companion.control`).
    """

    connect: str | tuple[str, ...]
    strategy: str = DEFAULT_STRATEGY
    baud: int = 115200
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
    give_up_after: float | None = None
    resend: float = 0.5
    signing_key: bytes | None = field(default=None, repr=False)
    setpoint_velocity: bool = True
    wait_start: bool = False

    def __post_init__(self) -> None:
        links = (self.connect,) if isinstance(self.connect, str) else tuple(self.connect)
        if not links:
            raise ValueError("need at least one --connect")
        object.__setattr__(self, "connect", links)
        if self.strategy not in STRATEGIES:
            raise ValueError(f"unknown strategy {self.strategy!r} (known: {', '.join(STRATEGIES)})")
        if self.planner_pose not in ("scan", "filter"):
            raise ValueError(f"planner_pose must be 'scan' or 'filter', got {self.planner_pose!r}")
        if self.on_done not in ON_DONE:
            raise ValueError(f"on_done must be one of {ON_DONE}, got {self.on_done!r}")
        for name in ("watchdog", "link_timeout", "give_up_after"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"{name} must be > 0 s, got {value}")


def field_limits(cfg: MissionConfig) -> FieldLimits:
    """What the vehicle's messages may carry on this mission: poses within the sonar's range of
    the area, at most one contact per cell of the area and :data:`CONTACT_SLACK` more."""
    a = cfg.area
    cells = math.prod(round(s / a.cell) for s in a.size)
    return FieldLimits.of(a.origin, a.size, cfg.sonar.range, min(cells + CONTACT_SLACK, 0xFFFF))


def _ms(t: float) -> int:
    """Vehicle seconds as time_boot_ms."""
    return int(round(t * 1000.0))


class MavlinkBackend:
    """The executive's backend over one MAVLink link (see the module docstring).

    The link is open from construction on (so nothing the vehicle sends first
    is missed); :meth:`connect` once, then hand it to the executive;
    :meth:`close` at the end. Attributes for the result: ``sysid``, ``filter``
    (:class:`PoseFilter`), ``assembler``, ``link``, ``statustexts`` (vehicle
    time ms, severity, text).
    """

    def __init__(self, cfg: MissionConfig, opts: CompanionOptions) -> None:
        self.cfg, self.opts = cfg, opts
        self.filter = PoseFilter(opts.pose_filter)
        self.rejections = Rejections("companion", self._tell)
        self.assembler = ScanAssembler(rejections=self.rejections)
        self.limits = field_limits(cfg)
        self.texts = StatusTextAssembler()
        self.cache = MessageCache()
        self.cmd: Commands | None = None
        self.link = Transport(opts.connect, system=opts.sysid or 1, component=COMPANION_COMPONENT,
                              tlog=opts.tlog, signing_key=opts.signing_key, baud=opts.baud,
                              spin=LOCKSTEP_SPIN if opts.lockstep else 0.0)
        self.link.listeners.append(self._on_message)
        self.control = GroundControl(self.link.mav, Tuning(cfg, LiveParams(watchdog=opts.watchdog)),
                                     system=lambda: self.link.system,
                                     component=COMPANION_COMPONENT, wait_start=opts.wait_start)
        self.sysid = 0
        self._kind: tuple[int, int] | None = None  # (type, autopilot) of the adopted heartbeat
        self.statustexts: list[tuple[int, int, str]] = []
        self.scans: deque[AssembledScan] = deque()
        self.sent_setpoints: deque[np.ndarray] = deque(maxlen=2)
        self.verdict: Verdict | None = None
        self._looking = False  # a camera request is waiting for its verdict
        self.request_id = 0
        self.guided = False
        self.want_engaged = not opts.wait_start
        self.ever_engaged = False
        self.lost_vehicle = False
        self.position_ready = False
        self.reboots = 0
        self._engage_at = self._engage_wall = self._position_deadline = 0.0
        self._unanswered = 0
        self._backoff = ENGAGE_BACKOFF[0]
        self._last_beat_wall: float | None = None
        self._last_answer: Callable[[], None] | None = None
        self._answered_ms = -1
        self._asked: tuple[int, float] | None = None  # (step stamp, wall s) the vehicle asks for
        self._answered_wall = 0.0
        self.answers_resent = 0
        self.last_scan_ms: int | None = None
        self.last_position: np.ndarray | None = None
        self.started_ms = 0
        self._last_rx = self._heard = time.monotonic()
        self._silent_since: float | None = None  # wall s the vehicle fell silent, while it is
        self._boot_unsure = False  # silent since the autopilot's clock was last believed
        self._last_stale_s = -1
        self._last_beat_s = -1
        self._beat_wall = -math.inf  # wall s of our last heartbeat

    # --- incoming --------------------------------------------------------------------------

    def _reject(self, kind: str, reason: str, detail: str = "") -> None:
        self.rejections.drop(f"{kind}:{reason}", detail)

    def _tell(self, text: str) -> None:
        """A rejection report: a log line, and a STATUSTEXT to the vehicle once we know it."""
        log.warning("%s", text)
        if self.cmd is not None:
            self.cmd.statustext(text=text, severity=int(Severity.WARNING))

    def _on_message(self, msg: Any) -> None:
        """Listener: check each vehicle message (see the module docstring), then fold it into
        the clock, the filter, the assembler and the state."""
        if self.control.handle(msg):
            return  # a ground station's request to us
        if not self.sysid:
            self._adopt(msg)
        if not self.sysid or msg.get_srcSystem() != self.sysid:
            return  # another system's: routed, never acted on
        self._heard = time.monotonic()
        comp, kind = msg.get_srcComponent(), msg.get_type()
        if kind == "STATUSTEXT":
            if (text := self.texts.add(msg)) is not None:
                self.statustexts.append((self.cache.now_ms or 0, msg.severity, text))
            return
        expected = SOURCES.get(kind)
        if expected is not None and comp != expected:
            self._reject(kind, "wrong_source", f"from component {comp}")
            return
        if comp not in (AUTOPILOT, SENSORS):
            return  # another component of the vehicle: nothing of it is used
        reason = check_fields(msg, self.limits) if kind != "HEARTBEAT" else self._heartbeat_fault(msg)
        if reason is not None:
            self._reject(kind, reason)
            return
        # what the content alone refuses is refused before the stamp moves the clock: a
        # refused message changes nothing but its rejection count
        if kind in ("AUV_SONAR_CONTACT", "AUV_SONAR_CONTACTS") and self.assembler.refuse(msg):
            return
        if kind == "AUV_CAMERA_VERDICT" and (not self._looking or msg.request_id != self.request_id):
            self._reject(kind, "not_requested", f"request {msg.request_id}")
            return
        if not self._admit_time(msg, comp, kind):
            return
        self.cache.update(msg)
        if kind == "LOCAL_POSITION_NED":
            self.position_ready = True
            t = msg.time_boot_ms / 1000.0
            if self.filter.follows(t):
                self.filter.update(t, ned(msg))
            else:  # the vehicle clock jumped and the clock checks believed it: the filter follows
                self.filter.restart_clock(t, ned(msg))
        elif kind == "HEARTBEAT" and comp == AUTOPILOT:
            wall = time.monotonic()
            if self._last_beat_wall is not None and wall - self._last_beat_wall > HEARTBEAT_LOSS:
                self.lost_vehicle = True
            self._last_beat_wall = wall
            self.guided = (msg.custom_mode == GUIDED
                           and bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED))
        elif kind in ("AUV_SONAR_SCAN", "AUV_SONAR_CONTACT", "AUV_SONAR_CONTACTS"):
            self.position_ready = self.position_ready or kind == "AUV_SONAR_SCAN"
            if self.opts.lockstep and kind == "AUV_SONAR_SCAN":
                if msg.time_boot_ms == self._answered_ms:
                    self._answer_again()  # the vehicle asks again: our answer was lost
                else:
                    self._watch_stuck(msg.time_boot_ms)
            self.scans.extend(self.assembler.add(msg))
        elif kind == "AUV_CAMERA_VERDICT":  # a requested one (see above)
            self._looking = False
            self.verdict = verdict_from_msg(msg)

    def _heartbeat_fault(self, msg: Any) -> str | None:
        """What is wrong with a heartbeat of the vehicle: not the kind of vehicle adopted."""
        if msg.get_srcComponent() == AUTOPILOT and (msg.type, msg.autopilot) != self._kind:
            return "not_this_vehicle"
        return None

    def _admit_time(self, msg: Any, comp: int, kind: str) -> bool:
        """Whether the vehicle clock believes ``msg``'s stamp (:meth:`MessageCache.admit`): a
        reboot restarts the link state and takes the message as the new clock's first. After a
        silence, until the autopilot's own clock is believed again, every stream's stamps may
        show a reboot (a lockstep vehicle that rebooted while the link was down sends only its
        first step's scan, again and again)."""
        t = getattr(msg, "time_boot_ms", None)
        if t is None:
            return True
        stream, t = f"{comp}:{kind}", int(t)
        late = SENSOR_LATE_MS if comp == SENSORS else 0
        reason = self.cache.admit(stream, t, late_ms=late,
                                  boot_clock=comp == AUTOPILOT or self._boot_unsure)
        self._boot_unsure = self._boot_unsure and not (reason is None and comp == AUTOPILOT)
        if reason == REBOOT:
            self._restart()
            reason = self.cache.admit(stream, t, late_ms=late, boot_clock=True)
        if reason is not None:
            self.rejections.drop(f"{kind}:{reason}", f"t {t} ms, clock {self.cache.now_ms} ms",
                                 quiet=reason == NO_CLOCK)
            return False
        return True

    def _restart(self) -> None:
        """The vehicle rebooted: its clock and our view of it start again; the search goes on.

        The searcher's last move is forgotten too, so its heading comes from the vehicle's yaw
        again: the next position may be far from the last (a software vehicle boots at the
        start point), and a heading taken from that jump can point out of the area, where the
        turn limits would keep the vehicle for ever (measured: stuck at a corner of the area,
        no target found in 6000 steps)."""
        self.reboots += 1
        if (searcher := self.control.searcher) is not None:
            searcher.forget_motion()
        self.lost_vehicle = True
        self.cache.restart()
        self.filter = PoseFilter(self.opts.pose_filter)
        self.assembler = ScanAssembler(rejections=self.rejections)
        self.scans.clear()
        self.sent_setpoints.clear()
        self.verdict = None
        self._looking = False
        self.position_ready = False
        self.guided = False
        self.last_scan_ms = None
        self._last_answer, self._answered_ms = None, -1
        self._last_stale_s = self._last_beat_s = -1
        self._engage_at = self._engage_wall = 0.0
        self._backoff = ENGAGE_BACKOFF[0]

    def _adopt(self, msg: Any) -> None:
        """Take the system id of the first autopilot HEARTBEAT of a submarine (the companion flies
        ArduSub's modes), of ``opts.sysid`` if given."""
        if (msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == AUTOPILOT
                and msg.type == mavlink.MAV_TYPE_SUBMARINE
                and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID
                and self.opts.sysid in (None, msg.get_srcSystem())):
            self.sysid = msg.get_srcSystem()
            self._kind = (msg.type, msg.autopilot)
            self.link.set_system(self.sysid)
            self.cache.system = self.sysid
            self.cmd = Commands(self.link, target_system=self.sysid, resend=self.opts.resend)

    def _commands(self) -> Commands:
        if self.cmd is None:
            raise LinkTimeout("no autopilot heartbeat yet")
        return self.cmd

    # --- set-up ----------------------------------------------------------------------------

    def connect(self) -> None:
        """Wait for the autopilot's heartbeat, apply the PARAM_SETs, then try to engage.

        A vehicle that cannot be engaged yet (no position estimate within
        ``timeout``, GUIDED or arming refused) is engaged later, from the loop.
        """
        o = self.opts
        self.link.wait_for(lambda _m: self.cmd is not None, o.timeout, "autopilot HEARTBEAT")
        cmd = self._commands()
        cmd.heartbeat()
        for name, value in o.params:
            cmd.param_set(name=name, value=value, timeout=o.timeout)
        self._position_deadline = time.monotonic() + o.timeout
        try:
            self.link.wait_for(lambda _m: self.position_ready, o.timeout, "position estimate")
        except LinkTimeout:
            self.say("companion: no position estimate from the vehicle yet", Severity.INFO)
        self._engage()
        self._last_rx = time.monotonic()

    def _step_streams(self) -> None:
        """Lockstep: the intervals of :data:`LOCKSTEP_STREAMS` (see the module docstring)."""
        cmd = self._commands()
        for msg_id, steps in LOCKSTEP_STREAMS.items():
            try:
                cmd.set_message_interval(message_id=msg_id, interval=steps * self.cfg.planner.step,
                                         timeout=self.opts.timeout)
            except CommandDenied as exc:
                log.warning("vehicle keeps its rate of message %d: %s", msg_id, exc)

    def _engage(self) -> None:
        """GUIDED and armed, when the vehicle can take them (see the module docstring)."""
        if self.guided or not self.want_engaged or self.cmd is None \
                or self._silent_since is not None:
            return
        if not self.position_ready and time.monotonic() < self._position_deadline:
            return
        if self.ever_engaged and not self.lost_vehicle:
            return  # a pilot took it: do not fight the pilot
        now, wall = self.cache.now or 0.0, time.monotonic()
        if now < self._engage_at and wall < self._engage_wall:
            return
        try:
            if self.opts.lockstep:
                self._step_streams()
            self.cmd.set_mode("GUIDED", timeout=self.opts.timeout)
            self.cmd.arm(timeout=self.opts.timeout)
        except (CommandDenied, LinkTimeout) as exc:
            self._unanswered = self._unanswered + 1 if isinstance(exc, LinkTimeout) else 0
            if self._unanswered >= ENGAGE_UNANSWERED:
                raise
            self._engage_at, self._engage_wall = now + self._backoff, wall + self._backoff
            self.say(f"companion: {exc}; retrying in {self._backoff:g} s", Severity.WARNING)
            self._backoff = min(2 * self._backoff, ENGAGE_BACKOFF[1])
            return
        self._unanswered = 0
        if self.lost_vehicle:
            self.say("companion: vehicle back in GUIDED, search resumed", Severity.INFO)
        self.guided = self.ever_engaged = True
        self.lost_vehicle = False
        self._backoff = ENGAGE_BACKOFF[0]
        self.started_ms = self.cache.now_ms or 0

    def vehicle_speed(self) -> float | None:
        """The vehicle's horizontal speed limit (m/s: ArduPilot's ``WPNAV_SPEED``, cm/s), or None
        when it does not say within a second."""
        try:
            return self._commands().param_get(name="WPNAV_SPEED",
                                              timeout=min(self.opts.timeout, 1.0)) / 100.0
        except LinkTimeout:
            return None

    def close(self) -> None:
        self.link.close()

    # --- the backend interface -------------------------------------------------------------

    def next_observation(self, stale_after: float) -> Observation | Stale:
        """Pump the link until a scan is assembled (or the watchdog's :class:`Stale`)."""
        while True:
            self._engage()
            if self.scans:
                return self._observation()
            msgs = self.link.pump(0.05)
            if self.opts.lockstep:
                self.link.cork()  # until this step is answered (Transport: corked output)
            self.rejections.flush()
            self._carry_out()
            if msgs:
                self._last_rx = time.monotonic()
            self._watch_silence()
            quiet = time.monotonic() - self._last_rx > self.opts.resend
            self._flush_stale_scan(quiet)
            self._heartbeat()
            if self.scans:
                continue
            if self.opts.lockstep and quiet:
                if self.last_scan_ms is None:
                    self._kick()
                else:
                    self._answer_again()
                self._last_rx = time.monotonic()
            stale = self._stale(stale_after)
            if stale is not None:
                return stale

    def _watch_silence(self) -> None:
        """Say when the vehicle falls silent and when it is heard again; give up after
        ``give_up_after`` s of silence (see the module docstring)."""
        o, now = self.opts, time.monotonic()
        if self._silent_since is None:
            if now - self._heard > o.link_timeout:
                self._silent_since, self._boot_unsure = self._heard, True
                self._tell(f"companion: nothing from the vehicle for {o.link_timeout:g} s; "
                           "waiting for it, search state kept")
        elif self._heard > self._silent_since:
            text = f"companion: vehicle heard again after {self._heard - self._silent_since:.0f} s"
            self._silent_since = None
            log.info("%s", text)
            self.say(text, Severity.INFO)
        elif o.give_up_after is not None and now - self._heard > o.give_up_after:
            raise LinkTimeout(f"nothing from the vehicle for {o.give_up_after:g} s")

    def _observation(self) -> Observation:
        """The step of the waiting scans: in lockstep the oldest (the vehicle waits for each
        answer); in real time the newest, with the others as ``earlier`` (see the module
        docstring)."""
        if self.opts.lockstep:
            waiting = [self.scans.popleft()]
        else:
            waiting = sorted(self.scans, key=lambda w: w.time_ms)
            self.scans.clear()
        a = waiting[-1]
        earlier = tuple(w.scan for w in waiting[:-1])
        self.last_scan_ms = a.time_ms if self.last_scan_ms is None else max(self.last_scan_ms,
                                                                              a.time_ms)
        if not self.guided or not self.control.searching:
            return Observation(a.time_ms / 1000.0, a.position, a.scan, engaged=False,
                               earlier=earlier)
        t = a.time_ms / 1000.0
        pos = self._planner_position(a, t)
        self.last_position = pos
        att = self.cache.latest("ATTITUDE")
        verdict, self.verdict = self.verdict, None
        return Observation(t, pos, a.scan, verdict, None if att is None else float(att.msg.yaw),
                           earlier=earlier)

    def request_camera(self, position: np.ndarray, time: float) -> None:
        self.request_id = (self.request_id + 1) & 0xFFFF
        self._looking = True
        self._commands().camera_request(request_id=self.request_id, position=position,
                                        time_ms=_ms(time))

    def _answer(self, send: Callable[[], None], time_ms: int) -> None:
        """Send a step's answer and keep it: in lockstep it is sent again when the vehicle asks
        again (its scan comes a second time: our answer was lost) or the link goes quiet."""
        send()
        self.link.flush()
        self._last_answer, self._answered_ms = send, time_ms
        self._asked = None
        self._answered_wall = time.monotonic()

    def _watch_stuck(self, time_ms: int) -> None:
        """Lockstep: the vehicle asks for step ``time_ms``, not answered yet. Asked for
        :data:`LOCKSTEP_STUCK` wall s without an observation coming of it, the exchange is stuck
        (the assembly took the scan for one already seen): say so and resync the assembly, so
        the vehicle's next resend is assembled afresh."""
        wall = time.monotonic()
        if self._asked is None or self._asked[0] != time_ms:
            self._asked = (time_ms, wall)
        elif wall - self._asked[1] > LOCKSTEP_STUCK and not self.scans:
            self._asked = (time_ms, wall)
            self.say(f"companion: lockstep step {time_ms} ms stuck for {LOCKSTEP_STUCK:g} s, "
                     "resyncing the scan assembly", Severity.WARNING)
            self.scans.extend(self.assembler.resync())

    def _answer_again(self) -> None:
        if self._last_answer is not None and time.monotonic() - self._answered_wall > ANSWER_AGAIN:
            self.answers_resent += 1
            self._answer(self._last_answer, self._answered_ms)

    def send_setpoint(self, position: np.ndarray, time: float) -> None:
        velocity = None
        if self.opts.setpoint_velocity and self.last_position is not None:
            velocity = self._inside((position - self.last_position) / self.cfg.planner.step,
                                    position)
        cmd, t = self._commands(), _ms(time)
        self._answer(lambda: cmd.setpoint(position=position, time_ms=t, velocity=velocity), t)
        self.sent_setpoints.append(position)

    def _inside(self, velocity: np.ndarray, position: np.ndarray) -> np.ndarray:
        """``velocity`` shortened per axis so that the moving target ``position + v t`` stays in
        the area for :data:`FEED_FORWARD_HORIZON` s: if the companion dies, the vehicle flies on
        along it until its setpoint-loss failsafe, and must not leave the area meanwhile."""
        lo = np.asarray(self.cfg.area.origin, dtype=float)
        hi = lo + np.asarray(self.cfg.area.size, dtype=float)
        ahead = np.clip(position + velocity * FEED_FORWARD_HORIZON, lo, hi)
        return (ahead - position) / FEED_FORWARD_HORIZON

    def hold(self, time: float) -> None:
        """Hold at the position estimate (else the last step's position, else the start)."""
        if self.filter.initialised:
            here = self.filter.position
        elif self.last_position is not None:
            here = self.last_position
        else:
            here = np.asarray(self.cfg.area.start, dtype=float)
        self._commands().setpoint(position=here, time_ms=_ms(time))

    def skip_step(self, time: float) -> None:
        if self.opts.lockstep:
            cmd, t = self._commands(), _ms(time)
            self._answer(lambda: cmd.step_done(time_ms=t), t)

    def finish(self, end: str, setpoint: np.ndarray | None, time: float, action: str) -> None:
        """End of search: hold at ``setpoint`` or surface (answering the step in lockstep)."""
        self.want_engaged = False
        if end != "done" or setpoint is None:
            return
        cmd = self._commands()
        t = _ms(time)
        if action == "surface":
            cmd.set_mode("SURFACE", timeout=self.opts.timeout)
            if self.opts.lockstep:
                self._answer(lambda: cmd.step_done(time_ms=t), t)
            self.say("companion: search done, surfacing", Severity.INFO)
        else:
            self._answer(lambda: cmd.setpoint(position=setpoint, time_ms=t), t)
            self.say("companion: search done, holding", Severity.INFO)

    def say(self, text: str, severity: Severity) -> None:
        self._commands().statustext(text=text, severity=int(severity))

    def explain(self, decision: DecisionRecord, time: float) -> None:
        """AUV_DECISION: in the tlog for the review page's decision explanation, and to any GCS."""
        self._commands().decision(record=decision, time_ms=_ms(time))

    # --- internals -------------------------------------------------------------------------

    def _carry_out(self) -> None:
        """What the ground stations asked (see the module docstring), oldest first."""
        events, self.control.events = self.control.events, []
        for event in events:
            if event == START:
                self.want_engaged = True
            elif event == PAUSE and self.guided:
                self.hold(self.cache.now or 0.0)
            elif event == ABORT:
                raise MissionAborted("aborted by a ground station")

    def _heartbeat(self) -> None:
        """Our HEARTBEAT and the live values once per vehicle second (in lockstep at most every
        :data:`LOCKSTEP_BEAT_WALL` wall s)."""
        now = self.cache.now
        sec = -1 if now is None else int(now)
        wall = time.monotonic()
        if self.opts.lockstep and wall - self._beat_wall < LOCKSTEP_BEAT_WALL:
            return
        if self.cmd is not None and sec > self._last_beat_s:
            self._last_beat_s, self._beat_wall = sec, wall
            self.cmd.heartbeat()
            self.control.telemetry(self.cache.now_ms or 0)

    def _kick(self) -> None:
        """Lockstep, no scan yet: the step's scan went out before we listened; answer that step.

        The vehicle then flies the step without a setpoint (it stays) and sends
        the next step's scan.
        """
        self._commands().step_done(time_ms=self.cache.now_ms or 0)
        self.link.flush()

    def _flush_stale_scan(self, quiet: bool) -> None:
        """Finish scans whose contacts are overdue (see the module docstring)."""
        now = self.cache.now_ms
        if now is not None:
            self.scans.extend(self.assembler.expire(now))
        if self.opts.lockstep and quiet and self.assembler.pending_time_ms is not None:
            self.scans.extend(self.assembler.flush())

    def _stale(self, stale_after: float) -> Stale | None:
        """The watchdog's view: scans or poses older than ``stale_after`` vehicle s, once a second."""
        now = self.cache.now
        if now is None or not self.guided or self.cmd is None:
            return None
        start = self.started_ms / 1000.0
        scan_t = start if self.last_scan_ms is None else self.last_scan_ms / 1000.0
        pose_t = start if self.filter.last_fix is None else max(self.filter.last_fix, start)
        age = now - min(scan_t, pose_t)
        if age <= stale_after or int(now) <= self._last_stale_s:
            return None
        self._last_stale_s = int(now)
        return Stale(now, "scan" if scan_t < pose_t else "position", age)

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
