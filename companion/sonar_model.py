"""The sonar's observation model on the mission grid, built once per mission (Eq. 3, 7-8).

Every part of the search core that reasons about what a scan saw needs the
same few numbers: the detection radius ``R`` (Eq. 3), the detection and
false-contact probabilities ``pd`` and ``pf`` (Eq. 7-8) and the sub-cell
sample lattice the sonar sphere is evaluated on (see
:mod:`companion.geometry`). :class:`SonarModel` holds them together, built
once from the mission's ``[area]`` and ``[sonar]`` tables by
:meth:`SonarModel.from_config`, and is handed to the probability and revisit
maps, the suspect tracker and (through :class:`~companion.strategies.base.Searcher`)
whatever else scores scans, so that none of them rebuilds the lattice or reads
the sonar table on its own.

The quantities derived from R and the cell size are derived here, once:
:attr:`SonarModel.range_cells` (R in cells), :attr:`SonarModel.detection_surface`
(phi(a) of Eq. 26-27) and :attr:`SonarModel.sample_volume`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.config import MissionConfig
from companion.geometry import Grid, SampleLattice, ball_offsets

__all__ = ["SonarModel"]


@dataclass(frozen=True)
class SonarModel:
    """R (m), pd, pf and the sample lattice of one mission (module docstring).

    ``lattice`` is built on ``grid`` with sensor range ``range``; build one with
    :meth:`from_config` rather than by hand.
    """

    grid: Grid
    lattice: SampleLattice
    range: float
    pd: float
    pf: float

    def __post_init__(self) -> None:
        if self.lattice.grid != self.grid:
            raise ValueError("the sample lattice must be built on the sonar model's grid")
        if self.lattice.range != float(self.range):
            raise ValueError("the sample lattice must be built for the sonar model's range")

    @classmethod
    def from_config(cls, cfg: MissionConfig) -> SonarModel:
        """The model of ``cfg``: the ``[area]`` grid, the ``[sonar]`` range, pd, pf and lattice."""
        a, s = cfg.area, cfg.sonar
        grid = Grid(tuple(a.origin), tuple(a.size), a.cell)
        return cls(grid, SampleLattice(grid, s.sample_spacing, s.range), s.range, s.pd, s.pf)

    @property
    def sample_volume(self) -> float:
        """Volume (m^3) of the sub-cube around one lattice sample point (``h**3``)."""
        return self.lattice.h**3

    @property
    def range_cells(self) -> float:
        """The detection radius R in cells of the grid (1 for the paper's 100 m cells)."""
        return self.range / self.grid.cell

    @property
    def detection_surface(self) -> np.ndarray:
        """phi(a) of Eq. 26-27 as cell offsets (n, 3): the cells whose centres lie within R
        of a cell's centre (7 for the paper's grid); see :func:`companion.geometry.ball_offsets`."""
        return ball_offsets(self.range_cells)
