"""A real ground station: MAVProxy connects to the software vehicle, understands it and flies its modes."""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest

from companion.dialect import mavlink, mavutil
from companion.review import read_tlog
from tests.test_sim_vehicle_mavlink import free_udp_port, spawn_vehicle, stop

BIN = Path(sys.executable).parent
MAVPROXY = BIN / "mavproxy.py"
MAVLOGDUMP = BIN / "mavlogdump.py"


class Console:
    """MAVProxy's interactive console driven through pipes (commands in, text out)."""

    def __init__(self, args: list[str], cwd: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), *args], cwd=cwd, stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            env=os.environ | {"PYTHONUNBUFFERED": "1"})
        self.out = ""

    def expect(self, text: str, timeout: float) -> None:
        """Read the output until ``text`` appears (AssertionError after ``timeout`` s)."""
        end = time.monotonic() + timeout
        while text not in self.out:
            left = end - time.monotonic()
            assert left > 0, f"MAVProxy did not print {text!r}:\n{self.out}"
            if select.select([self.proc.stdout], [], [], min(left, 0.2))[0]:
                chunk = os.read(self.proc.stdout.fileno(), 65536)
                assert chunk, f"MAVProxy exited before printing {text!r}:\n{self.out}"
                self.out += chunk.decode(errors="replace")

    def command(self, line: str) -> None:
        self.proc.stdin.write(line.encode() + b"\n")
        self.proc.stdin.flush()

    def close(self) -> None:
        """End of input: MAVProxy quits (killed if it does not within 5 s)."""
        self.proc.stdin.close()
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            stop(self.proc)
        self.out += self.proc.stdout.read().decode(errors="replace")


@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy not installed")
def test_mavproxy_sees_a_sub_sets_guided_and_logs_it(tmp_path):
    port = free_udp_port()
    vehicle = spawn_vehicle("--connect", f"udpout:127.0.0.1:{port}", "--speedup", "5")
    tlog = tmp_path / "gcs.tlog"
    console = Console(["--master", f"udpin:127.0.0.1:{port}", "--state-basedir", str(tmp_path),
                       "--logfile", str(tlog)], tmp_path)
    try:
        console.expect("Detected vehicle 1:1", 15)
        console.expect("MANUAL> Mode MANUAL", 10)  # MAVProxy names the Sub's mode
        console.command("mode GUIDED")  # by name: MAVProxy maps it with ArduSub's table
        console.expect("GUIDED> Mode GUIDED", 10)
    finally:
        console.close()
        stop(vehicle)
    assert "DO_SET_MODE: ACCEPTED" in console.out
    assert "fence breach" not in console.out  # SYS_STATUS health bits as ArduPilot sets them
    log = mavutil.mavlink_connection(str(tlog))
    types, modes, positions = set(), [], []
    while (m := log.recv_match(type=["HEARTBEAT", "GLOBAL_POSITION_INT"])) is not None:
        if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
            types.add(m.type)
            modes.append(m.custom_mode)
        elif m.get_type() == "GLOBAL_POSITION_INT":
            positions.append((m.lat, m.lon))
    assert types == {mavlink.MAV_TYPE_SUBMARINE}
    assert modes[0] == 19 and modes[-1] == 4  # MANUAL, then GUIDED
    assert positions and abs(positions[-1][0] / 1e7 - -35.363261) < 1e-3
    # pymavlink's own tool reads the log with its defaults (no MAVLINK20, no dialect of ours)
    plain = {k: v for k, v in os.environ.items() if not k.startswith("MAVLINK")}
    dump = subprocess.run([sys.executable, str(MAVLOGDUMP), "--types", "HEARTBEAT", str(tlog)],
                          capture_output=True, text=True, timeout=30, check=True, env=plain).stdout
    subs = [line for line in dump.splitlines() if "type : 12," in line]
    assert subs and "custom_mode : 19," in subs[0] and "custom_mode : 4," in subs[-1], dump
    # the mission review reads a ground station's log as well as the companion's
    gcs = read_tlog(tlog)
    assert gcs.vehicle == "MAV_TYPE_SUBMARINE" and gcs.sysid == 1
    assert gcs.modes[0][1] == "MANUAL" and gcs.modes[-1][1] == "GUIDED"
    # the vehicle sends LOCAL_ then GLOBAL_POSITION_INT at each tick: the log may end between them
    assert gcs.scans and abs(len(gcs.positions) - len(positions)) <= 1
