"""From noisy sonar contacts to suspected targets worth approaching (sections 2, 3.1, 6 step 4).

With pf = 0.1 per cell per scan, a scan produces a false contact somewhere in
view about every other step, so "a contact in view" cannot mean "a suspect"
(the paper's step 4 read literally would chase noise all mission long). The
paper's Eq. 11-17 tell real from false by repetition; we apply the same Bayes
rule at the scale of a contact instead of a 100 m cell:

* target contacts within ``cluster_radius`` of each other form a **cluster**
  (running-mean position);
* each scan that has the cluster's position in view updates the cluster's
  log-odds of "a real target is here": a hit (a contact within the radius)
  adds ``ln(pd / q)``, a miss adds ``ln((1 - pd) / (1 - q))``, where
  ``q = pf * V_sphere / V_seen`` is the chance that one of the cell's false
  contacts (uniform over the seen part of the cell) lands in the cluster's
  sphere by accident — Eq. 16/17 with pf replaced by this local false rate;
* the prior is the expected target count spread over the area's volume, per
  cluster sphere (``expected_targets * V_sphere / V_area``);
* a cluster whose posterior reaches ``suspect_probability`` with at least
  ``min_hits`` contacts is a **suspect**: the vehicle approaches it and asks the
  camera at ``confirm_distance``. Confirmed clusters become targets (and absorb
  later contacts); rejected ones are dropped.

A cluster that is not a suspect is forgotten as soon as the evidence turns
against it (log-odds below the prior: one hit then three misses at 100 m
cells) or when it was not hit for ``forget_after`` steps, so memory stays
bounded by the last few scans' false contacts.

A real target within range is hit ~90 % of scans: three scans make it a
suspect. Two false contacts must fall within 15 m of each other within a
couple of scans to get as far, which is rare (measured in the benchmarks as
"false suspects").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion import kernels
from companion.config import MissionConfig
from companion.geometry import View
from companion.sonar_model import SonarModel

__all__ = ["Cluster", "SuspectTracker", "nearest_within"]

#: Up to this many contact-cluster pairs one dense matrix product is the cheapest search.
DENSE_PAIRS = 4096
#: The 27 bucket offsets of a cube's neighbourhood (itself included).
_CUBE = np.stack(np.meshgrid(*[np.arange(-1, 2)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)


def _pairs_within_buckets(P: np.ndarray, C: np.ndarray, b: float) -> tuple[np.ndarray, np.ndarray]:
    """Every (row of P, row of C) pair in the same or neighbouring ``b``-metre buckets."""
    lo = np.minimum(P.min(axis=0), C.min(axis=0))
    kp = np.floor((P - lo) / b).astype(np.int64) + 1
    kc = np.floor((C - lo) / b).astype(np.int64) + 1
    dims = np.maximum(kp.max(axis=0), kc.max(axis=0)) + 2

    def key(a: np.ndarray) -> np.ndarray:
        return (a[..., 0] * dims[1] + a[..., 1]) * dims[2] + a[..., 2]

    order = np.argsort(key(kc), kind="stable")
    sorted_keys = key(kc)[order]
    q = key(kp[:, None, :] + _CUBE[None, :, :]).ravel()
    first = np.searchsorted(sorted_keys, q, side="left")
    count = np.searchsorted(sorted_keys, q, side="right") - first
    i = np.repeat(np.repeat(np.arange(len(P)), len(_CUBE)), count)
    within = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    return i, order[np.repeat(first, count) + within]


def nearest_within(P: np.ndarray, C: np.ndarray, reach: float, dense_pairs: int = DENSE_PAIRS
                   ) -> tuple[np.ndarray, np.ndarray]:
    """For each row of ``P`` (k, 3): the row of ``C`` (n, 3) nearest to it and the squared
    distance, where that distance is at most ``reach``; (-1, inf) where no row is.

    Ties go to the lower row. Up to ``dense_pairs`` pairs: one k x n matrix
    product (``|p|^2 - 2 p.c + |c|^2``); beyond: a spatial hash with
    ``reach``-sized buckets, so the cost follows the pairs near each other, not
    k x n (at 10 m cells a scan brings ~400 contacts against ~2,000 clusters).
    """
    k, n = len(P), len(C)
    j = np.full(k, -1, dtype=np.int64)
    d2 = np.full(k, np.inf)
    if k == 0 or n == 0:
        return j, d2
    if k * n <= dense_pairs or not reach > 0:
        cross = (P @ C.T) * -2.0
        cross += (C**2).sum(axis=1)
        j = np.argmin(cross, axis=1)
        d2 = (P**2).sum(axis=1) + cross[np.arange(k), j]
    else:
        i, jj = _pairs_within_buckets(P, C, reach)
        dd = ((P[i] - C[jj]) ** 2).sum(axis=1)
        order = np.lexsort((jj, dd, i))
        i, jj, dd = i[order], jj[order], dd[order]
        head = np.concatenate(([True], i[1:] != i[:-1])) if len(i) else np.zeros(0, dtype=bool)
        j[i[head]], d2[i[head]] = jj[head], dd[head]
    far = d2 > reach * reach
    j[far], d2[far] = -1, np.inf
    return j, d2


@dataclass
class Cluster:
    """A suspect handed to the caller: its stable id in the tracker and mean NED position (m)."""

    id: int
    position: np.ndarray
    hits: int
    log_odds: float


class SuspectTracker:
    """Clusters target contacts and ranks suspects (see module docstring).

    Cluster state is kept in parallel arrays so a scan costs a few vectorised
    operations over the live clusters, whose number stays small.
    """

    def __init__(self, cfg: MissionConfig, sonar: SonarModel) -> None:
        """``sonar`` is the mission's :class:`~companion.sonar_model.SonarModel` (grid, pd, pf,
        lattice sample volume)."""
        self.params = cfg.suspect
        self.grid = sonar.grid
        self._lo, self._shape = self.grid.lo, np.asarray(self.grid.shape, dtype=np.int64)
        self._pd, self._pf, self._h3 = sonar.pd, sonar.pf, sonar.sample_volume
        r = self.params.cluster_radius
        self._v_sphere = 4.0 / 3.0 * math.pi * r**3
        area = float(np.prod(cfg.area.size))
        n = max(cfg.mission.expected_targets, 1)
        prior = min(n * self._v_sphere / area, 0.5)
        self._prior = math.log(prior / (1.0 - prior))
        p = self.params.suspect_probability
        self._threshold = math.log(p / (1.0 - p)) if p < 1.0 else math.inf
        self.pos = np.zeros((0, 3))
        self.hits = np.zeros(0, dtype=np.int64)
        self.log_odds = np.zeros(0)
        self.last_hit = np.zeros(0, dtype=np.int64)
        self.confirmed = np.zeros(0, dtype=bool)
        self.ids = np.zeros(0, dtype=np.int64)
        self._next_id = 0
        self.false_suspects = 0

    def __len__(self) -> int:
        return len(self.hits)

    # -- evidence -------------------------------------------------------------
    def _false_rate(self, positions: np.ndarray, view: View) -> np.ndarray:
        """Local false-contact rate q for a cluster sphere at each of ``positions``."""
        n_seen = view.seen_count(np.asarray(self.grid.ned_to_flat(positions)))
        seen = np.maximum(n_seen, 1) * self._h3
        return np.minimum(self._pf * self._v_sphere / seen, 0.5)

    def observe(self, targets: np.ndarray, view: View, step: int,
                position: np.ndarray, sensor_range: float) -> None:
        """Fold one scan's TARGET contacts (positions (k, 3), :attr:`Scan.targets`) into the
        clusters (hits, misses, new clusters).

        A contact joins the nearest cluster within ``cluster_radius`` (within
        ``confirm_distance`` of a confirmed one); a cluster counts at most one
        hit per scan. Contacts that join none start new clusters.
        """
        P = np.asarray(targets, dtype=float).reshape(-1, 3)
        kern = kernels.compiled()
        if kern is not None:
            p = self.params
            (self.pos, self.hits, self.log_odds, self.last_hit, self.confirmed, self.ids,
             self._next_id) = kern.tracker_observe(
                self.pos, self.hits, self.log_odds, self.last_hit, self.confirmed, self.ids,
                self._next_id, P, np.asarray(view.cells, dtype=np.int64), int(step),
                np.asarray(position, dtype=float), float(sensor_range), float(p.cluster_radius),
                float(p.confirm_distance), self._pd, self._pf, self._v_sphere, self._h3,
                self._prior, self._threshold, int(p.min_hits), int(p.forget_after),
                self._lo, float(self.grid.cell), self._shape)
            return
        n = len(self)
        hit = np.zeros(n, dtype=bool)
        fresh = P
        if n and len(P):
            radii = self._radii()
            j, d2 = nearest_within(P, self.pos, float(radii.max()))
            joined = j >= 0
            joined[joined] = d2[joined] <= radii[j[joined]] ** 2
            fresh = P[~joined]
            # the first contact of a scan that joins a cluster is its hit
            cl, first = np.unique(j[joined], return_index=True)
            hit[cl] = True
            self.hits[cl] += 1
            self.last_hit[cl] = step
            move = cl[~self.confirmed[cl]]
            if len(move):
                src = P[joined][first][~self.confirmed[cl]]
                self.pos[move] += (src - self.pos[move]) / self.hits[move][:, None]
        upd = ~self.confirmed & (((self.pos - position) ** 2).sum(axis=1) <= sensor_range**2)
        if upd.any():
            q = self._false_rate(self.pos[upd], view)
            # Eq. 16 / Eq. 17 with the local false rate q in place of pf
            self.log_odds[upd] += np.where(
                hit[upd], np.log(self._pd / q), np.log((1.0 - self._pd) / (1.0 - q))
            )
        if len(fresh):
            q = self._false_rate(fresh, view)
            k = len(fresh)
            self.pos = np.vstack([self.pos, fresh])
            self.hits = np.append(self.hits, np.ones(k, dtype=np.int64))
            self.log_odds = np.append(self.log_odds, self._prior + np.log(self._pd / q))
            self.last_hit = np.append(self.last_hit, np.full(k, step))
            self.confirmed = np.append(self.confirmed, np.zeros(k, dtype=bool))
            self.ids = np.append(self.ids, np.arange(self._next_id, self._next_id + k))
            self._next_id += k
        self._forget(step)

    def _radii(self) -> np.ndarray:
        """Join radius of each cluster (m): larger around a confirmed target."""
        p = self.params
        return np.where(self.confirmed, max(p.cluster_radius, p.confirm_distance), p.cluster_radius)

    def _suspect_mask(self) -> np.ndarray:
        return (~self.confirmed & (self.hits >= self.params.min_hits)
                & (self.log_odds >= self._threshold))

    def _forget(self, step: int) -> None:
        # evidence has turned against the cluster (below its prior): a false contact
        alive = (self.log_odds >= self._prior) & (step - self.last_hit <= self.params.forget_after)
        keep = self.confirmed | self._suspect_mask() | alive
        if not keep.all():
            self._select(keep)

    def _select(self, keep: np.ndarray) -> None:
        self.pos, self.hits, self.log_odds = self.pos[keep], self.hits[keep], self.log_odds[keep]
        self.last_hit, self.confirmed = self.last_hit[keep], self.confirmed[keep]
        self.ids = self.ids[keep]

    def _row(self, cluster_id: int) -> int:
        rows = np.flatnonzero(self.ids == cluster_id)
        if not len(rows):
            raise KeyError(f"no cluster with id {cluster_id}")
        return int(rows[0])

    def __contains__(self, cluster_id: int) -> bool:
        return bool(np.any(self.ids == cluster_id))

    # -- suspects -------------------------------------------------------------
    def nearest_suspect(self, position: np.ndarray) -> Cluster | None:
        """The suspect closest to ``position``, or None."""
        idx = np.flatnonzero(self._suspect_mask())
        if not len(idx):
            return None
        j = int(idx[np.argmin(((self.pos[idx] - position) ** 2).sum(axis=1))])
        return Cluster(int(self.ids[j]), self.pos[j].copy(), int(self.hits[j]),
                       float(self.log_odds[j]))

    def position_of(self, cluster_id: int) -> np.ndarray:
        """Current mean position of a cluster (it moves as contacts arrive)."""
        return self.pos[self._row(cluster_id)].copy()

    def confirm(self, cluster_id: int, true_position: np.ndarray) -> None:
        """The camera saw a target: pin the cluster there; it absorbs later contacts."""
        j = self._row(cluster_id)
        self.confirmed[j] = True
        self.pos[j] = np.asarray(true_position, dtype=float)

    def reject(self, cluster_id: int) -> None:
        """The camera saw nothing: drop the cluster (a false suspect)."""
        self.false_suspects += 1
        self._select(self.ids != cluster_id)

    @property
    def n_confirmed(self) -> int:
        return int(self.confirmed.sum())

    @property
    def n_suspects(self) -> int:
        """Clusters that are suspects now (enough evidence, not confirmed)."""
        return int(self._suspect_mask().sum())
