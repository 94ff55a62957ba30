"""Parameter tables: one frozen dataclass per subsystem, validated where declared.

Following ArduPilot's parameter tables and MOOS-IvP's behaviour parameters,
every tunable constant of the method is declared once, in the module that uses
it, as a dataclass field made with :func:`param`, carrying its units, its valid
range and a one-line description. From those declarations:

* :func:`from_mapping` builds a table from a mission-file section and rejects a
  bad value with a :class:`ConfigError` that names the file and the field
  (never a traceback, never a silent clamp);
* :func:`describe` lists the table for the mission-file reference and the CLI.

The default of every field is the paper's value where the paper gives one.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, TypeVar

__all__ = ["ConfigError", "param", "from_mapping", "describe", "validate"]

T = TypeVar("T")


class ConfigError(ValueError):
    """A mission/world file or a parameter value is unusable.

    ``str(err)`` is a single line naming the source and the field, e.g.
    ``missions/x.toml: [sonar] pd: must be in [0, 1], got 1.5``.
    """

    def __init__(self, source: str, field: str, message: str) -> None:
        self.source = source
        self.field = field
        self.message = message
        super().__init__(f"{source}: {field}: {message}" if field else f"{source}: {message}")


def param(
    default: Any,
    *,
    units: str = "",
    lo: float | None = None,
    hi: float | None = None,
    doc: str = "",
    lo_open: bool = False,
) -> Any:
    """Declare one parameter (a dataclass field) with units, range and description.

    ``lo``/``hi`` are inclusive bounds unless ``lo_open`` (then ``value > lo``).
    Sequence defaults (tuples) are checked element-wise.
    """
    meta = {"units": units, "lo": lo, "hi": hi, "doc": doc, "lo_open": lo_open}
    return dataclasses.field(default=default, metadata=meta)


def _check_number(value: Any, f: dataclasses.Field, where: str) -> float | int | bool:
    kind = type(f.default)
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(where, f.name, f"must be true or false, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(where, f.name, f"must be a number, got {value!r}")
    if kind is int and not isinstance(value, int):
        raise ConfigError(where, f.name, f"must be a whole number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(where, f.name, f"must be finite, got {value!r}")
    lo, hi = f.metadata.get("lo"), f.metadata.get("hi")
    if lo is not None and (value <= lo if f.metadata.get("lo_open") else value < lo):
        op = ">" if f.metadata.get("lo_open") else ">="
        raise ConfigError(where, f.name, f"must be {op} {lo}, got {value!r}")
    if hi is not None and value > hi:
        raise ConfigError(where, f.name, f"must be <= {hi}, got {value!r}")
    return float(value) if kind is float else value


def _check(value: Any, f: dataclasses.Field, where: str) -> Any:
    if isinstance(f.default, str):
        if not isinstance(value, str):
            raise ConfigError(where, f.name, f"must be a string, got {value!r}")
        return value
    if isinstance(f.default, tuple):
        if not isinstance(value, (list, tuple)) or len(value) != len(f.default):
            raise ConfigError(where, f.name, f"must be a list of {len(f.default)}, got {value!r}")
        inner = dataclasses.field(default=f.default[0], metadata=f.metadata)
        inner.name = f.name
        return tuple(_check_number(v, inner, where) for v in value)
    return _check_number(value, f, where)


def from_mapping(cls: type[T], data: Mapping[str, Any] | None, where: str) -> T:
    """Build the parameter table ``cls`` from ``data``; unknown keys are errors."""
    data = dict(data or {})
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(where, unknown[0], f"unknown parameter (known: {', '.join(fields)})")
    values = {name: _check(v, fields[name], where) for name, v in data.items()}
    obj = cls(**values)
    post = getattr(obj, "check", None)
    if post is not None:
        try:
            post()
        except ValueError as exc:
            raise ConfigError(where, "", str(exc)) from None
    return obj


def validate(obj: Any, where: str = "parameters") -> Any:
    """Re-check every field of an already built table (e.g. built in code)."""
    return from_mapping(type(obj), dataclasses.asdict(obj), where)


def describe(cls: type) -> list[tuple[str, Any, str, str, str]]:
    """Rows ``(name, default, units, range, description)`` of a parameter table."""
    rows = []
    for f in dataclasses.fields(cls):
        lo, hi = f.metadata.get("lo"), f.metadata.get("hi")
        left = "(" if f.metadata.get("lo_open") else "["
        rng = "" if lo is None and hi is None else \
            f"{left}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}" \
            f"{']' if hi is not None else ')'}"
        rows.append((f.name, f.default, f.metadata.get("units", ""), rng, f.metadata.get("doc", "")))
    return rows
