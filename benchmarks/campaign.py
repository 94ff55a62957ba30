"""Campaign throughput: trials per minute with 1, 2 and all local workers, and on a Dask cluster.

    python benchmarks/campaign.py        # prints the results section (markdown)

One fixed campaign, small but real: the small mission (a 300 m cube of 100 m cells, three
targets, the paper's sonar and vehicle; about 520 steps a trial), ``TRIALS`` trials (seeds 0..),
paper strategy, run by :func:`harness.campaign.records` — what ``harness batch --workers N`` and
``--scheduler`` run. Local workers are forked per measurement, their start-up inside the time
(this process has run one trial first, so the kernels they inherit are loaded). The Dask rows run
on a ``distributed.LocalCluster`` of that many single-threaded worker processes (Dask's own
spawned processes), started and given one trial per worker before the clock starts, as a
cluster is up before a campaign is sent to it. Each figure is the best of ``ROUNDS`` rounds
(each round takes every row in turn, so that all rows share the machine's moods), the round
other processes on the machine slowed least; the load averages at the start and the end are
printed with the table. Scaling is throughput over (workers x the one-worker throughput).
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from companion.mission import load_mission  # noqa: E402
from harness.campaign import Trial, records, run  # noqa: E402
from sim_vehicle.world import load_world  # noqa: E402

MISSIONS = ROOT / "missions"
TRIALS = 32
ROUNDS = 5


def _trials(n: int, first: int = 0) -> list[Trial]:
    cfg = load_mission(MISSIONS / "small.mission.toml")
    world = load_world(MISSIONS / "small.world.toml", cfg.area)
    return [Trial({}, cfg, world, seed, "paper") for seed in range(first, first + n)]


def _timed(trials: list[Trial], **where: Any) -> dict[str, float]:
    t0 = time.perf_counter()
    done = sum(1 for _ in records(trials, **where))
    seconds = time.perf_counter() - t0
    return {"trials": done, "seconds": round(seconds, 2), "per_minute": round(60 * done / seconds, 1)}


def _dask_client(stack: contextlib.ExitStack, workers: int) -> Any:
    """A client of a new LocalCluster of ``workers`` single-threaded processes, warmed up."""
    from distributed import Client, LocalCluster

    cluster = stack.enter_context(LocalCluster(n_workers=workers, threads_per_worker=1,
                                               processes=True, dashboard_address=":0"))
    client = stack.enter_context(Client(cluster))
    client.gather(client.map(run, _trials(workers, first=1000), pure=False))  # one trial each
    return client


def measure(trials: int = TRIALS, rounds: int = ROUNDS) -> dict[str, Any]:
    """Throughput per backend and worker count, the best of ``rounds`` (each round takes every
    backend and count in turn): ``{"local": {W: {...}}, "dask": {W: {...}}, ...}`` with every
    round's wall time under ``"rounds"`` (no ``dask`` entry when dask is not installed)."""
    cores = os.cpu_count() or 1
    counts = sorted({1, 2, cores})
    campaign = _trials(trials)
    run(campaign[0])  # load the kernels (numba's cache) before the workers fork
    out: dict[str, Any] = {"cores": cores, "load_1min": round(os.getloadavg()[0], 2),
                           "trials": trials, "rounds": rounds}
    with contextlib.ExitStack() as stack:
        places: dict[tuple[str, int], dict[str, Any]] = {("local", w): {"workers": w} for w in counts}
        try:
            places.update({("dask", w): {"client": _dask_client(stack, w)} for w in counts})
        except ImportError:  # no dask: local rows only
            pass
        runs = [{place: _timed(campaign, **where) for place, where in places.items()}
                for _ in range(rounds)]
    out["load_1min_end"] = round(os.getloadavg()[0], 2)
    for place in places:
        best = max((r[place] for r in runs), key=lambda r: r["per_minute"])
        out.setdefault(place[0], {})[place[1]] = {**best, "rounds": [r[place]["seconds"]
                                                                     for r in runs]}
    return out


def section() -> tuple[str, dict]:
    """The markdown section and its raw figures."""
    raw = measure()
    lines = ["| where | workers | trials | wall (s) | trials / min | scaling |",
             "|---|---|---|---|---|---|"]
    for where in ("local", "dask"):
        rows = raw.get(where, {})
        for w, r in rows.items():
            scaling = r["per_minute"] / (w * rows[1]["per_minute"])
            lines.append(f"| {where} | {w} | {r['trials']} | {r['seconds']:.1f} | "
                         f"{r['per_minute']:.0f} | {scaling:.0%} |")
    text = "\n".join([
        f"{raw['trials']} trials of the small mission (300 m cube, 100 m cells, 3 targets, "
        "~520 steps each), paper strategy, through `harness.campaign.records` (what `harness "
        "batch --workers N` / `--scheduler` run). 'local' = forked worker processes, start-up "
        "included; 'dask' = a `distributed.LocalCluster` of single-threaded worker processes, "
        f"started and warmed before timing. Best of {raw['rounds']} rounds (every round's wall "
        "time in the raw records). Scaling = trials/min over (workers x the 1-worker figure). "
        f"{raw['cores']} cores, 1-minute load average {raw['load_1min']} at the start and "
        f"{raw['load_1min_end']} at the end (other processes share the cores).",
        "", *lines])
    return text, raw


if __name__ == "__main__":
    print(section()[0])
