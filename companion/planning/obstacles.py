"""Obstacles learnt from sonar contacts: spheres in local NED metres.

Interpretations
---------------
* Only :attr:`~companion.observations.ContactKind.OBSTACLE` contacts are used;
  target candidates are ignored (they are the perception maps' business).
* **Merging.** A contact whose centre lies within ``existing radius + contact
  radius`` of an existing obstacle's centre (the two spheres touch or overlap)
  is another sighting of it; with several such obstacles the one with the
  nearest centre takes it. Otherwise the contact starts a new obstacle.
  Obstacles are never merged with each other afterwards, and never forgotten.
* **Estimate.** The centre is the running mean of the sightings' centres
  (position noise averages out). The radius is the largest radius reported so
  far: the sonar's radius noise then biases the estimate outwards by about
  two sigma, which only keeps the vehicle a little further away, whereas a
  mean would put it inside the real surface half of the time.
* **Safety spheres.** An obstacle's safety sphere has radius ``radius +
  margin`` (the planner's ``safety_margin``). A point is *inside* it when it is
  strictly closer than that to the centre (:func:`in_safety_sphere`); a point
  on the surface is outside. :meth:`ObstacleMap.containing`,
  :meth:`ObstacleMap.blocks` and :meth:`ObstacleMap.blocked` answer that
  query for one point or many; the planner and the gain's blocked candidates
  (section 4.1) use them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from companion.geometry import VectorLike, finite_ned
from companion.observations import Contact, ContactKind
from companion.planning.vectors import Sphere, Vec, as_vec

__all__ = ["ObstacleMap", "in_safety_sphere"]


def in_safety_sphere(point: Vec, sphere: Sphere, margin: float) -> bool:
    """True when ``point`` lies inside ``sphere``'s safety sphere: strictly closer than
    ``radius + margin`` (m) to its centre (module notes)."""
    return math.dist(point, sphere[:3]) < sphere[3] + margin


class ObstacleMap:
    """Known obstacles as spheres.

    Attributes (read-only for callers):
        spheres: tuple of ``(north, east, down, radius)`` float tuples, metres.
        sightings: tuple of the number of contacts merged into each obstacle.
    """

    def __init__(self) -> None:
        self._spheres: list[Sphere] = []
        self._counts: list[int] = []
        self._arrays: tuple[np.ndarray, np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self._spheres)

    @property
    def spheres(self) -> tuple[Sphere, ...]:
        return tuple(self._spheres)

    @property
    def sightings(self) -> tuple[int, ...]:
        return tuple(self._counts)

    @property
    def obstacles(self) -> tuple[np.ndarray, np.ndarray]:
        """``(centres (n, 3) NED m, radii (n,) m)``, copies."""
        centres, radii = self._centres_radii()
        return centres.copy(), radii.copy()

    def _centres_radii(self) -> tuple[np.ndarray, np.ndarray]:
        if self._arrays is None:
            s = np.array(self._spheres, dtype=float).reshape(-1, 4)
            self._arrays = (s[:, :3], s[:, 3])
        return self._arrays

    def add_contacts(self, contacts: Iterable[Contact]) -> int:
        """Merge the OBSTACLE contacts of ``contacts``; returns how many were used.

        Every contact is checked first (finite position, finite radius >= 0);
        on a bad one a ValueError is raised and the map is unchanged.
        """
        new: list[tuple[Vec, float]] = []
        for c in contacts:
            if c.kind != ContactKind.OBSTACLE:
                continue
            p = as_vec(c.position, "obstacle contact position")
            r = float(c.radius)
            if not (math.isfinite(r) and r >= 0.0):
                raise ValueError(f"obstacle contact radius must be finite and >= 0 m, got {r!r}")
            new.append((p, r))
        for p, r in new:
            self._merge(p, r)
        if new:
            self._arrays = None
        return len(new)

    def _merge(self, p: Vec, r: float) -> None:
        best, best_d = -1, math.inf
        for i, (n, e, d, ri) in enumerate(self._spheres):
            dc = math.dist(p, (n, e, d))
            if dc <= ri + r and dc < best_d:
                best, best_d = i, dc
        if best < 0:
            self._spheres.append((p[0], p[1], p[2], r))
            self._counts.append(1)
            return
        n, e, d, ri = self._spheres[best]
        k = self._counts[best] + 1
        self._spheres[best] = (
            n + (p[0] - n) / k,
            e + (p[1] - e) / k,
            d + (p[2] - d) / k,
            max(ri, r),
        )
        self._counts[best] = k

    def clearance(self, pos: VectorLike) -> float:
        """Smallest distance (m) from ``pos`` to any obstacle surface (< 0 inside; inf if none)."""
        p = as_vec(pos, "pos")
        return min((math.dist(p, s[:3]) - s[3] for s in self._spheres), default=math.inf)

    def containing(self, point: VectorLike, margin: float) -> list[Sphere]:
        """The obstacles ``(north, east, down, radius)`` whose safety sphere (``radius +
        margin``, m) holds ``point`` (:func:`in_safety_sphere`), in the order of :attr:`spheres`."""
        p = as_vec(point, "point")
        return [s for s in self._spheres if in_safety_sphere(p, s, margin)]

    def blocks(self, point: VectorLike, margin: float = 0.0) -> bool:
        """True when ``point`` lies inside some obstacle's safety sphere (``radius + margin``, m)."""
        _check_margin(margin)
        p = as_vec(point, "point")
        return any(in_safety_sphere(p, s, margin) for s in self._spheres)

    def blocked(self, points: np.ndarray, margin: float) -> np.ndarray:
        """Boolean mask (n,): which NED points (n, 3) (m) lie inside some obstacle's safety
        sphere (``radius + margin``); :meth:`blocks` for many points at once (the same rule,
        the distances rounded by numpy). For the gain's blocked candidates (section 4.1)."""
        _check_margin(margin)
        P = finite_ned(points, "points", many=True)
        if not self._spheres:
            return np.zeros(len(P), dtype=bool)
        centres, radii = self._centres_radii()
        d = np.linalg.norm(P[:, None, :] - centres[None, :, :], axis=2)
        return np.any(d < radii + margin, axis=1)


def _check_margin(margin: float) -> None:
    if not (math.isfinite(margin) and margin >= 0.0):
        raise ValueError(f"margin must be finite and >= 0 m, got {margin!r}")
