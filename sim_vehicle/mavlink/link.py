"""Transport: one pymavlink connection shared by the components of this process.

Each component (autopilot, sensors) gets its own encoder
(:meth:`Link.encoder`) with its own component id and sequence numbers, writing
to the same connection. :meth:`Link.poll` waits (at most ``timeout`` s of wall
time) for incoming data and returns every message decoded.
"""

from __future__ import annotations

from typing import Any

from companion.dialect import connect, mavlink
from companion.link.signing import sign
from companion.link.transport import drain

__all__ = ["Link", "send_statustext", "STATUSTEXT_LEN"]

STATUSTEXT_LEN = 50  #: characters per STATUSTEXT chunk


class Link:
    """A pymavlink connection (``url``: any connection string) for system ``sysid``.

    ``signing_key``: sign every encoder's messages and accept only messages
    signed with it (:mod:`companion.link.signing`; None: no signing).
    """

    def __init__(self, url: str, sysid: int, component: int, signing_key: bytes | None = None) -> None:
        self.url = url
        self.sysid = sysid
        self.signing_key = signing_key
        self.conn = connect(url, source_system=sysid, source_component=component)
        if signing_key is not None:
            sign(self.conn.mav, signing_key)

    def encoder(self, component: int) -> mavlink.MAVLink:
        """An encoder sending as ``component`` of this system over this connection."""
        enc = mavlink.MAVLink(self.conn, srcSystem=self.sysid, srcComponent=component)
        if self.signing_key is not None:
            sign(enc, self.signing_key)
        return enc

    def poll(self, timeout: float) -> list[Any]:
        """Messages received within ``timeout`` s (returns as soon as something arrived)."""
        return drain(self.conn, timeout)

    def close(self) -> None:
        self.conn.close()


_chunk_ids = iter(range(1, 1 << 62))


def send_statustext(enc: mavlink.MAVLink, severity: int, text: str) -> None:
    """STATUSTEXT, split into MAVLink 2 chunks (same ``id``, rising ``chunk_seq``) when long."""
    data = text.encode("ascii", "replace")
    chunks = [data[i:i + STATUSTEXT_LEN] for i in range(0, len(data), STATUSTEXT_LEN)] or [b""]
    ident = 0 if len(chunks) == 1 else next(_chunk_ids) % 65535 + 1
    for seq, chunk in enumerate(chunks):
        enc.statustext_send(severity, chunk, id=ident, chunk_seq=seq)
    if len(data) % STATUSTEXT_LEN == 0 and len(chunks) > 1:
        enc.statustext_send(severity, b"", id=ident, chunk_seq=len(chunks))
