"""Revisit-pheromone map (Li et al. 2021, section 3.4, Eq. 21-22).

Release rule (section 3.4; our reading): at a decision step a cell releases,
i.e. receives the external input ``I_k = release_value`` of Eq. 21, when

1. its probability satisfies Eq. 22, ``revisit_lower_bound(pd, pf) <= p < 0.5``
   (one or two misses from 0.5 in the paper's literal model; with the sub-cell
   model of :mod:`companion.maps.probability` also every partly seen cell,
   whose p stays between the bounds however often it is scanned);
2. at least one of its sample points has been seen (an unseen cell is
   the exploration term's business, not a revisit);
3. it is not confirmed (a confirmed cell has p = 1, so Eq. 22 excludes it);
4. the vehicle has not been inside it within the last ``revisit_time`` steps
   (``step - last_visit <= T_v`` blocks the release).

Pheromone only works at coverage ``>= min_coverage`` ("only when map coverage
is high"): below it the map is zero and nothing integrates.

Integration (interpretation): :meth:`RevisitMap.advance` integrates Eq. 21 with
the revisit constants (A = 0.2, B = 1, mu = 0.1, inverse-distance weights of
:mod:`companion.maps.diffusion`, ``B mu - A = -0.1``: time constant 10 steps)
with dt = 1 step, once per step elapsed since the previous call, at most
``MAX_ITERATIONS`` (50 steps = 5 time constants: steady state). It runs only
inside a window of +-``window`` cells around the vehicle (zero outside the
window), so its cost follows the vehicle, not the grid. The map is kept only
inside the current window: cells of the previous window that the new one no
longer covers are set to 0, so pheromone left behind is forgotten rather than
frozen (frozen values would come back stale, without the decay of the steps
spent away). The gain reads only the 26 neighbours of the vehicle's cell,
which lie inside the window. ``window`` should be at least the sonar range in
cells plus one, so that every cell whose probability the sonar could have
changed since the previous decision is inside it; by default it is that
(and at least ``MIN_WINDOW``).
"""

from __future__ import annotations

import math

import numpy as np

from companion.config import RevisitParams
from companion.maps.cells import check_cell
from companion.maps.diffusion import shunting_steps
from companion.maps.probability import revisit_lower_bound
from companion.sonar_model import SonarModel

__all__ = ["MAX_ITERATIONS", "MIN_WINDOW", "releasing", "RevisitMap"]

#: Cap on Eq. 21 iterations per call (5 time constants of the revisit network).
MAX_ITERATIONS = 50
#: Smallest half-width (cells) of the integration window.
MIN_WINDOW = 4


def releasing(
    p: np.ndarray, seen: np.ndarray, since_visit: np.ndarray, lower: float, revisit_time: float
) -> np.ndarray:
    """Boolean release mask of the rule in the module doc (conditions 1-4).

    ``p`` cell probabilities, ``seen`` seen sample counts (or booleans),
    ``since_visit`` steps since the last visit (inf when never visited).
    """
    # Eq. 22, plus "seen at all" and "not visited within T_v"
    return (lower <= p) & (p < 0.5) & (seen > 0) & (since_visit > revisit_time)


class RevisitMap:
    """Revisit pheromone per cell (section 3.4).

    Attributes (read-only for callers):

    * ``values`` — (n_cells,) pheromone, flat C order.
    * ``last_visit`` — (n_cells,) step of the last visit, -inf when never.
    * ``window`` — half-width (cells) of the integration window (module doc).
    * ``lower`` — the left side of Eq. 22 (from the sonar model's pd, pf).
    """

    def __init__(self, sonar: SonarModel, params: RevisitParams, window: int | None = None) -> None:
        if window is None:
            # module doc: at least the sonar range in cells plus one
            window = max(MIN_WINDOW, math.ceil(sonar.range_cells) + 1)
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"window must be a whole number of cells >= 1, got {window!r}")
        self.grid = sonar.grid
        self.params = params
        self.window = window
        self.lower = revisit_lower_bound(sonar.pd, sonar.pf)
        self.values = np.zeros(self.grid.n_cells)
        self.last_visit = np.full(self.grid.n_cells, -math.inf)
        self._last_step: int | None = None
        self._window = np.empty(0, dtype=np.int64)  # flat cells of the last window

    def visit(self, cell: int, step: int) -> None:
        """Record that the vehicle is inside flat ``cell`` at ``step``.

        Raises ValueError for a step earlier than the last :meth:`advance`.
        """
        c = check_cell(self.grid, cell)
        self.check_step(step)
        self.last_visit[c] = step

    def check_step(self, step: int) -> None:
        """ValueError unless ``step`` is a whole number >= the previous advance's step."""
        if isinstance(step, bool) or not isinstance(step, (int, np.integer)):
            raise ValueError(f"step must be a whole number, got {step!r}")
        if self._last_step is not None and step < self._last_step:
            raise ValueError(f"step {step} is earlier than the previous call's {self._last_step}")

    def advance(
        self, step: int, vehicle_cell: int, p: np.ndarray, seen: np.ndarray, coverage: float
    ) -> None:
        """Integrate Eq. 21 for the steps elapsed since the last call (module doc).

        ``p`` (n_cells,) probabilities, ``seen`` (n_cells,) seen sample counts,
        ``coverage`` cov(k) in [0, 1]. Only the window around ``vehicle_cell``
        is read or written. Raises ValueError, with no state change, on bad
        input or a step earlier than the previous call's.
        """
        c = check_cell(self.grid, vehicle_cell)
        n = self.grid.n_cells
        if np.shape(p) != (n,) or np.shape(seen) != (n,):
            raise ValueError(f"p and seen must be ({n},) arrays")
        if not 0.0 <= coverage <= 1.0:
            raise ValueError(f"coverage must be in [0, 1], got {coverage!r}")
        self.check_step(step)
        iterations = 1 if self._last_step is None else min(step - self._last_step, MAX_ITERATIONS)
        self._last_step = step
        if not self.params.enabled or coverage < self.params.min_coverage:
            self.values[self._window] = 0.0
            self._window = np.empty(0, dtype=np.int64)
            return
        idx = self.grid.unflat(c)
        axes = [np.arange(max(i - self.window, 0), min(i + self.window + 1, m))
                for i, m in zip(idx, self.grid.shape, strict=True)]
        flat = np.ravel_multi_index(np.ix_(*axes), self.grid.shape)
        # forget what the window left behind (module doc)
        self.values[np.setdiff1d(self._window, flat)] = 0.0
        pr = self.params
        inputs = pr.release_value * releasing(
            p[flat], seen[flat], step - self.last_visit[flat], self.lower, pr.revisit_time
        )
        # Eq. 21 with the revisit constants, dt = 1 step
        self.values[flat] = shunting_steps(self.values[flat], inputs, pr.A, pr.B, pr.mu, 1.0,
                                           iterations)
        self._window = flat.reshape(-1)
