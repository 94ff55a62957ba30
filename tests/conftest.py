"""One disk cache for the whole test run (every worker and every process the tests start), in a
fresh directory: the run neither reads nor fills the user's own cache.

The byte-code cache goes to a fresh directory too (``PYTHONPYCACHEPREFIX``), written even where
the environment says not to (``PYTHONDONTWRITEBYTECODE``, set on the CI machines): the tests
start a few hundred vehicle and companion processes, and each would otherwise compile the
generated MAVLink dialect and the project's modules afresh (~1 s of CPU a process here)."""

from __future__ import annotations

import os
import shutil
import tempfile

_own: list[str] = []  # the directories this run made (none where the caller gave them)
_no_bytecode: list[str] = []  # PYTHONDONTWRITEBYTECODE as it was, to put back
_MADE = (("COMPANION_CACHE_DIR", "companion-cache-"), ("PYTHONPYCACHEPREFIX", "pycache-"))


def pytest_configure(config) -> None:
    # the controller (xdist's workers, started later, inherit the environment)
    if hasattr(config, "workerinput"):
        return
    for name, prefix in _MADE:
        if name not in os.environ:
            os.environ[name] = tempfile.mkdtemp(prefix=prefix)
            _own.append(name)
    if "PYTHONDONTWRITEBYTECODE" in os.environ:
        _no_bytecode.append(os.environ.pop("PYTHONDONTWRITEBYTECODE"))


def pytest_unconfigure(config) -> None:
    for name in _own:
        shutil.rmtree(os.environ.pop(name), ignore_errors=True)
    _own.clear()
    if _no_bytecode:
        os.environ["PYTHONDONTWRITEBYTECODE"] = _no_bytecode.pop()
