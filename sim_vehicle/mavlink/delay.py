"""The sensor link's latency and jitter: frames held back, then released when due.

A plain core with no sockets and no clock of its own. Each frame the sensor
component sends is given a delay of ``SIM_SNS_LAT`` plus a uniform draw in
``[0, SIM_SNS_JIT)`` (from its own random stream,
:func:`sim_vehicle.randomness.link_rng`, so the sonar's draws do not change)
and comes out of :meth:`DelayLine.due` once that much time has passed. Frames
come out in order of their due time, so jitter reorders them (a contact may
arrive before its scan's summary) as a link with a varying delay does; frames
due at the same time keep their sending order. With both parameters 0 and
nothing pending, :attr:`DelayLine.holding` is False and frames go straight
out, drawing nothing.

The clock is the caller's: the vehicle passes its wall clock scaled by the
speed-up (see :mod:`.runner`), so the delay is in vehicle seconds whenever
vehicle time follows the wall clock.
"""

from __future__ import annotations

import heapq

import numpy as np

__all__ = ["DelayLine"]


class DelayLine:
    """Frames with their due times (see the module docstring); ``latency``/``jitter`` in s."""

    def __init__(self, rng: np.random.Generator, latency: float = 0.0, jitter: float = 0.0) -> None:
        self.rng = rng
        self.latency = latency
        self.jitter = jitter
        self._queue: list[tuple[float, int, bytes]] = []
        self._count = 0

    def configure(self, latency: float, jitter: float) -> None:
        """Delays for frames pushed from now on (those already held keep theirs)."""
        self.latency, self.jitter = latency, jitter

    @property
    def holding(self) -> bool:
        """True when a frame pushed now would be held back (a delay is set or frames are held)."""
        return bool(self._queue) or self.latency > 0.0 or self.jitter > 0.0

    def delay(self) -> float:
        """The delay (s) of the next frame: latency plus a uniform draw up to the jitter."""
        extra = self.jitter * float(self.rng.random()) if self.jitter > 0.0 else 0.0
        return self.latency + extra

    def push(self, frame: bytes, now: float) -> float:
        """Hold ``frame``, sent at ``now``; returns when it is due."""
        due = now + self.delay()
        heapq.heappush(self._queue, (due, self._count, frame))
        self._count += 1
        return due

    def due(self, now: float) -> list[bytes]:
        """The frames due by ``now``, in due order; they leave the line."""
        out = []
        while self._queue and self._queue[0][0] <= now:
            out.append(heapq.heappop(self._queue)[2])
        return out

    @property
    def next_due(self) -> float | None:
        """When the earliest held frame is due (None when nothing is held)."""
        return self._queue[0][0] if self._queue else None
