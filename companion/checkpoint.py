"""Checkpoints: the whole search state on disk, so a restarted companion carries on the same search.

A checkpoint holds what the search knows and has done — the searcher (the
perception maps, the suspects, the obstacles learnt, the planner, the
decisions), the mission record so far (steps, confirmed targets, the
counters) and the pose filter — together with a fingerprint of the mission
it belongs to. It is written atomically: to a temporary file in the same
folder, flushed to disk, then renamed over the old one, so a ``kill -9`` at
any moment leaves either the previous checkpoint or the new one, never half
of one.

Policy (:class:`CheckpointPolicy`): with a checkpoint file given, the
companion resumes from it when it exists, belongs to the same mission (the
same mission file contents, whatever ``max_steps``) and strategy, and its
mission has not ended; a checkpoint of a finished mission is set aside and
the search starts afresh; a checkpoint of another mission, or one written by
another version of the companion (whose searcher may lack what this version
reads), is an error (exit 2) rather than silently overwritten. It then writes one every
``every`` search steps and once more when the mission ends or is stopped.

The file is a pickle read back through an unpickler that builds only the
project's own classes (no functions), numpy arrays, ``collections.deque`` and ``Counter`` and filterpy's
Kalman filter (anything else — a crafted file naming ``os.system``, say — is
refused with :class:`CheckpointError`), behind a magic line and a format
version.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import io
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from companion.config import MissionConfig
from companion.estimation.pose_filter import PoseFilter
from companion.executive.executive import MissionRecord
from companion.files import write_whole
from companion.strategies import Searcher

__all__ = ["MAGIC", "CheckpointError", "Checkpoint", "CheckpointPolicy", "fingerprint", "save", "load"]

#: first bytes of every checkpoint file (name and format version)
MAGIC = b"AUVCKPT1\n"

#: what a checkpoint may be built from: the project's modules, numpy's array machinery,
#: collections.deque and Counter, filterpy's Kalman filter (and numpy.linalg.inv, which it keeps)
_ALLOWED = ("companion.", "numpy.", "filterpy.kalman.")
_ALLOWED_NAMES = {("collections", "deque"), ("collections", "Counter"), ("numpy", "ndarray"),
                  ("numpy", "dtype")}


class CheckpointError(ValueError):
    """A checkpoint that cannot be used (unreadable, not a checkpoint, another mission)."""


@dataclass
class Checkpoint:
    """One saved search: the mission it belongs to, the searcher, the record, the pose filter."""

    fingerprint: str
    strategy: str
    searcher: Searcher
    record: MissionRecord
    pose_filter: PoseFilter | None = None

    @property
    def finished(self) -> bool:
        """The mission had ended (done or at its step limit), not merely stopped."""
        return self.record.end in ("done", "max_steps")


@functools.cache
def _code() -> str:
    """A digest of the companion's own source files: the classes a checkpoint is made of."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for f in sorted(root.rglob("*.py")):
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def fingerprint(cfg: MissionConfig, strategy: str) -> str:
    """A digest of the mission (all of it but ``max_steps``), the strategy and the companion's
    code a checkpoint belongs to (a searcher pickled by other code may lack what this code's
    reads: it is not resumed)."""
    cfg = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission, max_steps=0))
    return hashlib.sha256(f"{strategy}\n{cfg!r}\n{_code()}".encode()).hexdigest()[:16]


def save(path: Path, ckpt: Checkpoint) -> None:
    """Write ``ckpt`` to ``path`` whole (:func:`~companion.files.write_whole`)."""

    def write(f: IO[bytes]) -> None:
        f.write(MAGIC)
        pickle.dump(ckpt, f, protocol=pickle.HIGHEST_PROTOCOL)

    write_whole(Path(path), write)


class _Unpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _ALLOWED_NAMES or module.startswith(_ALLOWED):
            found = super().find_class(module, name)
            if isinstance(found, type) or not module.startswith("companion."):
                return found  # of the project's own modules, classes only (never a function)
        raise CheckpointError(f"refers to {module}.{name}, which a checkpoint never holds")


def load(path: Path) -> Checkpoint:
    """The checkpoint in ``path``; :class:`CheckpointError` naming the file when it is not one."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"checkpoint {path}: {exc.strerror or exc}") from exc
    if not data.startswith(MAGIC):
        raise CheckpointError(f"checkpoint {path}: not a checkpoint of this version")
    try:
        ckpt = _Unpickler(io.BytesIO(data[len(MAGIC):])).load()
    except CheckpointError as exc:
        raise CheckpointError(f"checkpoint {path}: {exc}") from None
    except Exception as exc:  # a truncated or corrupt pickle raises any of a dozen types
        raise CheckpointError(f"checkpoint {path}: unreadable ({type(exc).__name__})") from None
    if not isinstance(ckpt, Checkpoint):
        raise CheckpointError(f"checkpoint {path}: holds a {type(ckpt).__name__}, not a checkpoint")
    return ckpt


@dataclass(frozen=True)
class CheckpointPolicy:
    """Where and how often to checkpoint (see the module docstring): ``path``; ``every``: search
    steps between two checkpoints (>= 1)."""

    path: Path
    every: int = 10

    def __post_init__(self) -> None:
        if not (isinstance(self.every, int) and self.every >= 1):
            raise ValueError(f"checkpoint interval must be >= 1 step, got {self.every!r}")

    def resume(self, cfg: MissionConfig, strategy: str) -> Checkpoint | None:
        """The checkpoint to carry on from: None when there is none or its mission had ended;
        :class:`CheckpointError` when it belongs to another mission or cannot be read."""
        if not self.path.exists():
            return None
        ckpt = load(self.path)
        if ckpt.fingerprint != fingerprint(cfg, strategy):
            raise CheckpointError(
                f"checkpoint {self.path}: belongs to another mission or strategy "
                f"({ckpt.strategy}), or to another version of the companion; remove it or give "
                "another --checkpoint")
        return None if ckpt.finished else ckpt
