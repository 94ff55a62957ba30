"""A real ground station: MAVProxy (headless) connects to the software vehicle and understands it."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from companion.dialect import mavlink, mavutil
from tests.test_sim_vehicle_mavlink import MISSION, ROOT, WORLD, free_udp_port

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")


@pytest.mark.skipif(not MAVPROXY.exists() and shutil.which("mavproxy.py") is None,
                    reason="MAVProxy not installed")
def test_mavproxy_sees_a_sub_its_mode_and_position(tmp_path):
    port = free_udp_port()
    vehicle = subprocess.Popen(
        [sys.executable, "-m", "sim_vehicle", "--mission", str(MISSION), "--world", str(WORLD),
         "--connect", f"udpout:127.0.0.1:{port}", "--speedup", "5"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    tlog = tmp_path / "gcs.tlog"
    try:
        proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), "--master", f"udpin:127.0.0.1:{port}",
             "--non-interactive", "--state-basedir", str(tmp_path), "--logfile", str(tlog)],
            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            stdin=subprocess.DEVNULL,
        )
        try:
            out, _ = proc.communicate(timeout=8)
        except subprocess.TimeoutExpired:
            proc.terminate()
            out, _ = proc.communicate(timeout=10)
    finally:
        vehicle.terminate()
        vehicle.wait(timeout=5)
    assert "Detected vehicle 1:1" in out
    assert "MANUAL> Mode MANUAL" in out, out  # MAVProxy names the Sub's mode
    log = mavutil.mavlink_connection(str(tlog))
    types, modes, positions = set(), [], []
    while (m := log.recv_match(type=["HEARTBEAT", "GLOBAL_POSITION_INT"])) is not None:
        if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
            types.add(m.type)
            modes.append(mavutil.mode_string_v10(m))
        elif m.get_type() == "GLOBAL_POSITION_INT":
            positions.append((m.lat, m.lon))
    assert types == {mavlink.MAV_TYPE_SUBMARINE}
    assert "MANUAL" in modes
    assert positions and abs(positions[-1][0] / 1e7 - -35.363261) < 1e-3
