"""A hostile link between two MAVLink processes on loopback UDP: loss, duplicates, reordering, delay.

Two layers:

* :class:`ImpairedChannel`, a plain seeded core with no sockets or clocks: it
  is handed datagrams with their arrival times and decides which are
  delivered when (:meth:`~ImpairedChannel.push`, :meth:`~ImpairedChannel.pop_due`,
  or :meth:`~ImpairedChannel.schedule` for a whole list at once);
* :class:`LossyProxy`, a thin UDP shell around two such channels, one per
  direction, run in a background thread (``with LossyProxy(...) as p:``) or in
  the calling thread (:meth:`~LossyProxy.serve_forever`, what
  ``python -m harness proxy`` does).

What is modelled, per direction and independently of the other direction
(each has its own :class:`Impairment` and its own random stream):

* the unit is the UDP datagram. pymavlink sends one MAVLink frame per datagram,
  so losing, duplicating or delaying a datagram does that to one whole
  message; frames are never cut, corrupted or merged;
* each datagram is lost with probability ``loss``; a datagram that is not lost
  is delivered twice with probability ``duplicate`` (never more than twice);
* each copy is held for ``delay`` plus a uniform draw in ``[0, jitter]``
  seconds, drawn for each copy on its own. Datagrams are released in order of
  release time, so a jitter larger than the gap between two datagrams
  reorders them, as a real multipath link does; a duplicate may arrive before
  its original. With ``jitter = 0`` the order is kept.

What is not modelled: bit errors and truncation (UDP's checksum drops those,
which is loss), bandwidth limits and queueing delay that grow with the load,
bursts of correlated loss (each datagram's fate is drawn independently),
MTU fragmentation, and anything below UDP. The shell relays to one client
only: answers from the target go to the address the last datagram on the
listening port came from.

Reproducibility: a channel draws exactly four uniforms per datagram, whatever
the outcome, so the fate and delay of the i-th datagram depend only on the
seed and i, never on timing. Through the UDP shell the *decisions* are
therefore reproducible for a seed and a given sequence of datagrams; the
delivery times are then subject to the scheduler's precision (about a
millisecond).
"""

from __future__ import annotations

import argparse
import heapq
import math
import selectors
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from types import FrameType, TracebackType

import numpy as np

__all__ = [
    "Impairment",
    "DirectionStats",
    "ImpairedChannel",
    "LossyProxy",
    "direction_rngs",
    "add_parser",
    "run",
]

#: the most the shell waits in one select() call, so that stop() is seen quickly (s)
_POLL = 0.05
#: receive buffer for one datagram: the UDP maximum
_MAX_DATAGRAM = 65535


#: the kinds of value an :class:`Impairment` takes: field -> (what it must be, the test)
_VALID: dict[str, tuple[str, Callable[[float], bool]]] = {
    "probability": ("a probability in [0, 1]", lambda v: 0.0 <= v <= 1.0),
    "seconds": ("a finite number of seconds >= 0", lambda v: math.isfinite(v) and v >= 0.0),
}


def _check(kind: str, value: object) -> str | None:
    """``None`` if ``value`` is a valid ``kind`` (see ``_VALID``), else what it must be."""
    what, ok = _VALID[kind]
    return None if isinstance(value, (int, float)) and ok(float(value)) else what


@dataclass(frozen=True)
class Impairment:
    """What one direction of the link does to datagrams (see the module docstring).

    ``loss`` and ``duplicate`` are probabilities in [0, 1]; ``delay`` and
    ``jitter`` are seconds >= 0. Raises ``ValueError`` for anything else
    (including NaN and infinity).
    """

    loss: float = 0.0
    duplicate: float = 0.0
    delay: float = 0.0
    jitter: float = 0.0

    def __post_init__(self) -> None:
        for name, kind in (("loss", "probability"), ("duplicate", "probability"),
                           ("delay", "seconds"), ("jitter", "seconds")):
            value = getattr(self, name)
            if (what := _check(kind, value)) is not None:
                raise ValueError(f"{name} must be {what}, got {value!r}")

    def describe(self) -> str:
        return (f"loss {self.loss:g}, duplicate {self.duplicate:g}, "
                f"delay {self.delay:g} s + jitter {self.jitter:g} s")


@dataclass
class DirectionStats:
    """Counters of one direction. ``delivered = received - dropped + duplicated - in_flight``."""

    received: int = 0
    dropped: int = 0
    duplicated: int = 0
    delivered: int = 0
    #: the longest a delivered copy was held, arrival to release (s)
    max_delay: float = 0.0

    @property
    def in_flight(self) -> int:
        """Copies scheduled but not yet released."""
        return self.received - self.dropped + self.duplicated - self.delivered

    def as_dict(self) -> dict[str, float]:
        return {**asdict(self), "in_flight": self.in_flight}

    def describe(self) -> str:
        return (f"received {self.received}, dropped {self.dropped}, duplicated {self.duplicated}, "
                f"delivered {self.delivered}, in flight {self.in_flight}, "
                f"max delay {self.max_delay:.3f} s")


@dataclass(order=True)
class _Pending:
    due: float
    order: int
    arrival: float = field(compare=False)
    data: bytes = field(compare=False)


class ImpairedChannel:
    """One direction of a hostile link, without sockets: datagrams in with times, out when due.

    ``rng`` is a ``numpy.random.Generator`` or a seed for one. Times are any
    monotonic clock in seconds, supplied by the caller. Copies due at the same
    time come out in the order they were pushed, so with zero rates the
    channel passes everything at once and in order.
    """

    def __init__(self, impairment: Impairment, rng: np.random.Generator | int | None = None) -> None:
        self.impairment = impairment
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self.stats = DirectionStats()
        self._heap: list[_Pending] = []
        self._order = 0

    def push(self, data: bytes, now: float) -> int:
        """Take one datagram arrived at ``now``; returns how many copies will be delivered (0-2)."""
        imp, st = self.impairment, self.stats
        u_loss, u_dup, u_first, u_second = self.rng.random(4)  # always four: see the module docstring
        st.received += 1
        if u_loss < imp.loss:
            st.dropped += 1
            return 0
        copies = [u_first]
        if u_dup < imp.duplicate:
            st.duplicated += 1
            copies.append(u_second)
        for u in copies:
            heapq.heappush(self._heap, _Pending(now + imp.delay + imp.jitter * float(u),
                                                self._order, now, data))
            self._order += 1
        return len(copies)

    def next_due(self) -> float | None:
        """When the next copy is due, or ``None`` when nothing is in flight."""
        return self._heap[0].due if self._heap else None

    def pop_due(self, now: float) -> list[bytes]:
        """Release every copy due by ``now``, in order of due time (then of arrival)."""
        out: list[bytes] = []
        st = self.stats
        while self._heap and self._heap[0].due <= now:
            p = heapq.heappop(self._heap)
            st.delivered += 1
            st.max_delay = max(st.max_delay, now - p.arrival)
            out.append(p.data)
        return out

    def schedule(self, arrivals: Iterable[tuple[float, bytes]]) -> list[tuple[float, bytes]]:
        """The whole run at once: (arrival time, datagram) in arrival order -> (release time, datagram)
        in release order, each released exactly when due."""
        for t, data in arrivals:
            self.push(data, t)
        out: list[tuple[float, bytes]] = []
        while (due := self.next_due()) is not None:
            out.extend((due, d) for d in self.pop_due(due))
        return out


def direction_rngs(seed: int | None) -> tuple[np.random.Generator, np.random.Generator]:
    """The independent random streams of a :class:`LossyProxy`'s ``forward`` and ``back`` channels
    for ``seed`` (so a test can predict the proxy's decisions with an :class:`ImpairedChannel`)."""
    forward, back = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(forward), np.random.default_rng(back)


def _resolve(host: str, port: int) -> tuple[str, int]:
    if not 0 <= port <= 65535:
        raise ValueError(f"UDP port must be in 0..65535, got {port}")
    try:
        return socket.gethostbyname(host), port
    except OSError as exc:
        raise ValueError(f"cannot resolve host {host!r}: {exc}") from exc


class LossyProxy:
    """A UDP relay that puts an :class:`ImpairedChannel` in each direction.

    It listens on ``listen_host:listen_port`` (0: any free port, see
    :attr:`listen_address`) for the side that sends first (e.g. a pymavlink
    ``udpout:`` client), forwards what it gets there to ``target`` from a
    socket of its own on an ephemeral port, and relays what comes back to that
    socket to the last address seen on the listening port. ``forward`` (client
    -> target) and ``back`` (target -> client) are impaired independently;
    ``back`` defaults to the same rates as ``forward``, and the two directions
    get independent random streams derived from ``seed`` (:func:`direction_rngs`).
    Answers that come back before any client has been heard are discarded and
    counted in :attr:`unroutable`.

    Sockets are bound in the constructor (``ValueError`` if that fails). Use
    as a context manager (a background thread) or call :meth:`serve_forever`
    and, from another thread or a signal handler, :meth:`stop`.
    """

    def __init__(self, listen_port: int, target: tuple[str, int], forward: Impairment | None = None,
                 back: Impairment | None = None, *, seed: int | None = 0,
                 listen_host: str = "127.0.0.1") -> None:
        forward = forward or Impairment()
        back = back or forward
        self.target = _resolve(*target)
        rng_forward, rng_back = direction_rngs(seed)
        self.forward = ImpairedChannel(forward, rng_forward)
        self.back = ImpairedChannel(back, rng_back)
        self.peer: tuple[str, int] | None = None
        self.unroutable = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        addr = _resolve(listen_host, listen_port)
        self._client_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._target_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._client_side.bind(addr)
            self._target_side.bind(("", 0))
        except OSError as exc:
            self._close_sockets()
            raise ValueError(f"cannot listen on UDP {addr[0]}:{addr[1]}: {exc}") from exc
        for s in (self._client_side, self._target_side):
            s.setblocking(False)

    @property
    def listen_address(self) -> tuple[str, int]:
        """(host, port) the proxy listens on for the client."""
        host, port = self._client_side.getsockname()[:2]
        return host, port

    def _receive(self, sock: socket.socket, now: float) -> None:
        while True:
            try:
                data, addr = sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionError:  # an ICMP error reported on some platforms: not a datagram
                continue
            if sock is self._client_side:
                self.peer = addr
                self.forward.push(data, now)
            elif self.peer is None:
                self.unroutable += 1
            else:
                self.back.push(data, now)

    @staticmethod
    def _send(sock: socket.socket, datagrams: list[bytes], to: tuple[str, int] | None) -> None:
        if to is None:  # never with datagrams: back takes none before a client is heard
            return
        for d in datagrams:
            try:
                sock.sendto(d, to)
            except OSError:  # the other end is not (yet) listening: the datagram is lost on the wire
                pass

    def serve_forever(self) -> None:
        """Relay until :meth:`stop` (blocks the calling thread)."""
        with selectors.DefaultSelector() as sel:
            for s in (self._client_side, self._target_side):
                sel.register(s, selectors.EVENT_READ, data=s)
            while not self._stop.is_set():
                dues = [d for d in (self.forward.next_due(), self.back.next_due()) if d is not None]
                timeout = min([_POLL, *(d - time.monotonic() for d in dues)])
                for key, _ in sel.select(max(0.0, timeout)):
                    self._receive(key.data, time.monotonic())
                now = time.monotonic()
                self._send(self._target_side, self.forward.pop_due(now), self.target)
                self._send(self._client_side, self.back.pop_due(now), self.peer)

    def start(self) -> LossyProxy:
        """Relay in a background (daemon) thread."""
        if self._thread is not None:
            raise RuntimeError("proxy already started")
        self._thread = threading.Thread(target=self.serve_forever, name="LossyProxy", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Ask :meth:`serve_forever` to return (safe from a signal handler); in-flight copies stay
        counted as ``in_flight``."""
        self._stop.set()

    def close(self) -> None:
        """Stop, wait for the thread and close the sockets."""
        self.stop()
        if self._thread is not None:
            self._thread.join()
        self._close_sockets()

    def _close_sockets(self) -> None:
        self._client_side.close()
        self._target_side.close()

    def __enter__(self) -> LossyProxy:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def describe(self) -> str:
        """The counters of both directions, one line each."""
        host, port = self.listen_address
        t_host, t_port = self.target
        lines = [f"forward {host}:{port} -> {t_host}:{t_port}: {self.forward.stats.describe()}",
                 f"back    {t_host}:{t_port} -> {host}:{port}: {self.back.stats.describe()}"]
        if self.unroutable:
            lines.append(f"unroutable (answers before any client was heard): {self.unroutable}")
        return "\n".join(lines)


# --- command line: ``python -m harness proxy`` ------------------------------------------------------

def _number(kind: str) -> Callable[[str], float]:
    """An argparse type: a float that is a valid ``kind`` of :class:`Impairment` value."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if (what := _check(kind, v)) is not None:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
        return v
    return parse


_probability, _seconds = _number("probability"), _number("seconds")


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 1 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"UDP port must be in 1..65535, got {v}")
    return v


def _host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host, _port(port)


_RATES = (("loss", _probability, "P", "probability a datagram is lost"),
          ("duplicate", _probability, "P", "probability a datagram that is not lost is delivered twice"),
          ("delay", _seconds, "S", "fixed delay of every datagram (s)"),
          ("jitter", _seconds, "S", "extra delay, uniform in [0, S] s per copy; reorders datagrams "
                                    "closer together than that"))


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``proxy`` subcommand to a command line's subparsers."""
    p = sub.add_parser(
        "proxy",
        help="a hostile UDP link (loss, duplicates, delay, reordering) between two MAVLink processes",
        description="Listen on a UDP port for one side (the one that sends first, e.g. a udpout: "
                    "client), forward to TARGET and relay answers back to the last client address, "
                    "losing, duplicating and delaying datagrams (one MAVLink frame each) independently "
                    "per direction. Prints its counters at exit (SIGINT or SIGTERM).",
    )
    p.add_argument("--listen", required=True, type=_port, metavar="PORT", help="UDP port to listen on")
    p.add_argument("--listen-host", default="127.0.0.1", metavar="HOST",
                   help="address to listen on (default 127.0.0.1)")
    p.add_argument("--target", required=True, type=_host_port, metavar="HOST:PORT",
                   help="where to forward, e.g. 127.0.0.1:14550")
    for name, kind, metavar, what in _RATES:
        p.add_argument(f"--{name}", type=kind, default=0.0, metavar=metavar,
                       help=f"{what}; both directions (default 0)")
    for name, kind, metavar, what in _RATES:
        p.add_argument(f"--back-{name}", type=kind, metavar=metavar,
                       help=f"{what}; target -> client only (default: as --{name})")
    p.add_argument("--seed", type=int, default=0, help="seed of the random decisions (default 0)")
    return p


def run(args: argparse.Namespace) -> int:
    """Run the ``proxy`` subcommand until SIGINT/SIGTERM; prints the counters. Raises ``ValueError``."""
    rates = {name: getattr(args, name) for name, *_ in _RATES}
    back = {name: v if (v := getattr(args, f"back_{name}")) is not None else rates[name]
            for name in rates}
    proxy = LossyProxy(args.listen, args.target, Impairment(**rates), Impairment(**back),
                       seed=args.seed, listen_host=args.listen_host)

    def _stop(signum: int, frame: FrameType | None) -> None:
        proxy.stop()

    previous = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        host, port = proxy.listen_address
        print(f"proxy listening on {host}:{port}, forwarding to {args.target[0]}:{args.target[1]}\n"
              f"  forward: {proxy.forward.impairment.describe()}\n"
              f"  back:    {proxy.back.impairment.describe()}", flush=True)
        proxy.serve_forever()
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        print(proxy.describe(), flush=True)
        proxy.close()
    return 0
