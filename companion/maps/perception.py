"""All real-time perception maps of one mission (Li et al. 2021, section 3).

:class:`PerceptionMaps` takes the mission's sonar model (grid, sample
lattice, pd, pf: :class:`~companion.sonar_model.SonarModel`) and owns the
probability/uncertainty map (3.1-3.2), the search-status map (3.5), the
attraction-source map (3.3) and the revisit-pheromone map (3.4). The caller feeds it every sonar scan
(:meth:`~PerceptionMaps.observe`, each step), the camera's verdicts
(:meth:`~PerceptionMaps.confirm` / :meth:`~PerceptionMaps.reject`) and calls
:meth:`~PerceptionMaps.decide_update` before each decision; it reads the maps
through the properties. Cells are flat C-order indices of the grid.

The vehicle's visits for the revisit rule (section 3.4, T_v) are recorded
on every scan (the cell holding the scan position at that step) and again at
decision time (the cell the vehicle decides in), so a step without a scan
still counts the decision cell as visited. OBSTACLE contacts never touch
these maps (they feed the planner's obstacle map).
"""

from __future__ import annotations

import numpy as np

from companion.config import MissionConfig
from companion.geometry import View, finite_ned
from companion.maps.attraction import AttractionMap
from companion.maps.cells import check_cell
from companion.maps.probability import ProbabilityMap, scan_view, target_cells
from companion.maps.revisit import RevisitMap
from companion.maps.status import StatusMap
from companion.observations import Scan
from companion.sonar_model import SonarModel

__all__ = ["PerceptionMaps"]


class PerceptionMaps:
    """The perception maps of section 3 for one mission configuration.

    Attributes: ``sonar`` (the :class:`~companion.sonar_model.SonarModel`, built
    from ``cfg`` unless given), its ``grid`` and ``lattice``, ``probability``
    (:class:`ProbabilityMap`), ``status`` (:class:`StatusMap`), ``attraction_map`` (:class:`AttractionMap`),
    ``revisit_map`` (:class:`RevisitMap`). Read the maps via the properties.
    """

    def __init__(self, cfg: MissionConfig, sonar: SonarModel | None = None) -> None:
        self.sonar = SonarModel.from_config(cfg) if sonar is None else sonar
        self.grid = self.sonar.grid
        self.lattice = self.sonar.lattice
        self.probability = ProbabilityMap(self.sonar, cfg.probability)
        self.status = StatusMap(self.lattice, cfg.status)
        self.attraction_map = AttractionMap(self.grid, cfg.attraction)
        self.revisit_map = RevisitMap(self.sonar, cfg.revisit)

    def observe(self, scan: Scan, step: int) -> View:
        """Fuse one sonar scan taken at mission ``step``; returns its :class:`View`.

        Updates the probability map (Eq. 16/17 per sample point) and the
        status map (Eq. 24), and records the vehicle's visit of the cell
        holding ``scan.position`` (when inside the area). OBSTACLE contacts
        are ignored. Raises ValueError, with no state change, on a non-finite
        position, range or contact position, or a step earlier than the last
        :meth:`decide_update`.
        """
        view = scan_view(self.lattice, scan)
        detected = target_cells(self.grid, view, scan)
        pos = np.asarray(scan.position, dtype=float)
        cell = int(self.grid.ned_to_flat(pos)) if self.grid.contains(pos) else None
        if cell is not None:
            self.revisit_map.visit(cell, step)
        else:
            self.revisit_map.check_step(step)
        self.probability.update(view, detected)
        self.status.update(view)
        return view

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
        pos = finite_ned(vehicle_pos, "vehicle position")
        cell = int(self.grid.ned_to_flat(pos))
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
    def confirmed(self) -> np.ndarray:
        """(n_cells,) bool, cells with a camera-confirmed target (p = 1)."""
        return self.probability.confirmed

    @property
    def attraction_values(self) -> np.ndarray:
        """(n_cells,) attraction elements (section 3.3); zero without an active source."""
        return self.attraction_map.values

    @property
    def attraction_active(self) -> bool:
        """True while an attraction source is active."""
        return self.attraction_map.active is not None

    @property
    def revisit_values(self) -> np.ndarray:
        """(n_cells,) revisit pheromone (section 3.4), in [0, revisit_upper]."""
        return self.revisit_map.values

    @property
    def revisit_upper(self) -> float:
        """B of Eq. 21 for the revisit map: the pheromone's upper bound."""
        return self.revisit_map.params.B
