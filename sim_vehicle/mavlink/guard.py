"""What the vehicle checks before it acts on a message: fields, stamps, and the lockstep answer.

Plain cores, no sockets: the nodes (:mod:`.nodes`) ask them about each
message they handle and drop what fails, counted per reason
(:class:`~companion.link.statustext.Rejections`).

* :func:`command_fault` — the parameters a command uses must be finite, and
  a message id or a base mode a whole number in its range (``int(nan)``
  would raise);
* :func:`setpoint_fault` — a position target's position, and its velocity
  when the type mask uses it, must be finite, the velocity no faster than
  the fastest the vehicle can be set to (the autopilot then refuses, with a
  reason, a position outside the area or a mask it does not fly);
* :class:`StampGuard` — a stamp (``time_boot_ms``, the sender's copy of the
  vehicle's clock) may not be ahead of the vehicle's own clock, nor behind
  the last stamp accepted on its stream; 0 is "not stamped" where the sender
  need not stamp (a ground station's setpoint outside lockstep, a camera
  request);
* :class:`LockstepGate` — which message answers the step the vehicle waits
  for (see the class).
"""

from __future__ import annotations

import math
from typing import Any

from companion.dialect import mavlink as M
from sim_vehicle.mavlink.autopilot import VEL_IGNORE
from sim_vehicle.mavlink.params import PARAMS

__all__ = ["MAX_SETPOINT_SPEED", "Source", "command_params", "command_fault", "setpoint_fault",
           "StampGuard", "LockstepGate"]

Source = tuple[int, int]
"""(system, component) of a message's sender."""

#: m/s: a setpoint velocity beyond the highest SIM_SPEED is no vehicle's
MAX_SETPOINT_SPEED = next(p.hi for p in PARAMS if p.name == "SIM_SPEED")

#: how many leading parameters each command the vehicle acts on uses
_USED_PARAMS = {M.MAV_CMD_COMPONENT_ARM_DISARM: 1, M.MAV_CMD_DO_SET_MODE: 2,
                M.MAV_CMD_SET_MESSAGE_INTERVAL: 2, M.MAV_CMD_REQUEST_MESSAGE: 1}
_MESSAGE_ID_MAX = (1 << 24) - 1  # MAVLink 2 message ids are 24 bits


def _whole(v: float, hi: int) -> bool:
    return v.is_integer() and 0 <= v <= hi


def command_params(msg: Any) -> tuple[float, ...]:
    """param1..param4 of a COMMAND_LONG or COMMAND_INT (all the vehicle uses)."""
    return (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4))


def command_fault(command: int, params: tuple[float, ...]) -> str | None:
    """What is wrong with the parameters of ``command`` (a short reason), None if nothing."""
    used = params[:_USED_PARAMS.get(command, 0)]
    if not all(math.isfinite(v) for v in used):
        return "param_not_finite"
    if command in (M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE) and \
            not _whole(params[0], _MESSAGE_ID_MAX):
        return "bad_message_id"
    if command == M.MAV_CMD_DO_SET_MODE and not _whole(params[0], 255):
        return "bad_base_mode"
    return None


def setpoint_fault(msg: Any) -> str | None:
    """What is wrong with the fields of a SET_POSITION_TARGET_LOCAL_NED, None if nothing."""
    if not all(math.isfinite(v) for v in (msg.x, msg.y, msg.z)):
        return "not_finite"
    if not msg.type_mask & VEL_IGNORE:  # the velocity is used
        v = (msg.vx, msg.vy, msg.vz)
        if not all(math.isfinite(c) for c in v):
            return "not_finite"
        if math.sqrt(sum(c * c for c in v)) > MAX_SETPOINT_SPEED:
            return "too_fast"
    return None


class StampGuard:
    """The last stamp accepted on each stream; judges the next one (see the module docstring)."""

    def __init__(self) -> None:
        self._last: dict[str, int] = {}

    def judge(self, stream: str, t: int, now_ms: int, *, future_ms: int = 0,
              unstamped: bool = False) -> str | None:
        """None when stamp ``t`` (ms) of ``stream`` is believed at vehicle time ``now_ms`` (and
        it becomes the stream's last), else why not; ``unstamped``: 0 means "not stamped"."""
        if unstamped and t == 0:
            return None
        if t > now_ms + future_ms:
            return "time_future"
        last = self._last.get(stream)
        if last is not None and t < last:
            return "time_backwards"
        self._last[stream] = t
        return None


class LockstepGate:
    """Which message answers the lockstep step the vehicle waits for.

    :meth:`expect` the step stamped ``t_ms``; :meth:`offer` each candidate
    answer (an ``AUV_STEP_DONE``, or a setpoint the vehicle accepted). It is
    the answer only when it echoes that step's stamp exactly, is addressed to
    the autopilot itself (not a broadcast) and comes from a source that
    engaged the vehicle (took it to GUIDED: :meth:`engaged_by`) — or from
    anyone before anyone did (the companion answers steps while it waits to
    engage). So neither a stamp far ahead (which used to answer every step to
    come) nor another sender's answer releases the vehicle. An echo of the
    step answered last is a duplicate (over a lossy link the companion
    answers again) and is ignored; anything else is refused with a reason.
    """

    def __init__(self, target: Source) -> None:
        self.target = target
        self.partners: set[Source] = set()
        self.expected: int | None = None
        self.last: int | None = None

    @property
    def answered(self) -> bool:
        return self.expected is not None and self.expected == self.last

    def expect(self, t_ms: int) -> None:
        """Wait for the answer to the step stamped ``t_ms``."""
        self.expected = t_ms

    def engaged_by(self, source: Source) -> None:
        """``source`` took the vehicle to GUIDED: its answers count from now on."""
        self.partners.add(source)

    def trusts(self, source: Source) -> bool:
        """Whether ``source`` may drive the vehicle (it engaged it, or nobody has yet)."""
        return not self.partners or source in self.partners

    def offer(self, t_ms: int, source: Source, target: Source) -> str | None:
        """Take an answer stamped ``t_ms``; None when taken (or a duplicate), else why not."""
        if target != self.target:
            return "wrong_target"
        if not self.trusts(source):
            return "wrong_source"
        if self.expected is None or t_ms == self.last:
            return None
        if t_ms == self.expected:
            self.last = t_ms
            return None
        if t_ms > self.expected:
            return "time_future"
        if self.last is not None and t_ms < self.last:
            return "time_backwards"
        return "not_this_step"
