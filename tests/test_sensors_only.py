"""``--sensors-only``: the sonar/camera component alone, placed where an external autopilot says.

Topology (all loopback UDP), as on a real vehicle with a MAVLink router on the
companion computer::

    autopilot (a full sim_vehicle) --udpout--> MAVProxy --out--> sensors-only --autopilot udpin
                                               MAVProxy --out--> client "ctl" (commands, telemetry)
    sensors-only --connect udpout--> client "sens" (scans, verdicts, heartbeats)
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from companion.dialect import connect, mavlink
from tests.test_sim_vehicle_mavlink import (
    arm_guided,
    errors_of,
    free_udp_port,
    send_setpoint,
    spawn_vehicle,
    stop,
    wait,
)

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")
SPEEDUP = 20.0

pytestmark = pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy not installed")


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[tuple[Any, Any, subprocess.Popen]]:
    """(ctl, sens, sensors-only process): see the module docstring."""
    master, to_sensors, to_ctl, from_sensors = (free_udp_port() for _ in range(4))
    ctl = connect(f"udpin:127.0.0.1:{to_ctl}", source_system=255, source_component=190)
    sens = connect(f"udpin:127.0.0.1:{from_sensors}", source_system=255, source_component=190)
    procs = [
        spawn_vehicle("--connect", f"udpout:127.0.0.1:{master}", "--speedup", str(SPEEDUP)),
        subprocess.Popen(
            [sys.executable, str(MAVPROXY), "--master", f"udpin:127.0.0.1:{master}",
             "--out", f"udpout:127.0.0.1:{to_sensors}", "--out", f"udpout:127.0.0.1:{to_ctl}",
             "--daemon", "--no-state", "--default-modules", "link",
             "--state-basedir", str(tmp_path)],
            cwd=tmp_path, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL),
        spawn_vehicle("--sensors-only", "--autopilot", f"udpin:127.0.0.1:{to_sensors}",
                      "--connect", f"udpout:127.0.0.1:{from_sensors}",
                      "--report", str(tmp_path / "sensors.json")),
    ]
    try:
        yield ctl, sens, procs[2]
    finally:
        for proc in reversed(procs):
            stop(proc)
        ctl.close()
        sens.close()


def test_scans_follow_the_external_autopilot(rig, tmp_path):
    ctl, sens, proc = rig
    # MAVProxy takes seconds to start, more on a machine the other test worker keeps busy
    assert ctl.wait_heartbeat(timeout=40) is not None, "no autopilot through MAVProxy"
    arm_guided(ctl)
    positions: dict[int, tuple[float, float, float]] = {}
    scans, heartbeats = [], []
    # a router on the sensors' link (the companion) forwards the autopilot's positions there
    # too, late: they must not move the sensors' clock
    router = mavlink.MAVLink(sens, srcSystem=1, srcComponent=1)
    end = time.monotonic() + 30.0 / SPEEDUP + 10.0
    while time.monotonic() < end and not (scans and scans[-1].x > 40.0):
        m = ctl.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.2)
        if m is not None and m.get_srcComponent() == 1:
            positions[m.time_boot_ms] = (m.x, m.y, m.z)
            send_setpoint(ctl, (100.0, 0.0, 0.0), t_ms=m.time_boot_ms)
            if heartbeats:  # the sensors' link is up
                t_old = min(positions, key=lambda t: abs(t - (m.time_boot_ms - 3000)))
                router.local_position_ned_send(t_old, *positions[t_old], 0.0, 0.0, 0.0)
        while (s := sens.recv_match(type=["AUV_SONAR_SCAN", "HEARTBEAT"])) is not None:
            (scans if s.get_type() == "AUV_SONAR_SCAN" else heartbeats).append(s)
    assert scans, errors_of(proc) or "no scans"
    assert scans[-1].x > 40.0, "the sensors did not follow the autopilot"
    matched = [s for s in scans if s.time_boot_ms in positions]
    assert len(matched) >= len(scans) // 2
    for s in matched:  # scanned exactly where the autopilot said it was, at that time
        assert (s.x, s.y, s.z) == positions[s.time_boot_ms]
    assert [s.scan_id for s in scans] == list(range(scans[0].scan_id, scans[-1].scan_id + 1))
    assert {(s.get_srcSystem(), s.get_srcComponent()) for s in scans + heartbeats} == \
        {(1, mavlink.MAV_COMP_ID_PERIPHERAL)}
    assert heartbeats and {h.type for h in heartbeats} == {mavlink.MAV_TYPE_CAMERA}
    assert {h.autopilot for h in heartbeats} == {mavlink.MAV_AUTOPILOT_INVALID}
    sens.mav.auv_camera_request_send(0, 1, mavlink.MAV_COMP_ID_PERIPHERAL, 9, 500.0, 0.0, 0.0)
    verdict = wait(sens, "AUV_CAMERA_VERDICT", lambda v: v.request_id == 9)
    assert verdict.result == mavlink.AUV_CAMERA_RESULT_OUT_OF_RANGE
    assert verdict.distance == pytest.approx(500.0 - scans[-1].x, abs=60.0)
    stop(proc)
    assert proc.returncode == 0, errors_of(proc)
    report = json.loads((tmp_path / "sensors.json").read_text())
    assert report["scans"] >= len(scans)
    assert not any(k.startswith("LOCAL_POSITION_NED") for k in report["rejected"]), report
