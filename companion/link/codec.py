"""Codec: the dialect's sonar and camera messages <-> :mod:`companion.observations`.

A sonar scan arrives as one ``AUV_SONAR_SCAN`` summary followed by
``contact_count`` ``AUV_SONAR_CONTACT`` messages with its ``scan_id``
(``docs/dialect.md``). :class:`ScanAssembler` turns that stream into complete
:class:`~companion.observations.Scan` objects:

* a scan is complete when all its contacts have arrived (at once for a scan
  with no contacts);
* when the next summary arrives first, the pending scan is finished as
  *incomplete*: its missing contact indices were lost;
* a gap in ``scan_id`` counts lost scans.

An incomplete scan must not reach the probability map as it is: the map would
read the lost contacts as "nothing there" in the cells they came from.
:attr:`AssembledScan.scan` is therefore None for an incomplete scan (the
search then steps without a scan, as if the sonar had not pinged).

Positions are float32 on the wire and float64 here; times are ``time_boot_ms``
on the wire and seconds here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from companion.dialect import mavlink
from companion.observations import Contact, ContactKind, Scan, Verdict

__all__ = ["AssembledScan", "ScanAssembler", "contact_from_msg", "verdict_from_msg", "ned"]


def ned(msg: Any) -> np.ndarray:
    """The ``x, y, z`` fields of ``msg`` as a float64 NED vector (m)."""
    return np.array([msg.x, msg.y, msg.z], dtype=float)


def contact_from_msg(msg: Any) -> Contact:
    """An ``AUV_SONAR_CONTACT`` as a :class:`Contact` (unknown kinds are target candidates)."""
    kind = ContactKind.OBSTACLE if msg.kind == mavlink.AUV_CONTACT_KIND_OBSTACLE else ContactKind.TARGET
    return Contact(position=ned(msg), sigma=float(msg.sigma), kind=kind, radius=float(msg.radius))


def verdict_from_msg(msg: Any) -> Verdict | None:
    """An ``AUV_CAMERA_VERDICT`` as a :class:`Verdict`; None for "out of range" (no verdict)."""
    if msg.result == mavlink.AUV_CAMERA_RESULT_OUT_OF_RANGE:
        return None
    return Verdict(time=msg.time_boot_ms / 1000.0, position=ned(msg),
                   confirmed=msg.result == mavlink.AUV_CAMERA_RESULT_CONFIRMED)


@dataclass(frozen=True)
class AssembledScan:
    """One scan off the wire: ids, vehicle time (ms), sensor pose, and the Scan if complete."""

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
    summary: Any
    contacts: dict[int, Contact]


class ScanAssembler:
    """Feed every scan/contact message to :meth:`add`; it returns the scans finished by it.

    Counters: ``lost_scans`` (gaps in ``scan_id``), ``lost_contacts`` (missing
    from finished scans), ``orphans`` (contacts of no pending scan).
    """

    def __init__(self) -> None:
        self._pending: _Pending | None = None
        self._last_id: int | None = None
        self.lost_scans = self.lost_contacts = self.orphans = 0

    @property
    def pending_time_ms(self) -> int | None:
        """``time_boot_ms`` of the scan still waiting for contacts, None if none."""
        return None if self._pending is None else self._pending.summary.time_boot_ms

    def add(self, msg: Any) -> list[AssembledScan]:
        """Fold one ``AUV_SONAR_SCAN`` or ``AUV_SONAR_CONTACT`` in (other types: ignored)."""
        kind = msg.get_type()
        out: list[AssembledScan] = []
        if kind == "AUV_SONAR_SCAN":
            out += self.flush()
            if self._last_id is not None and msg.scan_id > self._last_id + 1:
                self.lost_scans += msg.scan_id - self._last_id - 1
            self._last_id = msg.scan_id
            self._pending = _Pending(msg, {})
        elif kind == "AUV_SONAR_CONTACT":
            p = self._pending
            if p is None or msg.scan_id != p.summary.scan_id or msg.index >= p.summary.contact_count:
                self.orphans += 1
                return out
            p.contacts[msg.index] = contact_from_msg(msg)
        else:
            return out
        p = self._pending
        if p is not None and len(p.contacts) == p.summary.contact_count:
            out += self.flush()
        return out

    def flush(self) -> list[AssembledScan]:
        """Finish the pending scan now (incomplete if contacts are missing); [] if none."""
        p, self._pending = self._pending, None
        if p is None:
            return []
        s = p.summary
        lost = s.contact_count - len(p.contacts)
        self.lost_contacts += lost
        scan = None
        if lost == 0:
            contacts = tuple(p.contacts[i] for i in range(s.contact_count))
            scan = Scan(time=s.time_boot_ms / 1000.0, position=ned(s), range=float(s.range),
                        contacts=contacts)
        return [AssembledScan(s.scan_id, s.time_boot_ms, ned(s), s.contact_count, lost, scan)]
