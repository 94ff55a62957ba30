"""The search gain function, Eq. 25-28: five terms and the arbiter that weighs them.

Following MOOS-IvP's helm, each term ("behaviour") is a pure scoring function
registered by name in :data:`TERMS`; it reads the candidate moves and the k-1
maps (a :class:`Situation`) and knows nothing of the other terms or of the
weights. :class:`SearchGain` is the arbiter: it takes the weights of the
current phase of Eq. 25 by term name (:func:`phase_weights`, derived from
:class:`~companion.config.GainParams` in :func:`phase_rows` only), adds the
weighted terms, picks the best move and keeps every term's contribution, which
:meth:`Decision.record` condenses into a plain :class:`DecisionRecord` for
logs and review.

Candidates (section 2.4, Fig. 4): the 26 neighbours of the current cell that
lie inside the area, except the previous cell. A candidate whose centre lies
within an obstacle's safety sphere has gain 0 (section 4.1: "the search
performance gain of the grid is set to 0") and is never chosen while another
exists.

Interpretations (where the paper is ambiguous or misprinted):

* phi(a) of Eq. 26-27 is the set of in-area cells whose centres are within the
  sonar range of a's centre (7 cells for 100 m cells, R = 100 m).
* Eq. 26 sums the uncertainty over phi(a), which ranges 0..|phi| (0..7) while
  the other terms range 0..1; we divide the sum by the full |phi| (a constant)
  so the phase weights of Eq. 25 compare like with like, while a candidate
  whose sonar sphere pokes out of the area still scores lower, as with the
  plain sum (dividing by the in-area count instead would favour the faces,
  where half the sonar looks outside, and slows the search by ~10 %).
* Eq. 27 as printed sums S_b (searched); the text means the *unsearched*
  fraction, which is what we compute.
* I_C (steering cost) is 1 when the move's direction differs from the previous
  move's, 0 otherwise (and 0 for the first move). It is the one cost of Eq. 25
  (``- w_C I_C``): its term's ``sign`` is -1, the weights stay positive as printed.
* I_D: the attraction values of the 26 candidates divided by the largest of
  them, so the best-attracted candidate scores 1 wherever the vehicle is (the
  transient of Eq. 21 is tiny far from the source, see
  :mod:`companion.maps.attraction`); 0 when no source is active.
* I_E: the revisit pheromone of the candidate divided by B (0..1).
* Eq. 25's rows overlap; we read them as cov < 50 %, 50 % <= cov < 80 % and
  cov >= 80 %. The third row has no steering term (weight 0), as printed.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from companion import kernels
from companion.config import GainParams
from companion.geometry import NEIGHBOUR_OFFSETS, Grid
from companion.sonar_model import SonarModel

__all__ = [
    "TERMS",
    "WEIGHT_ORDER",
    "Term",
    "Situation",
    "Decision",
    "DecisionRecord",
    "SearchGain",
    "uncertainty_gain",
    "exploration_gain",
    "steering_cost",
    "attraction_gain",
    "revisit_gain",
    "phase_rows",
    "phase_weights",
]


def _phi_sum(values: np.ndarray, grid: Grid, cells: np.ndarray, phi: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """Sum of ``values`` (flat, per cell) over the in-area part of phi(a), and its size,
    for each candidate cell index (c, 3)."""
    shape = grid.shape
    kern = kernels.compiled()
    if kern is not None:  # the same gathered (c, m) matrix in one pass; summed by numpy alike
        gathered, n = kern.phi_gather(values, np.asarray(cells, dtype=np.int64),
                                      np.asarray(phi, dtype=np.int64), shape)
        return gathered.sum(axis=1), n
    strides = np.array([shape[1] * shape[2], shape[2], 1], dtype=np.int64)
    flat = (cells @ strides)[:, None] + (phi @ strides)[None, :]
    reach = np.abs(phi).max(axis=0)
    if np.all(cells.min(axis=0) >= reach) and np.all(cells.max(axis=0) + reach < np.asarray(shape)):
        # every phi(a) lies inside the grid (the usual case on fine grids): no bounds mask
        return np.asarray(values[flat], dtype=float).sum(axis=1), np.full(len(cells), len(phi))
    ok = np.ones((len(cells), len(phi)), dtype=bool)
    for ax in range(3):  # per axis: (c, m) small ints instead of a (c, m, 3) index array
        v = cells[:, ax, None] + phi[None, :, ax]
        ok &= (v >= 0) & (v < shape[ax])
    return np.where(ok, values[np.where(ok, flat, 0)], 0.0).sum(axis=1), ok.sum(axis=1)


def uncertainty_gain(mu: np.ndarray, grid: Grid, cells: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """I_A of Eq. 26, the sum of mu(b, k-1) over phi(a), divided by the full |phi| (7 for the
    paper's grid) so it ranges 0..1 and, as the plain sum does, values a candidate near a face
    (part of its sonar sphere outside the area) less than an inner one."""
    total, _ = _phi_sum(mu, grid, cells, phi)
    return total / len(phi)


def exploration_gain(
    searched: np.ndarray, grid: Grid, cells: np.ndarray, phi: np.ndarray
) -> np.ndarray:
    """I_B of Eq. 27 (text reading): unsearched fraction of the in-area cells of phi(a) at k-1."""
    done, n = _phi_sum(searched, grid, cells, phi)  # gathered first: no full-grid float copy
    return (n - done) / np.maximum(n, 1)


def steering_cost(moves: np.ndarray, previous_move: np.ndarray | None) -> np.ndarray:
    """I_C: 1 for a move (c, 3) whose direction differs from ``previous_move``, else 0."""
    if previous_move is None:
        return np.zeros(len(moves))
    return np.any(moves != np.asarray(previous_move), axis=1).astype(float)


def attraction_gain(att: np.ndarray, flat: np.ndarray, active: bool) -> np.ndarray:
    """I_D: att(a, k-1) relative to the best candidate; 0 without an active source."""
    if not active:
        return np.zeros(len(flat))
    v = att[flat]
    top = float(v.max(initial=0.0))
    return v / top if top > 0.0 else np.zeros(len(flat))


def revisit_gain(pheromone: np.ndarray, flat: np.ndarray, upper: float) -> np.ndarray:
    """I_E of Eq. 28: v(a, k-1), divided by the pheromone's upper bound B."""
    return pheromone[flat] / upper


# -- the behaviours, by name ------------------------------------------------------------------


@dataclass(frozen=True)
class Situation:
    """What a term may read at one decision: the candidates and the k-1 maps (flat arrays).

    ``cells`` (c, 3) are the candidate cell indices, ``moves`` (c, 3) the moves
    to them, ``flat`` (c,) their flat indices; ``phi`` the sonar-ball offsets of
    Eq. 26-27; ``revisit_b`` the pheromone bound B of Eq. 21.
    """

    grid: Grid
    cells: np.ndarray
    moves: np.ndarray
    flat: np.ndarray
    phi: np.ndarray
    previous_move: np.ndarray | None
    mu: np.ndarray
    searched: np.ndarray
    attraction: np.ndarray
    attraction_active: bool
    pheromone: np.ndarray
    revisit_b: float


@dataclass(frozen=True)
class Term:
    """One behaviour: a pure scoring function of a :class:`Situation`, one value per candidate.

    ``symbol`` is the paper's name (I_A..I_E), ``sign`` how Eq. 25 adds it
    (+1 for a gain, -1 for the steering cost).
    """

    symbol: str
    sign: float
    score: Callable[[Situation], np.ndarray]


#: The registry of behaviours, by name; the arbiter adds them in this order.
TERMS: Mapping[str, Term] = MappingProxyType({
    "uncertainty": Term("I_A", 1.0, lambda s: uncertainty_gain(s.mu, s.grid, s.cells, s.phi)),
    "exploration": Term("I_B", 1.0, lambda s: exploration_gain(s.searched, s.grid, s.cells, s.phi)),
    "steering": Term("I_C", -1.0, lambda s: steering_cost(s.moves, s.previous_move)),
    "attraction": Term("I_D", 1.0, lambda s: attraction_gain(s.attraction, s.flat, s.attraction_active)),
    "revisit": Term("I_E", 1.0, lambda s: revisit_gain(s.pheromone, s.flat, s.revisit_b)),
})

#: The term names of the mission file's weight rows ``early``/``mid``/``late`` = [wA, .., wE]
#: (the column order of Eq. 25); used by :func:`phase_rows` only.
WEIGHT_ORDER = ("uncertainty", "exploration", "steering", "attraction", "revisit")


def phase_rows(params: GainParams) -> tuple[dict[str, float], dict[str, float], dict[str, float]]:
    """The three rows of Eq. 25 as written in the mission file, as term name -> weight.

    The one place the mission file's five-number rows are given names. Weights are
    as printed (positive; the steering cost's minus sign is its term's ``sign``).
    """
    early, mid, late = (
        {name: float(w) for name, w in zip(WEIGHT_ORDER, row, strict=True)}
        for row in (params.early, params.mid, params.late)
    )
    return early, mid, late


def phase_weights(cov: float, params: GainParams) -> tuple[int, dict[str, float]]:
    """Eq. 25: the row (0, 1, 2) selected by coverage ``cov`` and its weights by term name.

    In rows 2 and 3 the attraction weight is multiplied by (1 + cov).
    """
    rows = phase_rows(params)
    if cov < params.phase_mid:
        return 0, rows[0]
    row = 1 if cov < params.phase_late else 2
    w = rows[row]
    w["attraction"] *= 1.0 + cov
    return row, w


# -- decisions --------------------------------------------------------------------------------


@dataclass(frozen=True)
class DecisionRecord:
    """A decision in plain values, for logs and review: the step it was taken at, the
    chosen cell, the phase row of Eq. 25 (0, 1, 2), the chosen candidate's total gain
    and each term's signed, weighted contribution to it (term name -> w * I)."""

    step: int
    cell: tuple[int, int, int]
    phase: int
    gain: float
    contributions: Mapping[str, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "contributions", MappingProxyType(dict(self.contributions)))

    def __reduce__(self) -> tuple:
        """Pickled with a plain dict (a mapping proxy does not pickle; a checkpoint holds these)."""
        return (DecisionRecord, (self.step, self.cell, self.phase, self.gain,
                                 dict(self.contributions)))


@dataclass(frozen=True)
class Decision:
    """One decision: the chosen cell and, per candidate, every term and the total gain.

    ``terms`` has shape (c, n) (the unweighted values of the terms ``names``, in
    that order), ``weights`` the signed weights applied (wC negative), ``gain``
    the total per candidate (0 for blocked ones), ``chosen`` the index into
    ``candidates`` of the pick, ``phase`` the row of Eq. 25.
    """

    candidates: np.ndarray
    moves: np.ndarray
    names: tuple[str, ...]
    terms: np.ndarray
    weights: np.ndarray
    gain: np.ndarray
    blocked: np.ndarray
    chosen: int
    phase: int

    @property
    def cell(self) -> tuple[int, int, int]:
        c = self.candidates[self.chosen]
        return int(c[0]), int(c[1]), int(c[2])

    @property
    def move(self) -> np.ndarray:
        return self.moves[self.chosen]

    def contributions(self) -> dict[str, float]:
        """Signed weighted contribution of each term to the chosen candidate's gain, by name
        (they sum to it, up to rounding, unless the pick is blocked: its gain is 0)."""
        t = self.terms[self.chosen] * self.weights + 0.0  # + 0.0: no -0.0 for an unpaid cost
        return {name: float(v) for name, v in zip(self.names, t, strict=True)}

    def record(self, step: int) -> DecisionRecord:
        """This decision, taken at ``step``, as a :class:`DecisionRecord`."""
        return DecisionRecord(step, self.cell, self.phase, float(self.gain[self.chosen]),
                              self.contributions())


class SearchGain:
    """The arbiter of Eq. 25 over the 26-neighbour moves and the terms of :data:`TERMS`."""

    def __init__(self, params: GainParams, sonar: SonarModel, revisit_b: float):
        self.params = params
        self.grid = sonar.grid
        self.phi = sonar.detection_surface
        self.revisit_b = revisit_b

    def evaluate(
        self,
        *,
        cell: tuple[int, int, int],
        previous_cell: tuple[int, int, int] | None,
        previous_move: np.ndarray | None,
        mu: np.ndarray,
        searched: np.ndarray,
        coverage: float,
        attraction: np.ndarray,
        attraction_active: bool,
        pheromone: np.ndarray,
        blocked: Callable[[np.ndarray], np.ndarray],
    ) -> Decision | None:
        """Score every allowed move from ``cell``; None when no move is allowed at all.

        ``blocked(centres)`` tells, per NED point (c, 3), whether it lies in an
        obstacle's safety sphere. Maps are the k-1 maps (flat arrays).
        """
        here = np.asarray(cell)
        cand = here + NEIGHBOUR_OFFSETS
        keep = self.grid.in_bounds(cand)
        if previous_cell is not None:
            keep &= np.any(cand != np.asarray(previous_cell), axis=1)
        cand, moves = cand[keep], NEIGHBOUR_OFFSETS[keep]
        if len(cand) == 0:
            return None
        situation = Situation(
            grid=self.grid, cells=cand, moves=moves, flat=np.asarray(self.grid.flat(cand)),
            phi=self.phi, previous_move=previous_move, mu=mu, searched=searched,
            attraction=attraction, attraction_active=attraction_active, pheromone=pheromone,
            revisit_b=self.revisit_b,
        )
        names = tuple(TERMS)
        terms = np.stack([TERMS[name].score(situation) for name in names], axis=1)
        phase, w = phase_weights(coverage, self.params)
        signed = np.array([TERMS[name].sign * w[name] for name in names])
        gain = terms @ signed
        is_blocked = np.asarray(blocked(self.grid.centre(cand)), dtype=bool)
        gain = np.where(is_blocked, 0.0, gain)
        order = np.where(is_blocked, -np.inf, gain)
        chosen = int(np.argmax(order))
        return Decision(cand, moves, names, terms, signed, gain, is_blocked, chosen, phase)
