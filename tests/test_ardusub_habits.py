"""The software vehicle's ArduSub habits (issue 8): late position estimate, waypoint legs from
rest, position + velocity targets, the sensors' own link with latency and jitter, and what the
autopilot forwards between its links.

Physics on plain objects; everything about links through real processes over loopback.
"""

from __future__ import annotations

import json
import select
import subprocess
import sys
import time
from collections.abc import Iterator

import numpy as np
import pytest

from companion.dialect import connect, mavlink
from companion.mission import load_mission
from harness.links import ROOT
from sim_vehicle.kinematics import ramp_step
from sim_vehicle.mavlink.autopilot import Autopilot
from sim_vehicle.mavlink.delay import DelayLine
from sim_vehicle.mavlink.modes import SubMode
from sim_vehicle.mavlink.params import (
    ARDUSUB_WP_ACCEL,
    ParamRejected,
    ParamStore,
    VehicleParams,
)
from sim_vehicle.mavlink.routing import ARDUSUB_MESSAGES, Router
from sim_vehicle.mavlink.simulation import Simulation
from sim_vehicle.randomness import link_rng, rng_streams
from sim_vehicle.truth import Truth
from sim_vehicle.world import load_world
from tests.test_sim_vehicle_mavlink import (
    MISSION,
    POSITION_ONLY,
    WORLD,
    command,
    free_udp_port,
    spawn_vehicle,
    stop,
    wait,
)

POSITION_VELOCITY = 0x0DC0
REFUSAL = "Mode change failed: GUIDED requires position"
GUIDED_CMD = (mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
              SubMode.GUIDED)
POSITIONS = ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT")


def guided_sim(**vehicle: float) -> Simulation:
    """The paper's mission and world, armed in GUIDED at t = 0, with these VehicleParams."""
    mission = load_mission(MISSION)
    sim = Simulation(mission, load_world(WORLD, mission.area), seed=0,
                     vehicle=VehicleParams(**vehicle))
    here = sim.motion.position
    sim.autopilot.arm(True, 0.0, here)
    assert sim.autopilot.set_mode(SubMode.GUIDED, 0.0, here).accepted
    return sim


# --- parameters --------------------------------------------------------------------------------

def test_new_parameters_are_range_checked_and_all_but_the_leg_habit_off_by_default():
    store = ParamStore(Truth.of(load_mission(MISSION)))
    for name, default in (("SIM_EKF_DELAY", 0.0), ("SIM_WP_ACCEL", ARDUSUB_WP_ACCEL),
                          ("SIM_SNS_LAT", 0.0), ("SIM_SNS_JIT", 0.0)):
        assert store.get(name) == pytest.approx(default)
        with pytest.raises(ParamRejected):
            store.set(name, -1.0)
        assert store.get(name) == pytest.approx(default)
    assert store.set("SIM_EKF_DELAY", 41.0) == 41.0 and store.vehicle.ekf_delay == 41.0
    assert store.set("SIM_WP_ACCEL", ARDUSUB_WP_ACCEL) == ARDUSUB_WP_ACCEL
    with pytest.raises(ParamRejected):
        store.set("SIM_WP_ACCEL", 11.0)


def test_wpnav_speed_is_the_top_speed_in_ardusubs_units():
    store = ParamStore(Truth.of(load_mission(MISSION)))
    assert store.get("WPNAV_SPEED") == pytest.approx(100 * store.get("SIM_SPEED"))
    assert store.set("WPNAV_SPEED", 100.0) == pytest.approx(100.0)
    assert store.truth.motion.speed == pytest.approx(1.0) and store.get("SIM_SPEED") == 1.0
    with pytest.raises(ParamRejected):
        store.set("WPNAV_SPEED", 5.0)  # below 10 cm/s
    assert store.truth.motion.speed == pytest.approx(1.0)


def test_the_companion_plans_at_the_speed_the_vehicle_says(tmp_path):
    """The companion reads WPNAV_SPEED and plans at the lower of it and the mission's speed."""
    port = free_udp_port()
    vehicle = subprocess.Popen(
        [sys.executable, "-m", "sim_vehicle", "--mission", str(MISSION), "--world", str(WORLD),
         "--lockstep", "--connect", f"udpout:127.0.0.1:{port}", "--param", "WPNAV_SPEED=150"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        out = subprocess.run(
            [sys.executable, "-m", "companion", "run", "--mission", str(MISSION), "--connect",
             f"udpin:127.0.0.1:{port}", "--lockstep", "--max-steps", "5", "--quiet", "--json",
             str(tmp_path / "r.json"), "--strategy", "paper"],  # no lane layout to work out
            cwd=ROOT, capture_output=True, text=True, timeout=60)
    finally:
        vehicle.terminate()
        vehicle.wait(10)
    assert out.returncode == 0, out.stderr
    assert json.loads((tmp_path / "r.json").read_text())["planned_speed"] == pytest.approx(1.5)


# --- 1. GUIDED only with a position estimate ---------------------------------------------------

def test_guided_refused_before_the_position_estimate_other_modes_not():
    ap = Autopilot(load_mission(MISSION).area, 3.0, ekf_delay=41.0)
    here = np.zeros(3)
    assert ap.arm(True, 1.0, here).accepted
    out = ap.set_mode(SubMode.GUIDED, 40.9, here)
    assert (out.result, out.text) == (mavlink.MAV_RESULT_FAILED, REFUSAL) and out.result == 4
    assert ap.mode == SubMode.MANUAL
    assert ap.set_mode(SubMode.ALT_HOLD, 40.9, here).accepted
    assert ap.set_mode(SubMode.GUIDED, 41.0, here).accepted and ap.mode == SubMode.GUIDED


def test_over_mavlink_guided_refused_and_no_position_sent_before_the_ekf_delay():
    port = free_udp_port()
    gcs = connect(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    proc = spawn_vehicle("--connect", f"udpout:127.0.0.1:{port}", "--speedup", "4",
                         "--param", "SIM_EKF_DELAY=8")
    positions: list[int] = []
    clock = [0]  # vehicle ms, from every stamped message

    def hook(_conn, m) -> None:
        clock[0] = max(clock[0], getattr(m, "time_boot_ms", 0))
        if m.get_type() in POSITIONS:
            positions.append(m.time_boot_ms)

    gcs.message_hooks.append(hook)
    try:
        assert gcs.wait_heartbeat(timeout=10) is not None
        assert command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        ack = command(gcs, *GUIDED_CMD)
        assert ack.result == mavlink.MAV_RESULT_FAILED
        text = wait(gcs, "STATUSTEXT", lambda m: "GUIDED" in m.text)
        assert text.text == REFUSAL and text.severity == mavlink.MAV_SEVERITY_WARNING
        assert clock[0] < 8000
        while clock[0] < 9500:
            wait(gcs, "ATTITUDE")
        assert positions and min(positions) >= 8000, positions
        assert min(positions) <= 8300  # ... and they start with the estimate
        assert command(gcs, *GUIDED_CMD).result == mavlink.MAV_RESULT_ACCEPTED
    finally:
        stop(proc)
        gcs.close()


# --- 2. waypoint legs from rest, and position + velocity targets -------------------------------

def test_ramp_of_one_leg():
    assert ramp_step(0.0, 0.6, 2.0, 1.0) == pytest.approx((0.3, 0.6))
    assert ramp_step(1.8, 0.6, 2.0, 1.0) == pytest.approx(((1.9 / 3) + 4 / 3, 2.0))
    assert ramp_step(2.0, 0.6, 2.0, 1.0) == (2.0, 2.0)
    assert ramp_step(0.0, 0.0, 2.0, 1.0) == (2.0, 2.0)
    sim = guided_sim(wp_accel=0.6, setpoint_loss_timeout=100.0)
    sim.autopilot.set_position_target(1, POSITION_ONLY, np.array([100.0, 0.0, 0.0]),
                                      np.zeros(3), 0.0)
    xs = []
    for k in range(6):  # one target, no new leg: 0.3, 0.9, 1.5, 1.97, 2, 2 m per step
        sim.begin_step(float(k))
        xs.append(float(sim.motion.position[0]))
    np.testing.assert_allclose(np.diff([0.0, *xs]), [0.3, 0.9, 1.5, 1.9 / 3 + 4 / 3, 2.0, 2.0])


@pytest.mark.parametrize("mask, accel, speed", [(POSITION_ONLY, ARDUSUB_WP_ACCEL, 0.3),
                                               (POSITION_ONLY, 0.0, 2.0)])
def test_targets_2m_ahead_at_1hz(mask, accel, speed):
    """ArduSub crawls at ~0.3 m/s on position-only targets 2 m ahead once a second (each
    restarts the leg from rest); with SIM_WP_ACCEL = 0 the vehicle flies them at full speed as
    before."""
    sim = guided_sim(wp_accel=accel)
    steps = 30
    for k in range(steps):
        here = sim.motion.position
        ahead, v = (here + [2.0, 0.0, 0.0], np.zeros(3)) if mask == POSITION_ONLY else \
            (here, np.array([2.0, 0.0, 0.0]))
        assert sim.autopilot.set_position_target(1, mask, ahead, v, k) == ""
        sim.begin_step(float(k))
    sim.begin_step(float(steps))
    assert sim.summary()["distance_m"] / steps == pytest.approx(speed, rel=1e-9)


def test_a_posvel_target_keeps_moving_after_the_message():
    sim = guided_sim(wp_accel=0.0)
    sim.autopilot.set_position_target(1, POSITION_VELOCITY, np.array([0.0, 0.0, 10.0]),
                                      np.array([1.0, 0.0, 0.0]), 0.0)
    assert sim.autopilot.guidance(3.0, np.zeros(3)).target.tolist() == [3.0, 0.0, 10.0]
    assert sim.autopilot.guidance(3.0, np.zeros(3)).leg is None
    sim.autopilot.set_position_target(1, POSITION_ONLY, np.array([0.0, 0.0, 10.0]),
                                      np.zeros(3), 0.0)
    assert sim.autopilot.guidance(3.0, np.zeros(3)).leg == sim.autopilot.legs == 1


# --- 3./4. the sensors' own link, delays, forwarding --------------------------------------------

def test_link_delays_have_their_own_stream_and_reorder():
    a = [g.random(4).tolist() for g in rng_streams(5)]
    assert a == [np.random.default_rng(s).random(4).tolist()
                 for s in np.random.SeedSequence(5).spawn(3)]  # the three streams unchanged
    assert link_rng(5).random(4).tolist() not in a
    line = DelayLine(np.random.default_rng(0))
    assert not line.holding
    line.configure(0.5, 0.0)
    assert line.push(b"a", 1.0) == 1.5 and line.due(1.49) == [] and line.due(1.5) == [b"a"]
    line.configure(0.0, 1.0)
    dues = {line.push(bytes([i]), 0.0): bytes([i]) for i in range(20)}
    assert all(0.0 <= d < 1.0 for d in dues)
    assert line.due(1.0) == [dues[d] for d in sorted(dues)] != [bytes([i]) for i in range(20)]


class _Msg:
    def __init__(self, kind: str, msg_id: int, src: tuple[int, int], target=None) -> None:
        self.kind, self.msg_id, self.src = kind, msg_id, src
        if target is not None:
            self.target_system, self.target_component = target

    def get_type(self) -> str:
        return self.kind

    def get_msgId(self) -> int:  # noqa: N802 - pymavlink's name
        return self.msg_id

    def get_srcSystem(self) -> int:  # noqa: N802
        return self.src[0]

    def get_srcComponent(self) -> int:  # noqa: N802
        return self.src[1]


def test_router_rules():
    r = Router(1, 1, 3)
    hb = mavlink.MAVLINK_MSG_ID_HEARTBEAT
    assert r.forward(_Msg("HEARTBEAT", hb, (255, 190)), 0) == [1, 2]
    assert r.forward(_Msg("HEARTBEAT", hb, (1, 191)), 1) == [0, 2]
    assert r.forward(_Msg("HEARTBEAT", hb, (1, 191)), 2) == [0]  # heard on 1 and 2 already
    text = mavlink.MAVLINK_MSG_ID_STATUSTEXT
    assert r.forward(_Msg("STATUSTEXT", text, (255, 190)), 0) == [1, 2]  # where anyone is
    cmd = mavlink.MAVLINK_MSG_ID_COMMAND_LONG
    assert r.forward(_Msg("COMMAND_LONG", cmd, (255, 190), (1, 1)), 0) == []  # for us
    assert r.forward(_Msg("COMMAND_LONG", cmd, (255, 190), (1, 191)), 0) == [1, 2]
    assert r.forward(_Msg("COMMAND_LONG", cmd, (1, 191), (255, 0)), 1) == [0]
    assert r.forward(_Msg("COMMAND_LONG", cmd, (255, 190), (7, 1)), 0) == []  # never heard
    for msg_id in range(44000, 44005):
        assert msg_id not in ARDUSUB_MESSAGES
        assert r.forward(_Msg("AUV", msg_id, (255, 190), (1, 158)), 0) == []
    assert {hb, text, cmd} <= ARDUSUB_MESSAGES


Received = list[tuple[float, int, object]]


def collect(conns, seconds: float) -> Received:
    """(wall time, index of the conn, message) of everything received within ``seconds``."""
    out: Received = []
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        select.select([c.fd for c in conns], [], [], min(left, 0.01))
        for i, c in enumerate(conns):
            while (m := c.recv_msg()) is not None:
                if m.get_type() != "BAD_DATA":
                    out.append((time.monotonic(), i, m))
    return out


@pytest.fixture
def two_links() -> Iterator:
    """``start(*args)`` runs the vehicle with ``--connect`` to a GCS (255/190, link 0) and
    ``--sensor-connect`` to a companion-like peer (1/191, link 1) and returns the two conns,
    after a heartbeat on each (so each peer knows where to answer) unless ``ready`` is False."""
    procs: list[subprocess.Popen] = []
    conns: list = []

    def start(*args: str, ready: bool = True) -> tuple:
        ports = free_udp_port(), free_udp_port()
        conns[:] = [connect(f"udpin:127.0.0.1:{ports[0]}", source_system=255, source_component=190),
                    connect(f"udpin:127.0.0.1:{ports[1]}", source_system=1, source_component=191)]
        procs.append(spawn_vehicle("--connect", f"udpout:127.0.0.1:{ports[0]}",
                                   "--sensor-connect", f"udpout:127.0.0.1:{ports[1]}", *args))
        for c in conns if ready else ():
            wait(c, "HEARTBEAT")
        return tuple(conns)

    try:
        yield start
    finally:
        for p in procs:
            stop(p)
        for c in conns:
            c.close()


def _of(got: Received, link: int, kind: str | None = None, src: tuple | None = None) -> list:
    return [m for _, i, m in got if i == link and (kind is None or m.get_type() == kind)
            and (src is None or (m.get_srcSystem(), m.get_srcComponent()) == src)]


def test_sensor_frames_only_on_the_sensor_link_with_its_latency(two_links):
    gcs, peer = two_links("--speedup", "10", "--param", "SIM_SNS_LAT=2",
                          "--param", "SIM_POS_DROP_P=0")
    collect([gcs, peer], 0.3)  # what was sent before (read late, it would time nothing)
    got = collect([gcs, peer], 3.0)
    assert not [m for m in _of(got, 0) if m.get_type().startswith("AUV_")]
    assert not _of(got, 0, src=(1, 158)) and not _of(got, 1, src=(1, 1))
    assert _of(got, 1, "HEARTBEAT", (1, 158))
    assert [m for m in _of(got, 1) if m.get_type().startswith("AUV_SONAR_CONTACT")]
    sent = {m.time_boot_ms: w for w, i, m in got if i == 0 and m.get_type() == "LOCAL_POSITION_NED"}
    delays = [w - sent[m.time_boot_ms] for w, i, m in got
              if i == 1 and m.get_type() == "AUV_SONAR_SCAN" and m.time_boot_ms in sent]
    assert len(delays) >= 15
    assert 0.2 - 0.02 <= min(delays) and max(delays) <= 0.2 + 0.06, delays  # 2 s at x10
    # camera requests are taken from the sensor link only
    peer.mav.auv_camera_request_send(0, 1, 158, 7, 300.0, 300.0, 300.0)
    gcs.mav.auv_camera_request_send(0, 1, 158, 8, 300.0, 300.0, 300.0)
    got = collect([gcs, peer], 1.0)
    assert [m.request_id for m in _of(got, 1, "AUV_CAMERA_VERDICT")] == [7]
    assert not _of(got, 0, "AUV_CAMERA_VERDICT")


def test_sensor_jitter_spreads_the_delays(two_links):
    gcs, peer = two_links("--speedup", "10", "--param", "SIM_SNS_LAT=1",
                          "--param", "SIM_SNS_JIT=2", "--param", "SIM_POS_DROP_P=0")
    collect([gcs, peer], 0.4)
    got = collect([gcs, peer], 3.0)
    sent = {m.time_boot_ms: w for w, i, m in got if i == 0 and m.get_type() == "LOCAL_POSITION_NED"}
    delays = [w - sent[m.time_boot_ms] for w, i, m in got
              if i == 1 and m.get_type() == "AUV_SONAR_SCAN" and m.time_boot_ms in sent]
    assert len(delays) >= 15
    assert 0.1 - 0.02 <= min(delays) and max(delays) <= 0.3 + 0.06, delays  # 1 + U(0, 2) s
    assert max(delays) - min(delays) > 0.08


def test_only_what_ardusub_can_decode_is_forwarded_between_the_links(two_links):
    gcs, peer = two_links("--speedup", "10")
    got: Received = []
    for _ in range(3):
        gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        gcs.mav.auv_step_done_send(0, 1, 1)
        gcs.mav.auv_camera_request_send(0, 1, 158, 9, 0.0, 0.0, 0.0)
        peer.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                                0, 0, 0)
        peer.mav.auv_step_done_send(0, 1, 1)
        peer.mav.auv_camera_request_send(0, 255, 190, 10, 0.0, 0.0, 0.0)
        got += collect([gcs, peer], 0.3)
    got += collect([gcs, peer], 0.5)
    from_gcs, from_peer = _of(got, 1, src=(255, 190)), _of(got, 0, src=(1, 191))
    assert from_gcs and from_peer  # the standard heartbeats cross, each way ...
    assert {m.get_type() for m in from_gcs + from_peer} == {"HEARTBEAT"}  # ... AUV_* never
    assert not _of(got, 0, "AUV_CAMERA_VERDICT") and not _of(got, 1, "AUV_CAMERA_VERDICT")


def test_lockstep_waits_for_the_answer_on_the_autopilot_link(two_links):
    gcs, peer = two_links("--lockstep", "--param", "SIM_SNS_LAT=0.4", ready=False)
    # the process starts (however long a loaded machine takes), then step 0
    wait(gcs, "LOCAL_POSITION_NED", lambda m: m.time_boot_ms == 0, timeout=30.0)
    pos = time.monotonic()
    got = collect([gcs, peer], 1.0)
    # the scan of step 0, and the same scan again while the vehicle waits for its answer
    scan = [(w, m) for w, i, m in got if i == 1 and m.get_type() == "AUV_SONAR_SCAN"]
    assert {m.time_boot_ms for _, m in scan} == {0}
    # wall s: the latency, never less (a loaded machine may add to it, not take from it)
    assert 0.34 <= scan[0][0] - pos <= 0.4 + 0.25
    peer.mav.auv_step_done_send(0, 1, 1)  # on the sensor link: not the step's answer
    assert {m.time_boot_ms for m in _of(collect([gcs, peer], 0.8), 1, "AUV_SONAR_SCAN")} <= {0}
    gcs.mav.auv_step_done_send(0, 1, 1)
    scans = _of(collect([gcs, peer], 1.0), 1, "AUV_SONAR_SCAN")
    assert {m.time_boot_ms for m in scans} - {0} == {1000}
