"""``python -m harness up``: one command for a SITL loopback mission, run as a real process.

The tiny mission in lockstep must end by itself (exit 0) and leave the telemetry log (readable by
the review's reader), the companion's summary, the vehicle's report and the review page; a
pymavlink ground station listening on the announced port hears the vehicle's autopilot and the
companion while it runs. Ctrl-C sent to the command's whole process group mid-mission must still
leave the summary and the vehicle's report (the children have sessions of their own, so they are
stopped once, by the command, and not also by the terminal's signal). Bad options start nothing.
The ArduSub SITL path runs only when ``ARDUSUB_BIN`` names the binary (as test_ardusub_sitl.py).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from companion.dialect import connect, mavlink
from companion.review.tlog import read_tlog
from harness.cli import main
from harness.links import free_udp_port
from harness.stack import can_isolate
from tests.test_lossy_link import TINY_MISSION, TINY_WORLD

ROOT = Path(__file__).resolve().parents[1]
ARDUSUB = os.environ.get("ARDUSUB_BIN")
COMPANION_COMPONENT = 191
GUIDED = 4


class Gcs:
    """A ground station listening on a UDP port (as QGroundControl does on 14550), in a thread:
    the heartbeats it hears, by (component, armed, custom_mode)."""

    def __init__(self, port: int) -> None:
        self.link = connect(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        self.heartbeats: list[tuple[int, bool, int]] = []
        self.running = True
        self.thread = threading.Thread(target=self._listen, daemon=True)
        self.thread.start()

    def _listen(self) -> None:
        while self.running:
            msg = self.link.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if msg is not None:
                armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                self.heartbeats.append((msg.get_srcComponent(), armed, msg.custom_mode))

    def components(self) -> set[int]:
        return {c for c, _, _ in self.heartbeats}

    def close(self) -> None:
        self.running = False
        self.thread.join(2)
        self.link.close()


@pytest.fixture
def tiny(tmp_path):
    mission, world = tmp_path / "tiny.mission.toml", tmp_path / "tiny.world.toml"
    mission.write_text(TINY_MISSION)
    world.write_text(TINY_WORLD)
    return mission, world


def _up(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "harness", "up", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def test_the_mission_ends_by_itself_and_leaves_log_summary_report_and_review_page(tiny, tmp_path):
    mission, world = tiny
    port, out = free_udp_port(), tmp_path / "run"
    gcs = Gcs(port)
    try:
        p = _up("--mission", str(mission), "--world", str(world), "--lockstep",
                "--gcs-port", str(port), "--out", str(out))
        stdout, stderr = p.communicate(timeout=90)
    finally:
        gcs.close()
    assert p.returncode == 0, stderr
    assert f"GCS:  connect QGroundControl/MAVProxy to udp:127.0.0.1:{port}" in stdout
    assert str(out / "companion.tlog") in stdout and "Ctrl-C" in stdout
    # the vehicle's autopilot (component 1) and the companion, both through the companion's link
    assert {1, COMPANION_COMPONENT} <= gcs.components()
    summary = json.loads((out / "companion.json").read_text())
    assert summary["end"] == "done" and summary["targets_confirmed"] == 2
    truth = json.loads((out / "vehicle.json").read_text())
    assert truth["steps"] >= summary["steps"] and truth["collisions"] == 0
    log = read_tlog(out / "companion.tlog")
    assert len(log.scans) >= summary["steps"] and len(log.setpoints) > 0
    page = (out / "review.html").read_text()
    assert page.startswith("<!DOCTYPE html>") and "tiny" in page


def test_ctrl_c_to_the_process_group_mid_mission_leaves_summary_and_vehicle_report(tiny, tmp_path):
    mission, world = tiny
    port, out = free_udp_port(), tmp_path / "run"
    gcs = Gcs(port)
    try:
        # x10 real time: the ~40-step mission lasts a few seconds (in lockstep it is over at once)
        p = _up("--mission", str(mission), "--world", str(world), "--speedup", "10",
                "--gcs-port", str(port), "--out", str(out), start_new_session=True)
        deadline = time.monotonic() + 30
        # mid-mission: the ground station sees the vehicle armed in GUIDED and the search has
        # written its first checkpoint (a companion stopped before its search starts has no
        # summary to write)
        while not (any(c == 1 and armed and mode == GUIDED for c, armed, mode in gcs.heartbeats)
                   and (out / "search.ckpt").exists()):
            assert time.monotonic() < deadline and p.poll() is None, p.stderr.read()
            time.sleep(0.1)
        os.killpg(p.pid, signal.SIGINT)  # as a terminal's Ctrl-C: every process of the group
        stdout, stderr = p.communicate(timeout=60)
    finally:
        gcs.close()
    assert p.returncode == 128 + signal.SIGINT, stderr
    assert (out / "companion.json").exists(), (stdout, stderr)
    summary = json.loads((out / "companion.json").read_text())
    assert summary["end"] not in ("done", "max_steps")  # stopped, not ended
    assert summary["targets_confirmed"] < 2
    truth = json.loads((out / "vehicle.json").read_text())
    assert truth["steps"] >= 1
    assert (out / "search.ckpt").exists() and (out / "review.html").exists()
    assert "companion summary" in stdout and "vehicle report" in stdout


#: a child that writes down every signal it gets and ends a little after the first SIGTERM
RECORDER = """import signal, sys, time
log = open(sys.argv[1], "a", buffering=1)
def note(signum, frame):
    log.write(signal.Signals(signum).name + "\\n")
    if signum == signal.SIGTERM:
        time.sleep(0.5)
        sys.exit(0)
signal.signal(signal.SIGINT, note)
signal.signal(signal.SIGTERM, note)
open(sys.argv[1] + ".ready", "w").close()
while True:
    time.sleep(0.1)
"""
#: run_stack over one recorder, as ``harness up`` runs the companion
DRIVER = """import sys
from harness.stack import Child, run_stack
try:
    run_stack([Child("rec", (sys.executable, "-c", sys.argv[1], sys.argv[2]))], "rec")
except KeyboardInterrupt:
    sys.exit(130)
"""


def test_a_ctrl_c_to_the_group_reaches_a_child_once_as_the_stacks_sigterm(tmp_path):
    """A terminal's Ctrl-C goes to the whole foreground group; a child that got it as well as the
    stack's SIGTERM would take the second signal as "end at once" (the companion does)."""
    record = tmp_path / "signals.txt"
    p = subprocess.Popen([sys.executable, "-c", DRIVER, RECORDER, str(record)], cwd=ROOT,
                         start_new_session=True)
    deadline = time.monotonic() + 10
    while not Path(f"{record}.ready").exists():  # its handlers are set
        assert time.monotonic() < deadline
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGINT)
    assert p.wait(10) == 130
    assert record.read_text().split() == ["SIGTERM"]


@pytest.mark.parametrize("extra, message", [
    (["--ardusub", "/nonexistent/ardusub"], "no such file"),
    (["--ardusub", sys.executable, "--lockstep"], "--lockstep"),
    (["--isolate"], "--isolate"),
])
def test_bad_options_are_one_line_and_start_nothing(tiny, tmp_path, capsys, extra, message):
    mission, world = tiny
    out = tmp_path / "run"
    assert main(["up", "--mission", str(mission), "--world", str(world), "--out", str(out),
                 *extra]) == 2
    stderr = capsys.readouterr().err
    assert stderr.startswith("error:") and message in stderr and stderr.count("\n") == 1
    assert not out.exists()


@pytest.mark.skipif(not ARDUSUB or not Path(ARDUSUB).exists(), reason="ARDUSUB_BIN not set")
@pytest.mark.skipif(not can_isolate(), reason="no private network namespace (unshare -n)")
def test_ardusub_sitl_with_the_sensors_only_component(tmp_path):
    """The stack comes up on ArduSub and searches (60 steps: the whole mission on ArduSub is
    tests/test_ardusub_sitl.py's)."""
    out = tmp_path / "run"
    p = _up("--ardusub", str(ARDUSUB), "--isolate", "--speedup", "10", "--max-steps", "60",
            "--mission", str(ROOT / "missions" / "sitl_small.mission.toml"),
            "--world", str(ROOT / "missions" / "sitl_small.world.toml"), "--out", str(out))
    stdout, stderr = p.communicate(timeout=240)
    assert p.returncode == 0, (stdout, stderr)
    summary = json.loads((out / "companion.json").read_text())
    assert summary["end"] == "max_steps" and summary["steps"] == 60
    assert json.loads((out / "vehicle.json").read_text())["scans"] > 0
    assert read_tlog(out / "companion.tlog").scans and (out / "review.html").exists()
