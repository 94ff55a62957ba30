"""STATUSTEXT longer than one message: MAVLink 2 chunks out, whole texts back in.

A STATUSTEXT carries at most 50 characters. A longer text goes as several
messages with the same non-zero ``id`` and ``chunk_seq`` 0, 1, ...; the last
chunk is shorter than 50 characters (an empty one follows a text whose length
is a multiple of 50), as the MAVLink common spec and ArduPilot do it.
"""

from __future__ import annotations

from itertools import count
from typing import Any

from companion.dialect import mavlink

__all__ = ["STATUSTEXT_LEN", "send_statustext", "StatusTextAssembler"]

STATUSTEXT_LEN = 50  #: characters per STATUSTEXT chunk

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
        if msg.chunk_seq != len(parts):  # a lost chunk: start again from this one
            parts.clear()
        parts.append(text)
        if len(text) < STATUSTEXT_LEN:
            del self._parts[key]
            return "".join(parts)
        return None
