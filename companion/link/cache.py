"""The latest message of each type, with the vehicle time it refers to.

Messages that carry ``time_boot_ms`` are stamped with it; the others
(HEARTBEAT, COMMAND_ACK, STATUSTEXT, ...) with the latest vehicle time seen on
the link so far, which is when they arrived in vehicle terms. :attr:`now` is
that latest vehicle time: the companion's clock (see :mod:`companion.process`).
Only messages from ``system`` are kept (None: from anyone).

**Which vehicle times are believed** (:meth:`MessageCache.admit`, asked
before a timed message is acted on). A ``time_boot_ms`` more than
:data:`FUTURE_MS` ahead of the clock is from no clock of this vehicle (a
stamp of 2**32 - 1 would otherwise stop the clock being believed for ever:
everything after it looks stale) and is refused. A stamp older than its
stream's last accepted one (more than the stream's ``late_ms``) is refused as
going backwards. On the autopilot's own clock, a stamp more than
:data:`REBOOT_BACKSTEP_MS` back and within :data:`REBOOT_NEAR_BOOT_MS` of
boot is a backstep, and one more than :data:`FUTURE_MS` back is far behind.
The first stamp of the autopilot starts the clock; before it, another
stream's stamps start it only as such a run (a companion that starts after a
lockstep vehicle hears only the step's scan, sent again and again).
both are refused too. Each jump is believed only when :data:`RESYNC` such
messages come in a row, each at or after the one before and within
:data:`FUTURE_MS` of it — a clock of its own: a vehicle that rebooted (in
lockstep its clock stands at 0 until the step is answered: :data:`REBOOT`),
a clock believed wrongly (the first stamp heard was another sender's: the
vehicle's own, far behind — or near boot before :data:`RESYNC` of the first
clock's stamps were believed — takes over), or, ahead, a vehicle whose clock
ran on while the link was down, and then only once the stamps of the run
advance (the same stamp again and again is a message replayed, not a
clock). One or two are a late duplicate (a lossy
link delays by wall time, and in lockstep the vehicle's clock runs far
faster) or a sender with a clock that is not the vehicle's; any believed
message between them starts the count again.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["FUTURE_MS", "NO_CLOCK", "REBOOT", "REBOOT_BACKSTEP_MS", "REBOOT_NEAR_BOOT_MS", "RESYNC",
           "Stamped", "MessageCache"]

#: ms: a stamp further ahead of the vehicle's clock than this is refused (see the module docstring)
FUTURE_MS = 5_000
#: messages in a row that make a jump of the clock believed (ahead, or back to boot: a reboot)
RESYNC = 3
#: ms: the vehicle's clock going back by more than this is a reboot (less: a message a jittery
#: link delayed; at ``--speedup 10`` a 0.3 s wall delay is 3 s of vehicle time, and a 1 s bound
#: took such messages for a reboot dozens of times in a mission's first minute)
REBOOT_BACKSTEP_MS = 5000
#: ms: ... and stamped this soon after boot (a rebooted vehicle's clock starts near 0; a late
#: message in mid-mission is stamped long after boot)
REBOOT_NEAR_BOOT_MS = 60_000
#: what :meth:`MessageCache.admit` answers for the message that shows the vehicle rebooted
REBOOT = "reboot"
#: ... for a message that comes before any clock is believed (not bad: not believable yet)
NO_CLOCK = "no_clock_yet"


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
        self._stream_ms: dict[str, int] = {}
        self._run: list[int] = []  # stamps in a row that say the clock jumped (one way)
        self._run_kind = ""
        self._believed = 0  # the autopilot's stamps believed since the clock started

    @property
    def now(self) -> float | None:
        """Latest vehicle time seen (s), None before any timestamped message."""
        return None if self.now_ms is None else self.now_ms / 1000.0

    def admit(self, stream: str, t: int, *, late_ms: int = 0, boot_clock: bool = False) -> str | None:
        """Judge the stamp ``t`` (ms) of a message of ``stream`` (see the module docstring).

        None: believe it (the clock and the stream's last stamp move on);
        else the reason it is refused: ``"time_future"``, ``"time_backwards"``,
        :data:`NO_CLOCK` (the first autopilot stamp starts the clock, other streams'
        stamps only :data:`RESYNC` in a row),
        or :data:`REBOOT` (then :meth:`restart`, and admit the message again).
        ``late_ms``: how far behind its stream's last stamp a message may be
        (a sensor's frames reordered by jitter); ``boot_clock``: the stamp is
        the autopilot's own, which shows a reboot.
        """
        now = self.now_ms
        jump = None
        if now is None and not boot_clock:
            jump = "start"
        elif now is not None and t > now + FUTURE_MS:
            jump = "ahead"
        elif now is not None and boot_clock and t < min(now - REBOOT_BACKSTEP_MS, REBOOT_NEAR_BOOT_MS):
            jump = REBOOT
        elif now is not None and boot_clock and t < now - FUTURE_MS:
            jump = "back"
        if jump is not None:
            run = self._run
            if not (run and self._run_kind == jump and 0 <= t - run[-1] <= FUTURE_MS):
                run.clear()
                self._run_kind = jump
            run.append(t)
            believed = len(run) >= RESYNC and (jump != "ahead" or run[-1] > run[0])
            if not believed:
                return {"ahead": "time_future", "start": NO_CLOCK}.get(jump, "time_backwards")
            if jump == REBOOT and self._believed >= RESYNC:
                return REBOOT
            self._stream_ms.clear()  # the clock jumped: every stream starts from here
            self.now_ms = t
            self._believed = RESYNC
        last = self._stream_ms.get(stream)
        if last is not None and t < last - late_ms:
            return "time_backwards"
        self._run.clear()
        self._believed += boot_clock
        self._stream_ms[stream] = t if last is None else max(last, t)
        return None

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
        self._stream_ms.clear()
        self._run.clear()
        self._believed = 0

    def latest(self, kind: str) -> Stamped | None:
        """The latest message of type ``kind`` (e.g. ``"ATTITUDE"``) with its stamp, or None."""
        return self._latest.get(kind)

    def age(self, kind: str) -> float | None:
        """Vehicle seconds since the latest ``kind`` (None if never seen)."""
        s = self._latest.get(kind)
        if s is None or self.now_ms is None:
            return None
        return (self.now_ms - s.time_ms) / 1000.0
