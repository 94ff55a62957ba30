"""Ground truth for the simulator: targets and spherical obstacles (section 7), from a world file.

Only the simulator reads a world; the companion knows the mission file alone
(see :mod:`companion.mission`). Positions are local NED metres; the paper's
``(x, y, z)`` is our ``(north, east, down)`` (see :mod:`companion.geometry`).

World file format (TOML)::

    name = "paper-7.1"
    [[targets]]                      # one block per target (Table 2)
    position = [608, 470, 572]       # NED m
    [[obstacles]]                    # one block per obstacle (Table 1)
    center = [30, 108, 104]          # NED m
    radius = 16                      # m, > 0 (section 7: obstacles are spheres)
    [random_targets]                 # instead of [[targets]]: a protocol (Table 3)
    count = 15                       # targets drawn per trial
    lo = [0, 0, 0]                   # optional region, NED m (default: the area)
    hi = [800, 800, 800]
    min_clearance = 10.0             # m kept from every obstacle surface
    min_separation = 0.0             # m between two targets
    one_per_cell = 100.0             # m; at most one target per cell this size (0: off)
    [sonar]                          # optional: the real sonar, if not what the mission assumes
    pd = 0.7                         # (also range, pf, cell, sample_spacing, position_sigma,
    pf = 0.2                         #  radius_sigma; see sim_vehicle.truth)
    [motion]                         # optional: speed, step, direct_turn, azimuth_step, max_climb
    [camera]                         # optional: range

Targets and obstacles are fixed for the whole mission (the paper's targets
are stationary, section 2). Every problem is one :class:`ConfigError` line
naming the file and the field, e.g. ``x.world.toml: targets[3].position: must
be 3 numbers, got [1, 2]`` (indices are 0-based, in file order). A world holds
at most :data:`~companion.config.MAX_TARGETS` targets (listed or drawn) and
:data:`MAX_OBSTACLES` obstacles, counted before anything is built; coordinates
lie within :data:`~companion.config.MAX_COORDINATE`; with the mission's area,
no obstacle is wider than the area's diagonal and none contains the vehicle's
start or a target. :func:`empty_world_warning` says when a world has no
target for a mission that expects some (a warning: such a search runs to
``max_steps``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from companion.config import MAX_COORDINATE, MAX_TARGETS, AreaParams
from companion.kernels import compiled
from companion.mission import read_toml
from companion.params import ConfigError, from_mapping, param
from sim_vehicle.truth import TRUTH_TABLES, check_truth_tables

__all__ = [
    "World",
    "RandomTargets",
    "load_world",
    "random_targets",
    "collision",
    "clearance",
    "as_point",
    "distances",
    "empty_world_warning",
    "MAX_OBSTACLES",
]

#: Obstacles a world may hold (the paper: 5); every scan and every random draw measures
#: the distance to each.
MAX_OBSTACLES = 1_000

_DRAW_ROUNDS = 100  # batches of candidates tried by random_targets before giving up


def as_point(value: Any, what: str = "position") -> np.ndarray:
    """``value`` as a float NED point of shape (3,); ValueError unless it is 3 finite numbers."""
    try:
        p = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be 3 numbers, got {value!r}") from None
    if p.shape != (3,) or not all(map(math.isfinite, p.tolist())):
        raise ValueError(f"{what} must be 3 finite numbers, got {value!r}")
    return p


def _frozen(a: Any, tail: tuple[int, ...], what: str) -> np.ndarray:
    """A read-only float copy of ``a``, which must have shape (n, *tail) (n may be 0)."""
    arr = np.array(a, dtype=float)
    if arr.size == 0:
        arr = arr.reshape((0, *tail))
    if arr.shape[1:] != tail or arr.ndim != 1 + len(tail) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be finite numbers of shape (n, {', '.join(map(str, tail))})"
                         f", got shape {arr.shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class RandomTargets:
    """A random-target protocol (section 7.2, Table 3: "15 targets are randomly generated").

    ``region`` is ``(lo, hi)`` NED m or None for the whole area. The paper does
    not say where its random targets lie (its Table 2 targets all lie well
    inside the cube, which may explain its low step counts); the shipped
    ``paper_table3_inner`` world is that inner-region variant, labelled as such.
    """

    count: int = param(15, lo=1, hi=MAX_TARGETS, doc="targets drawn per trial")
    min_clearance: float = param(10.0, units="m", lo=0.0, doc="kept from every obstacle surface")
    min_separation: float = param(0.0, units="m", lo=0.0, doc="least distance between two targets")
    one_per_cell: float = param(
        0.0, units="m", lo=0.0, doc="at most one target per cell this size (section 2.3); 0: off",
    )
    region: tuple | None = None


@dataclass(frozen=True)
class World:
    """Ground truth of one simulated mission.

    Attributes (read-only):

    * ``targets`` — (n, 3) true target positions, NED m;
    * ``obstacle_centres`` — (m, 3) sphere centres, NED m;
    * ``obstacle_radii`` — (m,) sphere radii, m (> 0);
    * ``name`` — scenario name; ``source`` — the file it came from (or ``"<code>"``);
    * ``random`` — the random-target protocol of the file, if any (see :meth:`draw_targets`);
    * ``truth`` — the file's ``[sonar]``/``[motion]``/``[camera]`` values, checked
      (:func:`sim_vehicle.truth.check_truth_tables`); :meth:`sim_vehicle.truth.Truth.of`
      completes them with the mission's.
    """

    targets: np.ndarray
    obstacle_centres: np.ndarray
    obstacle_radii: np.ndarray
    name: str = "unnamed"
    source: str = "<code>"
    random: RandomTargets | None = None
    truth: tuple = ()

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "targets", _frozen(self.targets, (3,), "targets"))
        set_(self, "obstacle_centres", _frozen(self.obstacle_centres, (3,), "obstacle centres"))
        set_(self, "obstacle_radii", _frozen(self.obstacle_radii, (), "obstacle radii"))
        if len(self.obstacle_radii) != len(self.obstacle_centres):
            raise ValueError("need one radius per obstacle centre")
        if np.any(self.obstacle_radii <= 0):
            raise ValueError("obstacle radii must be > 0 m")

    def with_targets(self, targets: np.ndarray) -> World:
        """This world with ``targets`` (n, 3) NED m instead of its own."""
        return dataclasses.replace(self, targets=targets)

    def draw_targets(self, rng: np.random.Generator, area: AreaParams) -> World:
        """One trial of the file's random-target protocol (self when it has none)."""
        if self.random is None:
            return self
        r = self.random
        targets = random_targets(
            rng, r.count, area, self, region=r.region, min_clearance=r.min_clearance,
            one_per_cell_of=r.one_per_cell or None, min_separation=r.min_separation,
        )
        return self.with_targets(targets)


def distances(points: np.ndarray, p: np.ndarray, kern: ModuleType | None = None) -> np.ndarray:
    """Distance (m) of each NED point (n, 3) from ``p``; compiled with the kernels ``kern``
    (:func:`companion.kernels.compiled`), the same values (the squares summed in numpy's order)."""
    if kern is not None:
        return kern.distances(points, p)  # type: ignore[no-any-return]
    return np.linalg.norm(points - p, axis=1)


def _surface_distances(position: np.ndarray, world: World) -> np.ndarray:
    """Signed distance (m) from ``position`` to every obstacle surface (< 0 inside)."""
    p = as_point(position)
    return distances(world.obstacle_centres, p, compiled()) - world.obstacle_radii


def clearance(position: np.ndarray, world: World) -> float:
    """Distance (m) from NED ``position`` to the closest obstacle surface.

    Negative inside an obstacle; ``inf`` when the world has no obstacles.
    """
    d = _surface_distances(position, world)
    return float(d.min()) if d.size else math.inf


def collision(position: np.ndarray, world: World) -> bool:
    """True when NED ``position`` lies strictly inside an obstacle sphere."""
    return clearance(position, world) < 0.0


def random_targets(
    rng: np.random.Generator,
    count: int,
    area: AreaParams,
    obstacles: World,
    region: tuple | None = None,
    min_clearance: float = 10.0,
    one_per_cell_of: float | None = None,
    min_separation: float = 0.0,
) -> np.ndarray:
    """``count`` target positions (count, 3) NED m drawn uniformly in the area or ``region``.

    Rejection sampling: a candidate is kept when it is farther than
    ``radius + min_clearance`` from every obstacle centre of ``obstacles``,
    at least ``min_separation`` from every kept target and, when
    ``one_per_cell_of`` (m) is set, in a cell (of that side, aligned with the
    area's origin) that holds no kept target — the paper's "at most one target
    in each grid" (section 2.3). ``region`` is ``(lo, hi)`` NED m inside the
    area. Raises ValueError when the constraints cannot be met.
    """
    if isinstance(count, bool) or not isinstance(count, int) or count < 0:
        raise ValueError(f"count must be a whole number >= 0, got {count!r}")
    a_lo = np.asarray(area.origin, dtype=float)
    a_hi = a_lo + np.asarray(area.size, dtype=float)
    lo, hi = (a_lo, a_hi) if region is None else (as_point(region[0], "region lo"),
                                                 as_point(region[1], "region hi"))
    if np.any(lo >= hi) or np.any(lo < a_lo - 1e-9) or np.any(hi > a_hi + 1e-9):
        raise ValueError(f"region {lo.tolist()}..{hi.tolist()} must be a box inside the area")
    if one_per_cell_of is not None and not one_per_cell_of > 0:
        raise ValueError(f"one_per_cell_of must be > 0 m, got {one_per_cell_of!r}")
    kept: list[np.ndarray] = []
    cells: set[tuple[int, ...]] = set()
    for _ in range(_DRAW_ROUNDS):
        if len(kept) == count:
            break
        cand = rng.uniform(lo, hi, size=(max(256, 8 * count), 3))
        dist = np.linalg.norm(cand[:, None, :] - obstacles.obstacle_centres[None], axis=2)
        cand = cand[np.all(dist > obstacles.obstacle_radii + min_clearance, axis=1)]
        keys = np.floor((cand - a_lo) / one_per_cell_of).astype(np.int64) if one_per_cell_of \
            else np.zeros((len(cand), 0), dtype=np.int64)
        for c, key in zip(cand, map(tuple, keys), strict=True):
            if key in cells or (min_separation > 0 and kept and np.min(
                    np.linalg.norm(np.asarray(kept) - c, axis=1)) < min_separation):
                continue
            kept.append(c)
            if one_per_cell_of:
                cells.add(key)
            if len(kept) == count:
                break
    if len(kept) < count:
        raise ValueError(f"could place only {len(kept)} of {count} targets under the constraints")
    return np.array(kept, dtype=float).reshape(count, 3)


# --- world files -----------------------------------------------------------------------------

def _vector(value: Any, where: str, field: str) -> np.ndarray:
    if isinstance(value, bool) or not isinstance(value, list) or len(value) != 3 or any(
        isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
        for v in value
    ):
        raise ConfigError(where, field, f"must be 3 numbers, got {value!r}")
    if any(abs(v) > MAX_COORDINATE for v in value):
        raise ConfigError(where, field, f"{value!r} lies beyond {MAX_COORDINATE:g} m of the origin")
    return np.array(value, dtype=float)


def _blocks(data: dict[str, Any], key: str, where: str, fields: set[str],
            limit: int) -> list[dict[str, Any]]:
    blocks = data.get(key, [])
    if not isinstance(blocks, list) or not all(isinstance(b, dict) for b in blocks):
        raise ConfigError(where, key, f"must be an array of tables ([[{key}]])")
    if len(blocks) > limit:
        raise ConfigError(where, key, f"{len(blocks):,} blocks, more than the limit {limit:,}")
    for i, b in enumerate(blocks):
        for name in sorted(set(b) - fields):
            known = ", ".join(sorted(fields))
            raise ConfigError(where, f"{key}[{i}].{name}", f"unknown field (known: {known})")
        for name in sorted(fields - set(b)):
            raise ConfigError(where, f"{key}[{i}].{name}", "missing")
    return blocks


def _inside(p: np.ndarray, area: AreaParams) -> bool:
    lo = np.asarray(area.origin, dtype=float)
    return bool(np.all(p >= lo) and np.all(p <= lo + np.asarray(area.size, dtype=float)))


def _random_spec(data: Any, where: str, area: AreaParams | None) -> RandomTargets:
    if not isinstance(data, dict):
        raise ConfigError(where, "[random_targets]", "must be a table")
    data = dict(data)
    if "region" in data:
        raise ConfigError(where, "[random_targets] region", "unknown parameter; give lo and hi")
    corners = {k: _vector(data.pop(k), where, f"[random_targets] {k}") for k in ("lo", "hi")
               if k in data}
    if len(corners) == 1:
        raise ConfigError(where, "[random_targets]", "give both lo and hi, or neither")
    spec = from_mapping(RandomTargets, data, f"{where} [random_targets]")
    if not corners:
        return spec
    lo, hi = corners["lo"], corners["hi"]
    if np.any(lo >= hi):
        raise ConfigError(where, "[random_targets] hi", "must exceed lo on every axis")
    if area is not None and not (_inside(lo, area) and _inside(hi, area)):
        raise ConfigError(where, "[random_targets]", "region lies outside the area")
    return dataclasses.replace(spec, region=(tuple(lo.tolist()), tuple(hi.tolist())))


def _radius(value: Any, where: str, field: str, area: AreaParams | None) -> float:
    """An obstacle radius: a number > 0 m, at most the area's diagonal (or MAX_COORDINATE)."""
    top = MAX_COORDINATE if area is None else area.diagonal
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value <= top:
        what = "the area's diagonal" if area is not None else "the coordinate limit"
        raise ConfigError(where, field, f"must be a number > 0 m and at most {what} {top:g} m, "
                                        f"got {value!r}")
    return float(value)


def _holder(p: np.ndarray, world: World) -> int | None:
    """Index of the first obstacle of ``world`` that contains NED point ``p``, or None."""
    inside = np.flatnonzero(_surface_distances(p, world) < 0.0)
    return int(inside[0]) if inside.size else None


def _obstacle(world: World, i: int) -> str:
    c, r = world.obstacle_centres[i], world.obstacle_radii[i]
    return f"obstacles[{i}] (center {c.tolist()}, radius {r:g} m)"


def empty_world_warning(world: World, expected_targets: int) -> str | None:
    """A one-line warning when ``world`` has no target (listed or drawn) but the mission
    expects ``expected_targets`` > 0: such a search cannot end before ``max_steps``."""
    if expected_targets > 0 and world.random is None and len(world.targets) == 0:
        return (f"warning: {world.source}: no targets ([[targets]] or [random_targets]) but the "
                f"mission expects {expected_targets}; the search runs to max_steps")
    return None


def load_world(path: str | Path, area: AreaParams | None = None) -> World:
    """Read and validate a world file; with ``area`` also check the targets lie inside it,
    the obstacles are no wider than its diagonal and none contains the start or a target."""
    where = str(path)
    data = dict(read_toml(path))
    name = data.pop("name", Path(where).name.split(".")[0])
    if not isinstance(name, str):
        raise ConfigError(where, "name", f"must be a string, got {name!r}")
    known = {"targets", "obstacles", "random_targets", *TRUTH_TABLES}
    for key in sorted(set(data) - known):
        raise ConfigError(where, key, f"unknown key (known: name, {', '.join(sorted(known))})")
    obstacles = _blocks(data, "obstacles", where, {"center", "radius"}, MAX_OBSTACLES)
    centres = [_vector(b["center"], where, f"obstacles[{i}].center") for i, b in enumerate(obstacles)]
    radii = [_radius(b["radius"], where, f"obstacles[{i}].radius", area)
             for i, b in enumerate(obstacles)]
    world = World(np.zeros((0, 3)), np.array(centres).reshape(-1, 3), np.array(radii), name, where)
    if area is not None:
        start = np.asarray(area.start, dtype=float)
        j = _holder(start, world)
        if j is not None:
            raise ConfigError(where, f"obstacles[{j}]", f"contains the vehicle's start "
                                                        f"{start.tolist()} ([area] start)")
    blocks = _blocks(data, "targets", where, {"position"}, MAX_TARGETS)
    if blocks and "random_targets" in data:
        raise ConfigError(where, "random_targets", "give [[targets]] or [random_targets], not both")
    targets = []
    for i, b in enumerate(blocks):
        field = f"targets[{i}].position"
        p = _vector(b["position"], where, field)
        if area is not None and not _inside(p, area):
            raise ConfigError(where, field, f"{p.tolist()} lies outside the area")
        j = _holder(p, world)
        if j is not None:
            raise ConfigError(where, field, f"{p.tolist()} lies inside an obstacle: "
                                            f"{_obstacle(world, j)} contains it")
        targets.append(p)
    spec = _random_spec(data["random_targets"], where, area) if "random_targets" in data else None
    return dataclasses.replace(world, targets=np.array(targets).reshape(-1, 3), random=spec,
                               truth=check_truth_tables(data, where))
