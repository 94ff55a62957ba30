"""The latest message of each type, with the vehicle time it refers to.

Messages that carry ``time_boot_ms`` are stamped with it; the others
(HEARTBEAT, COMMAND_ACK, STATUSTEXT, ...) with the latest vehicle time seen on
the link so far, which is when they arrived in vehicle terms. :attr:`now` is
that latest vehicle time: the companion's clock (see :mod:`companion.process`).
Only messages from ``system`` are kept (None: from anyone).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["Stamped", "MessageCache"]


@dataclass(frozen=True)
class Stamped:
    """A message and the vehicle time (ms since boot) it is stamped with."""

    msg: Any
    time_ms: int


class MessageCache:
    """``cache.update(msg)`` for every message; ``cache.latest("LOCAL_POSITION_NED")``."""

    def __init__(self, system: int | None = None) -> None:
        self.system = system
        self.now_ms: int | None = None
        self._latest: dict[str, Stamped] = {}

    @property
    def now(self) -> float | None:
        """Latest vehicle time seen (s), None before any timestamped message."""
        return None if self.now_ms is None else self.now_ms / 1000.0

    def update(self, msg: Any) -> None:
        """Keep ``msg`` as the latest of its type (when it is from :attr:`system`)."""
        if self.system is not None and msg.get_srcSystem() != self.system:
            return
        t = getattr(msg, "time_boot_ms", None)
        if t is not None and (self.now_ms is None or t > self.now_ms):
            self.now_ms = int(t)
        stamp = int(t) if t is not None else (self.now_ms or 0)
        self._latest[msg.get_type()] = Stamped(msg, stamp)

    def restart(self) -> None:
        """Forget the clock and every message: the vehicle rebooted and its time starts again."""
        self.now_ms = None
        self._latest.clear()

    def latest(self, kind: str) -> Stamped | None:
        """The latest message of type ``kind`` (e.g. ``"ATTITUDE"``) with its stamp, or None."""
        return self._latest.get(kind)

    def age(self, kind: str) -> float | None:
        """Vehicle seconds since the latest ``kind`` (None if never seen)."""
        s = self._latest.get(kind)
        if s is None or self.now_ms is None:
            return None
        return (self.now_ms - s.time_ms) / 1000.0
