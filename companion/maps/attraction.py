"""Attraction-source map (Li et al. 2021, section 3.3, Eq. 20-21).

Eight candidate sources sit near the corners of the area (Eq. 20) at the
1-indexed cells ``(c, M-c) x (c, N-c) x (c, K-c)``, i.e. 0-indexed ``c-1`` and
``M-c-1``. We keep this literal although it is not symmetric (for M = 8 and
100 m cells the sources are 150 m from the low faces and 250 m from the high
ones). ``c`` is given in metres, so that a change of the cell size keeps the
sources where the paper has them: ``c = floor(corner_offset / cell) + 1``
(:func:`corner_index`; 150 m gives the paper's c = 2 at 100 m cells and
c = 16, centres 155 m from the low faces, at 10 m). Indices are clipped into
the grid and duplicates dropped (tiny grids).

Selection (section 3.3), evaluated at decision time by :meth:`AttractionMap.update`:
a source is activatable when at least ``min_unsearched`` cells whose centres
lie within ``influence`` m of its centre are unsearched. The active source is
kept while it stays activatable; otherwise the activatable source with most
unsearched cells is activated, ties going to the one nearest the vehicle;
with none activatable there is no active source and the map is zero. The
map changes only when the active source changes.

Diffusion (Eq. 21, interpretation; literal weights make it saturate)
--------------------------------------------------------------------
On a new activation the map is reset to 0, the source cell set to
``source_value`` and Eq. 21 (``shunting_step``, attraction constants, source
clamped, no other input) integrated for as many unit steps as the network's
largest dimension in nodes, so that the front reaches every cell. With
A = 0.01 the steady state would be a plateau near ``B - A/mu`` with no
gradient; the transient is what makes the values decrease away from the
source, so that following the larger neighbour leads to it.

The network runs on nodes at most ``COARSE_CELL`` (100 m, the paper's cell
and the scale its constants were tuned for) apart: on a finer grid the nodes
are every ``f = floor(100 m / cell)`` cells along each axis, anchored at the
source cell, and the result is sampled back to every cell by separable
linear interpolation, so the source cell keeps exactly ``source_value`` and
values still decrease away from it. This keeps an activation at 10 m cells
(80^3 = 512,000 cells) to milliseconds instead of seconds.
"""

from __future__ import annotations

import math

import numpy as np

from companion.config import AttractionParams
from companion.geometry import Grid, ball_offsets, finite_ned
from companion.maps.diffusion import shunting_step

__all__ = ["COARSE_CELL", "source_cells", "select_source", "diffuse_source", "AttractionMap"]

#: Largest node spacing (m) of the diffusion network (module doc).
COARSE_CELL = 100.0


def corner_index(corner_offset: float, cell: float) -> int:
    """Eq. 20's 1-indexed ``c`` of a source ``corner_offset`` m in from the low faces."""
    return int(corner_offset // cell) + 1


def source_cells(shape: tuple[int, int, int], corner_index: int) -> np.ndarray:
    """Eq. 20: 0-indexed candidate source cells (n <= 8, 3), clipped, duplicates dropped."""
    if corner_index < 1:
        raise ValueError(f"corner_index must be >= 1, got {corner_index}")
    per_axis = [
        sorted({min(max(v, 0), n - 1) for v in (corner_index - 1, n - corner_index - 1)})
        for n in shape
    ]
    return np.array([(a, b, c) for a in per_axis[0] for b in per_axis[1] for c in per_axis[2]],
                    dtype=np.int64)


def select_source(
    unsearched: np.ndarray, distance: np.ndarray, active: int | None, min_unsearched: int
) -> int | None:
    """Section 3.3 selection rule; returns the index into the candidate list, or None.

    ``unsearched[i]`` counts unsearched cells around candidate i and
    ``distance[i]`` is its distance (m) from the vehicle.
    """
    ok = unsearched >= min_unsearched
    if active is not None and ok[active]:
        return active
    if not ok.any():
        return None
    cand = np.flatnonzero(ok)
    # most unsearched cells first, then nearest to the vehicle
    order = np.lexsort((distance[cand], -unsearched[cand]))
    return int(cand[order[0]])


def _resample(u: np.ndarray, axis: int, t: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``u`` along ``axis`` at fractional node coordinates ``t``."""
    lo = np.floor(t).astype(np.int64)
    hi = np.minimum(lo + 1, u.shape[axis] - 1)
    shape = [1, 1, 1]
    shape[axis] = t.size
    w = (t - lo).reshape(shape)
    return np.take(u, lo, axis=axis) * (1.0 - w) + np.take(u, hi, axis=axis) * w


def diffuse_source(
    shape: tuple[int, int, int], source: np.ndarray, params: AttractionParams, factor: int
) -> np.ndarray:
    """Eq. 21 transient from one clamped source on nodes ``factor`` cells apart (module doc).

    Returns the 3-D attraction array of ``shape``; the source cell holds
    ``params.source_value`` and values decrease away from it.
    """
    if factor < 1:
        raise ValueError(f"factor must be >= 1, got {factor}")
    below = [math.ceil(s / factor) for s in source]
    above = [math.ceil((n - 1 - s) / factor) for n, s in zip(shape, source, strict=True)]
    nodes = tuple(b + a + 1 for b, a in zip(below, above, strict=True))
    u = np.zeros(nodes)
    clamp = np.zeros(nodes, dtype=bool)
    clamp[tuple(below)] = True
    u[clamp] = params.source_value
    for _ in range(max(nodes)):
        # Eq. 21, attraction constants, source clamped, no other input
        u = shunting_step(u, 0.0, params.A, params.B, params.mu, 1.0, clamp, params.source_value)
    for axis, (n, s, b) in enumerate(zip(shape, source, below, strict=True)):
        u = _resample(u, axis, b + (np.arange(n) - s) / factor)
    return u


class AttractionMap:
    """The attraction-source map of section 3.3.

    Attributes (read-only for callers):

    * ``sources`` — (n_src, 3) 0-indexed candidate cells (Eq. 20).
    * ``values`` — (n_cells,) attraction element per cell, flat C order.
    * ``active`` — flat index of the active source cell, or None.
    * ``unsearched`` — (n_src,) unsearched cells around each candidate at the
      last update.
    """

    def __init__(self, grid: Grid, params: AttractionParams) -> None:
        self.grid = grid
        self.params = params
        self.sources = source_cells(grid.shape, corner_index(params.corner_offset, grid.cell))
        self.factor = max(1, math.floor(COARSE_CELL / grid.cell + 1e-9))
        ball = ball_offsets(params.influence / grid.cell)
        self._members = []
        for s in self.sources:
            around = s + ball
            self._members.append(grid.flat(around[grid.in_bounds(around)]))
        self._centres = grid.centre(self.sources)
        self.values = np.zeros(grid.n_cells)
        self.unsearched = np.zeros(len(self.sources), dtype=np.int64)
        self._active: int | None = None

    @property
    def active(self) -> int | None:
        """Flat index of the active source cell, or None."""
        return None if self._active is None else int(self.grid.flat(self.sources[self._active]))

    def update(self, searched: np.ndarray, vehicle_pos: np.ndarray) -> bool:
        """Re-evaluate the sources at decision time; True when the map changed.

        ``searched`` is the (n_cells,) S_a mask of the status map, ``vehicle_pos``
        the NED position (m). Raises ValueError, with no state change, on bad input.
        """
        mask = np.asarray(searched)
        pos = finite_ned(vehicle_pos, "vehicle position")
        if mask.shape != (self.grid.n_cells,) or mask.dtype != bool:
            raise ValueError(f"searched must be a ({self.grid.n_cells},) boolean array")
        if not self.params.enabled:
            return False
        self.unsearched = np.array([int((~mask[m]).sum()) for m in self._members])
        distance = np.linalg.norm(self._centres - pos, axis=1)
        chosen = select_source(self.unsearched, distance, self._active, self.params.min_unsearched)
        if np.count_nonzero(mask) / mask.size < self.params.min_coverage:
            # section 3.3: sources attract "in the middle and late stages" of the search only
            chosen = None
        if chosen == self._active:
            return False
        self._active = chosen
        if chosen is None:
            self.values[:] = 0.0
        else:
            field = diffuse_source(self.grid.shape, self.sources[chosen], self.params, self.factor)
            self.values = field.reshape(-1)
        return True
