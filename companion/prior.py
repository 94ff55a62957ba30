"""Prior knowledge of where the targets are: weighted boxes and ellipsoids of a mission file.

A mission file may carry ``[[prior]]`` regions (at most 64,
``MAX_REGIONS``), each a box (``lo``, ``hi``: NED m corners) or an
ellipsoid (``centre``, ``radii``: NED m semi-axes) with a ``weight``: how much
more likely a target is per unit volume there than in the rest of the area
(weight 1). Where regions overlap the largest weight holds. Example, 80 % of
the probability in a fifth of the volume (16 = (0.8 / 0.2) / (0.2 / 0.8))::

    [[prior]]
    lo = [400.0, 400.0, 0.0]
    hi = [800.0, 800.0, 640.0]
    weight = 16.0

Interpreted: the paper's probability map starts from one prior ``p0`` for
every cell (section 3.1), and so does ours; a prior here steers the order of
the search (the ``tour`` strategy weighs the volume left to see by it), it does
not change the map's evidence arithmetic. Strategies that ignore it (``paper``,
the patterns) fly as without it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from companion.params import ConfigError

__all__ = ["MAX_REGIONS", "PriorRegion", "density", "parse_prior"]

MAX_REGIONS = 64
"""At most this many ``[[prior]]`` regions in one mission file."""

MAX_WEIGHT = 1.0e6
"""The largest ``weight`` a region may have."""

_LIMIT = 1.0e7  # m: no coordinate or radius beyond this (the mission files' MAX_COORDINATE)


@dataclass(frozen=True)
class PriorRegion:
    """A box (``lo``/``hi``) or an ellipsoid (``centre``/``radii``), NED m, and its weight."""

    weight: float
    lo: tuple[float, float, float] | None = None
    hi: tuple[float, float, float] | None = None
    centre: tuple[float, float, float] | None = None
    radii: tuple[float, float, float] | None = None

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(n,) bool: which NED points (n, 3) lie in the region (its surface included)."""
        p = np.asarray(points, dtype=float)
        if self.lo is not None and self.hi is not None:
            return np.all((p >= self.lo) & (p <= self.hi), axis=-1)
        assert self.centre is not None and self.radii is not None
        return (((p - self.centre) / self.radii) ** 2).sum(axis=-1) <= 1.0


def density(prior: Sequence[PriorRegion], points: np.ndarray) -> np.ndarray:
    """(n,) relative target density at NED points (n, 3): the largest weight of the regions
    holding a point, 1 outside every region."""
    out = np.ones(len(points))
    for region in prior:
        out = np.where(region.contains(points), np.maximum(out, region.weight), out)
    return out


def _point(entry: dict[str, Any], key: str, where: str, positive: bool = False) -> tuple:
    v = entry[key]
    ok = isinstance(v, list) and len(v) == 3 and all(
        isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
        and abs(c) <= _LIMIT and (c > 0 or not positive) for c in v)
    if not ok:
        what = "three numbers > 0" if positive else "three finite numbers (NED m)"
        raise ConfigError(where, key, f"must be {what} of at most {_LIMIT:g} m, got {v!r}")
    return tuple(float(c) for c in v)


def parse_prior(entries: Any, source: str) -> tuple[PriorRegion, ...]:
    """The ``[[prior]]`` array of a parsed mission file; one ConfigError line for anything
    wrong (see the module docstring)."""
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise ConfigError(source, "[[prior]]", "must be an array of tables ([[prior]] entries)")
    if len(entries) > MAX_REGIONS:
        raise ConfigError(source, "[[prior]]", f"{len(entries)} regions, more than {MAX_REGIONS}")
    out = []
    for i, e in enumerate(entries):
        where = f"{source} [[prior]] #{i + 1}"
        unknown = sorted(set(e) - {"lo", "hi", "centre", "radii", "weight"})
        if unknown:
            raise ConfigError(where, unknown[0], "unknown key (known: lo, hi, centre, radii, weight)")
        w = e.get("weight")
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not 0 < w <= MAX_WEIGHT:
            raise ConfigError(where, "weight", f"must be a number in (0, {MAX_WEIGHT:g}], got {w!r}")
        if set(e) - {"weight"} == {"lo", "hi"}:
            lo, hi = _point(e, "lo", where), _point(e, "hi", where)
            if not all(a < b for a, b in zip(lo, hi, strict=True)):
                raise ConfigError(where, "hi", f"must exceed lo on every axis, got {lo} .. {hi}")
            out.append(PriorRegion(float(w), lo=lo, hi=hi))
        elif set(e) - {"weight"} == {"centre", "radii"}:
            out.append(PriorRegion(float(w), centre=_point(e, "centre", where),
                                   radii=_point(e, "radii", where, positive=True)))
        else:
            raise ConfigError(where, "", "a region is a box (lo, hi) or an ellipsoid (centre, "
                                         "radii), with a weight")
    return tuple(out)
