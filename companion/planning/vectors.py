"""Plain-float 3-vector helpers for the planner's hot path.

The planner runs every simulation step on a handful of 3-vectors; numpy's
per-call overhead (about a microsecond per operation on tiny arrays) would
dominate, so the planning modules do their arithmetic on ``(north, east,
down)`` tuples of floats (local NED metres or unit directions) and convert to
and from numpy only at their public boundaries.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from companion.geometry import VectorLike, finite_ned

__all__ = ["Vec", "Sphere", "as_vec", "clip", "sub", "dot", "norm", "unit"]

#: A 3-vector ``(north, east, down)`` of plain floats.
Vec = tuple[float, float, float]
#: One obstacle as plain floats: (north, east, down, radius), metres.
Sphere = tuple[float, float, float, float]


def as_vec(value: VectorLike, name: str) -> Vec:
    """``value`` as a finite float 3-tuple (:func:`companion.geometry.finite_ned`); ValueError
    naming ``name`` otherwise."""
    n, e, d = finite_ned(value, name).tolist()
    return (n, e, d)


def clip(a: Vec, lo: Sequence[float], hi: Sequence[float]) -> Vec:
    """``a`` moved into the box ``[lo, hi]``, axis by axis."""
    return (min(max(a[0], lo[0]), hi[0]), min(max(a[1], lo[1]), hi[1]), min(max(a[2], lo[2]), hi[2]))


def sub(a: Vec, b: Vec) -> Vec:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def dot(a: Vec, b: Vec) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def norm(a: Vec) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def unit(a: Vec, name: str = "direction") -> Vec:
    """``a`` scaled to length 1; ValueError for a zero vector (it has no direction)."""
    n = norm(a)
    if not n > 1e-12:
        raise ValueError(f"{name} must be a non-zero vector, got {a!r}")
    return (a[0] / n, a[1] / n, a[2] / n)
