"""Input check shared by the perception maps: flat cell indices.

(NED vectors are checked by :func:`companion.geometry.finite_ned`.)
"""

from __future__ import annotations

import numpy as np

from companion.geometry import Grid

__all__ = ["check_cell"]


def check_cell(grid: Grid, cell: int) -> int:
    """``cell`` as a Python int if it is a flat index of ``grid``, else ValueError."""
    if isinstance(cell, bool) or not isinstance(cell, (int, np.integer)):
        raise ValueError(f"cell must be a flat cell index, got {cell!r}")
    if not 0 <= cell < grid.n_cells:
        raise ValueError(f"cell {cell} outside the grid of {grid.n_cells} cells")
    return int(cell)
