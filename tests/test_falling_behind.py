"""A companion that falls behind real time plans from the newest scan, not from a queue of old ones.

``python -m companion run`` against the software vehicle at ``--speedup 10``, both as processes
over UDP. The companion is stopped (SIGSTOP) for two wall seconds mid-search, twenty vehicle
seconds in which the vehicle's scans pile up in its socket, and then let go on (SIGCONT). The
scans that waited are folded into the maps without a step of their own, and the next step is
taken at the newest: the step times jump over the stall instead of going on a second apart
through twenty old scans, each planned from a pose long gone.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from companion.checkpoint import load
from harness.links import checkpoint_steps, free_udp_port

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "small.mission.toml"
WORLD = ROOT / "missions" / "small.world.toml"
SPEEDUP = 10.0
STALL = 2.0  # wall s the companion is stopped for: 20 vehicle s


def _wait_steps(ckpt: Path, steps: int, proc: subprocess.Popen, within: float = 60.0) -> None:
    deadline = time.monotonic() + within
    while checkpoint_steps(ckpt) < steps:
        assert time.monotonic() < deadline and proc.poll() is None, "the companion did not go on"
        time.sleep(0.05)


def test_after_a_stall_the_waiting_scans_are_folded_in_and_the_step_is_the_newest(tmp_path):
    port, ckpt, result = free_udp_port(), tmp_path / "search.ckpt", tmp_path / "result.json"
    with (tmp_path / "companion.err").open("w") as err:
        companion = subprocess.Popen(
            [sys.executable, "-m", "companion", "run", "--mission", str(MISSION), "--connect",
             f"udpin:127.0.0.1:{port}", "--quiet", "--json", str(result), "--timeout", "15",
             "--checkpoint", str(ckpt), "--checkpoint-every", "1"],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err)
        vehicle = subprocess.Popen(
            [sys.executable, "-m", "sim_vehicle", "--mission", str(MISSION), "--world", str(WORLD),
             "--seed", "1", "--connect", f"udpout:127.0.0.1:{port}", "--speedup", str(SPEEDUP)],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_steps(ckpt, 10, companion)
        companion.send_signal(signal.SIGSTOP)
        time.sleep(STALL)
        stalled_at = checkpoint_steps(ckpt)
        companion.send_signal(signal.SIGCONT)
        _wait_steps(ckpt, stalled_at + 10, companion)
        companion.terminate()
        companion.wait(20)
    finally:
        for p in (companion, vehicle):
            if p.poll() is None:
                os.kill(p.pid, signal.SIGCONT)
                p.terminate()
                p.wait(10)
    summary = json.loads(result.read_text())
    saved = load(ckpt)
    times = np.array([r.time for r in saved.record.records])
    gaps = np.diff(times)
    assert (gaps > 0).all()
    # the step after the stall is at least ~three quarters of it later: the waiting scans
    # were not stepped one by one (without the fold the largest gap is a step or two)
    assert gaps.max() >= 0.75 * STALL * SPEEDUP, gaps.max()
    step = saved.searcher.cfg.planner.step
    assert summary["backlog_scans"] == saved.record.backlog_scans >= 0.5 * STALL * SPEEDUP / step
