"""Grid geometry and the sub-cell sample lattice (round trips, footprint against brute force)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.config import MissionConfig
from companion.geometry import NEIGHBOUR_OFFSETS, Grid, SampleLattice, ball_offsets, finite_ned
from companion.sonar_model import SonarModel

GRID = Grid((0.0, 0.0, 0.0), (800.0, 800.0, 800.0), 100.0)


def test_shape_and_neighbours():
    assert GRID.shape == (8, 8, 8) and GRID.n_cells == 512
    assert len(NEIGHBOUR_OFFSETS) == 26 and not (NEIGHBOUR_OFFSETS == 0).all(axis=1).any()
    assert len(ball_offsets(1.0)) == 7


def test_bad_grid_is_rejected():
    with pytest.raises(ValueError, match="multiple"):
        Grid((0, 0, 0), (800, 800, 750), 100.0)
    with pytest.raises(ValueError):
        Grid((0, 0, 0), (800, 800, 800), 0.0)


@given(st.tuples(*[st.floats(0, 800, allow_nan=False)] * 3))
def test_index_centre_flat_round_trip(p):
    idx = GRID.index_of(np.array(p))
    assert GRID.in_bounds(np.array(idx))
    c = GRID.centre(idx)
    assert np.all(np.abs(c - np.array(p)) <= 50.0 + 1e-9)
    assert tuple(GRID.unflat(GRID.flat(idx))) == idx
    assert GRID.index_of(c) == idx


points = st.lists(st.tuples(*[st.floats(-100, 900, allow_nan=False)] * 3), min_size=1, max_size=50)


@given(points)
def test_ned_to_index_is_index_of_for_every_point(pts):
    P = np.array(pts)
    idx = GRID.ned_to_index(P)
    assert idx.shape == P.shape and idx.dtype == np.int64
    assert [tuple(i) for i in idx.tolist()] == [GRID.index_of(p) for p in P]
    np.testing.assert_array_equal(GRID.ned_to_flat(P), GRID.flat(idx))
    assert GRID.inside(P).tolist() == [GRID.contains(p) for p in P]
    inner = GRID.inside(P)
    # inside the area: the point lies in its cell (faces included); outside: the nearest cell
    lo = GRID.lo + idx * GRID.cell
    assert np.all((P[inner] >= lo[inner] - 1e-9) & (P[inner] <= lo[inner] + GRID.cell + 1e-9))
    np.testing.assert_array_equal(idx, GRID.ned_to_index(GRID.clamp(P)))


@pytest.mark.parametrize("grid", [GRID, Grid((5.0, -3.0, 0.0), (200.0, 400.0, 60.0), 20.0)])
def test_every_cell_round_trips_through_its_centre(grid):
    """cell -> NED -> cell is the identity (pymap3d-style round trip), flat and unflat too."""
    every = grid.unflat(np.arange(grid.n_cells))
    centres = grid.centre(every)
    np.testing.assert_array_equal(grid.ned_to_index(centres), every)
    np.testing.assert_array_equal(grid.ned_to_flat(centres), np.arange(grid.n_cells))
    rng = np.random.default_rng(0)
    jitter = rng.uniform(-0.5, 0.5, centres.shape) * (grid.cell * (1 - 1e-9))
    np.testing.assert_array_equal(grid.ned_to_index(centres + jitter), every)


def test_faces_belong_to_the_inner_cell():
    P = np.array([[0.0, 0.0, 0.0], [800.0, 800.0, 800.0], [100.0, 700.0, 800.0 + 1e-10],
                  [-1e-10, 0.0, 0.0], [-30.0, 850.0, 400.0]])
    assert GRID.ned_to_index(P).tolist() == [[0, 0, 0], [7, 7, 7], [1, 7, 7], [0, 0, 0], [0, 7, 4]]
    assert GRID.inside(P).tolist() == [True, True, True, True, False]
    assert GRID.ned_to_flat(P[1]) == 511 and isinstance(GRID.ned_to_flat(P[1]), int)
    assert GRID.ned_to_index(np.zeros((0, 3))).shape == (0, 3)
    for bad in (np.array([np.nan, 0.0, 0.0]), np.array([[0.0, np.inf, 0.0]]), np.zeros(2)):
        with pytest.raises(ValueError):
            GRID.ned_to_index(bad)


def _brute(lat: SampleLattice, p: np.ndarray) -> set[tuple[int, int]]:
    g = lat.grid
    ii = np.stack(np.meshgrid(*[np.arange(x) for x in lat.shape], indexing="ij"), -1).reshape(-1, 3)
    pts = g.lo + (ii + 0.5) * lat.h
    sel = ((pts - p) ** 2).sum(axis=1) <= lat.range**2
    c = ii[sel] // lat.s
    sub = ii[sel] - c * lat.s
    cells = np.ravel_multi_index(tuple(c.T), g.shape)
    samples = (sub[:, 0] * lat.s + sub[:, 1]) * lat.s + sub[:, 2]
    return set(zip(cells.tolist(), samples.tolist(), strict=True))


@settings(max_examples=60, deadline=None)
@given(
    cell=st.sampled_from([100.0, 50.0, 20.0]),
    spacing=st.sampled_from([25.0, 100.0, 30.0]),
    frac=st.tuples(*[st.floats(0, 1, allow_nan=False)] * 3),
)
def test_in_view_matches_brute_force(cell, spacing, frac):
    g = Grid((5.0, -3.0, 0.0), (200.0, 400.0, 200.0), cell)
    lat = SampleLattice(g, spacing, 100.0)
    p = g.lo + np.array(frac) * np.asarray(g.size)
    v = lat.in_view(p)
    got = set(zip(v.cells.tolist(), v.samples.tolist(), strict=True))
    assert got == _brute(lat, p)
    assert np.all(np.diff(v.cells) >= 0)  # grouped by cell
    assert np.all(((v.points - p) ** 2).sum(axis=1) <= 100.0**2 + 1e-6)
    for c, s, q in list(zip(v.cells, v.samples, v.points, strict=True))[:5]:
        assert np.allclose(lat.sample_points(int(c))[s], q)
    cells, start, count = v.groups
    assert count.sum() == len(v.cells) and np.array_equal(v.cells[start], cells)
    assert np.array_equal(v.seen_count(cells), count)


def test_paper_literal_lattice_is_cell_centres():
    lat = SampleLattice(GRID, 100.0, 100.0)
    assert lat.per_cell == 1
    v = lat.in_view(np.array([450.0, 450.0, 450.0]))
    assert len(v.cells) == 7  # the centre cell and its 6 face neighbours at exactly 100 m


def test_sonar_model_from_config_derives_once():
    cfg = MissionConfig()
    sonar = SonarModel.from_config(cfg)
    assert sonar.grid == GRID and sonar.lattice.grid == GRID and sonar.lattice.s == 4
    assert (sonar.range, sonar.pd, sonar.pf) == (100.0, 0.9, 0.1)
    assert sonar.range_cells == 1.0 and sonar.sample_volume == 25.0**3
    assert len(sonar.detection_surface) == 7  # phi(a) of Eq. 26-27 on the paper's grid
    other = Grid((0.0, 0.0, 0.0), (400.0, 400.0, 400.0), 100.0)
    with pytest.raises(ValueError, match="grid"):
        SonarModel(other, sonar.lattice, 100.0, 0.9, 0.1)
    with pytest.raises(ValueError, match="range"):
        SonarModel(GRID, sonar.lattice, 50.0, 0.9, 0.1)


def test_finite_ned_is_the_one_vector_check():
    a = np.array([1.0, 2.0, 3.0])
    assert finite_ned(a, "p") is a  # no copy of a float array
    assert finite_ned((1, 2, 3), "p").tolist() == [1.0, 2.0, 3.0]
    assert finite_ned([[1, 2, 3], [4, 5, 6]], "p", many=True).shape == (2, 3)
    for bad in ([np.nan, 0, 0], [0, 0], [[1, 2, 3]], "abc", None, [0, np.inf, 0]):
        with pytest.raises(ValueError, match="NED 3-vector"):
            finite_ned(bad, "p")
    for bad in ([1, 2, 3], [[1, 2]], [[np.nan, 0, 0]]):
        with pytest.raises(ValueError, match="stack"):
            finite_ned(bad, "p", many=True)


def test_a_pickled_lattice_leaves_its_view_tables_behind_and_gives_the_same_views():
    """A checkpoint holds the lattice: its memo of view tables (up to s**3 of them) made a
    small mission's checkpoint 2.4 MB; they are rebuilt on use."""
    lat = SampleLattice(Grid((0.0, 0.0, 0.0), (300.0, 300.0, 300.0), 100.0), 25.0, 100.0)
    positions = [np.array(p) for p in ((10.0, 20.0, 30.0), (150.0, 75.5, 12.25), (299.0, 0.0, 1.0))]
    before = [lat.in_view(p) for p in positions]
    copy = pickle.loads(pickle.dumps(lat))
    assert lat._tables and not copy._tables
    assert len(pickle.dumps(lat)) < 100_000
    for p, v in zip(positions, before, strict=True):
        SampleLattice._last = None  # the newest view is memoised for every lattice alike
        w = copy.in_view(p)
        for a, b in ((v.cells, w.cells), (v.samples, w.samples), (v.points, w.points)):
            np.testing.assert_array_equal(a, b)
