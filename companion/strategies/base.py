"""The search core's step: observations in, one constrained setpoint out (paper section 6).

:class:`Searcher` is the part every strategy shares — the perception maps, the
obstacle map learnt from sonar, the suspect tracker, the planner and the
approach-and-confirm detour of Fig. 9 (steps 4-5) — around one hook,
:meth:`Searcher.next_goal`, that says where the search wants to go next
(the paper's gain function, a coverage pattern, a lawnmower).

It is a plain object: no sockets, no clocks. The caller passes each step's
pose, scan and camera verdict (from the in-process simulator or from MAVLink)
and forwards the returned setpoint and camera request. The same inputs give
the same outputs, which is what makes lockstep MAVLink missions and batch
missions identical step for step.

Interpretations:

* A suspect (see :mod:`companion.decision.suspects`) interrupts the search;
  the vehicle flies to the suspect's current mean position and, once within
  ``0.8 * confirm_distance``, asks the camera. Confirmed: the cell's
  probability becomes 1 (section 3.1); rejected: Eq. 13 on the cell. The search
  then resumes where it was (section 7.2 for the coverage baseline: on to the
  waypoint it was flying to). A strategy may instead fly back to the point
  where it left its track first (``rejoin_track``) or choose its goal afresh
  (``replan_after_detour``).
* An approach that lasts longer than ``max_approach_steps`` (a suspect inside
  an obstacle's safety sphere, say) is abandoned as a rejection.
* The mission ends when ``expected_targets`` are confirmed, when the search
  has nowhere left to go, or at ``max_steps``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from companion.config import MissionConfig
from companion.decision.gain import DecisionRecord
from companion.decision.suspects import Cluster, SuspectTracker
from companion.geometry import View, finite_ned
from companion.maps.perception import PerceptionMaps
from companion.observations import Scan, Verdict
from companion.planning.obstacles import ObstacleMap
from companion.planning.planner import Planner
from companion.sonar_model import SonarModel

__all__ = ["Mode", "StepInput", "StepOutput", "Searcher"]


class Mode(Enum):
    """What the vehicle is doing."""

    SEARCH = "search"
    APPROACH = "approach"
    DONE = "done"


@dataclass(frozen=True)
class StepInput:
    """One step's observations: vehicle time (s), step index, NED position (m), scan, verdict.

    ``yaw`` is the vehicle's reported heading (rad, from north towards east, as
    MAVLink's ATTITUDE.yaw); it gives the heading the first move is
    turn-limited from, until the vehicle has moved (None: no turn limit on the
    first move). ``earlier``: scans taken before ``scan`` that had no step of
    their own (a companion that fell behind the vehicle's real time), oldest
    first: folded into the maps, the obstacle map and the tracker before it, each
    from its own pose, and planned from never.
    """

    step: int
    time: float
    position: np.ndarray
    scan: Scan | None = None
    verdict: Verdict | None = None
    yaw: float | None = None
    earlier: tuple[Scan, ...] = ()


@dataclass(frozen=True)
class StepOutput:
    """One step's commands: the next position setpoint (NED m) and an optional camera request."""

    setpoint: np.ndarray
    mode: Mode
    confirm_request: np.ndarray | None = None
    events: tuple[str, ...] = field(default_factory=tuple)

    @property
    def done(self) -> bool:
        return self.mode is Mode.DONE


def _check_input(inp: StepInput) -> np.ndarray:
    """The step's NED position; ValueError, before any state changes, on unusable input."""
    pos = finite_ned(inp.position, "position")
    for scan in (*inp.earlier, inp.scan):
        if scan is None:
            continue
        finite_ned(scan.position, "scan position")
        if len(scan.points):
            finite_ned(scan.points, "contact positions", many=True)
            if not (np.isfinite(scan.radii).all() and (scan.radii >= 0).all()):
                raise ValueError("every contact radius must be a finite number >= 0 m")
    if inp.verdict is not None:
        finite_ned(inp.verdict.position, "verdict position")
    if inp.yaw is not None and not np.isfinite(inp.yaw):
        raise ValueError(f"yaw must be a finite angle (rad), got {inp.yaw!r}")
    return pos


class Searcher:
    """Shared search shell; subclasses implement :meth:`next_goal`."""

    name = "base"
    #: long-range goals set by a stall watchdog (strategies that have one count them)
    stall_goals = 0
    #: after a detour to a suspect, fly back to where the search left its track before going on
    #: to the goal (patterns: flying straight to the goal would leave the rest of a lane unseen)
    rejoin_track = False
    #: after a detour, ask :meth:`next_goal` afresh (``detoured`` is then True) instead of
    #: flying on to the goal
    replan_after_detour = False

    def __init__(self, cfg: MissionConfig) -> None:
        self.cfg = cfg
        # one sonar model (grid, lattice, R, pd, pf) for the maps, the tracker and the strategy
        self.sonar = SonarModel.from_config(cfg)
        self.grid = self.sonar.grid
        self.maps = PerceptionMaps(cfg, self.sonar)
        self.obstacles = ObstacleMap()
        self.planner = Planner(cfg.planner, self.grid)
        self.tracker = SuspectTracker(cfg, self.sonar)
        self.mode = Mode.SEARCH
        self.goal: np.ndarray | None = None
        self.heading: np.ndarray | None = None
        self.last_position: np.ndarray | None = None
        self.suspect: Cluster | None = None
        self.approach_steps = 0
        self.found: list[np.ndarray] = []
        self.rejoin: np.ndarray | None = None
        self.detoured = False

    @property
    def last_decision(self) -> DecisionRecord | None:
        """The newest gain decision (strategies with a gain function record theirs)."""
        return None

    # -- hook -----------------------------------------------------------------
    def next_goal(self, step: int, position: np.ndarray) -> np.ndarray | None:
        """Where the search goes next (NED m); None when it has nowhere left to go."""
        raise NotImplementedError

    def steer_point(self) -> np.ndarray:
        """Where the planner steers on the way to the (set) goal: the goal itself (a strategy
        whose goals are points along a longer straight line may steer at the line's far end)."""
        assert self.goal is not None
        return self.goal

    def observed(self, scan: Scan, view: View) -> None:
        """A hook: ``scan`` has been fused into the maps, ``view`` its sample points in range
        (a strategy may keep its own record of what was seen; the default keeps none)."""

    def goal_reached(self, position: np.ndarray) -> bool:
        """Reached: within :attr:`MissionConfig.goal_radius` of the goal (strategies may widen it)."""
        if self.goal is None:
            return True
        return float(np.linalg.norm(position - self.goal)) <= self.cfg.goal_radius

    # -- the step -------------------------------------------------------------
    def step(self, inp: StepInput) -> StepOutput:
        """Fold one step's observations in and return the next setpoint."""
        pos = _check_input(inp)
        events: list[str] = []
        if self.mode is Mode.DONE:
            return StepOutput(pos.copy(), Mode.DONE)
        self._track_heading(pos, inp.yaw)
        if inp.verdict is not None:
            events.append(self._on_verdict(inp.verdict))
        for scan in inp.earlier:
            self._fold(scan, inp.step, np.asarray(scan.position, dtype=float))
        if inp.scan is not None:
            self._fold(inp.scan, inp.step, pos)
        if self._finished():
            self.mode = Mode.DONE
            return StepOutput(pos.copy(), Mode.DONE, events=tuple(events))
        request = None
        if self.mode is Mode.SEARCH:
            self.suspect = self.tracker.nearest_suspect(pos)
            if self.suspect is not None:
                self.mode, self.approach_steps = Mode.APPROACH, 0
                if self.rejoin_track and self.rejoin is None:
                    self.rejoin = pos.copy()
                if self.replan_after_detour:
                    self.goal, self.detoured = None, True
                events.append(f"approach suspect at {np.round(self.suspect.position, 1).tolist()}")
        if self.mode is Mode.APPROACH:
            target, request = self._approach(pos, events)
        if self.mode is Mode.SEARCH and self.rejoin is not None:
            if float(np.linalg.norm(pos - self.rejoin)) <= self.cfg.goal_radius:
                self.rejoin = None
            else:
                target = self.rejoin
        if self.mode is Mode.SEARCH and self.rejoin is None:
            if self.goal is None or self.goal_reached(pos):
                self.goal = self.next_goal(inp.step, pos)
                if self.goal is None:
                    self.mode = Mode.DONE
                    events.append("search has nowhere left to go")
                    return StepOutput(pos.copy(), Mode.DONE, events=tuple(events))
            target = self.steer_point()
        # a vehicle reported just outside the area (noise, a drift) plans from the nearest
        # point inside it, which brings it back in
        nxt = self.planner.step(self.grid.clamp(pos), self.heading, target, self.obstacles)
        return StepOutput(nxt, self.mode, request, tuple(events))

    def _fold(self, scan: Scan, step: int, pos: np.ndarray) -> None:
        """``scan`` into the maps, the obstacle map and the tracker (misses counted within the
        sonar's range of ``pos``)."""
        view = self.maps.observe(scan, step)
        self.observed(scan, view)
        self.obstacles.add_contacts(scan.obstacles)
        self.tracker.observe(scan.targets, view, step, pos, scan.range)

    def forget_motion(self) -> None:
        """Forget the last position and heading (the vehicle rebooted or was moved): the next
        move is turn-limited from the yaw it reports, not from a jump to where it now is."""
        self.heading = self.last_position = None

    def _track_heading(self, pos: np.ndarray, yaw: float | None) -> None:
        """The heading is the direction the vehicle really moved last (Eq. 29's v1).

        Before the vehicle has moved it is the reported ``yaw`` (level), if any.

        A purely vertical move (horizontal part at most 1 mm: float32 wire
        positions round a vertical move by a few 1e-5 m) keeps the previous
        heading: the vehicle's yaw does not change while it only climbs or
        dives (Eq. 2: psi' = r), so the next horizontal move is turn-limited
        from the yaw it really has.
        """
        if self.last_position is not None:
            move = pos - self.last_position
            n = float(np.linalg.norm(move))
            if n > 1e-6 and (float(np.hypot(move[0], move[1])) > 1e-3 or self.heading is None):
                self.heading = move / n
        if self.heading is None and yaw is not None:
            self.heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        self.last_position = pos

    def _approach(self, pos: np.ndarray, events: list[str]) -> tuple[np.ndarray, np.ndarray | None]:
        assert self.suspect is not None
        if self.suspect.id not in self.tracker:
            # later scans erased the evidence before the camera could look
            events.append("suspect faded")
            self.suspect, self.mode = None, Mode.SEARCH
            return pos, None
        self.approach_steps += 1
        target = self.tracker.position_of(self.suspect.id)
        if self.approach_steps > self.cfg.suspect.max_approach_steps:
            events.append("approach abandoned")
            self._reject(target)
            return pos, None
        if float(np.linalg.norm(target - pos)) <= 0.8 * self.cfg.suspect.confirm_distance:
            return target, target
        return target, None

    def _on_verdict(self, verdict: Verdict) -> str:
        if self.suspect is None or self.suspect.id not in self.tracker:
            return "verdict ignored (no suspect)"
        near = self.tracker.position_of(self.suspect.id)
        off = float(np.linalg.norm(np.asarray(verdict.position) - near))
        if off > 2 * self.cfg.suspect.confirm_distance:
            return "verdict ignored (not about the current suspect)"
        known = any(float(np.linalg.norm(f - verdict.position)) < 1.0 for f in self.found)
        if verdict.confirmed and not known:
            self.tracker.confirm(self.suspect.id, verdict.position)
            self.maps.confirm(self.grid.flat_of(verdict.position))
            self.found.append(np.asarray(verdict.position, dtype=float).copy())
            msg = f"target confirmed at {np.round(verdict.position, 1).tolist()}"
        else:
            self._reject(self.tracker.position_of(self.suspect.id))
            msg = "suspect rejected"
        self.suspect, self.mode = None, Mode.SEARCH
        return msg

    def _reject(self, where: np.ndarray) -> None:
        assert self.suspect is not None
        self.tracker.reject(self.suspect.id)
        self.maps.reject(self.grid.flat_of(where))
        self.suspect, self.mode = None, Mode.SEARCH

    def _finished(self) -> bool:
        n = self.cfg.mission.expected_targets
        return n > 0 and len(self.found) >= n
