"""The software vehicle through real loopback sockets, with pymavlink as the client."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import tempfile
import time
import weakref
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from companion.config import MissionConfig
from companion.dialect import connect, mavlink, mavutil
from companion.mission import load_mission
from harness.links import free_udp_port
from sim_vehicle.mavlink.autopilot import Autopilot
from sim_vehicle.mavlink.modes import SubMode
from sim_vehicle.mavlink.params import ParamRejected, ParamStore
from sim_vehicle.mavlink.simulation import Simulation
from sim_vehicle.truth import Truth
from sim_vehicle.world import load_world

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "paper_7_1.mission.toml"
WORLD = ROOT / "missions" / "paper_7_1.world.toml"
SPEEDUP = 25.0
POSITION_ONLY = 0x0DF8


#: each vehicle from :func:`spawn_vehicle` and the file its stderr goes to
_ERRORS: weakref.WeakKeyDictionary[subprocess.Popen, Any] = weakref.WeakKeyDictionary()


def spawn_vehicle(*args: str) -> subprocess.Popen:
    """``python -m sim_vehicle`` on the paper's mission and world with ``args``. Its stderr goes
    to an unnamed file (:func:`errors_of`), not a pipe: a pipe nobody reads fills, and the
    vehicle then blocks on a warning and never writes its report."""
    err = tempfile.TemporaryFile()
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_vehicle", "--mission", str(MISSION), "--world", str(WORLD),
         *args], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err,
    )
    _ERRORS[proc] = err
    return proc


def errors_of(proc: subprocess.Popen) -> str:
    """What a vehicle from :func:`spawn_vehicle` has written to stderr so far."""
    err = _ERRORS[proc]
    err.seek(0)
    return err.read().decode(errors="replace")


def stop(proc: subprocess.Popen) -> None:
    """SIGTERM, then SIGKILL if it has not exited within 5 s."""
    proc.terminate()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def start_vehicle(*extra: str) -> tuple[subprocess.Popen, object]:
    port = free_udp_port()
    gcs = connect(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    return spawn_vehicle("--connect", f"udpout:127.0.0.1:{port}", *extra), gcs


@pytest.fixture
def vehicle():
    # these tests fly bare position targets at full speed: ArduSub's leg-from-rest habit off
    proc, gcs = start_vehicle("--speedup", str(SPEEDUP), "--param", "SIM_WP_ACCEL=0")
    try:
        hb = gcs.wait_heartbeat(timeout=10)
        assert hb is not None, errors_of(proc)
        yield gcs
    finally:
        stop(proc)
        gcs.close()


def wait(gcs, type_, cond=lambda m: True, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = gcs.recv_match(type=type_, blocking=True, timeout=0.5)
        if m is not None and cond(m):
            return m
    raise AssertionError(f"no {type_} within {timeout} s")


def command(gcs, cmd, *params):
    p = list(params) + [0.0] * (7 - len(params))
    gcs.mav.command_long_send(gcs.target_system, 1, cmd, 0, *p)
    return wait(gcs, "COMMAND_ACK", lambda m: m.command == cmd)


def arm_guided(gcs):
    assert command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    ack = command(gcs, mavlink.MAV_CMD_DO_SET_MODE,
                  mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, SubMode.GUIDED)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED


def send_setpoint(gcs, p, mask=POSITION_ONLY, t_ms=0):
    gcs.mav.set_position_target_local_ned_send(t_ms, gcs.target_system, 1,
                                               mavlink.MAV_FRAME_LOCAL_NED, mask, *p,
                                               0, 0, 0, 0, 0, 0, 0, 0)


# --- through sockets ---------------------------------------------------------------------------

def test_heartbeat_is_an_ardusub_that_mavutil_names(vehicle):
    hb = wait(vehicle, "HEARTBEAT", lambda m: m.get_srcComponent() == 1)
    assert hb.type == mavlink.MAV_TYPE_SUBMARINE
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert mavutil.mode_string_v10(hb) == "MANUAL"
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    arm_guided(vehicle)
    hb = wait(vehicle, "HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.custom_mode == 4)
    assert mavutil.mode_string_v10(hb) == "GUIDED"
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    vehicle.mav.set_mode_send(vehicle.target_system, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                              SubMode.SURFACE)
    assert wait(vehicle, "COMMAND_ACK").result == mavlink.MAV_RESULT_ACCEPTED
    assert command(vehicle, mavlink.MAV_CMD_DO_SET_MODE, 1, 3).result == mavlink.MAV_RESULT_DENIED
    assert command(vehicle, mavlink.MAV_CMD_DO_SET_MODE, 1, 55).result == \
        mavlink.MAV_RESULT_UNSUPPORTED
    assert command(vehicle, mavlink.MAV_CMD_NAV_TAKEOFF).result == mavlink.MAV_RESULT_UNSUPPORTED


def test_setpoint_200m_away_reached_at_most_2_m_per_s(vehicle):
    arm_guided(vehicle)
    goal = (200.0, 0.0, 0.0)
    t0 = None
    fixes = []
    end = time.monotonic() + 200.0 / 2.0 / SPEEDUP + 8.0
    while time.monotonic() < end:
        m = vehicle.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
        if m is None:
            continue
        if t0 is None:
            t0 = m.time_boot_ms
        send_setpoint(vehicle, goal, t_ms=m.time_boot_ms)
        fixes.append((m.time_boot_ms / 1000.0, m.x, m.y, m.z, math.hypot(m.vx, m.vy, m.vz)))
        if m.x > 199.0 and (m.time_boot_ms - t0) / 1000.0 > 100.0:
            break
    f = np.array(fixes)
    reached = f[np.argmax(f[:, 1] > 195.0), 0] - f[0, 0]
    assert f[-1, 1] > 195.0, "goal not reached"
    assert 97.0 <= reached <= 110.0  # 200 m at 2 m/s = 100 s (plus noise)
    assert f[:, 4].max() <= 2.0 + 1e-4  # the reported (true) velocity never exceeds 2 m/s
    assert f[:, 4].max() >= 2.0 - 1e-4


def test_turn_limit_respected(vehicle):
    arm_guided(vehicle)
    yaws = []
    end = time.monotonic() + 30.0 / SPEEDUP + 1.5
    while time.monotonic() < end:
        send_setpoint(vehicle, (0.0, 100.0, 0.0))  # due east: a 90 deg turn from north
        m = vehicle.recv_match(type="ATTITUDE", blocking=True, timeout=0.5)
        if m is not None:
            yaws.append((m.time_boot_ms / 1000.0, m.yaw, m.yawspeed))
    y = np.array(yaws)
    assert abs(y[-1, 1] - math.pi / 2) < 0.1  # heading east (towards the point from here)
    assert np.max(np.abs(y[:, 2])) <= math.radians(34.8) + 1e-3  # kinematics' yaw-rate limit
    assert np.any(np.abs(y[:, 2]) > 0.1)


def test_failsafe_holds_within_a_tick_of_the_timeout_and_resumes(vehicle):
    arm_guided(vehicle)
    command(vehicle, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50000)  # every 50 ms tick
    t0 = wait(vehicle, "LOCAL_POSITION_NED").time_boot_ms
    send_setpoint(vehicle, (400.0, 0.0, 0.0), t_ms=t0)
    fixes = []  # (time ms, true speed) from the setpoint until 2 s after the failsafe
    while not fixes or fixes[-1][0] < t0 + 5000:
        m = wait(vehicle, ["LOCAL_POSITION_NED", "STATUSTEXT"])
        if m.get_type() == "STATUSTEXT":
            assert "setpoint lost" in m.text and "holding position" in m.text, m.text
        else:
            fixes.append((m.time_boot_ms, math.hypot(m.vx, m.vy, m.vz)))
    moving = [t for t, v in fixes if v > 0.0]
    assert moving, "the setpoint was not flown"
    stopped = [t for t, v in fixes if t > moving[-1]]
    # the failsafe is checked every tick: the vehicle stops 3 s (SIM_SP_LOSS_T) after the
    # setpoint arrived, within two ticks plus the way there (was: at the next 1 s step start
    # after that). At x25 each wall ms on the way is 25 vehicle ms: 3.5 s leaves 18 ms for
    # the loopback and this process's answer on a loaded machine (3.25 s failed now and then)
    assert 3000 <= stopped[0] - t0 <= 3500, (t0, stopped[0])
    assert stopped[-1] >= t0 + 5000  # and holds
    send_setpoint(vehicle, (400.0, 0.0, 0.0))
    wait(vehicle, "STATUSTEXT", lambda m: "resumed" in m.text)


def test_setpoint_outside_area_and_bad_mask_ignored_with_reason(vehicle):
    arm_guided(vehicle)
    send_setpoint(vehicle, (-50.0, 0.0, 0.0))
    assert "outside" in wait(vehicle, "STATUSTEXT", lambda m: "ignored" in m.text).text
    send_setpoint(vehicle, (50.0, 0.0, 0.0), mask=0x0DFC)
    assert "0x0DFC" in wait(vehicle, "STATUSTEXT", lambda m: "ignored" in m.text).text


def test_parameters_read_and_set(vehicle):
    vehicle.mav.param_request_list_send(vehicle.target_system, 1)
    seen: dict = {}
    count = None
    while count is None or len(seen) < count:
        m = wait(vehicle, "PARAM_VALUE")
        seen[m.param_id], count = m.param_value, m.param_count
    assert seen["SIM_SPEED"] == 2.0 and seen["SIM_SONAR_RNG"] == 100.0
    assert seen["WPNAV_SPEED"] == 200.0  # the same speed in ArduSub's name and units
    assert {"SIM_TURN_MAX", "SIM_SONAR_PD", "SIM_SONAR_PF", "SIM_POS_NOISE",
            "SIM_SP_LOSS_T"} <= set(seen)
    vehicle.mav.param_set_send(vehicle.target_system, 1, b"SIM_SP_LOSS_T", 5.0,
                               mavlink.MAV_PARAM_TYPE_REAL32)
    assert wait(vehicle, "PARAM_VALUE", lambda m: m.param_id == "SIM_SP_LOSS_T").param_value == 5
    vehicle.mav.param_set_send(vehicle.target_system, 1, b"SIM_SONAR_PD", 1.5,
                               mavlink.MAV_PARAM_TYPE_REAL32)
    assert "rejected" in wait(vehicle, "STATUSTEXT", lambda m: "SIM_SONAR_PD" in m.text).text
    m = wait(vehicle, "PARAM_VALUE", lambda m: m.param_id == "SIM_SONAR_PD")
    assert m.param_value == pytest.approx(0.9)  # unchanged
    vehicle.mav.param_request_read_send(vehicle.target_system, 1, b"SIM_SPEED", -1)
    assert wait(vehicle, "PARAM_VALUE", lambda m: m.param_id == "SIM_SPEED").param_value == 2.0


def test_scans_and_contacts_decode_with_the_dialect(vehicle):
    # from the start (0,0,0) obstacles Obj1/Obj2 are 137 m / 108 m away: widen the sonar
    vehicle.mav.param_set_send(vehicle.target_system, 1, b"SIM_SONAR_RNG", 150.0,
                               mavlink.MAV_PARAM_TYPE_REAL32)
    wait(vehicle, "PARAM_VALUE", lambda m: m.param_id == "SIM_SONAR_RNG")
    wait(vehicle, "AUV_SONAR_SCAN")
    scans = [wait(vehicle, "AUV_SONAR_SCAN") for _ in range(3)]
    assert all(s.get_srcComponent() == mavlink.MAV_COMP_ID_PERIPHERAL for s in scans)
    ids = [s.scan_id for s in scans]
    assert ids == sorted(ids) and all(s.time_boot_ms % 1000 == 0 for s in scans)
    assert scans[0].range == 150.0 and scans[0].pd == pytest.approx(0.9)
    kinds = set()
    for _ in range(40):  # by default up to 10 contacts a frame
        c = wait(vehicle, "AUV_SONAR_CONTACTS")
        assert 1 <= c.count <= 10 and c.get_srcComponent() == mavlink.MAV_COMP_ID_PERIPHERAL
        kinds.update(c.kind[:c.count])
        if kinds == {0, 1}:
            break
    assert mavlink.AUV_CONTACT_KIND_OBSTACLE in kinds
    vehicle.mav.param_set_send(vehicle.target_system, 1, b"SIM_SNS_BATCH", 1.0,
                               mavlink.MAV_PARAM_TYPE_REAL32)
    wait(vehicle, "PARAM_VALUE", lambda m: m.param_id == "SIM_SNS_BATCH")
    wait(vehicle, "AUV_SONAR_SCAN")
    frames = [wait(vehicle, ["AUV_SONAR_SCAN", "AUV_SONAR_CONTACT", "AUV_SONAR_CONTACTS"])
              for _ in range(30)]
    assert {f.get_type() for f in frames} == {"AUV_SONAR_SCAN", "AUV_SONAR_CONTACT"}  # one each
    vehicle.mav.auv_camera_request_send(0, vehicle.target_system, 158, 7, 300.0, 300.0, 300.0)
    v = wait(vehicle, "AUV_CAMERA_VERDICT", lambda m: m.request_id == 7)
    assert v.result == mavlink.AUV_CAMERA_RESULT_OUT_OF_RANGE


def test_lockstep_waits_for_the_companion():
    proc, gcs = start_vehicle("--lockstep")
    try:
        scans = []
        for _ in range(4):
            s = wait(gcs, "AUV_SONAR_SCAN")
            scans.append(s.time_boot_ms)
            # nothing newer arrives until we answer (the same scan again, while it waits)
            again = gcs.recv_match(type="AUV_SONAR_SCAN", blocking=True, timeout=0.3)
            assert again is not None and again.time_boot_ms == s.time_boot_ms
            assert again.scan_id == s.scan_id
            gcs.mav.auv_step_done_send(s.time_boot_ms, 1, 1)
        assert scans == [0, 1000, 2000, 3000]
    finally:
        stop(proc)
        gcs.close()



def lockstep_run(seed: int, steps: int) -> list[tuple]:
    """Fly a scripted lockstep mission; every scan, contacts frame and position report, in
    order.

    A scan and its contacts sent again while the vehicle waits for an answer that is late
    (a loaded machine: :data:`~sim_vehicle.mavlink.runner.LOCKSTEP_RESEND`) count once."""
    proc, gcs = start_vehicle("--lockstep", "--seed", str(seed), "--param", "SIM_WP_ACCEL=0")
    waypoints = [(20.0, 40.0, 20.0), (40.0, 70.0, 30.0), (10.0, 80.0, 10.0)]
    kinds = ["AUV_SONAR_SCAN", "AUV_SONAR_CONTACTS", "AUV_SONAR_CONTACT", "LOCAL_POSITION_NED"]
    stream: list[tuple] = []
    sent_again = set()  # scan frames seen: a frame seen before is one sent again

    def take(m) -> bool:  # record ``m`` unless it is a scan frame seen before; True: a new scan
        item = tuple((k, tuple(v) if isinstance(v, list) else v) for k, v in m.to_dict().items())
        if m.get_type() != "LOCAL_POSITION_NED":
            if item in sent_again:
                return False
            sent_again.add(item)
        stream.append(item)
        return m.get_type() == "AUV_SONAR_SCAN"

    try:
        for k in range(steps):
            while not take(m := wait(gcs, kinds)):
                pass
            if k == 0:
                gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                          1, 0, 0, 0, 0, 0, 0)
                gcs.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                      SubMode.GUIDED)
            send_setpoint(gcs, waypoints[k * len(waypoints) // steps], t_ms=m.time_boot_ms)
            gcs.mav.auv_step_done_send(m.time_boot_ms, 1, 1)
    finally:
        stop(proc)
        gcs.close()
    return stream


def test_lockstep_runs_with_the_same_seed_and_setpoints_are_identical():
    steps = 45
    first, second = lockstep_run(3, steps), lockstep_run(3, steps)
    assert first == second
    counts = {kind: sum(1 for m in first if m[0] == ("mavpackettype", kind))
              for kind in ("AUV_SONAR_SCAN", "AUV_SONAR_CONTACTS", "LOCAL_POSITION_NED")}
    batches = [dict(m) for m in first if m[0] == ("mavpackettype", "AUV_SONAR_CONTACTS")]
    alone = sum(1 for m in first if m[0] == ("mavpackettype", "AUV_SONAR_CONTACT"))
    assert counts["AUV_SONAR_SCAN"] == steps and sum(b["count"] for b in batches) > 10, counts
    assert batches and alone  # frames of several, and a scan's lone last contact on its own
    assert counts["LOCAL_POSITION_NED"] > 3 * steps  # 4 Hz minus dropouts
    obstacles = [b for b in batches if mavlink.AUV_CONTACT_KIND_OBSTACLE in b["kind"][:b["count"]]]
    assert obstacles  # the route passes within sonar range of Obj1/Obj2
    scans = [dict(m) for m in first if m[0] == ("mavpackettype", "AUV_SONAR_SCAN")]
    assert max(math.hypot(m["x"], m["y"]) for m in scans) > 40.0  # the setpoints were flown
    assert lockstep_run(4, steps) != first  # the seed matters


def test_lockstep_counts_a_collision_between_step_starts(tmp_path):
    """In lockstep the ticks of a step are safety-checked at the next step's start (its scan
    out first): flying into Obj2 is still one collision, reported and told."""
    report = tmp_path / "vehicle.json"
    proc, gcs = start_vehicle("--lockstep", "--param", "SIM_WP_ACCEL=0", "--report", str(report))
    texts = []
    try:
        for k in range(80):  # Obj2's centre is 120 m away: 60 steps and the turn
            while (m := wait(gcs, ["AUV_SONAR_SCAN", "STATUSTEXT"])).get_type() == "STATUSTEXT":
                texts.append(m.text)
            if k == 0:
                gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                          1, 0, 0, 0, 0, 0, 0)
                gcs.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                      SubMode.GUIDED)
            send_setpoint(gcs, (52.0, 100.0, 40.0), t_ms=m.time_boot_ms)
            gcs.mav.auv_step_done_send(m.time_boot_ms, 1, 1)
    finally:
        stop(proc)
        gcs.close()
    assert report.exists(), f"exit {proc.returncode}: {errors_of(proc)}"
    assert json.loads(report.read_text())["collisions"] == 1
    assert sum(t.startswith("COLLISION #1") for t in texts) == 1


def test_lockstep_failsafe_fires_at_its_own_tick_inside_a_step():
    """With the position once a step and the other fast streams off, nothing falls due inside
    a step and its ticks are passed over in one go; the setpoint-loss failsafe still
    fires at its own tick: a target set at 0 s and never renewed (the steps answered with
    AUV_STEP_DONE alone), SIM_SP_LOSS_T 2.5 s, stops the vehicle 5 m on at 2 m/s, halfway
    through the step from 2 s (at the next step start it would be 6 m)."""
    proc, gcs = start_vehicle("--lockstep", "--param", "SIM_WP_ACCEL=0",
                              "--param", "SIM_SP_LOSS_T=2.5", "--param", "SIM_POS_NOISE=0",
                              "--param", "SIM_POS_OUTL_P=0", "--param", "SIM_POS_DROP_P=0")
    start = np.array(load_mission(MISSION).area.start, dtype=float)
    north, texts = {}, []
    try:
        answered = -1
        while answered < 6000:
            m = wait(gcs, ["AUV_SONAR_SCAN", "LOCAL_POSITION_NED", "STATUSTEXT"])
            if m.get_type() == "STATUSTEXT":
                texts.append(m.text)
            elif m.get_type() == "LOCAL_POSITION_NED":
                north[m.time_boot_ms] = m.x - start[0]
            elif m.time_boot_ms > answered:
                if m.time_boot_ms == 0:
                    gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                              1, 0, 0, 0, 0, 0, 0)
                    gcs.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                          SubMode.GUIDED)
                    for msg_id, interval in ((mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e6),
                                             (mavlink.MAVLINK_MSG_ID_ATTITUDE, -1),
                                             (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, -1)):
                        gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                  msg_id, interval, 0, 0, 0, 0, 0)
                    send_setpoint(gcs, start + (100.0, 0.0, 0.0), t_ms=0)
                gcs.mav.auv_step_done_send(m.time_boot_ms, 1, 1)
                answered = m.time_boot_ms
    finally:
        stop(proc)
        gcs.close()
    assert any(t.startswith("setpoint lost 2.5 s") for t in texts), texts
    assert {t: round(x, 3) for t, x in north.items() if t in (2000, 3000, 4000, 5000)} == \
        {2000: 4.0, 3000: 5.0, 4000: 5.0, 5000: 5.0}, north
    assert all(t % 1000 == 0 for t in north if t >= 1000)  # once a step, as asked


# --- the plain cores ---------------------------------------------------------------------------

def test_param_store_rejects_out_of_range_and_keeps_value():
    store = ParamStore(Truth.of(MissionConfig()))
    with pytest.raises(ParamRejected):
        store.set("SIM_SPEED", 50.0)
    assert store.get("SIM_SPEED") == 2.0
    with pytest.raises(KeyError):
        store.get("NOPE")


def test_autopilot_ignores_setpoints_outside_guided():
    ap = Autopilot(MissionConfig().area, 3.0)
    here = np.zeros(3)
    assert "GUIDED" in ap.set_position_target(1, POSITION_ONLY, np.ones(3), np.zeros(3), 0.0)
    assert ap.setpoint is None
    ap.arm(True, 0.0, here)
    ap.set_mode(SubMode.GUIDED, 0.0, here)
    assert ap.set_position_target(1, POSITION_ONLY, np.ones(3), np.zeros(3), 0.5) == ""
    assert ap.guidance(1.0, here).target.tolist() == [1.0, 1.0, 1.0]
    assert "lost" in ap.update(3.6, here)
    assert ap.guidance(4.0, here).target.tolist() == [0.0, 0.0, 0.0]


def _heading_north_with_a_failsafe_at(sim: Simulation, loss_after: float) -> Simulation:
    """``sim`` armed in GUIDED on a bare position target 100 m north at full speed, its
    setpoint-loss failsafe firing ``loss_after`` s after that target."""
    sim.set_param("SIM_SP_LOSS_T", loss_after)
    sim.set_param("SIM_WP_ACCEL", 0.0)  # a bare position target at full speed
    ap, here = sim.autopilot, np.zeros(3)
    ap.arm(True, 0.0, here)
    ap.set_mode(SubMode.GUIDED, 0.0, here)
    ap.set_position_target(1, POSITION_ONLY, np.array([100.0, 0.0, 0.0]), np.zeros(3), 0.0)
    return sim


def test_failsafe_in_mid_step_stops_the_vehicle_there():
    mission = load_mission(MISSION)
    sim = _heading_north_with_a_failsafe_at(
        Simulation(mission, load_world(WORLD, mission.area), seed=0), 2.5)
    for k in range(3):
        sim.begin_step(float(k))
    assert sim.check_setpoints(2.45) == []
    assert "lost" in sim.check_setpoints(2.5)[0]  # a tick in the middle of the step from 2 s
    stop_at = sim.true_position(2.5)
    assert stop_at[0] == pytest.approx(5.0)  # 2.5 s at 2 m/s
    assert sim.true_position(2.9).tolist() == stop_at.tolist() and not sim.velocity.any()
    sim.begin_step(3.0)
    assert sim.true_position(3.5).tolist() == stop_at.tolist()


def test_noted_ticks_are_checked_as_each_tick_across_a_failsafe():
    """Lockstep's deferred safety checks (ticks noted, checked in one pass later) fold in the same
    true positions as a check at each tick, the failsafe's collapsed segment included: the
    vehicle passes through a small sphere at 2.1-2.3 s and the failsafe stops it at 2.5 s."""
    mission = load_mission(MISSION)
    world = dataclasses.replace(load_world(WORLD, mission.area),
                                obstacle_centres=np.array([[4.4, 0.0, 0.0]]),
                                obstacle_radii=np.array([0.25]))
    sims = [_heading_north_with_a_failsafe_at(Simulation(mission, world, seed=0), 2.5)
            for _ in range(2)]
    each, noted = sims
    for t in (k / 20 for k in range(20 * 4)):
        if t % 1.0 == 0.0:
            for sim in sims:
                sim.begin_step(t)
        for sim in sims:
            sim.check_setpoints(t)
        assert noted.true_positions([t]).tolist() == [each.true_position(t).tolist()]
        each.check_safety(t)
        noted.note_safety(t)
    assert [text[:12] for text in noted.check_noted_safety()] == ["COLLISION #1"]
    assert noted.safety.collisions == each.safety.collisions == 1
    assert noted.safety.min_clearance == each.safety.min_clearance == pytest.approx(-0.25)
    assert noted.autopilot.failsafe and noted.check_noted_safety() == []  # nothing left noted


def _parse_all(datagrams: list[bytes]) -> list:
    parser = mavlink.MAVLink(None)
    return [m for d in datagrams for m in parser.parse_buffer(d) or ()]


def test_the_vehicle_writes_a_burst_of_frames_as_few_datagrams_when_it_polls():
    import socket

    from companion.link.transport import BURST_BYTES
    from sim_vehicle.mavlink.link import Link

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer:
        peer.bind(("127.0.0.1", 0))
        peer.settimeout(0.1)
        link = Link(f"udpout:127.0.0.1:{peer.getsockname()[1]}", 1, 1)
        enc = link.encoder(1)
        try:
            for t in range(30):  # 30 frames of 28 bytes: one datagram's worth
                enc.local_position_ned_send(t, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0)
            with pytest.raises(TimeoutError):
                peer.recv(65535)  # nothing before the link is polled
            assert link.poll(0.0) == []
            assert [m.time_boot_ms for m in _parse_all([peer.recv(65535)])] == list(range(30))
            with pytest.raises(TimeoutError):
                peer.recv(65535)  # and all of it in that one
            for t in range(200):  # more than a datagram carries: split, nothing lost
                enc.local_position_ned_send(t, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0)
            link.poll(0.0)
            got = []
            with pytest.raises(TimeoutError):
                while True:
                    got.append(peer.recv(65535))
            assert len(got) < 200 / 30 and all(len(d) <= BURST_BYTES for d in got)
            assert [m.time_boot_ms for m in _parse_all(got)] == list(range(200))
        finally:
            link.close()
