"""Mission logs for the review tests, made by the real programs and the real encoders.

* :func:`fly`: the companion and the software vehicle in lockstep over loopback;
  the companion's ``.tlog``, its summary and the vehicle's report.
* :func:`gain_decisions`: the same mission in-process (same seed: the same
  flight step for step), its searcher's gain decisions (the companion logs
  each as AUV_DECISION).
* :func:`merge_by_vehicle_time`: the flight's log with extra frames put in where
  the vehicle's clock reached their time, as the companion would have logged them.
* :func:`vehicle_texts`: STATUSTEXT frames from the vehicle's ids (failsafes,
  an area exit), chunked by the project's own sender.
"""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path

from companion.decision.gain import DecisionRecord
from companion.dialect import mavlink, mavutil
from companion.link.statustext import send_statustext
from companion.mission import load_mission
from harness.links import free_udp_port
from harness.runner import run_trial
from sim_vehicle.world import load_world
from tests.test_sim_vehicle_mavlink import MISSION, ROOT, WORLD, spawn_vehicle, stop

COMPANION = 191


def fly(d: Path, steps: int, seed: int = 1) -> tuple[Path, dict, dict]:
    """``(tlog, companion summary, vehicle report)`` of one lockstep flight of ``steps``."""
    port = free_udp_port()
    tlog, summary, report = d / "companion.tlog", d / "summary.json", d / "vehicle.json"
    comp = subprocess.Popen(
        [sys.executable, "-m", "companion", "run", "--mission", str(MISSION),
         "--connect", f"udpin:127.0.0.1:{port}", "--lockstep", "--max-steps", str(steps),
         "--strategy", "paper", "--tlog", str(tlog), "--json", str(summary), "--quiet"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    vehicle = spawn_vehicle("--connect", f"udpout:127.0.0.1:{port}", "--lockstep", "--seed", str(seed),
                            "--report", str(report))
    try:
        _, err = comp.communicate(timeout=120)
        assert comp.returncode == 0, err
    finally:
        stop(comp)
        stop(vehicle)
    return tlog, json.loads(summary.read_text()), json.loads(report.read_text())


def gain_decisions(steps: int, seed: int = 1) -> list[DecisionRecord]:
    """The gain decisions of the 7.1 mission flown in-process for ``steps`` (paper strategy)."""
    cfg = load_mission(MISSION)
    seen: dict = {}
    run_trial(cfg, load_world(WORLD, cfg.area), seed=seed, max_steps=steps, strategy="paper",
              on_step=lambda _, searcher: seen.update(searcher=searcher))
    return list(seen["searcher"].decision_log)


def vehicle_texts(texts: list[tuple[int, int, str]]) -> list[tuple[int, bytes]]:
    """``(time_ms, severity, text)`` as the vehicle's STATUSTEXT frames ``(time_ms, frame)``."""
    frames: list[bytes] = []

    class _Sink:
        def write(self, buf: bytes) -> None:
            frames.append(bytes(buf))

    enc = mavlink.MAVLink(_Sink(), srcSystem=1, srcComponent=1)
    out = []
    for time_ms, severity, text in texts:
        start = len(frames)
        send_statustext(enc, severity, text)
        out += [(time_ms, f) for f in frames[start:]]
    return out


def _frames(tlog: Path) -> list[tuple[float, bytes, int | None, str]]:
    """``(tlog timestamp s, raw frame, time_boot_ms or None, type)`` of every message in ``tlog``."""
    log = mavutil.mavlink_connection(str(tlog), notimestamps=False)
    out = []
    while (m := log.recv_match()) is not None:
        if m.get_type() != "BAD_DATA":
            out.append((m._timestamp, bytes(m.get_msgbuf()), getattr(m, "time_boot_ms", None),
                        m.get_type()))
    log.close()
    return out


def merge_by_vehicle_time(flight: Path, out: Path, extra: list[tuple[int, bytes]]) -> Path:
    """``flight``'s log with the ``(time_ms, frame)`` of ``extra`` each put in right after the
    message with which the vehicle's clock reached ``time_ms``; written to ``out``."""
    pending = sorted(extra, key=lambda e: e[0])
    now, i = -1, 0
    with open(out, "wb") as f:
        for ts, frame, t_ms, _ in _frames(flight):
            f.write(struct.pack(">Q", int(ts * 1e6)) + frame)
            now = max(now, t_ms if t_ms is not None else now)
            while i < len(pending) and pending[i][0] <= now:
                f.write(struct.pack(">Q", int(ts * 1e6)) + pending[i][1])
                i += 1
    return out
