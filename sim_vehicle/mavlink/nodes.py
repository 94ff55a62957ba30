"""The MAVLink components: the simulated autopilot (component 1) and the sensors (component 158).

Thin shells: each decodes what concerns it, checks it (:mod:`.guard`), calls
its plain core (:class:`~.simulation.Simulation` / :class:`~.sensors.SensorSuite`)
and encodes the answer. Every timestamp is vehicle time (``now``, seconds).

Nothing is acted on unchecked: a message of a kind a node handles but
addressed to someone else, with a field that fails :mod:`.guard`'s checks, a
stamp the vehicle's clock does not believe, or from a sender it does not
take it from — setpoints and lockstep answers only from the sender that
engaged it (took it to GUIDED), commands, mode changes, stream requests and
parameter changes, once it is engaged, only from that sender or one heard
heartbeating as a ground station (``MAV_TYPE_GCS``: a pilot may take over;
before anyone engaged the vehicle, from anyone) — is dropped and counted in the
shared :class:`~companion.link.statustext.Rejections` (``"KIND:reason"``),
which tells each reason once per interval; a command is still answered, with
``MAV_RESULT_DENIED``. It changes no state: no setpoint, no parameter, no
stream, no step.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from companion.dialect import CONTACTS_PER_FRAME
from companion.dialect import mavlink as M
from companion.link.statustext import Rejections, send_statustext
from companion.observations import KIND_OBSTACLE, Scan
from sim_vehicle.mavlink.guard import (
    LockstepGate,
    Source,
    StampGuard,
    command_fault,
    command_params,
    setpoint_fault,
)
from sim_vehicle.mavlink.modes import SubMode
from sim_vehicle.mavlink.params import ParamRejected
from sim_vehicle.mavlink.sensors import SensorSuite
from sim_vehicle.mavlink.simulation import Simulation
from sim_vehicle.mavlink.streams import StreamSchedule

__all__ = ["AUTOPILOT_COMPONENT", "SENSOR_COMPONENT", "TICK", "VehicleNode", "SensorNode",
           "ned_to_geodetic", "for_me"]

AUTOPILOT_COMPONENT = M.MAV_COMP_ID_AUTOPILOT1  # 1
SENSOR_COMPONENT = M.MAV_COMP_ID_PERIPHERAL  # 158
TICK = 0.05  #: s of vehicle time between telemetry and safety checks (20 Hz at most)
#: ms: how far ahead of the vehicle's clock a camera request may be stamped (the sensors-only
#: component's clock is the autopilot's, known a step at a time)
REQUEST_FUTURE_MS = 1000
#: what changes the vehicle's state: once it is engaged, taken only from the engaged companion or
#: a sender heard heartbeating as a ground station (a pilot may take over)
COMMANDS = frozenset({"COMMAND_LONG", "COMMAND_INT", "SET_MODE", "REQUEST_DATA_STREAM",
                      "PARAM_SET"})
#: what the autopilot node acts on (anything else it ignores)
HANDLED = frozenset({"COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_POSITION_TARGET_LOCAL_NED",
                     "REQUEST_DATA_STREAM", "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET",
                     "AUV_STEP_DONE"})
EARTH_RADIUS = 6378137.0  #: m (WGS-84 equatorial), flat-earth conversion about the origin


def ned_to_geodetic(ned: np.ndarray, origin: tuple[float, float, float]) -> tuple[float, ...]:
    """(lat deg, lon deg, alt m AMSL) of NED ``ned`` (m) about ``origin`` (lat, lon, alt)."""
    lat0, lon0, alt0 = origin
    lat = lat0 + math.degrees(ned[0] / EARTH_RADIUS)
    lon = lon0 + math.degrees(ned[1] / (EARTH_RADIUS * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - ned[2]


def for_me(msg: Any, sysid: int, component: int) -> bool:
    """True when ``msg`` has no target or targets (``sysid``, ``component``), 0 = broadcast."""
    ts = getattr(msg, "target_system", 0)
    tc = getattr(msg, "target_component", 0)
    return ts in (0, sysid) and tc in (0, component)


#: the largest finite value a MAVLink float field carries
_FLOAT32_MAX = float(np.finfo(np.float32).max)


def _ms(now: float) -> int:
    return int(round(now * 1000.0)) & 0xFFFFFFFF


def _source(msg: Any) -> Source:
    return msg.get_srcSystem(), msg.get_srcComponent()


def _target(msg: Any) -> str:
    return f"for {getattr(msg, 'target_system', 0)}/{getattr(msg, 'target_component', 0)}"


class VehicleNode:
    """ArduSub-like autopilot over MAVLink for one :class:`Simulation`."""

    def __init__(
        self, sim: Simulation, enc: M.MAVLink, origin: tuple[float, float, float],
        on_params: Callable[[], None] = lambda: None, *, lockstep: bool = False,
        rejections: Rejections | None = None,
    ) -> None:
        self.sim = sim
        self.enc = enc
        self.sysid = enc.srcSystem
        self.origin = origin
        self.on_params = on_params
        self.lockstep = lockstep
        self.rejections = rejections if rejections is not None else Rejections("sim_vehicle")
        self.stamps = StampGuard()
        self.gate = LockstepGate((self.sysid, AUTOPILOT_COMPONENT))
        self.ground_stations: set[Source] = set()  # senders heard heartbeating as a GCS
        self.streams = StreamSchedule(TICK)
        self.unix_start = time.time()

    # --- outgoing ----------------------------------------------------------------------------

    def text(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        send_statustext(self.enc, severity, text)

    def send_due(self, now: float) -> None:
        """Send every stream due at ``now``."""
        for msg_id in self.streams.due(now):
            self.send(msg_id, now)

    def send(self, msg_id: int, now: float) -> bool:
        """Send one telemetry message; False when it is not one we produce."""
        sim, e, t = self.sim, self.enc, _ms(now)
        ap = sim.autopilot
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            status = M.MAV_STATE_ACTIVE if ap.armed else M.MAV_STATE_STANDBY
            e.heartbeat_send(M.MAV_TYPE_SUBMARINE, M.MAV_AUTOPILOT_ARDUPILOTMEGA, ap.base_mode,
                             int(ap.mode), status)
        elif msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
            # as ArduPilot: the geofence health bit is set while no fence has failed
            health = sensors | M.MAV_SYS_STATUS_GEOFENCE
            e.sys_status_send(sensors, sensors, health, 100, 16000, 1000, 100, 0, 0, 0, 0, 0, 0)
        elif msg_id == M.MAVLINK_MSG_ID_SYSTEM_TIME:
            e.system_time_send(int((self.unix_start + now) * 1e6), t)
        elif msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
            s = sim.motion
            pitch = math.atan2(-s.w, s.u) if (s.u or s.w) else 0.0
            e.attitude_send(t, 0.0, pitch, s.psi, 0.0, 0.0, s.r)
        elif msg_id in (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
            if not ap.position_ready(now):  # as ArduPilot: no estimate yet, no message
                return True
            p = sim.position_fix(now)
            if p is None:  # a dropout: no fix, no message
                return True
            v = sim.velocity
            if msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                e.local_position_ned_send(t, *map(float, p), *map(float, v))
            else:
                lat, lon, alt = ned_to_geodetic(p, self.origin)
                hdg = int(round(math.degrees(sim.motion.psi) * 100)) % 36000
                e.global_position_int_send(t, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                           int(round(alt * 1000)), int(round(-p[2] * 1000)),
                                           *(int(round(c * 100)) for c in v), hdg)
        else:
            return False
        return True

    def send_param(self, name: str) -> None:
        ps = self.sim.params
        self.enc.param_value_send(name.encode(), ps.get(name), M.MAV_PARAM_TYPE_REAL32, len(ps),
                                  ps.index(name))

    # --- each step and tick ------------------------------------------------------------------

    def begin_step(self, now: float) -> None:
        for text in self.sim.begin_step(now):
            self.text(text, M.MAV_SEVERITY_WARNING)

    def check_setpoints(self, now: float) -> None:
        for text in self.sim.check_setpoints(now):
            self.text(text, M.MAV_SEVERITY_WARNING)

    def check_safety(self, now: float) -> None:
        for text in self.sim.check_safety(now):
            self.text(text, M.MAV_SEVERITY_CRITICAL)

    def check_noted_safety(self) -> None:
        """Safety checks of the ticks noted earlier (lockstep: a step's ticks, checked once the
        next step's scan is out)."""
        for text in self.sim.check_noted_safety():
            self.text(text, M.MAV_SEVERITY_CRITICAL)

    # --- incoming ----------------------------------------------------------------------------

    def handle(self, msg: Any, now: float) -> None:
        """Act on one received message addressed to the autopilot, once checked (see the module
        docstring); kinds it does not handle are ignored."""
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.type == M.MAV_TYPE_GCS:
            self.ground_stations.add(_source(msg))
        if kind not in HANDLED:
            return
        if not for_me(msg, self.sysid, AUTOPILOT_COMPONENT):
            self._reject(kind, "wrong_target", _target(msg))
            return
        source = _source(msg)
        if kind in COMMANDS and not (self.gate.trusts(source) or source in self.ground_stations):
            self._reject(kind, "wrong_source", f"from {source}: it did not engage, no GCS")
            if kind in ("COMMAND_LONG", "COMMAND_INT"):
                self._ack(msg, msg.command, M.MAV_RESULT_DENIED)
            return
        ap, pos = self.sim.autopilot, self.sim.true_position(now)
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(msg, now)
        elif kind == "SET_MODE":
            out = ap.set_mode(msg.custom_mode, now, pos)
            self._engaged(msg, out.accepted)
            self._ack(msg, M.MAV_CMD_DO_SET_MODE, out.result, out.text)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._setpoint(msg, now)
        elif kind == "AUV_STEP_DONE":
            if self.lockstep:
                self._answer(msg)
        elif kind == "REQUEST_DATA_STREAM":
            self.streams.request_stream(msg.req_stream_id, msg.req_message_rate,
                                        bool(msg.start_stop), now)
        elif kind == "PARAM_REQUEST_LIST":
            for name in self.sim.params.names():
                self.send_param(name)
        elif kind == "PARAM_REQUEST_READ":
            self._param_read(msg)
        elif kind == "PARAM_SET":
            self._param_set(msg)

    def _reject(self, kind: str, reason: str, detail: str = "") -> None:
        self.rejections.drop(f"{kind}:{reason}", detail)

    @staticmethod
    def stamp(now: float) -> int:
        """Vehicle time ``now`` (s) as the ``time_boot_ms`` it is sent with."""
        return _ms(now)

    def _engaged(self, msg: Any, accepted: bool) -> None:
        """A mode command was answered: one that took the vehicle to GUIDED engaged it."""
        if accepted and self.sim.autopilot.mode == SubMode.GUIDED:
            self.gate.engaged_by(_source(msg))

    def _answer(self, msg: Any) -> None:
        """Offer ``msg`` as the answer to the lockstep step the vehicle waits for."""
        target = (msg.target_system, msg.target_component)
        reason = self.gate.offer(msg.time_boot_ms, _source(msg), target)
        if reason is not None:
            self._reject(msg.get_type(), reason, f"t {msg.time_boot_ms} ms, step {self.gate.expected}")

    def _setpoint(self, msg: Any, now: float) -> None:
        """SET_POSITION_TARGET_LOCAL_NED: checked, then to the autopilot (which may refuse it,
        saying why); in lockstep it may also answer the step."""
        source = _source(msg)
        reason = setpoint_fault(msg)
        if reason is None and not self.gate.trusts(source):
            reason = "wrong_source"
        if reason is None:
            reason = self.stamps.judge(f"{source}:setpoint", msg.time_boot_ms, _ms(now),
                                       unstamped=not self.lockstep)
        if reason is not None:
            self._reject(msg.get_type(), reason, f"t {msg.time_boot_ms} ms from {source}")
            return
        text = self.sim.autopilot.set_position_target(
            msg.coordinate_frame, msg.type_mask, np.array([msg.x, msg.y, msg.z]),
            np.array([msg.vx, msg.vy, msg.vz]), now)
        if text:
            self.text(text, M.MAV_SEVERITY_WARNING)
        if self.lockstep:
            self._answer(msg)

    def _ack(self, msg: Any, command: int, result: int, text: str = "") -> None:
        self.enc.command_ack_send(command, result, 0, 0, msg.get_srcSystem(),
                                  msg.get_srcComponent())
        if text:
            ok = result == M.MAV_RESULT_ACCEPTED
            self.text(text, M.MAV_SEVERITY_INFO if ok else M.MAV_SEVERITY_WARNING)

    def _command(self, msg: Any, now: float) -> None:
        cmd, p = msg.command, command_params(msg)
        if (reason := command_fault(cmd, p)) is not None:
            self._reject(msg.get_type(), reason, f"command {cmd}")
            self._ack(msg, cmd, M.MAV_RESULT_DENIED)
            return
        ap, pos = self.sim.autopilot, self.sim.true_position(now)
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM and p[0] in (0.0, 1.0):
            out = ap.arm(p[0] == 1.0, now, pos)
            self._ack(msg, cmd, out.result, out.text)
        elif cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            self._ack(msg, cmd, M.MAV_RESULT_DENIED, f"arm: param1 must be 0 or 1, got {p[0]:g}")
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                self._ack(msg, cmd, M.MAV_RESULT_DENIED, "set mode: needs a custom mode")
                return
            out = ap.set_mode(p[1], now, pos)
            self._engaged(msg, out.accepted)
            self._ack(msg, cmd, out.result, out.text)
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = self.streams.set_interval(int(p[0]), p[1], now)
            self._ack(msg, cmd, M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED,
                      "" if ok else f"message {p[0]:g} is not streamed by this vehicle")
        elif cmd == M.MAV_CMD_REQUEST_MESSAGE:
            ok = self.send(int(p[0]), now)
            self._ack(msg, cmd, M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_UNSUPPORTED)
        else:
            self._ack(msg, cmd, M.MAV_RESULT_UNSUPPORTED)

    def _param_read(self, msg: Any) -> None:
        ps = self.sim.params
        names = ps.names()
        name = names[msg.param_index] if 0 <= msg.param_index < len(names) else msg.param_id
        if name in names:
            self.send_param(name)
        else:
            self._reject(msg.get_type(), "unknown_param", f"unknown parameter {msg.param_id!r}")

    def _param_set(self, msg: Any) -> None:
        name = msg.param_id
        if name not in self.sim.params.names():
            self._reject(msg.get_type(), "unknown_param", f"unknown parameter {name!r}")
            return
        if not math.isfinite(msg.param_value):
            self._reject(msg.get_type(), "not_finite", f"{name} = {msg.param_value}")
            self.send_param(name)  # the answer the sender waits for: the value is unchanged
            return
        try:
            self.sim.set_param(name, float(msg.param_value))
            self.on_params()
        except ParamRejected as exc:
            self.text(str(exc), M.MAV_SEVERITY_WARNING)
        self.send_param(name)


class SensorNode:
    """The sonar and camera component: scans out, camera requests in."""

    def __init__(self, suite: SensorSuite, enc: M.MAVLink,
                 position: Callable[[float], np.ndarray | None],
                 rejections: Rejections | None = None) -> None:
        self.suite = suite
        self.enc = enc
        self.sysid = enc.srcSystem
        self.position = position
        self.rejections = rejections if rejections is not None else Rejections("sim_vehicle")
        self.stamps = StampGuard()
        self.last: tuple[int, Scan, int] | None = None  # the latest scan: id, scan, time_boot_ms
        self.resent = 0
        #: sonar contacts per frame (``SIM_SNS_BATCH``): 1 sends AUV_SONAR_CONTACT
        self.contacts_per_frame = CONTACTS_PER_FRAME

    def heartbeat(self) -> None:
        self.enc.heartbeat_send(M.MAV_TYPE_CAMERA, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                M.MAV_STATE_ACTIVE)

    def send_scan(self, now: float) -> Scan | None:
        """Scan from the current sensor position and send summary + contacts; None without pose."""
        p = self.position(now)
        if p is None:
            return None
        scan_id, scan = self.suite.scan(p, now)
        self.last = (scan_id, scan, _ms(now))
        self._send(*self.last)
        return scan

    def resend_scan(self) -> None:
        """Send the latest scan again, frame for frame (lockstep: the answer is overdue)."""
        if self.last is not None:
            self.resent += 1
            self._send(*self.last)

    def _send(self, scan_id: int, scan: Scan, t: int) -> None:
        """The summary, then the contacts: one AUV_SONAR_CONTACT each, or, with
        ``contacts_per_frame`` above 1, AUV_SONAR_CONTACTS of up to that many (a lone one left
        over as an AUV_SONAR_CONTACT: 37 bytes on the wire, not ~220)."""
        sonar = self.suite.truth.sonar
        n = len(scan.points)
        self.enc.auv_sonar_scan_send(t, scan_id, *map(float, scan.position), scan.range,
                                     sonar.pd, sonar.pf, n)
        kinds = np.where(scan.kinds == KIND_OBSTACLE, M.AUV_CONTACT_KIND_OBSTACLE,
                         M.AUV_CONTACT_KIND_TARGET).tolist()
        points, sigmas, radii = scan.points.tolist(), scan.sigmas.tolist(), scan.radii.tolist()
        per = self.contacts_per_frame
        for first in range(0, n, per):
            last = min(first + per, n)
            if last - first == 1:
                self.enc.auv_sonar_contact_send(t, scan_id, first, kinds[first], *points[first],
                                                sigmas[first], radii[first])
                continue
            pad = [0.0] * (CONTACTS_PER_FRAME - (last - first))
            xyz = [[*column, *pad] for column in zip(*points[first:last], strict=True)]
            self.enc.auv_sonar_contacts_send(
                t, scan_id, first, last - first, kinds[first:last] + [0] * len(pad), *xyz,
                sigmas[first:last] + pad, radii[first:last] + pad)

    def handle(self, msg: Any, now: float) -> None:
        """Answer an AUV_CAMERA_REQUEST addressed to this component, once checked: a finite
        position, a stamp not ahead of the vehicle's clock nor behind its sender's last."""
        kind = msg.get_type()
        if kind != "AUV_CAMERA_REQUEST":
            return
        reason = None if for_me(msg, self.sysid, SENSOR_COMPONENT) else "wrong_target"
        q = np.array([msg.x, msg.y, msg.z], dtype=float)
        if reason is None and not np.isfinite(q).all():
            reason = "not_finite"
        if reason is None:
            reason = self.stamps.judge(f"{_source(msg)}:request", msg.time_boot_ms, _ms(now),
                                       future_ms=REQUEST_FUTURE_MS, unstamped=True)
        if reason is not None:
            self.rejections.drop(f"{kind}:{reason}", f"request {msg.request_id} {_target(msg)}")
            return
        p = self.position(now)
        verdict = None if p is None else self.suite.verdict(p, q, now)
        distance = math.inf if p is None else float(np.linalg.norm(q - p))
        if distance > _FLOAT32_MAX:  # a request near float32's limits: farther than it can say
            distance = math.inf
        if verdict is None:
            result, where = M.AUV_CAMERA_RESULT_OUT_OF_RANGE, q
        else:
            result = (M.AUV_CAMERA_RESULT_CONFIRMED if verdict.confirmed
                      else M.AUV_CAMERA_RESULT_NOTHING)
            where = verdict.position
        self.enc.auv_camera_verdict_send(_ms(now), msg.request_id, result, *map(float, where),
                                         distance)
