"""The simulated sonar: one scan per step under the paper's sensor model (Eq. 3, Eq. 7-8).

This module is one half of the contract with the probability map
(:mod:`companion.maps`); the other half is the map's observation model. Both
use the same :class:`~companion.geometry.SampleLattice` (a grid of cells over
the area, a lattice spacing and the radius ``R``), so "in view" means the same
thing to both. The simulator's values are the *true* ones
(:class:`~sim_vehicle.truth.SonarTruth`: range, pd, pf, cell, spacing, noise),
which default to what the mission believes; when they differ, the map's
model is wrong in the way the user asked for. Per scan from NED position ``p``:

1. **In view.** A lattice sample point is in view when it lies within ``R``
   of ``p`` (Eq. 3 applied to the point); a cell is in view when at least one
   of its sample points is (``SampleLattice.in_view(p)``).
2. **Real targets (Eq. 3, Eq. 7).** Every target within ``R`` of ``p`` is
   reported, independently, with probability ``pd``, as a TARGET contact at
   its true position plus N(0, position_sigma^2) noise per axis. A target
   beyond ``R`` is never reported, even when its cell is in view.
3. **False contacts (Eq. 8).** Every cell in view that holds no target
   within ``R`` of ``p`` produces, independently, with probability ``pf``, one
   false TARGET contact, at a random point of the seen part of that cell: an
   in-view sample point of the cell is picked uniformly, then the contact is
   drawn uniformly in that point's sub-cube (+-h/2 per axis, h the lattice
   spacing), redrawn (up to 8 times, then the sample point itself) until it is
   within ``R`` of ``p``, and kept inside the cell. So a false contact is
   always within ``R`` and in its own cell, and a cell never yields more than
   one contact per scan. A cell whose only target lies beyond ``R`` counts as
   holding no target (its target cannot be seen from ``p``).
4. **Obstacles.** Every obstacle whose surface is within ``R``
   (``|centre - p| - radius <= R``) is reported with probability ``pd`` as an
   OBSTACLE contact at its centre plus N(0, position_sigma^2) per axis, with
   radius ``true radius + N(0, radius_sigma^2)``, at least 0.5 m. There are no
   false obstacles. Obstacles do not hide what lies behind them (no occlusion).

Every contact carries ``sigma = position_sigma``; the TARGET contacts come in a
random order (the order tells nothing about which are real), the OBSTACLE
contacts after them. A scan is a function of the position, the world and the
state of the ``rng`` passed in: the same state gives the same scan.
"""

from __future__ import annotations

import math

import numpy as np

from companion.config import AreaParams
from companion.geometry import Grid, SampleLattice
from companion.kernels import compiled
from companion.observations import KIND_OBSTACLE, KIND_TARGET, Scan
from sim_vehicle.truth import SonarTruth
from sim_vehicle.world import World, as_point, distances

__all__ = ["SimSonar", "MIN_OBSTACLE_RADIUS"]

#: Reported obstacle radii are floored at this (m).
MIN_OBSTACLE_RADIUS = 0.5

_REDRAWS = 8  # attempts to draw a false contact within range before using the sample point


class SimSonar:
    """The simulated sonar of one mission over one world (see the module docstring).

    Attributes: ``grid`` and ``lattice`` (the map's too, while the truth is
    what the mission believes), ``params`` (the :class:`SonarTruth`), ``world``.
    ``area`` is the search area; it is cut into cells of ``truth.cell``.
    """

    def __init__(self, truth: SonarTruth, area: AreaParams, world: World) -> None:
        self.params = truth
        self.world = world
        self.grid = Grid(tuple(area.origin), tuple(area.size), truth.cell)
        self.lattice = SampleLattice(self.grid, truth.sample_spacing, truth.range)
        cells = self.grid.ned_to_flat(world.targets.reshape(-1, 3))
        self._target_cells = np.asarray(cells, dtype=np.int64).reshape(-1)
        g = self.grid
        self._grid_args = (g.lo, float(g.cell), np.asarray(g.shape, dtype=np.int64))  # the kernel's

    def scan(self, position: np.ndarray, time: float, rng: np.random.Generator) -> Scan:
        """One scan from NED ``position`` (m) at vehicle ``time`` (s)."""
        p = as_point(position, "sonar position")
        if not (isinstance(time, (int, float)) and math.isfinite(time)):
            raise ValueError(f"scan time must be a finite number of seconds, got {time!r}")
        sp = self.params
        kern = compiled()
        if kern is not None:  # the whole scan in one call: the same draws, the same contacts
            view = self.lattice.in_view(p)
            w = self.world
            targets, centres, radii = kern.sonar_scan(
                rng, p, sp.range, sp.pd, sp.pf, sp.position_sigma, sp.radius_sigma,
                MIN_OBSTACLE_RADIUS, w.targets, self._target_cells, *view.groups, view.points,
                self.lattice.h / 2.0, *self._grid_args, w.obstacle_centres, w.obstacle_radii,
                _REDRAWS)
        else:
            targets, centres, radii = self._scan(p, rng)
        # the targets first, then the obstacles
        k, n = len(targets), len(targets) + len(centres)
        kinds, sizes = np.full(n, KIND_TARGET, dtype=np.int64), np.zeros(n)
        if n > k:
            kinds[k:], sizes[k:] = KIND_OBSTACLE, radii
            targets = np.concatenate((targets, centres))
        return Scan(float(time), p, sp.range, targets, np.full(n, sp.position_sigma), kinds, sizes)

    def _scan(self, p: np.ndarray, rng: np.random.Generator
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The numpy reference of a scan from ``p``: the TARGET contacts (k, 3) in their random
        order, the OBSTACLE contacts' centres (m, 3) and radii (m,)."""
        sp = self.params
        R = sp.range
        # Eq. 3 + Eq. 7: each target within R is detected with probability pd
        in_range = distances(self.world.targets, p) <= R
        seen = self.world.targets[in_range]
        hit = rng.random(len(seen)) < sp.pd
        real = seen[hit] + rng.normal(0.0, sp.position_sigma, size=(int(hit.sum()), 3))

        false = self._false_contacts(p, self._target_cells[in_range], rng)
        targets = np.concatenate([real, false])[rng.permutation(len(real) + len(false))]

        # obstacles whose surface is within R, each detected with probability pd
        w = self.world
        near = distances(w.obstacle_centres, p) - w.obstacle_radii <= R
        centres, radii = w.obstacle_centres[near], w.obstacle_radii[near]
        hit = rng.random(len(centres)) < sp.pd
        n = int(hit.sum())
        centres = centres[hit] + rng.normal(0.0, sp.position_sigma, size=(n, 3))
        radii = np.maximum(radii[hit] + rng.normal(0.0, sp.radius_sigma, size=n),
                           MIN_OBSTACLE_RADIUS)
        return targets, centres, radii

    def _false_contacts(self, p: np.ndarray, held: np.ndarray,
                        rng: np.random.Generator) -> np.ndarray:
        """Eq. 8: at most one false contact (k, 3) per in-view cell not in ``held`` (flat ids)."""
        view = self.lattice.in_view(p)
        cells, start, count = view.groups  # points are grouped by cell, cells sorted
        draw = rng.random(len(cells))
        fire = np.flatnonzero((draw < self.params.pf) & ~np.isin(cells, held) if len(held)
                              else draw < self.params.pf)
        # a uniformly chosen in-view sample point of each firing cell
        pick = start[fire] + np.minimum(
            (rng.random(len(fire)) * count[fire]).astype(np.int64), count[fire] - 1
        )
        centre = view.points[pick]
        half = self.lattice.h / 2.0
        out = centre + rng.uniform(-half, half, size=centre.shape)
        for _ in range(_REDRAWS):
            bad = distances(out, p) > self.params.range
            if not bad.any():
                break
            out[bad] = centre[bad] + rng.uniform(-half, half, size=(int(bad.sum()), 3))
        else:
            bad = distances(out, p) > self.params.range
            out[bad] = centre[bad]
        g = self.grid
        lo = g.lo + g.unflat(cells[fire]) * g.cell
        return np.clip(out, lo, np.nextafter(lo + g.cell, -np.inf))

