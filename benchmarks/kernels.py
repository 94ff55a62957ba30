"""The per-scan kernels: numpy reference against numba, in-process steps/s and per-step latency.

    python benchmarks/kernels.py        # prints the results section (markdown)

Both backends (:mod:`companion.kernels`) fly the same mission in the same
process, one after the other: the section 7.1 world (seed 7), paper strategy,
on 100 m cells (``paper_7_1``, whole in-process runner: steps/s) and on 10 m
cells (``fine_10m``, the core's per-step latency, ``Searcher.step``: map
update, suspects, decision, planning), in wall-clock and CPU time. Before
timing, each backend flies 300 steps first so numba's compile (or cache load)
is not counted.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from companion import kernels  # noqa: E402
from companion.mission import load_mission  # noqa: E402
from companion.strategies import STRATEGIES  # noqa: E402
from harness.runner import run_mission  # noqa: E402
from sim_vehicle.world import load_world  # noqa: E402

MISSIONS = ROOT / "missions"
STEPS_100M = 3000
STEPS_10M = 300


def _run(mission: str, steps: int) -> dict:
    cfg = load_mission(MISSIONS / mission)
    world = load_world(MISSIONS / "paper_7_1.world.toml", cfg.area)
    run_mission(STRATEGIES["paper"](cfg), cfg, world, seed=7, max_steps=300)  # compile / load
    searcher = STRATEGIES["paper"](cfg)
    t0, c0 = time.perf_counter(), time.process_time()
    rec, _ = run_mission(searcher, cfg, world, seed=7, max_steps=steps, timing=True)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    core_ms = np.array(rec.core_seconds) * 1e3
    return {"cells": searcher.grid.n_cells, "steps": rec.steps, "steps_per_s": rec.steps / wall,
            "steps_per_cpu_s": rec.steps / cpu,
            "core_p50_ms": float(np.percentile(core_ms, 50)),
            "core_p99_ms": float(np.percentile(core_ms, 99))}


def section() -> tuple[str, dict]:
    """The markdown section and its raw figures, per backend (numba only when installed)."""
    before = kernels.backend()
    load = os.getloadavg()[0]
    raw: dict[str, dict] = {}
    try:
        for name in kernels.BACKENDS:
            try:
                kernels.set_backend(name)
            except ValueError:  # numba not installed
                continue
            raw[name] = {"100 m": _run("paper_7_1.mission.toml", STEPS_100M),
                         "10 m": _run("fine_10m.mission.toml", STEPS_10M)}
    finally:
        kernels.set_backend(before)
    lines = ["| kernels | 100 m: runner steps/s, wall / CPU | 100 m: core p50 / p99 (ms) | "
             "10 m: runner steps/s, wall / CPU | 10 m: core p50 / p99 (ms) |",
             "|---|---|---|---|---|"]
    for name, r in raw.items():
        a, b = r["100 m"], r["10 m"]
        lines.append(f"| {name} | {a['steps_per_s']:,.0f} / {a['steps_per_cpu_s']:,.0f} | "
                     f"{a['core_p50_ms']:.3f} / {a['core_p99_ms']:.3f} | "
                     f"{b['steps_per_s']:,.0f} / {b['steps_per_cpu_s']:,.0f} | "
                     f"{b['core_p50_ms']:.3f} / {b['core_p99_ms']:.3f} |")
    text = "\n".join([
        f"One core, section 7.1 world (seed 7), paper strategy; {STEPS_100M} steps at 100 m cells "
        f"(512 cells), {STEPS_10M} at 10 m (512,000 cells). 'runner' = the whole in-process "
        "mission (simulated sonar, executive, kinematics); 'core' = `Searcher.step` (map "
        "update, suspects, decision, planning). numpy is the reference implementation; numba "
        "the compiled per-scan kernels (`AUV_KERNELS`), compile time excluded. Wall clock and the "
        "process's CPU time (they differ when other work shares the machine: 1-minute load "
        f"average {load:.1f} on {os.cpu_count()} CPUs at the start).",
        "", *lines])
    return text, raw


if __name__ == "__main__":
    print(section()[0])
