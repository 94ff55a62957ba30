"""Crash and resume: a companion killed mid-mission, started again, against the same mission whole.

    python benchmarks/resume.py        # prints the results section (markdown)

``python -m companion run --checkpoint FILE --checkpoint-every 1`` against the software vehicle,
both as processes over UDP (:func:`harness.links.interrupted_mission`): once uninterrupted, once
SIGKILLed when its checkpoint holds half the uninterrupted mission's steps and started again with
the same command. Steps are the vehicle's (the steps it flew, those the dead companion missed
included). Lockstep is deterministic (same seed, same mission); in real time (``--speedup 25``)
the vehicle flies on while the companion restarts, and the two runs differ by timing as well.
At ``--speedup 50`` with one of the two cores kept busy by a second process (a busy loop), the
companion cannot keep up: scans wait while it takes a step, and it folds them into its maps
and plans from the newest ('backlog scans').

A checkpoint holds the mission record, every step's position and setpoint with it, so it
grows with the mission: :func:`write_ms` times writing one (``companion.checkpoint.save``,
best of :data:`WRITES`) for the ``tour`` search of ``missions/small`` after 100 steps, with
records of :data:`RECORDS` steps (random positions and setpoints, a camera request every 7th).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from harness.links import interrupted_mission  # noqa: E402

MISSIONS = ROOT / "missions"
#: (mission, targets, lockstep, speedup, one core kept busy)
CASES = (("small", 3, True, 25.0, False), ("small", 3, False, 25.0, False),
         ("small", 3, False, 50.0, True))
#: step records in the checkpoints :func:`write_ms` times, and the writes timed of each
RECORDS = (0, 3_000, 12_000)
WRITES = 5


def write_ms() -> dict[int, float]:
    """Wall ms to write a checkpoint with each of :data:`RECORDS` step records (module doc)."""
    import time

    import numpy as np

    from companion.checkpoint import Checkpoint, save
    from companion.executive.executive import StepRecord
    from companion.mission import load_mission
    from companion.strategies import STRATEGIES
    from harness.runner import run_mission
    from sim_vehicle.world import load_world

    cfg = load_mission(MISSIONS / "small.mission.toml")
    searcher = STRATEGIES["tour"](cfg)
    record, _ = run_mission(searcher, cfg, load_world(MISSIONS / "small.world.toml", cfg.area),
                            seed=1, max_steps=100)
    rng = np.random.default_rng(0)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in RECORDS:
            record.records = [StepRecord(i, float(i), rng.random(3), rng.random(3), "search",
                                         rng.random(3) if i % 7 == 0 else None)
                              for i in range(n)]
            ckpt = Checkpoint("benchmark", "tour", searcher, record)
            times = []
            for _ in range(WRITES):
                t0 = time.perf_counter()
                save(Path(tmp) / "c.ckpt", ckpt)
                times.append(time.perf_counter() - t0)
            out[n] = round(1e3 * min(times), 1)
    return out


def _row(name: str, n: int, clock: str, label: str, r: dict, whole: dict | None) -> str:
    c, t = r["companion"] or {}, r["truth"] or {}
    extra = "" if whole is None else f" ({100 * (t['steps'] / whole['truth']['steps'] - 1):+.1f} %)"
    return (f"| `{name}` | {clock} | {label} | "
            f"{c.get('targets_confirmed', '-')}/{n} | {c.get('end', '-')} | "
            f"{c.get('resumed_at_step') or '-'} | {t.get('steps', '-')}{extra} | "
            f"{c.get('backlog_scans', '-')} | {t.get('collisions', '-')} |")


def section() -> tuple[str, dict]:
    raw: dict = {}
    rows = []
    for name, n, lockstep, speedup, busy in CASES:
        mission, world = MISSIONS / f"{name}.mission.toml", MISSIONS / f"{name}.world.toml"
        clock = "lockstep" if lockstep else \
            f"real time x{speedup:g}" + (", one core busy" if busy else "")
        hog = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if busy else None
        try:
            with tempfile.TemporaryDirectory() as tmp:
                whole = interrupted_mission(mission, world, Path(tmp) / "whole", kill_at=None,
                                            lockstep=lockstep, speedup=speedup,
                                            wall_timeout=1800.0)
                half = (whole["companion"] or {}).get("steps", 0) // 2
                cut = interrupted_mission(mission, world, Path(tmp) / "cut",
                                          kill_at=max(half, 1), lockstep=lockstep,
                                          speedup=speedup, wall_timeout=1800.0)
        finally:
            if hog is not None:
                hog.kill()
                hog.wait()
        raw[f"{name} {clock}"] = {"whole": whole, "killed at half": cut}
        rows += [_row(name, n, clock, "uninterrupted", whole, None),
                 _row(name, n, clock, "SIGKILL at half, restarted", cut, whole)]
    raw["checkpoint_write_ms"] = writes = write_ms()
    intro, costs = (__doc__ or "").split("\n\n", 2)[2].strip().split("\n\n")
    text = "\n".join([
        intro.replace("\n", " "), "",
        "| mission | clock | run | targets | end | resumed at step | vehicle steps | "
        "backlog scans | collisions |",
        "|---|---|---|---|---|---|---|---|---|", *rows, "",
        costs.replace("\n", " ").replace(":func:`write_ms`", "`benchmarks/resume.py`'s `write_ms`")
        .replace(":data:`WRITES`", str(WRITES)).replace(" of :data:`RECORDS` steps", ""), "",
        "| step records | " + " | ".join(f"{n:,}" for n in writes) + " |",
        "|---|" + "---|" * len(writes),
        "| write (ms) | " + " | ".join(f"{v:.1f}" for v in writes.values()) + " |"])
    return text, raw


if __name__ == "__main__":
    print(section()[0])
