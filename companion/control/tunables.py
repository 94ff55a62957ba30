"""The companion's own MAVLink parameters: the mission tunables a ground station may change mid-mission.

Only values the searcher reads afresh at every step are offered, so a new
value simply applies from the next step and nothing built from the old one
is left inconsistent:

* the gain function's phase weights and phase thresholds (``[gain] early``,
  ``mid``, ``late``, ``phase_mid``, ``phase_late``) and its end and stall
  thresholds (``done_uncertainty``, ``stall_uncertainty``): read by the
  strategy and :class:`~companion.decision.gain.SearchGain` at each decision;
* the camera confirmation range and the approach limit (``[suspect]
  confirm_distance``, ``max_approach_steps``): read by the searcher and the
  suspect tracker at each step;
* the watchdog (vehicle s without scan or position before holding): read by
  the executive at each wait.

Speeds, the step, the grid and the sonar model are *not* offered: the planner,
the maps and the sonar lattice are built from them once.

A set is checked exactly as a mission file is (:func:`companion.params.validate`:
the field's ``lo``/``hi``, the table's own cross-field check such as
``phase_mid <= phase_late``, and the mission's cross-table
:meth:`~companion.config.MissionConfig.problem`); a bad value raises
:class:`~companion.params.ConfigError` and returns nothing new. A good one
gives a new :class:`Tuning` (``dataclasses.replace``); :func:`retune` hands its
mission to the searcher's components.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from companion.config import MissionConfig
from companion.params import ConfigError, param, validate
from companion.strategies import Searcher

__all__ = ["LiveParams", "Tunable", "Tuning", "TUNABLES", "BY_NAME", "retune"]


@dataclass(frozen=True)
class LiveParams:
    """Tunables of the companion process itself (not of the mission file)."""

    watchdog: float = param(3.0, units="s", lo=0.0, hi=600.0, lo_open=True,
                            doc="vehicle s without scan or position before holding")


@dataclass(frozen=True)
class Tunable:
    """One MAVLink parameter: ``name`` (<= 16 characters) is ``table.field[index]``."""

    name: str
    table: str
    field: str
    index: int | None = None


@dataclass(frozen=True)
class Tuning:
    """The values the parameters show: the mission as flown and the process's own."""

    cfg: MissionConfig
    live: LiveParams

    def _table(self, t: Tunable) -> Any:
        return self.live if t.table == "live" else getattr(self.cfg, t.table)

    def value(self, t: Tunable) -> float:
        v = getattr(self._table(t), t.field)
        return float(v if t.index is None else v[t.index])

    def with_value(self, t: Tunable, value: float) -> Tuning:
        """This tuning with ``t`` = ``value``; :class:`ConfigError` (naming the parameter) when the
        mission would not accept it."""
        table = self._table(t)
        old = getattr(table, t.field)
        if isinstance(old, int) and not isinstance(old, bool):
            if not (math.isfinite(value) and value == int(value)):
                raise ConfigError(t.name, "", f"must be a whole number, got {value!r}")
            new: object = int(value)
        else:
            new = float(value)
        if t.index is not None:
            new = tuple(new if i == t.index else v for i, v in enumerate(old))
        try:
            changed = validate(dataclasses.replace(table, **{t.field: new}), f"[{t.table}]")
        except ConfigError as exc:
            raise ConfigError(t.name, "", exc.message) from None
        if t.table == "live":
            return dataclasses.replace(self, live=changed)
        cfg = dataclasses.replace(self.cfg, **{t.table: changed})
        problem = cfg.problem()
        if problem is not None:
            raise ConfigError(t.name, "", problem[1])
        return dataclasses.replace(self, cfg=cfg)


def _rows() -> tuple[Tunable, ...]:
    rows = [Tunable(f"AUV_{row.upper()}_W{i + 1}", "gain", row, i)
            for row in ("early", "mid", "late") for i in range(5)]
    rows += [Tunable("AUV_PHASE_MID", "gain", "phase_mid"),
             Tunable("AUV_PHASE_LATE", "gain", "phase_late"),
             Tunable("AUV_DONE_UNC", "gain", "done_uncertainty"),
             Tunable("AUV_STALL_UNC", "gain", "stall_uncertainty"),
             Tunable("AUV_CONFIRM_DIST", "suspect", "confirm_distance"),
             Tunable("AUV_APPROACH_MAX", "suspect", "max_approach_steps"),
             Tunable("AUV_WATCHDOG", "live", "watchdog")]
    return tuple(rows)


#: every parameter, in PARAM_VALUE index order
TUNABLES = _rows()
BY_NAME = {t.name: t for t in TUNABLES}


def retune(searcher: Searcher, cfg: MissionConfig) -> None:
    """Hand the mission ``cfg`` to ``searcher``'s components that read the tunables each step."""
    searcher.cfg = cfg
    searcher.tracker.params = cfg.suspect
    gain = getattr(searcher, "gain", None)  # the strategies with a gain function
    if gain is not None:
        gain.params = cfg.gain
