"""Files written whole: a reader (another process, the next start after a crash) sees the old
file or the new one, never part of one."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO

__all__ = ["write_whole"]


def write_whole(path: Path, write: Callable[[IO[bytes]], object]) -> None:
    """Write ``path`` with ``write(f)`` into a temporary file beside it, flushed to the disk and
    renamed over ``path``; the temporary file is removed whatever happens. OSError (and anything
    ``write`` raises) propagates, ``path`` unchanged."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)
