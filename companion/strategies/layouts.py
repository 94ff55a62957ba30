"""Lane layouts: where straight east-going lanes cross the area's north-down section.

A sonar of range R flown along a straight line sees a tube of radius R around it, so lanes
cover the area when every point of the section lies within a coverage radius ``r`` of some
lane: a covering of a rectangle by equal disks. How far the worst point is, :func:`exact_worst`
finds exactly (a lattice reads it metres short). Three layouts and orders:

* :func:`covering_layout`: the staggered (hexagon-like) layouts, searched exhaustively (rows in
  depth; lanes per row alternating between two counts; rows and lanes centred in their share
  of the section or spread to its edges); the fewest lanes whose worst point
  (:func:`exact_worst`) is within ``r`` (ties: the smaller worst distance).
* :func:`tight_layout`: fewer lanes than that, placed freely. The staggered layouts with one
  lane fewer that come nearest to covering are moved by a smooth minimax descent (the largest
  distance from a lattice point to its nearest lane, both maxima softened by log-sum-exp at
  shrinking temperatures, minimised by L-BFGS-B within the section) until one covers (the
  descent stops at the first stage that leaves no point of the section out); then the
  same with one lane fewer again, until no start covers within :data:`TIGHT_STARTS` tries
  (starts farther than :data:`START_SLACK` times the radius are not tried).
* :func:`lane_path`: an order to fly a layout's lanes in: nearest neighbour from the start,
  shortened by 2-opt moves (an open path).

All are pure functions of the section and the radius, deterministic, and memoised; a tight
layout is also kept on disk (:mod:`companion.disk_cache`: seconds of descent for a large area,
paid once per machine rather than once per process), and one read from there is used only if
it still covers the section within the radius.
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

import numpy as np

from companion.disk_cache import remembered

__all__ = ["covering_layout", "tight_layout", "fresh_tight_layout", "lane_path", "exact_worst",
           "worst_distance"]

LATTICE = 81
"""Points per side of the section lattice the descent weighs (coarser ones prune starts)."""

TIGHT_STARTS = 3
"""Staggered layouts of each lane count that :func:`tight_layout` tries to move into a cover."""

START_SLACK = 1.1
"""A staggered layout whose worst point is farther than this times the radius (on a coarse
lattice) is not tried as a start: a descent moves lanes a few metres, not tens."""

#: the descent's stages, hot to cold: the softening temperature as a fraction of r**2
_STAGES = (0.055, 0.017, 0.0055, 0.0017, 0.00055, 0.00017)
_ITERATIONS = 300  # L-BFGS-B iterations a stage at most


def _spread(count: int, size: float, edge: float | None) -> list[float]:
    """``count`` offsets in [0, size]: centred in equal shares (``edge`` None) or from ``edge``
    to ``size - edge`` evenly."""
    if edge is None or count == 1:
        return [(i + 0.5) * size / count for i in range(count)]
    return [float(v) for v in np.linspace(edge, size - edge, count)]


def _lattice(width: float, height: float, n: int) -> np.ndarray:
    return np.stack(np.meshgrid(np.linspace(0, width, n), np.linspace(0, height, n),
                                indexing="ij"), axis=-1).reshape(-1, 2)


def _clip(polygon: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """The part of convex ``polygon`` (k, 2, in order) where ``x . normal <= offset``."""
    side = polygon @ normal - offset
    out = []
    for k in range(len(polygon)):
        a, b, sa, sb = polygon[k - 1], polygon[k], side[k - 1], side[k]
        if (sa <= 0) != (sb <= 0):  # the edge crosses the line: keep the crossing
            out.append(a + (b - a) * (sa / (sa - sb)))
        if sb <= 0:
            out.append(b)
    return np.array(out).reshape(-1, 2)


def exact_worst(lanes: np.ndarray, width: float, height: float) -> float:
    """The largest distance (m) from a point of the ``width`` x ``height`` section to its
    nearest lane, exactly: each lane's Voronoi cell clipped to the section is convex, so its
    farthest point from the lane is one of the cell's corners."""
    worst = 0.0
    box = np.array([[0.0, 0.0], [width, 0.0], [width, height], [0.0, height]])
    sq = (lanes ** 2).sum(axis=1)
    for i, lane in enumerate(lanes):
        cell = box
        # nearer lane i than lane j: 2 x . (p_j - p_i) <= |p_j|^2 - |p_i|^2; nearest first
        for j in np.argsort(((lanes - lane) ** 2).sum(axis=1))[1:]:
            if not len(cell):
                break
            if 2 * np.sqrt(((cell - lane) ** 2).sum(axis=1).max()) < np.linalg.norm(lanes[j] - lane):
                break  # the cell lies within half the way to this lane, and to every farther one
            cell = _clip(cell, 2 * (lanes[j] - lane), float(sq[j] - sq[i]))
        if len(cell):
            worst = max(worst, float(np.sqrt(((cell - lane) ** 2).sum(axis=1).max())))
    return worst


def worst_distance(points: np.ndarray, lanes: np.ndarray) -> float:
    """The largest distance (m) from one of ``points`` (n, 2) to its nearest lane (m, 2)."""
    return float(np.sqrt(((points[:, None, :] - lanes[None, :, :]) ** 2).sum(axis=-1)
                         .min(axis=1).max()))


def _staggered(width: float, height: float, radius: float,
               wide: bool = False) -> list[tuple[int, tuple]]:
    """Every staggered layout of the family (see the module docstring) as (lanes, rows of
    (north, down) offsets), fewest lanes first; ``wide`` adds rows and lanes spread to the very
    edges or rows a quarter radius from them, and odd rows with one lane fewer (more starts
    for :func:`tight_layout`)."""
    row_edges = (None, radius / 2) + ((radius / 4, 0.0) if wide else ())
    lane_edges = ((None, None), (None, 0.2 * radius), (0.2 * radius, None)) + \
        (((0.0, None), (None, 0.0)) if wide else ())
    candidates = []
    for rows in range(1, math.ceil(height / radius) + 2):
        for row_edge in row_edges:
            downs = _spread(rows, height, row_edge)
            for a in range(1, math.ceil(width / radius) + 2):
                for b in (a - 1, a, a + 1) if wide else (a, a + 1):
                    for edges in lane_edges:
                        layout = tuple(
                            tuple((n, d) for n in _spread(a if i % 2 == 0 else b, width, edges[i % 2]))
                            for i, d in enumerate(downs))
                        candidates.append((sum(len(r) for r in layout), layout))
    candidates.sort(key=lambda c: c[0])
    return candidates


def _flat(layout: tuple) -> np.ndarray:
    return np.array([p for row in layout for p in row], dtype=float)


@lru_cache(maxsize=32)
def covering_layout(width: float, height: float,
                    radius: float) -> tuple[tuple[tuple[float, float], ...], ...]:
    """Rows (down order) of lanes (north, down offsets in m from the section's corner) covering
    a ``width`` (north) x ``height`` (down) section within ``radius``: the staggered family's
    fewest lanes (see the module docstring)."""
    if not (width > 0 and height > 0 and radius > 0):
        raise ValueError("the section and the radius must be > 0 m")
    coarse = _lattice(width, height, LATTICE // 4 + 1)  # a lower bound, to prune
    best: tuple[int, float, tuple] | None = None
    for total, layout in _staggered(width, height, radius):
        if best is not None and total > best[0]:
            break
        lanes = _flat(layout)
        if worst_distance(coarse, lanes) > radius:
            continue
        worst = exact_worst(lanes, width, height)
        if worst <= radius and (best is None or worst < best[1]):
            best = (total, worst, layout)
    assert best is not None  # one lane per radius in both directions always covers
    return best[2]


def _soft_worst(x: np.ndarray, points: np.ndarray, t: float,
                work: tuple[np.ndarray, ...]) -> tuple[float, np.ndarray]:
    """The worst squared distance from ``points`` to the lanes ``x`` (flat north, down),
    softened (log-sum-exp: min over lanes at temperature ``t``, max over points at ``4 t``),
    and its gradient. ``work``: four (points, lanes) arrays to compute in, kept from call to
    call (fresh arrays of that size cost more in page faults than the arithmetic). The
    arithmetic is that of the plain broadcast expressions, operation for operation (the same
    values to the last bit), with the north and down components taken apart."""
    lanes = x.reshape(-1, 2)
    dn, dd, d2, e = work
    np.subtract(points[:, 0, None], lanes[None, :, 0], out=dn)  # point - lane, north
    np.subtract(points[:, 1, None], lanes[None, :, 1], out=dd)  # and down
    np.multiply(dn, dn, out=d2)
    np.multiply(dd, dd, out=e)
    d2 += e  # squared distances, (points, lanes)
    low = d2.min(axis=1, keepdims=True)
    np.subtract(d2, low, out=e)
    e /= -t
    np.exp(e, out=e)
    s = e.sum(axis=1, keepdims=True)
    near = low[:, 0] - t * np.log(s[:, 0])  # soft minimum over the lanes, per point
    top = near.max()
    g = np.exp((near - top) / (4 * t))
    value = top + 4 * t * np.log(g.sum())  # soft maximum over the points
    e /= s
    e *= (g / g.sum())[:, None]  # d value / d d2, (points, lanes)
    grad = np.empty_like(lanes)
    for k, delta in enumerate((dn, dd)):  # d d2 / d lane = 2 (lane - point)
        np.negative(delta, out=delta)
        delta *= e
        grad[:, k] = delta.sum(axis=0)
    grad *= 2
    return float(value), grad.ravel()


def _descend(lanes: np.ndarray, width: float, height: float,
             radius: float) -> np.ndarray | None:
    """``lanes`` (n, 2) moved by the softened minimax descent (:data:`_STAGES`), kept in the
    section, until every point of the section is within ``radius`` (:func:`exact_worst`; then
    the moved lanes); None when the coldest stage ends with a point farther."""
    from scipy.optimize import minimize  # only a tight layout needs it

    points = _lattice(width, height, LATTICE)
    # a nudge (1 % of r, fixed seed) off the staggered symmetry, where the gradient is balanced
    x = (lanes + np.random.default_rng(0).normal(0.0, 0.01 * radius, lanes.shape)).ravel()
    bounds = [(0.0, width), (0.0, height)] * len(lanes)
    work = tuple(np.empty((len(points), len(lanes))) for _ in range(4))
    for fraction in _STAGES:
        x = minimize(_soft_worst, x, args=(points, fraction * radius ** 2, work), jac=True,
                     method="L-BFGS-B", bounds=bounds, options={"maxiter": _ITERATIONS}).x
        if exact_worst(x.reshape(-1, 2), width, height) <= radius:
            return x.reshape(-1, 2)
    return None


@lru_cache(maxsize=32)
def tight_layout(width: float, height: float, radius: float) -> tuple[tuple[float, float], ...]:
    """Lanes (north, down offsets in m) covering the section within ``radius`` (exactly,
    :func:`exact_worst`): the fewest that a descent from one of the :data:`TIGHT_STARTS` nearest
    staggered layouts of each count reaches, counting down from :func:`covering_layout`'s; its
    lanes when no fewer cover. Read from the disk cache when a file there still covers."""
    if not (width > 0 and height > 0 and radius > 0):
        raise ValueError("the section and the radius must be > 0 m")

    def covers(lanes: list) -> bool:
        xy = np.array(lanes, dtype=float)
        return (xy.ndim == 2 and xy.shape[1] == 2 and len(xy) > 0 and bool(np.isfinite(xy).all())
                and bool(((xy >= 0) & (xy <= [width, height])).all())
                and exact_worst(xy, width, height) <= radius)

    lanes = remembered("layouts", Path(__file__), ("numpy", "scipy"), (width, height, radius),
                       lambda: [list(p) for p in fresh_tight_layout(width, height, radius)], covers)
    return tuple((float(n), float(d)) for n, d in lanes)


def fresh_tight_layout(width: float, height: float,
                       radius: float) -> tuple[tuple[float, float], ...]:
    """:func:`tight_layout` worked out afresh (neither memo nor disk cache)."""
    best = _flat(covering_layout(width, height, radius))
    coarse = _lattice(width, height, LATTICE // 2 + 1)
    starts: dict[int, list[tuple[float, np.ndarray]]] = {}
    for total, layout in _staggered(width, height, radius, wide=True):
        if total < len(best) and all(layout):
            lanes = _flat(layout)
            starts.setdefault(total, []).append((worst_distance(coarse, lanes), lanes))
    while True:
        near = sorted(starts.get(len(best) - 1, []), key=lambda s: s[0])[:TIGHT_STARTS]
        moved = (_descend(lanes, width, height, radius)
                 for worst, lanes in near if worst <= START_SLACK * radius)
        fewer = next((lanes for lanes in moved if lanes is not None), None)
        if fewer is None:
            return tuple((float(n), float(d)) for n, d in best)
        best = fewer


def lane_path(lanes: np.ndarray, start: np.ndarray) -> list[int]:
    """An order of ``lanes`` (n, 2): nearest neighbour from the one nearest ``start`` (2,), then
    2-opt moves (reverse a stretch of the path) while one shortens it."""
    n = len(lanes)
    d = np.linalg.norm(lanes[:, None, :] - lanes[None, :, :], axis=2)
    path = [int(np.argmin(np.linalg.norm(lanes - start, axis=1)))]
    left = set(range(n)) - set(path)
    while left:
        path.append(min(left, key=lambda j: (d[path[-1], j], j)))
        left.remove(path[-1])

    def leg(a: int, b: int | None) -> float:  # lane a to lane b; nothing past the path's end
        return 0.0 if b is None else float(d[a, b])

    improved = True
    while improved:
        improved = False
        for i in range(1, n - 1):
            for j in range(i + 1, n):
                after = path[j + 1] if j + 1 < n else None
                old = leg(path[i - 1], path[i]) + leg(path[j], after)
                new = leg(path[i - 1], path[j]) + leg(path[i], after)
                if new < old - 1e-9:
                    path[i:j + 1] = path[i:j + 1][::-1]
                    improved = True
    return path
