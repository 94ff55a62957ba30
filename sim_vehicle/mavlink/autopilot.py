"""The simulated autopilot's behaviour: arming, modes, setpoint validation, setpoint-loss failsafe.

A plain object with no sockets and no clock of its own: every call takes the
vehicle time ``now`` (s). Commands return an :class:`Outcome` (the
``MAV_RESULT`` to put in ``COMMAND_ACK`` and an optional STATUSTEXT);
:meth:`Autopilot.guidance` tells the physics where the vehicle should be at a
given time (the physics asks at the start of the step it is about to fly).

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
* **Two kinds of target.** A position-only target is a *waypoint leg*: ArduSub
  hands it to its waypoint navigator, which starts a new leg from rest every
  time one arrives. Each accepted position-only target gets a new leg number
  (:attr:`Guidance.leg`) so the physics can restart its speed ramp
  (``SIM_WP_ACCEL``, :class:`~sim_vehicle.mavlink.simulation.Simulation`). A
  position + velocity target is a moving point ``p + v (t - t_msg)`` (``t_msg``:
  when it was handled) tracked without any leg: :attr:`Guidance.leg` is None.
  With a zero velocity the point is ``p`` itself, with no arithmetic, so such a
  target is flown exactly like a position-only one without a ramp.
* **No GUIDED before a position estimate.** ArduSub's EKF has no position for
  a while after boot (about 41 s in SITL) and refuses GUIDED until then with
  ``MAV_RESULT_FAILED`` and "Mode change failed: GUIDED requires position".
  Here the estimate is ready ``ekf_delay`` s after boot (``SIM_EKF_DELAY``,
  default 0); the other modes need no position, as in ArduSub. Unlike ArduSub,
  nothing happens to a vehicle already in GUIDED when the delay is raised
  later (there is no EKF failsafe).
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
_FAILED = mavlink.MAV_RESULT_FAILED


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
    """What to fly next: towards ``target`` (NED m), or nowhere when ``target`` is None (idle).

    ``leg``: the number of the waypoint leg a position-only target started, None
    for every other target (holding, surfacing, a position + velocity target).
    """

    target: np.ndarray | None
    leg: int | None = None


class Autopilot:
    """Mode/arming state machine and GUIDED setpoint handling (see the module docstring).

    Read-only attributes: ``mode`` (SubMode), ``armed``, ``failsafe`` (True while
    holding for lack of setpoints), ``setpoint`` (NED m or None),
    ``setpoint_velocity`` (NED m/s), ``setpoint_time`` (s), ``legs`` (position-only
    targets accepted so far). ``ekf_delay``: s after boot before GUIDED is possible.
    """

    def __init__(self, area: AreaParams, loss_timeout: float, mode: SubMode = SubMode.MANUAL,
                 ekf_delay: float = 0.0):
        self.area = area
        self.loss_timeout = loss_timeout
        self.ekf_delay = ekf_delay
        self.legs = 0
        self._leg: int | None = None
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
        if mode == SubMode.GUIDED and not self.position_ready(now):
            return Outcome(_FAILED, "Mode change failed: GUIDED requires position")
        changed = mode != self.mode
        self._enter(mode, now, position)
        return Outcome(_ACCEPTED, f"mode {mode.name}" if changed else "")

    def position_ready(self, now: float) -> bool:
        """True once the position estimate exists (``ekf_delay`` s after boot)."""
        return now >= self.ekf_delay - 1e-9

    def _enter(self, mode: SubMode, now: float, position: np.ndarray) -> None:
        self.mode = mode
        self.failsafe = False
        self.setpoint = None
        self.setpoint_velocity = np.zeros(3)
        self.setpoint_time = now
        self._leg = None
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
        if vel_bits:  # position only: a new waypoint leg
            self.legs += 1
            self._leg = self.legs
        else:
            self._leg = None
        if self.failsafe:
            self.failsafe = False
            return "setpoints resumed"
        return ""

    # --- each step ---------------------------------------------------------------------------

    def loss_due(self, now: float) -> bool:
        """Whether the failsafe fires at vehicle time ``now`` (the check of :meth:`update`)."""
        return (self.armed and self.mode == SubMode.GUIDED and not self.failsafe
                and now - self.setpoint_time >= self.loss_timeout - 1e-9)

    def loss_at(self) -> float:
        """Vehicle s from which :meth:`loss_due` may hold, as things are (inf: it cannot fire
        before something changes: a setpoint, a mode change, disarming)."""
        if self.armed and self.mode == SubMode.GUIDED and not self.failsafe:
            return self.setpoint_time + self.loss_timeout - 1e-6
        return math.inf

    def update(self, now: float, position: np.ndarray) -> str:
        """Run the failsafe check at vehicle time ``now``; returns a STATUSTEXT or ""."""
        if self.loss_due(now):
            self.failsafe = True
            self.setpoint = None
            self._hold = np.array(position, dtype=float)
            return f"setpoint lost {now - self.setpoint_time:.1f} s: holding position"
        return ""

    def guidance(self, now: float, position: np.ndarray) -> Guidance:
        """Where the vehicle at ``position`` should be at vehicle time ``now``.

        A position + velocity target with a nonzero velocity is the moving point
        ``p + v (now - t_msg)``; every other target is a fixed point.
        """
        if not self.armed:
            return Guidance(None)
        if self.mode == SubMode.SURFACE:
            return Guidance(np.array([position[0], position[1], 0.0]))
        if self.mode == SubMode.GUIDED and self.setpoint is not None:
            if self.setpoint_velocity.any():
                dt = now - self.setpoint_time
                return Guidance(self.setpoint + self.setpoint_velocity * dt)
            return Guidance(self.setpoint, self._leg)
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

