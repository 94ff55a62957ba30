"""One planning step: improved APF (Eq. 33-35) under the turn limits (Eq. 29-32), made safe.

Every simulation step (1 s) the caller gives the vehicle's position, the
direction of its last move, the goal and the known obstacles; :meth:`Planner.step`
returns the next position, at most ``speed * step`` metres away (exactly the
goal when it is that close and can be flown to directly).

Pipeline
--------
1. **Goal.** A goal outside the area is replaced by the nearest point of the
   area. A goal within an obstacle's safety radius (``radius +
   safety_margin``) cannot be reached: it is replaced by the closest safe point
   (on that safety sphere, radially out from the centre) and
   :attr:`Planner.unreachable` is set; the vehicle stops there.
2. **Wanted direction** = direction of the APF total force (Eq. 34 + Eq. 35).
   An obstacle whose influence zone (``rho <= rho0``) contains the goal does
   not repel (the classic "goal non-reachable with obstacles nearby" fix):
   otherwise a goal near an obstacle could never be approached. The safety
   step below alone keeps the vehicle clear of such an obstacle.
3. **Turn limits**: :func:`~companion.planning.turn_limits.limit_direction`
   relative to the heading. When the goal lies inside the vehicle's turning
   circle (radius ``L / (2 sin(azimuth_step / 2))``, 11.5 m) and needs more
   than a direct turn, the vehicle holds its heading instead: turning at the
   limit would orbit the goal for ever. It holds until the goal is one step
   length outside the circle (hysteresis; otherwise the vehicle settles on an
   orbit with the goal on the circle's edge), after which the limited turn
   keeps the goal outside the circle and brings it into the direct-turn cone.
4. **Safety.** The move is accepted when the next position is inside the
   area, outside every known safety sphere (or, for a sphere the vehicle is
   already inside, farther from its centre than now) and *roomy*: a circle
   the vehicle can fly from there, turning ``direct_turn`` every step to one
   side, lies inside the area's side walls (the circle's centre is at least
   its radius ``L / (2 sin(direct_turn / 2))``, 3.9 m, from every wall).
   Flying along that circle keeps the next state roomy, so a vehicle that is
   roomy can always turn away from a wall; without this it could run at a
   wall until every turn-limited move left the area, and then only climb and
   dive there for ever (pure vertical moves keep the heading). Otherwise the
   best safe direction among a fixed set of turn-limit-respecting candidates
   (the ``direct_turn`` cone around the heading, pure vertical moves) is
   taken, preferring in this order: horizontal (a vertical move makes no
   horizontal progress and does not turn, so climbing and diving cannot free
   a vehicle facing a wall), roomy, or the most room when none is (leaving
   the start corner; a climbing heading, whose cone of candidates need not
   hold the circle's next move exactly), closest to the wanted direction.
   Only when none is safe, a last resort
   picks the safe candidate with the smallest turn (counted in
   :attr:`Planner.turn_violations`); when nothing at all is safe the vehicle
   holds its position (counted in :attr:`Planner.holds`). The last resort
   also decides, among horizontal moves only, when the vehicle is stuck: no
   turn-limited horizontal move even stays inside the area (it faces a wall:
   a link that lagged let it drift out and back, say), or the safety step's
   choice is a vertical move back where the last vertical move came from (a
   climb the climb limit made vertical, blocked by a safety sphere ahead of
   a heading into it, and a dive instead). A vertical move keeps the
   heading, so the vehicle would climb and dive there for ever; the smallest
   turn that is safe is a turn on the spot.
5. **Local minima.** The best distance to the goal so far is tracked; when it
   has not improved by half a step within ``stall_window`` steps the planner
   enters *escape* mode (counted in :attr:`Planner.escapes`): the repulsion is
   dropped and the vehicle flies at the goal, the safety step making it slide
   along the blocking safety spheres (for convex spheres the sliding leads
   round the obstacle). Escape ends once the straight line to the goal clears
   every safety sphere by one step length and the vehicle is a step nearer the
   goal than when escape began: repulsion alone can hold a vehicle whose line
   is clear (between a sphere above and one below, heading away from the goal,
   the force flips between a steep climb and a steep dive, each a pure
   vertical move that keeps the heading, and the vehicle never turns).

Limitation: a deep concave pocket formed by several overlapping obstacles
(a cup opening towards the vehicle, wider than the vehicle's turning circle)
can still trap the vehicle in escape mode; :attr:`Planner.escapes` and the
caller's step budget reveal it. Single spheres, pairs and random clusters do
not (see tests/test_planning.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from companion.config import PlannerParams
from companion.geometry import Grid, VectorLike
from companion.planning.apf import _total
from companion.planning.obstacles import ObstacleMap, in_safety_sphere
from companion.planning.turn_limits import (
    _level,
    _limit,
    _turn_ok,
    from_angles,
    is_vertical,
    turn_angle,
)
from companion.planning.vectors import Sphere, Vec, as_vec, clip, dot, sub, unit

__all__ = ["Planner"]

_UP: Vec = (0.0, 0.0, -1.0)
_DOWN: Vec = (0.0, 0.0, 1.0)



def _clip(x: float, lo: float, hi: float) -> float:
    """``np.clip`` of one float: numpy's comparisons, in its order (so that a -0.0 or 0.0
    against an equal bound comes out as the bound, as numpy gives it)."""
    m = x if x > lo else lo
    return m if m < hi else hi

class Planner:
    """Stateful wrapper of the planning step (see module notes).

    Attributes (read-only for callers):
        params, grid: configuration.
        escaping: True while in escape mode (the only steering state).
        unreachable: True when the last goal was moved to the closest safe point.
        effective_goal: the point the last step flew to (the goal, or its closest safe point).
        turn_violations: last-resort moves that broke the turn limits.
        holds: steps with no safe move at all (position held).
        escapes: times the local-minimum detector fired.
    """

    def __init__(self, params: PlannerParams, grid: Grid) -> None:
        self.params = params
        self.grid = grid
        self._L = params.speed * params.step
        self._lo = tuple(float(x) for x in grid.lo)
        self._hi = tuple(float(x) for x in grid.hi)
        self._turn_radius = self._L / (2.0 * math.sin(math.radians(params.azimuth_step) / 2.0))
        # the roomy circle (module notes, item 4): radius, and the centre's offset from the chord
        beta = math.radians(params.direct_turn)
        self._room_circle = (
            None
            if beta <= 0.0
            else (self._L / (2.0 * math.sin(beta / 2.0)), self._L / (2.0 * math.tan(beta / 2.0)),
                  math.cos(beta), math.sin(beta))
        )
        # the climb band: azimuth every 15 deg, five elevations, and the two vertical moves
        mc = params.max_climb
        self._band: tuple[Vec, ...] = tuple(
            from_angles(a, g) for g in (0.0, mc / 2, -mc / 2, mc, -mc) for a in range(0, 360, 15)
        ) + (_UP, _DOWN)
        # the direct-turn cone: (cos, sin * cos phi, sin * sin phi) at three cone angles
        self._cone = tuple(
            (math.cos(t), math.sin(t) * math.cos(f), math.sin(t) * math.sin(f))
            for t in (math.radians(params.direct_turn * k / 3) for k in (1, 2, 3))
            for f in (math.radians(30.0 * j) for j in range(12))
        )
        self.turn_violations = 0
        self.holds = 0
        self.escapes = 0
        self._last_dz = 0.0  # the last move's depth change when it was purely vertical, else 0
        self.reset()

    def reset(self) -> None:
        """Forget the goal, the progress record and escape mode (the counters stay)."""
        self.escaping = False
        self._holding = False
        self.unreachable = False
        self.effective_goal: np.ndarray | None = None
        self._goal: Vec | None = None
        self._best = math.inf
        self._stalled = 0
        self._escaped_from = math.inf  # the distance to the goal when escape mode began

    def reached(self, position: VectorLike, goal: VectorLike) -> bool:
        """True when ``position`` is within ``arrive_distance`` of ``goal`` (m)."""
        return math.dist(as_vec(position, "position"), as_vec(goal, "goal")) <= (
            self.params.arrive_distance
        )

    # -- the step ---------------------------------------------------------------------------

    def step(
        self,
        position: VectorLike,
        heading: VectorLike | None,
        goal: VectorLike,
        obstacles: ObstacleMap,
    ) -> np.ndarray:
        """Next NED position (m) from ``position`` towards ``goal``.

        ``heading`` is the direction of the last move (any length > 0), None at
        the start. ``position`` must lie inside the area (ValueError otherwise,
        as for non-finite input); the result always does too, exactly (the
        candidate checks allow 1e-9 m of round-off; the result is clipped, since
        an autopilot rejects a setpoint a hair outside its fence).
        """
        p = as_vec(position, "position")
        q = self._step(p, heading, goal, obstacles)
        self._last_dz = q[2] - p[2] if math.hypot(q[0] - p[0], q[1] - p[1]) <= 1e-9 else 0.0
        lo, hi = self._lo, self._hi
        return np.array([_clip(q[0], lo[0], hi[0]), _clip(q[1], lo[1], hi[1]),
                         _clip(q[2], lo[2], hi[2])])

    def _step(
        self,
        p: Vec,
        heading: VectorLike | None,
        goal: VectorLike,
        obstacles: ObstacleMap,
    ) -> Vec:
        if not self._inside(p):
            raise ValueError(f"position {p} lies outside the area {self._lo}..{self._hi}")
        h = None if heading is None else unit(as_vec(heading, "heading"), "heading")
        g_raw = as_vec(goal, "goal")
        spheres = obstacles.spheres
        if g_raw != self._goal:
            self.reset()
            self._goal = g_raw
        g = self._safe_goal(g_raw, obstacles)
        self.effective_goal = np.array(g)
        quiet = [s for s in spheres if not self._holds_goal(s, g)]
        dg = math.dist(p, g)
        self._watch(dg)
        L = self._L
        if dg <= L:
            if dg <= 1e-9:
                return g
            v = unit(sub(g, p))
            if _turn_ok(h, v, self.params) and self._safe(p, g, spheres) and self._roomy(g, v, h):
                return g
        w = self._wanted(p, h, g, spheres, quiet)
        d = _limit(h, w, self.params)
        if h is not None and not is_vertical(h) and not is_vertical(d):
            hl = _level(h, self.params)
            if turn_angle(hl, w) > self.params.direct_turn and self._in_turn_circle(p, hl, g):
                d = hl
            else:
                self._holding = False
        q = (p[0] + L * d[0], p[1] + L * d[1], p[2] + L * d[2])
        if self._inside(q) and self._safe(p, q, spheres) and self._roomy(q, d, h):
            return q
        return self._fallback(p, h, w, spheres)

    # -- pieces -----------------------------------------------------------------------------

    def _inside(self, q: Vec) -> bool:
        lo, hi = self._lo, self._hi
        t = 1e-9
        return (
            lo[0] - t <= q[0] <= hi[0] + t
            and lo[1] - t <= q[1] <= hi[1] + t
            and lo[2] - t <= q[2] <= hi[2] + t
        )

    def _safe(self, p: Vec, q: Vec, spheres: Sequence[Sphere]) -> bool:
        """Moving p -> q keeps out of every safety sphere, or leaves one p is already in."""
        m = self.params.safety_margin
        for s in spheres:
            if in_safety_sphere(q, s, m) and (
                not in_safety_sphere(p, s, m) or math.dist(q, s[:3]) <= math.dist(p, s[:3])
            ):
                return False
        return True

    def _roomy(self, q: Vec, v: Vec, h: Vec | None) -> bool:
        """After moving along ``v`` to ``q``, a direct-turn circle fits inside the side walls."""
        return self._room(q, v, h) >= -1e-9

    def _room(self, q: Vec, v: Vec, h: Vec | None) -> float:
        """How far (m) the roomier of the two direct-turn circles from ``q`` is from a side wall
        (negative: it crosses one; -inf without a heading, +inf without a turn limit).

        The heading at ``q`` is ``v`` (``h`` for a vertical move, which keeps
        it). The circle to either side passes through ``q`` and the next moves
        turned by ``direct_turn`` each; its centre is found from the first of them.
        """
        if self._room_circle is None:
            return math.inf
        d = h if is_vertical(v) else v
        if d is None or is_vertical(d):
            return -math.inf
        n = math.hypot(d[0], d[1])
        R, k, cb, sb = self._room_circle
        dn, de = d[0] / n, d[1] / n
        lo, hi = self._lo, self._hi
        best = -math.inf
        for s in (1.0, -1.0):
            un, ue = dn * cb - s * de * sb, s * dn * sb + de * cb
            cn = q[0] + 0.5 * self._L * un - s * k * ue
            ce = q[1] + 0.5 * self._L * ue + s * k * un
            best = max(best, min(cn - lo[0], hi[0] - cn, ce - lo[1], hi[1] - ce) - R)
        return best

    def _holds_goal(self, s: Sphere, g: Vec) -> bool:
        """True when goal ``g`` lies in the influence zone (rho <= rho0) of sphere ``s``."""
        return math.dist(g, s[:3]) - s[3] - self.params.safety_margin <= self.params.rho0

    def _safe_goal(self, g: Vec, obstacles: ObstacleMap) -> Vec:
        """``g`` moved into the area and out of every safety sphere (sets ``unreachable``)."""
        g = clip(g, self._lo, self._hi)
        m = self.params.safety_margin
        for _ in range(len(obstacles) + 1):
            inside = obstacles.containing(g, m)
            if not inside:
                return g
            self.unreachable = True
            s = min(inside, key=lambda s: math.dist(g, s[:3]) - s[3])
            off = sub(g, s[:3])
            u = unit(off) if math.hypot(*off) > 1e-9 else _UP
            R = (s[3] + m) * (1.0 + 1e-9) + 1e-6
            g = clip((s[0] + R * u[0], s[1] + R * u[1], s[2] + R * u[2]), self._lo, self._hi)
        return g

    def _watch(self, dg: float) -> None:
        """Local-minimum detector: no half-step progress within stall_window steps -> escape."""
        if dg < self._best - 0.5 * self._L:
            self._best = dg
            self._stalled = 0
            return
        self._stalled += 1
        if self._stalled >= self.params.stall_window and not self.escaping:
            self.escaping = True
            self.escapes += 1
            self._stalled = 0
            self._escaped_from = dg

    def _wanted(
        self, p: Vec, h: Vec | None, g: Vec, spheres: Sequence[Sphere], quiet: list[Sphere]
    ) -> Vec:
        # escape ends on a clear line once a step's progress is made (the module docstring)
        if self.escaping and self._clear_line(p, g, quiet) and \
                math.dist(p, g) < self._escaped_from - self._L:
            self.escaping = False
        f = sub(g, p) if self.escaping else _total(p, g, quiet, self.params)
        if math.hypot(*f) <= 1e-12:
            f = sub(g, p)
        return unit(f)

    def _clear_line(self, p: Vec, g: Vec, spheres: Sequence[Sphere]) -> bool:
        """True when the segment p-g passes every safety sphere by at least one step."""
        seg = sub(g, p)
        ll = dot(seg, seg)
        for s in spheres:
            rel = sub(s[:3], p)
            t = 0.0 if ll == 0.0 else min(1.0, max(0.0, dot(rel, seg) / ll))
            near = (p[0] + t * seg[0], p[1] + t * seg[1], p[2] + t * seg[2])
            if math.dist(near, s[:3]) < s[3] + self.params.safety_margin + self._L:
                return False
        return True

    def _in_turn_circle(self, p: Vec, h: Vec, g: Vec) -> bool:
        """True when ``g`` is inside the horizontal turning circle on its side of heading ``h``.

        Updates the hold flag (item 3 of the module notes).
        """
        hh = math.hypot(h[0], h[1])
        hn, he = h[0] / hh, h[1] / hh
        rn, re = g[0] - p[0], g[1] - p[1]
        x = rn * hn + re * he
        y = re * hn - rn * he
        R = self._turn_radius
        # hysteresis: once holding, hold until the goal is a step outside the circle
        r = R + self._L if self._holding else R
        self._holding = x * x + (abs(y) - R) ** 2 < r * r
        return self._holding

    def _candidates(self, h: Vec | None) -> list[Vec]:
        """Directions respecting the turn limits from ``h`` (the cone, or the band at the start)."""
        if h is None or is_vertical(h):
            return list(self._band)
        h = _level(h, self.params)
        a = unit((h[1], -h[0], 0.0))
        b = (h[1] * a[2] - h[2] * a[1], h[2] * a[0] - h[0] * a[2], h[0] * a[1] - h[1] * a[0])
        out = [h, _UP, _DOWN]
        for c, sa, sb in self._cone:
            v = (
                c * h[0] + sa * a[0] + sb * b[0],
                c * h[1] + sa * a[1] + sb * b[1],
                c * h[2] + sa * a[2] + sb * b[2],
            )
            if _turn_ok(h, v, self.params):
                out.append(v)
        return out

    def _fallback(self, p: Vec, h: Vec | None, w: Vec, spheres: Sequence[Sphere]) -> Vec:
        """The safety step's search (module notes, item 4)."""
        L = self._L
        best: Vec | None = None
        best_key: tuple[float, ...] | None = None  # set together with best
        walled = True  # no turn-limited horizontal move stays in the area
        for v in self._candidates(h):
            q = (p[0] + L * v[0], p[1] + L * v[1], p[2] + L * v[2])
            if not self._inside(q):
                continue
            walled = walled and is_vertical(v)
            if self._safe(p, q, spheres):
                key: tuple[float, ...] = (not is_vertical(v), min(self._room(q, v, h), 0.0), dot(v, w))
                if best_key is None or key > best_key:
                    best, best_key = q, key
        # a vertical move back where the last one came from (the wanted climb is blocked and the
        # safety step dives, or the other way round) would only repeat: the vehicle is stuck too
        stuck = walled or (best is not None and math.hypot(best[0] - p[0], best[1] - p[1]) <= 1e-9
                           and (best[2] - p[2]) * self._last_dz < 0.0)
        if best is not None and not stuck:
            return best
        # last resort: any safe move (stuck, any horizontal one), the smallest turn first;
        # radial escapes from spheres
        extra = [unit(sub(p, s[:3])) for s in spheres if math.dist(p, s[:3]) > 1e-9]
        ref = w if h is None else h
        best, best_key = None, None
        for v in [u for u in self._band if not (stuck and is_vertical(u))] + extra:
            turn = 0.0 if _turn_ok(h, v, self.params) else turn_angle(ref, v)
            for length in (L, 0.5 * L):
                q = (p[0] + length * v[0], p[1] + length * v[1], p[2] + length * v[2])
                if self._inside(q) and self._safe(p, q, spheres):
                    key = (-turn, dot(v, w))
                    if best_key is None or key > best_key:
                        best, best_key = q, key
                    break
        if best is None or best_key is None:
            self.holds += 1
            return p
        if best_key[0] < 0.0:
            self.turn_violations += 1
        return best
