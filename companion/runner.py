"""In-process mission runner: the search core driven by the simulator's models, step by step.

One step is 1 s and at most 2 m of travel (section 7). Each step:

1. the simulated sonar scans at the vehicle's true position (Eq. 3, 7-8);
2. the strategy folds the scan (and last step's camera verdict) in and returns
   a setpoint and perhaps a camera request;
3. the camera answers the request (its verdict reaches the strategy next step,
   as it would over MAVLink);
4. the vehicle flies toward the setpoint with the kinematics of Eq. 2.

The simulation's own bookkeeping (which true target was confirmed when,
path length, clearance, collisions, total uncertainty every 600 steps) never
feeds back into the strategy; the run ends when the strategy says it is done
(``expected_targets`` confirmed, nothing left to search), when every true
target has been confirmed (``steps_to_all``), or at ``max_steps``. Random streams come from
:func:`sim_vehicle.randomness.rng_streams` (world draw, sonar), the same as the
MAVLink vehicle's, so a trial is reproducible from its seed alone.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from companion.config import MissionConfig
from companion.strategies import STRATEGIES, StepInput
from sim_vehicle.camera import Camera
from sim_vehicle.kinematics import VehicleState, step_toward
from sim_vehicle.randomness import rng_streams
from sim_vehicle.sonar import SimSonar
from sim_vehicle.world import World, clearance

__all__ = ["TrialResult", "run_trial", "UNCERTAINTY_EVERY"]

#: Table 6 samples the total uncertainty every 600 steps.
UNCERTAINTY_EVERY = 600


@dataclass
class TrialResult:
    """What one mission did (the JSON record of ``companion batch``)."""

    seed: int
    strategy: str
    targets: int
    steps: int
    steps_to_all: int | None
    found_steps: list[int | None]
    path_length: float
    false_suspects: int
    min_clearance: float
    collisions: int
    left_area: int
    uncertainty: list[float] = field(default_factory=list)
    coverage: float = 0.0
    stall_goals: int = 0
    turn_violations: int = 0
    infeasible_setpoints: int = 0

    def to_json(self) -> dict:
        d = asdict(self)
        if not math.isfinite(d["min_clearance"]):
            d["min_clearance"] = None
        return d


def run_trial(
    cfg: MissionConfig,
    world: World,
    *,
    seed: int,
    strategy: str = "paper",
    max_steps: int | None = None,
    on_step: Callable[[int, object], None] | None = None,
) -> TrialResult:
    """Run one mission in-process and return its record.

    ``world`` may carry a random-target protocol: its targets are drawn from
    ``seed``. ``on_step(step, searcher)`` is called after every step (progress
    display, tests).
    """
    if strategy not in STRATEGIES:
        raise ValueError(f"unknown strategy {strategy!r} (known: {', '.join(STRATEGIES)})")
    rng_world, rng, _ = rng_streams(seed)
    world = world.draw_targets(rng_world, cfg.area)
    limit = cfg.mission.max_steps if max_steps is None else max_steps
    searcher = STRATEGIES[strategy](cfg)
    sonar = SimSonar(cfg, world)
    camera = Camera(world, cfg.suspect.confirm_distance)
    grid = searcher.grid
    dt = cfg.planner.step
    state = VehicleState(position=np.asarray(cfg.area.start, dtype=float))
    found: list[int | None] = [None] * len(world.targets)
    verdict = None
    path = 0.0
    min_clear = clearance(state.position, world)
    collisions = left = infeasible = 0
    inside_obstacle = False
    uncertainty: list[float] = []
    step = 0
    for step in range(limit + 1):
        if step % UNCERTAINTY_EVERY == 0:
            uncertainty.append(round(float(searcher.maps.total_uncertainty), 3))
        if step == limit:
            break
        t = step * dt
        pos = np.array(state.position)
        scan = sonar.scan(pos, t, rng)
        out = searcher.step(StepInput(step=step, time=t, position=pos, scan=scan, verdict=verdict,
                                      yaw=state.psi))
        verdict = None
        if out.confirm_request is not None:
            verdict = camera.verdict(pos, out.confirm_request, t)
            if verdict is not None and verdict.confirmed:
                i = camera.target_index(verdict.position)
                if i is not None and found[i] is None:
                    found[i] = step
        if on_step is not None:
            on_step(step, searcher)
        if out.done or all(f is not None for f in found) and len(found):
            step += 1
            break
        state = step_toward(state, out.setpoint, dt, cfg.planner)
        if not np.array_equal(state.position, out.setpoint):
            infeasible += 1  # the kinematics could not fly the planner's step exactly
        path += float(np.linalg.norm(state.position - pos))
        c = clearance(state.position, world)
        min_clear = min(min_clear, c)
        if c < 0.0 and not inside_obstacle:
            collisions += 1
        inside_obstacle = c < 0.0
        if not grid.contains(state.position):
            left += 1
    done = [f for f in found if f is not None]
    all_found = len(done) == len(found) and len(found) > 0
    return TrialResult(
        seed=seed,
        strategy=strategy,
        targets=len(found),
        steps=step,
        steps_to_all=(max(done) + 1) if all_found else None,
        found_steps=[None if f is None else f + 1 for f in found],
        path_length=round(path, 1),
        false_suspects=searcher.tracker.false_suspects,
        min_clearance=round(min_clear, 2),
        collisions=collisions,
        left_area=left,
        uncertainty=uncertainty,
        coverage=round(float(searcher.maps.coverage), 4),
        stall_goals=getattr(searcher, "stall_goals", 0),
        turn_violations=searcher.planner.turn_violations,
        infeasible_setpoints=infeasible,
    )
