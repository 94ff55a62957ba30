"""A mission's ``.tlog`` read into plain arrays: the review's only input.

The companion process logs every packet it sends and receives
(:mod:`companion.link.transport`); a ground station's log (MAVProxy,
QGroundControl) holds the same messages when it saw the same link. What is
read, by sender:

* the **vehicle** (the first heartbeat with a real autopilot type, as
  pymavlink locks onto it): ``LOCAL_POSITION_NED`` (the reported track),
  ``HEARTBEAT`` (mode and arming changes, named as pymavlink names them) and
  ``STATUSTEXT`` (chunked long texts joined again);
* the **sonar** (``AUV_SONAR_SCAN`` + ``AUV_SONAR_CONTACT`` or
  ``AUV_SONAR_CONTACTS``, assembled by the companion's own
  :class:`~companion.link.ScanAssembler`, so lost and incomplete scans count
  as they did in flight) and the **camera**
  (``AUV_CAMERA_VERDICT``);
* the **companion**: ``SET_POSITION_TARGET_LOCAL_NED``, ``AUV_CAMERA_REQUEST``,
  ``AUV_DECISION`` (each gain decision: read back into a
  :class:`~companion.decision.gain.DecisionRecord`, the contributions named by
  :data:`~companion.decision.gain.TERMS` in their order) and its ``STATUSTEXT``.

A decision that cannot be one (more terms than its array holds, a gain or a
contribution that is not a finite number) is dropped and counted in
``MissionLog.dropped``; nothing else of the log changes.

Times are the vehicle's ``time_boot_ms`` in seconds. A message without one
(a heartbeat, a status text) takes the latest vehicle time read before it.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.decision.gain import TERMS, DecisionRecord
from companion.dialect import mavlink, mavutil
from companion.link.codec import AssembledScan, ScanAssembler, ned
from companion.link.statustext import StatusTextAssembler

__all__ = ["Look", "Text", "MissionLog", "read_tlog"]

_RESULTS = {
    mavlink.AUV_CAMERA_RESULT_CONFIRMED: "confirmed",
    mavlink.AUV_CAMERA_RESULT_NOTHING: "nothing",
    mavlink.AUV_CAMERA_RESULT_OUT_OF_RANGE: "out of range",
}


@dataclass
class Look:
    """One camera request and its verdict (``result`` None: never answered)."""

    time: float
    request_id: int
    position: np.ndarray
    result: str | None = None
    judged: np.ndarray | None = None
    distance: float | None = None


@dataclass(frozen=True)
class Text:
    """A ``STATUSTEXT``: vehicle time (s), severity, text, sender component."""

    time: float
    severity: int
    text: str
    component: int


@dataclass
class MissionLog:
    """Everything the review uses from one log (see the module notes)."""

    path: Path
    sysid: int | None = None
    vehicle: str = ""
    scans: list[AssembledScan] = field(default_factory=list)
    positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    setpoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    looks: list[Look] = field(default_factory=list)
    modes: list[tuple[float, str, bool]] = field(default_factory=list)
    texts: list[Text] = field(default_factory=list)
    decisions: list[tuple[float, DecisionRecord]] = field(default_factory=list)
    counts: Counter = field(default_factory=Counter)
    dropped: Counter = field(default_factory=Counter)
    lost_scans: int = 0
    lost_contacts: int = 0

    @property
    def messages(self) -> int:
        return sum(self.counts.values())


class _Reader:
    """Folds the messages of one log into a :class:`MissionLog`."""

    def __init__(self, path: Path) -> None:
        self.log = MissionLog(path)
        self.now = 0.0
        self.assembler = ScanAssembler()
        self.texts = StatusTextAssembler()
        self.positions: list[tuple[float, float, float, float]] = []
        self.setpoints: list[tuple[float, float, float, float]] = []
        self.looks: dict[int, Look] = {}
        self.vehicle: tuple[int, int] | None = None

    def add(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        self.log.counts[kind] += 1
        t_ms = getattr(msg, "time_boot_ms", None)
        if t_ms is not None:
            self.now = max(self.now, t_ms / 1000.0)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        handler = getattr(self, "_" + kind.lower(), None)
        if handler is not None:
            handler(msg, src)

    def _heartbeat(self, msg: Any, src: tuple[int, int]) -> None:
        if self.vehicle is None and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
            self.vehicle = src
            self.log.sysid = src[0]
            self.log.vehicle = mavlink.enums["MAV_TYPE"][msg.type].name
        if src != self.vehicle:
            return
        mode = mavutil.mode_string_v10(msg)
        armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if not self.log.modes or self.log.modes[-1][1:] != (mode, armed):
            self.log.modes.append((self.now, mode, armed))

    def _local_position_ned(self, msg: Any, src: tuple[int, int]) -> None:
        if src == self.vehicle:
            self.positions.append((msg.time_boot_ms / 1000.0, msg.x, msg.y, msg.z))

    def _set_position_target_local_ned(self, msg: Any, src: tuple[int, int]) -> None:
        self.setpoints.append((msg.time_boot_ms / 1000.0, msg.x, msg.y, msg.z))

    def _auv_sonar_scan(self, msg: Any, src: tuple[int, int]) -> None:
        # expired by the sonar's own clock: the log's latest time may be the autopilot's, well
        # ahead when the sonar's frames came in a burst, and would finish a scan before its
        # contacts, logged just after it, are read (in flight they were read in one go)
        self.log.scans.extend(self.assembler.add(msg))
        self.log.scans.extend(self.assembler.expire(int(msg.time_boot_ms)))

    _auv_sonar_contact = _auv_sonar_contacts = _auv_sonar_scan

    def _auv_camera_request(self, msg: Any, src: tuple[int, int]) -> None:
        self.looks[msg.request_id] = Look(msg.time_boot_ms / 1000.0, msg.request_id, ned(msg))

    def _auv_camera_verdict(self, msg: Any, src: tuple[int, int]) -> None:
        look = self.looks.get(msg.request_id)
        if look is None:  # the request is not in this log (a ground station's view)
            look = self.looks[msg.request_id] = Look(msg.time_boot_ms / 1000.0, msg.request_id, ned(msg))
        look.result = _RESULTS.get(msg.result, f"result {msg.result}")
        look.judged, look.distance = ned(msg), float(msg.distance)

    def _auv_decision(self, msg: Any, src: tuple[int, int]) -> None:
        values = list(msg.contributions)
        if not (msg.term_count <= len(values) and np.all(np.isfinite([msg.gain, *values]))):
            self.log.dropped["AUV_DECISION"] += 1
            return
        n = msg.term_count
        names = [*TERMS, *(f"term {i}" for i in range(len(TERMS), len(values)))][:n]
        record = DecisionRecord(int(msg.step), (msg.cell_i, msg.cell_j, msg.cell_k), int(msg.phase),
                                float(msg.gain), dict(zip(names, values[:n], strict=True)))
        self.log.decisions.append((msg.time_boot_ms / 1000.0, record))

    def _statustext(self, msg: Any, src: tuple[int, int]) -> None:
        text = self.texts.add(msg)
        if text is not None:
            self.log.texts.append(Text(self.now, int(msg.severity), text, src[1]))

    def finish(self) -> MissionLog:
        log = self.log
        log.scans.extend(self.assembler.flush())
        log.scans.sort(key=lambda a: a.time_ms)  # the order they were taken (a late one arrives late)
        log.lost_scans, log.lost_contacts = self.assembler.lost_scans, self.assembler.lost_contacts
        log.positions = np.array(self.positions, dtype=float).reshape(-1, 4)
        log.setpoints = np.array(self.setpoints, dtype=float).reshape(-1, 4)
        log.looks = sorted(self.looks.values(), key=lambda lk: (lk.time, lk.request_id))
        return log


def read_tlog(path: Path, on_progress: Callable[[float], None] | None = None) -> MissionLog:
    """Read ``path`` (a ``.tlog``); ``on_progress(fraction read)`` now and then.

    Raises ValueError when the file cannot be opened or holds no MAVLink message.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such log file")
    size = max(path.stat().st_size, 1)
    try:
        mlog = mavutil.mavlink_connection(str(path), notimestamps=False)
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc}") from exc
    reader = _Reader(path)
    try:
        n = 0
        while (msg := mlog.recv_match()) is not None:
            reader.add(msg)
            n += 1
            if on_progress is not None and n % 20000 == 0:
                on_progress(min(mlog.f.tell() / size, 1.0))
    except Exception as exc:  # pymavlink raises its own parse errors on a damaged tail
        raise ValueError(f"{path}: not a readable .tlog ({type(exc).__name__}: {exc})") from exc
    finally:
        mlog.close()
    log = reader.finish()
    if log.messages == 0:
        raise ValueError(f"{path}: holds no MAVLink 2 message; is it a .tlog?")
    if on_progress is not None:
        on_progress(1.0)
    return log
