"""Lane layouts: the freely placed tight layout and the order lanes are flown in."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.strategies.layouts import (
    covering_layout,
    exact_worst,
    fresh_tight_layout,
    lane_path,
    tight_layout,
    worst_distance,
)


def _staggered_count(width: float, height: float, r: float) -> int:
    return sum(len(row) for row in covering_layout(width, height, r))


@pytest.mark.parametrize(("width", "height", "saved"), [(800.0, 800.0, 3), (300.0, 300.0, 1),
                                                        (200.0, 200.0, 0), (200.0, 40.0, 0)])
def test_the_tight_layout_covers_the_section_with_fewer_lanes_where_it_can(width, height, saved):
    """800 m: 30 lanes within 100 m where the staggered layouts need 33; a 200 m square: 3 disks
    of 100 m cannot cover it (3 equal disks cover a square of side s at radius 0.504 s at
    best), so the staggered 4 stay."""
    r = 100.0
    lanes = np.array(tight_layout(width, height, r))
    assert len(lanes) == _staggered_count(width, height, r) - saved
    assert exact_worst(lanes, width, height) <= r
    assert ((lanes >= 0) & (lanes <= [width, height])).all()


def test_the_exact_worst_distance_is_a_cells_farthest_corner():
    # one lane in the middle of a 300 x 400 section: the corners, 250 m away
    assert exact_worst(np.array([[150.0, 200.0]]), 300.0, 400.0) == pytest.approx(250.0)
    # two lanes on the long axis: the farthest points are where the bisector meets the sides
    two = np.array([[150.0, 100.0], [150.0, 300.0]])
    assert exact_worst(two, 300.0, 400.0) == pytest.approx(math.hypot(150.0, 100.0))
    rng = np.random.default_rng(2)
    fine = np.stack(np.meshgrid(np.linspace(0, 800, 401), np.linspace(0, 500, 401)),
                    -1).reshape(-1, 2)
    for n in (3, 12, 30):
        lanes = rng.uniform(0.0, 1.0, (n, 2)) * [800.0, 500.0]
        exact, sampled = exact_worst(lanes, 800.0, 500.0), worst_distance(fine, lanes)
        assert sampled - 1e-9 <= exact <= sampled + 2.0  # a lattice of 2 m misses at most that


def test_a_tight_layout_is_memoised_and_the_same_every_time():
    a = tight_layout(300.0, 300.0, 100.0)
    assert tight_layout(300.0, 300.0, 100.0) is a
    assert fresh_tight_layout(300.0, 300.0, 100.0) == a  # worked out afresh: the same


def test_a_bad_section_is_refused():
    with pytest.raises(ValueError, match="must be > 0"):
        tight_layout(0.0, 300.0, 100.0)


def _length(lanes: np.ndarray, path: list[int]) -> float:
    return float(np.linalg.norm(np.diff(lanes[path], axis=0), axis=1).sum())


def test_the_lane_path_visits_every_lane_once_from_the_one_nearest_the_start():
    lanes = np.array(tight_layout(800.0, 800.0, 100.0))
    for start in ([0.0, 0.0], [800.0, 400.0]):
        path = lane_path(lanes, np.array(start))
        assert sorted(path) == list(range(len(lanes)))
        assert path[0] == int(np.argmin(np.linalg.norm(lanes - start, axis=1)))


def test_two_opt_shortens_what_nearest_neighbour_leaves():
    """Nearest neighbour from lane 0 flies 0, 1, 4, 2, 3 (1,008 m); reversing 4, 2 gives
    0, 1, 2, 4, 3 (905 m), the shortest of all 24 orders from lane 0."""
    lanes = np.array([[200.0, 0.0], [0.0, 100.0], [100.0, 400.0], [400.0, 200.0],
                      [200.0, 300.0]])
    path = lane_path(lanes, lanes[0])
    assert path == [0, 1, 2, 4, 3]
    assert _length(lanes, path) == pytest.approx(904.9, abs=0.1)
    assert _length(lanes, [0, 1, 4, 2, 3]) == pytest.approx(1008.4, abs=0.1)
