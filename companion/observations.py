"""What the search core is told by its sensors: sonar scans, contacts, camera verdicts.

These are the in-process forms of the project's MAVLink dialect messages
(scan summary, contact, camera verdict; see ``docs/dialect.md``). Positions
are local NED metres, times are vehicle time in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from functools import cached_property

import numpy as np

from companion.geometry import finite_ned

__all__ = ["ContactKind", "Contact", "Scan", "Verdict"]


class ContactKind(IntEnum):
    """Kind of a sonar contact (values as in the dialect's enum)."""

    TARGET = 0  #: a target candidate (real or false)
    OBSTACLE = 1  #: an obstacle, with an estimated radius


@dataclass(frozen=True)
class Contact:
    """One sonar contact: NED position (m), 1-sigma position uncertainty (m), kind, radius (m)."""

    position: np.ndarray
    sigma: float
    kind: ContactKind = ContactKind.TARGET
    radius: float = 0.0


@dataclass(frozen=True)
class Scan:
    """One sonar scan: the volume looked at (a sphere) and every contact in it.

    ``position`` is the sensor's NED position (m) at ``time`` (s) and ``range``
    the radius looked at (m): every lattice point within it was in view, so a
    receiver knows which cells had no contact. ``contacts`` is complete for
    this scan (the dialect carries the count so lost contacts are noticed).
    """

    time: float
    position: np.ndarray
    range: float
    contacts: tuple[Contact, ...] = field(default_factory=tuple)

    @cached_property
    def targets(self) -> np.ndarray:
        """NED positions (k, 3) (m) of the TARGET contacts, read-only; computed once a scan (the
        maps and the suspect tracker both read them: hundreds a scan at 10 m cells). Raises
        ValueError on a non-finite position."""
        pts = [c.position for c in self.contacts if c.kind == ContactKind.TARGET]
        P = finite_ned(pts, "contact positions", many=True) if pts else np.empty((0, 3))
        P.setflags(write=False)
        return P


@dataclass(frozen=True)
class Verdict:
    """The camera's close-range verdict on the contact at ``position`` (NED m)."""

    time: float
    position: np.ndarray
    confirmed: bool
