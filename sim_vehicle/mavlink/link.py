"""Transport: pymavlink connections shared by the components of this process.

Each component (autopilot, sensors) gets its own encoder
(:meth:`Link.encoder`) with its own component id and sequence numbers, writing
to its link, or through a :class:`DelayedWriter` that holds the frames back
on a :class:`~.delay.DelayLine`. :meth:`Link.poll` waits (at most ``timeout``
s of wall time) for incoming data and returns every message decoded;
:func:`poll_links` does the same for several links at once.

**Frames go out in bursts.** What the components send between two looks at
the link (a step's telemetry, its scan and contacts) is packed into as few
writes as will carry it, each at most the companion transport's
``BURST_BYTES`` (one UDP datagram within the usual 1500-byte MTU, never
fragmented), and written when the link is next polled (:meth:`Link.flush`,
before any wait) or closed. A MAVLink
receiver reads a datagram as a byte stream of frames (pymavlink, MAVProxy,
ArduPilot, QGroundControl do), so nothing changes for it but the number of
datagrams: in lockstep one or two a step instead of one per message, and the
companion is woken once a step instead of once per message.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from companion.dialect import connect, mavlink
from companion.link.signing import sign
from companion.link.transport import BURST_BYTES, drain, wait_readable
from sim_vehicle.mavlink.delay import DelayLine

__all__ = ["Link", "DelayedWriter", "poll_links"]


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
        self._burst = bytearray()

    def encoder(self, component: int, out: Any = None) -> mavlink.MAVLink:
        """An encoder sending as ``component`` of this system over this link, or through
        ``out`` (a file-like object with ``write``, e.g. a :class:`DelayedWriter`)."""
        enc = mavlink.MAVLink(self if out is None else out, srcSystem=self.sysid,
                              srcComponent=component)
        if self.signing_key is not None:
            sign(enc, self.signing_key)
        return enc

    def write(self, frame: bytes) -> None:
        """Send one packed frame as it is, with the burst (see the module docstring)."""
        if len(self._burst) + len(frame) > BURST_BYTES:
            self.flush()
        self._burst += frame

    def flush(self) -> None:
        """Write the frames of the burst so far."""
        if self._burst:
            self.conn.write(bytes(self._burst))
            self._burst.clear()

    def poll(self, timeout: float) -> list[Any]:
        """Messages received within ``timeout`` s (returns as soon as something arrived); the
        burst sent so far is written first."""
        return [m for _, m in poll_links([self], timeout)]

    def close(self) -> None:
        self.flush()
        self.conn.close()


def poll_links(links: Sequence[Link], timeout: float, spin: float = 0.0) -> list[tuple[int, Any]]:
    """(link index, message) for everything received on ``links`` within ``timeout`` wall s
    (returns as soon as something arrived on any of them; the first ``spin`` s looking
    without sleeping: :func:`~companion.link.transport.wait_readable`); each link's burst so
    far is written first."""
    for link in links:
        link.flush()
    if timeout > 0:
        wait_readable([fd for link in links if (fd := getattr(link.conn, "fd", None)) is not None],
                      timeout, spin)
    return [(i, m) for i, link in enumerate(links) for m in drain(link.conn)]


class DelayedWriter:
    """The file an encoder writes to when its frames are delayed: each frame goes onto
    ``line`` (stamped with ``clock()``) and reaches ``link`` at :meth:`flush` once due;
    while the line holds nothing and has no delay set, frames go straight out.

    ``clock`` is in the line's seconds; ``rate`` is how many of them pass per wall second.
    """

    def __init__(self, link: Link, line: DelayLine, clock: Callable[[], float],
                 rate: float = 1.0) -> None:
        self.link = link
        self.line = line
        self.clock = clock
        self.rate = rate

    def write(self, buf: bytes) -> None:
        if self.line.holding:
            self.line.push(bytes(buf), self.clock())
        else:
            self.link.write(buf)

    def flush(self) -> None:
        """Send every frame that is due."""
        if self.line.next_due is None:  # nothing held (most ticks)
            return
        for frame in self.line.due(self.clock()):
            self.link.write(frame)

    def wall_to_next(self) -> float | None:
        """Wall seconds until the next held frame is due (None when nothing is held)."""
        due = self.line.next_due
        return None if due is None else max(0.0, (due - self.clock()) / self.rate)
