"""Input checks shared by the perception maps: flat cell indices and NED vectors."""

from __future__ import annotations

import numpy as np

from companion.geometry import Grid

__all__ = ["check_cell", "check_vector"]


def check_cell(grid: Grid, cell: int) -> int:
    """``cell`` as a Python int if it is a flat index of ``grid``, else ValueError."""
    if isinstance(cell, bool) or not isinstance(cell, (int, np.integer)):
        raise ValueError(f"cell must be a flat cell index, got {cell!r}")
    if not 0 <= cell < grid.n_cells:
        raise ValueError(f"cell {cell} outside the grid of {grid.n_cells} cells")
    return int(cell)


def check_vector(v: np.ndarray, what: str) -> np.ndarray:
    """``v`` as a float array if it is a finite NED 3-vector (m), else ValueError."""
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be a finite NED 3-vector (m), got {v!r}")
    return a
