"""The vehicle's turn and climb limits (paper section 5.1, Eq. 29-32).

Conventions
-----------
Directions are unit vectors ``(north, east, down)`` in local NED. The paper's
x, y, z are north, east, down, so:

* azimuth ``alpha = atan2(east, north)`` (deg): the paper's alpha, the angle of
  the horizontal component from the x (north) axis;
* elevation ``gamma = atan2(-down, hypot(north, east))`` (deg): the angle to the
  horizontal (xoy) plane, **positive when climbing** (moving up, towards
  smaller depth), -90 straight down, +90 straight up.

Interpretations
---------------
* **Climb limit (section 5.1).** A move must have ``|gamma| <= max_climb``
  (30 deg) or be purely vertical (``|gamma| = 90``, made with the auxiliary
  vertical thrusters). A wanted direction with ``max_climb < |gamma| < 90``
  becomes a pure vertical move up or down (the sign of its vertical component),
  as the paper says: "move upward at a fixed speed in the vertical direction
  until the angle meets the condition". The caller re-asks every step, so the
  vehicle moves vertically until the direction to its goal is flat enough.
* **Vertical moves are not hull turns.** Entering or leaving a pure vertical
  move is therefore exempt from Eq. 29-32, and since a vertical unit vector
  carries no azimuth, the move after a vertical one may take any azimuth
  (within the climb limit). A heading that violates the climb limit without
  being vertical (e.g. a caller's raw estimate) is first levelled to the
  nearest admissible elevation; both functions below use that levelled heading.
* **Eq. 29.** ``theta`` is the angle between the previous direction ``v1`` and
  the wanted one ``v2``; ``theta <= direct_turn`` (30 deg): take ``v2``.
* **Eq. 30-32.** Otherwise ``v0 = v1 + dv`` is read as ``v1`` rotated by at most
  ``azimuth_step`` (10 deg) in azimuth and at most ``elevation_step`` (5 deg) in
  elevation towards ``v2``. Eq. 31's beta is the same azimuth measured from the
  y axis (``beta = 90 - alpha``), so one azimuth step covers both Eq. 30 and 31.
  The middle rows ("|a2 - a1| / 10") are read as "turn the remaining small
  angle": the printed quotient is a unit slip (a fraction of a degree would
  never close the gap). The azimuth difference is wrapped to (-180, 180]; the
  turn goes the short way round.
"""

from __future__ import annotations

import math

import numpy as np

from companion.config import PlannerParams
from companion.geometry import VectorLike
from companion.planning.vectors import Vec, as_vec, dot, unit

__all__ = [
    "azimuth",
    "elevation",
    "from_angles",
    "is_vertical",
    "turn_angle",
    "limit_direction",
    "turn_ok",
]

#: Angle tolerance (deg) of the limit checks, for round-off only.
ANGLE_TOL = 1e-6
_UP: Vec = (0.0, 0.0, -1.0)
_DOWN: Vec = (0.0, 0.0, 1.0)


def azimuth(v: Vec) -> float:
    """Azimuth alpha (deg) of direction ``v``: ``atan2(east, north)``; 0 for a vertical ``v``."""
    return math.degrees(math.atan2(v[1], v[0]))


def elevation(v: Vec) -> float:
    """Elevation gamma (deg) of direction ``v`` above the horizontal plane; + is climbing."""
    return math.degrees(math.atan2(-v[2], math.hypot(v[0], v[1])))


def from_angles(alpha: float, gamma: float) -> Vec:
    """Unit NED direction with azimuth ``alpha`` and elevation ``gamma`` (deg)."""
    a, g = math.radians(alpha), math.radians(gamma)
    c = math.cos(g)
    return (c * math.cos(a), c * math.sin(a), -math.sin(g))


def is_vertical(v: Vec) -> bool:
    """True for a pure vertical unit direction (``|gamma| = 90`` within ANGLE_TOL)."""
    return math.hypot(v[0], v[1]) <= math.sin(math.radians(ANGLE_TOL))


def turn_angle(a: Vec, b: Vec) -> float:
    """Angle theta (deg) between unit directions ``a`` and ``b`` (Eq. 29)."""
    return math.degrees(math.acos(max(-1.0, min(1.0, dot(a, b)))))


def _wrap(deg: float) -> float:
    """``deg`` wrapped to (-180, 180]."""
    w = math.fmod(deg, 360.0)
    if w > 180.0:
        w -= 360.0
    elif w <= -180.0:
        w += 360.0
    return w


def _clip(x: float, limit: float) -> float:
    return max(-limit, min(limit, x))


def _level(h: Vec, params: PlannerParams) -> Vec:
    """Heading ``h`` with its elevation clamped into the climb band (see module notes)."""
    g = elevation(h)
    if abs(g) <= params.max_climb:
        return h
    return from_angles(azimuth(h), math.copysign(params.max_climb, g))


def _prev(v_prev: VectorLike | None) -> Vec | None:
    return None if v_prev is None else unit(as_vec(v_prev, "v_prev"), "v_prev")


def limit_direction(
    v_prev: VectorLike | None, v_wanted: VectorLike, params: PlannerParams
) -> np.ndarray:
    """The direction actually flown (Eq. 29-32 and the climb limit) when ``v_wanted`` is wanted.

    ``v_prev`` is the direction of the last move (None at the start: no turn
    limit applies); both need not be unit vectors. Returns a unit NED vector
    that satisfies :func:`turn_ok` with ``v_prev``.
    """
    return np.array(_limit(_prev(v_prev), unit(as_vec(v_wanted, "v_wanted"), "v_wanted"), params))


def _limit(h: Vec | None, w: Vec, params: PlannerParams) -> Vec:
    """:func:`limit_direction` on unit tuples (the planner's hot path)."""
    g2 = elevation(w)
    if abs(g2) > params.max_climb + ANGLE_TOL:
        # section 5.1: 30 < |gamma| <= 90 becomes a pure vertical move (exempt from Eq. 29)
        return _UP if g2 > 0 else _DOWN
    if h is None or is_vertical(h):
        return w
    h = _level(h, params)
    # Eq. 29: turn directly up to direct_turn
    if turn_angle(h, w) <= params.direct_turn + ANGLE_TOL:
        return w
    a1, g1 = azimuth(h), elevation(h)
    # Eq. 30-31: at most azimuth_step in azimuth; Eq. 32: at most elevation_step in elevation
    da = _clip(_wrap(azimuth(w) - a1), params.azimuth_step)
    dg = _clip(g2 - g1, params.elevation_step)
    return from_angles(a1 + da, g1 + dg)


def turn_ok(v_prev: VectorLike | None, v_next: VectorLike, params: PlannerParams) -> bool:
    """True when moving along ``v_next`` after ``v_prev`` respects Eq. 29-32 and the climb limit.

    Allowed: ``v_next`` within ``direct_turn`` of (levelled) ``v_prev`` (Eq. 29),
    or within one azimuth and one elevation step of it (Eq. 30-32); any
    direction after a vertical move or at the start; a vertical move at any
    time. ``v_next`` must satisfy the climb limit in every case.
    """
    return _turn_ok(_prev(v_prev), unit(as_vec(v_next, "v_next"), "v_next"), params)


def _turn_ok(h: Vec | None, n: Vec, params: PlannerParams) -> bool:
    """:func:`turn_ok` on unit tuples."""
    if is_vertical(n):
        return True
    gn = elevation(n)
    if abs(gn) > params.max_climb + ANGLE_TOL:
        return False
    if h is None or is_vertical(h):
        return True
    h = _level(h, params)
    if turn_angle(h, n) <= params.direct_turn + ANGLE_TOL:
        return True
    return (
        abs(_wrap(azimuth(n) - azimuth(h))) <= params.azimuth_step + ANGLE_TOL
        and abs(gn - elevation(h)) <= params.elevation_step + ANGLE_TOL
    )
