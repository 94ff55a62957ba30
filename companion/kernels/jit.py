"""The per-scan kernels compiled with numba (see :mod:`companion.kernels`).

Each function here is the compiled twin of one numpy step of the search core
and is called from there with the same arrays; the numpy code beside the call
is the reference for what it computes:

* :func:`probability_update` — :meth:`companion.maps.probability.ProbabilityMap.update`
  (Eq. 16/17 per in-view sample point, the Eq. 14 clip, then Q, p and mu of the
  cells in view, Eq. 15/18);
* :func:`status_update` — :meth:`companion.maps.status.StatusMap.update` (Eq. 24);
* :func:`in_view` — :meth:`companion.geometry.SampleLattice.in_view` (the points within
  range of a scan, used by the maps and by the simulated sonar alike) and :func:`groups` —
  :attr:`companion.geometry.View.groups`;
* :func:`target_cells` — :func:`companion.maps.probability.target_cells`;
* :func:`tracker_observe` — :meth:`companion.decision.suspects.SuspectTracker.observe`;
* :func:`sonar_scan` — a scan of :class:`sim_vehicle.sonar.SimSonar` (its draws from the
  same numpy Generator, in the same order), of :func:`distances`, :func:`firing`,
  :func:`pick_points` and :func:`clip_to_cells`;
* :func:`safety_pass` — the ground-truth safety checks of
  :meth:`sim_vehicle.safety.SafetyMonitor.check_many`;
* :func:`shunting_steps` — :func:`companion.maps.diffusion.shunting_steps` (Eq. 21 steps
  of the revisit map);
* :func:`phi_gather` — the gather of ``companion.decision.gain._phi_sum`` (the gain
  terms over the sonar ball of each candidate);
* :func:`count_false` — the unseen points per lane segment of
  :class:`companion.strategies.lanes.TourSearch` (a weighted ``np.bincount``);
* :func:`unseen_mass` — the probability left per lane segment of the same, with a prior
  (``sum w p`` over its unseen points: a weighted ``np.bincount``, summed in the same order);
* :func:`feet_in_reach` — the same tour's feet on the faces that a scan had in range (its
  bucketed search, one pass).

The map kernels check every index before they write anything and return an
error code instead (the caller raises the numpy path's ValueError), so bad
input changes no state on either path. Views are the sorted ``cells`` /
``samples`` arrays of :class:`companion.geometry.View`: a cell's points are
consecutive, and how many points a cell has in view is the length of its run.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import Any

import numba  # type: ignore[import-untyped,import-not-found]
import numpy as np

__all__ = ["OK", "BAD_SHAPE", "BAD_CELL", "BAD_SAMPLE", "BAD_DETECTED", "clip_to_cells",
           "count_false", "distances", "feet_in_reach", "firing", "groups", "in_view", "phi_gather",
           "pick_points", "probability_update", "safety_pass", "shunting_steps", "sonar_scan",
           "status_update", "target_cells", "tracker_observe", "unseen_mass"]

#: Error codes of the map kernels (nothing was written when one is returned).
OK, BAD_SHAPE, BAD_CELL, BAD_SAMPLE, BAD_DETECTED = 0, 1, 2, 3, 4


_uncached: list[str] = []


def _compile(fn: Callable[..., Any]) -> Any:
    """``numba.njit(cache=True)``; uncached where no cache dir is writable (one warning)."""
    try:
        return numba.njit(cache=True)(fn)
    except RuntimeError as exc:  # numba found no writable cache location for this file
        if not _uncached:
            warnings.warn(f"numba kernel cache unavailable ({exc}); the kernels are compiled "
                          "anew in every process: set NUMBA_CACHE_DIR to a writable directory",
                          RuntimeWarning, stacklevel=2)
        _uncached.append(fn.__name__)
        return numba.njit(cache=False)(fn)


@_compile
def _first_not_below(a: np.ndarray, x: int, right: bool) -> int:
    """``np.searchsorted(a, x, side)`` for one value (numba's allocates an array per call)."""
    lo, hi = 0, a.shape[0]
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] < x or (right and a[mid] == x):
            lo = mid + 1
        else:
            hi = mid
    return lo


@_compile
def _count_in(sorted_cells: np.ndarray, cell: int) -> int:
    """How many times ``cell`` occurs in the sorted ``sorted_cells`` (View.seen_count)."""
    return _first_not_below(sorted_cells, cell, True) - _first_not_below(sorted_cells, cell, False)


@_compile
def _flat_of(p: np.ndarray, lo: np.ndarray, cell: float, shape: np.ndarray) -> int:
    """Grid.ned_to_flat of one point: floor per axis, clipped into the grid, C order."""
    flat = 0
    for a in range(3):
        i = math.floor((p[a] - lo[a]) / cell)
        i = min(max(i, 0), shape[a] - 1)
        flat = flat * shape[a] + i
    return flat


@_compile
def _check_view(cells: np.ndarray, samples: np.ndarray, n: int, per: int) -> int:
    if cells.shape[0] != samples.shape[0]:
        return BAD_SHAPE
    for i in range(cells.shape[0]):
        if cells[i] < 0 or cells[i] >= n:
            return BAD_CELL
        if samples[i] < 0 or samples[i] >= per:
            return BAD_SAMPLE
    return OK


@_compile
def probability_update(L: np.ndarray, q: np.ndarray, p: np.ndarray, mu: np.ndarray,
                       confirmed: np.ndarray, cells: np.ndarray, samples: np.ndarray,
                       detected: np.ndarray, l_hit: float, l_miss: float, l_max: float,
                       q0: float, k: float) -> tuple[int, np.ndarray, float]:
    """One scan on the probability map, in place: ``(code, touched cells, change of sum mu)``.

    For every unconfirmed cell in view: ``L += l_hit`` (a TARGET contact in the
    cell) or ``l_miss`` at its in-view points, clipped at ``l_max``; then its
    Q is the log-sum-exp mixture of its row of ``L`` (shifted by the row
    maximum), ``p = 1 / (1 + e^Q)`` and ``mu = e^(-k |Q|)``.
    """
    n, per = L.shape
    code = _check_view(cells, samples, n, per)
    if code != OK:
        return code, cells[:0], 0.0
    for d in detected:
        if d < 0 or d >= n:
            return BAD_DETECTED, cells[:0], 0.0
    m = cells.shape[0]
    det = np.sort(detected)  # looked up by bisection: O(m log d), not O(m d)
    touched = np.empty(m, dtype=np.int64)
    n_touched = 0
    d_mu = 0.0
    i = 0
    while i < m:
        c = cells[i]
        j = i
        while j < m and cells[j] == c:
            j += 1
        if not confirmed[c]:
            step = l_hit if _count_in(det, c) > 0 else l_miss
            for t in range(i, j):
                s = samples[t]
                L[c, s] = min(L[c, s] + step, l_max)
            top = L[c, 0]
            if per == 1:  # one point: exp(0) = 1 and log(1) = 0 exactly
                qc = q0 - (top + 0.0)
            else:
                for s in range(1, per):
                    top = max(top, L[c, s])
                acc = 0.0
                for s in range(per):
                    acc += math.exp(L[c, s] - top)
                qc = q0 - (top + math.log(acc / per))
            old = mu[c]
            q[c] = qc
            p[c] = 1.0 / (1.0 + math.exp(qc))
            mu[c] = math.exp(-k * abs(qc))
            d_mu += mu[c] - old
            touched[n_touched] = c
            n_touched += 1
        i = j
    return OK, touched[:n_touched], d_mu


@_compile
def status_update(seen: np.ndarray, counts: np.ndarray, searched: np.ndarray,
                  cells: np.ndarray, samples: np.ndarray,
                  fraction: float) -> tuple[int, np.ndarray, int]:
    """One scan on the status map, in place: ``(code, cells that gained points, change of n_searched)``."""
    n, per = seen.shape
    code = _check_view(cells, samples, n, per)
    if code != OK:
        return code, cells[:0], 0
    m = cells.shape[0]
    gained = np.empty(m, dtype=np.int64)
    n_gained = 0
    d_searched = 0
    i = 0
    while i < m:
        c = cells[i]
        added = 0
        while i < m and cells[i] == c:
            if not seen[c, samples[i]]:
                seen[c, samples[i]] = True
                added += 1
            i += 1
        if added:
            counts[c] += added
            now = counts[c] / per >= fraction
            d_searched += int(now) - int(searched[c])
            searched[c] = now
            gained[n_gained] = c
            n_gained += 1
    return OK, gained[:n_gained], d_searched


@_compile
def shunting_steps(u: np.ndarray, drive: np.ndarray, w: np.ndarray, offsets: np.ndarray,
                   A: float, B: float, dt: float, n: int) -> tuple[int, np.ndarray]:
    """``n`` explicit-Euler steps of Eq. 21 on the 3-D ``u``: ``(code, new u)``, code 1 (and
    the last finite ``u``) when ``u`` stops being finite, as the numpy step refuses it.

    Per cell, the numpy step's operations in its order: ``P = [I]^+ + sum_l w_l [u_l]^+``
    over the neighbours in ``offsets`` order (outside the array: 0), then
    ``u + dt (-A u + (B - u) P)``.
    """
    m0, m1, m2 = u.shape
    s1, s2 = (m1 + 2) * (m2 + 2), m2 + 2
    pos = np.zeros((m0 + 2) * s1)  # [u]^+ with a border of zeros (numpy pads), flat
    step = np.empty(offsets.shape[0], dtype=np.int64)
    for o in range(offsets.shape[0]):
        step[o] = offsets[o, 0] * s1 + offsets[o, 1] * s2 + offsets[o, 2]
    for _ in range(n):
        for i in range(m0):
            for j in range(m1):
                for k in range(m2):
                    x = u[i, j, k]
                    if not math.isfinite(x):
                        return 1, u
                    pos[(i + 1) * s1 + (j + 1) * s2 + k + 1] = x if x >= 0.0 else 0.0
        out = np.empty_like(u)
        for i in range(m0):
            for j in range(m1):
                for k in range(m2):
                    at = (i + 1) * s1 + (j + 1) * s2 + k + 1
                    acc = 0.0
                    for o in range(step.shape[0]):
                        acc += w[o] * pos[at + step[o]]
                    d = drive[i, j, k]
                    x = u[i, j, k]
                    P = (d if d >= 0.0 or d != d else 0.0) + acc  # np.maximum, NaN kept
                    out[i, j, k] = x + dt * (-A * x + (B - x) * P)
        u = out
    return 0, u


@_compile
def phi_gather(values: np.ndarray, cells: np.ndarray, phi: np.ndarray,
               shape: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """``values`` (flat, per cell) at each candidate cell (c, 3) plus each offset of ``phi``
    (m, 3), as floats, 0 outside the grid: ``(gathered (c, m), in-grid count (c,))``."""
    c, m = cells.shape[0], phi.shape[0]
    out = np.empty((c, m))
    n = np.zeros(c, dtype=np.int64)
    for i in range(c):
        for j in range(m):
            a, b, d = cells[i, 0] + phi[j, 0], cells[i, 1] + phi[j, 1], cells[i, 2] + phi[j, 2]
            if 0 <= a < shape[0] and 0 <= b < shape[1] and 0 <= d < shape[2]:
                out[i, j] = values[(a * shape[1] + b) * shape[2] + d]  # a bool as 0.0 or 1.0
                n[i] += 1
            else:
                out[i, j] = 0.0
    return out, n


@_compile
def groups(cells: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(cells, start, count)`` of the runs of equal values in ``cells`` (View.groups)."""
    m = cells.shape[0]
    start = np.empty(m, dtype=np.int64)
    n = 0
    for i in range(m):
        if i == 0 or cells[i] != cells[i - 1]:
            start[n] = i
            n += 1
    count = np.empty(n, dtype=np.int64)
    for g in range(n):
        count[g] = (start[g + 1] if g + 1 < n else m) - start[g]
    return cells[start[:n]], start[:n], count


@_compile
def distances(points: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(points - p, axis=1)``: the squares summed in numpy's order."""
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        d0, d1, d2 = points[i, 0] - p[0], points[i, 1] - p[1], points[i, 2] - p[2]
        out[i] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    return out


@_compile
def firing(cells: np.ndarray, draw: np.ndarray, pf: float, held: np.ndarray) -> np.ndarray:
    """Indices of the cells whose ``draw`` is below ``pf`` and that are not in ``held``."""
    out = np.empty(cells.shape[0], dtype=np.int64)
    n = 0
    for i in range(cells.shape[0]):
        if draw[i] < pf:
            for h in held:
                if h == cells[i]:
                    break
            else:
                out[n] = i
                n += 1
    return out[:n]


@_compile
def pick_points(points: np.ndarray, start: np.ndarray, count: np.ndarray, groups: np.ndarray,
                draw: np.ndarray) -> np.ndarray:
    """Of each group ``g`` in ``groups``, its point ``start[g] + floor(draw * count[g])``
    (at most its last one)."""
    out = np.empty((groups.shape[0], 3))
    for t in range(groups.shape[0]):
        g = groups[t]
        j = start[g] + min(int(draw[t] * count[g]), count[g] - 1)
        out[t] = points[j]
    return out


@_compile
def clip_to_cells(out: np.ndarray, cells: np.ndarray, lo: np.ndarray, cell: float,
                  shape: np.ndarray) -> np.ndarray:
    """Each point of ``out`` (n, 3) clipped into its flat cell of ``cells`` (n,): from the
    cell's low corner to just below its high one."""
    res = np.empty_like(out)
    for i in range(out.shape[0]):
        rest = cells[i]
        for a in range(2, -1, -1):
            low = lo[a] + (rest % shape[a]) * cell
            rest //= shape[a]
            res[i, a] = min(max(out[i, a], low), np.nextafter(low + cell, -np.inf))
    return res


@_compile
def _redraw_out_of_range(out: np.ndarray, centre: np.ndarray, p: np.ndarray, R: float,
                         half: float, rng: Any, redraws: int) -> None:
    """The false contacts' redraws: each of ``out`` beyond ``R`` of ``p`` drawn again in its
    sub-cube around ``centre`` (all such at once, in order, ``redraws`` times), then the
    sample point itself."""
    for _ in range(redraws):
        bad = distances(out, p) > R
        n = int(bad.sum())
        if n == 0:
            return
        new = centre[bad] + rng.uniform(-half, half, size=(n, 3))
        out[bad] = new
    bad = distances(out, p) > R
    out[bad] = centre[bad]


@_compile
def sonar_scan(rng: Any, p: np.ndarray, R: float, pd: float, pf: float, sigma: float,
               radius_sigma: float, min_radius: float, targets: np.ndarray,
               target_cells: np.ndarray, cells: np.ndarray, start: np.ndarray, count: np.ndarray,
               points: np.ndarray, half: float, lo: np.ndarray, cell: float, shape: np.ndarray,
               obstacle_centres: np.ndarray, obstacle_radii: np.ndarray,
               redraws: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One scan of :class:`sim_vehicle.sonar.SimSonar` from ``p`` once its view is known
    (``cells``, ``start``, ``count``: the view's groups; ``points``: its points): the TARGET
    contacts in their random order, the OBSTACLE contacts' centres and radii. The same draws
    from the numpy Generator ``rng``, in the same order, as the numpy code (numba's Generator
    methods are numpy's algorithms on the same bit generator): the same contacts, and the same
    state of ``rng`` after."""
    near = distances(targets, p) <= R
    seen, held = targets[near], target_cells[near]
    hit = rng.random(seen.shape[0]) < pd
    real = seen[hit] + rng.normal(0.0, sigma, size=(int(hit.sum()), 3))
    fire = firing(cells, rng.random(cells.shape[0]), pf, held)
    centre = pick_points(points, start, count, fire, rng.random(fire.shape[0]))
    out = centre + rng.uniform(-half, half, size=centre.shape)
    _redraw_out_of_range(out, centre, p, R, half, rng, redraws)
    found = np.concatenate((real, clip_to_cells(out, cells[fire], lo, cell, shape)))
    found = found[rng.permutation(found.shape[0])]
    near = distances(obstacle_centres, p) - obstacle_radii <= R
    centres, radii = obstacle_centres[near], obstacle_radii[near]
    hit = rng.random(centres.shape[0]) < pd
    n = int(hit.sum())
    centres = centres[hit] + rng.normal(0.0, sigma, size=(n, 3))
    radii = np.maximum(radii[hit] + rng.normal(0.0, radius_sigma, size=n), min_radius)
    return found, centres, radii


@_compile
def safety_pass(ps: np.ndarray, centres: np.ndarray, radii: np.ndarray, lo: np.ndarray,
                hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Of each position of ``ps`` (n, 3): its least distance to an obstacle surface (inf with
    none) and whether it is outside the box ``lo`` .. ``hi``
    (:meth:`sim_vehicle.safety.SafetyMonitor.check_many`)."""
    n = ps.shape[0]
    clearance = np.full(n, np.inf)
    outside = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        if radii.size:
            clearance[i] = (distances(centres, ps[i]) - radii).min()
        for a in range(3):
            outside[i] |= ps[i, a] < lo[a] or ps[i, a] > hi[a]
    return clearance, outside


@_compile
def count_false(flags: np.ndarray, labels: np.ndarray, n: int) -> np.ndarray:
    """How many entries of each label 0..n-1 have ``flags`` False:
    ``np.bincount(labels, weights=~flags, minlength=n)`` in one pass, as integers."""
    out = np.zeros(n, dtype=np.int64)
    for i in range(flags.shape[0]):  # no branch: a seen pattern at random mispredicts
        out[labels[i]] += 1 - np.int64(flags[i])
    return out


@_compile
def unseen_mass(flags: np.ndarray, labels: np.ndarray, weight: np.ndarray, p: np.ndarray,
                cell_of: np.ndarray, n: int) -> np.ndarray:
    """``np.bincount(labels, weights=~flags * weight * p[cell_of], minlength=n)`` in one pass,
    each label's terms added in the same order (identical sums)."""
    out = np.zeros(n)
    for i in range(flags.shape[0]):  # every term, 0.0 for a seen point, as bincount adds them
        out[labels[i]] += (1.0 - flags[i]) * weight[i] * p[cell_of[i]]
    return out


@_compile
def feet_in_reach(feet: np.ndarray, seen: np.ndarray, order: np.ndarray, start: np.ndarray,
                  buckets: np.ndarray, lo: np.ndarray, hi: np.ndarray, side: float,
                  position: np.ndarray, reach: float) -> None:
    """Mark ``seen`` the feet (m, 3) within ``reach`` of ``position``, as
    ``TourSearch._see_feet`` does with numpy: none when every face of the area ``lo..hi`` is
    beyond reach, else those of the buckets (cubes of ``side``, a grid of ``buckets``) a foot in
    reach can lie in (``order``: the foot indices sorted by flat bucket, ``start``: each flat
    bucket's first position in ``order``); the same squared distances."""
    near = math.inf
    for a in range(3):
        near = min(near, position[a] - lo[a], hi[a] - position[a])
    if near > reach:
        return
    k = math.ceil(reach / side)
    first = np.empty(3, dtype=np.int64)
    last = np.empty(3, dtype=np.int64)
    for a in range(3):
        b = min(max(np.int64(math.floor((position[a] - lo[a]) / side)), 0), buckets[a] - 1)
        first[a], last[a] = max(b - k, 0), min(b + k, buckets[a] - 1)
    r2 = reach * reach
    for i in range(first[0], last[0] + 1):
        for j in range(first[1], last[1] + 1):
            row = (i * buckets[1] + j) * buckets[2]
            for n in range(start[row + first[2]], start[row + last[2] + 1]):
                f = order[n]
                if not seen[f]:
                    x = feet[f, 0] - position[0]
                    y = feet[f, 1] - position[1]
                    z = feet[f, 2] - position[2]
                    if x * x + y * y + z * z <= r2:
                        seen[f] = True


@_compile
def in_view(oo: np.ndarray, oh: np.ndarray, off: np.ndarray, dflat: np.ndarray,
            sample: np.ndarray, origin: tuple[float, float, float], p: tuple[float, float, float],
            r2: float, base: tuple[int, int, int], shape: tuple[int, int, int], edge: bool,
            flat: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The in-view points of one scan from a lattice offset table: ``(cells, samples, points)``.

    A candidate (row of ``oh``, its offset from ``origin`` in m) is in view when its
    squared distance from ``p`` is at most ``r2`` and, near the lattice's faces
    (``edge``), its lattice index ``base + off`` lies inside ``shape``. Points are
    3-tuples (a few scalars pass into compiled code faster than small arrays).
    """
    d0, d1, d2 = origin[0] - p[0], origin[1] - p[1], origin[2] - p[2]
    dd = d0 * d0 + d1 * d1 + d2 * d2
    m = oo.shape[0]
    idx = np.empty(m, dtype=np.int64)
    n = 0
    for i in range(m):
        if oo[i] + 2.0 * (oh[i, 0] * d0 + oh[i, 1] * d1 + oh[i, 2] * d2) + dd > r2:
            continue
        if edge:
            out = False
            for a in range(3):
                if off[i, a] < -base[a] or off[i, a] >= shape[a] - base[a]:
                    out = True
            if out:
                continue
        idx[n] = i
        n += 1
    cells = np.empty(n, dtype=np.int64)
    samples = np.empty(n, dtype=sample.dtype)
    points = np.empty((n, 3))
    for t in range(n):
        i = idx[t]
        cells[t] = flat + dflat[i]
        samples[t] = sample[i]
        for a in range(3):
            points[t, a] = origin[a] + oh[i, a]
    return cells, samples, points


@_compile
def target_cells(P: np.ndarray, lo: np.ndarray, hi: np.ndarray, cell: float, shape: np.ndarray,
                 view_cells: np.ndarray) -> np.ndarray:
    """Sorted unique flat cells of the points ``P`` (n, 3) inside the area and in view."""
    eps = 1e-9
    out = np.empty(P.shape[0], dtype=np.int64)
    n_out = 0
    for i in range(P.shape[0]):
        inside = True
        for a in range(3):
            if not (P[i, a] >= lo[a] - eps and P[i, a] <= hi[a] + eps):
                inside = False
        if inside:
            c = _flat_of(P[i], lo, cell, shape)
            if _count_in(view_cells, c) > 0:
                out[n_out] = c
                n_out += 1
    return np.unique(out[:n_out])


@_compile
def _false_rate(p: np.ndarray, view_cells: np.ndarray, lo: np.ndarray, cell: float,
                shape: np.ndarray, pf: float, v_sphere: float, h3: float) -> float:
    seen = max(_count_in(view_cells, _flat_of(p, lo, cell, shape)), 1) * h3
    return min(pf * v_sphere / seen, 0.5)


@_compile
def _d2(P: np.ndarray, i: int, C: np.ndarray, j: int) -> float:
    d0, d1, d2 = P[i, 0] - C[j, 0], P[i, 1] - C[j, 1], P[i, 2] - C[j, 2]
    return d0 * d0 + d1 * d1 + d2 * d2


@_compile
def _nearest_within(P: np.ndarray, C: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """For each row of ``P``: the row of ``C`` nearest to it (ties to the lower row) and the
    squared distance, where that distance is at most ``reach``; (-1, inf) where no row is.

    Few pairs: every pair. Many (at 10 m cells ~400 contacts a scan against
    ~2,000 clusters): the rows of ``C`` sorted into buckets a little wider than
    ``reach`` (so that a point within ``reach`` lies in the same or a
    neighbouring bucket), by column (north, east) and then by down; each
    contact looks at its 9 neighbouring columns, and there at the 3
    neighbouring buckets.
    """
    k, n = P.shape[0], C.shape[0]
    near = np.full(k, -1, dtype=np.int64)
    near_d2 = np.full(k, np.inf)
    r2 = reach * reach
    b = reach * (1.0 + 1e-6)
    lo = np.empty(3)
    dims = np.zeros(3, dtype=np.int64)
    for a in range(3):
        lo[a] = min(P[:, a].min(), C[:, a].min())
        if b > 0:
            top = max(P[:, a].max(), C[:, a].max())
            dims[a] = min(int(math.floor((top - lo[a]) / b)), 1 << 30) + 3
    n_cols = dims[0] * dims[1]
    if k * n <= 4096 or not b > 0 or n_cols > 4 * (n + k) + (1 << 16):
        for i in range(k):
            for j in range(n):
                dd = _d2(P, i, C, j)
                if dd < near_d2[i]:
                    near[i], near_d2[i] = j, dd
            if near_d2[i] > r2:
                near[i], near_d2[i] = -1, np.inf
        return near, near_d2
    col = np.empty(n, dtype=np.int64)
    down = np.empty(n, dtype=np.int64)
    start = np.zeros(n_cols + 1, dtype=np.int64)
    for j in range(n):
        b0 = int(math.floor((C[j, 0] - lo[0]) / b)) + 1
        b1 = int(math.floor((C[j, 1] - lo[1]) / b)) + 1
        col[j] = b0 * dims[1] + b1
        down[j] = int(math.floor((C[j, 2] - lo[2]) / b)) + 1
        start[col[j] + 1] += 1
    for c in range(n_cols):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for j in range(n):
        order[fill[col[j]]] = j
        fill[col[j]] += 1
    for i in range(k):
        c0 = int(math.floor((P[i, 0] - lo[0]) / b)) + 1
        c1 = int(math.floor((P[i, 1] - lo[1]) / b)) + 1
        c2 = int(math.floor((P[i, 2] - lo[2]) / b)) + 1
        for o0 in range(-1, 2):
            for o1 in range(-1, 2):
                c = (c0 + o0) * dims[1] + c1 + o1
                for t in range(start[c], start[c + 1]):
                    j = order[t]
                    if abs(down[j] - c2) > 1:
                        continue
                    dd = _d2(P, i, C, j)
                    if dd <= r2 and (dd < near_d2[i] or (dd == near_d2[i] and j < near[i])):
                        near[i], near_d2[i] = j, dd
    return near, near_d2


@_compile
def tracker_observe(pos: np.ndarray, hits: np.ndarray, log_odds: np.ndarray,
                    last_hit: np.ndarray, confirmed: np.ndarray, ids: np.ndarray, next_id: int,
                    P: np.ndarray, view_cells: np.ndarray, step: int, position: np.ndarray,
                    sensor_range: float, radius: float, confirmed_radius: float,
                    pd: float, pf: float, v_sphere: float, h3: float, prior: float,
                    threshold: float, min_hits: int, forget_after: int, lo: np.ndarray,
                    cell: float, shape: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                             np.ndarray, np.ndarray, np.ndarray, int]:
    """One scan's TARGET contacts ``P`` folded into the clusters; the new cluster arrays.

    Returns ``(pos, hits, log_odds, last_hit, confirmed, ids, next_id)`` after joining
    (each contact to its nearest cluster, ties to the lower row, if within that
    cluster's radius; a cluster's first joining contact is its one hit), the
    Eq. 16/17 updates with the local false rate, new clusters from the
    contacts that joined none (ids from ``next_id`` on) and forgetting.
    """
    n, k = hits.shape[0], P.shape[0]
    hit = np.zeros(n, dtype=np.bool_)
    first = np.full(n, -1, dtype=np.int64)
    joined = np.zeros(k, dtype=np.bool_)
    if n > 0 and k > 0:
        reach = radius
        for j in range(n):
            if confirmed[j]:
                reach = max(radius, confirmed_radius)
        near, near_d2 = _nearest_within(P, pos, reach)
        for i in range(k):
            best, best_d2 = near[i], near_d2[i]
            if best < 0:
                continue
            r = max(radius, confirmed_radius) if confirmed[best] else radius
            if best_d2 <= r * r:
                joined[i] = True
                if first[best] < 0:
                    first[best] = i
        for j in range(n):
            if first[j] >= 0:
                hit[j] = True
                hits[j] += 1
                last_hit[j] = step
                if not confirmed[j]:
                    for a in range(3):
                        pos[j, a] += (P[first[j], a] - pos[j, a]) / hits[j]
    r2 = sensor_range * sensor_range
    for j in range(n):
        if confirmed[j]:
            continue
        d0, d1, d2 = pos[j, 0] - position[0], pos[j, 1] - position[1], pos[j, 2] - position[2]
        if d0 * d0 + d1 * d1 + d2 * d2 <= r2:
            q = _false_rate(pos[j], view_cells, lo, cell, shape, pf, v_sphere, h3)
            # Eq. 16 / Eq. 17 with the local false rate q in place of pf
            log_odds[j] += math.log(pd / q) if hit[j] else math.log((1.0 - pd) / (1.0 - q))
    n_fresh = k - int(joined.sum())
    total = n + n_fresh
    keep = np.empty(total, dtype=np.bool_)
    new_pos = np.empty((total, 3))
    new_hits = np.empty(total, dtype=np.int64)
    new_lo = np.empty(total)
    new_last = np.empty(total, dtype=np.int64)
    new_conf = np.empty(total, dtype=np.bool_)
    new_ids = np.empty(total, dtype=np.int64)
    new_pos[:n], new_hits[:n], new_lo[:n] = pos, hits, log_odds
    new_last[:n], new_conf[:n], new_ids[:n] = last_hit, confirmed, ids
    row = n
    for i in range(k):
        if not joined[i]:
            q = _false_rate(P[i], view_cells, lo, cell, shape, pf, v_sphere, h3)
            new_pos[row] = P[i]
            new_hits[row], new_lo[row], new_last[row] = 1, prior + math.log(pd / q), step
            new_conf[row], new_ids[row] = False, next_id + row - n
            row += 1
    for j in range(total):
        suspect = (not new_conf[j]) and new_hits[j] >= min_hits and new_lo[j] >= threshold
        # evidence has turned against the cluster (below its prior): a false contact
        alive = new_lo[j] >= prior and step - new_last[j] <= forget_after
        keep[j] = new_conf[j] or suspect or alive
    return (new_pos[keep], new_hits[keep], new_lo[keep], new_last[keep], new_conf[keep],
            new_ids[keep], next_id + n_fresh)
