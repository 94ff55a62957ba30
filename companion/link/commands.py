"""Command API: what the companion asks of the vehicle, with named arguments and typed errors.

Acknowledged commands (:meth:`Commands.arm`, :meth:`~Commands.set_mode`,
:meth:`~Commands.set_message_interval`, :meth:`~Commands.param_set`) block
until the vehicle's answer and take a mandatory ``timeout`` (wall seconds:
in lockstep the vehicle's clock stands still while it waits for us, so only
the wall clock can bound a wait for a dead link). They resend every
``resend`` s until answered (COMMAND_LONG's ``confirmation`` counts the
resends, as the MAVLink command protocol says), raise :class:`LinkTimeout`
when no answer came and :class:`CommandDenied` / :class:`ParamRejected` when
the answer is no.

Streamed messages (:meth:`~Commands.setpoint`, :meth:`~Commands.camera_request`,
:meth:`~Commands.step_done`, :meth:`~Commands.heartbeat`,
:meth:`~Commands.statustext`) are fire-and-forget; the caller stamps them
with vehicle time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

from companion.decision.gain import TERMS, DecisionRecord
from companion.dialect import mavlink, mavutil
from companion.geometry import VectorLike
from companion.link.errors import CommandDenied, LinkTimeout, ParamRejected
from companion.link.statustext import send_statustext
from companion.link.transport import Transport

__all__ = ["Commands", "POSITION_ONLY", "POSITION_VELOCITY", "SUB_MODES", "GUIDED"]

#: SET_POSITION_TARGET_LOCAL_NED type_mask: use x, y, z only (ignore velocity,
#: acceleration, yaw, yaw rate). ArduSub ignores the position when any of bits
#: 0-2 is set, so 0x0DFC (bit 2) would be refused.
POSITION_ONLY = 0x0DF8
#: ... use x, y, z and vx, vy, vz (velocity feed-forward; ignore acceleration, yaw, yaw rate)
POSITION_VELOCITY = 0x0DC0
#: ArduSub mode name -> custom_mode number (pymavlink's table for MAV_TYPE_SUBMARINE)
SUB_MODES: dict[str, int] = dict(mavutil.mode_mapping_byname(mavlink.MAV_TYPE_SUBMARINE))
#: ArduSub's GUIDED custom_mode (4), the one mode the companion flies in
GUIDED = SUB_MODES["GUIDED"]


class Commands:
    """Commands to the autopilot ``(target_system, target_component)`` over ``transport``.

    ``camera_component``: the sonar/camera component (158) that camera
    requests go to.
    """

    def __init__(self, transport: Transport, *, target_system: int,
                 target_component: int = mavlink.MAV_COMP_ID_AUTOPILOT1,
                 camera_component: int = mavlink.MAV_COMP_ID_PERIPHERAL, resend: float = 0.5) -> None:
        self.t = transport
        self.target_system = target_system
        self.target_component = target_component
        self.camera_component = camera_component
        self.resend = resend

    def _from_target(self, msg: Any) -> bool:
        return (msg.get_srcSystem() == self.target_system
                and msg.get_srcComponent() == self.target_component)

    # --- acknowledged commands -------------------------------------------------------------

    def command_long(self, *, command: int, params: Sequence[float] = (), timeout: float,
                     what: str = "") -> Any:
        """COMMAND_LONG ``command`` with up to 7 ``params``; the ACCEPTED COMMAND_ACK.

        ``MAV_RESULT_IN_PROGRESS`` keeps waiting; any other result raises
        :class:`CommandDenied`; no answer within ``timeout`` s :class:`LinkTimeout`.
        """
        what = what or f"command {command}"
        p = (list(params) + [0.0] * 7)[:7]
        end = time.monotonic() + timeout
        confirmation = 0
        while (left := end - time.monotonic()) > 0:
            self.t.mav.command_long_send(self.target_system, self.target_component, command,
                                         confirmation, *p)
            confirmation = min(confirmation + 1, 255)
            try:
                ack = self.t.wait_for(
                    lambda m: m.get_type() == "COMMAND_ACK" and m.command == command
                    and self._from_target(m) and m.result != mavlink.MAV_RESULT_IN_PROGRESS,
                    min(left, self.resend), what)
            except LinkTimeout:
                continue
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                raise CommandDenied(command, ack.result, what)
            return ack
        raise LinkTimeout(f"no COMMAND_ACK for {what} within {timeout:g} s")

    def arm(self, *, timeout: float) -> None:
        """Arm the motors (MAV_CMD_COMPONENT_ARM_DISARM, param1 = 1)."""
        self.command_long(command=mavlink.MAV_CMD_COMPONENT_ARM_DISARM, params=(1.0,),
                          timeout=timeout, what="arm")

    def disarm(self, *, timeout: float) -> None:
        """Disarm the motors (MAV_CMD_COMPONENT_ARM_DISARM, param1 = 0)."""
        self.command_long(command=mavlink.MAV_CMD_COMPONENT_ARM_DISARM, params=(0.0,),
                          timeout=timeout, what="disarm")

    def set_mode(self, mode: str, *, timeout: float) -> None:
        """Switch to the ArduSub mode named ``mode`` (e.g. ``"GUIDED"``) by MAV_CMD_DO_SET_MODE."""
        try:
            number = SUB_MODES[mode.upper()]
        except KeyError:
            raise ValueError(f"unknown ArduSub mode {mode!r} (known: {', '.join(SUB_MODES)})") from None
        self.command_long(command=mavlink.MAV_CMD_DO_SET_MODE,
                          params=(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number),
                          timeout=timeout, what=f"set mode {mode.upper()}")

    def set_message_interval(self, *, message_id: int, interval: float, timeout: float) -> None:
        """Stream ``message_id`` every ``interval`` s (0: the vehicle's default, < 0: off)."""
        us = -1.0 if interval < 0 else interval * 1e6
        self.command_long(command=mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, params=(message_id, us),
                          timeout=timeout, what=f"set interval of message {message_id}")

    def _param_answer(self, name: str, send: Callable[[], None], timeout: float) -> Any:
        """Send (again every ``resend`` s) until the target's PARAM_VALUE for ``name`` comes
        (one with a value that is not a finite number is no answer)."""
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            send()
            try:
                return self.t.wait_for(lambda m: m.get_type() == "PARAM_VALUE"
                                       and m.param_id == name and self._from_target(m)
                                       and math.isfinite(m.param_value),
                                       min(left, self.resend), f"PARAM_VALUE {name}")
            except LinkTimeout:
                continue
        raise LinkTimeout(f"no PARAM_VALUE for {name} within {timeout:g} s")

    def param_get(self, *, name: str, timeout: float) -> float:
        """PARAM_REQUEST_READ ``name``: its value; :class:`LinkTimeout` when there is no answer
        (ArduPilot does not answer for a parameter it does not have)."""
        ans = self._param_answer(name, lambda: self.t.mav.param_request_read_send(
            self.target_system, self.target_component, name.encode(), -1), timeout)
        return float(ans.param_value)

    def param_set(self, *, name: str, value: float, timeout: float) -> float:
        """PARAM_SET ``name`` = ``value`` (REAL32); the value the vehicle confirms.

        Raises :class:`ParamRejected` when the PARAM_VALUE answer holds another value.
        """
        ans = self._param_answer(name, lambda: self.t.mav.param_set_send(
            self.target_system, self.target_component, name.encode(), float(value),
            mavlink.MAV_PARAM_TYPE_REAL32), timeout)
        tol = 1e-6 * max(1.0, abs(value))
        if abs(ans.param_value - value) > tol:
            raise ParamRejected(name, value, ans.param_value)
        return float(ans.param_value)

    # --- streamed messages -----------------------------------------------------------------

    def setpoint(self, *, position: VectorLike, time_ms: int,
                 velocity: VectorLike | None = None) -> None:
        """SET_POSITION_TARGET_LOCAL_NED (frame LOCAL_NED, z down, m): position-only, or with
        ``velocity`` (NED m/s) as feed-forward (:data:`POSITION_VELOCITY`)."""
        x, y, z = (float(v) for v in position)
        vx, vy, vz = (0.0, 0.0, 0.0) if velocity is None else (float(v) for v in velocity)
        mask = POSITION_ONLY if velocity is None else POSITION_VELOCITY
        self.t.mav.set_position_target_local_ned_send(
            time_ms, self.target_system, self.target_component, mavlink.MAV_FRAME_LOCAL_NED,
            mask, x, y, z, vx, vy, vz, 0, 0, 0, 0, 0)

    def camera_request(self, *, request_id: int, position: VectorLike, time_ms: int) -> None:
        """AUV_CAMERA_REQUEST: ask the camera to judge NED ``position`` (m)."""
        self.t.mav.auv_camera_request_send(time_ms, self.target_system, self.camera_component,
                                           request_id & 0xFFFF, *(float(v) for v in position))

    def step_done(self, *, time_ms: int) -> None:
        """AUV_STEP_DONE: the lockstep answer for the step stamped ``time_ms``."""
        self.t.mav.auv_step_done_send(time_ms, self.target_system, self.target_component)

    def heartbeat(self) -> None:
        """The companion's HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID)."""
        self.t.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                                  0, 0, mavlink.MAV_STATE_ACTIVE)

    def statustext(self, *, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """A STATUSTEXT; longer than 50 characters: in MAVLink 2 chunks."""
        send_statustext(self.t.mav, severity, text)

    def decision(self, *, record: DecisionRecord, time_ms: int) -> None:
        """AUV_DECISION: one gain decision (``record``) taken at the step stamped ``time_ms``;
        the contributions go in the order of :data:`~companion.decision.gain.TERMS`."""
        values = [float(record.contributions.get(name, 0.0)) for name in TERMS]
        slots = max(mavlink.MAVLink_auv_decision_message.array_lengths)  # the contributions array
        self.t.mav.auv_decision_send(time_ms, record.step, *record.cell, record.phase, record.gain,
                                     len(values), values + [0.0] * (slots - len(values)))
