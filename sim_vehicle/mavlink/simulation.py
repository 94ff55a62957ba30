"""The simulated vehicle as a plain object: physics steps, interpolation, safety bookkeeping.

Time model (documented in ``docs/sim_vehicle.md``): the physics advances in
steps of ``planner.step`` seconds (1 s = 2 m at 2 m/s, the paper's section 7).
At the start of each step the autopilot's guidance is fixed and
:func:`~sim_vehicle.kinematics.step_toward` gives the state at the step's end;
Eq. 2 integrated that way is a straight segment, so positions in between (for
telemetry at any rate, and for collision checks) are exact linear
interpolations. A setpoint that arrives during a step is flown from the next
step. The vehicle flies with its *true* motion limits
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
from sim_vehicle.kinematics import VehicleState, step_toward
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
        self.autopilot = Autopilot(mission.area, self.params.vehicle.setpoint_loss_timeout)
        self.state = VehicleState(position=np.array(mission.area.start, dtype=float))
        self._end = self.state
        self.step_start = 0.0
        self.safety = SafetyMonitor(self.world, self.area)
        self.trajectory: list[np.ndarray] = []
        self._fix_time = math.nan
        self._fix: np.ndarray | None = None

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
        return new

    # --- stepping ----------------------------------------------------------------------------

    def begin_step(self, now: float) -> list[str]:
        """Start the step at ``now`` (s): failsafe check, then commit the move; STATUSTEXTs."""
        self.state = self._end
        self.step_start = now
        self.trajectory.append(self.state.position)
        p = self.state.position
        texts = self.check_setpoints(now)
        target = self.autopilot.guidance(now, p).target
        dt = self.step_length
        if target is None:
            self._end = VehicleState(position=p, psi=self.state.psi)
        else:
            self._end = step_toward(self.state, target, dt, self.truth.motion)
        return texts

    def check_setpoints(self, now: float) -> list[str]:
        """Setpoint-loss failsafe check at ``now`` (every tick); STATUSTEXTs.

        When it fires during a step the vehicle stops where it is at ``now`` for
        the rest of the step (the segment collapses to that point).
        """
        here = self.true_position(now)
        text = self.autopilot.update(now, here)
        if text and now > self.step_start:
            self.state = self._end = VehicleState(position=here, psi=self._end.psi)
        return [text] if text else []

    def true_position(self, t: float) -> np.ndarray:
        """Ground-truth NED position (m) at ``t`` within the current step."""
        f = min(max((t - self.step_start) / self.step_length, 0.0), 1.0)
        return self.state.position + f * (self._end.position - self.state.position)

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
