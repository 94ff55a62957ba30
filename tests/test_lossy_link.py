"""A lockstep mission over a hostile link: 20 % loss, 5 % duplicates, 0-300 ms delay (reordering).

The bundled vehicle (ArduSub-like settings: bare position targets would crawl) talks to the
companion through :class:`harness.proxy.LossyProxy`, impaired in both directions. Scans are
assembled by id whatever order their frames come in, the vehicle sends a step's scan again while
its answer is overdue and the companion answers again: the mission must find every target, with
no collision, in at most 1.5x the steps of the same mission (same seed) on a clean link.
"""

from __future__ import annotations

from harness.links import lockstep_mission
from harness.proxy import Impairment

HOSTILE = Impairment(loss=0.2, duplicate=0.05, delay=0.0, jitter=0.3)
#: a slab of 2 x 2 cells of 40 m with two targets: ~40 steps, so that the suite stays short
#: (every lockstep step waits for frames delayed by up to 0.3 s: ~0.5 s a step)
TINY_MISSION = """name = "tiny"
[area]
size = [80.0, 80.0, 40.0]
cell = 40.0
[sonar]
sample_spacing = 20.0
[mission]
expected_targets = 2
max_steps = 2000
"""
TINY_WORLD = """name = "tiny"
[[targets]]
position = [20.0, 30.0, 15.0]
[[targets]]
position = [60.0, 20.0, 30.0]
"""


def test_every_target_through_a_hostile_link_in_at_most_1_5x_the_clean_steps(tmp_path):
    mission, world = tmp_path / "tiny.mission.toml", tmp_path / "tiny.world.toml"
    mission.write_text(TINY_MISSION)
    world.write_text(TINY_WORLD)
    clean = lockstep_mission(mission, world, tmp_path / "clean", seed=3)
    assert clean["companion"]["end"] == "done" and clean["found"] == 2
    lossy = lockstep_mission(mission, world, tmp_path / "lossy", seed=3, impairment=HOSTILE,
                             wall_timeout=240.0)
    p = lossy["proxy"]
    assert p["to_companion"]["dropped"] > 0 and p["to_vehicle"]["duplicated"] > 0  # it was hostile
    s = lossy["companion"]
    assert s["end"] == "done" and lossy["found"] == 2
    assert s["steps"] <= 1.5 * clean["companion"]["steps"], (s["steps"], clean["companion"]["steps"])
    assert lossy["truth"]["collisions"] == 0 and lossy["truth"]["area_exits"] == 0
    assert s["incomplete_scans"] <= 0.1 * s["steps"]
