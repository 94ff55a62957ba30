"""The simulated vehicle as a plain object: physics steps, interpolation, safety bookkeeping.

Time model (documented in ``docs/sim_vehicle.md``): the physics advances in
steps of ``planner.step`` seconds (1 s = 2 m at 2 m/s, the paper's section 7).
At the start of each step the autopilot's guidance is fixed and
:func:`~sim_vehicle.kinematics.step_toward` gives the state at the step's end;
Eq. 2 integrated that way is a straight segment, so positions in between (for
telemetry at any rate, and for collision checks) are exact linear
interpolations. A setpoint that arrives during a step is flown from the next
step.

Waypoint legs (``SIM_WP_ACCEL`` > 0): ArduSub flies a position-only target as
a waypoint leg that starts from rest each time a target arrives. Here a new
leg (a new position-only target) sets the vehicle's speed along its track to
0; each step it then accelerates at ``SIM_WP_ACCEL`` up to the top speed, and
the step's move is capped at the mean speed of that ramp
(:func:`~sim_vehicle.kinematics.ramp_step`). The next step of the same leg
starts from the speed the ramp reached (or, when the move was cut short by
arriving or by the turn limit, from the step's actual speed). One 1 s step of
a fresh leg covers ``a/2`` m, so targets sent once a step give ``a/2`` m/s
(0.3 m/s with ArduSub's 0.6 m/s^2) whatever their spacing. Unlike ArduSub
there is no deceleration at the end of a leg (the vehicle stops at the target
as before) and telemetry shows each step's mean speed, not the ramp within
it. Position + velocity targets, holds and SURFACE are not legs and fly at
the top speed; with ``SIM_WP_ACCEL`` = 0 nothing is ramped (the legacy
behaviour, bit for bit).

The vehicle flies with its *true* motion limits
(:class:`~sim_vehicle.truth.MotionTruth`, from the world file and the ``SIM_*``
parameters, defaulting to the mission's planner values). The setpoint-loss
failsafe is checked every tick (:meth:`check_setpoints`); when it fires
during a step the vehicle stops where it is. Ground truth
(``true_position``, the :class:`~sim_vehicle.safety.SafetyMonitor` counters,
the trajectory) is kept here; only :meth:`position_fix` adds the report
errors of :mod:`.noise`.

Random streams: ``SeedSequence(seed).spawn(3)`` gives the generators for
(world draw, sonar, position reports), in that order, so changing telemetry
rates never changes the sonar's draws.
"""

from __future__ import annotations

import math

import numpy as np

from companion.config import MissionConfig
from sim_vehicle.kinematics import VehicleState, ramp_step, step_toward
from sim_vehicle.mavlink.autopilot import Autopilot
from sim_vehicle.mavlink.noise import position_fix
from sim_vehicle.mavlink.params import ParamStore, VehicleParams
from sim_vehicle.randomness import rng_streams
from sim_vehicle.safety import SafetyMonitor
from sim_vehicle.truth import Truth
from sim_vehicle.world import World

__all__ = ["Simulation", "rng_streams"]


class Simulation:
    """One simulated vehicle in one world (see the module docstring).

    Attributes: ``world`` (with any random targets drawn), ``area`` (the
    search area: the fence and the start), ``params`` (:class:`ParamStore`
    over the vehicle's truth), ``autopilot``, ``state`` (VehicleState at the
    start of the current step, or where a failsafe stopped it), ``step_start``
    (s), ``safety`` (:class:`SafetyMonitor`), ``trajectory`` (true positions at
    step starts), ``rng_sonar``.
    """

    def __init__(
        self, mission: MissionConfig, world: World, seed: int,
        vehicle: VehicleParams | None = None,
    ) -> None:
        rng_world, self.rng_sonar, self._rng_noise = rng_streams(seed)
        self.area = mission.area
        self.world = world.draw_targets(rng_world, mission.area)
        self.params = ParamStore(Truth.of(mission, world.truth, world.source), vehicle)
        vp = self.params.vehicle
        self.autopilot = Autopilot(mission.area, vp.setpoint_loss_timeout, ekf_delay=vp.ekf_delay)
        self.state = VehicleState(position=np.array(mission.area.start, dtype=float))
        self._end = self.state
        self.step_start = 0.0
        self.safety = SafetyMonitor(self.world, self.area)
        self.trajectory: list[np.ndarray] = []
        self._fix_time = math.nan
        self._fix: np.ndarray | None = None
        self._noted: list[float] = []  # ticks of the current segment noted for a safety check
        self._settled: list[np.ndarray] = []  # true positions of noted ticks of earlier segments
        self._leg: int | None = None  # the waypoint leg being flown, and its speed (m/s)
        self._leg_speed = 0.0

    @property
    def truth(self) -> Truth:
        """The simulated sonar, motion and camera as they are now."""
        return self.params.truth

    @property
    def step_length(self) -> float:
        """Seconds per physics step."""
        return self.truth.motion.step

    def set_param(self, name: str, value: float) -> float:
        """PARAM_SET through the store (ParamRejected on a bad value); applies the change."""
        new = self.params.set(name, value)
        self.autopilot.loss_timeout = self.params.vehicle.setpoint_loss_timeout
        self.autopilot.ekf_delay = self.params.vehicle.ekf_delay
        return new

    # --- stepping ----------------------------------------------------------------------------

    def begin_step(self, now: float) -> list[str]:
        """Start the step at ``now`` (s): failsafe check, then commit the move; STATUSTEXTs."""
        self._settle()
        self.state = self._end
        self.step_start = now
        self.trajectory.append(self.state.position)
        p = self.state.position
        texts = self.check_setpoints(now)
        dt = self.step_length
        guide = self.autopilot.guidance(now, p)
        if guide.target is None:
            self._end = VehicleState(position=p, psi=self.state.psi)
        else:
            self._end = self._fly(guide.target, guide.leg, dt)
        return texts

    def _fly(self, target: np.ndarray, leg: int | None, dt: float) -> VehicleState:
        """The step's end flying towards ``target``, ramped when it is waypoint leg ``leg``."""
        accel, top = self.params.vehicle.wp_accel, self.truth.motion.speed
        if leg is None or accel <= 0.0:
            self._leg = None
            return step_toward(self.state, target, dt, self.truth.motion)
        if leg != self._leg:  # a new position-only target: the leg starts from rest
            self._leg, self._leg_speed = leg, 0.0
        mean, end_speed = ramp_step(self._leg_speed, accel, top, dt)
        end = step_toward(self.state, target, dt, self.truth.motion, max_speed=mean)
        moved = float(np.linalg.norm(end.position - self.state.position)) / dt
        self._leg_speed = end_speed if moved >= mean * (1.0 - 1e-9) else moved
        return end

    def check_setpoints(self, now: float) -> list[str]:
        """Setpoint-loss failsafe check at ``now`` (every tick); STATUSTEXTs.

        When it fires during a step the vehicle stops where it is at ``now`` for
        the rest of the step (the segment collapses to that point).
        """
        if not self.autopilot.loss_due(now):  # most ticks: no need of the position
            return []
        here = self.true_position(now)
        text = self.autopilot.update(now, here)
        if text and now > self.step_start:
            self._settle()
            self.state = self._end = VehicleState(position=here, psi=self._end.psi)
        return [text] if text else []

    def true_position(self, t: float) -> np.ndarray:
        """Ground-truth NED position (m) at ``t`` within the current step."""
        f = min(max((t - self.step_start) / self.step_length, 0.0), 1.0)
        return self.state.position + f * (self._end.position - self.state.position)

    def true_positions(self, times: list[float]) -> np.ndarray:
        """:meth:`true_position` at each of ``times`` (s), as an (n, 3) array, in one pass."""
        f = np.clip((np.array(times) - self.step_start) / self.step_length, 0.0, 1.0)
        return self.state.position + f[:, None] * (self._end.position - self.state.position)

    @property
    def velocity(self) -> np.ndarray:
        """NED velocity (m/s) over the current step."""
        return (self._end.position - self.state.position) / self.step_length

    @property
    def motion(self) -> VehicleState:
        """The kinematic state flown during the current step (heading and rates of its end)."""
        return self._end

    def check_safety(self, t: float) -> list[str]:
        """Fold the true position at ``t`` into :attr:`safety`; a description of each new event."""
        return self.safety.check(self.true_position(t))

    def note_safety(self, t: float) -> None:
        """Note the tick at ``t`` (s, within the current step) for :meth:`check_noted_safety`."""
        self._noted.append(t)

    def _settle(self) -> None:
        """The true positions of the noted ticks, before the segment they lie on changes."""
        if self._noted:
            self._settled.append(self.true_positions(self._noted))
            self._noted = []

    def check_noted_safety(self) -> list[str]:
        """Fold the true positions at the noted ticks, in order, into :attr:`safety` in one pass
        (as :meth:`check_safety` at each of them); a description of each new event."""
        self._settle()
        if not self._settled:
            return []
        positions, self._settled = np.vstack(self._settled), []
        return self.safety.check_many(positions)

    def position_fix(self, t: float) -> np.ndarray | None:
        """The reported position at ``t`` (noisy, sometimes an outlier, None on a dropout).

        Every position message sent at the same ``t`` carries the same fix.
        """
        if t != self._fix_time:
            self._fix_time = t
            self._fix = position_fix(self.true_position(t), self.params.vehicle, self._rng_noise)
        return self._fix

    def summary(self) -> dict:
        """Ground-truth bookkeeping for the end-of-run report."""
        path = np.array(self.trajectory or [self.state.position])
        return {
            "steps": len(self.trajectory),
            "time_s": self.step_start,
            "distance_m": float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()),
            "final_position": self.state.position.tolist(),
            "collisions": self.safety.collisions,
            "area_exits": self.safety.area_exits,
            "mode": self.autopilot.mode.name,
            "armed": self.autopilot.armed,
        }
