"""Target-existence probability map in log-odds form (Li et al. 2021, section 3.1-3.2).

Every cell ``a`` of the grid carries ``p_a``, the probability that a target is
in it (Eq. 6), its log-odds ``Q_a = ln(1/p_a - 1)`` (Eq. 15) and its
uncertainty ``mu_a = exp(-k |Q_a|)`` (Eq. 18). The paper updates ``Q`` by a
constant per scan: ``+ ln(pf/pd)`` on a detection (Eq. 16), ``+ ln((1-pf)/(1-pd))``
on a miss (Eq. 17), both being Eq. 11/12 in log-odds form.

Sub-cell model (our reading for cells the sonar sees only in part)
-----------------------------------------------------------------
With 100 m cells and a 100 m sonar most cells in view are only partly inside
the sonar sphere, and a target in the unseen part can never be detected from
there. Applying Eq. 17 to the whole cell would make the map "confidently
empty" about volume the sonar never saw. So each cell carries the
``per_cell`` sample points of :class:`companion.geometry.SampleLattice`, and the
hypothesis "the cell holds a target" is split into "the target is at sample
point j" (uniform over the cell's points, total prior ``p0``):

* ``L[a, j]`` is the log-likelihood ratio of all scans so far for "target at
  point j of cell a" against "no target in cell a"; initially 0.
* In one scan, every in-view point j of a cell with a TARGET contact gets
  ``L += ln(pd/pf)`` (Eq. 16 with the sign of Eq. 15 reversed), every in-view
  point of a cell without one gets ``L += ln((1-pd)/(1-pf))`` (Eq. 17). A point
  out of view gets nothing: a target there behaves, for this scan, like an
  empty cell (it can only cause a false contact), so the scan carries no
  information about it.
* ``L[a, j]`` is clipped above at ``logit(p_max) - logit(p0)``: Eq. 14 applied
  per point (before confirmation no hypothesis exceeds ``p_max``). The cell
  value is a mean of the points, so the cell never exceeds ``p_max`` either.
* The cell's log-odds is the mixture ``lambda_a = logit(p0) + ln(mean_j exp(L[a, j]))``
  (a stable log-sum-exp) and ``Q_a = -lambda_a`` (Eq. 15 convention).

With one point per cell (``sample_spacing >= cell``) this is exactly the
paper's Eq. 16/17 with the Eq. 14 bound. With many points, a cell seen to a
fraction ``f`` only ever converges to ``p = p0 (1-f) / (1 - p0 f)``: its
uncertainty stays high (``mu = 1 - f`` for ``p0 = 0.5``), so the uncertainty and
revisit maps keep drawing the vehicle back to the part it has not seen.

Attribution of contacts (interpretation)
----------------------------------------
A TARGET contact counts for the cell ``grid.ned_to_flat(contact.position)``. A
contact outside the area (``grid.inside``), or in a cell none of whose sample points is in view
of this scan, is attributed to nothing (the observation model of Eq. 7-8 only
speaks of cells in view). Several contacts in one cell count once (Eq. 11 is
per cell and scan).

Confirmation and rejection (section 3.1)
----------------------------------------
``confirm(a)`` sets ``p = 1``, ``Q = -inf``, ``mu = 0`` for ever. ``reject(a)``
is Eq. 13: we read it as ONE MORE no-detection (Eq. 12/17) applied to every
sample point of the cell that was ever in view, in addition to the history.
(Eq. 13 could also be read as replacing the update of the last scan; we chose
"adds one more" because the camera's "nothing there" is new evidence.)
"""

from __future__ import annotations

import math

import numpy as np

from companion import kernels
from companion.config import ProbabilityParams
from companion.geometry import Grid, SampleLattice, View, finite_ned
from companion.maps.cells import check_cell
from companion.observations import Scan
from companion.sonar_model import SonarModel

__all__ = [
    "q_of_p",
    "p_of_q",
    "update_detect",
    "update_miss",
    "bayes_detect",
    "bayes_miss",
    "p_max",
    "uncertainty",
    "revisit_lower_bound",
    "cell_q",
    "scan_view",
    "target_cells",
    "ProbabilityMap",
]


_VIEW_SHAPE = "view cells and samples must be 1-D arrays of equal length"


def _index_error(what: str, hi: int) -> ValueError:
    return ValueError(f"{what} index outside [0, {hi})")


def _check_sensor(pd: float, pf: float) -> None:
    if not 0.0 < pf < 0.5 < pd < 1.0:
        raise ValueError(f"need 0 < pf < 0.5 < pd < 1 (section 3.1), got pd={pd}, pf={pf}")


def _check_p(p: float | np.ndarray) -> np.ndarray:
    a = np.asarray(p, dtype=float)
    if not np.all((a >= 0.0) & (a <= 1.0)):
        raise ValueError(f"probabilities must lie in [0, 1], got {p!r}")
    return a


def q_of_p(p: float | np.ndarray) -> float | np.ndarray:
    """Eq. 15: ``Q = ln(1/p - 1)``; p = 0 gives +inf, p = 1 gives -inf."""
    a = _check_p(p)
    with np.errstate(divide="ignore"):
        # Eq. 15, written ln(1-p) - ln(p) to stay exact near 0 and 1
        q = np.log1p(-a) - np.log(a)
    return float(q) if q.ndim == 0 else q


def p_of_q(q: float | np.ndarray) -> float | np.ndarray:
    """Inverse of Eq. 15: ``p = 1 / (1 + e^Q)`` (Q = -inf gives 1, +inf gives 0)."""
    a = np.asarray(q, dtype=float)
    if np.any(np.isnan(a)):
        raise ValueError("Q must not be NaN")
    with np.errstate(over="ignore"):
        # Eq. 15 solved for p; exp overflow to inf gives the correct limit p = 0
        p = 1.0 / (1.0 + np.exp(a))
    return float(p) if p.ndim == 0 else p


def update_detect(q: float | np.ndarray, pd: float, pf: float) -> float | np.ndarray:
    """Eq. 16: ``Q(k+1) = Q(k) + ln(pf/pd)`` after a detection in the cell."""
    _check_sensor(pd, pf)
    # Eq. 16, written - ln(pd/pf) so that -update_detect(0) is exactly ln(pd/pf)
    return q - math.log(pd / pf)


def update_miss(q: float | np.ndarray, pd: float, pf: float) -> float | np.ndarray:
    """Eq. 17: ``Q(k+1) = Q(k) + ln((1-pf)/(1-pd))`` after no detection in the cell."""
    _check_sensor(pd, pf)
    # Eq. 17, written - ln((1-pd)/(1-pf)) so that -update_miss(0) is exactly ln((1-pd)/(1-pf))
    return q - math.log((1.0 - pd) / (1.0 - pf))


def bayes_detect(p: float | np.ndarray, pd: float, pf: float) -> float | np.ndarray:
    """Eq. 11: posterior ``pd p / (pd p + pf (1-p))`` after a detection."""
    _check_sensor(pd, pf)
    a = _check_p(p)
    # Eq. 11
    out = pd * a / (pd * a + pf * (1.0 - a))
    return float(out) if out.ndim == 0 else out


def bayes_miss(p: float | np.ndarray, pd: float, pf: float) -> float | np.ndarray:
    """Eq. 12: posterior ``(1-pd) p / ((1-pd) p + (1-pf)(1-p))`` after no detection."""
    _check_sensor(pd, pf)
    a = _check_p(p)
    # Eq. 12
    out = (1.0 - pd) * a / ((1.0 - pd) * a + (1.0 - pf) * (1.0 - a))
    return float(out) if out.ndim == 0 else out


def p_max(pd: float, pf: float) -> float:
    """Eq. 14: ``0.5 pd / (0.5 pd + 0.5 pf)``, one detection from p = 0.5 (0.9 for 0.9/0.1)."""
    _check_sensor(pd, pf)
    # Eq. 14
    return 0.5 * pd / (0.5 * pd + 0.5 * pf)


def uncertainty(q: float | np.ndarray, k: float) -> float | np.ndarray:
    """Eq. 18: ``mu = exp(-k |Q|)``; 1 at p = 0.5, 0 at p = 0 or 1."""
    if not k > 0:
        raise ValueError(f"uncertainty constant k must be > 0, got {k}")
    # Eq. 18
    out = np.exp(-k * np.abs(np.asarray(q, dtype=float)))
    return float(out) if out.ndim == 0 else out


def revisit_lower_bound(pd: float, pf: float) -> float:
    """Left side of Eq. 22: p after two misses from p = 0.5 (1/82 for pd=0.9, pf=0.1).

    The inner fraction ``(1-pd)/((1-pd)+(1-pf))`` is Eq. 12 applied once to
    0.5; the outer one applies Eq. 12 again.
    """
    # Eq. 22, inner term: one miss from p = 0.5
    p1 = bayes_miss(0.5, pd, pf)
    # Eq. 22, outer term: a second miss
    return float(bayes_miss(p1, pd, pf))


def cell_q(L: np.ndarray, q0: float) -> np.ndarray:
    """Cell log-odds (Eq. 15 convention) of the sub-cell mixture, rows of ``L`` per cell.

    ``Q = q0 - ln(mean_j exp(L_j))``, computed as a log-sum-exp shifted by the
    row maximum so that very negative ``L`` (thousands of misses) cannot
    underflow to ``ln 0``.
    """
    top = L.max(axis=1)
    # lambda - logit(p0) = max_j L_j + ln(mean_j exp(L_j - max_j L_j))
    mix = top + np.log(np.mean(np.exp(L - top[:, None]), axis=1))
    # Eq. 15: Q = -lambda, lambda = logit(p0) + mix, logit(p0) = -q0
    return q0 - mix


def scan_view(lattice: SampleLattice, scan: Scan) -> View:
    """The lattice points a scan looked at (Eq. 3 per point).

    The scan's reported ``range`` can only shrink the configured sonar range
    (a sensor reporting a shorter range looked at less); a longer one is
    capped at the configured range, which is the map's observation model.
    Raises ValueError on a non-finite position or a range that is not > 0,
    before anything is computed.
    """
    pos = finite_ned(scan.position, "scan position")
    if not (math.isfinite(scan.range) and scan.range > 0):
        raise ValueError(f"scan range must be a finite number > 0 m, got {scan.range!r}")
    view = lattice.in_view(pos)
    if scan.range >= lattice.range:
        return view
    keep = ((view.points - pos) ** 2).sum(axis=1) <= scan.range**2
    return View(cells=view.cells[keep], samples=view.samples[keep], points=view.points[keep])


def target_cells(grid: Grid, view: View, scan: Scan) -> np.ndarray:
    """Sorted flat cells holding a TARGET contact of ``scan`` and in ``view`` (see module doc).

    OBSTACLE contacts are ignored; a contact outside the area or in a cell not
    in view is attributed to nothing. Raises ValueError on a non-finite
    contact position.
    """
    P = scan.targets
    if not len(P):
        return np.empty(0, dtype=np.int64)
    kern = kernels.compiled()
    if kern is not None:
        return kern.target_cells(P, grid.lo, grid.hi, float(grid.cell),  # type: ignore[no-any-return]
                                 np.asarray(grid.shape, dtype=np.int64),
                                 np.asarray(view.cells, dtype=np.int64))
    # faces belong to the inner cell (Grid.ned_to_index); outside the area: no cell
    inside = grid.inside(P)
    cells = np.unique(grid.ned_to_flat(P[inside])) if inside.any() else np.empty(0, dtype=np.int64)
    return cells[view.seen_count(cells) > 0]


class ProbabilityMap:
    """Per-cell target-existence probability, log-odds and uncertainty (Eq. 11-19).

    Attributes (read-only for callers; arrays are updated in place):

    * ``sonar`` — the :class:`~companion.sonar_model.SonarModel` (grid, lattice, pd, pf);
      ``grid`` and ``lattice`` are its.
    * ``L`` — (n_cells, per_cell) per-sample log-likelihood ratios (module doc).
    * ``p`` — (n_cells,) probability ``p_a`` (Eq. 6), 1 for confirmed cells.
    * ``q`` — (n_cells,) log-odds ``Q_a`` (Eq. 15), -inf for confirmed cells.
    * ``mu`` — (n_cells,) uncertainty (Eq. 18), 0 for confirmed cells.
    * ``confirmed`` — (n_cells,) bool, cells confirmed by the camera.
    * ``total_uncertainty`` — sum of ``mu`` (Table 6), kept incrementally.
    * ``p_max`` — Eq. 14 bound; ``l_max`` the per-point clip of ``L``.
    * ``l_hit``, ``l_miss`` — the per-scan steps of ``L`` at an in-view point of a cell
      with / without a TARGET contact: :func:`update_detect` / :func:`update_miss`
      (Eq. 16/17) from Q = 0, sign reversed.
    """

    def __init__(self, sonar: SonarModel, prob: ProbabilityParams) -> None:
        _check_sensor(sonar.pd, sonar.pf)
        self.sonar = sonar
        self.grid = sonar.grid
        self.lattice = sonar.lattice
        self.k = prob.k
        self.p_min = prob.p_min
        self.p_max = p_max(sonar.pd, sonar.pf)
        if not prob.p_min < prob.p0 < self.p_max:
            raise ValueError(f"need p_min < p0 < p_max = {self.p_max}, got p0 = {prob.p0}")
        self.q0 = float(q_of_p(prob.p0))
        # Eq. 14 per point: logit(p_max) - logit(p0), with logit = -Q
        self.l_max = self.q0 - float(q_of_p(self.p_max))
        # Eq. 16/17 as per-scan steps of L, the log-likelihood ratio of "target at point" vs
        # "no target": one scan's change of Q from 0, with the sign of Eq. 15 reversed
        self.l_hit = -update_detect(0.0, sonar.pd, sonar.pf)
        self.l_miss = -update_miss(0.0, sonar.pd, sonar.pf)
        n = self.grid.n_cells
        self.L = np.zeros((n, self.lattice.per_cell))
        self.q = np.full(n, self.q0)
        self.p = np.full(n, float(p_of_q(self.q0)))
        self.mu = np.full(n, float(uncertainty(self.q0, self.k)))
        self.confirmed = np.zeros(n, dtype=bool)
        self.total_uncertainty = float(self.mu.sum())

    def _refresh(self, cells: np.ndarray) -> None:
        """Recompute Q, p, mu of ``cells`` (unique, unconfirmed) from ``L``."""
        old = self.mu[cells].sum()
        self.q[cells] = cell_q(self.L[cells], self.q0)
        self.p[cells] = p_of_q(self.q[cells])
        self.mu[cells] = uncertainty(self.q[cells], self.k)
        self.total_uncertainty += float(self.mu[cells].sum() - old)

    def update(self, view: View, detected: np.ndarray) -> np.ndarray:
        """Apply one scan: ``view`` looked at, TARGET contacts in the flat cells ``detected``.

        Returns the sorted flat cells whose probability was recomputed (the
        unconfirmed cells in view). Cost follows the view, not the grid.
        Raises ValueError, with no state change, on indices outside the grid.
        """
        cells = np.asarray(view.cells, dtype=np.int64)
        samples = np.asarray(view.samples, dtype=np.int64)
        det = np.asarray(detected, dtype=np.int64).reshape(-1)
        n, per = self.L.shape
        if cells.shape != samples.shape or cells.ndim != 1:
            raise ValueError(_VIEW_SHAPE)
        kern = kernels.compiled()
        if kern is not None:
            code, touched, d_mu = kern.probability_update(
                self.L, self.q, self.p, self.mu, self.confirmed, cells, samples, det,
                self.l_hit, self.l_miss, self.l_max, self.q0, self.k)
            if code != kern.OK:
                raise _index_error("sample" if code == kern.BAD_SAMPLE else "cell",
                                   per if code == kern.BAD_SAMPLE else n)
            self.total_uncertainty += float(d_mu)
            return touched  # type: ignore[no-any-return]
        for arr, hi, what in ((cells, n, "cell"), (samples, per, "sample"), (det, n, "cell")):
            if arr.size and (arr.min() < 0 or arr.max() >= hi):
                raise _index_error(what, hi)
        groups, start, count = view.groups
        live = ~self.confirmed[groups]
        # Eq. 16 at in-view points of cells with a contact, Eq. 17 at the others
        per_cell = np.where(np.isin(groups, det), self.l_hit, self.l_miss) if len(det) \
            else np.full(len(groups), self.l_miss)
        step = np.repeat(np.where(live, per_cell, 0.0), count)
        # Eq. 14 per point: no hypothesis above p_max before confirmation
        self.L[cells, samples] = np.minimum(self.L[cells, samples] + step, self.l_max)
        touched = groups[live]
        self._refresh(touched)
        return touched

    def observe(self, scan: Scan) -> np.ndarray:
        """Update from one scan (view and contact attribution of the module doc)."""
        view = scan_view(self.lattice, scan)
        return self.update(view, target_cells(self.grid, view, scan))

    def confirm(self, cell: int) -> None:
        """Camera confirmed a target in ``cell``: p = 1, Q = -inf, mu = 0 for ever (3.1)."""
        c = check_cell(self.grid, cell)
        self.total_uncertainty -= float(self.mu[c])
        self.confirmed[c] = True
        self.p[c], self.q[c], self.mu[c] = 1.0, -math.inf, 0.0

    def reject(self, cell: int, seen: np.ndarray) -> None:
        """Eq. 13: the suspect in ``cell`` was nothing; one more miss where ``seen``.

        ``seen`` is the cell's (per_cell,) boolean mask of sample points ever in
        view (from the status map). Raises ValueError for a confirmed cell.
        """
        c = check_cell(self.grid, cell)
        mask = np.asarray(seen, dtype=bool)
        if mask.shape != (self.L.shape[1],):
            raise ValueError(f"seen must be a ({self.L.shape[1]},) boolean mask")
        if self.confirmed[c]:
            raise ValueError(f"cell {c} is confirmed; it cannot be rejected")
        # Eq. 13 = Eq. 12/17 once more on every point ever in view
        self.L[c, mask] += self.l_miss
        self._refresh(np.array([c]))

    def is_empty(self, cell: int) -> bool:
        """True when ``p_a < p_min``: the cell is taken to hold no target (section 3.1)."""
        return bool(self.p[check_cell(self.grid, cell)] < self.p_min)
