"""Mission files (TOML): what the vehicle knows before it starts.

A mission file has one section per parameter table of :mod:`companion.config`,
an optional top-level ``name`` and optional ``[[prior]]`` regions
(:mod:`companion.prior`). Ground truth (targets, obstacles) lives in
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
from companion.prior import parse_prior

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["read_toml", "load_mission", "mission_from_dict", "MAX_FILE_BYTES"]

#: A mission or world file is at most this long (a world of 1,000 targets and 1,000
#: obstacles takes about 100 kB); a longer one, or a device that never ends, is refused
#: after reading this much.
MAX_FILE_BYTES = 10_000_000


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file, turning I/O, encoding and syntax problems into a ConfigError.

    A syntax error names its line (the parser's "at end of document" becomes the line the
    document's last text is on, where an unclosed array or string began or ran on).
    """
    p = Path(path)
    try:
        with p.open("rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
        if len(data) > MAX_FILE_BYTES:
            raise ConfigError(str(p), "", f"longer than {MAX_FILE_BYTES:,} bytes: not a mission "
                                          "or world file")
        text = data.decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(str(p), "", "no such file") from None
    except OSError as exc:
        raise ConfigError(str(p), "", f"cannot read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(str(p), "", f"not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at "
                                      f"offset {exc.start}): a TOML file is text") from None
    try:
        return tomllib.loads(text)
    except RecursionError:
        raise ConfigError(str(p), "", "not valid TOML: arrays or tables nested too deeply") from None
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc).replace("(at end of document)",
                               f"(at end of document, after line {len(text.rstrip().splitlines())})")
        raise ConfigError(str(p), "", f"not valid TOML: {msg}") from None


def mission_from_dict(data: dict[str, Any], source: str = "mission") -> MissionConfig:
    """Build a MissionConfig from parsed TOML; unknown sections are errors."""
    data = dict(data)
    name = data.pop("name", Path(source).stem)
    prior = parse_prior(data.pop("prior", []), source)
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
    cfg = MissionConfig(name=name, prior=prior, **tables)
    problem = cfg.problem()
    if problem is not None:
        raise ConfigError(source, *problem)
    return cfg


def load_mission(path: str | Path) -> MissionConfig:
    """Read and validate a mission file."""
    return mission_from_dict(read_toml(path), str(path))
