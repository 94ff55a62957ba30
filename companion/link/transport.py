"""Transport: one pymavlink connection, every packet in and out written to a ``.tlog``.

:class:`Transport` opens the connection through :func:`companion.dialect.connect`
(MAVLink 2, our dialect), sends through its encoder (``transport.mav``) and
receives with :meth:`Transport.pump`, which hands each decoded message to the
registered listeners (the cache, the process) before returning them.

The ``.tlog`` is the standard telemetry-log format that ``mavlogdump.py``,
MAVExplorer and MAVProxy read: per packet an 8-byte big-endian timestamp in
microseconds, then the raw MAVLink packet. The timestamp is the companion's
wall clock (unix time), as MAVProxy writes it; the vehicle's time is inside
each message (``time_boot_ms``). Both directions are logged, in the order
they were sent or received.

The waits here are wall-clock: they bound how long a dead link can block. All
protocol timing (steps, the watchdog, heartbeats) uses vehicle time and lives
in :mod:`companion.process`.
"""

from __future__ import annotations

import select
import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

from companion.dialect import connect, mavlink
from companion.link.errors import LinkTimeout
from companion.link.signing import sign

__all__ = ["Transport", "Listener", "drain"]

Listener = Callable[[Any], None]



def drain(conn: Any, timeout: float) -> list[Any]:
    """Every message ``conn`` holds after waiting at most ``timeout`` s for data to arrive
    (returns as soon as something did); BAD_DATA is dropped."""
    fd = getattr(conn, "fd", None)
    if timeout > 0:
        if fd is not None:
            select.select([fd], [], [], timeout)
        else:  # pragma: no cover - transports without a selectable descriptor
            time.sleep(timeout)
    out = []
    while (msg := conn.recv_msg()) is not None:
        if msg.get_type() != "BAD_DATA":
            out.append(msg)
    return out

class Transport:
    """A pymavlink connection (``url``: any connection string) as ``system``/``component``.

    ``tlog``: path of the telemetry log to write (None: no log); ``signing_key``:
    sign everything sent and accept only messages signed with it
    (:mod:`companion.link.signing`; None: no signing).
    """

    def __init__(self, url: str, *, system: int, component: int, tlog: Path | None = None,
                 signing_key: bytes | None = None) -> None:
        self.url = url
        self.conn = connect(url, source_system=system, source_component=component)
        self.mav: mavlink.MAVLink = self.conn.mav
        if signing_key is not None:
            sign(self.mav, signing_key)
        self._log: BinaryIO | None = open(tlog, "wb") if tlog is not None else None  # noqa: SIM115
        self.mav.set_send_callback(self._sent)
        self.listeners: list[Listener] = []
        self.sent = self.received = 0

    @property
    def system(self) -> int:
        return self.mav.srcSystem

    @property
    def component(self) -> int:
        return self.mav.srcComponent

    def set_system(self, system: int) -> None:
        """Send as ``system`` from now on (the companion takes the vehicle's system id)."""
        if not 1 <= system <= 255:
            raise ValueError(f"system id must be in 1..255, got {system}")
        self.mav.srcSystem = system

    def _write_log(self, msg: Any) -> None:
        if self._log is not None:
            self._log.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(msg.get_msgbuf()))

    def _sent(self, msg: Any) -> None:
        self.sent += 1
        self._write_log(msg)

    def pump(self, timeout: float) -> list[Any]:
        """Wait at most ``timeout`` wall seconds for data; dispatch and return every message."""
        out = drain(self.conn, timeout)
        for msg in out:
            self.received += 1
            self._write_log(msg)
            for listener in self.listeners:
                listener(msg)
        return out

    def wait_for(self, match: Callable[[Any], bool], timeout: float, what: str) -> Any:
        """Pump until a message satisfies ``match``; :class:`LinkTimeout` after ``timeout`` s."""
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            for msg in self.pump(min(left, 0.05)):
                if match(msg):
                    return msg
        raise LinkTimeout(f"no {what} within {timeout:g} s on {self.url}")

    def close(self) -> None:
        """Close the connection and the log."""
        self.conn.close()
        if self._log is not None:
            self._log.close()
            self._log = None
