"""One disk cache for the whole test run (every worker and every process the tests start), in a
fresh directory: the run neither reads nor fills the user's own cache."""

from __future__ import annotations

import os
import shutil
import tempfile

_own: str | None = None  # the directory this run made (none when the caller gave one)


def pytest_configure(config) -> None:
    # the controller (xdist's workers, started later, inherit the environment)
    global _own
    if not hasattr(config, "workerinput") and "COMPANION_CACHE_DIR" not in os.environ:
        os.environ["COMPANION_CACHE_DIR"] = _own = tempfile.mkdtemp(prefix="companion-cache-")


def pytest_unconfigure(config) -> None:
    if _own is not None:
        shutil.rmtree(_own, ignore_errors=True)
        os.environ.pop("COMPANION_CACHE_DIR", None)
