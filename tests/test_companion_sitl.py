"""The companion process against the software vehicle over real loopback sockets (lockstep).

* the CLI flies 300 steps of the 7.1 mission: no collision or area exit in the
  vehicle's ground-truth report, and the ``.tlog`` reads with ``mavlogdump.py``;
* the same mission executive on its two backends — the MAVLink link to the
  lockstep software vehicle, and the simulator in-process
  (:func:`harness.runner.run_trial`) — with the same mission, world and seed
  gives the same mission step for step. The wire carries float32 (positions,
  contacts, setpoints); the runner keeps float64. The reference is therefore
  the batch runner driving the same searcher through a float32 *wire model*
  (inputs and outputs rounded as MAVLink rounds them, nothing else changed),
  and the two must agree exactly; the plain float64 runner must agree
  within 1 mm (docs/companion.md);
* the camera request/verdict path: with one expected target the search ends
  at the runner's step with the runner's target, and the vehicle surfaces;
* real time (``--speedup 10``): the one-step setpoint latency is compensated;
* the command API against the real vehicle: a denied mode, a rejected
  parameter and an unanswered one raise their typed errors.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from companion.dialect import mavlink
from companion.link import CommandDenied, Commands, LinkTimeout, ParamRejected, Transport
from companion.mission import load_mission
from companion.process import Companion, CompanionOptions
from companion.strategies import DEFAULT_STRATEGY, STRATEGIES
from harness.runner import run_trial
from sim_vehicle.world import load_world
from tests.test_sim_vehicle_mavlink import MISSION, ROOT, WORLD, free_udp_port, spawn_vehicle, stop

STEPS = 300
ZERO_NOISE = (("SIM_POS_NOISE", 0.0), ("SIM_POS_OUTL_P", 0.0), ("SIM_POS_DROP_P", 0.0))


@pytest.fixture
def lockstep_vehicle(tmp_path: Path) -> Iterator[tuple[int, Path, list[str]]]:
    """``(port, report path, extra args)``; the vehicle is started by ``start()`` and always killed."""
    procs: list[subprocess.Popen] = []
    port, report = free_udp_port(), tmp_path / "vehicle.json"

    def start(seed: int) -> subprocess.Popen:
        p = spawn_vehicle("--connect", f"udpout:127.0.0.1:{port}", "--lockstep", "--seed", str(seed),
                          "--report", str(report))
        procs.append(p)
        return p

    try:
        yield port, report, start
    finally:
        for p in procs:
            stop(p)


def test_cli_flies_300_steps_safely_and_logs_a_readable_tlog(lockstep_vehicle, tmp_path):
    port, report, start = lockstep_vehicle
    tlog, summary = tmp_path / "companion.tlog", tmp_path / "summary.json"
    comp = subprocess.Popen(
        [sys.executable, "-m", "companion", "run", "--mission", str(MISSION),
         "--connect", f"udpin:127.0.0.1:{port}", "--lockstep", "--max-steps", str(STEPS),
         "--tlog", str(tlog), "--json", str(summary), "--quiet"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    vehicle = start(1)
    try:
        out, err = comp.communicate(timeout=60)
    finally:
        stop(comp)
    assert comp.returncode == 0, err
    s = json.loads(summary.read_text())
    assert s["steps"] == STEPS and s["end"] == "max_steps" and s["incomplete_scans"] == 0
    assert f"{STEPS} steps (max_steps)" in out
    stop(vehicle)  # writes the ground-truth report
    truth = json.loads(report.read_text())
    assert truth["collisions"] == 0 and truth["area_exits"] == 0
    assert truth["steps"] >= STEPS and truth["distance_m"] > 0.9 * 2.0 * STEPS
    assert truth["mode"] == "GUIDED" and truth["armed"]

    dump = subprocess.run(
        [str(Path(sys.executable).parent / "mavlogdump.py"), "--show-source",
         "--types", "SET_POSITION_TARGET_LOCAL_NED,HEARTBEAT,COMMAND_ACK,LOCAL_POSITION_NED,"
         "GLOBAL_POSITION_INT", str(tlog)],
        capture_output=True, text=True, timeout=60, check=True).stdout.splitlines()
    setpoints = [ln for ln in dump if "SET_POSITION_TARGET_LOCAL_NED" in ln]
    assert len(setpoints) == STEPS
    # position + velocity feed-forward (0x0DC0), frame LOCAL_NED; the vehicle moves: vx, vy set
    assert all("type_mask : 3520" in ln and "coordinate_frame : 1" in ln for ln in setpoints)
    assert sum("vx : 0.0," not in ln or "vy : 0.0," not in ln for ln in setpoints) > STEPS // 2
    ours = [ln for ln in dump if "HEARTBEAT" in ln and "type : 18" in ln and "autopilot : 8" in ln]
    assert ours and all("srcSystem=1 srcComponent=191" in ln for ln in ours)
    assert sum("COMMAND_ACK" in ln and "result : 0" in ln for ln in dump) >= 2  # GUIDED, arm
    vehicle_beats = [ln for ln in dump if "HEARTBEAT" in ln and "type : 12" in ln]
    assert any("custom_mode : 4" in ln for ln in vehicle_beats)  # GUIDED
    # in lockstep the companion asked for positions once a step (not 4 Hz), the global position
    # every 10 steps (a few position fixes are dropouts: no message)
    count = {k: sum(f"{k} {{" in ln for ln in dump)
             for k in ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT")}
    assert 0.9 * STEPS <= count["LOCAL_POSITION_NED"] <= STEPS + 5
    assert 0.8 * STEPS // 10 <= count["GLOBAL_POSITION_INT"] <= STEPS // 10 + 5


def _f32(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=np.float32).astype(float)


def _g32(v: float) -> float:
    return float(np.float32(v))


def wire_model(strategy: str) -> type:
    """``strategy``'s searcher seeing and saying only what float32 MAVLink fields can carry."""

    class WireModel(STRATEGIES[strategy]):
        name = f"{strategy}-wire"

        def __init__(self, cfg) -> None:
            super().__init__(cfg)
            self.outputs: list = []
            self.positions: list[np.ndarray] = []

        def step(self, inp):
            scan, verdict = inp.scan, inp.verdict
            if scan is not None:
                scan = replace(scan, position=_f32(scan.position), range=_g32(scan.range),
                               points=_f32(scan.points), sigmas=_f32(scan.sigmas),
                               radii=_f32(scan.radii))
            if verdict is not None:
                verdict = replace(verdict, position=_f32(verdict.position))
            self.positions.append(_f32(inp.position))
            out = super().step(replace(inp, position=self.positions[-1], scan=scan, verdict=verdict))
            req = None if out.confirm_request is None else _f32(out.confirm_request)
            out = replace(out, setpoint=_f32(out.setpoint), confirm_request=req)
            self.outputs.append(out)
            return out

    return WireModel


WireModel = wire_model(DEFAULT_STRATEGY)


def test_the_same_executive_on_two_backends_gives_the_same_mission(lockstep_vehicle, monkeypatch):
    port, _, start = lockstep_vehicle
    seed = 2
    cfg = load_mission(MISSION)
    opts = CompanionOptions(connect=f"udpin:127.0.0.1:{port}", lockstep=True, max_steps=STEPS,
                            params=ZERO_NOISE, timeout=15.0)
    companion = Companion(cfg, opts)  # listening before the vehicle's first scan goes out
    start(seed)
    res = companion.run()
    assert res.steps == STEPS and res.incomplete_scans == 0

    monkeypatch.setitem(STRATEGIES, WireModel.name, WireModel)
    searchers = []
    run_trial(cfg, load_world(WORLD, cfg.area), seed=seed, strategy=WireModel.name,
              max_steps=STEPS, on_step=lambda step, s: searchers.append(s) if step == 0 else None)
    ref = searchers[0].outputs
    assert len(ref) == STEPS
    pos = np.array([r.position for r in res.records])
    np.testing.assert_array_equal(pos, np.array(searchers[0].positions))
    np.testing.assert_array_equal(_f32(np.array([r.setpoint for r in res.records])),
                                  np.array([o.setpoint for o in ref]))
    assert [r.mode for r in res.records] == [o.mode.value for o in ref]
    # and the plain float64 runner flies the same mission within float32 rounding
    plain: list[np.ndarray] = []
    run_trial(cfg, load_world(WORLD, cfg.area), seed=seed, max_steps=STEPS,
              on_step=lambda step, s: plain.append(s.last_position.copy()))
    np.testing.assert_allclose(pos, np.array(plain), rtol=0, atol=1e-3)
    # the vehicle flew the setpoints: each step starts where the last one was sent (2 m moves)
    moves = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    assert moves.max() <= 2.0 + 1e-3 and moves.mean() > 1.5
    # with the noise off every position report passes the gate and the estimate is the truth
    # (a lockstep companion asks for one report a step)
    assert res.pose_rejected == 0 and res.pose_accepted >= STEPS - 1
    np.testing.assert_allclose(companion.filter.position_at(res.records[-1].time),
                               pos[-1], atol=0.05)


def test_first_target_confirmed_over_mavlink_then_surface(lockstep_vehicle, tmp_path, monkeypatch):
    """Camera request and verdict over the link: with one expected target the search ends
    when it is confirmed (same step and target as the batch runner), and the vehicle surfaces."""
    port, report, start = lockstep_vehicle
    mission = tmp_path / "one.mission.toml"
    mission.write_text(MISSION.read_text().replace("expected_targets = 15", "expected_targets = 1"))
    cfg = load_mission(mission)
    assert cfg.mission.expected_targets == 1
    # the paper's search finds a first target soonest here (the tour's first lanes miss them)
    companion = Companion(cfg, CompanionOptions(connect=f"udpin:127.0.0.1:{port}", lockstep=True,
                                                on_done="surface", max_steps=1000, timeout=15.0,
                                                strategy="paper"))
    vehicle = start(1)
    res = companion.run()
    paper_wire = wire_model("paper")
    monkeypatch.setitem(STRATEGIES, paper_wire.name, paper_wire)
    ref = run_trial(cfg, load_world(WORLD, cfg.area), seed=1, strategy=paper_wire.name,
                    max_steps=1000)
    assert res.end == "done" and res.steps == ref.steps
    assert any(r.camera_request is not None for r in res.records)
    (i,) = [k for k, f in enumerate(ref.found_steps) if f is not None]
    np.testing.assert_allclose(res.found[0], load_world(WORLD, cfg.area).targets[i], atol=0.01)
    stop(vehicle)
    assert json.loads(report.read_text())["mode"] == "SURFACE"


def test_real_time_mission_keeps_full_speed(tmp_path):
    """Outside lockstep a setpoint is flown from the next step; planning from the last setpoint
    keeps ~2 m per step (planning from the current position gave ~1 m)."""
    port, report = free_udp_port(), tmp_path / "rt.json"
    cfg = load_mission(MISSION)
    companion = Companion(cfg, CompanionOptions(connect=f"udpin:127.0.0.1:{port}", max_steps=60,
                                                timeout=15.0))
    vehicle = spawn_vehicle("--connect", f"udpout:127.0.0.1:{port}", "--speedup", "10",
                            "--report", str(report))
    try:
        res = companion.run()
    finally:
        stop(vehicle)
    pos = np.array([r.position for r in res.records])
    per_step = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    assert res.steps == 60 and per_step[5:].mean() > 1.6
    truth = json.loads(report.read_text())
    assert truth["collisions"] == 0 and truth["area_exits"] == 0


def test_command_api_typed_errors_against_the_vehicle(lockstep_vehicle):
    port, _, start = lockstep_vehicle
    link = Transport(f"udpin:127.0.0.1:{port}", system=1, component=191)
    start(0)
    try:
        link.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 15.0,
                      "heartbeat")
        cmd = Commands(link, target_system=1)
        with pytest.raises(CommandDenied) as denied:
            cmd.set_mode("AUTO", timeout=5.0)  # ArduSub mode the sim does not fly
        assert denied.value.result == mavlink.MAV_RESULT_DENIED
        with pytest.raises(ValueError):
            cmd.set_mode("LOITER", timeout=5.0)  # not an ArduSub mode
        cmd.set_mode("GUIDED", timeout=5.0)
        cmd.arm(timeout=5.0)
        assert cmd.param_set(name="SIM_POS_NOISE", value=0.25, timeout=5.0) == pytest.approx(0.25)
        with pytest.raises(ParamRejected):
            cmd.param_set(name="SIM_SONAR_PD", value=2.0, timeout=5.0)
        with pytest.raises(LinkTimeout):
            cmd.param_set(name="NO_SUCH_PARAM", value=1.0, timeout=0.6)
    finally:
        link.close()
