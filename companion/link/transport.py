"""Transport: pymavlink connections routed as MAVLink routes, every packet written to a ``.tlog``.

:class:`Transport` opens its connections through :func:`companion.dialect.connect`
(MAVLink 2, our dialect), sends through one encoder (``transport.mav``: one
component, one sequence) whose frames it routes to the right links, and
receives with :meth:`Transport.pump`, which routes what it hears onwards and
hands each decoded message addressed to us to the registered listeners (the
cache, the process) before returning them.

**Corked output.** After :meth:`Transport.cork`, what is sent is held, per
link, and written in as few writes as will carry it (each at most
:data:`BURST_BYTES`: one UDP datagram within a 1500-byte MTU) at the next
:meth:`Transport.flush` or :meth:`Transport.pump`, whichever comes first;
nothing waits longer than until the transport next looks for input. A
lockstep companion corks from the moment it has heard a step's scan until it
has answered it, so the step's heartbeat, status values and answer reach the
vehicle as one datagram and wake it once (a MAVLink receiver reads a datagram
as a byte stream of frames).

The ``.tlog`` is the standard telemetry-log format that ``mavlogdump.py``,
MAVExplorer and MAVProxy read: per packet an 8-byte big-endian timestamp in
microseconds, then the raw MAVLink packet. The timestamp is the companion's
wall clock (unix time), as MAVProxy writes it; the vehicle's time is inside
each message (``time_boot_ms``). Everything sent and received is logged
once, in the order it was sent or received (a forwarded message as received).
A log already at the path (the run before a restart) is never overwritten: it is
renamed to the first free ``NAME.1.tlog``, ``NAME.2.tlog``, … (:func:`keep_old_log`),
so the path always holds the latest run and the higher number the later old one.

**A link that closes or fails is reopened** (a TCP peer restarted, a USB
serial port re-enumerated): pymavlink, without its ``autoreconnect``, gives up
on such a link quietly (a TCP end of file only prints), so :class:`Transport`
watches each one — a read that fails, pymavlink's own "port dead" mark, a TCP
end of file or reset — and closes the dead one. It is tried again after
:data:`REOPEN_BACKOFF`'s first delay, the delay doubling after each failed
attempt up to its cap; every attempt and its outcome is a log line. Meanwhile
nothing is written to it and the other links are served as usual. A UDP link
never dies: ``udpin`` keeps listening for whoever sends next (a restarted
router), ``udpout`` keeps sending; nor does a TCP server link (``tcpin:``), which,
when its peer's stream ends, drops that connection and takes the next one
(pymavlink would read the closed stream for ever, spinning, and never accept
another). A link that cannot be opened at the start for a reason time
mends (a TCP server not up yet, a serial device not there yet: a service
started at boot) is treated as one lost at once; a malformed URL or a UDP
port in use is an error. An attempt is one connect, which blocks
for as long as the OS takes to refuse it (at once on a local port; a remote
host that does not answer may hold it for the OS's TCP connect timeout).

The waits here are wall-clock: they bound how long a dead link can block. All
protocol timing (steps, the watchdog, heartbeats) uses vehicle time and lives
in :mod:`companion.executive`.
"""

from __future__ import annotations

import logging
import os
import select
import struct
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, BinaryIO

from companion.dialect import connect, mavlink, mavutil
from companion.link.errors import LinkTimeout
from companion.link.signing import sign

__all__ = ["Transport", "Listener", "drain", "split_url", "keep_old_log", "wait_readable",
           "REOPEN_BACKOFF", "BURST_BYTES", "LOCKSTEP_SPIN"]

log = logging.getLogger(__name__)

Listener = Callable[[Any], None]
_NETWORK = ("udp", "tcp", "uds:", "unix:", "ws")
#: wall s before reopening a dead link: the first delay, doubled after each failed attempt up
#: to the second
REOPEN_BACKOFF = (0.5, 30.0)
#: bytes: the most one write of corked output carries (a UDP payload within a 1500-byte MTU)
BURST_BYTES = 1472
#: wall s a lockstep process keeps looking for the other's next frames before it sleeps
#: (:func:`wait_readable`): a turn takes under a millisecond, and a process that sleeps through
#: it wakes up late and with cold caches (measured on ``missions/small``, two cores, eight
#: alternating lockstep missions each: 456-726 steps/s sleeping at once, 635-812 looking for
#: 2 ms first)
LOCKSTEP_SPIN = 0.002


def wait_readable(fds: Sequence[int], timeout: float, spin: float = 0.0) -> None:
    """Wait at most ``timeout`` wall s for one of ``fds`` to be readable; for the first
    ``spin`` s of it by looking without sleeping, the core yielded between looks to any other
    process that can run (:data:`LOCKSTEP_SPIN`), then asleep in ``select`` (with no ``fds``,
    a transport without a selectable descriptor: asleep for ``timeout``)."""
    if not fds:
        time.sleep(max(timeout, 0.0))
        return
    if spin > 0.0:
        start = time.monotonic()
        while not select.select(fds, [], [], 0.0)[0]:
            if (waited := time.monotonic() - start) >= min(spin, timeout):
                timeout -= waited
                break
            os.sched_yield()
        else:
            return
    select.select(fds, [], [], max(timeout, 0.0))


def drain(conn: Any) -> list[Any]:
    """Every message ``conn`` holds now (BAD_DATA dropped), without waiting.

    A UDP link is read a datagram at a time, every frame of it decoded at once (a sender may
    pack several: :data:`BURST_BYTES`); pymavlink's own per-message bookkeeping of what it
    received (its table of last messages, loss counts by sequence) is then not kept, as
    nothing here reads it. Other links go through pymavlink's ``recv_msg``."""
    out = []
    if isinstance(conn, mavutil.mavudp):
        parse = conn.mav.parse_buffer
        while data := conn.recv():
            out += [m for m in parse(data) or () if m.get_type() != "BAD_DATA"]
        return out
    while (msg := conn.recv_msg()) is not None:
        if msg.get_type() != "BAD_DATA":
            out.append(msg)
    return out


def split_url(url: str, baud: int) -> tuple[str, int]:
    """A serial device may carry its baud rate: ``/dev/ttyACM0,115200`` -> (device, 115200)."""
    device, sep, rate = url.rpartition(",")
    if sep and device and not url.startswith(_NETWORK) and rate.isdigit():
        return device, int(rate)
    return url, baud


def keep_old_log(path: Path) -> Path | None:
    """Rename the file at ``path``, if any, to the first free ``STEM.N.SUFFIX`` (N = 1, 2, ...);
    the new name, or None when there was nothing to keep."""
    if not path.exists():
        return None
    n = 1
    while (kept := path.with_name(f"{path.stem}.{n}{path.suffix}")).exists():
        n += 1
    path.rename(kept)
    log.info("telemetry log %s exists: kept as %s", path, kept)
    return kept


class _NotOpen:
    """Stands for a link not opened yet (:func:`_retryable`) until it is."""

    def close(self) -> None:
        """Nothing to close."""


def _retryable(url: str, exc: ValueError) -> bool:
    """Whether opening ``url`` failed for a reason that time mends: a TCP client refused (the
    server is not up yet) or a serial device missing or busy; a malformed URL, a UDP port in
    use or a TCP server address that cannot be bound are not."""
    return isinstance(exc.__cause__, OSError) and not url.startswith(("udp", "tcpin:"))


def _target(msg: Any) -> tuple[int, int]:
    """(target_system, target_component) of ``msg``; 0 for a field the message lacks (broadcast)."""
    return getattr(msg, "target_system", 0), getattr(msg, "target_component", 0)


class _Outbox:
    """The file our own encoder writes to: it keeps each packed frame for :meth:`Transport._sent`,
    which routes it by the message's target (pymavlink writes the frame, then calls back)."""

    def __init__(self) -> None:
        self.frame = b""

    def write(self, buf: bytes) -> None:
        self.frame = bytes(buf)


class Transport:
    """One or more pymavlink connections (``urls``) as ``system``/``component``, routed.

    ``urls``: a connection string or several (serial ``/dev/ttyACM0,115200`` or
    with ``baud``, ``udpin:``/``udpout:``, ``tcp:``); ``tlog``: path of the
    telemetry log to write (None: no log); ``signing_key``: sign everything
    sent and accept only messages signed with it (:mod:`companion.link.signing`;
    None: no signing); ``spin``: wall s of each wait for input spent looking
    before sleeping (:func:`wait_readable`; a lockstep companion's
    :data:`LOCKSTEP_SPIN`).

    **Routing** (the MAVLink routing rules, as a companion computer between an
    autopilot, its sensors and ground stations does it): every message heard
    teaches which system/component is behind which link. What we send goes to
    the links of its target (every link when it is a broadcast — no target, or
    target system 0 — or its target was not heard of yet). What we hear is handed to the listeners when it is
    broadcast or addressed to us, and forwarded, unchanged (signature
    included), to every other link when broadcast, or to the link of its
    target when addressed elsewhere; never back to the link it came from, and
    not at all when the target was never heard of. ``forwarded`` counts those.
    """

    def __init__(self, urls: str | Sequence[str], *, system: int, component: int,
                 tlog: Path | None = None, signing_key: bytes | None = None,
                 baud: int = 115200, spin: float = 0.0) -> None:
        self.urls = [urls] if isinstance(urls, str) else list(urls)
        if not self.urls:
            raise ValueError("need at least one connection")
        self._baud, self._key = baud, signing_key
        self.spin = spin  # wall s of each wait in pump spent looking before sleeping
        self._outbox = _Outbox()
        self.mav: mavlink.MAVLink = mavlink.MAVLink(self._outbox, srcSystem=system,
                                                     srcComponent=component)
        if signing_key is not None:
            sign(self.mav, signing_key)
        self.links: list[Any] = []
        #: dead links: index -> (wall time of the next attempt to reopen it, the delay after that)
        self.down: dict[int, tuple[float, float]] = {}
        try:
            for url in self.urls:
                try:
                    self.links.append(self._open(url))
                except ValueError as exc:
                    if not _retryable(url, exc):
                        raise
                    # a TCP server not up yet, a USB serial device not enumerated yet (a
                    # service started at boot): opened when it comes, as a lost link is
                    self.links.append(_NotOpen())
                    self.down[len(self.links) - 1] = (time.monotonic() + REOPEN_BACKOFF[0],
                                                      REOPEN_BACKOFF[0])
                    log.warning("%s; trying again in %g s", exc, REOPEN_BACKOFF[0])
        except ValueError:
            for link in self.links:
                link.close()
            raise
        try:
            if tlog is not None:
                keep_old_log(tlog)
            self._log: BinaryIO | None = open(tlog, "wb") if tlog is not None else None  # noqa: SIM115
        except OSError as exc:
            for link in self.links:
                link.close()
            raise ValueError(f"telemetry log {tlog}: {exc.strerror or exc}") from None
        self.mav.set_send_callback(self._sent)
        self.listeners: list[Listener] = []
        self.routes: dict[tuple[int, int], int] = {}
        self.sent = self.received = self.forwarded = 0
        self.reopened = 0
        self._held: dict[int, bytearray] | None = None  # corked: the frames held per link

    def _open(self, url: str, **kwargs: Any) -> Any:
        """One pymavlink connection to ``url`` as our system and component, signing as set; a
        TCP client reports its end of file or reset as pymavlink's "port dead" mark (pymavlink
        only prints them), a TCP server listens again at its peer's end of stream."""
        device, rate = split_url(url, self._baud)
        link = connect(device, source_system=self.mav.srcSystem,
                       source_component=self.mav.srcComponent, baud=rate, **kwargs)
        if hasattr(link, "handle_eof"):
            def dead() -> None:
                link.portdead = True
            link.handle_eof = link.handle_disconnect = dead
        elif hasattr(link, "listen"):
            read = link.recv

            def recv(n: int | None = None) -> Any:
                data = read(n)
                # b"" only at the end of the stream (no data yet is "" from pymavlink)
                if isinstance(data, bytes) and not data and link.port is not None:
                    log.warning("link %s: the peer closed its connection; listening again", url)
                    link.port.close()
                    link.port, link.fd = None, link.listen.fileno()
                return data
            link.recv = recv
        if self._key is not None:
            sign(link.mav, self._key)
        return link

    def _lost(self, i: int, why: object) -> None:
        """Link ``i`` is dead: close it, reopen it later (see the module docstring)."""
        log.warning("link %s lost (%s); reopening it in %g s", self.urls[i], why, REOPEN_BACKOFF[0])
        try:
            self.links[i].close()
        except OSError:
            pass
        self.down[i] = (time.monotonic() + REOPEN_BACKOFF[0], REOPEN_BACKOFF[0])

    def _reopen_due(self) -> None:
        """One attempt to reopen each dead link whose delay has passed."""
        now = time.monotonic()
        for i, (at, delay) in list(self.down.items()):
            if now < at:
                continue
            try:
                self.links[i] = self._open(self.urls[i], retries=0)
            except ValueError as exc:
                delay = min(2 * delay, REOPEN_BACKOFF[1])
                self.down[i] = (time.monotonic() + delay, delay)
                log.warning("%s; next attempt in %g s", exc, delay)
                continue
            del self.down[i]
            self.reopened += 1
            log.info("link %s reopened", self.urls[i])

    @property
    def url(self) -> str:
        return ", ".join(self.urls)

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

    def _write_log(self, frame: bytes) -> None:
        if self._log is not None:
            self._log.write(struct.pack(">Q", int(time.time() * 1e6)) + frame)

    def _links_for(self, target: tuple[int, int], arrived: int | None) -> list[int]:
        """Indices of the links a message for ``target`` goes out on (see the class notes)."""
        system, component = target
        out: list[int]
        if system == 0:
            out = list(range(len(self.links)))
        elif component == 0:
            out = sorted({i for (s, _), i in self.routes.items() if s == system})
        else:
            out = [self.routes[target]] if target in self.routes else []
        return [i for i in out if i != arrived]

    def _sent(self, msg: Any) -> None:
        frame = self._outbox.frame
        self.sent += 1
        self._write_log(frame)
        # a target not heard of yet (commands before the first answer): every link
        for i in self._links_for(_target(msg), None) or range(len(self.links)):
            self._write(i, frame)

    def _write(self, i: int, frame: bytes) -> None:
        if i in self.down:
            return
        if self._held is None:
            self.links[i].write(frame)
            return
        held = self._held.setdefault(i, bytearray())
        if len(held) + len(frame) > BURST_BYTES:
            self.links[i].write(bytes(held))
            held.clear()
        held += frame

    def cork(self) -> None:
        """Hold what is sent from now on until :meth:`flush` or :meth:`pump` (module docstring)."""
        if self._held is None:
            self._held = {}

    def flush(self) -> None:
        """Write everything held since :meth:`cork` and stop holding."""
        held, self._held = self._held, None
        for i, frames in (held or {}).items():
            if frames and i not in self.down:
                self.links[i].write(bytes(frames))

    def _for_us(self, msg: Any) -> bool:
        system, component = _target(msg)
        return system in (0, self.system) and component in (0, self.component)

    def _route(self, msg: Any, arrived: int) -> bool:
        """Learn where ``msg`` came from and forward it (see the class notes); False for our
        own frame come back (a loop in the network), which goes nowhere."""
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if source == (self.system, self.component):
            return False
        if self.routes.get(source) != arrived:
            log.debug("route: %d/%d is on link %s", *source, self.urls[arrived])
        self.routes[source] = arrived
        if len(self.links) > 1:
            frame = bytes(msg.get_msgbuf())
            for i in self._links_for(_target(msg), arrived):
                self._write(i, frame)
                self.forwarded += 1
        return True

    def pump(self, timeout: float) -> list[Any]:
        """Wait at most ``timeout`` wall seconds for data on any link; route everything heard;
        dispatch and return the messages for us. Dead links are reopened when due and closed
        when found dead (see the module docstring). Anything held is written first."""
        self.flush()
        self._reopen_due()
        live = [(i, link) for i, link in enumerate(self.links) if i not in self.down]
        if timeout > 0:  # no selectable descriptor (pymavlink's own, every link down): asleep
            wait_readable([fd for _, link in live if (fd := getattr(link, "fd", None)) is not None],
                          timeout, self.spin)
        out = []
        for i, link in live:
            try:
                msgs = drain(link)
            except OSError as exc:  # a serial port that went away, a TCP reset
                self._lost(i, exc)
                continue
            if getattr(link, "portdead", False):
                self._lost(i, "closed by the other end")
            for msg in msgs:
                self.received += 1
                self._write_log(bytes(msg.get_msgbuf()))
                if self._route(msg, i) and self._for_us(msg):
                    out.append(msg)
        for msg in out:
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
        """Write anything held, close the connections and the log."""
        self.flush()
        for i, link in enumerate(self.links):
            if i not in self.down:
                link.close()
        if self._log is not None:
            self._log.close()
            self._log = None
