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
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

from companion.observations import Contact, ContactKind
from companion.planning.vectors import Vec, as_vec

__all__ = ["ObstacleMap"]


class ObstacleMap:
    """Known obstacles as spheres.

    Attributes (read-only for callers):
        spheres: tuple of ``(north, east, down, radius)`` float tuples, metres.
        sightings: tuple of the number of contacts merged into each obstacle.
    """

    def __init__(self) -> None:
        self._spheres: list[tuple[float, float, float, float]] = []
        self._counts: list[int] = []
        self._arrays: tuple[np.ndarray, np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self._spheres)

    @property
    def spheres(self) -> tuple[tuple[float, float, float, float], ...]:
        return tuple(self._spheres)

    @property
    def sightings(self) -> tuple[int, ...]:
        return tuple(self._counts)

    @property
    def obstacles(self) -> tuple[np.ndarray, np.ndarray]:
        """``(centres (n, 3) NED m, radii (n,) m)``, copies."""
        if self._arrays is None:
            s = np.array(self._spheres, dtype=float).reshape(-1, 4)
            self._arrays = (s[:, :3], s[:, 3])
        return self._arrays[0].copy(), self._arrays[1].copy()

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

    def clearance(self, pos: Sequence[float]) -> float:
        """Smallest distance (m) from ``pos`` to any obstacle surface (< 0 inside; inf if none)."""
        p = as_vec(pos, "pos")
        return min((math.dist(p, s[:3]) - s[3] for s in self._spheres), default=math.inf)

    def blocks(self, point: Sequence[float], margin: float = 0.0) -> bool:
        """True when ``point`` lies within ``radius + margin`` (m) of some obstacle's centre."""
        if not (math.isfinite(margin) and margin >= 0.0):
            raise ValueError(f"margin must be finite and >= 0 m, got {margin!r}")
        p = as_vec(point, "point")
        return any(math.dist(p, s[:3]) < s[3] + margin for s in self._spheres)
