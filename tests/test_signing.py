"""MAVLink 2 signing between the real processes: a signed lockstep flight, every packet in the
tlog signed and verified by our checker and by pymavlink's own, and an unsigned companion ignored."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from companion.dialect import mavutil
from companion.link.signing import KEY_LENGTH, load_key, sign
from tests.test_mavproxy import MAVPROXY, Console
from tests.test_sim_vehicle_mavlink import MISSION, ROOT, WORLD, free_udp_port, spawn_vehicle, stop

KEY = bytes(range(7, 7 + KEY_LENGTH))


def _packets(tlog: Path) -> list[tuple[int, int, bool]]:
    """``(system, component, signed)`` of every MAVLink 2 packet in a tlog (raw parse)."""
    data, i, out = tlog.read_bytes(), 0, []
    while i + 8 < len(data):
        i += 8  # timestamp
        assert data[i] == 0xFD, "not a MAVLink 2 packet"
        length, flags = data[i + 1], data[i + 2]
        signed = bool(flags & 0x01)
        out.append((data[i + 5], data[i + 6], signed))
        i += 10 + length + 2 + (13 if signed else 0)
    return out


def _companion(port: int, tmp: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "companion", "run", "--mission", str(MISSION),
         "--connect", f"udpin:127.0.0.1:{port}", "--lockstep", "--quiet", *extra],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_signed_flight_and_every_packet_verifies(tmp_path):
    key = tmp_path / "key.bin"
    key.write_bytes(KEY)
    port, tlog, summary = free_udp_port(), tmp_path / "signed.tlog", tmp_path / "s.json"
    comp = _companion(port, tmp_path, "--max-steps", "40", "--signing-key", str(key),
                      "--tlog", str(tlog), "--json", str(summary))
    vehicle = spawn_vehicle("--connect", f"udpout:127.0.0.1:{port}", "--lockstep",
                            "--signing-key", str(key))
    try:
        _, err = comp.communicate(timeout=60)
    finally:
        stop(comp)
        stop(vehicle)
    assert comp.returncode == 0, err
    assert json.loads(summary.read_text())["steps"] == 40
    packets = _packets(tlog)
    assert {(s, c) for s, c, _ in packets} >= {(1, 1), (1, 158), (1, 191)}
    assert all(signed for _, _, signed in packets)
    # our verifier with the key accepts every packet, with another key none; pymavlink's own
    # (the key set, its check_signature left in place) agrees on every genuine packet
    for k, accepted, ours in ((KEY, True, True), (bytes(KEY_LENGTH), False, True), (KEY, True, False)):
        log = mavutil.mavlink_connection(str(tlog))
        if ours:
            sign(log.mav, k)
        else:
            log.mav.signing.secret_key = k
        kinds = []
        while (m := log.recv_match()) is not None:
            kinds.append(m.get_type())
        log.close()
        if accepted:
            assert "BAD_DATA" not in kinds and len(kinds) == len(packets)
        else:
            assert set(kinds) == {"BAD_DATA"}


def test_unsigned_companion_is_ignored_by_a_signed_vehicle(tmp_path):
    key = tmp_path / "key.bin"
    key.write_bytes(KEY)
    port, report = free_udp_port(), tmp_path / "vehicle.json"
    comp = _companion(port, tmp_path, "--max-steps", "20", "--timeout", "3")
    vehicle = spawn_vehicle("--connect", f"udpout:127.0.0.1:{port}", "--lockstep",
                            "--signing-key", str(key), "--report", str(report))
    try:
        _, err = comp.communicate(timeout=60)
    finally:
        stop(comp)
        stop(vehicle)
    assert comp.returncode == 1 and err.startswith("error: no COMMAND_ACK")
    truth = json.loads(report.read_text())
    assert truth["mode"] != "GUIDED" and not truth["armed"]


@pytest.mark.parametrize("command", [["companion", "run", "--connect", "udpin:127.0.0.1:1"],
                                     ["sim_vehicle", "--world", str(WORLD), "--connect",
                                      "udpout:127.0.0.1:1"]])
def test_a_key_of_the_wrong_length_is_one_error_line(tmp_path, command):
    bad = tmp_path / "short.key"
    bad.write_bytes(KEY[:31])
    res = subprocess.run([sys.executable, "-m", *command, "--mission", str(MISSION),
                          "--signing-key", str(bad)], cwd=ROOT, capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "32 raw bytes, has 31" in res.stderr


def test_key_checks():
    with pytest.raises(ValueError, match="32"):
        sign(mavutil.mavlink.MAVLink(None), KEY[:16])
    with pytest.raises(ValueError, match="No such file"):
        load_key(Path("/nonexistent/key.bin"))


@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy not installed")
def test_mavproxy_with_the_passphrase_key_commands_a_signed_vehicle(tmp_path):
    """MAVProxy's ``signing key PASSPHRASE`` (key = SHA-256 of the passphrase) talks to the vehicle."""
    key = tmp_path / "key.bin"
    key.write_bytes(hashlib.sha256(b"auv-search").digest())
    port = free_udp_port()
    vehicle = spawn_vehicle("--connect", f"udpout:127.0.0.1:{port}", "--speedup", "5",
                            "--signing-key", str(key))
    console = Console(["--master", f"udpin:127.0.0.1:{port}", "--state-basedir", str(tmp_path)],
                      tmp_path)
    try:
        console.expect("Detected vehicle 1:1", 15)
        console.command("mode GUIDED")  # unsigned: the vehicle ignores it
        with pytest.raises(AssertionError):
            console.expect("Mode GUIDED", 3)
        console.command("signing key auv-search")
        console.expect("Setup signing key", 10)
        console.command("mode GUIDED")
        console.expect("GUIDED> Mode GUIDED", 10)
    finally:
        console.close()
        stop(vehicle)
