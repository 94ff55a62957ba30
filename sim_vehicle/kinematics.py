"""The software vehicle's motion: the simplified AUV kinematics of Eq. 2 under the turn limits.

Eq. 2 (roll and pitch ignored; the paper prints a second derivative for the
first, an erratum), with positions NED m (xi, eta, zeta) = (north, east, down):

    xi'   = u cos(psi) - v sin(psi)
    eta'  = u sin(psi) + v cos(psi)
    zeta' = w
    psi'  = r

Interpretations
---------------
* Sway ``v`` is 0 (a torpedo-like AUV moves along its heading); ``u`` is the
  horizontal surge speed, ``w`` the heave speed (auxiliary vertical thrusters,
  section 5.1), both in m/s; ``psi`` is the heading (rad, from north towards
  east), ``r`` the yaw rate (rad/s).
* One call integrates one step of length ``dt`` with the heading at the end
  of the step (semi-implicit Euler: ``psi+ = psi + r dt``, then
  ``p+ = p + dt (u cos psi+, u sin psi+, w)``). The path is therefore the
  planner's own piecewise-straight one: a step the planner of Eq. 29-32 marks
  as feasible is flown exactly.
* Limits, all from :class:`~companion.config.PlannerParams`:

  - the speed through the water ``sqrt(u^2 + w^2)`` never exceeds ``speed``
    (section 7: 2 m/s), so a step never exceeds ``speed * dt`` metres;
  - the climb angle satisfies ``|gamma| <= max_climb`` or the move is purely
    vertical (section 5.1). A steeper wanted move is flown as the paper says:
    "the AUV will move ... at a fixed speed in the vertical direction until
    the angle gamma meets the condition";
  - the yaw rate is at most :func:`yaw_rate_limit`: the largest heading change
    any planner-feasible step can need (a direct turn of up to ``direct_turn``
    in 3-D between two directions climbing at up to ``max_climb``, or a
    gradual ``azimuth_step``), per ``step`` seconds. For the paper's 30 deg /
    30 deg this is 34.8 deg/s. A wanted heading beyond it is approached at the
    limit, and the vehicle moves along its new heading only as far as that
    brings it closer to the setpoint (the projection) and keeps it between
    where it was and the setpoint on both horizontal axes, possibly 0: an
    ArduSub vehicle can turn on the spot, and it flies towards its target
    rather than swinging wide of it. So it stays inside any box that holds
    it and its setpoint (the area, whatever a lagging link sent it last).
  - a move with no horizontal part (at most ``STEER_MIN`` = 1 mm, below which
    float32 wire positions round) keeps the heading (r = 0).
* A step may be given a lower speed cap than ``speed`` (``max_speed``): the
  mean speed a leg's acceleration ramp allows over that step
  (:func:`ramp_step`). The path is still one straight segment per step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_vehicle.truth import MotionTruth
from sim_vehicle.world import as_point

__all__ = ["STEER_MIN", "VehicleState", "yaw_rate_limit", "step_toward", "step_velocity",
           "ramp_step"]

_EPS = 1e-9  # rad, and relative: numerical slack when checking that a step is feasible
#: m: a smaller horizontal offset is carried along a vertical move without steering. Over
#: MAVLink a setpoint straight below the vehicle is float32 (~1e-4 m resolution at 800 m),
#: so it is a few 1e-5 m off horizontally; yawing towards that would turn the vehicle at random.
STEER_MIN = 1e-3


@dataclass(frozen=True)
class VehicleState:
    """Kinematic state of Eq. 2: NED position (m), heading psi (rad), u, v, w (m/s), r (rad/s).

    ``u, v, w, r`` are the values over the last step (all 0 at rest).
    """

    position: np.ndarray
    psi: float = 0.0
    u: float = 0.0
    v: float = 0.0
    w: float = 0.0
    r: float = 0.0

    def __post_init__(self) -> None:
        p = as_point(self.position, "vehicle position")
        p.setflags(write=False)
        object.__setattr__(self, "position", p)
        if not (math.isfinite(self.psi) and math.isfinite(self.u) and math.isfinite(self.v)
                and math.isfinite(self.w) and math.isfinite(self.r)):
            name = next(n for n in ("psi", "u", "v", "w", "r")
                        if not math.isfinite(getattr(self, n)))
            raise ValueError(f"vehicle state {name} must be finite")

    @property
    def speed(self) -> float:
        """Speed through the water (m/s)."""
        return math.sqrt(self.u**2 + self.v**2 + self.w**2)


def _wrap(angle: float) -> float:
    """``angle`` (rad) wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def yaw_rate_limit(limits: MotionTruth) -> float:
    """Largest yaw rate (rad/s) the vehicle can turn at; see the module docstring.

    Two directions climbing at gamma with azimuths alpha apart make the 3-D
    angle theta with ``cos(theta) = cos^2(gamma) cos(alpha) + sin^2(gamma)``;
    the azimuth change of a direct turn theta = direct_turn is largest at
    gamma = max_climb (same sign for both directions).
    """
    g = math.radians(min(limits.max_climb, 89.999))
    theta = math.radians(limits.direct_turn)
    cos_alpha = (math.cos(theta) - math.sin(g) ** 2) / math.cos(g) ** 2
    direct = math.acos(max(-1.0, min(1.0, cos_alpha)))
    return max(direct, math.radians(limits.azimuth_step)) / limits.step


def step_toward(
    state: VehicleState, setpoint: np.ndarray, dt: float, limits: MotionTruth,
    max_speed: float | None = None,
) -> VehicleState:
    """The state after flying ``dt`` seconds towards the NED position ``setpoint`` (m).

    Reaches ``setpoint`` exactly (the returned position equals it) when the
    straight move there is within every limit of the module docstring;
    otherwise moves as far towards it as the limits allow. ``max_speed``
    (m/s, None: ``limits.speed``) caps this step's speed below the top speed.
    """
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0 s, got {dt!r}")
    target = as_point(setpoint, "setpoint")
    d = target - state.position
    # scalars from here on (the same IEEE operations as on the arrays); np.hypot is the C
    # library's, which math.hypot is not
    dn, de, dz = d.tolist()
    h = float(np.hypot(dn, de))
    feasible = True

    # heading: psi+ = psi + r dt with |r| <= yaw_rate_limit (Eq. 2, psi' = r)
    psi = state.psi
    steer = h > STEER_MIN
    if steer:
        turn = _wrap(math.atan2(de, dn) - state.psi)
        max_turn = yaw_rate_limit(limits) * dt
        if abs(turn) > max_turn + _EPS:
            feasible = False
            psi = state.psi + math.copysign(max_turn, turn)
            en, ee = math.cos(psi), math.sin(psi)
            # along the new heading: as far as brings it closer (the projection), and no
            # farther on either axis than the setpoint is (it never swings wide of it)
            reach = max(0.0, dn * en + de * ee)
            for dk, ek in ((dn, en), (de, ee)):
                if ek != 0.0:
                    reach = min(reach, max(0.0, dk / ek))
            dn, de = reach * en, reach * ee
            h = float(np.hypot(dn, de))
        else:
            psi = state.psi + turn

    # climb: |gamma| <= max_climb, or a purely vertical move (section 5.1)
    if limits.max_climb < 90.0 and steer:
        allowed = h * math.tan(math.radians(limits.max_climb))
        if abs(dz) > allowed * (1.0 + _EPS):
            feasible = False
            dz = math.copysign(abs(dz) - allowed, dz)
            dn, de, h = 0.0, 0.0, 0.0

    # speed: |(u, w)| dt <= speed dt; scaling keeps heading and climb angle
    move = np.array([dn, de, dz])
    length = math.sqrt(move.dot(move))  # np.linalg.norm's arithmetic
    reach = (limits.speed if max_speed is None else min(max_speed, limits.speed)) * dt
    if length > reach * (1.0 + _EPS):
        feasible = False
        move *= reach / length
        h *= reach / length

    position = target if feasible else state.position + move
    return VehicleState(
        position=position,
        psi=_wrap(psi),
        u=h / dt,
        v=0.0,
        w=float(move[2]) / dt,
        r=_wrap(psi - state.psi) / dt,
    )


def step_velocity(
    state: VehicleState, velocity: np.ndarray, dt: float, limits: MotionTruth
) -> VehicleState:
    """The state after ``dt`` s of a velocity setpoint (NED m/s).

    Flies :func:`step_toward` the point ``velocity * dt`` ahead, so the same limits apply.
    """
    v = as_point(velocity, "velocity setpoint")
    return step_toward(state, state.position + v * dt, dt, limits)


def ramp_step(speed: float, accel: float, top: float, dt: float) -> tuple[float, float]:
    """(mean speed, end speed) in m/s over ``dt`` s of accelerating at ``accel`` (m/s^2) from
    ``speed`` up to ``top`` and no further (a leg flown from rest starts at ``speed`` = 0)."""
    start = min(speed, top)
    if accel <= 0.0 or start >= top:
        return top, top
    end = start + accel * dt
    if end <= top:
        return 0.5 * (start + end), end
    t_top = (top - start) / accel  # reaches the top speed within the step
    return (0.5 * (start + top) * t_top + top * (dt - t_top)) / dt, top
