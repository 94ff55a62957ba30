"""The project dialect: generated module matches the XML, ids are free, messages round-trip."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pymavlink
import pytest

from companion.dialect import connect, mavlink, mavutil
from companion.dialect.generate import MODULE, XML, generate

OUR_IDS = {44000, 44001, 44002, 44003, 44004}


def _message_ids(xml: Path) -> dict[int, str]:
    root = ET.parse(xml).getroot()
    return {int(m.get("id")): m.get("name") for m in root.iter("message")}


def test_regenerating_from_the_xml_gives_the_committed_module(tmp_path):
    out = generate(tmp_path / "auv_search.py")
    assert out.read_bytes() == MODULE.read_bytes(), "run: python -m companion.dialect.generate"


def test_message_ids_collide_with_no_dialect_shipped_with_pymavlink():
    ours = _message_ids(XML)
    assert set(ours) == OUR_IDS
    standard = Path(pymavlink.__file__).parent / "dialects" / "v20"
    for xml in standard.glob("*.xml"):
        clash = set(ours) & set(_message_ids(xml))
        assert not clash, f"{xml.name} already uses {clash}"


def test_loader_installs_mavlink2_and_the_dialect_in_mavutil():
    assert mavutil.mavlink is mavlink
    assert mavlink.WIRE_PROTOCOL_VERSION == "2.0"
    assert mavutil.mavlink20()
    # ardupilotmega content is still there
    assert mavlink.MAV_TYPE_SUBMARINE == 12
    assert mavlink.MAVLINK_MSG_ID_AUV_SONAR_SCAN == 44000


def _roundtrip(msg):
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=158)
    buf = msg.pack(enc)
    dec = mavlink.MAVLink(None)
    out = dec.parse_buffer(buf)
    assert out and len(out) == 1
    return out[0]


def test_scan_and_contact_round_trip():
    scan = _roundtrip(mavlink.MAVLink_auv_sonar_scan_message(3000, 3, 1.0, 2.0, 3.0, 100.0,
                                                             0.9, 0.1, 2))
    assert scan.get_type() == "AUV_SONAR_SCAN"
    assert (scan.time_boot_ms, scan.scan_id, scan.contact_count) == (3000, 3, 2)
    assert scan.range == 100.0
    contact = _roundtrip(mavlink.MAVLink_auv_sonar_contact_message(
        3000, 3, 1, mavlink.AUV_CONTACT_KIND_OBSTACLE, 10.0, 20.0, 30.0, 2.0, 12.5))
    assert contact.kind == 1 and contact.radius == 12.5 and contact.index == 1
    assert mavlink.AUV_CONTACT_KIND_TARGET == 0  # matches companion.observations.ContactKind


def test_camera_and_step_messages_round_trip():
    req = _roundtrip(mavlink.MAVLink_auv_camera_request_message(5000, 1, 158, 7, 1.0, 2.0, 3.0))
    assert (req.request_id, req.target_component) == (7, 158)
    ver = _roundtrip(mavlink.MAVLink_auv_camera_verdict_message(
        5000, 7, mavlink.AUV_CAMERA_RESULT_CONFIRMED, 1.0, 2.0, 3.0, 4.0))
    assert ver.result == 1 and ver.distance == 4.0
    step = _roundtrip(mavlink.MAVLink_auv_step_done_message(6000, 1, 1))
    assert step.time_boot_ms == 6000


def test_connect_rejects_bad_ids():
    with pytest.raises(ValueError, match="source_component"):
        connect("udpout:127.0.0.1:9", source_system=1, source_component=0)
