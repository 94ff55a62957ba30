"""A vehicle that reboots mid-mission: the companion notices, re-engages and carries on the same search.

The software vehicle is killed after some steps and a fresh one (clock back at
0, MANUAL, disarmed, at the start point) takes its place on the same port. The
companion — one process, its maps intact — must see the reboot (the vehicle's
``time_boot_ms`` went back), take the new vehicle to GUIDED and armed, and
finish its steps; its searcher keeps its maps (coverage only grows).
"""

from __future__ import annotations

import json
import threading

from companion.mission import load_mission
from companion.process import Companion, CompanionOptions
from tests.test_sim_vehicle_mavlink import MISSION, free_udp_port, spawn_vehicle, stop

STEPS, RESTART_AT = 240, 100


def test_the_search_goes_on_after_the_vehicle_reboots(tmp_path):
    port = free_udp_port()
    cfg = load_mission(MISSION)
    reports = [tmp_path / "first.json", tmp_path / "second.json"]
    vehicles = []
    coverage: list[float] = []

    def start(i: int) -> None:
        vehicles.append(spawn_vehicle("--connect", f"udpout:127.0.0.1:{port}", "--lockstep",
                                      "--seed", "1", "--report", str(reports[i])))

    def on_step(step: int, searcher) -> None:
        coverage.append(searcher.maps.coverage)
        if step == RESTART_AT:  # the vehicle dies here; a new one boots (in the background)
            stop(vehicles[0])
            threading.Thread(target=start, args=(1,), daemon=True).start()

    companion = Companion(cfg, CompanionOptions(connect=f"udpin:127.0.0.1:{port}", lockstep=True,
                                                max_steps=STEPS, timeout=15.0), on_step=on_step)
    start(0)
    out: list = []
    runner = threading.Thread(target=lambda: out.append(companion.run()), daemon=True)
    runner.start()
    runner.join(timeout=120)  # a companion that never re-engages would answer steps for ever
    for v in vehicles:
        stop(v)
    assert out, "the companion did not finish its steps after the reboot"
    (res,) = out
    assert res.end == "max_steps" and res.steps == STEPS
    assert res.reboots == 1
    texts = [t for _, _, t in res.statustexts]
    assert any("Arming" in t for t in texts)  # the new vehicle was armed again
    first, second = (json.loads(r.read_text()) for r in reports)
    assert second["mode"] == "GUIDED" and second["armed"]
    assert second["steps"] >= STEPS - RESTART_AT - 5 and second["distance_m"] > 100.0
    assert first["collisions"] == second["collisions"] == 0
    # the same search: the maps were kept across the reboot
    assert all(b >= a for a, b in zip(coverage, coverage[1:], strict=False))
