"""Mission files (TOML): what the vehicle knows before it starts.

A mission file has one section per parameter table of :mod:`companion.config`
plus an optional top-level ``name``. Ground truth (targets, obstacles) lives in
a separate world file read only by the simulator (:mod:`sim_vehicle.world`).
Every problem is reported as one :class:`~companion.params.ConfigError` line
naming the file and the field: a missing or unreadable file, bytes that are
not UTF-8 text, TOML syntax (with its line and column), a value out of its
range, and the checks across tables of :meth:`MissionConfig.problem` (the
memory limits among them), all before anything is built from the file.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from companion.config import TABLES, MissionConfig
from companion.params import ConfigError, from_mapping

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["read_toml", "load_mission", "mission_from_dict"]


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file, turning I/O and syntax problems into a ConfigError."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(str(p), "", "no such file") from None
    except OSError as exc:
        raise ConfigError(str(p), "", f"cannot read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(str(p), "", f"not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at "
                                      f"offset {exc.start}): a TOML file is text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(p), "", f"not valid TOML: {exc}") from None


def mission_from_dict(data: dict[str, Any], source: str = "mission") -> MissionConfig:
    """Build a MissionConfig from parsed TOML; unknown sections are errors."""
    data = dict(data)
    name = data.pop("name", Path(source).stem)
    if not isinstance(name, str):
        raise ConfigError(source, "name", f"must be a string, got {name!r}")
    unknown = sorted(set(data) - set(TABLES))
    if unknown:
        raise ConfigError(source, f"[{unknown[0]}]", f"unknown section (known: {', '.join(TABLES)})")
    tables: dict[str, Any] = {}
    for key, cls in TABLES.items():
        section = data.get(key, {})
        if not isinstance(section, dict):
            raise ConfigError(source, f"[{key}]", "must be a table")
        tables[key] = from_mapping(cls, section, f"{source} [{key}]")
    cfg = MissionConfig(name=name, **tables)
    problem = cfg.problem()
    if problem is not None:
        raise ConfigError(source, *problem)
    return cfg


def load_mission(path: str | Path) -> MissionConfig:
    """Read and validate a mission file."""
    return mission_from_dict(read_toml(path), str(path))
