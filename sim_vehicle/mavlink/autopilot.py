"""The simulated autopilot's behaviour: arming, modes, setpoint validation, setpoint-loss failsafe.

A plain object with no sockets and no clock of its own: every call takes the
vehicle time ``now`` (s). Commands return an :class:`Outcome` (the
``MAV_RESULT`` to put in ``COMMAND_ACK`` and an optional STATUSTEXT);
:meth:`Autopilot.guidance` tells the physics what to fly for the next step.

Mirrors ArduSub where it matters to a companion:

* ``SET_POSITION_TARGET_LOCAL_NED`` is acted on only in GUIDED and only in
  ``MAV_FRAME_LOCAL_NED``. As in ArduSub, a position is used only when none of
  the x/y/z ignore bits (0x7) is set. Accepted masks: position only (velocity
  bits 0x38 all set, e.g. 0x0DF8) and position + velocity (velocity bits all
  clear, e.g. 0x0DC0; the target then moves along the velocity, ArduPilot's
  pos-vel target). Acceleration, force and yaw bits are ignored. Anything else
  (velocity-only, a partial mask, another frame, a position outside the area)
  is ignored with a STATUSTEXT saying why; in other modes setpoints are
  ignored, with one STATUSTEXT per mode entry.
* Entering GUIDED holds the current position until a setpoint arrives; a
  position-only target is held until the next one.
* Setpoint-loss failsafe (like PX4's ``COM_OF_LOSS_T``): in GUIDED, when no
  valid setpoint has arrived for ``setpoint_loss_timeout`` s, the vehicle holds
  the position it has at that moment and says so; the next valid setpoint
  resumes guidance (also announced).
* SURFACE climbs straight up to z = 0 and holds there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.config import AreaParams
from companion.dialect import mavlink
from sim_vehicle.mavlink.modes import HOLDING_MODES, SIMULATED_MODES, SubMode

__all__ = ["Outcome", "Guidance", "Autopilot", "POS_IGNORE", "VEL_IGNORE"]

POS_IGNORE = 0x007  #: x, y, z ignore bits of POSITION_TARGET_TYPEMASK
VEL_IGNORE = 0x038  #: vx, vy, vz ignore bits

_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
_DENIED = mavlink.MAV_RESULT_DENIED
_UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED


@dataclass(frozen=True)
class Outcome:
    """Result of one command: ``result`` (MAV_RESULT) and a STATUSTEXT (``text``, or "")."""

    result: int
    text: str = ""

    @property
    def accepted(self) -> bool:
        return self.result == _ACCEPTED


@dataclass(frozen=True)
class Guidance:
    """What to fly next: towards ``target`` (NED m), or nowhere when ``target`` is None (idle)."""

    target: np.ndarray | None


class Autopilot:
    """Mode/arming state machine and GUIDED setpoint handling (see the module docstring).

    Read-only attributes: ``mode`` (SubMode), ``armed``, ``failsafe`` (True while
    holding for lack of setpoints), ``setpoint`` (NED m or None),
    ``setpoint_velocity`` (NED m/s), ``setpoint_time`` (s).
    """

    def __init__(self, area: AreaParams, loss_timeout: float, mode: SubMode = SubMode.MANUAL):
        self.area = area
        self.loss_timeout = loss_timeout
        self.mode = mode
        self.armed = False
        self.failsafe = False
        self.setpoint: np.ndarray | None = None
        self.setpoint_velocity = np.zeros(3)
        self.setpoint_time = 0.0
        self._hold: np.ndarray | None = None
        self._told_not_guided = False

    # --- commands ----------------------------------------------------------------------------

    def arm(self, armed: bool, now: float, position: np.ndarray) -> Outcome:
        """MAV_CMD_COMPONENT_ARM_DISARM. Always possible (the sim has no pre-arm checks)."""
        if armed == self.armed:
            return Outcome(_ACCEPTED, "already armed" if armed else "already disarmed")
        self.armed = armed
        self._enter(self.mode, now, position)
        return Outcome(_ACCEPTED, "Arming motors" if armed else "Disarming motors")

    def set_mode(self, custom_mode: float, now: float, position: np.ndarray) -> Outcome:
        """SET_MODE / MAV_CMD_DO_SET_MODE with an ArduSub custom_mode number."""
        if not (math.isfinite(custom_mode) and float(custom_mode).is_integer()
                and int(custom_mode) in SubMode._value2member_map_):
            return Outcome(_UNSUPPORTED, f"mode {custom_mode:g} is not an ArduSub mode")
        mode = SubMode(int(custom_mode))
        if mode not in SIMULATED_MODES:
            return Outcome(_DENIED, f"mode {mode.name} not supported by the software vehicle")
        changed = mode != self.mode
        self._enter(mode, now, position)
        return Outcome(_ACCEPTED, f"mode {mode.name}" if changed else "")

    def _enter(self, mode: SubMode, now: float, position: np.ndarray) -> None:
        self.mode = mode
        self.failsafe = False
        self.setpoint = None
        self.setpoint_velocity = np.zeros(3)
        self.setpoint_time = now
        self._hold = np.array(position, dtype=float)
        self._told_not_guided = False

    def set_position_target(
        self, frame: int, type_mask: int, position: np.ndarray, velocity: np.ndarray, now: float
    ) -> str:
        """SET_POSITION_TARGET_LOCAL_NED; returns a STATUSTEXT ("" when accepted silently)."""
        if self.mode != SubMode.GUIDED:
            if self._told_not_guided:
                return ""
            self._told_not_guided = True
            return f"setpoint ignored: mode {self.mode.name}, setpoints need GUIDED"
        if frame != mavlink.MAV_FRAME_LOCAL_NED:
            return f"setpoint ignored: frame {frame} unsupported, use MAV_FRAME_LOCAL_NED (1)"
        if type_mask & POS_IGNORE:
            return (f"setpoint ignored: type_mask 0x{type_mask:04X} ignores position "
                    "(bits 0-2); position-only is 0x0DF8")
        vel_bits = type_mask & VEL_IGNORE
        if vel_bits not in (0, VEL_IGNORE):
            return f"setpoint ignored: type_mask 0x{type_mask:04X} sets only some velocity bits"
        p = np.asarray(position, dtype=float)
        v = np.zeros(3) if vel_bits else np.asarray(velocity, dtype=float)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            return "setpoint ignored: not finite"
        lo = np.asarray(self.area.origin, dtype=float)
        hi = lo + np.asarray(self.area.size, dtype=float)
        if np.any(p < lo) or np.any(p > hi):
            return (f"setpoint ignored: ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) is outside the "
                    "search area")
        self.setpoint, self.setpoint_velocity, self.setpoint_time = p, v, now
        if self.failsafe:
            self.failsafe = False
            return "setpoints resumed"
        return ""

    # --- each step ---------------------------------------------------------------------------

    def update(self, now: float, position: np.ndarray) -> str:
        """Run the failsafe check at vehicle time ``now``; returns a STATUSTEXT or ""."""
        if not (self.armed and self.mode == SubMode.GUIDED) or self.failsafe:
            return ""
        if now - self.setpoint_time >= self.loss_timeout - 1e-9:
            self.failsafe = True
            self.setpoint = None
            self._hold = np.array(position, dtype=float)
            return f"setpoint lost {now - self.setpoint_time:.1f} s: holding position"
        return ""

    def guidance(self, now: float, position: np.ndarray) -> Guidance:
        """Where to fly at vehicle time ``now`` from ``position``."""
        if not self.armed:
            return Guidance(None)
        if self.mode == SubMode.SURFACE:
            return Guidance(np.array([position[0], position[1], 0.0]))
        if self.mode == SubMode.GUIDED and self.setpoint is not None:
            dt = now - self.setpoint_time
            return Guidance(self.setpoint + self.setpoint_velocity * dt)
        assert self.mode in HOLDING_MODES or self.mode == SubMode.GUIDED
        return Guidance(self._hold)

    @property
    def base_mode(self) -> int:
        """HEARTBEAT base_mode: custom mode enabled, guided/stabilize flags, armed flag."""
        m = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode == SubMode.GUIDED:
            m |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            m |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return m

