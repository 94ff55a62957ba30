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

__all__ = ["Link"]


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
