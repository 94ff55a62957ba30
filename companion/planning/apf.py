"""Improved artificial potential field (paper section 5.2, Eq. 33-35).

Positions are local NED metres. Forces are ``-grad U`` (units of the gains).

Interpretations
---------------
* **Attraction, Eq. 33-34.** ``U_att = 1/2 k_att |X - Xg|^2``. Eq. 34 prints
  the force magnitude ``k_att |X - Xg|``; that is the gradient's magnitude
  (the text's "derivative with respect to the distance"), so the force is
  ``F_att = k_att (Xg - X)``: towards the goal, growing with the distance,
  zero at the goal.
* **Repulsion, Eq. 35** (erratum: the bracket must read ``1/rho - 1/rho0``,
  otherwise the potential is discontinuous at ``rho0``)::

      U_rep = 1/2 r^s k_rep (1/rho - 1/rho0)^2   for rho <= rho0, else 0

  with ``s = size_exponent`` (1.3) and ``r`` the largest distance from the
  obstacle's centre to its corners; for the sphere obstacles our sonar
  reports that is the sphere's radius. ``rho`` is read as the distance from
  the vehicle to the obstacle's **safety surface**: ``|X - c| - r -
  safety_margin``, so the field becomes infinite where the vehicle would
  violate the safety margin, and ``rho0`` is the influence distance beyond it.
  The force is ``F_rep = r^s k_rep (1/rho - 1/rho0) / rho^2 * (X - c)/|X - c|``.
* Inside the safety surface (``rho <= 0``, e.g. an obstacle discovered late)
  the potential and force are evaluated at ``rho = RHO_MIN``: finite, maximal,
  pushing away from the centre (straight up, -down, if the vehicle is exactly
  at the centre).
* ``k_att``, ``k_rep`` and ``rho0`` are not given in the paper; the defaults in
  :class:`~companion.config.PlannerParams` (1, 1e5, 30 m) turn the vehicle
  away from a 16 m obstacle some 15 m beyond its safety surface when the goal
  is 500 m away.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from companion.config import PlannerParams
from companion.geometry import VectorLike
from companion.planning.vectors import Sphere, Vec, as_vec, norm, sub

__all__ = [
    "RHO_MIN",
    "attraction_potential",
    "attraction_force",
    "surface_distance",
    "repulsion_potential",
    "repulsion_force",
    "total_force",
]

#: Smallest rho (m) the repulsion is evaluated at (see module notes).
RHO_MIN = 1e-3


def attraction_potential(pos: VectorLike, goal: VectorLike, k_att: float) -> float:
    """Eq. 33: ``1/2 k_att |X - Xg|^2``."""
    d = norm(sub(as_vec(pos, "pos"), as_vec(goal, "goal")))
    return 0.5 * k_att * d * d


def attraction_force(pos: VectorLike, goal: VectorLike, k_att: float) -> np.ndarray:
    """Eq. 34 (as a gradient): ``k_att (Xg - X)``, magnitude ``k_att |X - Xg|``."""
    return np.array(_attraction(as_vec(pos, "pos"), as_vec(goal, "goal"), k_att))


def _attraction(p: Vec, g: Vec, k_att: float) -> Vec:
    return (k_att * (g[0] - p[0]), k_att * (g[1] - p[1]), k_att * (g[2] - p[2]))


def surface_distance(
    pos: VectorLike, centre: VectorLike, radius: float, safety_margin: float
) -> float:
    """rho of Eq. 35: distance (m) from ``pos`` to the obstacle's safety surface (< 0 inside)."""
    d = norm(sub(as_vec(pos, "pos"), as_vec(centre, "centre")))
    return d - _radius(radius) - safety_margin


def _radius(radius: float) -> float:
    r = float(radius)
    if not (math.isfinite(r) and r >= 0.0):
        raise ValueError(f"obstacle radius must be finite and >= 0 m, got {radius!r}")
    return r


def repulsion_potential(
    pos: VectorLike, centre: VectorLike, radius: float, params: PlannerParams
) -> float:
    """Eq. 35 (corrected): ``1/2 r^s k_rep (1/rho - 1/rho0)^2`` within ``rho0``, else 0."""
    rho = surface_distance(pos, centre, radius, params.safety_margin)
    if rho > params.rho0:
        return 0.0
    rho = max(rho, RHO_MIN)
    b = 1.0 / rho - 1.0 / params.rho0
    return 0.5 * _radius(radius) ** params.size_exponent * params.k_rep * b * b


def repulsion_force(
    pos: VectorLike, centre: VectorLike, radius: float, params: PlannerParams
) -> np.ndarray:
    """``-grad`` of Eq. 35: away from the centre, ``r^s k_rep (1/rho - 1/rho0) / rho^2``."""
    c = as_vec(centre, "centre")
    return np.array(_repulsion(as_vec(pos, "pos"), (*c, _radius(radius)), params))


def _repulsion(p: Vec, sphere: Sphere, params: PlannerParams) -> Vec:
    dn, de, dd = p[0] - sphere[0], p[1] - sphere[1], p[2] - sphere[2]
    d = math.sqrt(dn * dn + de * de + dd * dd)
    rho = d - sphere[3] - params.safety_margin
    if rho > params.rho0:
        return (0.0, 0.0, 0.0)
    rho = max(rho, RHO_MIN)
    f = sphere[3] ** params.size_exponent * params.k_rep * (1.0 / rho - 1.0 / params.rho0)
    f /= rho * rho
    if d == 0.0:
        return (0.0, 0.0, -f)
    f /= d
    return (f * dn, f * de, f * dd)


def _total(p: Vec, g: Vec, spheres: Iterable[Sphere], params: PlannerParams) -> Vec:
    fn, fe, fd = _attraction(p, g, params.k_att)
    for s in spheres:
        rn, re, rd = _repulsion(p, s, params)
        fn, fe, fd = fn + rn, fe + re, fd + rd
    return (fn, fe, fd)


def total_force(
    pos: VectorLike,
    goal: VectorLike,
    obstacles: tuple[np.ndarray, np.ndarray],
    params: PlannerParams,
) -> np.ndarray:
    """Eq. 34 plus Eq. 35 summed over ``obstacles`` = (centres (n, 3) m, radii (n,) m)."""
    centres, radii = obstacles
    c = np.asarray(centres, dtype=float).reshape(-1, 3)
    r = np.asarray(radii, dtype=float).reshape(-1)
    if len(c) != len(r):
        raise ValueError(f"{len(c)} obstacle centres but {len(r)} radii")
    spheres = [(*as_vec(ci, "obstacle centre"), _radius(ri)) for ci, ri in zip(c, r, strict=True)]
    return np.array(_total(as_vec(pos, "pos"), as_vec(goal, "goal"), spheres, params))
