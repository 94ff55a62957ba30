"""Sweeps: one campaign over several mission configurations (``--sweep TABLE.FIELD=V1,V2,...``).

A sweep names a table of the mission file and one of its fields (``sonar.pd``, ``area.cell``:
the tables and fields of the mission-file reference, ``python -m companion params``) and the
values to try, written as JSON values separated by commas: numbers, ``true``/``false``, arrays
(``area.size=[400,400,100],[800,800,800]``). Several sweeps make the cartesian product of their
values, the first sweep varying slowest.

Every configuration is built by the mission loader itself
(:func:`companion.mission.mission_from_dict`) from the file's tables with the swept values
written into them, as if the file said so: a field that does not exist, a value of the wrong type
or out of range, or a combination the checks across tables refuse is that loader's one-line
error, found for every configuration before a trial runs. A configuration is named by its
*assignment*, ``{"sonar.pd": 0.7, ...}`` (``{}`` without a sweep), holding each value as the
loader read it (``1`` for a float field is ``1.0``, arrays are lists), so one configuration has
one name however its values were written.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from companion.config import TABLES, MissionConfig
from companion.mission import mission_from_dict
from companion.params import ConfigError

__all__ = ["Sweep", "parse_sweep", "configurations", "MAX_CONFIGURATIONS"]

#: A campaign runs at most this many configurations (each is built and checked up front).
MAX_CONFIGURATIONS = 10_000


@dataclass(frozen=True)
class Sweep:
    """One ``--sweep``: a mission-file table, one of its fields, the values to try."""

    table: str
    field: str
    values: tuple[Any, ...]

    @property
    def name(self) -> str:
        """``TABLE.FIELD``."""
        return f"{self.table}.{self.field}"


def parse_sweep(text: str) -> Sweep:
    """``TABLE.FIELD=V1,V2,...`` as a :class:`Sweep` (the table and field are checked later, by
    :func:`configurations`); raises ``ValueError`` with a one-line message."""
    name, eq, values = text.partition("=")
    table, dot, field = name.strip().partition(".")
    if not (eq and dot and table and field and values.strip()):
        raise ValueError(f"--sweep {text!r}: expected TABLE.FIELD=V1,V2,... (e.g. sonar.pd=0.7,0.9)")
    if table not in TABLES:
        raise ValueError(f"--sweep {text}: no table [{table}] in a mission file "
                         f"(known: {', '.join(TABLES)})")
    try:
        parsed = json.loads(f"[{values}]")
    except json.JSONDecodeError:
        raise ValueError(f"--sweep {text}: the values must be JSON values separated by commas "
                         "(numbers, true/false, [arrays])") from None
    return Sweep(table, field, tuple(parsed))


def _plain(value: Any) -> Any:
    """A loaded parameter value as JSON has it (tuples as lists)."""
    return [_plain(v) for v in value] if isinstance(value, tuple) else value


def configurations(data: Mapping[str, Any], source: str,
                   sweeps: Sequence[Sweep]) -> list[tuple[dict[str, Any], MissionConfig]]:
    """``(assignment, config)`` of every combination of the sweeps' values (one, ``{}``, without
    a sweep), each built from the parsed mission file ``data`` by the mission loader.

    Raises :class:`ConfigError` (one line: the combination, then the loader's message; without a
    sweep, the loader's own) for the first configuration the loader refuses, a sweep given
    twice, a value given twice, or more than :data:`MAX_CONFIGURATIONS` combinations.
    """
    names = [s.name for s in sweeps]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise ConfigError(f"--sweep {n}", "", "given twice (give all its values in one --sweep)")
    count = math.prod(len(s.values) for s in sweeps)
    if count > MAX_CONFIGURATIONS:
        raise ConfigError("--sweep", "", f"{count:,} configurations, more than the limit "
                                         f"{MAX_CONFIGURATIONS:,}")
    out: list[tuple[dict[str, Any], MissionConfig]] = []
    seen: set[str] = set()
    for combo in itertools.product(*(s.values for s in sweeps)):
        tables = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
        for s, value in zip(sweeps, combo, strict=True):
            section = tables.setdefault(s.table, {})
            if isinstance(section, dict):  # else the loader says the section must be a table
                section[s.field] = value
        label = "--sweep " + " ".join(f"{s.name}={json.dumps(v)}" for s, v in zip(sweeps, combo,
                                                                                  strict=True))
        try:
            cfg = mission_from_dict(tables, source)
        except ConfigError as exc:
            if not sweeps:
                raise  # the mission file's own error
            raise ConfigError(label, "", str(exc)) from None
        assignment = {s.name: _plain(getattr(getattr(cfg, s.table), s.field)) for s in sweeps}
        key = json.dumps(assignment, sort_keys=True)
        if key in seen:
            raise ConfigError(label, "", "the same configuration as an earlier one (a value given "
                                         "twice)")
        seen.add(key)
        out.append((assignment, cfg))
    return out
