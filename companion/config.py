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

Limits
------
A mission file is checked before anything is built from it. Besides each
field's own range, :meth:`MissionConfig.problem` checks what depends on
several fields: the memory the grid and the sonar's sample lattice will take
(:func:`lattice_problem`, with the ``MAX_*`` constants below, each generous for
real missions and checked before a single array is allocated), the step
(:func:`step_problem`: a whole number of milliseconds, not tiny against the
cell, not longer than the area) and lengths that cannot exceed the area.
:func:`companion.mission.load_mission` turns the first problem into one line
naming the file and the field.

Equation numbers are those of Li et al., *Machines* 2021, 9, 147.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from companion.params import param
from companion.prior import PriorRegion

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
    "MAX_COORDINATE",
    "MAX_CELLS",
    "MAX_SAMPLE_POINTS",
    "MAX_BALL_CELLS",
    "MAX_SCAN_POINTS",
    "MAX_SCAN_TABLE",
    "MAX_STEPS_PER_CELL",
    "MAX_MISSION_STEPS",
    "MAX_TARGETS",
    "STEP_RESOLUTION",
    "lattice_problem",
    "step_problem",
]

#: A search goal (a cell centre, a waypoint) is reached within this fraction of a cell
#: of it, or within ``[planner] arrive_distance`` if that is larger (:attr:`MissionConfig.goal_radius`).
GOAL_CELL_FRACTION = 0.25
#: The paper strategy also takes its goal cell as reached once the vehicle has spent
#: the steps of this many cell lengths inside it (:attr:`MissionConfig.goal_patience`).
GOAL_CELL_CROSSINGS = 3

# --- limits (see the module docstring); each is far above what a real mission needs --------
#: m: no coordinate or extent of the area beyond this (10,000 km; double precision keeps
#: nanometres there, and no square of a distance overflows).
MAX_COORDINATE = 1.0e7
#: Cells of the grid: every perception map keeps a few values per cell (the paper's 800 m
#: cube has 512 cells of 100 m, the fine 10 m mission 512,000).
MAX_CELLS = 4_000_000
#: Sample points of the whole lattice (cells x points per cell): the probability and status
#: maps keep one value per point (the paper's grid: 512 x 64 = 32,768).
MAX_SAMPLE_POINTS = 16_000_000
#: Cells within one radius a map works over (a scan's range, an attraction source's
#: influence): a scan yields at most one false contact per cell in view and announces its
#: contact count in a 16-bit field (50,000 + MAX_TARGETS + 1,000 obstacles < 65,535; the fine
#: 10 m mission: about 6,800).
MAX_BALL_CELLS = 50_000
#: Sample points one scan can see: each scan evaluates all of them (the paper's grid: ~800).
MAX_SCAN_POINTS = 1_000_000
#: Entries of the lattice's scan tables: one table of the scan's candidate points for each
#: position of the vehicle within a cell, up to (points per cell) tables of ~70 bytes an entry
#: (paper: 64 x ~800; 8 x 8 x 8 points a cell: 2.0M entries, 165 MiB).
MAX_SCAN_TABLE = 5_000_000
#: Steps to fly one cell length: a goal cell is given up after GOAL_CELL_CROSSINGS of them
#: (the paper: 50 steps of 2 m across a 100 m cell).
MAX_STEPS_PER_CELL = 10_000
#: s: the vehicle's clock counts milliseconds (MAVLink ``time_boot_ms``), so a step is a
#: whole number of them.
STEP_RESOLUTION = 0.001
#: ``[mission] max_steps`` at most this (116 days of 1 s steps); per-step records grow with it.
MAX_MISSION_STEPS = 10_000_000
#: Targets a mission may expect and a world may hold (the paper: 15); the tracker, the
#: random draw and the ground-truth bookkeeping scale with it.
MAX_TARGETS = 1_000

_SPHERE = 4.0 / 3.0 * math.pi


def _count(n: float) -> str:
    """A count for an error line: ``4,000,000`` or, when huge, ``2.7e+13``."""
    return f"{n:,.0f}" if n < 1e9 else f"{n:.2g}"


def _ball(radius_over_spacing: float) -> float:
    """Upper estimate of the lattice points (spacing 1) that a sphere of this radius reaches
    from anywhere in a cell: the sphere grown by a cell's diagonal."""
    return _SPHERE * (radius_over_spacing + math.sqrt(3.0)) ** 3


def lattice_problem(
    size: tuple, cell: float, spacing: float, sensor_range: float,
    names: tuple[str, str, str] = ("[area] cell", "[sonar] sample_spacing", "[sonar] range"),
) -> tuple[str, str] | None:
    """``(field, message)`` if the grid of ``cell`` m over ``size`` with a sample lattice of
    ``spacing`` m and a sonar of ``sensor_range`` m would pass a ``MAX_*`` limit, else None.

    ``names`` are the fields of ``cell``, ``spacing`` and ``sensor_range`` in the file. Pure
    arithmetic in floats (no array, no overflow): what :class:`~companion.geometry.SampleLattice`
    and the maps would allocate, estimated from above.
    """
    f_cell, f_spacing, f_range = names
    cells = float(np.prod([s / cell for s in size]))
    if cells > MAX_CELLS:
        return f_cell, (f"{cell:g} m over a size of {list(size)} m gives {_count(cells)} cells, "
                        f"more than the limit {_count(MAX_CELLS)}")
    s = max(1.0, float(np.rint(cell / spacing)))  # points per axis, as SampleLattice
    points = cells * s**3
    if points > MAX_SAMPLE_POINTS:
        return f_spacing, (f"{spacing:g} m gives {_count(s**3)} sample points per cell, "
                           f"{_count(points)} in all, more than the limit {_count(MAX_SAMPLE_POINTS)}")
    reach = _ball(sensor_range / cell)
    if reach > MAX_BALL_CELLS:
        return f_range, (f"{sensor_range:g} m reaches {_count(reach)} cells of {cell:g} m in one "
                         f"scan, more than the limit {_count(MAX_BALL_CELLS)}")
    scan = _ball(sensor_range * s / cell)
    if scan > MAX_SCAN_POINTS:
        return f_spacing, (f"{spacing:g} m gives {_count(scan)} sample points in one scan, more "
                           f"than the limit {_count(MAX_SCAN_POINTS)}")
    if scan * s**3 > MAX_SCAN_TABLE:
        return f_spacing, (f"{spacing:g} m gives scan tables of {_count(s**3)} x {_count(scan)} "
                           f"points, more than the limit {_count(MAX_SCAN_TABLE)}")
    return None


def step_problem(step: float, name: str = "[planner] step") -> tuple[str, str] | None:
    """``(field, message)`` unless ``step`` (s) is a whole number of ``STEP_RESOLUTION``, at least one."""
    ticks = step / STEP_RESOLUTION
    if ticks < 1.0 - 1e-9 or abs(ticks - round(ticks)) > 1e-6 * ticks:
        return name, (f"{step:g} s is not a whole number of milliseconds (at least 1), "
                      "the vehicle clock's resolution")
    return None


@dataclass(frozen=True)
class AreaParams:
    """The search area (section 2.3, 7): a box in local NED metres."""

    origin: tuple = param((0.0, 0.0, 0.0), units="m NED", lo=-MAX_COORDINATE, hi=MAX_COORDINATE,
                          doc="low corner of the area")
    size: tuple = param((800.0, 800.0, 800.0), units="m", lo=1.0, hi=MAX_COORDINATE,
                        doc="extent north, east, down")
    cell: float = param(100.0, units="m", lo=0.0, lo_open=True,
                        doc="cell side (section 7: 100 m); at most the smallest extent")
    start: tuple = param((0.0, 0.0, 0.0), units="m NED", lo=-MAX_COORDINATE, hi=MAX_COORDINATE,
                         doc="vehicle start (section 7.1: (0,0,0))")

    def check(self) -> None:
        for s in self.size:
            n = s / self.cell
            if n < 1.0 - 1e-6:
                raise ValueError(f"cell {self.cell:g} is larger than the size {self.size}")
            if n <= MAX_CELLS and abs(n - round(n)) > 1e-6:  # beyond: lattice_problem says so
                raise ValueError(f"size {self.size} must be a multiple of cell {self.cell:g}")
        for o, s, p in zip(self.origin, self.size, self.start, strict=True):
            if not o <= p <= o + s:
                raise ValueError(f"start {self.start} lies outside the area")

    @property
    def diagonal(self) -> float:
        """Length (m) of the area's diagonal: no length of the mission can usefully exceed it."""
        return math.hypot(*self.size)


@dataclass(frozen=True)
class SonarParams:
    """Sonar observation model shared by the simulator and the map (Eq. 3, 7-8)."""

    range: float = param(100.0, units="m", lo=1.0, hi=1000.0, doc="detection radius R (Eq. 3)")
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
            raise ValueError("the map needs 0 < pf < 0.5 < pd < 1 (section 3.1)")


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


def _stable(decay: float, drive: float, what: str) -> None:
    """Eq. 21 integrated with one explicit-Euler step per mission step is stable only while
    decay + drive < 2 (:mod:`companion.maps.diffusion`); beyond, the map grows without bound."""
    if not decay + drive < 2.0:
        raise ValueError(f"{what} = {decay + drive:g} must be < 2, or Eq. 21 diverges")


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

    def check(self) -> None:
        _stable(self.A, self.mu * max(self.B, self.source_value), "A + mu * max(B, source_value)")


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

    def check(self) -> None:
        _stable(self.A, self.release_value + self.mu * self.B, "A + release_value + mu * B")


@dataclass(frozen=True)
class GainParams:
    """Search gain function Eq. 25-28: phase weights (wA, wB, wC, wD, wE)."""

    phase_mid: float = param(0.5, lo=0.0, hi=1.0, doc="cov >= this selects the second row of Eq. 25")
    phase_late: float = param(0.8, lo=0.0, hi=1.0, doc="cov >= this selects the third row")
    early: tuple = param((0.6, 0.1, 0.2, 0.1, 0.0), lo=0.0, hi=1.0, doc="row 1 weights (cov < 50 %)")
    mid: tuple = param((0.4, 0.2, 0.1, 0.4, 0.1), lo=0.0, hi=1.0, doc="row 2; wD is multiplied by (1 + cov)")
    late: tuple = param((0.4, 0.3, 0.0, 0.4, 0.3), lo=0.0, hi=1.0, doc="row 3; wD is multiplied by (1 + cov)")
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
            raise ValueError("phase_mid must not exceed phase_late")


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
    confirm_distance: float = param(10.0, units="m", lo=0.1, hi=100.0, doc="camera confirmation range")
    max_approach_steps: int = param(600, units="steps", lo=1, doc="give up an approach after this")


@dataclass(frozen=True)
class PlannerParams:
    """Path planning: turn limits Eq. 29-32 and improved APF Eq. 33-35."""

    speed: float = param(2.0, units="m/s", lo=0.1, hi=10.0, doc="cruise speed (section 7: 4 kn)")
    step: float = param(1.0, units="s", lo=STEP_RESOLUTION,
                        doc="one step (section 7), a whole number of milliseconds")
    direct_turn: float = param(30.0, units="deg", lo=1.0, hi=180.0, doc="Eq. 29: turn directly up to this")
    azimuth_step: float = param(10.0, units="deg", lo=0.0, hi=180.0, lo_open=True,
                                doc="Eq. 30-31 azimuth step")
    elevation_step: float = param(5.0, units="deg", lo=0.0, hi=90.0, lo_open=True,
                                  doc="Eq. 32 elevation step")
    max_climb: float = param(30.0, units="deg", lo=0.0, hi=90.0, doc="|gamma| <= this or exactly 90")
    k_att: float = param(1.0, lo=0.0, lo_open=True, doc="Eq. 33-34 attraction gain (not in paper)")
    k_rep: float = param(1.0e5, lo=0.0, doc="Eq. 35 repulsion gain (not in paper)")
    rho0: float = param(30.0, units="m", lo=0.0, lo_open=True, doc="Eq. 35 influence distance beyond safety")
    size_exponent: float = param(1.3, lo=0.0, hi=3.0, doc="Eq. 35 obstacle-size factor r^1.3")
    safety_margin: float = param(5.0, units="m", lo=0.0, doc="kept clear of every obstacle surface")
    arrive_distance: float = param(5.0, units="m", lo=0.0, lo_open=True, doc="a goal this close is reached")
    stall_window: int = param(
        30, units="steps", lo=1,
        doc="local-minimum detector: steps without half a step of progress before the escape",
    )


@dataclass(frozen=True)
class MissionParams:
    """What ends a mission."""

    expected_targets: int = param(15, lo=0, hi=MAX_TARGETS,
                                  doc="targets to find (0: search until max_steps)")
    max_steps: int = param(60000, units="steps", lo=1, hi=MAX_MISSION_STEPS,
                           doc="give up after this many steps")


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
    #: where targets are more likely (:mod:`companion.prior`); empty: nowhere in particular
    prior: tuple[PriorRegion, ...] = ()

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

    def problem(self) -> tuple[str, str] | None:
        """``(field, message)`` of the first check across tables that fails, else None.

        The grid and lattice limits (:func:`lattice_problem`); the step (:func:`step_problem`,
        at most ``MAX_STEPS_PER_CELL`` steps a cell, no step longer than the area's smallest
        side); the attraction influence (at most ``MAX_BALL_CELLS`` cells); every length
        outside ``[area]`` at most ``MAX_COORDINATE`` (longer than the area is harmless — the
        default attraction influence is longer than a small area — but a length near the float
        limit overflows; the sonar's range and lattice spacing have their own bounds);
        ``p_min < p0 <`` Eq. 14's ``p_max``.
        """
        a, p = self.area, self.planner
        found = lattice_problem(a.size, a.cell, self.sonar.sample_spacing, self.sonar.range) \
            or step_problem(p.step)
        if found:
            return found
        per_cell = a.cell / self.step_length
        if per_cell > MAX_STEPS_PER_CELL:
            return "[planner] step", (
                f"{p.step:g} s at {p.speed:g} m/s needs {_count(per_cell)} steps to cross one "
                f"{a.cell:g} m cell, more than the limit {_count(MAX_STEPS_PER_CELL)}")
        if self.step_length > min(a.size):
            return "[planner] step", (
                f"{p.step:g} s at {p.speed:g} m/s flies {self.step_length:g} m a step, longer "
                f"than the area's smallest side {min(a.size):g} m")
        influence = _ball(self.attraction.influence / a.cell)
        if influence > MAX_BALL_CELLS:
            return "[attraction] influence", (
                f"{self.attraction.influence:g} m reaches {_count(influence)} cells of {a.cell:g} m, "
                f"more than the limit {_count(MAX_BALL_CELLS)}")
        for section, cls in TABLES.items():
            if section == "area":
                continue
            table = getattr(self, section)
            for f in dataclasses.fields(cls):
                value = getattr(table, f.name)
                if f.metadata.get("units") == "m" and (section, f.name) not in _OWN_BOUNDS \
                        and value > MAX_COORDINATE:
                    return f"[{section}] {f.name}", (
                        f"{value:g} m is longer than the limit {MAX_COORDINATE:g} m")
        pr = self.probability
        p_max = pr.p_max(self.sonar.pd, self.sonar.pf)
        if not pr.p_min < pr.p0 < p_max:
            return "[probability] p0", (
                f"{pr.p0:g} must lie between p_min = {pr.p_min:g} and Eq. 14's p_max = {p_max:.3g}")
        return None


#: Lengths (m) with bounds of their own: the sonar's range, and its lattice spacing (a spacing of
#: a cell or more means one point a cell).
_OWN_BOUNDS = {("sonar", "range"), ("sonar", "sample_spacing")}

