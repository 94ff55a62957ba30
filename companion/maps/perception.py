"""All real-time perception maps of one mission (Li et al. 2021, section 3).

:class:`PerceptionMaps` builds the grid from ``[area]``, the sample lattice
from ``[sonar]`` and owns the probability/uncertainty map (3.1-3.2), the
search-status map (3.5), the attraction-source map (3.3) and the
revisit-pheromone map (3.4). The caller feeds it every sonar scan
(:meth:`~PerceptionMaps.observe`, each step), the camera's verdicts
(:meth:`~PerceptionMaps.confirm` / :meth:`~PerceptionMaps.reject`) and calls
:meth:`~PerceptionMaps.decide_update` before each decision; it reads the maps
through the properties. Cells are flat C-order indices of the grid.

The vehicle's visits for the revisit rule are recorded at decision time (the
cell holding the vehicle when it decides): a decision moves the vehicle to a
neighbouring cell, so every cell it stops in is recorded.
"""

from __future__ import annotations

import math

import numpy as np

from companion.config import MissionConfig
from companion.geometry import Grid, SampleLattice
from companion.maps.attraction import AttractionMap
from companion.maps.cells import check_cell, check_vector
from companion.maps.probability import ProbabilityMap, scan_view, target_cells
from companion.maps.revisit import MIN_WINDOW, RevisitMap
from companion.maps.status import StatusMap
from companion.observations import Scan

__all__ = ["PerceptionMaps"]


class PerceptionMaps:
    """The perception maps of section 3 for one mission configuration.

    Attributes: ``grid``, ``lattice``, ``probability`` (:class:`ProbabilityMap`),
    ``status`` (:class:`StatusMap`), ``attraction_map`` (:class:`AttractionMap`),
    ``revisit_map`` (:class:`RevisitMap`). Read the maps via the properties.
    """

    def __init__(self, cfg: MissionConfig) -> None:
        a, s = cfg.area, cfg.sonar
        self.grid = Grid(tuple(a.origin), tuple(a.size), a.cell)
        self.lattice = SampleLattice(self.grid, s.sample_spacing, s.range)
        self.probability = ProbabilityMap(self.grid, self.lattice, s, cfg.probability)
        self.status = StatusMap(self.lattice, cfg.status)
        self.attraction_map = AttractionMap(self.grid, cfg.attraction)
        window = max(MIN_WINDOW, math.ceil(s.range / a.cell) + 1)
        self.revisit_map = RevisitMap(self.grid, cfg.revisit, s.pd, s.pf, window)

    def observe(self, scan: Scan) -> np.ndarray:
        """Fuse one sonar scan; returns the sorted flat cells in view.

        OBSTACLE contacts are ignored here. Raises ValueError, with no state
        change, on a non-finite position, range or contact position.
        """
        view = scan_view(self.lattice, scan)
        detected = target_cells(self.grid, view, scan)
        self.probability.update(view, detected)
        self.status.update(view)
        return view.cells_in_view()

    def confirm(self, cell: int) -> None:
        """The camera confirmed a target in ``cell`` (p = 1 for ever)."""
        self.probability.confirm(cell)

    def reject(self, cell: int) -> None:
        """The camera found nothing for the suspect in ``cell`` (Eq. 13, one more miss)."""
        self.probability.reject(cell, self.status.seen[check_cell(self.grid, cell)])

    def decide_update(self, step: int, vehicle_pos: np.ndarray) -> None:
        """Before a decision: record the visit, re-select the attraction source, advance revisit.

        ``step`` counts mission steps (non-decreasing), ``vehicle_pos`` is NED (m).
        """
        pos = check_vector(vehicle_pos, "vehicle position")
        cell = int(self.grid.flat(self.grid.index_of(pos)))
        # the visit first, so the cell the vehicle is in stops releasing now
        self.revisit_map.visit(cell, step)
        self.attraction_map.update(self.status.searched, pos)
        self.revisit_map.advance(step, cell, self.p, self.status.counts, self.coverage)

    @property
    def p(self) -> np.ndarray:
        """(n_cells,) target-existence probability (Eq. 6)."""
        return self.probability.p

    @property
    def q(self) -> np.ndarray:
        """(n_cells,) log-odds Q (Eq. 15)."""
        return self.probability.q

    @property
    def mu(self) -> np.ndarray:
        """(n_cells,) uncertainty (Eq. 18)."""
        return self.probability.mu

    @property
    def total_uncertainty(self) -> float:
        """Sum of the uncertainty map (Table 6)."""
        return self.probability.total_uncertainty

    @property
    def searched(self) -> np.ndarray:
        """(n_cells,) S_a of Eq. 24."""
        return self.status.searched

    @property
    def seen_fraction(self) -> np.ndarray:
        """(n_cells,) fraction of each cell's sample points ever seen."""
        return self.status.seen_fraction

    @property
    def coverage(self) -> float:
        """cov(k), fraction of searched cells."""
        return self.status.coverage

    @property
    def attraction(self) -> np.ndarray:
        """(n_cells,) attraction elements (section 3.3)."""
        return self.attraction_map.values

    @property
    def revisit(self) -> np.ndarray:
        """(n_cells,) revisit pheromone (section 3.4)."""
        return self.revisit_map.values
