"""Codec: the dialect's sonar and camera messages <-> :mod:`companion.observations`.

A sonar scan arrives as one ``AUV_SONAR_SCAN`` summary and ``contact_count``
contacts with its ``scan_id``, each in an ``AUV_SONAR_CONTACT`` or up to
:data:`CONTACTS_PER_FRAME` of them in an ``AUV_SONAR_CONTACTS``, whose contacts
are read as the ``AUV_SONAR_CONTACT`` messages that would carry them
(:func:`contacts_of`; ``docs/dialect.md``).
:class:`ScanAssembler` turns that stream into :class:`AssembledScan` objects
over a link that loses, duplicates, delays and reorders frames, or carries the
sonar apart from the autopilot:

* several scans may be pending at once, keyed by ``scan_id``; a contact joins
  its scan by ``scan_id`` and ``index``, in whatever order the frames come. A
  contact whose summary has not come yet is kept (a bounded number, for at
  most the timeout) and joins the scan when the summary arrives;
* a scan is complete when all ``contact_count`` contacts have arrived; it is
  returned by the :meth:`~ScanAssembler.add` call that completes it (at once
  for a scan with no contacts);
* a pending scan is finished as *incomplete* only when it is older than the
  timeout (:meth:`~ScanAssembler.expire`) or when the caller says nothing more
  is coming (:meth:`~ScanAssembler.flush`). The timeout runs on the *sensor's*
  clock, the newest stamp of its own frames (never ahead of the vehicle's): a
  sonar on its own link that lags the autopilot's telemetry, or a sensor
  process the machine keeps waiting, loses nothing by it. Only a sensor gone
  quiet is judged by the vehicle's clock alone, after
  :data:`QUIET_TIMEOUTS` timeouts;
* a gap in ``scan_id`` counts lost scans; a scan from the gap that arrives
  late is still delivered and then no longer counts as lost.

Scans are returned in the order they finish, not in ``scan_id`` order: a late
scan comes after newer ones. Each carries its own time and sensor pose, which
is what a receiver applies it with.

An incomplete scan must not reach the probability map as it is: the map would
read the lost contacts as "nothing there" in the cells they came from.
:attr:`AssembledScan.scan` is therefore None for an incomplete scan (the
search then steps without a scan, as if the sonar had not pinged).

Positions are float32 on the wire and float64 here; times are ``time_boot_ms``
on the wire and seconds here.

**Validation.** :func:`check_fields` says what is wrong with the fields of a
received message, before anything acts on it: a non-finite number, a
position far outside the area (:class:`FieldLimits`: the area widened by the
sonar's range for poses, by the longest plausible range again for contacts
and verdicts), a range, radius or sigma that no sonar reports, a
probability outside [0, 1], an unknown enum value, more contacts than a
scan can hold. The assembler itself refuses contacts that cannot belong to
any scan it may still see: an ``index`` at or past the summary's
``contact_count``, a ``time_boot_ms`` other than their pending summary's, or
a ``scan_id`` further ahead of the newest than :data:`MAX_PENDING`; these go
to its ``rejections`` (and, as before, to ``orphans``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from itertools import chain
from typing import Any

import numpy as np

from companion.dialect import CONTACTS_PER_FRAME, mavlink
from companion.link.statustext import Rejections
from companion.observations import KIND_OBSTACLE, KIND_TARGET, Scan, Verdict

__all__ = [
    "AssembledScan", "CONTACTS_PER_FRAME", "ContactFrame", "DEFAULT_TIMEOUT_MS", "FieldLimits",
    "ID_WINDOW", "MAX_EARLY_CONTACTS", "MAX_PENDING", "MAX_SONAR_RANGE", "QUIET_TIMEOUTS",
    "SCAN_ID_MODULUS", "ScanAssembler", "check_fields", "contacts_of",
    "verdict_from_msg", "ned",
]

SCAN_ID_MODULUS = 1 << 32
"""``scan_id`` is uint32 in both sonar messages; ids are compared modulo this (they wrap)."""

ID_WINDOW = 256
"""How many scan ids, back from the newest, the assembler remembers (finished, lost)."""

MAX_PENDING = 64
"""At most this many scans wait for contacts; one more finishes the oldest at once."""

MAX_EARLY_CONTACTS = 256
"""At most this many contacts wait for their summary; one more drops the oldest (an orphan)."""

DEFAULT_TIMEOUT_MS = 1000
"""Vehicle ms a scan waits for its missing contacts (the software vehicle scans at 1 Hz)."""

QUIET_TIMEOUTS = 5
"""With no newer frame from the sensor, a scan waits this many timeouts of the vehicle's clock."""


MAX_SONAR_RANGE = 1000.0
"""m: the longest range, obstacle radius or contact sigma a scan may report (the software
vehicle's ``SIM_SONAR_RNG`` goes up to this)."""

MAX_SPEED = 100.0
"""m/s: a reported velocity component beyond this is no vehicle's."""

_CAMERA_RESULTS = (mavlink.AUV_CAMERA_RESULT_NOTHING, mavlink.AUV_CAMERA_RESULT_CONFIRMED,
                   mavlink.AUV_CAMERA_RESULT_OUT_OF_RANGE)


@dataclass(frozen=True)
class FieldLimits:
    """What positions and counts a received message may carry (see the module docstring).

    ``lo``/``hi``: the box (NED m) a reported pose must lie in; contacts and
    verdicts may lie :data:`MAX_SONAR_RANGE` further out; ``max_contacts``:
    the most contacts a scan may announce.
    """

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    max_contacts: int

    @classmethod
    def of(cls, origin: Iterable[float], size: Iterable[float], margin: float,
           max_contacts: int) -> FieldLimits:
        """The area at ``origin`` of ``size`` widened by ``margin`` (m) on every side."""
        lo = tuple(float(o) - margin for o in origin)
        hi = tuple(float(o) + float(s) + margin for o, s in zip(origin, size, strict=True))
        return cls(lo, hi, max_contacts)  # type: ignore[arg-type]

    def inside(self, msg: Any, margin: float = 0.0) -> bool:
        """``msg.x, y, z`` within the box widened by ``margin`` (m)."""
        return self.contains(msg.x, msg.y, msg.z, margin)

    def contains(self, x: float, y: float, z: float, margin: float = 0.0) -> bool:
        """NED point ``x, y, z`` within the box widened by ``margin`` (m)."""
        (l0, l1, l2), (h0, h1, h2) = self.lo, self.hi
        return (l0 - margin <= x <= h0 + margin and l1 - margin <= y <= h1 + margin
                and l2 - margin <= z <= h2 + margin)


def _finite(msg: Any, *names: str) -> bool:
    return all(math.isfinite(getattr(msg, n)) for n in names)


def _contacts_fault(xs: Sequence[float], ys: Sequence[float], zs: Sequence[float],
                    sigmas: Sequence[float], radii: Sequence[float], last_index: int,
                    limits: FieldLimits) -> str | None:
    """What is wrong with contacts (the fields of one ``AUV_SONAR_CONTACT`` as 1-tuples, or
    those of a frame's contacts, the last at ``last_index``), None if nothing. Plain floats:
    a frame holds at most ten. Once all are finite, every contact is in the box when the
    corners of their bounding box are, and every size in range when the least and the
    greatest are."""
    if not all(map(math.isfinite, chain(xs, ys, zs, sigmas, radii))):
        return "not_finite"
    m = MAX_SONAR_RANGE
    if not (limits.contains(min(xs), min(ys), min(zs), m)
            and limits.contains(max(xs), max(ys), max(zs), m)):
        return "out_of_area"
    if not (0.0 <= min(sigmas) and max(sigmas) <= m and 0.0 <= min(radii) and max(radii) <= m):
        return "bad_size"
    return "bad_index" if last_index >= limits.max_contacts else None


@dataclass(frozen=True)
class ContactFrame:
    """One contact of an ``AUV_SONAR_CONTACTS``, with the fields of the ``AUV_SONAR_CONTACT``
    that would carry it alone (:func:`contacts_of`): whatever reads one reads the other."""

    time_boot_ms: int
    scan_id: int
    index: int
    kind: int
    x: float
    y: float
    z: float
    sigma: float
    radius: float

    @staticmethod
    def get_type() -> str:
        return "AUV_SONAR_CONTACT"


def _carried(msg: Any) -> int:
    """How many contacts an ``AUV_SONAR_CONTACTS`` carries: its ``count``, at most
    :data:`CONTACTS_PER_FRAME`."""
    return min(int(msg.count), CONTACTS_PER_FRAME)


def _contact(msg: Any, j: int) -> ContactFrame:
    """Contact ``j`` of the ``AUV_SONAR_CONTACTS`` ``msg``, as an ``AUV_SONAR_CONTACT``."""
    return ContactFrame(int(msg.time_boot_ms), int(msg.scan_id), int(msg.first_index) + j,
                        int(msg.kind[j]), msg.x[j], msg.y[j], msg.z[j], msg.sigma[j],
                        msg.radius[j])


def contacts_of(msg: Any) -> list[ContactFrame]:
    """The contacts an ``AUV_SONAR_CONTACTS`` carries (its first ``count`` entries, at most
    :data:`CONTACTS_PER_FRAME`), each as an ``AUV_SONAR_CONTACT`` would carry it."""
    return [_contact(msg, j) for j in range(_carried(msg))]


def check_fields(msg: Any, limits: FieldLimits) -> str | None:
    """What is wrong with the fields of a received ``msg`` (a short reason), None if nothing.

    Checks the dialect's sonar and camera messages, ``LOCAL_POSITION_NED`` and
    ``ATTITUDE``; other types have nothing checked here. An ``AUV_SONAR_CONTACTS`` is wrong
    when its ``count`` is not 1 to :data:`CONTACTS_PER_FRAME` or any contact it carries is
    (as that contact's ``AUV_SONAR_CONTACT`` would be).
    """
    kind = msg.get_type()
    if kind == "AUV_SONAR_SCAN":
        if not _finite(msg, "x", "y", "z", "range", "pd", "pf"):
            return "not_finite"
        if not limits.inside(msg):
            return "out_of_area"
        if not 0.0 < msg.range <= MAX_SONAR_RANGE:
            return "bad_range"
        if not (0.0 <= msg.pd <= 1.0 and 0.0 <= msg.pf <= 1.0):
            return "bad_probability"
        if msg.contact_count > limits.max_contacts:
            return "too_many_contacts"
    elif kind == "AUV_SONAR_CONTACT":
        return _contacts_fault((msg.x,), (msg.y,), (msg.z,), (msg.sigma,), (msg.radius,),
                               msg.index, limits)
    elif kind == "AUV_SONAR_CONTACTS":
        n = msg.count
        if not 1 <= n <= CONTACTS_PER_FRAME:
            return "bad_count"
        return _contacts_fault(msg.x[:n], msg.y[:n], msg.z[:n], msg.sigma[:n], msg.radius[:n],
                               msg.first_index + n - 1, limits)
    elif kind == "AUV_CAMERA_VERDICT":
        if not _finite(msg, "x", "y", "z") or math.isnan(msg.distance):
            return "not_finite"
        if msg.result not in _CAMERA_RESULTS:
            return "bad_result"
        if not limits.inside(msg, MAX_SONAR_RANGE):
            return "out_of_area"
        if msg.distance < 0.0:
            return "bad_distance"
    elif kind == "LOCAL_POSITION_NED":
        if not _finite(msg, "x", "y", "z", "vx", "vy", "vz"):
            return "not_finite"
        if not limits.inside(msg):
            return "out_of_area"
        if max(abs(msg.vx), abs(msg.vy), abs(msg.vz)) > MAX_SPEED:
            return "bad_velocity"
    elif kind == "ATTITUDE":
        if not _finite(msg, "roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"):
            return "not_finite"
        if max(abs(msg.roll), abs(msg.pitch), abs(msg.yaw)) > 2.0 * math.pi:
            return "bad_angle"
    return None


def ned(msg: Any) -> np.ndarray:
    """The ``x, y, z`` fields of ``msg`` as a float64 NED vector (m)."""
    return np.array([msg.x, msg.y, msg.z], dtype=float)


#: one contact as the assembler keeps it: x, y, z, sigma, radius (m), ContactKind value
_Row = tuple[float, float, float, float, float, int]


def _row(x: float, y: float, z: float, sigma: float, radius: float, kind: int) -> _Row:
    """A contact's fields (``kind`` the dialect's) as a :data:`_Row` (unknown kinds are
    target candidates)."""
    k = KIND_OBSTACLE if kind == mavlink.AUV_CONTACT_KIND_OBSTACLE else KIND_TARGET
    return float(x), float(y), float(z), float(sigma), float(radius), k


def _row_of(msg: Any) -> _Row:
    """An ``AUV_SONAR_CONTACT`` as a :data:`_Row`."""
    return _row(msg.x, msg.y, msg.z, msg.sigma, msg.radius, msg.kind)


def _scan(summary: Any, rows: list[_Row]) -> Scan:
    """The :class:`Scan` of ``summary`` with the contacts ``rows`` (in index order)."""
    a = np.array(rows, dtype=float).reshape(-1, 6)
    return Scan(summary.time_boot_ms / 1000.0, ned(summary), float(summary.range), a[:, :3],
                a[:, 3], a[:, 5].astype(np.int64), a[:, 4])


def verdict_from_msg(msg: Any) -> Verdict | None:
    """An ``AUV_CAMERA_VERDICT`` as a :class:`Verdict`; None for "out of range" (no verdict)."""
    if msg.result == mavlink.AUV_CAMERA_RESULT_OUT_OF_RANGE:
        return None
    return Verdict(time=msg.time_boot_ms / 1000.0, position=ned(msg),
                   confirmed=msg.result == mavlink.AUV_CAMERA_RESULT_CONFIRMED)


def _delta(a: int, b: int) -> int:
    """``a - b`` for scan ids, modulo :data:`SCAN_ID_MODULUS`: in [-2**31, 2**31)."""
    half = SCAN_ID_MODULUS // 2
    return (a - b + half) % SCAN_ID_MODULUS - half


@dataclass(frozen=True)
class AssembledScan:
    """One scan off the wire: ids, vehicle time (ms), sensor pose, and the Scan if complete.

    ``expected`` is the summary's ``contact_count``, ``lost_contacts`` how many
    of them never arrived (0 when complete).
    """

    scan_id: int
    time_ms: int
    position: np.ndarray
    expected: int
    lost_contacts: int
    scan: Scan | None

    @property
    def complete(self) -> bool:
        return self.scan is not None


@dataclass
class _Pending:
    """A scan whose summary has come: its contacts so far, by index."""

    summary: Any
    contacts: dict[int, _Row]


@dataclass
class _Early:
    """Contacts, by index, of a scan whose summary has not come; ``time_ms`` their stamp."""

    time_ms: int
    contacts: dict[int, _Row]


@dataclass(frozen=True)
class _Finished:
    """What is remembered of a finished scan: its stamp, count, and which contacts it got."""

    time_ms: int
    expected: int
    received: int  # bit i set: contact i was applied


class ScanAssembler:
    """Feed every scan/contact message to :meth:`add`; it returns the scans it completes.

    Call :meth:`expire` with the vehicle's time (ms) as it advances to finish
    scans whose contacts are overdue (by the sensor's own clock, see the
    module docstring), and :meth:`flush` when nothing more is
    coming. A scan is finished exactly once; all three return scans in the
    order they finish.

    Interpreted: of ``AUV_SONAR_SCAN``, ``scan_id``, ``time_boot_ms``,
    ``contact_count``, ``x, y, z`` and ``range`` (``pd``, ``pf`` are not used);
    of ``AUV_SONAR_CONTACT``, ``scan_id``, ``index`` (matched against the
    summary), ``time_boot_ms`` (how long it may wait for its summary) and
    ``kind, x, y, z, sigma, radius`` (unknown kinds are target candidates); an
    ``AUV_SONAR_CONTACTS`` as the ``AUV_SONAR_CONTACT`` of each contact it
    carries (:func:`contacts_of`). Other message types are ignored.

    ``scan_id`` is judged against the newest id seen, modulo
    :data:`SCAN_ID_MODULUS` (so the uint32 wrap is seamless), within
    :data:`ID_WINDOW` ids of it. A summary further back than that is too old to
    tell from a duplicate and is dropped as one. A summary *behind* the newest
    but stamped *later* than it, or one with a remembered id and another
    ``time_boot_ms``, means the sender restarted its count: the assembler
    starts a new sequence there (pending scans are finished incomplete, ids of
    the old sequence are forgotten; nothing is counted lost). A vehicle reboot
    (``time_boot_ms`` restarting too) is not detected.

    Counters (only ever read, never reset):

    * ``lost_scans`` — scan ids skipped between the lowest and the newest seen
      (gaps in ``scan_id``); a skipped scan that arrives late is taken off
      again, so this counts the scans not (yet) received;
    * ``lost_contacts`` — contacts missing from finished scans (the sum of
      :attr:`AssembledScan.lost_contacts`);
    * ``orphans`` — contacts that belong to no scan: an ``index`` beyond the
      summary's ``contact_count``, a scan id older than the window, or a
      contact whose summary did not come in time (timeout, :meth:`flush`) or
      that was dropped to keep at most :data:`MAX_EARLY_CONTACTS` waiting;
    * ``duplicates`` — frames received again and ignored: a summary of a scan
      pending or finished, a contact already applied (or already waiting);
    * ``late_contacts`` — contacts, never received before, of a scan already
      finished (incomplete): dropped, the scan has gone;
    * ``resyncs`` — :meth:`resync` calls.

    Contacts that cannot belong to a scan it may see (an ``index`` at or past
    the ``contact_count``, a ``time_boot_ms`` other than their pending scan's,
    a ``scan_id`` more than :data:`MAX_PENDING` ids ahead of the newest) are
    also dropped into ``rejections`` (a :class:`Rejections`, when given) under
    ``AUV_SONAR_CONTACT:bad_index``, ``:time_mismatch`` and ``:unknown_scan``.

    Every contact frame received is therefore applied, waiting for its
    summary, or counted once in ``orphans``, ``duplicates`` or
    ``late_contacts``; every summary received is delivered once (when it
    finishes) or counted in ``duplicates``.
    """

    def __init__(self, timeout_ms: int = DEFAULT_TIMEOUT_MS,
                 rejections: Rejections | None = None) -> None:
        if isinstance(timeout_ms, bool) or not isinstance(timeout_ms, int):
            raise TypeError(f"timeout_ms must be an int (vehicle ms), got {timeout_ms!r}")
        if timeout_ms <= 0:
            raise ValueError(f"timeout_ms must be > 0, got {timeout_ms}")
        self.timeout_ms = timeout_ms
        self.rejections = rejections
        self._pending: dict[int, _Pending] = {}
        self._early: dict[int, _Early] = {}
        self._early_count = 0
        self._finished: dict[int, _Finished] = {}
        self._missing: set[int] = set()
        self._newest: tuple[int, int] | None = None  # (scan_id, time_boot_ms) of the newest scan
        self._lowest = 0  # lowest scan_id of the sequence still in the window
        self._sensor_ms: int | None = None  # the newest time_boot_ms of the sequence's frames
        self.lost_scans = self.lost_contacts = self.orphans = 0
        self.duplicates = self.late_contacts = self.resyncs = 0

    @property
    def pending_time_ms(self) -> int | None:
        """``time_boot_ms`` of the oldest scan still waiting for contacts, None if none."""
        return min((p.summary.time_boot_ms for p in self._pending.values()), default=None)

    def add(self, msg: Any) -> list[AssembledScan]:
        """Fold one ``AUV_SONAR_SCAN``, ``AUV_SONAR_CONTACT`` or ``AUV_SONAR_CONTACTS`` (each of
        its contacts as an ``AUV_SONAR_CONTACT``) in (other types: ignored).

        Returns the scans this message finished: the scan it completed, and,
        when a summary arrives, any pending scans it forced out (a restarted
        sequence, more than :data:`MAX_PENDING` waiting).
        """
        kind = msg.get_type()
        if kind == "AUV_SONAR_SCAN":
            out = self._add_summary(msg)
        elif kind == "AUV_SONAR_CONTACT":
            if self.refuse(msg):
                return []
            out = self._add_contact(msg)
        elif kind == "AUV_SONAR_CONTACTS":
            out = self._add_frame(msg)
        else:
            return []
        t = int(msg.time_boot_ms)
        self._sensor_ms = t if self._sensor_ms is None else max(self._sensor_ms, t)
        return out

    def expire(self, now_ms: int) -> list[AssembledScan]:
        """Finish the pending scans more than ``timeout_ms`` old, oldest first.

        ``now_ms`` is the vehicle's current ``time_boot_ms``. A scan is that
        old when the sensor has sent a frame stamped ``timeout_ms`` after it
        (and ``now_ms`` is as late), or, with no such frame, when ``now_ms`` is
        :data:`QUIET_TIMEOUTS` timeouts after it. Those scans are finished
        incomplete (a complete scan is never pending). Contacts that have
        waited as long for their summary are dropped as orphans.
        """
        sensor = now_ms if self._sensor_ms is None else min(now_ms, self._sensor_ms)
        cutoff = max(sensor - self.timeout_ms, now_ms - QUIET_TIMEOUTS * self.timeout_ms)
        for sid in [sid for sid, e in self._early.items() if e.time_ms < cutoff]:
            self._drop_early(sid)
        return self._finish_all(sid for sid, p in self._pending.items() if p.summary.time_boot_ms < cutoff)

    def resync(self) -> list[AssembledScan]:
        """Forget every scan id seen (pending scans finished first, as :meth:`flush`): the next
        summary starts a new sequence, even one of a scan already finished. For a lockstep
        exchange found stuck; counted in ``resyncs``."""
        self.resyncs += 1
        out = self.flush()
        self._finished.clear()
        self._missing.clear()
        self._newest = self._sensor_ms = None
        return out

    def flush(self) -> list[AssembledScan]:
        """Finish every pending scan now (incomplete if contacts are missing), oldest first.

        For when nothing more is coming (the end of a log, a quiet link in
        lockstep): contacts still waiting for their summary become orphans.
        """
        for sid in list(self._early):
            self._drop_early(sid)
        return self._finish_all(self._pending)

    # --- summaries -------------------------------------------------------------------------

    def _add_summary(self, msg: Any) -> list[AssembledScan]:
        sid, t = int(msg.scan_id), int(msg.time_boot_ms)
        known = self._known_time(sid)
        if known == t:
            self.duplicates += 1
            return []
        out: list[AssembledScan] = []
        if self._newest is None or known is not None:
            out += self._start_sequence(sid, t)
        else:
            d = _delta(sid, self._newest[0])
            if d < 0 and t > self._newest[1]:
                out += self._start_sequence(sid, t)
            elif d > 0:
                self._advance(sid, t, d)
            elif d > -ID_WINDOW:
                self._arrived_late(sid)
            else:
                self.duplicates += 1
                return out
        p = self._pending[sid] = _Pending(msg, {})
        early = self._early.pop(sid, None)
        if early is not None:
            self._early_count -= len(early.contacts)
            for i, c in early.contacts.items():
                if early.time_ms != t:
                    self._reject("time_mismatch", sid, i, early.time_ms)
                elif i < msg.contact_count:
                    p.contacts[i] = c
                else:
                    self._reject("bad_index", sid, i, t)
        out += self._finish_if_complete(sid)
        if len(self._pending) > MAX_PENDING:
            out += self._finish_all(self._pending, limit=len(self._pending) - MAX_PENDING)
        return out

    def _known_time(self, sid: int) -> int | None:
        """``time_boot_ms`` of the pending or remembered finished scan ``sid``, None if neither."""
        p = self._pending.get(sid)
        if p is not None:
            return int(p.summary.time_boot_ms)
        f = self._finished.get(sid)
        return None if f is None else f.time_ms

    def _start_sequence(self, sid: int, t: int) -> list[AssembledScan]:
        """Begin a sequence of scan ids at ``sid`` (the first summary, or the sender restarted)."""
        out = self._finish_all(self._pending)
        self._finished.clear()
        self._missing.clear()
        self._newest, self._lowest = (sid, t), sid
        self._sensor_ms = t
        return out

    def _advance(self, sid: int, t: int, d: int) -> None:
        """``sid`` is ``d`` > 0 ids past the newest: slide the window, count the gap as lost."""
        assert self._newest is not None
        newest = self._newest[0]
        for k in range(min(d, ID_WINDOW)):  # the ids leaving the window
            gone = (newest - ID_WINDOW + 1 + k) % SCAN_ID_MODULUS
            self._missing.discard(gone)
            self._finished.pop(gone, None)
        self.lost_scans += d - 1
        self._missing.update((newest + k) % SCAN_ID_MODULUS for k in range(max(1, d - ID_WINDOW + 1), d))
        self._newest = (sid, t)
        start = (sid - ID_WINDOW + 1) % SCAN_ID_MODULUS
        if _delta(self._lowest, start) < 0:
            self._lowest = start

    def _arrived_late(self, sid: int) -> None:
        """``sid`` is behind the newest, within the window, and was never seen."""
        if sid in self._missing:
            self._missing.discard(sid)
            self.lost_scans -= 1
        elif _delta(sid, self._lowest) < 0:  # before the first one seen: the ids between were lost
            gap = _delta(self._lowest, sid) - 1
            self.lost_scans += gap
            self._missing.update((sid + k) % SCAN_ID_MODULUS for k in range(1, gap + 1))
            self._lowest = sid

    # --- contacts --------------------------------------------------------------------------

    def _reject(self, reason: str, sid: int, index: int, time_ms: int) -> None:
        """A contact that belongs to no scan it can see: an orphan, and a rejection."""
        self.orphans += 1
        if self.rejections is not None:
            self.rejections.drop(f"AUV_SONAR_CONTACT:{reason}",
                                 f"scan {sid} index {index} t {time_ms} ms")

    def contact_fault(self, msg: Any) -> str | None:
        """Why :meth:`add` would refuse the ``AUV_SONAR_CONTACT`` ``msg`` (None: it would not).

        Changes nothing: a receiver asks before the contact's stamp moves its clock, so that a
        refused contact changes nothing but the rejection count. Refused: a stamp other than
        its scan's (``time_mismatch``), an index beyond its scan's count (``bad_index``), a scan
        id too far ahead of the newest summary to be waited for (``unknown_scan``)."""
        sid, i = int(msg.scan_id), int(msg.index)
        p = self._pending.get(sid)
        if p is not None:
            if msg.time_boot_ms != p.summary.time_boot_ms:
                return "time_mismatch"
            return "bad_index" if i >= p.summary.contact_count else None
        f = self._finished.get(sid)
        if f is not None:
            return "bad_index" if i >= f.expected else None
        if self._newest is not None:
            d = _delta(sid, self._newest[0])
            if d <= -ID_WINDOW:
                return None  # an orphan of a scan long gone: counted, not refused
            if d > MAX_PENDING:
                return "unknown_scan"
        e = self._early.get(sid)
        return "time_mismatch" if e is not None and e.time_ms != msg.time_boot_ms else None

    def refuse(self, msg: Any) -> bool:
        """Count the contact ``msg`` refused if :meth:`contact_fault` finds a fault. An
        ``AUV_SONAR_CONTACTS`` is refused whole, each of its contacts counted, when its first
        contact is (they share one scan and stamp and their indices rise: then all are); when
        not, :meth:`add` refuses those of its contacts that are."""
        if msg.get_type() == "AUV_SONAR_CONTACTS":
            if _carried(msg) < 1 or self.contact_fault(_contact(msg, 0)) is None:
                return False
            for c in contacts_of(msg):
                self.refuse(c)
            return True
        reason = self.contact_fault(msg)
        if reason is not None:
            self._reject(reason, int(msg.scan_id), int(msg.index), int(msg.time_boot_ms))
        return reason is not None

    def _add_frame(self, msg: Any) -> list[AssembledScan]:
        """An ``AUV_SONAR_CONTACTS``: each of its contacts as its own ``AUV_SONAR_CONTACT``
        (refused or added). When they are all new contacts of a pending scan with the frame's
        stamp (a frame in order, the common case), nothing can refuse them and only the last
        can complete the scan: they are added at once, without a message object each."""
        sid, first, n = int(msg.scan_id), int(msg.first_index), _carried(msg)
        p = self._pending.get(sid)
        if p is None or msg.time_boot_ms != p.summary.time_boot_ms \
                or first + n > p.summary.contact_count \
                or any(first + j in p.contacts for j in range(n)):
            return [s for c in contacts_of(msg) if not self.refuse(c) for s in self._add_contact(c)]
        p.contacts.update(zip(range(first, first + n), map(
            _row, msg.x[:n], msg.y[:n], msg.z[:n], msg.sigma[:n], msg.radius[:n], msg.kind[:n]),
            strict=True))
        return self._finish_if_complete(sid)

    def _add_contact(self, msg: Any) -> list[AssembledScan]:
        """A contact :meth:`contact_fault` found nothing wrong with."""
        sid, i = int(msg.scan_id), int(msg.index)
        p = self._pending.get(sid)
        if p is not None:
            if i in p.contacts:
                self.duplicates += 1
                return []
            p.contacts[i] = _row_of(msg)
            return self._finish_if_complete(sid)
        f = self._finished.get(sid)
        if f is not None:
            if f.received >> i & 1:
                self.duplicates += 1
            else:
                self.late_contacts += 1
        elif self._newest is not None and _delta(sid, self._newest[0]) <= -ID_WINDOW:
            self.orphans += 1
        else:
            self._keep_early(sid, i, msg)
        return []

    def _keep_early(self, sid: int, index: int, msg: Any) -> None:
        """Keep a contact until its summary comes (bounded: the oldest waiting is dropped)."""
        e = self._early.setdefault(sid, _Early(int(msg.time_boot_ms), {}))
        if index in e.contacts:
            self.duplicates += 1
            return
        e.contacts[index] = _row_of(msg)
        self._early_count += 1
        if self._early_count > MAX_EARLY_CONTACTS:
            oldest_sid = next(iter(self._early))
            oldest = self._early[oldest_sid]
            del oldest.contacts[next(iter(oldest.contacts))]
            self._early_count -= 1
            self.orphans += 1
            if not oldest.contacts:
                del self._early[oldest_sid]

    def _drop_early(self, sid: int) -> None:
        """Give up on the contacts waiting for summary ``sid``: they are orphans."""
        n = len(self._early.pop(sid).contacts)
        self._early_count -= n
        self.orphans += n

    # --- finishing -------------------------------------------------------------------------

    def _finish_if_complete(self, sid: int) -> list[AssembledScan]:
        p = self._pending[sid]
        return [self._finish(sid)] if len(p.contacts) == p.summary.contact_count else []

    def _finish_all(self, ids: Iterable[int], limit: int | None = None) -> list[AssembledScan]:
        """Finish the pending scans ``ids``, oldest (``time_boot_ms``, then id) first; ``limit`` of them."""
        newest = 0 if self._newest is None else self._newest[0]
        order = sorted(ids, key=lambda s: (self._pending[s].summary.time_boot_ms, _delta(s, newest)))
        return [self._finish(sid) for sid in order[:limit]]

    def _finish(self, sid: int) -> AssembledScan:
        """Take pending scan ``sid`` out, remember it, and assemble it (Scan only if complete)."""
        p = self._pending.pop(sid)
        s = p.summary
        lost = s.contact_count - len(p.contacts)
        self.lost_contacts += lost
        if self._newest is not None and _delta(sid, self._newest[0]) > -ID_WINDOW:
            self._finished[sid] = _Finished(int(s.time_boot_ms), int(s.contact_count),
                                            sum(1 << i for i in p.contacts))
        scan = None
        if lost == 0:
            scan = _scan(s, [p.contacts[i] for i in range(s.contact_count)])
        return AssembledScan(s.scan_id, s.time_boot_ms, ned(s), s.contact_count, lost, scan)
