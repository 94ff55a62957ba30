"""The companion as a MAVLink router between several links (companion.link.Transport).

Three real pymavlink peers on three loopback UDP links — an autopilot (1, 1) on
link A, a sonar (1, 158) on link B, a ground station (255, 190) on link C —
and the companion's transport (1, 191) in the middle: broadcasts reach every
other link, addressed messages only the link of their target, nothing goes
back where it came from, and the companion hears what is for it.
"""

from __future__ import annotations

import time

import pytest

from companion.dialect import connect, mavlink
from companion.link import Transport
from companion.link.transport import split_url
from tests.test_sim_vehicle_mavlink import free_udp_port


def _collect(peer, seconds: float = 0.4) -> list:
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        m = peer.recv_match(blocking=True, timeout=0.05)
        if m is not None and m.get_type() != "BAD_DATA":
            out.append(m)
    return out


def _pump(t: Transport, seconds: float = 0.4) -> list:
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        out += t.pump(0.02)
    return out


@pytest.fixture
def network():
    ports = [free_udp_port() for _ in range(3)]
    t = Transport([f"udpin:127.0.0.1:{p}" for p in ports], system=1, component=191)
    peers = [connect(f"udpout:127.0.0.1:{ports[0]}", source_system=1, source_component=1),
             connect(f"udpout:127.0.0.1:{ports[1]}", source_system=1, source_component=158),
             connect(f"udpout:127.0.0.1:{ports[2]}", source_system=255, source_component=190)]
    try:
        # each peer introduces itself (a udpin link answers the address it last heard)
        for p, kind in zip(peers, (mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_TYPE_CAMERA,
                                   mavlink.MAV_TYPE_GCS), strict=True):
            p.mav.heartbeat_send(kind, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        heard = _pump(t)
        yield t, peers, heard
    finally:
        t.close()
        for p in peers:
            p.close()


def test_routes_are_learnt_and_broadcasts_reach_every_other_link(network):
    t, peers, heard = network
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in heard} == {(1, 1), (1, 158), (255, 190)}
    assert t.routes == {(1, 1): 0, (1, 158): 1, (255, 190): 2}
    for p in peers:
        _collect(p, 0.2)  # whatever of the introductions could be forwarded already
    before = t.forwarded
    for p in peers:
        p.mav.heartbeat_send(mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    _pump(t)
    autopilot, sonar, gcs = peers
    got = {name: _collect(p) for name, p in (("ap", autopilot), ("sonar", sonar), ("gcs", gcs))}
    sources = {k: sorted((m.get_srcSystem(), m.get_srcComponent()) for m in v
                         if m.get_type() == "HEARTBEAT") for k, v in got.items()}
    assert sources == {"ap": [(1, 158), (255, 190)], "sonar": [(1, 1), (255, 190)],
                       "gcs": [(1, 1), (1, 158)]}  # every other link, never back
    assert t.forwarded - before == 6


def test_addressed_messages_go_only_to_the_link_of_their_target(network):
    t, (autopilot, sonar, gcs), _ = network
    for p in (autopilot, sonar, gcs):
        _collect(p, 0.2)  # the introductions
    t.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    t.mav.auv_camera_request_send(5, 1, 158, 3, 1.0, 2.0, 3.0)
    t.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    kinds = {name: sorted(m.get_type() for m in _collect(p))
             for name, p in (("ap", autopilot), ("sonar", sonar), ("gcs", gcs))}
    assert kinds == {"ap": ["COMMAND_LONG", "HEARTBEAT"], "sonar": ["AUV_CAMERA_REQUEST", "HEARTBEAT"],
                     "gcs": ["HEARTBEAT"]}
    # a ground station's command to the autopilot is forwarded to link A only, not taken by us
    gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
    assert _pump(t) == []
    assert [m.get_type() for m in _collect(autopilot)] == ["COMMAND_LONG"]
    assert _collect(sonar, 0.2) == []
    # the autopilot's answer to the ground station goes back to link C; ours reach us
    autopilot.mav.command_ack_send(mavlink.MAV_CMD_DO_SET_MODE, 0, 0, 0, 255, 190)
    autopilot.mav.command_ack_send(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 1, 191)
    mine = [m for m in _pump(t) if m.get_type() == "COMMAND_ACK"]
    assert [m.command for m in mine] == [mavlink.MAV_CMD_COMPONENT_ARM_DISARM]
    assert [m.command for m in _collect(gcs) if m.get_type() == "COMMAND_ACK"] == \
        [mavlink.MAV_CMD_DO_SET_MODE]


def test_serial_urls_carry_their_baud_rate():
    assert split_url("/dev/ttyACM0,57600", 115200) == ("/dev/ttyACM0", 57600)
    assert split_url("/dev/ttyUSB1", 921600) == ("/dev/ttyUSB1", 921600)
    assert split_url("udpin:0.0.0.0:14550", 115200) == ("udpin:0.0.0.0:14550", 115200)
    assert split_url("tcp:127.0.0.1:5760", 115200) == ("tcp:127.0.0.1:5760", 115200)
