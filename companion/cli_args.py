"""What the command lines (``companion``, ``sim_vehicle``, ``harness``) share: argument types with
one clear error each, the program name and ``--version``, and a quiet end on a closed stdout.

* :func:`prog_name`: ``python -m companion`` when run as a module, else argparse's own choice
  (the console script's name, e.g. ``auv-companion``).
* :func:`add_version`: ``--version`` prints the program name and the installed package's version
  (from its metadata, looked up only when asked; ``unknown`` in a checkout that is not installed).
* :func:`add_verbosity` and :func:`configure_logging`: ``-q/--quiet`` (warnings only, and no
  progress bar), the default (info: what an operator should know, e.g. a link lost and
  reopened) and ``-v/--verbose`` (debug too), for the project's own loggers (``companion``,
  ``harness``, ``sim_vehicle``; other libraries' stay at warnings), as ``LEVEL: message`` lines
  on stderr.
* :func:`quiet_broken_pipe` wraps a ``main``: when the reader of stdout goes away
  (``python -m companion params | head``) the command stops writing, prints no traceback and
  exits with :data:`BROKEN_PIPE_STATUS` (141 = 128 + SIGPIPE, what a shell reports for a
  program ended by a closed pipe, so ``set -o pipefail`` still sees it). A ``BrokenPipeError``
  from anything else (a TCP link) is not swallowed. (argparse's own ``--help`` and usage output
  ignores a failed write itself: those end quietly with their usual status.)
"""

from __future__ import annotations

import argparse
import functools
import logging
import os
import select
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, ParamSpec

__all__ = ["positive_int", "prog_name", "add_version", "package_version", "quiet_broken_pipe",
           "add_verbosity", "configure_logging", "BROKEN_PIPE_STATUS", "DISTRIBUTION", "ON_EXIT",
           "LOGGERS"]

#: the distribution (pip) name whose metadata gives the version
DISTRIBUTION = "auv-perception-search"
#: exit status after the reader of stdout went away (128 + SIGPIPE)
BROKEN_PIPE_STATUS = 141
#: what the vehicle is told when the companion is stopped mid-search (the first is the default);
#: here, not in :mod:`companion.process`, so ``run --help`` needs none of the run machinery
ON_EXIT = ("hold", "surface", "disarm")
#: the project's loggers, whose level -q/-v set
LOGGERS = ("companion", "harness", "sim_vehicle")

P = ParamSpec("P")


def positive_int(text: str) -> int:
    """A whole number >= 1 (argparse type)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def prog_name(module: str) -> str | None:
    """``python -m MODULE`` when the process was started so, else None (argparse then names the
    program after ``sys.argv[0]``: the console script)."""
    return f"python -m {module}" if Path(sys.argv[0]).name == "__main__.py" else None


def package_version() -> str:
    """The installed distribution's version, or ``unknown`` when it is not installed."""
    from importlib.metadata import PackageNotFoundError, version  # only when --version is asked

    try:
        return version(DISTRIBUTION)
    except PackageNotFoundError:
        return "unknown"


class _VersionAction(argparse.Action):
    """``--version``: like argparse's, but the version is looked up only when asked for."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS,
                 default: Any = argparse.SUPPRESS, help: str | None = None) -> None:
        super().__init__(option_strings, dest, nargs=0, default=default, help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        print(f"{parser.prog} {package_version()}")
        parser.exit()


def add_version(parser: argparse.ArgumentParser) -> None:
    """Give ``parser`` a ``--version`` option."""
    parser.add_argument("--version", action=_VersionAction,
                        help="print the program name and version and exit")


def add_verbosity(parser: argparse.ArgumentParser) -> None:
    """Give ``parser`` ``-v/--verbose`` and ``-q/--quiet`` (one or the other)."""
    g = parser.add_mutually_exclusive_group()
    g.add_argument("-v", "--verbose", action="store_true", help="debug messages too")
    g.add_argument("-q", "--quiet", action="store_true",
                   help="warnings and errors only, and no progress bar")


def configure_logging(args: argparse.Namespace) -> None:
    """Log as ``args`` (of :func:`add_verbosity`, if it has them) ask: -q warnings, default
    info, -v debug."""
    level = logging.DEBUG if getattr(args, "verbose", False) else \
        logging.WARNING if getattr(args, "quiet", False) else logging.INFO
    logging.basicConfig(format="%(levelname)s: %(message)s", level=logging.WARNING)
    for name in LOGGERS:
        logging.getLogger(name).setLevel(level)


def _stdout_reader_gone() -> bool:
    """Whether stdout is a pipe whose reading end is closed (poll reports an error on it)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, ValueError, OSError):
        return False
    poller = select.poll()
    poller.register(fd, select.POLLOUT)
    return any(events & select.POLLERR for _, events in poller.poll(0))


def quiet_broken_pipe(main: Callable[P, int]) -> Callable[P, int]:
    """``main`` that ends quietly with :data:`BROKEN_PIPE_STATUS` when stdout's reader is gone."""

    @functools.wraps(main)
    def guarded(*args: P.args, **kwargs: P.kwargs) -> int:
        try:
            try:
                return main(*args, **kwargs)
            finally:  # also after --help (SystemExit): what is buffered must reach the pipe now
                sys.stdout.flush()
        except BrokenPipeError:
            if not _stdout_reader_gone():
                raise
            # nothing more can be written: point stdout at devnull so the interpreter's own
            # flush at exit does not fail a second time
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            return BROKEN_PIPE_STATUS

    return guarded
