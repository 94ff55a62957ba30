"""A lockstep mission over a hostile link: 20 % loss, 5 % duplicates, 0-300 ms delay (reordering).

The bundled vehicle (ArduSub-like settings: bare position targets would crawl) talks to the
companion through :class:`harness.proxy.LossyProxy`, impaired in both directions. Scans are
assembled by id whatever order their frames come in, the vehicle sends a step's scan again while
its answer is overdue and the companion answers again: the mission must find every target, with
no collision, in at most 1.5x the steps of the same mission (same seed) on a clean link.
"""

from __future__ import annotations

import json
from pathlib import Path

from companion.mission import load_mission
from companion.process import Companion, CompanionOptions
from harness.proxy import Impairment, LossyProxy
from tests.test_sim_vehicle_mavlink import free_udp_port, spawn_vehicle, stop

HOSTILE = Impairment(loss=0.2, duplicate=0.05, delay=0.0, jitter=0.3)
#: a slab of 3 x 3 cells of 40 m with two targets: ~100 steps, so that the suite stays short
#: (every lockstep step waits for frames delayed by up to 0.3 s)
TINY_MISSION = """name = "tiny"
[area]
size = [120.0, 120.0, 40.0]
cell = 40.0
[sonar]
sample_spacing = 20.0
[mission]
expected_targets = 2
max_steps = 2000
"""
TINY_WORLD = """name = "tiny"
[[targets]]
position = [30.0, 100.0, 15.0]
[[targets]]
position = [100.0, 40.0, 30.0]
"""


def _fly(tmp_path: Path, name: str, hostile: bool) -> tuple:
    port, report = free_udp_port(), tmp_path / f"{name}.json"
    (tmp_path / "tiny.mission.toml").write_text(TINY_MISSION)
    (tmp_path / "tiny.world.toml").write_text(TINY_WORLD)
    MISSION, WORLD = tmp_path / "tiny.mission.toml", tmp_path / "tiny.world.toml"
    cfg = load_mission(MISSION)
    companion = Companion(cfg, CompanionOptions(connect=f"udpin:127.0.0.1:{port}", lockstep=True,
                                                timeout=15.0, link_timeout=20.0))
    proxy = LossyProxy(0, ("127.0.0.1", port), HOSTILE, HOSTILE, seed=1) if hostile else None
    target = port if proxy is None else proxy.__enter__().listen_address[1]
    vehicle = spawn_vehicle("--mission", str(MISSION), "--world", str(WORLD), "--lockstep",
                            "--seed", "3", "--connect", f"udpout:127.0.0.1:{target}",
                            "--report", str(report))
    try:
        res = companion.run()
    finally:
        stop(vehicle)
        if proxy is not None:
            proxy.__exit__(None, None, None)
    return res, json.loads(report.read_text()), proxy


def test_every_target_through_a_hostile_link_in_at_most_1_5x_the_clean_steps(tmp_path):
    clean, clean_truth, _ = _fly(tmp_path, "clean", hostile=False)
    assert clean.end == "done" and len(clean.found) == 2
    lossy, truth, proxy = _fly(tmp_path, "lossy", hostile=True)
    assert proxy.forward.stats.dropped > 0 and proxy.back.stats.duplicated > 0  # it was hostile
    assert lossy.end == "done" and len(lossy.found) == 2
    assert lossy.steps <= 1.5 * clean.steps, (lossy.steps, clean.steps)
    assert truth["collisions"] == 0 and truth["area_exits"] == 0
    assert lossy.incomplete_scans <= 0.1 * lossy.steps
