"""The companion's link layer without the vehicle: scan assembly, verdicts, the cache, and the
process's watchdog against a scripted vehicle over loopback."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from companion.dialect import connect, mavlink
from companion.link import MessageCache, ScanAssembler, verdict_from_msg
from companion.mission import load_mission
from companion.observations import ContactKind
from companion.process import Companion, CompanionOptions, matched_speed
from companion.strategies import STRATEGIES
from tests.test_sim_vehicle_mavlink import MISSION, free_udp_port


def _msg(m, system: int = 1, component: int = 158):
    """A message as if received from (system, component)."""
    m.pack(mavlink.MAVLink(None, srcSystem=system, srcComponent=component))
    return m


def _scan(scan_id: int, count: int, t: int = 1000):
    return _msg(mavlink.MAVLink_auv_sonar_scan_message(t, scan_id, 1.0, 2.0, 3.0, 100.0, 0.9, 0.1, count))


def _contact(scan_id: int, index: int, kind: int = mavlink.AUV_CONTACT_KIND_TARGET, t: int = 1000):
    return _msg(mavlink.MAVLink_auv_sonar_contact_message(t, scan_id, index, kind, 10.0 + index,
                                                          0.0, 5.0, 1.5, 0.0))


def test_scan_assembled_from_summary_and_contacts_in_index_order():
    a = ScanAssembler()
    assert a.add(_scan(0, 0)) and a.pending_time_ms is None  # no contacts: complete at once
    assert a.add(_scan(1, 2)) == [] and a.pending_time_ms == 1000
    assert a.add(_contact(1, 1, mavlink.AUV_CONTACT_KIND_OBSTACLE)) == []
    (done,) = a.add(_contact(1, 0))
    assert done.complete and done.scan_id == 1 and done.scan.time == 1.0
    assert done.scan.position.tolist() == [1.0, 2.0, 3.0] and done.scan.range == 100.0
    kinds = [c.kind for c in done.scan.contacts]
    assert kinds == [ContactKind.TARGET, ContactKind.OBSTACLE]
    assert done.scan.contacts[0].position.tolist() == [10.0, 0.0, 5.0]


def test_lost_contacts_and_scans_are_counted_and_never_reach_the_map():
    a = ScanAssembler()
    a.add(_scan(0, 3))
    a.add(_contact(0, 0))
    assert a.add(_scan(4, 0, t=2001))[0].scan_id == 4  # a newer summary no longer ends scan 0
    (late,) = a.expire(2001)  # its timeout (1000 ms of the sonar's time) does
    assert not late.complete and late.scan is None and late.lost_contacts == 2
    assert a.lost_contacts == 2 and a.lost_scans == 3  # ids 1, 2, 3 never came
    a.add(_contact(4, 0, t=2000))  # scan 4 announced no contacts
    assert a.orphans == 1


def test_verdicts():
    def v(result):
        return verdict_from_msg(_msg(mavlink.MAVLink_auv_camera_verdict_message(
            5000, 1, result, 1.0, 2.0, 3.0, 4.0)))
    assert v(mavlink.AUV_CAMERA_RESULT_CONFIRMED).confirmed
    nothing = v(mavlink.AUV_CAMERA_RESULT_NOTHING)
    assert not nothing.confirmed and nothing.time == 5.0 and nothing.position.tolist() == [1, 2, 3]
    assert v(mavlink.AUV_CAMERA_RESULT_OUT_OF_RANGE) is None


def test_cache_stamps_untimed_messages_with_the_latest_vehicle_time():
    c = MessageCache(system=1)
    c.update(_msg(mavlink.MAVLink_attitude_message(2500, 0, 0, 0, 0, 0, 0), component=1))
    c.update(_msg(mavlink.MAVLink_heartbeat_message(12, 3, 0, 4, 4, 3), component=1))
    c.update(_msg(mavlink.MAVLink_attitude_message(9999, 0, 0, 0, 0, 0, 0), system=2))
    assert c.now == 2.5 and c.latest("HEARTBEAT").time_ms == 2500
    c.update(_msg(mavlink.MAVLink_attitude_message(4000, 0, 0, 0, 0, 0, 0), component=1))
    assert c.age("HEARTBEAT") == 1.5 and c.latest("ATTITUDE").time_ms == 4000
    assert c.latest("SYS_STATUS") is None and c.age("SYS_STATUS") is None


#: wall s per 0.25 s tick of the scripted vehicle (~6x real time): slow enough that the
#: companion's engagement (mode, arm and parameter handshakes) ends well before the scan gap
TICK_WALL = 0.04


class ScriptedVehicle(threading.Thread):
    """Autopilot + sonar on one socket: ACKs every command, answers a read of WPNAV_SPEED as
    ArduPilot does, positions at 4 Hz of its own clock (paced by :data:`TICK_WALL`), scans at
    whole seconds except during ``gap`` (s); records what the companion sends."""

    def __init__(self, port: int, gap: tuple[float, float], end: float) -> None:
        super().__init__(daemon=True)
        self.conn = connect(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        self.sensor = mavlink.MAVLink(self.conn, srcSystem=1, srcComponent=158)
        self.gap, self.end = gap, end
        self.got: list = []
        self.armed = threading.Event()
        self.stop = threading.Event()

    def _receive(self, t: float) -> None:
        while (m := self.conn.recv_msg()) is not None:
            self.got.append((t, m))
            if m.get_type() == "COMMAND_LONG":
                self.conn.mav.command_ack_send(m.command, mavlink.MAV_RESULT_ACCEPTED, 0, 0, 1, 191)
                if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                    self.armed.set()
            elif m.get_type() == "PARAM_REQUEST_READ" and m.param_id == "WPNAV_SPEED":
                self.conn.mav.param_value_send(b"WPNAV_SPEED", 200.0,
                                               mavlink.MAV_PARAM_TYPE_REAL32, 1, 0)

    def run(self) -> None:
        mav, t = self.conn.mav, 0.0
        while not self.armed.is_set() and not self.stop.is_set():
            mav.heartbeat_send(mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 19, 3)
            time.sleep(0.05)
            self._receive(0.0)
        while t <= self.end and not self.stop.is_set():
            ms, p = int(t * 1000), (2.0 * t, 0.0, 10.0)
            if t % 1.0 == 0:
                mav.heartbeat_send(mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                   mavlink.MAV_MODE_FLAG_SAFETY_ARMED | 1, 4, 4)
            mav.local_position_ned_send(ms, *p, 2.0, 0.0, 0.0)
            if t % 1.0 == 0 and not self.gap[0] <= t < self.gap[1]:
                self.sensor.auv_sonar_scan_send(ms, int(t), *p, 100.0, 0.9, 0.1, 0)
            time.sleep(TICK_WALL)
            self._receive(t)
            t += 0.25


def flown(comp: Companion, vehicle: ScriptedVehicle):
    """``comp``'s result against ``vehicle`` (started here, stopped whatever happens)."""
    vehicle.start()
    try:
        return comp.run()
    finally:
        vehicle.stop.set()
        vehicle.join(5)


def test_watchdog_holds_at_the_estimate_when_scans_stop_and_resumes():
    port = free_udp_port()
    cfg = load_mission(MISSION)
    comp = Companion(cfg, CompanionOptions(connect=f"udpin:127.0.0.1:{port}", max_steps=6,
                                           watchdog=2.0, timeout=5.0, link_timeout=5.0))
    vehicle = ScriptedVehicle(port, gap=(3.0, 8.0), end=12.0)
    res = flown(comp, vehicle)
    assert res.steps == 6 and res.watchdog_trips == 1
    texts = [m.text for _, m in vehicle.got if m.get_type() == "STATUSTEXT"]
    assert any("no scan" in t and "holding" in t for t in texts)
    assert any("search resumed" in t for t in texts)
    holds = [(t, m) for t, m in vehicle.got if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
             and 4.0 < m.time_boot_ms / 1000.0 < 8.0]
    assert holds, "no hold setpoint during the gap"
    for _, m in holds:  # the estimate at the time it was sent: the vehicle's track (x = 2 t)
        assert m.type_mask == 0x0DF8 and m.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
        assert [m.x, m.y, m.z] == pytest.approx([2.0 * m.time_boot_ms / 1000.0, 0.0, 10.0],
                                                abs=0.05)
    beats = [m for _, m in vehicle.got if m.get_type() == "HEARTBEAT"]
    assert beats and all(m.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
                         and m.autopilot == mavlink.MAV_AUTOPILOT_INVALID for m in beats)
    assert len(beats) >= 5  # ~1 Hz of vehicle time while the clock ran
    assert np.isfinite(res.path_length)


def test_the_search_is_set_up_before_the_vehicle_is_engaged(monkeypatch):
    """The strategy's set-up (seconds for the tour's layout on a first mission) is done before
    the vehicle is put in GUIDED and armed: an engaged vehicle never waits through it unread."""
    engaged_at_setup: list[bool] = []
    port = free_udp_port()
    comp = Companion(load_mission(MISSION), CompanionOptions(connect=f"udpin:127.0.0.1:{port}",
                                                             max_steps=2, timeout=5.0))

    class Watched(STRATEGIES["tour"]):  # type: ignore[misc,valid-type]
        def __init__(self, cfg) -> None:
            engaged_at_setup.append(comp.backend.ever_engaged)
            super().__init__(cfg)

    monkeypatch.setitem(STRATEGIES, "tour", Watched)
    res = flown(comp, ScriptedVehicle(port, gap=(0.0, 0.0), end=6.0))
    assert res.steps == 2 and engaged_at_setup == [False]
    assert isinstance(comp.searcher, Watched)


def test_long_statustext_goes_in_chunks_and_comes_back_whole():
    from companion.dialect import mavlink as M
    from companion.link.statustext import STATUSTEXT_LEN, StatusTextAssembler, send_statustext

    sent: list = []
    enc = M.MAVLink(None, srcSystem=1, srcComponent=191)
    enc.statustext_send = lambda sev, text, id=0, chunk_seq=0: sent.append(  # noqa: A006
        M.MAVLink_statustext_message(sev, text, id, chunk_seq))
    for text in ("short", "x" * 120, "y" * 100):
        sent.clear()
        send_statustext(enc, M.MAV_SEVERITY_INFO, text)
        assert all(len(m.text) <= STATUSTEXT_LEN for m in sent)
        for m in sent:
            m._header = M.MAVLink_header(m.id, srcSystem=1, srcComponent=191)
        asm = StatusTextAssembler()
        out = [t for t in (asm.add(m) for m in sent) if t is not None]
        assert out == [text]


def test_the_planned_speed_follows_what_the_vehicle_can_fly():
    cfg = load_mission(MISSION)
    assert matched_speed(cfg, 1.0).planner.speed == 1.0 and matched_speed(cfg, 1.0).step_length == 1.0
    assert matched_speed(cfg, None) is cfg and matched_speed(cfg, 0.0) is cfg
    assert matched_speed(cfg, 3.0).planner.speed == cfg.planner.speed  # the mission's is the cap


def test_a_late_duplicate_is_not_a_reboot_three_old_messages_in_a_row_are():
    """Over a lossy link a message can come seconds of vehicle time late (in lockstep the
    vehicle's clock runs far faster than the wall clock that delays it)."""
    from companion.executive import MavlinkBackend

    port = free_udp_port()
    backend = MavlinkBackend(load_mission(MISSION), CompanionOptions(connect=f"udpin:127.0.0.1:{port}"))
    vehicle = connect(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    try:
        def send(t_ms: int) -> None:
            vehicle.mav.local_position_ned_send(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            time.sleep(0.02)
            backend.link.pump(0.05)

        vehicle.mav.heartbeat_send(mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                   0, 19, 3)
        time.sleep(0.02)
        backend.link.pump(0.05)
        assert backend.sysid == 1
        for t in (70000, 70250, 64000, 63000, 70500):  # two messages 6-7 s late (reordered)
            send(t)
        assert backend.reboots == 0
        for t in (0, 250, 500):  # the clock starts again
            send(t)
        assert backend.reboots == 1
    finally:
        backend.close()
        vehicle.close()


def _datagrams(sock) -> list[bytes]:
    """Every datagram waiting on the non-blocking socket ``sock``."""
    out = []
    while True:
        try:
            out.append(sock.recv(65535))
        except BlockingIOError:
            return out


def test_corked_output_is_held_until_flushed_then_goes_as_one_datagram():
    import socket

    from companion.link.transport import BURST_BYTES, Transport

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer:
        peer.bind(("127.0.0.1", 0))
        peer.setblocking(False)
        t = Transport(f"udpout:127.0.0.1:{peer.getsockname()[1]}", system=1, component=191)
        try:
            t.mav.heartbeat_send(18, 8, 0, 0, 4)
            time.sleep(0.05)
            assert len(_datagrams(peer)) == 1  # not corked: at once
            t.cork()
            for i in range(3):
                t.mav.named_value_float_send(i, b"AUV_COV", 0.5)
            time.sleep(0.05)
            assert _datagrams(peer) == []
            t.flush()
            time.sleep(0.05)
            got = _datagrams(peer)
            assert len(got) == 1
            msgs = mavlink.MAVLink(None).parse_buffer(got[0])
            assert [m.time_boot_ms for m in msgs] == [0, 1, 2] and t.sent == 4
            t.cork()  # more than a datagram's worth: split at BURST_BYTES, nothing lost
            for i in range(100):
                t.mav.named_value_float_send(i, b"AUV_COV", 0.5)
            t.pump(0.0)  # a pump writes what is held, like a flush
            time.sleep(0.05)
            got = _datagrams(peer)
            assert len(got) > 1 and all(len(d) <= BURST_BYTES for d in got)
            msgs = mavlink.MAVLink(None).parse_buffer(b"".join(got))
            assert [m.time_boot_ms for m in msgs] == list(range(100))
        finally:
            t.close()
