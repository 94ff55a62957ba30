"""What the simulated world and vehicle really are, apart from what the companion believes.

The companion's mission file is its *belief*: the sonar model its maps assume,
the speed and turn limits its planner plans with, the camera range it
approaches to. The simulator needs the *truth*: how the simulated sonar,
vehicle and camera really behave. Keeping the two apart is what lets a user
ask what happens when, say, the sonar's real detection probability is 0.7
while the mission assumes 0.9.

The truth comes, field by field, from (last wins):

1. the mission's value of the same quantity (so a world file that says
   nothing simulates exactly what the mission believes);
2. the world file's ``[sonar]``, ``[motion]`` and ``[camera]`` tables;
3. the vehicle's own parameters (``SIM_*``, set over MAVLink at run time,
   :mod:`sim_vehicle.mavlink.params`).

Each table is a parameter table in the sense of :mod:`companion.params`
(units, range, description; a bad value is one line naming the file and the
field).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from companion.config import AreaParams, MissionConfig, lattice_problem, step_problem
from companion.params import ConfigError, from_mapping, param

__all__ = ["SonarTruth", "MotionTruth", "CameraTruth", "Truth", "TRUTH_TABLES", "check_truth_tables"]


@dataclass(frozen=True)
class SonarTruth:
    """The simulated sonar (Eq. 3, 7-8): range, detection and false-contact rates, noise.

    ``cell`` and ``sample_spacing`` say what "a cell in view" means to the
    false-contact model (:mod:`sim_vehicle.sonar`): each cell of side ``cell``
    with a lattice point (spacing ``sample_spacing``) within range yields a
    false contact with probability ``pf``.
    """

    range: float = param(100.0, units="m", lo=0.0, lo_open=True, doc="detection radius R (Eq. 3)")
    pd: float = param(0.9, lo=0.0, hi=1.0, doc="probability a target in range is reported (Eq. 7)")
    pf: float = param(0.1, lo=0.0, hi=1.0, doc="false-contact probability per cell in view (Eq. 8)")
    cell: float = param(100.0, units="m", lo=0.0, lo_open=True, doc="cell of the false-contact model")
    sample_spacing: float = param(25.0, units="m", lo=0.0, lo_open=True,
                                  doc="lattice spacing that decides which cells are in view")
    position_sigma: float = param(2.0, units="m", lo=0.0, doc="1-sigma contact position noise per axis")
    radius_sigma: float = param(1.0, units="m", lo=0.0, doc="1-sigma obstacle radius noise")


@dataclass(frozen=True)
class MotionTruth:
    """The simulated vehicle's motion limits (Eq. 2, 29-32): speed, turn and climb.

    ``step`` is the physics step and the scan period (s); the companion and
    the vehicle must agree on it (one scan per step), so it defaults to the
    mission's ``[planner] step`` like everything else.
    """

    speed: float = param(2.0, units="m/s", lo=0.0, lo_open=True, doc="top speed through the water")
    step: float = param(1.0, units="s", lo=0.0, lo_open=True, doc="physics step = scan period")
    direct_turn: float = param(30.0, units="deg", lo=0.0, hi=180.0,
                               doc="largest direct turn per step (sets the yaw-rate limit)")
    azimuth_step: float = param(10.0, units="deg", lo=0.0, lo_open=True,
                                doc="least azimuth turn per step the vehicle can make")
    max_climb: float = param(30.0, units="deg", lo=0.0, hi=90.0, doc="largest climb angle (or vertical)")


@dataclass(frozen=True)
class CameraTruth:
    """The simulated close-range camera (section 7): it sees a target within ``range``."""

    range: float = param(10.0, units="m", lo=0.0, lo_open=True, doc="camera confirmation range")


#: World-file table name -> truth table.
TRUTH_TABLES: dict[str, type] = {"sonar": SonarTruth, "motion": MotionTruth, "camera": CameraTruth}


def _from_mission(mission: MissionConfig) -> dict[str, dict[str, Any]]:
    """Each truth table's values as the mission believes them (the defaults of the truth)."""
    s, p = mission.sonar, mission.planner
    return {
        "sonar": {"range": s.range, "pd": s.pd, "pf": s.pf, "cell": mission.area.cell,
                  "sample_spacing": s.sample_spacing, "position_sigma": s.position_sigma,
                  "radius_sigma": s.radius_sigma},
        "motion": {"speed": p.speed, "step": p.step, "direct_turn": p.direct_turn,
                   "azimuth_step": p.azimuth_step, "max_climb": p.max_climb},
        "camera": {"range": mission.suspect.confirm_distance},
    }


def check_truth_tables(data: Mapping[str, Any], where: str) -> tuple[tuple[str, tuple], ...]:
    """Validate a world file's ``[sonar]``/``[motion]``/``[camera]`` tables (names, types, ranges).

    Returns them as a hashable ``((table, ((field, value), ...)), ...)`` of the
    fields the file sets; the rest is the mission's (:meth:`Truth.of`).
    """
    out = []
    for name, cls in TRUTH_TABLES.items():
        if name not in data:
            continue
        table = data[name]
        if not isinstance(table, dict):
            raise ConfigError(where, f"[{name}]", "must be a table")
        from_mapping(cls, table, f"{where} [{name}]")  # every given field checked alone
        out.append((name, tuple(sorted((k, float(v)) for k, v in table.items()))))
    return tuple(out)


@dataclass(frozen=True)
class Truth:
    """The simulated sonar, motion and camera (see the module docstring)."""

    sonar: SonarTruth = dataclasses.field(default_factory=SonarTruth)
    motion: MotionTruth = dataclasses.field(default_factory=MotionTruth)
    camera: CameraTruth = dataclasses.field(default_factory=CameraTruth)

    @classmethod
    def of(cls, mission: MissionConfig, overrides: tuple[tuple[str, tuple], ...] = (),
           where: str = "world") -> Truth:
        """The truth of a mission in a world: the mission's values, then the world's ``overrides``.

        ``overrides`` is what :func:`check_truth_tables` returned for the world file.
        """
        values = _from_mission(mission)
        for name, items in overrides:
            values[name].update(dict(items))
        tables: dict[str, Any] = {
            name: from_mapping(TRUTH_TABLES[name], values[name], f"{where} [{name}]")
            for name in TRUTH_TABLES
        }
        truth = cls(**tables)
        truth.sonar_area(mission.area, where)  # the false-contact cell must tile the area
        sonar = truth.sonar
        problem = lattice_problem(mission.area.size, sonar.cell, sonar.sample_spacing, sonar.range,
                                  ("[sonar] cell", "[sonar] sample_spacing", "[sonar] range")) \
            or step_problem(truth.motion.step, "[motion] step")
        if problem is not None:
            raise ConfigError(where, *problem)
        return truth

    def sonar_area(self, area: AreaParams, where: str = "world") -> AreaParams:
        """``area`` cut into the sonar's false-contact cells (ConfigError if they do not tile it)."""
        cut = dataclasses.replace(area, cell=self.sonar.cell)
        try:
            cut.check()
        except ValueError as exc:
            raise ConfigError(where, "[sonar] cell", str(exc)) from None
        return cut
