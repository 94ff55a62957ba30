"""Results of slow pure functions kept on disk, so that a process does not work them out again.

A mission's lane layout (:func:`~companion.strategies.layouts.tight_layout`) takes seconds for
a large area; every companion process flying the same area would pay them. :func:`remembered`
keeps such a result as a JSON file named by a hash of the function's source, the versions of
the libraries it uses and its arguments, so a change to the code that computes it (an upgraded
numerical library included) is never answered from an older result.

The directory is ``$COMPANION_CACHE_DIR``, else ``$XDG_CACHE_HOME/companion``, else
``~/.cache/companion`` (the XDG base-directory convention). The cache only saves time: a file
that cannot be read, does not parse or fails the caller's check is worked out afresh and
rewritten; a directory that cannot be written leaves the result unkept. Files are written
whole (a temporary file renamed into place), so processes sharing the directory never read
half a file (:func:`~companion.files.write_whole`).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from importlib.metadata import version
from pathlib import Path
from typing import Any

from companion.files import write_whole

__all__ = ["cache_dir", "remembered"]


def cache_dir() -> Path:
    """The cache directory (see the module docstring); not created here."""
    if explicit := os.environ.get("COMPANION_CACHE_DIR"):
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "companion"


def remembered(kind: str, source: Path, uses: tuple[str, ...], args: tuple,
               compute: Callable[[], Any], valid: Callable[[Any], bool]) -> Any:
    """``compute()``'s JSON-able result for ``args``, read from the cache when a file there
    holds one that ``valid`` accepts, else computed and kept. The file is named by ``kind``
    and a hash of ``source``'s bytes (the module that computes it), the installed versions of
    the distributions ``uses`` names and ``repr(args)``."""
    key = (tuple(version(name) for name in uses), args)
    digest = hashlib.sha256(source.read_bytes() + repr(key).encode()).hexdigest()[:32]
    path = cache_dir() / kind / f"{digest}.json"
    try:
        value = json.loads(path.read_text())
        if valid(value):
            return value
    except (OSError, ValueError, TypeError, KeyError, IndexError):
        pass  # missing, unreadable or malformed: work it out again
    value = compute()
    data = json.dumps(value).encode()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_whole(path, lambda f: f.write(data))
    except OSError:  # a read-only or full disk: the result is simply not kept
        pass
    return value
