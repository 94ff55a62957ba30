"""Search-status map (Li et al. 2021, section 3.5, Eq. 23-24) and coverage cov(k).

The paper marks a cell searched (``S_a = 1``, Eq. 24) once it is "within the
detection range" of the sonar. With cells as large as the sonar range that
over-claims coverage (a cell is mostly seen only in part), so we count the cell's
sample points of :class:`companion.geometry.SampleLattice` that were ever in
view and call the cell searched once that fraction reaches
``StatusParams.searched_fraction``. With one point per cell (``sample_spacing
>= cell``) this is the paper's literal reading: searched once the centre was
in range. Coverage ``cov(k)`` (section 4.1) is the fraction of searched cells.
"""

from __future__ import annotations

import numpy as np

from companion import kernels
from companion.config import StatusParams
from companion.geometry import SampleLattice, View

__all__ = ["StatusMap"]

_OUTSIDE = "view index outside the grid or the cell's sample lattice"


class StatusMap:
    """Which sample points and cells have been seen (Eq. 23-24).

    Attributes (read-only for callers, updated in place):

    * ``seen`` — (n_cells, per_cell) bool, sample point ever in view.
    * ``counts`` — (n_cells,) int, number of seen points per cell.
    * ``searched`` — (n_cells,) bool, ``S_a`` of Eq. 24.
    * ``n_searched`` — number of searched cells, kept incrementally.
    """

    def __init__(self, lattice: SampleLattice, status: StatusParams) -> None:
        if not 0.0 < status.searched_fraction <= 1.0:
            raise ValueError("searched_fraction must be in (0, 1]")
        n = lattice.grid.n_cells
        self.per_cell = lattice.per_cell
        self.fraction = status.searched_fraction
        self.seen = np.zeros((n, self.per_cell), dtype=bool)
        self.counts = np.zeros(n, dtype=np.int64)
        self.searched = np.zeros(n, dtype=bool)
        self.n_searched = 0

    @property
    def seen_fraction(self) -> np.ndarray:
        """(n_cells,) fraction of each cell's sample points ever in view."""
        return self.counts / self.per_cell

    @property
    def coverage(self) -> float:
        """cov(k): fraction of cells with ``S_a = 1``."""
        return self.n_searched / self.searched.size

    def update(self, view: View) -> np.ndarray:
        """Mark the points of ``view`` seen; return the sorted cells that gained points.

        Cost follows the view. Raises ValueError, with no state change, on
        indices outside the grid.
        """
        cells = np.asarray(view.cells, dtype=np.int64)
        samples = np.asarray(view.samples, dtype=np.int64)
        n, per = self.seen.shape
        if cells.shape != samples.shape or cells.ndim != 1:
            raise ValueError("view cells and samples must be 1-D arrays of equal length")
        kern = kernels.compiled()
        if kern is not None:
            code, gained, d_searched = kern.status_update(self.seen, self.counts, self.searched,
                                                          cells, samples, self.fraction)
            if code != kern.OK:
                raise ValueError(_OUTSIDE)
            self.n_searched += int(d_searched)
            return gained  # type: ignore[no-any-return]
        if cells.size and (cells.min() < 0 or cells.max() >= n
                           or samples.min() < 0 or samples.max() >= per):
            raise ValueError(_OUTSIDE)
        new = ~self.seen[cells, samples]
        cells, samples = cells[new], samples[new]
        self.seen[cells, samples] = True
        gained, added = np.unique(cells, return_counts=True)
        self.counts[gained] += added
        was = self.searched[gained]
        # Eq. 24 with the sample-fraction reading of "within detection range"
        now = self.counts[gained] / self.per_cell >= self.fraction
        self.searched[gained] = now
        self.n_searched += int(now.sum() - was.sum())
        return gained
