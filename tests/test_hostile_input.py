"""Hostile input: every message that once ended a mission, and each check that stops one.

The companion's backend and the vehicle's nodes are the real ones; messages are encoded by
pymavlink and decoded off the bytes as a receiver decodes them, then handed to the same
handlers the link hands them to. A dropped message is counted under ``KIND:reason`` and changes
nothing else. The forged lockstep answer is sent to a running ``python -m sim_vehicle``.
"""

from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from companion.dialect import connect, mavlink
from companion.executive import CompanionOptions, MavlinkBackend
from companion.link import Commands, LinkTimeout, MessageCache, Transport
from companion.link.cache import NO_CLOCK, REBOOT
from companion.link.statustext import MAX_PARTIAL, Rejections, StatusTextAssembler
from companion.mission import load_mission
from harness.links import free_udp_port
from sim_vehicle.mavlink.guard import LockstepGate
from sim_vehicle.mavlink.modes import SubMode
from sim_vehicle.mavlink.nodes import SensorNode, VehicleNode
from sim_vehicle.mavlink.runner import PositionReports
from sim_vehicle.mavlink.sensors import SensorSuite
from sim_vehicle.mavlink.simulation import Simulation
from sim_vehicle.world import load_world
from tests.test_sim_vehicle_mavlink import spawn_vehicle, stop, wait

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "small.mission.toml"
WORLD = ROOT / "missions" / "small.world.toml"
AP, SONAR, US = (1, 1), (1, 158), (1, 191)
BIG = 0xFFFFFFFF
M = mavlink


def wire(msg: Any, src: tuple[int, int]) -> Any:
    """``msg`` sent by ``src``, as a receiver decodes it off the bytes."""
    buf = bytes(msg.pack(M.MAVLink(None, srcSystem=src[0], srcComponent=src[1])))
    return M.MAVLink(None).parse_char(buf)


# --- the companion ------------------------------------------------------------------------

def feed(b: MavlinkBackend, msg: Any, src: tuple[int, int]) -> None:
    """Hand one message to the backend as its transport does."""
    m = wire(msg, src)
    for listener in b.link.listeners:
        listener(m)


def position(t: int, x: float = 10.0) -> Any:
    return M.MAVLink_local_position_ned_message(t, x, 10.0, 10.0, 0.0, 0.0, 0.0)


def scan(t: int, sid: int, count: int = 0, x: float = 10.0, rng: float = 100.0) -> Any:
    return M.MAVLink_auv_sonar_scan_message(t, sid, x, 10.0, 10.0, rng, 0.9, 0.1, count)


def contact(t: int, sid: int, index: int, x: float = 50.0) -> Any:
    return M.MAVLink_auv_sonar_contact_message(t, sid, index, M.AUV_CONTACT_KIND_TARGET, x, 50.0,
                                               50.0, 2.0, 0.0)


def heartbeat(kind: int = M.MAV_TYPE_SUBMARINE, mode: int = 4, armed: bool = True) -> Any:
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return M.MAVLink_heartbeat_message(kind, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode, 4, 3)


def state(b: MavlinkBackend) -> tuple:
    """Everything a vehicle message may change in the backend, but its rejection counters."""
    a, f = b.assembler, b.filter
    return (b.sysid, b.cache.now_ms, f.time, f.accepted, f.rejected, f.position.tolist(),
            len(b.scans), a.lost_scans, a.lost_contacts, a.duplicates, a.late_contacts,
            a.pending_time_ms, b.guided, b.position_ready, b.verdict, b.reboots, b.lost_vehicle,
            b._looking)


def adopted_backend(lockstep: bool = False) -> MavlinkBackend:
    """A backend that has adopted vehicle 1 and believes its clock (at 5 s)."""
    b = MavlinkBackend(load_mission(MISSION), CompanionOptions(
        connect=f"udpin:127.0.0.1:{free_udp_port()}", lockstep=lockstep))
    feed(b, heartbeat(), AP)
    for t in (4500, 4750, 5000):
        feed(b, position(t), AP)
    assert b.sysid == 1 and b.cache.now_ms == 5000 and not b.rejections.counts
    return b


@pytest.fixture
def backend():
    b = adopted_backend()
    yield b
    b.close()


def dropped(b: MavlinkBackend, msg: Any, src: tuple[int, int], reason: str) -> None:
    """``msg`` is dropped for ``reason`` and changes nothing else."""
    before, n = state(b), b.rejections.counts[reason]
    feed(b, msg, src)
    assert b.rejections.counts[reason] == n + 1, b.rejections.as_dict()
    assert state(b) == before


def test_a_scan_with_a_nan_pose_or_an_infinite_range_is_dropped_and_the_next_one_used(backend):
    dropped(backend, scan(5000, 1, x=math.nan), SONAR, "AUV_SONAR_SCAN:not_finite")
    dropped(backend, scan(5000, 1, rng=math.inf), SONAR, "AUV_SONAR_SCAN:not_finite")
    dropped(backend, scan(5000, 1, rng=5000.0), SONAR, "AUV_SONAR_SCAN:bad_range")
    dropped(backend, scan(5000, 1, x=1e6), SONAR, "AUV_SONAR_SCAN:out_of_area")
    dropped(backend, scan(5000, 1, count=60000), SONAR, "AUV_SONAR_SCAN:too_many_contacts")
    feed(backend, scan(5000, 1), SONAR)
    (done,) = backend.scans
    assert done.complete and done.scan.position.tolist() == [10.0, 10.0, 10.0]


def test_a_contact_with_a_nan_position_is_dropped_and_the_scan_completes_with_the_real_one(
        backend):
    feed(backend, scan(5000, 1, count=1), SONAR)
    dropped(backend, contact(5000, 1, 0, x=math.nan), SONAR, "AUV_SONAR_CONTACT:not_finite")
    bad_size = M.MAVLink_auv_sonar_contact_message(5000, 1, 0, M.AUV_CONTACT_KIND_OBSTACLE, 50.0,
                                                   50.0, 50.0, 2.0, 1e6)
    dropped(backend, bad_size, SONAR, "AUV_SONAR_CONTACT:bad_size")  # a huge obstacle
    feed(backend, contact(5000, 1, 0), SONAR)
    (done,) = backend.scans
    assert done.complete and done.scan.contacts[0].position.tolist() == [50.0, 50.0, 50.0]


def test_contacts_that_belong_to_no_scan_are_dropped(backend):
    feed(backend, scan(5000, 1, count=2), SONAR)
    feed(backend, contact(5000, 1, 2), SONAR)  # index past the count
    feed(backend, contact(4000, 1, 0), SONAR)  # stamped apart from its scan
    feed(backend, contact(5000, 1 + 1000, 0), SONAR)  # a scan id far ahead of any sent
    r = backend.rejections.counts
    assert (r["AUV_SONAR_CONTACT:bad_index"], r["AUV_SONAR_CONTACT:time_mismatch"],
            r["AUV_SONAR_CONTACT:unknown_scan"]) == (1, 1, 1)
    assert not backend.scans and backend.assembler._early_count == 0
    feed(backend, contact(5000, 1, 0), SONAR)
    feed(backend, contact(5000, 1, 1), SONAR)
    assert backend.scans[0].complete


def test_a_contact_or_verdict_refused_for_its_content_does_not_move_the_clock(backend):
    """A refused message changes nothing, its stamp included: content is judged before the
    stamp reaches the clock (found by the fuzz: a contact of no scan it could belong to moved
    the clock forwards, where it then refused the vehicle's own next messages)."""
    feed(backend, scan(5000, 1, count=1), SONAR)
    dropped(backend, contact(5400, 1, 0), SONAR, "AUV_SONAR_CONTACT:time_mismatch")
    dropped(backend, contact(5400, 1, 3), SONAR, "AUV_SONAR_CONTACT:time_mismatch")
    dropped(backend, contact(5400, 1 + 1000, 0), SONAR, "AUV_SONAR_CONTACT:unknown_scan")
    verdict = M.MAVLink_auv_camera_verdict_message(5400, 7, M.AUV_CAMERA_RESULT_CONFIRMED, 50.0,
                                                   50.0, 50.0, 1.0)
    dropped(backend, verdict, SONAR, "AUV_CAMERA_VERDICT:not_requested")
    assert backend.cache.now_ms == 5000
    feed(backend, contact(5000, 1, 0), SONAR)
    assert backend.scans[0].complete


def test_a_position_stamped_2_32_minus_1_does_not_stop_the_clock(backend):
    """It made the companion hold 2,065 times: everything after it looked stale."""
    dropped(backend, position(BIG), AP, "LOCAL_POSITION_NED:time_future")
    backend.guided, backend.started_ms = True, 5000
    feed(backend, position(5250), AP)
    assert backend.cache.now_ms == 5250 and backend._stale(3.0) is None
    for _ in range(5):  # replayed: the same stamp again and again is not a clock
        dropped(backend, position(BIG), AP, "LOCAL_POSITION_NED:time_future")


def test_a_clock_that_ran_on_while_the_link_was_down_is_followed(backend):
    """The guard against a bogus stamp must not lock a real vehicle out for ever."""
    for t in (60000, 60250):
        feed(backend, position(t), AP)
    assert backend.cache.now_ms == 5000
    feed(backend, position(60500), AP)  # three in a row, advancing: the vehicle's clock
    assert backend.cache.now_ms == 60500 and backend.filter.time == 60.5
    feed(backend, position(60750), AP)
    assert backend.filter.time == 60.75


def test_positions_going_back_or_from_the_sonar_are_dropped(backend):
    dropped(backend, position(4900), AP, "LOCAL_POSITION_NED:time_backwards")
    dropped(backend, position(5100), SONAR, "LOCAL_POSITION_NED:wrong_source")
    dropped(backend, scan(5000, 1), AP, "AUV_SONAR_SCAN:wrong_source")
    bad = M.MAVLink_local_position_ned_message(5100, 10.0, 10.0, 10.0, math.inf, 0.0, 0.0)
    dropped(backend, bad, AP, "LOCAL_POSITION_NED:not_finite")
    att = M.MAVLink_attitude_message(5100, 0.0, 0.0, math.nan, 0.0, 0.0, 0.0)
    dropped(backend, att, AP, "ATTITUDE:not_finite")


def test_a_wrong_first_clock_is_taken_over_by_the_vehicles_own():
    b = MavlinkBackend(load_mission(MISSION),
                       CompanionOptions(connect=f"udpin:127.0.0.1:{free_udp_port()}"))
    try:
        feed(b, heartbeat(), AP)
        feed(b, position(3_000_000_000), AP)  # a forged stamp heard first
        for t in (0, 250, 500):
            feed(b, position(t), AP)
        assert b.cache.now_ms == 500 and b.reboots == 0  # taken over, not a reboot
        feed(b, scan(500, 0), SONAR)
        assert b.scans
    finally:
        b.close()


def test_before_any_clock_one_sonar_stamp_is_not_believed_the_same_scan_three_times_is():
    """A companion that starts after a lockstep vehicle hears only the step's scan, again."""
    c = MessageCache()
    assert c.admit("158:AUV_SONAR_SCAN", 3_000_000_000) == NO_CLOCK  # a forged one first
    assert [c.admit("158:AUV_SONAR_SCAN", 7000) for _ in range(3)] == [NO_CLOCK, NO_CLOCK, None]
    c = MessageCache()
    assert c.admit("1:LOCAL_POSITION_NED", 0, boot_clock=True) is None


def test_before_any_clock_dropped_scans_are_counted_not_told(backend):
    b = MavlinkBackend(load_mission(MISSION),
                       CompanionOptions(connect=f"udpin:127.0.0.1:{free_udp_port()}"))
    told: list[str] = []
    b.rejections.tell = told.append
    try:
        feed(b, heartbeat(), AP)
        for _ in range(3):
            feed(b, scan(0, 0), SONAR)
        assert len(b.scans) == 1 and b.rejections.counts["AUV_SONAR_SCAN:no_clock_yet"] == 2
        assert not told
    finally:
        b.close()


def test_three_stamps_near_boot_in_a_row_are_a_reboot_one_or_two_are_not():
    c = MessageCache()
    for t in (100_000, 100_250, 100_500):
        assert c.admit("p", t, boot_clock=True) is None
        c.now_ms = t
    assert c.admit("p", 0, boot_clock=True) == "time_backwards"
    assert c.admit("p", 100_750, boot_clock=True) is None  # believed: the count starts again
    c.now_ms = 100_750
    assert [c.admit("p", t, boot_clock=True) for t in (0, 0, 250)] == \
        ["time_backwards", "time_backwards", REBOOT]


def test_stamps_a_few_seconds_late_near_boot_are_not_a_reboot():
    """In a mission's first minute, messages a jittery link delayed by up to 5 s of vehicle time
    (0.3 s of wall time at --speedup 10), three in a row, are late, not a reboot."""
    c = MessageCache()
    for t in (20_000, 20_250, 20_500):
        assert c.admit("p", t, boot_clock=True) is None
        c.now_ms = t
    assert [c.admit("p", t, boot_clock=True) for t in (17_000, 17_250, 17_500, 17_750)] == \
        ["time_backwards"] * 4
    assert c.admit("p", 20_750, boot_clock=True) is None
    c.now_ms = 20_750
    assert [c.admit("p", t, boot_clock=True) for t in (0, 250, 500)] == \
        ["time_backwards", "time_backwards", REBOOT]


def test_a_heartbeat_of_another_kind_of_vehicle_changes_nothing(backend):
    dropped(backend, heartbeat(kind=M.MAV_TYPE_QUADROTOR, mode=0, armed=False), AP,
            "HEARTBEAT:not_this_vehicle")


def test_only_a_submarine_is_adopted():
    b = MavlinkBackend(load_mission(MISSION),
                       CompanionOptions(connect=f"udpin:127.0.0.1:{free_udp_port()}"))
    try:
        feed(b, heartbeat(kind=M.MAV_TYPE_QUADROTOR), (7, 1))
        assert b.sysid == 0
        feed(b, heartbeat(), AP)
        assert b.sysid == 1
    finally:
        b.close()


def test_camera_verdicts_only_for_the_request_outstanding(backend):
    def verdict(rid: int, x: float = 50.0) -> Any:
        return M.MAVLink_auv_camera_verdict_message(5000, rid, M.AUV_CAMERA_RESULT_CONFIRMED, x,
                                                    50.0, 50.0, 1.0)
    dropped(backend, verdict(0), SONAR, "AUV_CAMERA_VERDICT:not_requested")
    backend.request_id, backend._looking = 1, True  # as request_camera leaves it
    dropped(backend, verdict(1, math.nan), SONAR, "AUV_CAMERA_VERDICT:not_finite")
    feed(backend, verdict(1), SONAR)
    assert backend.verdict is not None and backend.verdict.confirmed
    backend.verdict = None
    dropped(backend, verdict(1), SONAR, "AUV_CAMERA_VERDICT:not_requested")  # a duplicate


def test_rejections_are_told_once_per_interval_per_reason():
    now, told = [0.0], []
    r = Rejections("x", told.append, interval=10.0, clock=lambda: now[0])
    r.drop("A:bad", "first")
    r.drop("A:bad")
    r.drop("B:bad")
    assert told == ["x: dropped 1 A:bad (first)", "x: dropped 1 B:bad"]
    now[0] = 9.9
    r.flush()
    assert len(told) == 2
    now[0] = 10.0
    r.flush()
    assert told[2:] == ["x: dropped 1 A:bad"] and r.as_dict() == {"A:bad": 2, "B:bad": 1}


def test_a_rejection_goes_to_the_vehicle_and_the_log(backend, caplog):
    port = free_udp_port()
    peer = connect(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
    link = Transport(f"udpout:127.0.0.1:{port}", system=1, component=191)
    try:
        backend.cmd = Commands(link, target_system=1)
        with caplog.at_level(logging.WARNING):
            feed(backend, scan(5000, 1, x=math.nan), SONAR)
        text = wait(peer, "STATUSTEXT", timeout=2.0).text
        assert text.startswith("companion: dropped 1 AUV_SONAR_SCAN:not_finite")
        assert "AUV_SONAR_SCAN:not_finite" in caplog.text
    finally:
        link.close()
        peer.close()


def test_a_param_value_that_is_not_a_number_is_no_answer():
    port = free_udp_port()
    vehicle = connect(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
    link = Transport(f"udpout:127.0.0.1:{port}", system=1, component=191)
    try:
        link.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert vehicle.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0) is not None
        for _ in range(20):
            vehicle.mav.param_value_send(b"WPNAV_SPEED", math.nan, M.MAV_PARAM_TYPE_REAL32, 1, 0)
        with pytest.raises(LinkTimeout):
            Commands(link, target_system=1).param_get(name="WPNAV_SPEED", timeout=0.5)
    finally:
        link.close()
        vehicle.close()


def test_chunked_texts_that_never_end_do_not_fill_the_memory():
    asm = StatusTextAssembler()
    for i in range(1, 100):
        asm.add(wire(M.MAVLink_statustext_message(6, b"x" * 50, i, 0), AP))
    assert len(asm._parts) <= MAX_PARTIAL + 1


# --- the vehicle --------------------------------------------------------------------------

class Sent(list):
    """What a node sends, decoded."""

    def write(self, buf: bytes) -> None:
        self.append(M.MAVLink(None).parse_char(bytes(buf)))

    def of(self, kind: str) -> list:
        return [m for m in self if m.get_type() == kind]


@pytest.fixture
def vehicle():
    """The autopilot and sensor nodes of the small mission, what they send, in lockstep."""
    mission = load_mission(MISSION)
    sim = Simulation(mission, load_world(WORLD, mission.area), seed=0)
    out = Sent()
    node = VehicleNode(sim, M.MAVLink(out, srcSystem=1, srcComponent=1), (0.0, 0.0, 0.0),
                       lockstep=True)
    suite = SensorSuite(sim.truth, sim.area, sim.world, sim.rng_sonar)
    sensors = SensorNode(suite, M.MAVLink(out, srcSystem=1, srcComponent=158), sim.true_position,
                         node.rejections)
    return node, sensors, out


def command(cmd: int, *params: float) -> Any:
    p = (list(params) + [0.0] * 7)[:7]
    return M.MAVLink_command_long_message(1, 1, cmd, 0, *p)


def engage(node: VehicleNode) -> None:
    node.handle(wire(command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1), US), 0.0)
    node.handle(wire(command(M.MAV_CMD_DO_SET_MODE, 1, SubMode.GUIDED), US), 0.0)
    assert node.sim.autopilot.mode == SubMode.GUIDED and node.gate.partners == {US}


def setpoint(t: int, p=(50.0, 50.0, 50.0), v=None, target=(1, 1)) -> Any:
    mask = 0x0DF8 if v is None else 0x0DC0
    return M.MAVLink_set_position_target_local_ned_message(
        t, *target, M.MAV_FRAME_LOCAL_NED, mask, *p, *(v or (0.0, 0.0, 0.0)), *[0.0] * 5)


@pytest.mark.parametrize("cmd, params, reason", [
    (M.MAV_CMD_REQUEST_MESSAGE, (math.nan,), "param_not_finite"),
    (M.MAV_CMD_SET_MESSAGE_INTERVAL, (math.nan, 1e5), "param_not_finite"),
    (M.MAV_CMD_SET_MESSAGE_INTERVAL, (32.5, 1e5), "bad_message_id"),
    (M.MAV_CMD_DO_SET_MODE, (math.nan, 4), "param_not_finite"),
    (M.MAV_CMD_DO_SET_MODE, (1e9, 4), "bad_base_mode"),
    (M.MAV_CMD_COMPONENT_ARM_DISARM, (math.inf,), "param_not_finite"),
])
def test_a_command_with_a_bad_parameter_is_denied_and_changes_nothing(vehicle, cmd, params,
                                                                         reason):
    """REQUEST_MESSAGE / SET_MESSAGE_INTERVAL with param1 NaN killed the vehicle."""
    node, _, out = vehicle
    before = (dict(node.streams.intervals), node.sim.autopilot.mode, node.sim.autopilot.armed)
    node.handle(wire(command(cmd, *params), US), 0.0)
    (ack,) = out.of("COMMAND_ACK")
    assert ack.command == cmd and ack.result == M.MAV_RESULT_DENIED
    assert node.rejections.counts[f"COMMAND_LONG:{reason}"] == 1
    assert (dict(node.streams.intervals), node.sim.autopilot.mode, node.sim.autopilot.armed) == before


def test_a_camera_request_at_a_non_finite_position_gets_no_verdict(vehicle):
    """It killed the vehicle."""
    node, sensors, out = vehicle
    for q in ((math.nan, 0.0, 0.0), (0.0, math.inf, 0.0)):
        sensors.handle(wire(M.MAVLink_auv_camera_request_message(0, 1, 158, 3, *q), US), 1.0)
    sensors.handle(wire(M.MAVLink_auv_camera_request_message(9000, 1, 158, 4, 0, 0, 0), US), 1.0)
    assert node.rejections.counts["AUV_CAMERA_REQUEST:not_finite"] == 2
    assert node.rejections.counts["AUV_CAMERA_REQUEST:time_future"] == 1
    assert not out.of("AUV_CAMERA_VERDICT")
    sensors.handle(wire(M.MAVLink_auv_camera_request_message(0, 1, 158, 5, 0, 0, 0), US), 1.0)
    assert [v.request_id for v in out.of("AUV_CAMERA_VERDICT")] == [5]


def test_a_parameter_set_to_nan_keeps_its_value(vehicle):
    node, _, out = vehicle
    node.handle(wire(M.MAVLink_param_set_message(1, 1, b"SIM_SPEED", math.nan,
                                                 M.MAV_PARAM_TYPE_REAL32), US), 0.0)
    assert node.sim.params.get("SIM_SPEED") == 2.0
    assert [m.param_value for m in out.of("PARAM_VALUE")] == [2.0]
    assert node.rejections.counts["PARAM_SET:not_finite"] == 1


def test_setpoints_not_finite_too_fast_from_another_sender_or_mistimed_are_not_flown(vehicle):
    node, _, _ = vehicle
    engage(node)
    ap = node.sim.autopilot
    for msg, src, reason in [
        (setpoint(0, (math.nan, 0.0, 0.0)), US, "not_finite"),
        (setpoint(0, v=(1e6, 0.0, 0.0)), US, "too_fast"),
        (setpoint(0), (1, 190), "wrong_source"),
        (setpoint(BIG), US, "time_future"),  # spoofed, stamped far ahead
    ]:
        node.handle(wire(msg, src), 0.0)
        assert ap.setpoint is None and node.rejections.counts[
            f"SET_POSITION_TARGET_LOCAL_NED:{reason}"] == 1
        assert not node.gate.answered
    node.handle(wire(setpoint(0), US), 0.0)
    assert ap.setpoint.tolist() == [50.0, 50.0, 50.0]


def test_a_setpoint_older_than_the_last_one_is_not_flown(vehicle):
    node, _, _ = vehicle
    engage(node)
    node.handle(wire(setpoint(2000, (60.0, 60.0, 60.0)), US), 2.0)
    node.handle(wire(setpoint(1000, (70.0, 70.0, 70.0)), US), 2.0)
    assert node.sim.autopilot.setpoint.tolist() == [60.0, 60.0, 60.0]
    assert node.rejections.counts["SET_POSITION_TARGET_LOCAL_NED:time_backwards"] == 1


def test_once_engaged_commands_come_only_from_the_companion_or_a_ground_station(vehicle):
    node, _, out = vehicle
    engage(node)
    stranger, gcs = (42, 7), (255, 190)
    node.handle(wire(M.MAVLink_set_mode_message(1, 1, SubMode.STABILIZE), stranger), 1.0)
    node.handle(wire(command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0), stranger), 1.0)
    assert node.sim.autopilot.mode == SubMode.GUIDED and node.sim.autopilot.armed
    assert node.rejections.counts["SET_MODE:wrong_source"] == 1
    assert out.of("COMMAND_ACK")[-1].result == M.MAV_RESULT_DENIED
    node.handle(wire(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                 0, 3), gcs), 1.0)
    node.handle(wire(M.MAVLink_set_mode_message(1, 1, SubMode.STABILIZE), gcs), 1.0)
    assert node.sim.autopilot.mode == SubMode.STABILIZE  # the pilot takes over


def test_the_lockstep_gate_takes_only_the_steps_own_answer_from_the_engaged_companion():
    gate = LockstepGate((1, 1))
    gate.expect(0)
    assert gate.offer(0, (5, 5), (1, 1)) is None and gate.answered  # nobody engaged yet
    gate.engaged_by(US)
    gate.expect(1000)
    assert gate.offer(BIG, US, (1, 1)) == "time_future"  # released every step to come
    assert gate.offer(1000, (5, 5), (1, 1)) == "wrong_source"
    assert gate.offer(1000, US, (0, 0)) == "wrong_target"
    assert gate.offer(500, US, (1, 1)) == "not_this_step"
    assert gate.offer(0, US, (1, 1)) is None and not gate.answered  # the last answer again
    assert gate.offer(1000, US, (1, 1)) is None and gate.answered
    gate.expect(2000)
    assert gate.offer(0, US, (1, 1)) == "time_backwards"


def test_a_forged_lockstep_answer_does_not_release_a_running_vehicle(tmp_path):
    """Spoofed setpoints stamped far ahead answered every step to come: the vehicle ran free."""
    port = free_udp_port()
    gcs = connect(f"udpin:127.0.0.1:{port}", source_system=1, source_component=191)
    proc = spawn_vehicle("--connect", f"udpout:127.0.0.1:{port}", "--lockstep",
                         "--report", str(tmp_path / "v.json"))
    forger = M.MAVLink(gcs, srcSystem=9, srcComponent=9)
    try:
        s = wait(gcs, "AUV_SONAR_SCAN")
        gcs.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, SubMode.GUIDED, 0, 0, 0, 0, 0)
        assert wait(gcs, "COMMAND_ACK").result == M.MAV_RESULT_ACCEPTED
        gcs.mav.auv_step_done_send(s.time_boot_ms, 1, 1)
        s = wait(gcs, "AUV_SONAR_SCAN", lambda m: m.time_boot_ms == 1000)
        gcs.mav.set_position_target_local_ned_send(BIG, 1, 1, M.MAV_FRAME_LOCAL_NED, 0x0DF8,
                                                   50.0, 50.0, 50.0, *[0.0] * 8)
        gcs.mav.auv_step_done_send(BIG, 1, 1)
        forger.auv_step_done_send(1000, 1, 1)  # the right step, from one who did not engage
        again = [wait(gcs, "AUV_SONAR_SCAN").time_boot_ms for _ in range(4)]
        assert set(again) == {1000}  # still waiting for step 1000's answer
        gcs.mav.auv_step_done_send(1000, 1, 1)
        wait(gcs, "AUV_SONAR_SCAN", lambda m: m.time_boot_ms == 2000)
    finally:
        stop(proc)
        gcs.close()
    report = json.loads((tmp_path / "v.json").read_text())
    assert report["rejected"]["AUV_STEP_DONE:time_future"] >= 1
    assert report["rejected"]["AUV_STEP_DONE:wrong_source"] >= 1
    assert report["rejected"]["SET_POSITION_TARGET_LOCAL_NED:time_future"] >= 1


def test_the_sensors_only_component_believes_only_the_autopilots_finite_positions():
    r = Rejections("t")
    reports = PositionReports(r)
    assert reports.believe(wire(position(1000), AP))
    assert not reports.believe(wire(position(1250, math.nan), AP))
    assert not reports.believe(wire(position(BIG), AP))
    assert not reports.believe(wire(position(500), AP))
    assert reports.believe(wire(position(1250), AP))
    assert r.as_dict() == {"LOCAL_POSITION_NED:not_finite": 1, "LOCAL_POSITION_NED:time_backwards": 1,
                           "LOCAL_POSITION_NED:time_future": 1}
    assert np.isfinite(reports.clock.now_ms)


def test_a_stuck_lockstep_step_is_said_and_the_scan_assembly_resynced(monkeypatch):
    """The vehicle asks for a step again and again whose scan the assembly takes for one already
    seen: within LOCKSTEP_STUCK the companion says so and assembles the next resend afresh."""
    import companion.executive.mavlink as backend_module

    monkeypatch.setattr(backend_module, "LOCKSTEP_STUCK", 0.05)
    b = adopted_backend(lockstep=True)
    try:
        feed(b, scan(5000, 7), SONAR)
        assert len(b.scans) == 1
        b.scans.clear()  # its observation went missing: the step was never answered
        feed(b, scan(5000, 7), SONAR)  # the vehicle asks again: a duplicate to the assembly
        assert not b.scans and b.assembler.resyncs == 0
        time.sleep(0.1)
        feed(b, scan(5000, 7), SONAR)  # stuck: resynced (said), and this resend assembled afresh
        feed(b, scan(5000, 7), SONAR)
        assert b.assembler.resyncs == 1 and len(b.scans) == 1 and b.scans[0].time_ms == 5000
    finally:
        b.close()


def test_the_feed_forward_never_carries_the_target_out_of_the_area(backend):
    """A companion that dies leaves the vehicle flying along its last moving target until the
    setpoint-loss failsafe: that target must stay inside the area meanwhile."""
    from companion.executive.mavlink import FEED_FORWARD_HORIZON

    a = backend.cfg.area
    hi = np.asarray(a.origin, dtype=float) + np.asarray(a.size, dtype=float)
    near = hi - np.array([1.0, 50.0, 50.0])  # 1 m from the north face
    v = backend._inside(np.array([2.0, 2.0, -1.0]), near)
    assert (near + v * FEED_FORWARD_HORIZON)[0] == pytest.approx(hi[0])  # stops at the face
    assert v[1:] == pytest.approx([2.0, -1.0])  # the other axes keep their speed
    far = hi - 100.0
    assert backend._inside(np.array([2.0, -2.0, 0.5]), far) == pytest.approx([2.0, -2.0, 0.5])
