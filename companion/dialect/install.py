"""Make pymavlink's own tools (mavlogdump, MAVExplorer, MAVProxy) decode the project's messages.

pymavlink finds a dialect by module name: ``--dialect NAME`` (mavlogdump,
MAVProxy) or the ``MAVLINK_DIALECT`` environment variable (every tool; read
when ``pymavlink.mavutil`` is first imported) makes it import
``pymavlink.dialects.v20.NAME``. Without our module there, a tool decodes
the common and ArduPilot messages but shows ours as ``UNKNOWN_44000`` and on.

``python -m companion.dialect.install`` copies the committed module and its
XML into the ``dialects/v20`` folder of the pymavlink that this Python
imports (``--target DIR``: another folder, e.g. another environment's), after
which::

    mavlogdump.py --dialect auv_search flight.tlog
    mavproxy.py --dialect auv_search --master udpin:0.0.0.0:14550
    MAVLINK_DIALECT=auv_search MAVExplorer.py flight.tlog

The XML goes beside the module so that mavgen-based tools find the
definition too (it includes ``ardupilotmega.xml``, which is in that folder).
Installing again overwrites both files; removing them undoes it.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import pymavlink

from companion.dialect import DIALECT_NAME
from companion.dialect.generate import MODULE, XML

__all__ = ["DEFAULT_TARGET", "install", "main"]

#: where pymavlink looks for MAVLink 2 dialect modules
DEFAULT_TARGET = Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"


def install(target: Path = DEFAULT_TARGET) -> list[Path]:
    """Copy the dialect module and XML into ``target`` (an existing folder); the files written.

    Raises ``ValueError`` when ``target`` is not a folder or cannot be written.
    """
    target = Path(target)
    if not target.is_dir():
        raise ValueError(f"{target}: not a folder (pymavlink's dialects/v20 is {DEFAULT_TARGET})")
    out = []
    for src in (MODULE, XML):
        dst = target / f"{DIALECT_NAME}{src.suffix}"
        try:
            shutil.copyfile(src, dst)
        except OSError as exc:
            raise ValueError(f"cannot write {dst}: {exc.strerror or exc}") from exc
        out.append(dst)
    return out


def main(argv: list[str] | None = None) -> int:
    """Command line: install, print where, exit status (2 with one ``error:`` line)."""
    p = argparse.ArgumentParser(
        prog="python -m companion.dialect.install",
        description="Install the auv_search dialect where pymavlink's tools find it "
                    "(then: mavlogdump.py --dialect auv_search LOG).")
    p.add_argument("--target", type=Path, default=DEFAULT_TARGET,
                   help=f"folder to install into (default: {DEFAULT_TARGET})")
    args = p.parse_args(argv)
    try:
        written = install(args.target)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for path in written:
        print(f"wrote {path}")
    print(f"decode with: mavlogdump.py --dialect {DIALECT_NAME} LOG.tlog "
          f"(or MAVLINK_DIALECT={DIALECT_NAME} for any pymavlink tool)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
