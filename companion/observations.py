"""What the search core is told by its sensors: sonar scans, contacts, camera verdicts.

These are the in-process forms of the project's MAVLink dialect messages
(scan summary, contact, camera verdict; see ``docs/dialect.md``). Positions
are local NED metres, times are vehicle time in seconds.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import IntEnum
from functools import cached_property

import numpy as np

from companion.geometry import finite_ned

__all__ = ["ContactKind", "KIND_TARGET", "KIND_OBSTACLE", "Contact", "Scan", "Verdict"]


class ContactKind(IntEnum):
    """Kind of a sonar contact (values as in the dialect's enum)."""

    TARGET = 0  #: a target candidate (real or false)
    OBSTACLE = 1  #: an obstacle, with an estimated radius


#: the kinds as plain ints, what a scan's ``kinds`` array holds: compare arrays with these
#: (numpy converts an IntEnum member slowly, ~7 us a comparison)
KIND_TARGET, KIND_OBSTACLE = int(ContactKind.TARGET), int(ContactKind.OBSTACLE)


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
    receiver knows which cells had no contact. The contacts are complete for
    this scan (the dialect carries the count so lost contacts are noticed) and
    held as arrays, a row each in the sensor's order: ``points`` (k, 3) NED
    positions (m), ``sigmas`` (k,) 1-sigma uncertainties (m), ``kinds`` (k,)
    :class:`ContactKind` values, ``radii`` (k,) (m). Arrays, not objects: at
    10 m cells a scan has hundreds of contacts. :meth:`of` builds a scan from
    :class:`Contact` objects, :attr:`contacts` gives them back. The shapes are
    checked here (ValueError); the values are the receiver's to check.
    """

    time: float
    position: np.ndarray
    range: float
    points: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    sigmas: np.ndarray = field(default_factory=lambda: np.empty(0))
    kinds: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    radii: np.ndarray = field(default_factory=lambda: np.empty(0))

    def __post_init__(self) -> None:
        points = np.asarray(self.points, dtype=np.float64)
        if points.size == 0:
            points = points.reshape(0, 3)
        sigmas = np.asarray(self.sigmas, dtype=np.float64)
        kinds = np.asarray(self.kinds, dtype=np.int64)
        radii = np.asarray(self.radii, dtype=np.float64)
        k = (len(points),)
        if points.ndim != 2 or points.shape[1] != 3 or sigmas.shape != k or kinds.shape != k \
                or radii.shape != k:
            raise ValueError("a scan's contacts must be points (k, 3) and sigmas, kinds and radii "
                             f"(k,), got points {points.shape}, sigmas {sigmas.shape}, kinds "
                             f"{kinds.shape}, radii {radii.shape}")
        if k[0] and np.count_nonzero(kinds >> 1):  # TARGET 0, OBSTACLE 1: others have higher bits
            raise ValueError(f"a scan's contact kinds must be ContactKind values, got {kinds}")
        for name, a in (("points", points), ("sigmas", sigmas), ("kinds", kinds), ("radii", radii)):
            object.__setattr__(self, name, a)

    @classmethod
    def of(cls, time: float, position: np.ndarray, range: float,
           contacts: Iterable[Contact] = ()) -> Scan:
        """The scan of ``contacts`` (in their order)."""
        cs = tuple(contacts)
        return cls(time, position, range,
                   np.array([c.position for c in cs], dtype=float).reshape(-1, 3),
                   np.array([c.sigma for c in cs], dtype=float),
                   np.array([c.kind for c in cs], dtype=np.int64),
                   np.array([c.radius for c in cs], dtype=float))

    @cached_property
    def contacts(self) -> tuple[Contact, ...]:
        """The contacts as :class:`Contact` objects (built once, for readers that want them)."""
        return self._contacts(np.ones(len(self.points), dtype=bool))

    @cached_property
    def obstacles(self) -> tuple[Contact, ...]:
        """The OBSTACLE contacts as :class:`Contact` objects (a few a scan)."""
        return self._contacts(self.kinds == KIND_OBSTACLE) if np.count_nonzero(self.kinds) else ()

    def _contacts(self, rows: np.ndarray) -> tuple[Contact, ...]:
        return tuple(Contact(p, s, ContactKind(k), r) for p, s, k, r in zip(
            self.points[rows], self.sigmas[rows].tolist(), self.kinds[rows].tolist(),
            self.radii[rows].tolist(), strict=True))

    @cached_property
    def targets(self) -> np.ndarray:
        """NED positions (k, 3) (m) of the TARGET contacts, read-only; computed once a scan (the
        maps and the suspect tracker both read them: hundreds a scan at 10 m cells). Raises
        ValueError on a non-finite position."""
        P = self.points[self.kinds == KIND_TARGET]
        if len(P):
            finite_ned(P, "contact positions", many=True)
        P.setflags(write=False)
        return P


@dataclass(frozen=True)
class Verdict:
    """The camera's close-range verdict on the contact at ``position`` (NED m)."""

    time: float
    position: np.ndarray
    confirmed: bool
