"""Priors in a mission file: parsing, density, and the tour flying the likely volume first."""

from __future__ import annotations

import numpy as np
import pytest

from companion.mission import mission_from_dict
from companion.params import ConfigError
from companion.prior import MAX_REGIONS, density
from companion.strategies import TourSearch

BOX = {"lo": [400.0, 400.0, 0.0], "hi": [800.0, 800.0, 640.0], "weight": 16.0}
BALL = {"centre": [100.0, 100.0, 100.0], "radii": [50.0, 60.0, 70.0], "weight": 4}


def test_boxes_and_ellipsoids_weigh_the_points_they_hold():
    cfg = mission_from_dict({"prior": [BOX, BALL]})
    pts = np.array([[500.0, 500.0, 10.0], [100.0, 100.0, 165.0], [100.0, 100.0, 175.0],
                    [0.0, 0.0, 0.0], [800.0, 800.0, 640.0]])
    assert density(cfg.prior, pts).tolist() == [16.0, 4.0, 1.0, 1.0, 16.0]
    assert mission_from_dict({}).prior == ()


@pytest.mark.parametrize(("prior", "message"), [
    ({"lo": [0, 0, 0], "weight": 2}, "a box (lo, hi) or an ellipsoid"),
    ({**BOX, "weight": 0}, "weight: must be a number in (0"),
    ({**BOX, "weight": True}, "weight: must be a number"),
    ({**BOX, "hi": [100.0, 900.0, 900.0]}, "must exceed lo on every axis"),
    ({**BOX, "lo": [0, 0, float("nan")]}, "lo: must be three finite numbers"),
    ({"centre": [0, 0, 0], "radii": [1, 0, 1], "weight": 2}, "radii: must be three numbers > 0"),
    ({**BOX, "colour": "red"}, "colour: unknown key"),
])
def test_a_bad_region_is_one_line_naming_it(prior, message):
    with pytest.raises(ConfigError, match="#1") as err:
        mission_from_dict({"prior": [prior]}, "m.toml")
    assert message in str(err.value) and "\n" not in str(err.value)


def test_too_many_regions_or_not_an_array_is_refused():
    with pytest.raises(ConfigError, match=f"more than {MAX_REGIONS}"):
        mission_from_dict({"prior": [BOX] * (MAX_REGIONS + 1)})
    with pytest.raises(ConfigError, match="array of tables"):
        mission_from_dict({"prior": BOX})


def test_the_tour_told_a_prior_goes_to_the_likely_box_first():
    start = np.zeros(3)
    told = TourSearch(mission_from_dict({"prior": [BOX]}))
    lo, hi = np.array(BOX["lo"]), np.array(BOX["hi"])
    goal = told.next_goal(0, start)
    assert np.all((goal >= lo) & (goal <= hi))  # straight to a lane in the box
    plain = TourSearch(mission_from_dict({}))
    first = plain.next_goal(0, start)
    assert not np.all((first >= lo) & (first <= hi))  # without it: the pattern's first lane
