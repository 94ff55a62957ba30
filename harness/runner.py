"""In-process missions: the companion's mission executive over the simulator's models.

:class:`SimBackend` is the executive's backend (:class:`companion.executive.Backend`)
made of the same simulator objects the MAVLink software vehicle is made of — a
:class:`~sim_vehicle.mavlink.simulation.Simulation` (GUIDED autopilot, Eq. 2
kinematics with the vehicle's *true* limits, safety bookkeeping) and a
:class:`~sim_vehicle.mavlink.sensors.SensorSuite` (the true sonar and camera) —
minus the wire. One step is 1 s and at most 2 m of travel (section 7):

1. the sonar scans at the vehicle's true position (Eq. 3, 7-8), and the
   observation carries it with the true heading and last step's camera verdict;
2. the executive steps the searcher and sends the camera request, if any (the
   camera answers at once; its verdict reaches the searcher next step, as it
   would over MAVLink), then the setpoint;
3. the autopilot takes the setpoint and the vehicle flies the step towards it.

The simulation's own bookkeeping (which true target was confirmed when, path
length, clearance, collisions, area exits, setpoints the kinematics could not
fly exactly) never feeds back into the search. The run ends when the
executive ends it (the search is done, or ``max_steps``), or when every true
target has been confirmed (the backend ends it then; that step's setpoint is
not flown). Random streams are the software vehicle's
(:func:`sim_vehicle.randomness.rng_streams`: world draw, sonar), so a trial
is reproducible from its seed alone and the same as over MAVLink.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from companion.config import MissionConfig
from companion.decision.gain import DecisionRecord
from companion.dialect import mavlink
from companion.executive import MissionExecutive, MissionRecord, Observation, Severity
from companion.link.commands import GUIDED, POSITION_VELOCITY
from companion.observations import Verdict
from companion.strategies import DEFAULT_STRATEGY, STRATEGIES, Searcher
from sim_vehicle.mavlink.sensors import SensorSuite
from sim_vehicle.mavlink.simulation import Simulation
from sim_vehicle.world import World

__all__ = ["SimBackend", "TrialResult", "run_mission", "run_trial"]



class SimBackend:
    """The simulator in-process as the executive's backend (see the module docstring).

    Ground truth for the record: ``sim`` (world, safety counters), ``found``
    (step each true target was confirmed, or None), ``path`` (m flown),
    ``infeasible`` (setpoints the kinematics could not reach exactly),
    ``refused`` (setpoints the autopilot refused), ``texts`` (what the executive said).
    """

    def __init__(self, cfg: MissionConfig, world: World, seed: int) -> None:
        self.sim = Simulation(cfg, world, seed)
        self.suite = SensorSuite(self.sim.truth, self.sim.area, self.sim.world, self.sim.rng_sonar)
        start = self.sim.motion.position
        self.sim.autopilot.arm(True, 0.0, start)
        self.sim.autopilot.set_mode(GUIDED, 0.0, start)
        self.sim.safety.check(start)
        self.found: list[int | None] = [None] * len(self.sim.world.targets)
        self.step = 0
        self.path = 0.0
        self.infeasible = 0
        self.refused = 0
        self.verdict: Verdict | None = None
        self.texts: list[tuple[int, str]] = []
        self.decisions = 0

    @property
    def all_found(self) -> bool:
        return len(self.found) > 0 and all(f is not None for f in self.found)

    def next_observation(self, stale_after: float) -> Observation | None:
        if self.all_found:
            return None
        t = self.step * self.sim.step_length
        here = self.sim.motion
        _, scan = self.suite.scan(here.position, t)
        verdict, self.verdict = self.verdict, None
        return Observation(t, np.array(here.position), scan, verdict, here.psi)

    def request_camera(self, position: np.ndarray, time: float) -> None:
        v = self.suite.verdict(self.sim.motion.position, position, time)
        if v is not None and v.confirmed:
            i = self.suite.camera.target_index(v.position)
            if i is not None and self.found[i] is None:
                self.found[i] = self.step
        self.verdict = v

    def send_setpoint(self, position: np.ndarray, time: float) -> None:
        """Fly the step towards ``position`` (not when the last true target was just confirmed)."""
        if self.all_found:
            return
        sim = self.sim
        start = sim.motion.position
        velocity = (position - start) / sim.step_length  # the feed-forward, as over MAVLink
        if sim.autopilot.set_position_target(mavlink.MAV_FRAME_LOCAL_NED, POSITION_VELOCITY,
                                             position, velocity, time):
            self.refused += 1
        sim.begin_step(time)
        end = sim.motion.position
        if not (end == position).all():
            self.infeasible += 1  # the kinematics could not fly the planner's step exactly
        d = end - start
        self.path += math.sqrt(d.dot(d))  # np.linalg.norm's arithmetic, without its checks
        sim.safety.check(end)
        self.step += 1

    def hold(self, time: float) -> None:  # pragma: no cover - scans never stop in-process
        raise AssertionError("the in-process sonar never goes stale")

    def skip_step(self, time: float) -> None:  # pragma: no cover - always engaged
        raise AssertionError("the in-process vehicle is always engaged")

    def finish(self, end: str, setpoint: np.ndarray | None, time: float, action: str) -> None:
        """Nothing to do: the vehicle stays where the last step took it."""

    def say(self, text: str, severity: Severity) -> None:
        self.texts.append((int(severity), text))

    def explain(self, decision: DecisionRecord, time: float) -> None:
        self.decisions += 1  # in-process the searcher's decision_log is the record


@dataclass
class TrialResult:
    """What one mission did (the JSON record of a batch)."""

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
    unseen: int = 0
    stall_goals: int = 0
    turn_violations: int = 0
    infeasible_setpoints: int = 0
    false_confirmations: int = 0

    def to_json(self) -> dict:
        d = asdict(self)
        if not math.isfinite(d["min_clearance"]):
            d["min_clearance"] = None
        return d

    @classmethod
    def from_json(cls, record: dict) -> TrialResult:
        """The result of a :meth:`to_json` record (keys that are not fields, e.g. a campaign's
        ``config``, are left out)."""
        names = {f.name for f in fields(cls)}
        d = {k: v for k, v in record.items() if k in names}
        if d["min_clearance"] is None:
            d["min_clearance"] = math.inf
        return cls(**d)


def run_mission(
    searcher: Searcher,
    cfg: MissionConfig,
    world: World,
    *,
    seed: int,
    max_steps: int | None = None,
    timing: bool = False,
    on_step: Callable[[int, Searcher], None] | None = None,
) -> tuple[MissionRecord, SimBackend]:
    """Run ``searcher`` over a :class:`SimBackend` of ``cfg`` in ``world``; the record and backend.

    The vehicle starts at ``cfg.area.start``; ``max_steps`` defaults to the
    mission's; ``timing`` keeps each search step's wall time.
    """
    backend = SimBackend(cfg, world, seed)
    limit = cfg.mission.max_steps if max_steps is None else max_steps
    rec = MissionExecutive(searcher, backend, max_steps=limit, record_steps=False, timing=timing,
                           on_step=on_step).run()
    return rec, backend


def run_trial(
    cfg: MissionConfig,
    world: World,
    *,
    seed: int,
    strategy: str = DEFAULT_STRATEGY,
    max_steps: int | None = None,
    on_step: Callable[[int, Searcher], None] | None = None,
) -> TrialResult:
    """Run one mission in-process and return its record.

    ``world`` may carry a random-target protocol (its targets are drawn from
    ``seed``) and the simulator's truth (``[sonar]``, ``[motion]``,
    ``[camera]``; the mission's values where absent). ``on_step(step,
    searcher)`` is called after every step (progress display, tests).
    """
    if strategy not in STRATEGIES:
        raise ValueError(f"unknown strategy {strategy!r} (known: {', '.join(STRATEGIES)})")
    rec, backend = run_mission(STRATEGIES[strategy](cfg), cfg, world, seed=seed,
                               max_steps=max_steps, on_step=on_step)
    done = [f for f in backend.found if f is not None]
    safety = backend.sim.safety
    truth = backend.sim.world.targets
    false = sum(1 for p in rec.found  # what the companion confirmed where no true target is
                if not len(truth) or np.linalg.norm(truth - np.asarray(p), axis=1).min() > 1.0)
    return TrialResult(
        seed=seed,
        strategy=strategy,
        targets=len(backend.found),
        steps=rec.steps,
        steps_to_all=(max(done) + 1) if backend.all_found else None,
        found_steps=[None if f is None else f + 1 for f in backend.found],
        path_length=round(backend.path, 1),
        false_suspects=rec.false_suspects,
        min_clearance=round(safety.min_clearance, 2),
        collisions=safety.collisions,
        left_area=safety.area_exits,
        uncertainty=rec.uncertainty,
        coverage=round(rec.coverage, 4),
        unseen=rec.unseen,
        stall_goals=rec.stall_goals,
        turn_violations=rec.turn_violations,
        infeasible_setpoints=backend.infeasible,
        false_confirmations=false,
    )
