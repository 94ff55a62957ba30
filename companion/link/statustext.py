"""STATUSTEXT longer than one message: MAVLink 2 chunks out, whole texts back in.

A STATUSTEXT carries at most 50 characters. A longer text goes as several
messages with the same non-zero ``id`` and ``chunk_seq`` 0, 1, ...; the last
chunk is shorter than 50 characters (an empty one follows a text whose length
is a multiple of 50), as the MAVLink common spec and ArduPilot do it.
At most :data:`MAX_PARTIAL` chunked texts are put together at once (a
sender that starts texts and never ends them cannot fill the memory).

:class:`Rejections` is how both processes tell what they refused to act on:
counted per reason, told once per interval.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from itertools import count
from typing import Any

from companion.dialect import mavlink

__all__ = ["MAX_PARTIAL", "REPORT_INTERVAL", "Rejections", "STATUSTEXT_LEN", "send_statustext",
           "StatusTextAssembler"]

STATUSTEXT_LEN = 50  #: characters per STATUSTEXT chunk
MAX_PARTIAL = 16  #: chunked texts put together at once; one more drops the oldest

_chunk_ids = count(1)


def send_statustext(enc: mavlink.MAVLink, severity: int, text: str) -> None:
    """STATUSTEXT, split into MAVLink 2 chunks (same ``id``, rising ``chunk_seq``) when long."""
    data = text.encode("ascii", "replace")
    chunks = [data[i:i + STATUSTEXT_LEN] for i in range(0, len(data), STATUSTEXT_LEN)] or [b""]
    ident = 0 if len(chunks) == 1 else next(_chunk_ids) % 65535 + 1
    for seq, chunk in enumerate(chunks):
        enc.statustext_send(severity, chunk, id=ident, chunk_seq=seq)
    if len(data) % STATUSTEXT_LEN == 0 and len(chunks) > 1:
        enc.statustext_send(severity, b"", id=ident, chunk_seq=len(chunks))


class StatusTextAssembler:
    """``add(msg)`` for each STATUSTEXT; returns the whole text once it is complete, else None."""

    def __init__(self) -> None:
        self._parts: dict[tuple[int, int, int], list[str]] = {}

    def add(self, msg: Any) -> str | None:
        text = str(msg.text)
        ident = int(getattr(msg, "id", 0) or 0)
        if ident == 0:
            return text
        key = (msg.get_srcSystem(), msg.get_srcComponent(), ident)
        parts = self._parts.setdefault(key, [])
        if len(self._parts) > MAX_PARTIAL:
            del self._parts[next(iter(self._parts))]
        if msg.chunk_seq != len(parts):  # a lost chunk: start again from this one
            parts.clear()
        parts.append(text)
        if len(text) < STATUSTEXT_LEN:
            del self._parts[key]
            return "".join(parts)
        return None


#: s: a reason of rejection is told to the peer (STATUSTEXT) and the log at most once in this long
REPORT_INTERVAL = 10.0


class Rejections:
    """Received messages a process dropped, counted per reason and told once per interval.

    ``who`` names the process in what is told; ``tell(text)`` tells it (a
    STATUSTEXT to the peer and a log line; None: only count); ``clock`` is the
    wall clock (s) the interval is measured on. :meth:`drop` counts one
    message under ``reason`` and tells it at once when that reason was not
    told within the last :data:`REPORT_INTERVAL`; otherwise the message is
    counted for the next time :meth:`flush` finds the interval passed. So a
    single bad message is reported as it comes, a flood once per interval
    per reason, and nothing is told while nothing is dropped.
    """

    def __init__(self, who: str, tell: Callable[[str], None] | None = None, *,
                 interval: float = REPORT_INTERVAL,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.who, self.tell, self.interval, self.clock = who, tell, interval, clock
        self.counts: Counter[str] = Counter()
        self._untold: Counter[str] = Counter()
        self._told_at: dict[str, float] = {}
        self._detail: dict[str, str] = {}

    def as_dict(self) -> dict[str, int]:
        """Every reason and how many messages were dropped for it (JSON-able, sorted)."""
        return dict(sorted(self.counts.items()))

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def drop(self, reason: str, detail: str = "", *, quiet: bool = False) -> None:
        """Count one message dropped for ``reason`` (``detail``: what was wrong with it);
        ``quiet``: only count it (nothing wrong with it, it cannot be used yet)."""
        self.counts[reason] += 1
        if quiet:
            return
        self._untold[reason] += 1
        self._detail[reason] = detail
        last = self._told_at.get(reason)
        if last is None or self.clock() - last >= self.interval:
            self._tell(reason)

    def flush(self) -> None:
        """Tell every reason with drops not yet told whose interval has passed."""
        now = self.clock()
        for reason in [r for r in self._untold if now - self._told_at[r] >= self.interval]:
            self._tell(reason)

    def _tell(self, reason: str) -> None:
        n = self._untold.pop(reason)
        self._told_at[reason] = self.clock()
        detail = self._detail.pop(reason, "")
        if self.tell is not None:
            self.tell(f"{self.who}: dropped {n} {reason}" + (f" ({detail})" if detail else ""))
