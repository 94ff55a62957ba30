"""Crash and resume: the companion checkpoints its whole search and carries it on after ``kill -9``.

* In-process: a search restored from its checkpoint takes exactly the decisions the uninterrupted
  search takes (the checkpoint holds all of it); the file is refused when it is not one, belongs
  to another mission, or names anything but the project's classes.
* Processes (``python -m companion run`` against the software vehicle, over UDP): killed with
  SIGKILL halfway and started again with the same command, the companion resumes from its
  checkpoint and the mission finds every target in at most 5 % more vehicle steps than the
  uninterrupted mission (same seed) in lockstep; in real time it resumes and finds every target.
* SIGTERM mid-search: summary, JSON result and checkpoint written, the vehicle told to hold.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from companion import checkpoint
from companion.checkpoint import MAGIC, Checkpoint, CheckpointError, CheckpointPolicy, fingerprint, load, save
from companion.estimation.pose_filter import PoseFilter, PoseFilterParams
from companion.executive import MissionExecutive
from companion.mission import load_mission
from companion.strategies import STRATEGIES
from harness.links import checkpoint_steps, free_udp_port, interrupted_mission
from harness.runner import SimBackend
from sim_vehicle.world import load_world
from tests.test_lossy_link import TINY_MISSION, TINY_WORLD

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "small.mission.toml"
WORLD = ROOT / "missions" / "small.world.toml"
CUT = 100  # the step after which the in-process search is checkpointed


def _cfg():
    return load_mission(MISSION)


def test_a_search_restored_from_its_checkpoint_takes_the_same_decisions(tmp_path):
    cfg = _cfg()
    world = load_world(WORLD, cfg.area)
    path = tmp_path / "search.ckpt"
    backend = SimBackend(cfg, world, seed=1)
    searcher = STRATEGIES["paper"](cfg)
    copies: list[SimBackend] = []
    ex = MissionExecutive(searcher, backend, max_steps=CUT + 150)

    pose = PoseFilter(PoseFilterParams())
    for k in range(20):  # a filter that has learnt something (its noise estimates, counters)
        pose.update(0.25 * k, np.array([0.5 * k, 0.0, 10.0]) + 0.3 * np.sin(k))

    def on_step(step: int, s) -> None:
        if step == CUT - 1:  # the state after step CUT-1, as the companion saves it
            save(path, Checkpoint(fingerprint(cfg, "paper"), "paper", s, ex.record, pose))
            copies.append(copy.deepcopy(backend))

    ex.on_step = on_step
    whole = ex.run()
    ckpt = load(path)
    assert ckpt.record.steps == CUT and not ckpt.finished
    assert ckpt.pose_filter is not None and ckpt.pose_filter.accepted == pose.accepted
    np.testing.assert_array_equal(ckpt.pose_filter.position, pose.position)
    # the vehicle copied at the checkpoint still waits for step CUT-1's answer: give it
    (vehicle,) = copies
    last = ckpt.record.records[-1]
    if last.camera_request is not None:
        vehicle.request_camera(last.camera_request, last.time)
    vehicle.send_setpoint(last.setpoint, last.time)
    resumed = MissionExecutive(ckpt.searcher, vehicle, max_steps=CUT + 150,
                               record=ckpt.record).run()
    assert resumed.steps == whole.steps and resumed.end == whole.end
    a = np.array([r.setpoint for r in whole.records[CUT:]])
    b = np.array([r.setpoint for r in resumed.records[CUT:]])
    assert a.shape == b.shape and len(a) > 100
    np.testing.assert_array_equal(a, b)
    assert resumed.found == whole.found and resumed.coverage == whole.coverage


def test_a_checkpoint_of_another_mission_or_a_finished_one_is_not_resumed(tmp_path):
    cfg = _cfg()
    path = tmp_path / "c.ckpt"
    policy = CheckpointPolicy(path, every=5)
    assert policy.resume(cfg, "paper") is None  # none yet
    searcher = STRATEGIES["paper"](cfg)
    ex = MissionExecutive(searcher, SimBackend(cfg, load_world(WORLD, cfg.area), seed=1),
                          max_steps=3)
    ex.run()
    save(path, Checkpoint(fingerprint(cfg, "paper"), "paper", searcher, ex.record))
    assert policy.resume(cfg, "paper") is None  # that mission ended (max_steps)
    ex.record.end = "stopped"
    save(path, Checkpoint(fingerprint(cfg, "paper"), "paper", searcher, ex.record))
    assert policy.resume(cfg, "paper").record.steps == 3
    with pytest.raises(CheckpointError, match="another mission or strategy"):
        policy.resume(cfg, "lawnmower")
    other = load_mission(ROOT / "missions" / "sitl_small.mission.toml")
    with pytest.raises(CheckpointError, match="another mission"):
        policy.resume(other, "paper")
    # written by another version of the companion (other source files: its searcher's classes
    # may lack what this version reads)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(checkpoint, "_code", lambda: "another version's sources")
        save(path, Checkpoint(fingerprint(cfg, "paper"), "paper", searcher, ex.record))
    with pytest.raises(CheckpointError, match="another version of the companion"):
        policy.resume(cfg, "paper")
    with pytest.raises(ValueError, match="interval"):
        CheckpointPolicy(path, every=0)


class _Shell:
    def __reduce__(self):
        return (os.system, ("true",))


@pytest.mark.parametrize("content, match", [
    (b"hello", "not a checkpoint"),
    (MAGIC + b"\x80\x05garbage", "unreadable"),
    (MAGIC + pickle.dumps(_Shell()), "refers to posix.system"),
    (MAGIC + pickle.dumps(fingerprint), "refers to companion.checkpoint.fingerprint"),
    (MAGIC + pickle.dumps([1, 2]), "holds a list"),
])
def test_a_file_that_is_no_checkpoint_is_refused_naming_it(tmp_path, content, match):
    path = tmp_path / "bad.ckpt"
    path.write_bytes(content)
    with pytest.raises(CheckpointError, match=match) as err:
        load(path)
    assert str(path) in str(err.value)


def test_the_step_records_come_back_from_a_checkpoint_as_they_were(tmp_path):
    """Each step's record is pickled with plain floats (a checkpoint holds them all): its arrays
    come back float64 and equal, a camera request where there was one."""
    cfg = _cfg()
    searcher = STRATEGIES["paper"](cfg)
    ex = MissionExecutive(searcher, SimBackend(cfg, load_world(WORLD, cfg.area), seed=3),
                          max_steps=40)
    record = ex.run()
    record.records[5] = dataclasses.replace(record.records[5],
                                            camera_request=np.array([1.0, 2.0, 3.5]))
    save(tmp_path / "c.ckpt", Checkpoint(fingerprint(cfg, "paper"), "paper", searcher, record))
    back = load(tmp_path / "c.ckpt").record.records
    assert len(back) == len(record.records) == 40
    for a, b in zip(record.records, back, strict=True):
        assert (a.step, a.time, a.mode) == (b.step, b.time, b.mode)
        for x, y in ((a.position, b.position), (a.setpoint, b.setpoint),
                     (a.camera_request, b.camera_request)):
            assert (x is None and y is None) or (y.dtype == np.float64 and np.array_equal(x, y))
    assert back[5].camera_request.tolist() == [1.0, 2.0, 3.5]


def test_a_save_interrupted_halfway_leaves_the_previous_checkpoint(tmp_path):
    cfg = _cfg()
    path = tmp_path / "c.ckpt"
    searcher = STRATEGIES["paper"](cfg)
    ex = MissionExecutive(searcher, SimBackend(cfg, load_world(WORLD, cfg.area), seed=1),
                          max_steps=2)
    ex.run()
    save(path, Checkpoint(fingerprint(cfg, "paper"), "paper", searcher, ex.record))
    before = path.read_bytes()

    class Unpicklable:
        def __reduce__(self):
            raise KeyboardInterrupt  # as a signal arriving in the middle of the write

    with pytest.raises(KeyboardInterrupt):
        save(path, Checkpoint("x", "paper", Unpicklable(), ex.record))  # type: ignore[arg-type]
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["c.ckpt"]  # no temporary file left


# --- the processes -----------------------------------------------------------------------------


def _vehicle(port: int, report: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "sim_vehicle", "--mission", str(MISSION), "--world", str(WORLD),
         "--seed", "1", "--connect", f"udpout:127.0.0.1:{port}", "--report", str(report), *extra],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _tiny(tmp_path: Path) -> tuple[Path, Path]:
    """The two-target 2 x 2-cell slab of the lossy-link test (~40 steps: the suite stays short)."""
    mission, world = tmp_path / "tiny.mission.toml", tmp_path / "tiny.world.toml"
    mission.write_text(TINY_MISSION)
    world.write_text(TINY_WORLD)
    return mission, world


def test_killed_halfway_in_lockstep_the_companion_resumes_and_costs_at_most_5_percent(tmp_path):
    mission, world = _tiny(tmp_path)
    whole = interrupted_mission(mission, world, tmp_path / "whole", kill_at=None)
    assert whole["exits"] == [0] and whole["companion"]["end"] == "done"
    assert whole["companion"]["targets_confirmed"] == 2
    half = whole["companion"]["steps"] // 2
    cut = interrupted_mission(mission, world, tmp_path / "cut", kill_at=half)
    c, truth = cut["companion"], cut["truth"]
    assert cut["exits"] == [-signal.SIGKILL, 0]
    assert c["resumed_at_step"] is not None and c["resumed_at_step"] >= half
    assert c["end"] == "done" and c["targets_confirmed"] == 2
    assert truth["collisions"] == 0 and truth["area_exits"] == 0
    # the steps the vehicle flew, the lost ones included
    steps, before = truth["steps"], whole["truth"]["steps"]
    assert steps <= 1.05 * before, (steps, before)


#: the step at which the real-time companion is killed: about half the tiny mission
REAL_TIME_KILL = 20


@pytest.fixture(scope="module")
def real_time_cut(tmp_path_factory) -> dict:
    """The tiny mission in real time (x25), the companion SIGKILLed at step
    :data:`REAL_TIME_KILL` and restarted (the vehicle flies on meanwhile; missions/small took
    ~45 s of the suite for the same checks)."""
    d = tmp_path_factory.mktemp("rt")
    mission, world = _tiny(d)
    return interrupted_mission(mission, world, d / "run", kill_at=REAL_TIME_KILL, lockstep=False)


def test_killed_in_real_time_the_companion_resumes_and_finds_every_target(real_time_cut):
    c, truth = real_time_cut["companion"], real_time_cut["truth"]
    assert real_time_cut["exits"] == [-signal.SIGKILL, 0]
    assert c["resumed_at_step"] is not None and c["resumed_at_step"] >= REAL_TIME_KILL
    assert c["end"] == "done" and c["targets_confirmed"] == 2
    assert truth["collisions"] == 0


def test_killed_in_real_time_the_vehicle_stays_in_the_area(real_time_cut):
    """Once a bug: a setpoint sent from a lagging pose could lie behind the vehicle, which then
    swung wide of it out of the area (about one run in three to ten)."""
    assert real_time_cut["truth"]["area_exits"] == 0


@pytest.mark.parametrize("action", ["hold", "disarm"])
def test_sigterm_writes_the_summary_the_json_and_the_checkpoint_and_applies_on_exit(tmp_path,
                                                                                   action):
    out = tmp_path / "term"
    out.mkdir()
    port, report, ckpt = free_udp_port(), out / "vehicle.json", out / "search.ckpt"
    companion = subprocess.Popen(
        [sys.executable, "-m", "companion", "run", "--mission", str(MISSION), "--connect",
         f"udpin:127.0.0.1:{port}", "--quiet", "--json", str(out / "result.json"), "--lockstep",
         "--checkpoint", str(ckpt), "--on-exit", action], cwd=ROOT, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    vehicle = _vehicle(port, report, "--lockstep")
    try:
        deadline = time.monotonic() + 60
        while checkpoint_steps(ckpt) < 30:
            assert time.monotonic() < deadline and companion.poll() is None
            time.sleep(0.05)
        companion.terminate()
        stdout, stderr = companion.communicate(timeout=20)
    finally:
        vehicle.terminate()
        vehicle.wait(10)
    assert companion.returncode == 128 + signal.SIGTERM, stderr
    assert "mission small" in stdout and f"stopped by SIGTERM; vehicle told to {action}" in stderr
    summary = json.loads((out / "result.json").read_text())
    assert summary["end"] == "stopped" and summary["steps"] >= 30
    saved = load(ckpt)
    assert saved.record.steps == summary["steps"] and saved.record.end == "stopped"
    truth = json.loads(report.read_text())
    assert truth["mode"] == "GUIDED" and truth["armed"] == (action == "hold")
