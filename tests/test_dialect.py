"""The project dialect: generated module matches the XML, ids are free, messages round-trip,
and installed where pymavlink looks, the real ``mavlogdump.py`` decodes our messages."""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pymavlink
import pytest

from companion.dialect import connect, mavlink, mavutil
from companion.dialect.generate import MODULE, XML, generate
from companion.dialect.install import DEFAULT_TARGET, install
from tests.review_logs import fly, gain_decisions

OUR_IDS = {44000, 44001, 44002, 44003, 44004, 44005, 44006}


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
        if xml.name == XML.name:  # our own, when the dialect is installed there
            continue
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
    pad = [0.0] * 7
    batch = _roundtrip(mavlink.MAVLink_auv_sonar_contacts_message(
        3000, 3, 20, 3, [0, 1, 0] + [0] * 7, [1.0, 2.0, 3.0] + pad, [4.0, 5.0, 6.0] + pad,
        [7.0, 8.0, 9.0] + pad, [2.0, 2.0, 2.0] + pad, [0.0, 12.5, 0.0] + pad))
    assert (batch.first_index, batch.count) == (20, 3) and list(batch.kind[:3]) == [0, 1, 0]
    assert list(batch.y[:3]) == [4.0, 5.0, 6.0] and batch.radius[1] == 12.5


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


def test_decision_round_trip():
    dec = _roundtrip(mavlink.MAVLink_auv_decision_message(
        7000, 12, 3, 4, 5, 1, 0.75, 5, [0.5, 0.25, -0.1, 0.1, 0.0, 0.0, 0.0, 0.0]))
    assert (dec.step, dec.cell_i, dec.cell_j, dec.cell_k, dec.phase, dec.term_count) == (12, 3, 4, 5, 1, 5)
    assert dec.contributions[:5] == pytest.approx([0.5, 0.25, -0.1, 0.1, 0.0])


def _pymavlink_copy(root: Path) -> Path:
    """A pymavlink package under ``root`` made of links to the installed one, except its own
    ``dialects/v20`` folder (links to the shipped dialects): a place to install into that
    leaves the shared environment alone. Returns that folder."""
    real = Path(pymavlink.__file__).resolve().parent
    pkg = root / "pymavlink"
    for src, dst in ((real, pkg), (real / "dialects", pkg / "dialects"),
                     (DEFAULT_TARGET, pkg / "dialects" / "v20")):
        dst.mkdir(parents=True)
        for entry in src.iterdir():
            if not (dst / entry.name).exists() and entry.name not in ("dialects", "v20", "__pycache__"):
                (dst / entry.name).symlink_to(entry)
    return pkg / "dialects" / "v20"


def _mavlogdump(tlog: Path, pythonpath: Path, *args: str) -> str:
    env = {**os.environ, "PYTHONPATH": str(pythonpath)}
    env.pop("MAVLINK_DIALECT", None)
    return subprocess.run(
        [str(Path(sys.executable).parent / "mavlogdump.py"), *args, str(tlog)], env=env,
        capture_output=True, text=True, timeout=60, check=True).stdout


def test_installed_dialect_lets_mavlogdump_decode_our_messages(tmp_path):
    tlog, _, _ = fly(tmp_path, 130)  # the companion logs each gain decision
    records = gain_decisions(130)
    target = _pymavlink_copy(tmp_path / "site")
    before = _mavlogdump(tlog, tmp_path / "site", "--dialect", "ardupilotmega")
    assert "UNKNOWN_44005" in before and "AUV_DECISION" not in before
    res = subprocess.run([sys.executable, "-m", "companion.dialect.install", "--target", str(target)],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert (target / "auv_search.py").read_bytes() == MODULE.read_bytes()
    after = _mavlogdump(tlog, tmp_path / "site", "--dialect", "auv_search")
    lines = [ln for ln in after.splitlines() if "AUV_DECISION" in ln]
    assert len(lines) == len(records) >= 2 and "UNKNOWN" not in after
    assert f"step : {records[1].step}, cell_i : {records[1].cell[0]}" in lines[1]
    assert "AUV_SONAR_SCAN" in after  # the project's other messages decoded too


def test_install_into_a_missing_folder_is_one_error_line(tmp_path):
    with pytest.raises(ValueError, match="not a folder"):
        install(tmp_path / "nowhere")
    res = subprocess.run([sys.executable, "-m", "companion.dialect.install", "--target",
                          str(tmp_path / "nowhere")], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and res.stderr.startswith("error: ") and res.stderr.count("\n") == 1
