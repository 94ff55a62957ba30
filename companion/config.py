"""Mission parameter tables, one per subsystem, with the paper's values as defaults.

Each table is a frozen dataclass; each field is declared with
:func:`companion.params.param` (units, range, description). A mission file has
one TOML section per table (``[sonar]``, ``[probability]``, ...), see
``docs/mission-reference.md`` (generated from these tables by
``python -m companion params --markdown``).

Thresholds derived from the cell size are derived here, once, as properties
of :class:`MissionConfig` (:attr:`~MissionConfig.goal_radius`,
:attr:`~MissionConfig.goal_patience`) from the named constants below, so that
changing ``[area] cell`` changes them all. Those derived from the sonar range
live on :class:`companion.sonar_model.SonarModel`.

Equation numbers are those of Li et al., *Machines* 2021, 9, 147.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from companion.params import param

__all__ = [
    "AreaParams",
    "SonarParams",
    "ProbabilityParams",
    "StatusParams",
    "AttractionParams",
    "RevisitParams",
    "GainParams",
    "SuspectParams",
    "PlannerParams",
    "MissionConfig",
    "TABLES",
    "GOAL_CELL_FRACTION",
    "GOAL_CELL_CROSSINGS",
]

#: A search goal (a cell centre, a waypoint) is reached within this fraction of a cell
#: of it, or within ``[planner] arrive_distance`` if that is larger (:attr:`MissionConfig.goal_radius`).
GOAL_CELL_FRACTION = 0.25
#: The paper strategy also takes its goal cell as reached once the vehicle has spent
#: the steps of this many cell lengths inside it (:attr:`MissionConfig.goal_patience`).
GOAL_CELL_CROSSINGS = 3


@dataclass(frozen=True)
class AreaParams:
    """The search area (section 2.3, 7): a box in local NED metres."""

    origin: tuple = param((0.0, 0.0, 0.0), units="m NED", doc="low corner of the area")
    size: tuple = param((800.0, 800.0, 800.0), units="m", lo=1.0, doc="extent north, east, down")
    cell: float = param(100.0, units="m", lo=0.0, lo_open=True, doc="cell side (section 7: 100 m)")
    start: tuple = param((0.0, 0.0, 0.0), units="m NED", doc="vehicle start (section 7.1: (0,0,0))")

    def check(self) -> None:
        for s in self.size:
            n = s / self.cell
            if abs(n - round(n)) > 1e-6:
                raise ValueError(f"[area] size {self.size} must be a multiple of cell {self.cell}")
        for o, s, p in zip(self.origin, self.size, self.start, strict=True):
            if not o <= p <= o + s:
                raise ValueError(f"[area] start {self.start} lies outside the area")


@dataclass(frozen=True)
class SonarParams:
    """Sonar observation model shared by the simulator and the map (Eq. 3, 7-8)."""

    range: float = param(100.0, units="m", lo=0.0, lo_open=True, doc="detection radius R (Eq. 3)")
    pd: float = param(0.9, lo=0.0, hi=1.0, doc="detection probability per scan (Eq. 7)")
    pf: float = param(0.1, lo=0.0, hi=1.0, doc="false-contact probability per cell in view per scan (Eq. 8)")
    sample_spacing: float = param(
        25.0, units="m", lo=0.0, lo_open=True,
        doc="sub-cell sample spacing; cell/spacing points per axis (>= 1). "
        "Set it >= cell for the paper's literal cell-centre reading",
    )
    position_sigma: float = param(2.0, units="m", lo=0.0, doc="1-sigma contact position noise")
    radius_sigma: float = param(1.0, units="m", lo=0.0, doc="1-sigma obstacle radius estimate noise")

    def check(self) -> None:
        if not 0.0 < self.pf < 0.5 < self.pd < 1.0:
            raise ValueError("[sonar] the map needs 0 < pf < 0.5 < pd < 1 (section 3.1)")


@dataclass(frozen=True)
class ProbabilityParams:
    """Target-existence probability map (Eq. 11-17) and uncertainty (Eq. 18-19)."""

    p0: float = param(0.5, lo=0.0, hi=1.0, lo_open=True, doc="prior p_a(0) (section 3.1)")
    p_min: float = param(0.01, lo=0.0, hi=0.5, doc="below this a cell holds no target (section 3.1)")
    k: float = param(1.0, lo=0.0, lo_open=True, doc="uncertainty constant k of Eq. 18")

    def p_max(self, pd: float, pf: float) -> float:
        """Eq. 14: the probability after one detection from p = 0.5."""
        return 0.5 * pd / (0.5 * pd + 0.5 * pf)


@dataclass(frozen=True)
class StatusParams:
    """Search-status map (Eq. 23-24) and coverage cov(k)."""

    searched_fraction: float = param(
        0.5, lo=0.0, hi=1.0, lo_open=True,
        doc="a cell is searched (S_a = 1) once this fraction of its sample points was in view",
    )


@dataclass(frozen=True)
class AttractionParams:
    """Attraction-source map (section 3.3, Eq. 20-21)."""

    enabled: bool = param(True, doc="use attraction sources (section 7.3 experiment 1)")
    A: float = param(0.01, lo=0.0, doc="decay rate A of Eq. 21")
    B: float = param(3.0, lo=0.0, lo_open=True, doc="upper bound B of Eq. 21")
    mu: float = param(0.15, lo=0.0, doc="neighbour weight scale mu of Eq. 21")
    source_value: float = param(3.0, lo=0.0, lo_open=True, doc="value set at an activated source")
    corner_offset: float = param(
        150.0, units="m", lo=0.0,
        doc="Eq. 20's c in metres: sources at the 1-indexed cells (c, M-c) per axis with "
        "c = floor(corner_offset / cell) + 1 (c = 2 at 100 m cells, as the paper)",
    )
    influence: float = param(200.0, units="m", lo=0.0, lo_open=True, doc="influence radius")
    min_unsearched: int = param(13, lo=0, doc="unsearched cells in range needed to activate")
    min_coverage: float = param(
        0.5, lo=0.0, hi=1.0,
        doc="sources activate only from this coverage on (section 3.3: middle and late stages; "
        "Table 6 is identical with and without sources up to step 1800)",
    )


@dataclass(frozen=True)
class RevisitParams:
    """Revisit-pheromone map (section 3.4, Eq. 21-22)."""

    enabled: bool = param(True, doc="use revisit pheromone")
    A: float = param(0.2, lo=0.0, doc="decay rate A of Eq. 21")
    B: float = param(1.0, lo=0.0, lo_open=True, doc="upper bound B of Eq. 21")
    mu: float = param(0.1, lo=0.0, doc="neighbour weight scale mu of Eq. 21")
    release_value: float = param(1.0, lo=0.0, lo_open=True, doc="input I_k of a releasing cell")
    revisit_time: float = param(600.0, units="steps", lo=0.0, doc="T_v: no release this long after a visit")
    min_coverage: float = param(0.5, lo=0.0, hi=1.0, doc="pheromone works only at coverage >= this")


@dataclass(frozen=True)
class GainParams:
    """Search gain function Eq. 25-28: phase weights (wA, wB, wC, wD, wE)."""

    phase_mid: float = param(0.5, lo=0.0, hi=1.0, doc="cov >= this selects the second row of Eq. 25")
    phase_late: float = param(0.8, lo=0.0, hi=1.0, doc="cov >= this selects the third row")
    early: tuple = param((0.6, 0.1, 0.2, 0.1, 0.0), doc="row 1 weights (cov < 50 %)")
    mid: tuple = param((0.4, 0.2, 0.1, 0.4, 0.1), doc="row 2; wD is multiplied by (1 + cov)")
    late: tuple = param((0.4, 0.3, 0.0, 0.4, 0.3), doc="row 3; wD is multiplied by (1 + cov)")
    stall_decisions: int = param(
        12, lo=1, doc="decisions without new coverage or uncertainty drop before a long-range goal",
    )
    stall_uncertainty: float = param(
        0.05, lo=0.0, doc="total-uncertainty drop over stall_decisions that counts as progress",
    )
    done_uncertainty: float = param(
        1e-3, lo=0.0, doc="the search has nowhere left to go when the total uncertainty is below this",
    )

    def check(self) -> None:
        if not self.phase_mid <= self.phase_late:
            raise ValueError("[gain] phase_mid must not exceed phase_late")


@dataclass(frozen=True)
class SuspectParams:
    """Turning contacts into suspected targets, approach and camera confirmation (section 2, 7)."""

    cluster_radius: float = param(
        15.0, units="m", lo=0.0, lo_open=True, doc="contacts this close form one cluster"
    )
    min_hits: int = param(3, lo=1, doc="contacts a cluster needs (at least) to become a suspect")
    suspect_probability: float = param(
        0.9, lo=0.0, hi=1.0, lo_open=True,
        doc="posterior that a cluster is a target at which it becomes a suspect",
    )
    forget_after: int = param(
        120, units="steps", lo=1, doc="drop a cluster not hit for this long unless it is a suspect",
    )
    confirm_distance: float = param(10.0, units="m", lo=0.0, lo_open=True, doc="camera confirmation range")
    max_approach_steps: int = param(600, units="steps", lo=1, doc="give up an approach after this")


@dataclass(frozen=True)
class PlannerParams:
    """Path planning: turn limits Eq. 29-32 and improved APF Eq. 33-35."""

    speed: float = param(2.0, units="m/s", lo=0.0, lo_open=True, doc="cruise speed (section 7: 4 kn)")
    step: float = param(1.0, units="s", lo=0.0, lo_open=True, doc="one step (section 7)")
    direct_turn: float = param(30.0, units="deg", lo=0.0, hi=180.0, doc="Eq. 29: turn directly up to this")
    azimuth_step: float = param(10.0, units="deg", lo=0.0, lo_open=True, doc="Eq. 30-31 azimuth step")
    elevation_step: float = param(5.0, units="deg", lo=0.0, lo_open=True, doc="Eq. 32 elevation step")
    max_climb: float = param(30.0, units="deg", lo=0.0, hi=90.0, doc="|gamma| <= this or exactly 90")
    k_att: float = param(1.0, lo=0.0, lo_open=True, doc="Eq. 33-34 attraction gain (not in paper)")
    k_rep: float = param(1.0e5, lo=0.0, doc="Eq. 35 repulsion gain (not in paper)")
    rho0: float = param(30.0, units="m", lo=0.0, lo_open=True, doc="Eq. 35 influence distance beyond safety")
    size_exponent: float = param(1.3, lo=0.0, doc="Eq. 35 obstacle-size factor r^1.3")
    safety_margin: float = param(5.0, units="m", lo=0.0, doc="kept clear of every obstacle surface")
    arrive_distance: float = param(5.0, units="m", lo=0.0, lo_open=True, doc="a goal this close is reached")
    stall_window: int = param(
        30, units="steps", lo=1,
        doc="local-minimum detector: steps without half a step of progress before the escape",
    )


@dataclass(frozen=True)
class MissionParams:
    """What ends a mission."""

    expected_targets: int = param(15, lo=0, doc="targets to find (0: search until max_steps)")
    max_steps: int = param(60000, units="steps", lo=1, doc="give up after this many steps")


TABLES: dict[str, type] = {
    "area": AreaParams,
    "sonar": SonarParams,
    "probability": ProbabilityParams,
    "status": StatusParams,
    "attraction": AttractionParams,
    "revisit": RevisitParams,
    "gain": GainParams,
    "suspect": SuspectParams,
    "planner": PlannerParams,
    "mission": MissionParams,
}


@dataclass(frozen=True)
class MissionConfig:
    """Every parameter table of one mission; defaults reproduce the paper's section 7."""

    area: AreaParams = field(default_factory=AreaParams)
    sonar: SonarParams = field(default_factory=SonarParams)
    probability: ProbabilityParams = field(default_factory=ProbabilityParams)
    status: StatusParams = field(default_factory=StatusParams)
    attraction: AttractionParams = field(default_factory=AttractionParams)
    revisit: RevisitParams = field(default_factory=RevisitParams)
    gain: GainParams = field(default_factory=GainParams)
    suspect: SuspectParams = field(default_factory=SuspectParams)
    planner: PlannerParams = field(default_factory=PlannerParams)
    mission: MissionParams = field(default_factory=MissionParams)
    name: str = "unnamed"

    @property
    def step_length(self) -> float:
        """Metres flown per step (section 7: 2 m)."""
        return self.planner.speed * self.planner.step

    @property
    def goal_radius(self) -> float:
        """Distance (m) within which a search goal is reached:
        ``max(arrive_distance, GOAL_CELL_FRACTION * cell)`` (25 m for 100 m cells)."""
        return max(self.planner.arrive_distance, GOAL_CELL_FRACTION * self.area.cell)

    @property
    def goal_patience(self) -> float:
        """Steps inside its goal cell after which the paper strategy takes the goal as reached
        (the turn limits may keep a vehicle circling a small cell's centre):
        ``GOAL_CELL_CROSSINGS * cell / step_length`` (150 for 100 m cells at 2 m a step)."""
        return GOAL_CELL_CROSSINGS * self.area.cell / self.step_length

