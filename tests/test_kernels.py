"""The compiled per-scan kernels against the numpy reference (companion.kernels).

Discrete state (points seen, cells searched, cluster membership, hits, ids,
the per-point log-likelihoods ``L``, cluster positions) must be bit-identical:
both paths do the same additions, clips and divisions in the same order.
Values that go through ``exp``/``log`` (Q, p, mu, a cluster's log-odds) are
compared with ``rtol=1e-12``: numpy's vectorised ``exp``/``log`` (AVX-512 here)
and the C library's, which compiled code calls, round some values 1 ulp
apart, and sums over a cell's points are taken in a different order
(pairwise in numpy, in a row in the kernel).
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion import kernels
from companion.config import MissionConfig
from companion.decision.gain import exploration_gain, uncertainty_gain
from companion.decision.suspects import SuspectTracker
from companion.geometry import NEIGHBOUR_OFFSETS, SampleLattice, View
from companion.maps.diffusion import shunting_steps
from companion.maps.perception import PerceptionMaps
from companion.mission import load_mission
from companion.observations import Contact, ContactKind, Scan
from companion.sonar_model import SonarModel
from harness.runner import run_trial
from sim_vehicle.safety import SafetyMonitor
from sim_vehicle.sonar import SimSonar
from sim_vehicle.truth import Truth
from sim_vehicle.world import load_world

pytest.importorskip("numba")

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"
TIGHT = {"rtol": 1e-12, "atol": 1e-300}


@pytest.fixture(autouse=True)
def _restore_backend():
    before = kernels.backend()
    yield
    kernels.set_backend(before)


def _scans(cfg: MissionConfig, n: int, seed: int) -> list[Scan]:
    """Scans around two fixed points, now and then anywhere in the area, with target
    contacts near those points when in range (repeated: clusters, suspects) and scattered
    false ones, some outside the area."""
    rng = np.random.default_rng(seed)
    lo, size = np.zeros(3), np.asarray(cfg.area.size)
    real = lo + size * np.array([[0.3, 0.4, 0.5], [0.4, 0.3, 0.6]])
    out = []
    for t in range(n):
        pos = real[t % 2] + rng.normal(0.0, 40.0, 3) if t % 5 else lo + size * rng.random(3)
        pts = [p + rng.normal(0.0, 2.0, 3) for p in real
               if rng.random() < 0.8 and np.linalg.norm(p - pos) < 100.0]
        pts += list(pos + rng.uniform(-110.0, 110.0, (rng.poisson(3), 3)))
        contacts = tuple(Contact(np.asarray(p), 2.0, ContactKind.TARGET) for p in pts)
        contacts += (Contact(pos + 5.0, 1.0, ContactKind.OBSTACLE, 3.0),)
        out.append(Scan.of(float(t), pos.copy(), 100.0 if t % 7 else 60.0, contacts))
    return out


def _cfg(spacing: float) -> MissionConfig:
    cfg = load_mission(MISSIONS / "paper_7_1.mission.toml")
    return dataclasses.replace(cfg, sonar=dataclasses.replace(cfg.sonar, sample_spacing=spacing))


def _assert_same_maps(a: PerceptionMaps, b: PerceptionMaps) -> None:
    np.testing.assert_array_equal(a.probability.L, b.probability.L)
    np.testing.assert_array_equal(a.probability.confirmed, b.probability.confirmed)
    for name in ("seen", "counts", "searched"):
        np.testing.assert_array_equal(getattr(a.status, name), getattr(b.status, name))
    assert a.status.n_searched == b.status.n_searched
    for name in ("q", "p", "mu"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), **TIGHT)
    assert a.total_uncertainty == pytest.approx(b.total_uncertainty, rel=1e-12)


@pytest.mark.parametrize("spacing", [25.0, 100.0])
def test_maps_identical_scan_for_scan(spacing):
    cfg = _cfg(spacing)
    maps = {b: PerceptionMaps(cfg) for b in kernels.BACKENDS}
    for step, scan in enumerate(_scans(cfg, 150, seed=3)):
        touched = {}
        for b, m in maps.items():
            kernels.set_backend(b)
            view = m.observe(scan, step)
            if step % 4 == 3:  # a second look now and then, the first cell in view detected
                touched[b] = m.probability.update(view, view.cells[:1])
            if step == 40:
                m.confirm(int(m.grid.ned_to_flat(scan.position)))
            if step % 25 == 10:
                m.reject(int(m.grid.ned_to_flat(scan.position + 40.0)))
        if touched:
            np.testing.assert_array_equal(touched["numpy"], touched["numba"])
    _assert_same_maps(maps["numba"], maps["numpy"])
    assert maps["numba"].confirmed.sum() == 1 and maps["numba"].status.n_searched > 0


def _view(cells, samples) -> View:
    cells, samples = np.asarray(cells, dtype=np.int64), np.asarray(samples, dtype=np.int64)
    return View(cells=cells, samples=samples, points=np.zeros((len(cells), 3)))


@pytest.mark.parametrize("bad", [([0, 1, 1000], [0, 0, 0]), ([0, 1, 2], [0, 1, 64]),
                                 ([0, 1, 2], [0, 1, -1])])
def test_compiled_map_update_checks_every_index_before_writing(bad):
    kernels.set_backend("numba")
    m = PerceptionMaps(_cfg(25.0))
    view = _view(*bad)
    L, seen = m.probability.L.copy(), m.status.seen.copy()
    with pytest.raises(ValueError, match="outside"):
        m.probability.update(view, np.array([0]))
    with pytest.raises(ValueError, match="outside"):
        m.status.update(view)
    with pytest.raises(ValueError, match="cell index outside"):
        m.probability.update(_view([0, 1], [0, 0]), np.array([512]))
    np.testing.assert_array_equal(m.probability.L, L)
    np.testing.assert_array_equal(m.status.seen, seen)
    assert m.status.n_searched == 0 and m.total_uncertainty == pytest.approx(512.0)


def test_suspects_identical_contact_for_contact():
    cfg = _cfg(25.0)
    # a confirmed cluster's join radius above the cluster radius, so both radii matter
    cfg = dataclasses.replace(cfg, suspect=dataclasses.replace(cfg.suspect, confirm_distance=25.0))
    sonar = SonarModel.from_config(cfg)
    trackers = {b: SuspectTracker(cfg, sonar) for b in kernels.BACKENDS}
    seen_suspects = 0
    for step, scan in enumerate(_scans(cfg, 300, seed=5)):
        view = sonar.lattice.in_view(scan.position)
        near = {}
        for b, tr in trackers.items():
            kernels.set_backend(b)
            tr.observe(scan.targets, view, step, scan.position, scan.range)
            near[b] = tr.nearest_suspect(scan.position)
            if near[b] is not None and step % 3 == 0:
                if step % 2:
                    tr.confirm(near[b].id, near[b].position)
                else:
                    tr.reject(near[b].id)
        a, b = trackers["numba"], trackers["numpy"]
        for name in ("pos", "hits", "last_hit", "confirmed", "ids"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        np.testing.assert_allclose(a.log_odds, b.log_odds, **TIGHT)
        assert (near["numba"] is None) == (near["numpy"] is None)
        seen_suspects += near["numba"] is not None
    assert seen_suspects > 0 and a.false_suspects == b.false_suspects > 0
    assert a.n_confirmed == b.n_confirmed > 0 and a._next_id == b._next_id


@pytest.mark.parametrize("spacing", [12.5, 100.0])
def test_views_identical_anywhere(spacing):
    """The lattice view (and its cell groups) of positions inside the area, on lattice
    points and cell faces (exact squared distances at the range), and outside it."""
    lattice = SonarModel.from_config(_cfg(spacing)).lattice
    rng = np.random.default_rng(11)
    spots = [rng.uniform(-20.0, 820.0, 3) for _ in range(60)]
    spots += [np.round(rng.uniform(0.0, 800.0, 3) / lattice.h) * lattice.h + lattice.h / 2
              for _ in range(20)]
    spots += [np.array([0.0, 0.0, 0.0]), np.array([800.0, 400.0, 100.0])]
    for pos in spots:
        views = {}
        for b in kernels.BACKENDS:
            kernels.set_backend(b)
            SampleLattice._last = None  # computed afresh, not the other backend's view again
            views[b] = lattice.in_view(pos)
        a, b = views["numba"], views["numpy"]
        for name in ("cells", "samples", "points"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        for x, y in zip(a.groups, b.groups, strict=True):
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("mission", ["paper_7_1.mission.toml", "fine_10m.mission.toml"])
def test_sonar_identical_draw_for_draw(mission):
    """The simulated sonar's scans, contact for contact, from the same random state, and the
    random state after them (the compiled scan draws what the numpy one draws, in order)."""
    cfg = load_mission(MISSIONS / mission)
    world = load_world(MISSIONS / "paper_7_1.world.toml", cfg.area)
    sonar = SimSonar(Truth.of(cfg).sonar, cfg.area, world)
    rng = np.random.default_rng(2)
    spots = [rng.uniform(-10.0, 810.0, 3) for _ in range(25)]
    spots += [t + rng.normal(0.0, 30.0, 3) for t in world.targets[:10]]
    kinds = set()
    for i, pos in enumerate(spots):
        scans, after = {}, {}
        for b in kernels.BACKENDS:
            kernels.set_backend(b)
            draws = np.random.default_rng(i)
            scans[b] = sonar.scan(pos, float(i), draws)
            after[b] = draws.random(4)
        np.testing.assert_array_equal(after["numba"], after["numpy"])
        a, b = scans["numba"], scans["numpy"]
        assert len(a.contacts) == len(b.contacts)
        for x, y in zip(a.contacts, b.contacts, strict=True):
            np.testing.assert_array_equal(x.position, y.position)
            assert (x.kind, x.radius, x.sigma) == (y.kind, y.radius, y.sigma)
            kinds.add(x.kind)
    assert kinds == {ContactKind.TARGET, ContactKind.OBSTACLE}


@pytest.mark.parametrize("world", ["paper_7_1.world.toml", "stress_obstacles.world.toml"])
def test_safety_checks_identical(world):
    """The ground-truth safety checks, compiled and numpy, over paths that run into obstacles
    and out of the area: the same counts, closest approach and descriptions, one position at a
    time and a step's ticks at once."""
    cfg = load_mission(MISSIONS / "paper_7_1.mission.toml")
    w = load_world(MISSIONS / world, cfg.area)
    rng = np.random.default_rng(4)
    through = [w.obstacle_centres[i] + t * rng.normal(0.0, 1.0, 3) * w.obstacle_radii[i]
               for i in rng.integers(0, len(w.obstacle_radii), 40) for t in (3.0, 0.5, 0.0, 2.0)]
    path = np.vstack([through, rng.uniform(-20.0, 820.0, (200, 3))])
    seen = {}
    for b in kernels.BACKENDS:
        kernels.set_backend(b)
        monitor = SafetyMonitor(w, cfg.area)
        texts = [monitor.check(p) for p in path[:100]]
        texts += [monitor.check_many(path[i:i + 20]) for i in range(100, len(path), 20)]
        seen[b] = (texts, monitor.collisions, monitor.area_exits, monitor.min_clearance)
    assert seen["numba"] == seen["numpy"]
    assert seen["numpy"][1] > 0 and seen["numpy"][2] > 0


def test_suspects_identical_with_hundreds_of_contacts_a_scan():
    """The 10 m regime: hundreds of contacts a scan against thousands of clusters, where
    the kernel looks for each contact's cluster in buckets instead of over every pair."""
    cfg = load_mission(MISSIONS / "fine_10m.mission.toml")
    sonar = SonarModel.from_config(cfg)
    trackers = {b: SuspectTracker(cfg, sonar) for b in kernels.BACKENDS}
    rng = np.random.default_rng(4)
    fixed = rng.uniform(300.0, 500.0, (40, 3))  # contacts seen again and again: clusters join
    for step in range(30):
        pos = np.array([400.0, 400.0, 400.0]) + rng.normal(0.0, 20.0, 3)
        pts = np.vstack([fixed + rng.normal(0.0, 1.0, fixed.shape),
                         pos + rng.uniform(-60.0, 60.0, (300, 3))])
        view = sonar.lattice.in_view(pos)
        for b, tr in trackers.items():
            kernels.set_backend(b)
            tr.observe(pts, view, step, pos, 100.0)
        a, b = trackers["numba"], trackers["numpy"]
        for name in ("pos", "hits", "last_hit", "confirmed", "ids"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        np.testing.assert_allclose(a.log_odds, b.log_odds, **TIGHT)
    assert len(a) * 340 > 4096 and a.hits.max() > 10  # the bucketed search ran, and joined


@pytest.mark.parametrize("shape", [(8, 8, 8), (5, 7, 3), (1, 1, 1)])
def test_revisit_steps_identical(shape):
    """Eq. 21 steps of the revisit map (window-sized arrays, inputs on some cells), one step
    and many, and the non-finite field refused alike."""
    rng = np.random.default_rng(6)
    u = rng.uniform(-0.2, 1.0, shape)
    inputs = np.where(rng.random(shape) < 0.3, rng.uniform(-0.5, 1.5, shape), 0.0)
    for n in (1, 7, 50):
        out = {}
        for b in kernels.BACKENDS:
            kernels.set_backend(b)
            out[b] = shunting_steps(u, inputs, 0.2, 1.0, 0.1, 1.0, n)
        np.testing.assert_array_equal(out["numba"], out["numpy"])
    u[0, 0, 0] = np.nan
    for b in kernels.BACKENDS:
        kernels.set_backend(b)
        with pytest.raises(ValueError, match="finite"):
            shunting_steps(u, inputs, 0.2, 1.0, 0.1, 1.0, 3)


@pytest.mark.parametrize("mission", ["paper_7_1.mission.toml", "fine_10m.mission.toml"])
def test_gain_terms_identical_inside_and_at_the_faces(mission):
    """I_A and I_B (sums over each candidate's sonar ball) from cells inside the grid and at
    its faces and corners, over float and boolean maps."""
    sonar = SonarModel.from_config(load_mission(MISSIONS / mission))
    grid, phi = sonar.grid, sonar.detection_surface
    rng = np.random.default_rng(8)
    mu, searched = rng.random(grid.n_cells), rng.random(grid.n_cells) < 0.4
    top = np.asarray(grid.shape) - 1
    for here in (top // 2, np.zeros(3, dtype=np.int64), top, np.array([0, top[1] // 2, top[2]])):
        cells = here + NEIGHBOUR_OFFSETS
        cells = cells[grid.in_bounds(cells)]
        terms = {}
        for b in kernels.BACKENDS:
            kernels.set_backend(b)
            terms[b] = (uncertainty_gain(mu, grid, cells, phi),
                        exploration_gain(searched, grid, cells, phi))
        for x, y in zip(terms["numba"], terms["numpy"], strict=True):
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_missions_identical(seed):
    cfg = load_mission(MISSIONS / "small.mission.toml")
    world = load_world(MISSIONS / "small.world.toml", cfg.area)
    results = {}
    for b in kernels.BACKENDS:
        kernels.set_backend(b)
        results[b] = dataclasses.asdict(run_trial(cfg, world, seed=seed, max_steps=1500))
    a, b = results["numba"], results["numpy"]
    np.testing.assert_allclose(a.pop("uncertainty"), b.pop("uncertainty"), **TIGHT)
    assert a == b
    assert any(s is not None for s in a["found_steps"])


def test_backend_choice_is_checked_and_changes_nothing_when_wrong():
    kernels.set_backend("numpy")
    with pytest.raises(ValueError, match="numpy, numba"):
        kernels.set_backend("fortran")
    assert kernels.backend() == "numpy" and kernels.compiled() is None
    kernels.set_backend("numba")
    assert kernels.compiled() is not None


def _python(code: str, **env: str) -> subprocess.CompletedProcess:
    full = {**os.environ, **env}
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=full, capture_output=True,
                          text=True, timeout=120)


#: Runs 30 steps of the small mission in-process and prints the backend, the steps and whether
#: numba was imported.
_MISSION = """
import sys
from companion import kernels
from companion.mission import load_mission
from harness.runner import run_trial
from sim_vehicle.safety import SafetyMonitor
from sim_vehicle.sonar import SimSonar
from sim_vehicle.truth import Truth
from sim_vehicle.world import load_world
cfg = load_mission("missions/small.mission.toml")
r = run_trial(cfg, load_world("missions/small.world.toml", cfg.area), seed=0, max_steps=30)
print(kernels.backend(), r.steps, "numba" in sys.modules)
"""

#: An import hook that makes numba look not installed.
_NO_NUMBA = """
import sys
class _Refuse:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("numba", "llvmlite"):
            raise ModuleNotFoundError(name)
sys.meta_path.insert(0, _Refuse())
"""


def test_runs_without_numba_and_numpy_choice_never_imports_it():
    p = _python(_NO_NUMBA + _MISSION, AUV_KERNELS="")
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["numpy", "30", "False"]
    p = _python(_NO_NUMBA + _MISSION, AUV_KERNELS="numba")
    assert p.returncode != 0 and "needs numba" in p.stderr
    p = _python(_MISSION, AUV_KERNELS="numpy")
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["numpy", "30", "False"]
    p = _python(_MISSION, AUV_KERNELS="bogus")
    assert p.returncode != 0 and "AUV_KERNELS" in p.stderr


def test_kernels_compile_uncached_with_a_warning_when_no_cache_dir_is_writable():
    code = ("import warnings, numpy as np\n"
            "with warnings.catch_warnings(record=True) as w:\n"
            "    warnings.simplefilter('always')\n"
            "    from companion.kernels import jit\n"
            "print(len(w), jit._count_in(np.array([1, 2, 2, 5]), 2))\n")
    # only numba's user-dir locator, pointed at a directory that cannot be created
    p = _python(code, NUMBA_CACHE_LOCATOR_CLASSES="UserProvidedCacheLocator",
                NUMBA_CACHE_DIR="/proc/no-such-dir/numba")
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["1", "2"]


def test_tour_segment_sums_identical():
    """The tour's per-segment counts and probability left (compiled) are the numpy bincounts',
    bit for bit (the same additions in the same order)."""
    from companion.kernels import jit

    rng = np.random.default_rng(4)
    n, segments, cells = 50_000, 700, 900
    labels = rng.integers(0, segments, n)
    weight = np.where(rng.random(n) < 0.3, 16.0, 1.0)
    p, cell_of = rng.random(cells), rng.integers(0, cells, n)
    for fraction in (0.0, 0.6, 1.0):
        flags = rng.random(n) < fraction
        np.testing.assert_array_equal(jit.count_false(flags, labels, segments),
                                      np.bincount(labels, weights=~flags, minlength=segments))
        np.testing.assert_array_equal(
            jit.unseen_mass(flags, labels, weight, p, cell_of, segments),
            np.bincount(labels, weights=~flags * weight * p[cell_of], minlength=segments))


@pytest.mark.parametrize("reach", [40.0, 100.0, 150.0])
def test_tour_feet_in_reach_identical(reach):
    """The feet a scan marks seen (compiled) are the numpy search's, scan after scan (on
    missions/small: its tour is laid out in a second, an 800 m cube's in half a minute; twenty
    scans leave some feet unseen at every reach)."""
    from companion.strategies import TourSearch

    cfg = load_mission(MISSIONS / "small.mission.toml")
    a, b = TourSearch(cfg), TourSearch(cfg)
    rng = np.random.default_rng(9)
    for i, p in enumerate(rng.uniform(-20.0, 320.0, (20, 3))):
        kernels.set_backend("numba")
        a._see_feet(p, reach)
        kernels.set_backend("numpy")
        b._see_feet(p, reach)
        np.testing.assert_array_equal(a.foot_seen, b.foot_seen, err_msg=str(i))
    assert 0 < a.foot_seen.sum() < a.foot_seen.size
