"""The paper's method: cell-to-cell moves chosen by the search gain function (sections 4, 6).

At each decision (when the current goal cell is reached) the maps are brought
up to date (attraction activation, revisit pheromone, :meth:`PerceptionMaps.decide_update`)
and the arbiter of Eq. 25 picks one of the 26 neighbouring cells, never the
previous one; the planner then flies to its centre, sensing every step.

End-game cycling (a trap of the literal reading): above 80 % coverage Eq. 25's uncertainty and
exploration terms are near zero and the pheromone alone decides, so the
vehicle can circle a few cells for ever. A progress watchdog guards against
that: when ``stall_decisions`` consecutive decisions neither raised the
coverage nor lowered the total uncertainty by at least
``stall_uncertainty``, the next goal is the cell with the most remaining
uncertainty, discounted by distance (``mu / (1 + d / 2R)``), flown to
directly; gain decisions resume from there. It never fires while the paper's
rule makes progress, so the default behaviour is the paper's.

Every gain decision is kept as a plain :class:`~companion.decision.gain.DecisionRecord`
(step, cell, phase of Eq. 25, total gain and each term's weighted contribution) in
the bounded :attr:`PaperSearch.decision_log`, newest last (:attr:`PaperSearch.last_decision`),
for a log or review tool; :attr:`PaperSearch.decisions` counts every decision, the
watchdog's and the fallback's too, which leave no record.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from companion.decision.gain import DecisionRecord, SearchGain
from companion.strategies.base import Searcher

__all__ = ["PaperSearch"]


class PaperSearch(Searcher):
    """Gain-function search (the paper's method, by name: ``--strategy paper``)."""

    name = "paper"
    #: how many gain decisions :attr:`decision_log` keeps (the oldest drop out)
    decision_log_size = 256

    def __init__(self, cfg) -> None:
        super().__init__(cfg)
        self.gain = SearchGain(cfg.gain, self.sonar, cfg.revisit.B)
        self.previous_cell: tuple[int, int, int] | None = None
        self.previous_move: np.ndarray | None = None
        self.goal_cell: tuple[int, int, int] | None = None
        self.steps_on_goal = 0
        self.history: list[tuple[float, float]] = []
        self.stall_goals = 0
        self.decision_log: deque[DecisionRecord] = deque(maxlen=self.decision_log_size)
        self.decisions = 0

    @property
    def last_decision(self) -> DecisionRecord | None:
        """The latest gain decision's record; None before the first."""
        return self.decision_log[-1] if self.decision_log else None

    def goal_reached(self, position: np.ndarray) -> bool:
        """Reached: near the goal cell's centre, or inside the goal cell for a long while
        (the turn limits may keep the vehicle circling a small cell's centre)."""
        if super().goal_reached(position):
            return True
        self.steps_on_goal += 1
        inside = self.grid.index_of(position) == self.goal_cell
        return inside and self.steps_on_goal > self.cfg.goal_patience

    def _blocked(self, points: np.ndarray) -> np.ndarray:
        """Which NED points (c, 3) lie inside a known obstacle's safety sphere."""
        return self.obstacles.blocked(points, self.cfg.planner.safety_margin)

    def _stalled(self) -> bool:
        n = self.cfg.gain.stall_decisions
        if len(self.history) <= n:
            return False
        cov0, unc0 = self.history[-n - 1]
        cov1, unc1 = self.history[-1]
        return cov1 <= cov0 and unc0 - unc1 < self.cfg.gain.stall_uncertainty

    def _most_uncertain(self, position: np.ndarray) -> tuple[int, int, int] | None:
        mu = self.maps.mu
        if float(mu.max(initial=0.0)) <= self.cfg.gain.done_uncertainty:
            return None
        centres = self.grid.centre(self.grid.unflat(np.arange(self.grid.n_cells)))
        d = np.linalg.norm(centres - position, axis=1)
        score = mu / (1.0 + d / (2.0 * self.cfg.sonar.range))
        score[self._blocked(centres)] = 0.0
        best = int(np.argmax(score))
        return tuple(int(v) for v in self.grid.unflat(best))  # type: ignore[return-value]

    def next_goal(self, step: int, position: np.ndarray) -> np.ndarray | None:
        if self.maps.total_uncertainty <= self.cfg.gain.done_uncertainty:
            return None  # every cell is known: nothing left to learn
        cell = self.grid.index_of(position)
        self.maps.decide_update(step, position)
        self.history.append((self.maps.coverage, self.maps.total_uncertainty))
        self.decisions += 1
        if self._stalled():
            target = self._most_uncertain(position)
            if target is None:
                return None
            self.stall_goals += 1
            self.history.clear()
            self.previous_cell, self.previous_move = None, None
            return self._set_goal(target)
        decision = self.gain.evaluate(
            cell=cell,
            previous_cell=self.previous_cell,
            previous_move=self.previous_move,
            mu=self.maps.mu,
            searched=self.maps.searched,
            coverage=self.maps.coverage,
            attraction=self.maps.attraction_values,
            attraction_active=self.maps.attraction_active,
            pheromone=self.maps.revisit_values,
            blocked=self._blocked,
        )
        if decision is None or decision.blocked[decision.chosen]:
            target = self._most_uncertain(position)
            return None if target is None else self._set_goal(target)
        self.decision_log.append(decision.record(step))
        self.previous_cell, self.previous_move = cell, decision.move
        return self._set_goal(decision.cell)

    def _set_goal(self, cell: tuple[int, int, int]) -> np.ndarray:
        self.goal_cell = cell
        self.steps_on_goal = 0
        return self.grid.centre(cell)
