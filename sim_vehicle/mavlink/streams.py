"""Telemetry stream rates: MAV_CMD_SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM on the sim clock.

Each streamed message has an interval (s, on the vehicle clock) or is off.
:meth:`StreamSchedule.due` returns the messages due at a time; intervals are
rounded up to the shell's tick (so 100 Hz on a 20 Hz tick is sent at 20 Hz).
"""

from __future__ import annotations

import math

from companion.dialect import mavlink

__all__ = ["StreamSchedule", "DEFAULT_INTERVALS", "DATA_STREAMS"]

M = mavlink
#: Streamed messages and their default intervals (s); HEARTBEAT stays at 1 Hz.
DEFAULT_INTERVALS: dict[int, float | None] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.25,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.25,
    M.MAVLINK_MSG_ID_ATTITUDE: 0.25,
}

#: REQUEST_DATA_STREAM groups (MAV_DATA_STREAM_*) -> messages, as ArduPilot groups them.
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS,),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                                 M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_SYSTEM_TIME,),
}
DATA_STREAMS[M.MAV_DATA_STREAM_ALL] = tuple(
    m for group in DATA_STREAMS.values() for m in group
)


class StreamSchedule:
    """Interval and next send time (s) of each streamed message."""

    def __init__(self, tick: float) -> None:
        self.tick = tick
        self.intervals = dict(DEFAULT_INTERVALS)
        self._next = {m: 0.0 for m in self.intervals}
        self._soonest = 0.0  # the earliest next send time of a stream that is on

    def supports(self, msg_id: int) -> bool:
        return msg_id in self.intervals

    def set_interval(self, msg_id: int, interval_us: float, now: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, else microseconds.

        Returns False (nothing changed) for a message that is not streamed or a bad interval.
        """
        if msg_id not in self.intervals or msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return False
        if interval_us == -1:
            self.intervals[msg_id] = None
        elif interval_us == 0:
            self.intervals[msg_id] = DEFAULT_INTERVALS[msg_id]
        elif interval_us > 0 and math.isfinite(interval_us):
            self.intervals[msg_id] = interval_us * 1e-6
        else:
            return False
        self._next[msg_id] = now
        self._soonest = min(self._soonest, now)
        return True

    def request_stream(self, stream_id: int, rate_hz: int, start: bool, now: float) -> bool:
        """REQUEST_DATA_STREAM: start (at ``rate_hz``, 0 = default) or stop a group."""
        group = DATA_STREAMS.get(stream_id)
        if group is None:
            return False
        for m in group:
            us = (1e6 / rate_hz if rate_hz > 0 else 0) if start else -1
            self.set_interval(m, us, now)
        return True

    @property
    def quiet_until(self) -> float:
        """Vehicle s before which no stream is due (:meth:`due` is empty for ``now`` below
        it by more than a nanosecond)."""
        return self._soonest

    def due(self, now: float) -> list[int]:
        """Messages due at ``now`` (s); each is then scheduled one interval later."""
        if now + 1e-9 < self._soonest:  # most ticks: nothing is due
            return []
        out = []
        for m, interval in self.intervals.items():
            if interval is None or now + 1e-9 < self._next[m]:
                continue
            out.append(m)
            step = max(interval, self.tick)
            self._next[m] = max(self._next[m] + step, now + step - self.tick / 2)
        self._soonest = min((t for m, t in self._next.items() if self.intervals[m] is not None),
                            default=math.inf)
        return out
