"""Grid geometry in local NED metres: the paper's rasterised search area (section 2.3).

Frames and units
----------------
Positions are ``(north, east, down)`` in metres in the autopilot's
``MAV_FRAME_LOCAL_NED``; down is positive downwards. The paper's ``(x, y, z)``
maps to ``(north, east, down)`` one to one, so the paper's start (0, 0, 0) is
the area's low corner and its z is a depth below the area's top face.

The area is the box ``[origin, origin + size]``. It is divided into cubic
cells of side ``cell`` metres, ``shape = size / cell`` (M, N, K). A cell is
addressed by its integer index ``(m, n, k)`` (0-based) or by a flat index
``numpy.ravel_multi_index((m, n, k), shape)`` (C order). The paper's Eq. 4
index formula is wrong (erratum) and is not used.

Sub-cell sample lattice (interpretation: cells the sonar sees only in part)
--------------------------------------------------------------------------
With 100 m cells and a 100 m sonar, most cells in view are only partly inside
the sonar sphere. Each cell therefore carries ``s**3`` sample points on a
regular lattice (``s`` per axis, at the centres of its ``s**3`` sub-cubes).
A sample point is *in view* of a scan when it lies within the sonar range
(Eq. 3 applied to the point); a cell is in view when at least one of its
sample points is. ``s = 1`` is the paper's literal reading (a cell is seen when
its centre is within range). The simulator's sonar and the map's observation
model both use :meth:`SampleLattice.in_view`, so they agree by construction.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import TypeAlias

import numpy as np

from companion import kernels

__all__ = [
    "VectorLike",
    "finite_ned",
    "Grid",
    "SampleLattice",
    "View",
    "NEIGHBOUR_OFFSETS",
    "ball_offsets",
]

#: A NED 3-vector (m, or a direction) as functions accept one: a numpy array (3,) or a
#: sequence of 3 floats; :func:`finite_ned` checks and converts it.
VectorLike: TypeAlias = np.ndarray | Sequence[float]

#: The 26 moves of Fig. 4: every (dm, dn, dk) in {-1, 0, 1}^3 except (0, 0, 0).
NEIGHBOUR_OFFSETS: np.ndarray = np.array(
    [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1) if (a, b, c) != (0, 0, 0)],
    dtype=np.int64,
)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def finite_ned(v: object, what: str, many: bool = False) -> np.ndarray:
    """``v`` as a float array (3,) if it is a finite NED 3-vector (m) or, with ``many``, a
    float array (n, 3) if it is a stack of them; otherwise ValueError naming ``what``.

    The one input check of NED positions and directions in the search core. A float
    array is returned as is, not copied.
    """
    if not many and type(v) is np.ndarray and v.dtype == np.float64 and v.shape == (3,):
        x, y, z = v.tolist()  # one float vector (most calls): checked on plain floats
        if math.isfinite(x) and math.isfinite(y) and math.isfinite(z):
            return v
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape[-1:] != (3,) or a.ndim != (2 if many else 1) or not np.isfinite(a).all():
        shape = "(n, 3) stack of finite NED 3-vectors" if many else "finite NED 3-vector"
        raise ValueError(f"{what} must be a {shape} (m), got {v!r}")
    return a


def ball_offsets(radius_cells: float) -> np.ndarray:
    """Integer offsets ``(dm, dn, dk)`` whose length is at most ``radius_cells``.

    Used for the paper's detection surface phi(a) of Eq. 26-27: the cells whose
    centres lie within the sonar range of cell a's centre (7 cells for 100 m
    cells and R = 100 m).
    """
    r = int(np.floor(radius_cells + 1e-9))
    ax = np.arange(-r, r + 1)
    off = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3)
    keep = (off**2).sum(axis=1) <= radius_cells**2 + 1e-9
    return off[keep]


@dataclass(frozen=True)
class Grid:
    """Cubic cells of side ``cell`` m over the box ``[origin, origin + size]`` (NED m)."""

    origin: tuple[float, float, float]
    size: tuple[float, float, float]
    cell: float

    def __post_init__(self) -> None:
        if not self.cell > 0:
            raise ValueError(f"cell size must be > 0 m, got {self.cell}")
        for s in self.size:
            n = s / self.cell
            if not s > 0 or abs(n - round(n)) > 1e-6:
                raise ValueError(
                    f"area size {self.size} m must be a positive multiple of the cell size "
                    f"{self.cell} m"
                )

    @cached_property
    def shape(self) -> tuple[int, int, int]:
        """(M, N, K): cells along north, east, down."""
        return tuple(int(round(s / self.cell)) for s in self.size)  # type: ignore[return-value]

    @property
    def n_cells(self) -> int:
        m, n, k = self.shape
        return m * n * k

    @cached_property
    def lo(self) -> np.ndarray:
        """The area's low corner (NED m), read-only."""
        return _frozen(np.asarray(self.origin, dtype=float))

    @cached_property
    def hi(self) -> np.ndarray:
        """The area's high corner (NED m), read-only."""
        return _frozen(self.lo + np.asarray(self.size, dtype=float))

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Boolean mask (...,): which NED points (..., 3) (m) lie inside the area, faces included
        (1e-9 m of round-off allowed)."""
        a = np.asarray(points, dtype=float)
        eps = 1e-9
        return np.all((a >= self.lo - eps) & (a <= self.hi + eps), axis=-1)

    def contains(self, pos: np.ndarray) -> bool:
        """True when the NED point ``pos`` (m) lies inside the area (faces included)."""
        a = np.asarray(pos, dtype=float)
        if a.shape != (3,):
            return bool(self.inside(a))
        eps = 1e-9  # one point: the comparisons of inside() on plain floats
        return all(lo - eps <= x <= hi + eps
                   for x, lo, hi in zip(a.tolist(), self.lo.tolist(), self.hi.tolist(), strict=True))

    def ned_to_index(self, points: np.ndarray) -> np.ndarray:
        """Cell indices (n, 3) (int64) of NED points (n, 3) (m), or (3,) of one point (3,).

        ``floor((p - origin) / cell)`` per axis, clipped into the grid, so the area's faces
        belong to the inner cell (and a point outside the area to the nearest cell). The
        inverse, up to the point's offset in its cell, is :meth:`centre`. ValueError on
        points that are not finite NED 3-vectors.
        """
        a = np.asarray(points, dtype=float)
        a = finite_ned(a, "points", many=a.ndim != 1)
        if a.ndim == 1:  # one point: the same arithmetic on plain floats
            return np.array([min(max(math.floor((x - lo) / self.cell), 0), m - 1)
                             for x, lo, m in zip(a.tolist(), self.lo.tolist(), self.shape, strict=True)],
                            dtype=np.int64)
        i = np.floor((a - self.lo) / self.cell)
        return np.clip(i, 0, np.asarray(self.shape) - 1).astype(np.int64)

    def ned_to_flat(self, points: np.ndarray) -> np.ndarray | int:
        """Flat cell indices (n,) of NED points (n, 3) (an int for one point (3,)); see
        :meth:`ned_to_index`."""
        return self.flat(self.ned_to_index(points))

    def flat_of(self, pos: np.ndarray) -> int:
        """Flat index of the cell holding NED point ``pos`` (one point (3,); :meth:`ned_to_flat`)."""
        flat = self.ned_to_flat(pos)
        if not isinstance(flat, int):
            raise ValueError(f"pos must be one NED point (3,), got {pos!r}")
        return flat

    def index_of(self, pos: np.ndarray) -> tuple[int, int, int]:
        """Cell index ``(m, n, k)`` holding NED point ``pos`` (one point; :meth:`ned_to_index`)."""
        m, n, k = self.ned_to_index(pos).tolist()
        return m, n, k

    def flat(self, idx: np.ndarray | tuple[int, int, int]) -> np.ndarray | int:
        """Flat index of cell index ``idx`` (shape (..., 3) or a triple)."""
        _, n, k = self.shape
        if isinstance(idx, tuple):
            return (int(idx[0]) * n + int(idx[1])) * k + int(idx[2])
        a = np.asarray(idx)
        out = (a[..., 0] * n + a[..., 1]) * k + a[..., 2]
        return int(out) if a.ndim == 1 else out

    def unflat(self, flat: np.ndarray | int) -> np.ndarray:
        """Cell index ``(..., 3)`` of flat index ``flat``."""
        return np.stack(np.unravel_index(flat, self.shape), axis=-1)

    def centre(self, idx: np.ndarray | tuple[int, int, int]) -> np.ndarray:
        """NED centre (m) of cell index ``idx`` (shape (..., 3))."""
        return self.lo + (np.asarray(idx, dtype=float) + 0.5) * self.cell

    def in_bounds(self, idx: np.ndarray) -> np.ndarray:
        """Boolean mask over ``idx`` (..., 3): which indices are inside the grid."""
        a = np.asarray(idx)
        return np.all((a >= 0) & (a < np.asarray(self.shape)), axis=-1)

    def clamp(self, pos: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """``pos`` moved to the nearest point at least ``margin`` m inside the area."""
        return np.clip(np.asarray(pos, dtype=float), self.lo + margin, self.hi - margin)


@dataclass(frozen=True)
class View:
    """The lattice sample points within sonar range of one scan position.

    ``cells[i]`` is the flat cell index and ``samples[i]`` the sample index
    (0 .. s**3-1) inside that cell of in-view point i; ``points[i]`` is its NED
    position (m). Every (cell, sample) pair appears at most once and ``cells``
    is sorted (points are grouped by cell).
    """

    cells: np.ndarray
    samples: np.ndarray
    points: np.ndarray

    @cached_property
    def groups(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(cells, start, count)``: each in-view cell once (sorted), where its points
        start in the arrays and how many there are."""
        c = self.cells
        if len(c) == 0:
            e = np.zeros(0, dtype=np.int64)
            return e, e, e
        kern = kernels.compiled()
        if kern is not None:
            return kern.groups(c)  # type: ignore[no-any-return]
        start = np.concatenate(([0], np.flatnonzero(c[1:] != c[:-1]) + 1))
        count = np.diff(np.concatenate((start, [len(c)])))
        return c[start], start, count

    def cells_in_view(self) -> np.ndarray:
        """Sorted flat indices of the cells with at least one sample point in view."""
        return self.groups[0]

    def seen_count(self, flat_cells: np.ndarray) -> np.ndarray:
        """How many in-view points each of ``flat_cells`` has in this view (0 if none)."""
        cells, _, count = self.groups
        flat_cells = np.asarray(flat_cells, dtype=np.int64)
        if len(cells) == 0:
            return np.zeros(len(flat_cells), dtype=np.int64)
        at = np.minimum(np.searchsorted(cells, flat_cells), len(cells) - 1)
        return np.where(cells[at] == flat_cells, count[at], 0)


@dataclass(frozen=True)
class _Table:
    """Candidate lattice offsets for one residue of the base point within its cell."""

    off: np.ndarray  # (n, 3) lattice offsets from the base point
    oh: np.ndarray  # (n, 3) the same in metres
    oo: np.ndarray  # (n,) squared length of oh
    dflat: np.ndarray  # (n,) flat cell offset from the base point's cell
    sample: np.ndarray  # (n,) sample index inside the cell


class SampleLattice:
    """``s**3`` sample points per cell of ``grid`` (see module docstring).

    ``s = max(1, round(grid.cell / spacing))`` so that the spacing is close to
    ``spacing`` metres; finer grids fall back to one point (the centre) a cell.
    """

    def __init__(self, grid: Grid, spacing: float, sensor_range: float) -> None:
        if not spacing > 0 or not sensor_range > 0:
            raise ValueError("sample spacing and sensor range must be > 0 m")
        self.grid = grid
        self.s = max(1, int(round(grid.cell / spacing)))
        self.h = grid.cell / self.s
        self.range = float(sensor_range)
        self.shape = tuple(n * self.s for n in grid.shape)
        self._shape = np.asarray(self.shape, dtype=np.int64)
        r = int(np.ceil(self.range / self.h)) + 1
        ax = np.arange(-r, r + 2)
        off = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3)
        # keep only offsets that can be in range for some vehicle position in the base voxel
        reach = self.range / self.h + np.sqrt(3.0)
        self._offsets = off[(((off - 0.5) ** 2).sum(axis=1) <= reach**2)]
        self._reach = (int(self._offsets.min()), int(self._offsets.max()))
        self._tables: dict[tuple[int, int, int], _Table] = {}
        self._key = (grid.origin, grid.size, grid.cell, self.s, self.range)

    def __getstate__(self) -> dict:
        """Pickled (a checkpoint) without the view tables it memoises: rebuilt on use, they
        made a small mission's checkpoint 2.4 MB instead of 0.2 MB."""
        return self.__dict__ | {"_tables": {}}

    @property
    def per_cell(self) -> int:
        """Number of sample points in one cell (``s**3``)."""
        return self.s**3

    def sample_points(self, flat_cell: int | np.ndarray) -> np.ndarray:
        """NED positions (s**3, 3) of the sample points of one cell, in sample order; of cells
        ``flat_cell`` (n,), (n * s**3, 3) in flat (cell, sample) order, as the maps store them."""
        idx = self.grid.unflat(flat_cell)
        ax = (np.arange(self.s) + 0.5) * self.h
        sub = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3)
        corner = self.grid.lo + idx * self.grid.cell
        return (corner[..., None, :] + sub).reshape(-1, 3)

    def _table(self, residue: tuple[int, int, int]) -> _Table:
        t = self._tables.get(residue)
        if t is None:
            s = self.s
            g = self._offsets + np.asarray(residue)
            dcell = g // s
            sub = g - dcell * s
            _, n, k = self.grid.shape
            dflat = (dcell[:, 0] * n + dcell[:, 1]) * k + dcell[:, 2]
            # order by cell (flat offsets are monotone in lexicographic cell order)
            order = np.lexsort((sub[:, 2], sub[:, 1], sub[:, 0], dcell[:, 2], dcell[:, 1],
                                dcell[:, 0]))
            off = self._offsets[order]
            oh = off * self.h
            t = _Table(off=off, oh=oh, oo=(oh**2).sum(axis=1), dflat=dflat[order],
                       sample=((sub[order, 0] * s + sub[order, 1]) * s + sub[order, 2]))
            self._tables[residue] = t
        return t

    #: the newest view of any lattice: (lattice's grid, s and range, position, view). The
    #: simulated sonar and the maps look from the same position at every step, with
    #: lattices alike while the sonar is what the mission believes: one computation.
    _last: tuple[tuple, tuple[float, float, float], View] | None = None

    def in_view(self, pos: np.ndarray) -> View:
        """Sample points within ``sensor_range`` of NED point ``pos`` (Eq. 3 per point).

        Cost follows the sonar's footprint (a fixed set of candidate offsets
        around ``pos``, precomputed per position of ``pos`` within its cell),
        never the whole grid. The view's arrays are read-only: the same view
        is given to every lattice alike asking from the same position next.
        """
        p = np.asarray(pos, dtype=float)
        x0, x1, x2 = p.tolist()
        last = SampleLattice._last
        if last is not None and last[0] == self._key and last[1] == (x0, x1, x2):
            return last[2]
        view = self._in_view(x0, x1, x2)
        for a in (view.cells, view.samples, view.points):
            a.setflags(write=False)
        SampleLattice._last = (self._key, (x0, x1, x2), view)
        return view

    def _in_view(self, x0: float, x1: float, x2: float) -> View:
        l0, l1, l2 = self.grid.lo.tolist()
        h = self.h
        # plain floats, the operations of the arrays' arithmetic (one scan: a few numbers)
        b0, b1, b2 = (math.floor((x0 - l0) / h - 0.5), math.floor((x1 - l1) / h - 0.5),
                      math.floor((x2 - l2) / h - 0.5))
        s = self.s
        c0, c1, c2 = b0 // s, b1 // s, b2 // s
        t = self._table((b0 - c0 * s, b1 - c1 * s, b2 - c2 * s))
        origin = (l0 + (b0 + 0.5) * h, l1 + (b1 + 0.5) * h, l2 + (b2 + 0.5) * h)
        r0, r1 = self._reach
        g0, g1, g2 = self.shape
        edge = min(b0, b1, b2) + r0 < 0 or b0 + r1 >= g0 or b1 + r1 >= g1 or b2 + r1 >= g2
        _, n, k = self.grid.shape
        # cells of points below the base cell get negative dflat; flat(bc) + dflat stays valid
        flat = (c0 * n + c1) * k + c2
        kern = kernels.compiled()
        if kern is not None:
            cells, samples, points = kern.in_view(t.oo, t.oh, t.off, t.dflat, t.sample, origin,
                                                  (x0, x1, x2), self.range**2, (b0, b1, b2),
                                                  self.shape, edge, flat)
            return View(cells=cells, samples=samples, points=points)
        d0, d1, d2 = origin[0] - x0, origin[1] - x1, origin[2] - x2
        # the squared distances term by term, in the compiled kernel's order (a matrix product
        # would round some of them differently)
        dd = t.oo + 2.0 * (t.oh[:, 0] * d0 + t.oh[:, 1] * d1 + t.oh[:, 2] * d2) \
            + (d0 * d0 + d1 * d1 + d2 * d2)
        sel = dd <= self.range**2
        if edge:
            base = np.array([b0, b1, b2])
            sel &= np.all((t.off >= -base) & (t.off < self._shape - base), axis=1)
        idx = np.flatnonzero(sel)
        return View(cells=flat + t.dflat[idx], samples=t.sample[idx],
                    points=np.asarray(origin) + t.oh[idx])
