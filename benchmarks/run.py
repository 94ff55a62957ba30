"""Regenerate benchmarks/RESULTS.md: the paper's experiments and the runner's speed.

    python benchmarks/run.py            # full run (100 Table-3 scenarios per strategy)
    python benchmarks/run.py --quick    # a smoke run with few trials (not for the page)

Sections:

1. Table 3 protocol (random 15 targets in the 800 m cube, Table 1 obstacles):
   ``paper``, ``coverage`` and ``lawnmower`` side by side over the same seeds.
   Model mismatch: the same protocol with the simulated sonar's true pd/pf
   apart from the mission's belief (0.9/0.1), ``paper`` and ``lawnmower``.
2. Section 7.3: per-target steps on the Table 4 world with attraction sources
   on and off (Table 5), and the total uncertainty every 600 steps averaged
   over 10 random scenarios (Table 6).
Every trial is the companion's mission executive over the simulator's models
(:func:`harness.runner.run_trial`), the loop the MAVLink companion runs too.

3. Speed: steps per second of the in-process runner, and the per-step latency
   of map update + decision for 100 m and 10 m cells (512 and 512,000 cells).
   The compiled per-scan kernels against the numpy reference (``benchmarks/kernels.py``).
   Campaign throughput (trials per minute) with 1, 2 and all local workers and on a Dask
   LocalCluster (``benchmarks/campaign.py``). Lockstep steps/s of the companion and the software
   vehicle as processes over MAVLink, and the command lines' start-up (``benchmarks/lockstep.py``).
4. Robustness: the pose filter over noise, outliers and dropouts
   (``benchmarks/pose_filter.py``), a companion killed mid-mission and resumed
   (``benchmarks/resume.py``), a mission under fuzz frames at both processes
   (``benchmarks/soak.py``), and, on request (``--only realworld``), ArduSub
   SITL and the hostile-link missions.

Every figure on the page comes from this script; nothing is typed in by hand
except the paper's own numbers and a few independent estimates under the same
sensor model (the Table 3 notes say how each was reached), labelled as such.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from unittest import mock

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks import campaign, kernels, lockstep, pose_filter, resume, soak  # noqa: E402
from companion.mission import load_mission  # noqa: E402
from companion.prior import PriorRegion  # noqa: E402
from companion.strategies import STRATEGIES  # noqa: E402
from companion.strategies.layouts import tight_layout  # noqa: E402
from harness.cli import _quantile, summarise  # noqa: E402
from harness.runner import TrialResult, run_mission, run_trial  # noqa: E402
from sim_vehicle.truth import check_truth_tables  # noqa: E402
from sim_vehicle.world import load_world, random_targets  # noqa: E402

MISSIONS = ROOT / "missions"
PAPER_TABLE3 = [4963, 2470, 8414, 3543, 4480, 3234, 5806, 4417, 3063, 2878]
PAPER_TABLE3_COVERAGE = [29065, 25805, 29040, 25723, 24289, 24188, 28989, 24595, 24272, 28701]
PAPER_TABLE5 = {"on": [42, 123, 345, 1373, 1846, 2538, 3123, 3440, 3651],
                "off": [41, 123, 346, 1235, 3037, 3375, 5345, 6769, 9857]}
PAPER_TABLE6 = {"on": [512, 467.456, 426.458, 389.529, 341.693, 306.947, 274.044],
                "off": [512, 467.456, 426.458, 389.529, 347.223, 315.897, 287.273]}


def _cfg(mission_file: str, **changes):
    cfg = load_mission(MISSIONS / mission_file)
    for section, values in changes.items():
        cfg = dataclasses.replace(cfg, **{section: dataclasses.replace(getattr(cfg, section),
                                                                       **values)})
    return cfg


def _job(args: tuple) -> dict:
    mission, world, seed, strategy, changes = args
    changes = dict(changes)
    truth = changes.pop("truth", {})  # the simulated sonar/motion/camera, apart from the belief
    prior = changes.pop("prior", None)  # PriorRegion, as a mission's [[prior]] gives them
    cfg = _cfg(mission, **changes)
    if prior is not None:
        cfg = dataclasses.replace(cfg, prior=tuple(prior))
    w = load_world(MISSIONS / world, cfg.area)
    w = dataclasses.replace(w, truth=check_truth_tables(truth, "benchmark"))
    try:
        return run_trial(cfg, w, seed=seed, strategy=strategy).to_json()
    except Exception as exc:  # a crashed trial is reported, not allowed to end the benchmark
        return {"seed": seed, "strategy": strategy, "error": f"{type(exc).__name__}: {exc}"}


def _run_many(jobs: list[tuple], workers: int, job: Callable[[tuple], dict] = _job) -> list[dict]:
    if workers <= 1:
        return [job(j) for j in jobs]
    with ProcessPoolExecutor(workers) as pool:
        return list(pool.map(job, jobs, chunksize=1))


def _ok(records: list[dict]) -> list[dict]:
    """The records of trials that ran to the end (crashed ones carry an "error")."""
    return [r for r in records if "error" not in r]


def _results(records: list[dict]) -> list[TrialResult]:
    return [TrialResult.from_json(r) for r in _ok(records)]


def _svg_strip(rows: list[tuple[str, list[int]]], path: Path, limit: int = 30000) -> None:
    """A strip plot (SVG, no plotting library): each trial's steps to all as a dot, one row per
    strategy, the mean as a bar and the p90 as a tick."""
    w, left, row_h, top = 900, 250, 34, 30

    def x(v: float) -> float:
        return left + (w - left - 20) * min(v, limit) / limit

    height = top + row_h * len(rows) + 40
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{height}" '
           'font-family="sans-serif" font-size="12">',
           f'<text x="{left}" y="18">steps to find all 15 targets (one dot per trial; bar: mean, '
           'tick: p90)</text>']
    for i, (label, values) in enumerate(rows):
        y = top + row_h * i + row_h / 2
        out.append(f'<text x="{left - 8}" y="{y + 4}" text-anchor="end">{label}</text>')
        for k, v in enumerate(values):
            jitter = ((k * 37) % 11 - 5) * 1.2
            out.append(f'<circle cx="{x(v):.1f}" cy="{y + jitter:.1f}" r="2.2" fill="#1f77b4" '
                       'fill-opacity="0.5"/>')
        if values:
            m, p90 = statistics.fmean(values), _quantile(values, 0.9)
            out.append(f'<line x1="{x(m):.1f}" x2="{x(m):.1f}" y1="{y - 12}" y2="{y + 12}" '
                       'stroke="#d62728" stroke-width="3"/>')
            out.append(f'<line x1="{x(p90):.1f}" x2="{x(p90):.1f}" y1="{y - 8}" y2="{y + 8}" '
                       'stroke="#2ca02c" stroke-width="2"/>')
    base = top + row_h * len(rows) + 10
    for v in range(0, limit + 1, 5000):
        out += [f'<line x1="{x(v):.1f}" x2="{x(v):.1f}" y1="{top}" y2="{base}" stroke="#ccc"/>',
                f'<text x="{x(v):.1f}" y="{base + 15}" text-anchor="middle">{v:,}</text>']
    out.append("</svg>")
    path.write_text("\n".join(out) + "\n")


#: (row label, strategy, mission changes, labels the row had before: for --reuse)
TABLE3_VARIANTS = [
    ("`paper` (sub-cell sample points)", "paper", {},
     ("`paper` (default: sub-cell sample points)",)),
    ("`paper`, cell-centre reading (`[sonar] sample_spacing = 100`)", "paper",
     {"sonar": {"sample_spacing": 100.0}}, ()),
    ("`coverage`", "coverage", {}, ()),
    ("`lawnmower` (36 lanes)", "lawnmower", {}, ("`lawnmower`",)),
    ("`hexlanes` (33 staggered lanes)", "hexlanes", {},
     ("`hexlanes` (33 staggered lanes: the strongest lane baseline)",)),
    ("`tightlanes` (the tour's 30 lanes end to end: the strongest lane baseline)", "tightlanes",
     {}, ()),
    ("`tour` (default: 30 freely placed lanes flown straight as the maps say, ending 0.4 R "
     "inside the faces)", "tour", {}, ()),
]


def table3(trials: int, workers: int, stored: dict | None = None) -> tuple[str, dict]:
    """``stored``: the raw records of an earlier run, by row label; a row with records of the
    same seeds there is not run again (``--reuse``) and says so."""
    rows, raw, plot = [], {}, []
    reused = []
    for label, strategy, changes, former in TABLE3_VARIANTS:
        t0 = time.perf_counter()
        old = next((stored[k] for k in (label, *former) if k in (stored or {})), None)
        if old is not None and sorted(r["seed"] for r in old) == list(range(trials)):
            recs, wall = old, "reused"
            reused.append(label)
        else:
            jobs = [("paper_table3.mission.toml", "paper_table3.world.toml", s, strategy, changes)
                    for s in range(trials)]
            recs = _run_many(jobs, workers)
            wall = f"{time.perf_counter() - t0:.0f} s"
        raw[label] = recs
        s = summarise(_results(recs))
        done = [r["steps_to_all"] for r in _ok(recs) if r["steps_to_all"] is not None]
        plot.append((label.split(" ")[0].strip("`"), done))
        crashed = [r["seed"] for r in recs if "error" in r]
        if crashed:
            label += f" (crashed: seeds {crashed})"
        rows.append(
            f"| {label} | {s['all_found']}/{len(recs)} | {s['steps_mean']} | "
            f"{s['steps_median']} | {s['steps_p90']} | {max(done, default='-')} | "
            f"{s['collisions']} | {s['left_area']} | "
            f"{s['false_suspects_mean']} | {s['min_clearance']} | {wall} |"
        )
    _svg_strip(plot, ROOT / "benchmarks" / "table3_steps.svg")
    text = "\n".join([
        f"Table 3 protocol: {trials} seeded scenarios (seeds 0..{trials - 1}), 15 random targets "
        "in the whole 800 m cube (at most one per 100 m cell, >= 10 m from obstacles), Table 1 "
        "obstacles, start (0, 0, 0), limit 60,000 steps. Steps to all = step at which the 15th "
        "target is confirmed by the camera.",
        "",
        "| strategy | all 15 found | mean | median | p90 | max | collisions | left area | "
        "false suspects / trial | min clearance (m) | wall time |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
        f"| paper's Table 3, its method (10 runs) | 10/10 | {statistics.fmean(PAPER_TABLE3):.0f} | "
        f"{statistics.median(PAPER_TABLE3):.0f} | - | - | - | - | - | - | - |",
        f"| paper's Table 3, full coverage (10 runs) | 10/10 | "
        f"{statistics.fmean(PAPER_TABLE3_COVERAGE):.0f} | "
        f"{statistics.median(PAPER_TABLE3_COVERAGE):.0f} | - | - | - | - | - | - | - |",
        "",
        "![steps to all per strategy](table3_steps.svg)",
        "",
        *(["Rows with wall time 'reused' were not run again (`--reuse`): their strategies did not "
           "change; their records are those stored from the earlier run."] if reused else []),
        "",
        "Independent references under the same sensor model, estimated outside this script and "
        "not measured here: coverage baseline ~24,300 steps; lawnmower at 141 m ~16,500; "
        "realistic floor ~13,500 (the best lane pattern: ~29 lanes of 100 m sonar disks cover "
        "the 800 m x 800 m section, an estimate); loose physical bound ~7,640 (a 100 m sonar "
        "sweeps at most pi 100^2 m^2 of new volume per metre flown).",
    ])
    return text, raw


def table5(seeds: int, workers: int) -> tuple[str, dict]:
    raw = {}
    for label, enabled in (("on", True), ("off", False)):
        jobs = [("paper_7_3.mission.toml", "paper_7_3.world.toml", s, "paper",
                 {"attraction": {"enabled": enabled}}) for s in range(seeds)]
        raw[label] = _run_many(jobs, workers)
    world = load_world(MISSIONS / "paper_7_3.world.toml")
    lines = ["| target | position | paper exp. 1 (on) | ours, on (median) | paper exp. 2 (off) | "
             "ours, off (median) |", "|---|---|---|---|---|---|"]
    for i, t in enumerate(world.targets):
        med = {}
        for label in ("on", "off"):
            vals = [r["found_steps"][i] for r in _ok(raw[label])]
            got = [v for v in vals if v is not None]
            med[label] = f"{statistics.median(got):.0f}" if got else "-"
            if len(got) < len(vals):
                med[label] += f" ({len(vals) - len(got)} missed)"
        lines.append(f"| Tar{i + 1} | {tuple(int(v) for v in t)} | {PAPER_TABLE5['on'][i]} | "
                     f"{med['on']} | {PAPER_TABLE5['off'][i]} | {med['off']} |")
    lines += ["", "The same runs by order of discovery (the paper's rows are in this order: its "
              "Tar2 at 123 steps cannot be Table 4's (434, 349, 238), 600 m from the start):", "",
              "| k-th target found | paper exp. 1 (on) | ours, on (median) | paper exp. 2 (off) | "
              "ours, off (median) |", "|---|---|---|---|---|"]
    ordered = {label: [sorted(v for v in r["found_steps"] if v is not None)
                       for r in _ok(raw[label])] for label in ("on", "off")}
    for k in range(len(world.targets)):
        med = {label: [o[k] for o in ordered[label] if len(o) > k] for label in ordered}
        cell = {label: f"{statistics.median(v):.0f}" if v else "-" for label, v in med.items()}
        lines.append(f"| {k + 1} | {PAPER_TABLE5['on'][k]} | {cell['on']} | "
                     f"{PAPER_TABLE5['off'][k]} | {cell['off']} |")
    alls = {k: [r.get("steps_to_all") for r in v] for k, v in raw.items()}
    summ = []
    for k, v in alls.items():
        got = [x for x in v if x is not None]
        summ.append(f"attraction {k}: all 9 found in {len(got)}/{len(v)} seeds, "
                    f"median steps to all {statistics.median(got) if got else '-'}")
    text = "\n".join([
        f"Section 7.3, Table 4 world (Table 1 obstacles), {seeds} sonar-noise seeds each; the "
        "paper's Table 5 is one run each. Per-target steps are the step at which that target was "
        "confirmed (median over seeds), in Table 4's numbering.",
        "", *lines, "", "; ".join(summ) + "."])
    return text, raw


def table6(scenarios: int, workers: int) -> tuple[str, dict]:
    raw = {}
    readings = {"sub-cell": {}, "centre": {"sonar": {"sample_spacing": 100.0}}}
    for reading, extra in readings.items():
        for label, enabled in (("on", True), ("off", False)):
            changes = {"attraction": {"enabled": enabled}, "mission": {"max_steps": 3600}, **extra}
            jobs = [("paper_table3.mission.toml", "paper_table3.world.toml", 1000 + s, "paper",
                     changes) for s in range(scenarios)]
            raw[f"{reading} {label}"] = _run_many(jobs, workers)
    keys = list(raw)
    lines = ["| step | paper, attraction on | paper, off | ours (sub-cell), on | ours (sub-cell), off "
             "| cell-centre reading, on | cell-centre reading, off |", "|---|---|---|---|---|---|---|"]
    for i in range(7):
        ours = []
        for key in keys:
            vals = [r["uncertainty"][i] for r in _ok(raw[key]) if len(r["uncertainty"]) > i]
            ours.append(f"{statistics.fmean(vals):.1f}" if len(vals) == scenarios else "-")
        lines.append(f"| {600 * i} | {PAPER_TABLE6['on'][i]} | {PAPER_TABLE6['off'][i]} | "
                     + " | ".join(ours) + " |")
    text = "\n".join([
        f"Table 6: total uncertainty (sum of mu, Eq. 18 with k = 1) every 600 steps, mean of "
        f"{scenarios} random 15-target scenarios (Table 3 protocol, seeds 1000..{1000 + scenarios - 1}), "
        "attraction on and off, for the default sub-cell map and for the paper's literal "
        "cell-centre reading (`[sonar] sample_spacing = 100`). A trial that finds all targets "
        "before 3600 steps stops early ('-' when any value is missing).",
        "", *lines])
    return text, raw


MISMATCH = [(0.9, 0.1), (0.8, 0.1), (0.7, 0.1), (0.9, 0.2), (0.8, 0.2), (0.7, 0.2)]


def mismatch(trials: int, workers: int) -> tuple[str, dict]:
    """Model mismatch: the simulated sonar's true pd/pf differ from the mission's 0.9/0.1."""
    raw, rows = {}, []
    base: dict[str, float | None] = {}
    for pd, pf in MISMATCH:
        for strategy in ("paper", "lawnmower"):
            truth = {"sonar": {"pd": pd, "pf": pf}}
            jobs = [("paper_table3.mission.toml", "paper_table3.world.toml", s, strategy,
                     {"truth": truth}) for s in range(trials)]
            recs = _run_many(jobs, workers)
            key = f"pd {pd} pf {pf} {strategy}"
            raw[key] = recs
            res = _results(recs)
            s = summarise(res)
            found = [sum(f is not None for f in r.found_steps) for r in res]
            if (pd, pf) == MISMATCH[0]:
                base[strategy] = s["steps_mean"]
            slower = ("-" if s["steps_mean"] is None or not base.get(strategy)
                      else f"{s['steps_mean'] / base[strategy]:.2f}x")
            ended = statistics.fmean(r.steps for r in res)
            crashed = len(recs) - len(res)
            rows.append(
                f"| {pd} | {pf} | `{strategy}` | {s['all_found']}/{len(recs)}"
                f"{f' ({crashed} crashed)' if crashed else ''} | "
                f"{statistics.fmean(found):.2f} | {min(found)} | {s['steps_mean']} | {slower} | "
                f"{s['steps_p90']} | {ended:,.0f} | {s['false_suspects_mean']} | "
                f"{sum(r.false_confirmations for r in res)} | {s['collisions']} |")
    text = "\n".join([
        f"Table 3 protocol (seeds 0..{trials - 1}, Table 1 obstacles, limit 60,000 steps); the "
        "mission file, i.e. what the companion believes, says pd = 0.9 and pf = 0.1 throughout; "
        "the simulated sonar's true pd and pf are set apart from it (the world's `[sonar]` "
        "table). Steps to all: trials that found all 15; 'slower' against the matched row of "
        "the same strategy; 'steps at end': when the run ended (all found, the search gave up "
        "or the limit). A false confirmation is a target the companion confirmed where no true "
        "target is (the camera makes no errors, so any would come from the companion).",
        "",
        "| true pd | true pf | strategy | all 15 found | targets found (mean) | fewest found | "
        "steps to all (mean) | slower | p90 | steps at end (mean) | false suspects / trial | "
        "false confirmations | collisions |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        *rows])
    return text, raw


#: (label, world file, expected targets, the simulator's truth apart from the belief)
STRESS = [
    ("targets near all eight corners", "stress_corners.world.toml", 8, {}),
    ("dense obstacle field (27 spheres), 15 random targets", "stress_obstacles.world.toml", 15, {}),
    ("no targets at all", "stress_empty.world.toml", 0, {}),  # its mission: stress_empty
    ("Table 3, true pf 0.2 (believed 0.1)", "paper_table3.world.toml", 15,
     {"sonar": {"pf": 0.2}}),
    ("Table 3, true pd 0.7 (believed 0.9)", "paper_table3.world.toml", 15,
     {"sonar": {"pd": 0.7}}),
]
STRESS_STRATEGIES = ("tour", "tightlanes", "hexlanes", "lawnmower", "paper")


def stress(trials: int, workers: int) -> tuple[str, dict]:
    """The shipped stress worlds, every strategy, seeds 0..trials-1."""
    raw, rows = {}, []
    for label, world, expected, truth in STRESS:
        for strategy in STRESS_STRATEGIES:
            changes = {"mission": {"expected_targets": expected}, "truth": truth}
            jobs = [("paper_table3.mission.toml", world, s, strategy, changes)
                    for s in range(trials)]
            recs = _run_many(jobs, workers)
            raw[f"{label} {strategy}"] = recs
            res = _results(recs)
            # steps to all when there are targets; the steps to the end otherwise
            ends = [r.steps_to_all if expected else r.steps for r in res]
            done = [e for e in ends if e is not None]
            found = sum(r.steps_to_all is not None for r in res) if expected else len(res)
            rows.append(
                f"| {label} | `{strategy}` | {found}/{len(recs)} | "
                f"{f'{statistics.fmean(done):,.0f}' if done else '-'} | "
                f"{f'{max(done):,}' if done else '-'} | "
                f"{statistics.fmean(r.unseen for r in res) if res else 0:,.1f} | "
                f"{sum(r.false_confirmations for r in res)} | {sum(r.collisions for r in res)} |")
    text = "\n".join([
        f"Worlds the project ships (`missions/stress_*.world.toml`) and Table 3 with a sonar "
        f"worse than believed; mission `paper_table3` (800 m cube, start (0, 0, 0), limit 60,000 "
        f"steps), seeds 0..{trials - 1} (the vehicle's noise; the random targets where the world "
        "draws them). 'Steps' is the step the last target was confirmed, or, with no targets, "
        "the step the search ended by itself (mean and worst over the trials that got there). "
        "'Unseen at the end': the status map's sample points (64 a cell, 32,768 in all) no scan "
        "ever had in range when the mission ended (mean over the trials; with targets the "
        "mission ends at the last one, and what is left unseen then is no loss).",
        "",
        "| world | strategy | all found (or ended) | steps (mean) | steps (worst) | "
        "unseen at the end (sample points) | false confirmations | collisions |",
        "|---|---|---|---|---|---|---|---|",
        *rows])
    return text, raw


#: the prior benchmark's likely box: a fifth of the 800 m cube, away from the start corner
PRIOR_BOX = ((400.0, 400.0, 0.0), (800.0, 800.0, 640.0))
PRIOR_INSIDE = 12  # of the 15 targets: 80 % in the box, as the prior says
#: the prior a mission told it carries: the box at weight 16 ((0.8 / 0.2) / (0.2 / 0.8))
PRIOR_TOLD = PriorRegion(16.0, lo=PRIOR_BOX[0], hi=PRIOR_BOX[1])
EMPTY_TRIALS = 4  # the prior over the world with no targets (as the stress section's seeds)
UNKNOWN_TRIALS = 8  # the prior trials again, with no known number of targets


def _prior_job(args: tuple) -> dict:
    """One Table 3 trial whose targets follow the prior: 12 in :data:`PRIOR_BOX`, 3 outside it
    (``args``: seed, strategy, told, and optionally ``expected_targets`` for the mission)."""
    seed, strategy, told, *expected = args
    cfg = _cfg("paper_table3.mission.toml",
               **({"mission": {"expected_targets": expected[0]}} if expected else {}))
    if told:
        cfg = dataclasses.replace(cfg, prior=(PRIOR_TOLD,))
    w = load_world(MISSIONS / "paper_table3.world.toml", cfg.area)
    rng = np.random.default_rng(10_000 + seed)
    inside = random_targets(rng, PRIOR_INSIDE, cfg.area, w, region=PRIOR_BOX, one_per_cell_of=100.0)
    outside = np.zeros((0, 3))
    while len(outside) < 15 - PRIOR_INSIDE:
        c = random_targets(rng, 1, cfg.area, w)
        if not PRIOR_TOLD.contains(c)[0]:
            outside = np.vstack([outside, c])
    world = dataclasses.replace(w, random=None, targets=np.vstack([inside, outside]))
    return run_trial(cfg, world, seed=seed, strategy=strategy).to_json()


def prior(trials: int, workers: int) -> tuple[str, dict]:
    """Targets drawn from a concentrated prior: the tour told it, the tour not told, the lanes."""
    raw, rows = {}, []
    for label, strategy, told in (("`tour`, told the prior", "tour", True),
                                  ("`tour`, not told", "tour", False),
                                  ("`tightlanes`", "tightlanes", False),
                                  ("`hexlanes`", "hexlanes", False),
                                  ("`paper`", "paper", False)):
        recs = _run_many([(s, strategy, told) for s in range(trials)], workers, _prior_job)
        raw[label] = recs
        per_target = [f for r in recs for f in r["found_steps"] if f is not None]
        missed = sum(f is None for r in recs for f in r["found_steps"])
        done = [r["steps_to_all"] for r in recs if r["steps_to_all"] is not None]
        rows.append((label, statistics.fmean(per_target), missed,
                     statistics.fmean(done) if done else None, len(done), len(recs)))
    # the same prior over the world with no targets: the mission must see everything to end
    empty = []
    for label, strategy, told in (("`tour`, told the prior", "tour", True),
                                  ("`tour`, not told", "tour", False),
                                  ("`tightlanes`", "tightlanes", False)):
        recs = _run_many([("paper_table3.mission.toml", "stress_empty.world.toml", s, strategy,
                           {"mission": {"expected_targets": 0}, "prior": (PRIOR_TOLD,) if told else ()})
                          for s in range(EMPTY_TRIALS)], workers)
        raw[f"no targets, {label}"] = recs
        res = _results(recs)
        empty.append(f"{label} {statistics.fmean(r.steps for r in res):,.0f} (worst "
                     f"{max(r.steps for r in res):,}, false confirmations "
                     f"{sum(r.false_confirmations for r in res)})")
    # the prior trials with no known number of targets: the mission must see everything
    unknown = []
    for label, strategy, told in (("`tour`, told the prior", "tour", True),
                                  ("`tour`, not told", "tour", False),
                                  ("`tightlanes`", "tightlanes", False)):
        recs = _run_many([(s, strategy, told, 0) for s in range(UNKNOWN_TRIALS)], workers,
                         _prior_job)
        raw[f"no known number, {label}"] = recs
        found = [f for r in recs for f in r["found_steps"] if f is not None]
        last = [r["steps_to_all"] for r in recs if r["steps_to_all"] is not None]
        unknown.append(f"{label} {statistics.fmean(found):,.0f} (the last found at "
                       f"{statistics.fmean(last):,.0f}; all found in {len(last)}/{len(recs)})")
    lanes = min(r[1] for r in rows if r[0] in ("`tightlanes`", "`hexlanes`"))  # the better lanes
    table = [f"| {label} | {mean:,.0f} | {lanes / mean:.2f}x | {missed} | "
             f"{'-' if to_all is None else f'{to_all:,.0f}'} | {n}/{total} |"
             for label, mean, missed, to_all, n, total in rows]
    text = "\n".join([
        f"The Table 3 mission and obstacles, seeds 0..{trials - 1}; per trial 15 targets, "
        f"{PRIOR_INSIDE} drawn in the box {PRIOR_BOX[0]} .. {PRIOR_BOX[1]} (a fifth of the cube, "
        "away from the start) and the rest outside it: 80 % of the targets in 20 % of the "
        "volume. 'Told the prior': the mission carries `[[prior]]` with that box at weight 16 "
        "((0.8 / 0.2) / (0.2 / 0.8)); the others fly the same worlds without it. 'Per-target "
        "step': the mean step at which a target was confirmed, over every target found; "
        "'better' is the better lane pattern's mean (of `tightlanes` and `hexlanes`) over this "
        "row's.",
        "",
        "| strategy | per-target step (mean) | better than the lanes | targets missed | "
        "steps to all (mean) | all found |",
        "|---|---|---|---|---|---|",
        *table,
        "",
        f"The same box told over the stress world with no targets at all (no known number of "
        f"targets: the mission ends once it is sure; seeds 0..{EMPTY_TRIALS - 1}), steps to the "
        f"end: {'; '.join(empty)}.",
        "",
        f"The prior trials (seeds 0..{UNKNOWN_TRIALS - 1}) with no known number of targets "
        "(`expected_targets = 0`: told the prior, the tour flies whole lanes, the likely ones "
        f"first), per-target step (mean): {'; '.join(unknown)}."])
    return text, raw


#: steps of the section 7.1 mission flown through the hostile proxy (:func:`realworld`)
HOSTILE_STEPS = 600


def realworld(ardusub: str | None) -> tuple[str, dict]:
    """ArduSub SITL (when its binary is given) and the lossy-link lockstep mission."""
    import subprocess
    import tempfile

    from harness.links import lockstep_mission
    from harness.proxy import Impairment

    raw: dict = {}
    lines: list[str] = []
    if ardusub and os.path.exists(ardusub):
        for label, extra in (("feed-forward (default)", []),
                             ("bare positions (`--position-only`, 300 steps)",
                              ["--position-only", "--max-steps", "300"])):
            with tempfile.TemporaryDirectory() as tmp:
                subprocess.run([sys.executable, "-m", "harness.sitl", "--ardusub", ardusub,
                                "--out", tmp, "--isolate", *extra], cwd=ROOT, capture_output=True,
                               timeout=900)
                r = json.loads((Path(tmp) / "result.json").read_text())
            raw[f"ardusub {label}"] = r
            m, c = r.get("measured", {}), r.get("companion") or {}
            lines.append(f"| ArduSub SITL, {label} | {c.get('targets_confirmed', '-')}/3 | "
                         f"{c.get('end', '-')} | {c.get('steps', '-')} | {m.get('guided_at_s', '-')} | "
                         f"{m.get('mean_speed', '-')} / {m.get('planned_speed', '-')} "
                         f"({100 * m.get('speed_ratio', 0):.0f} %) | "
                         f"{m.get('scans_lost_or_incomplete_pct', '-')} % |")
    hostile = Impairment(loss=0.2, duplicate=0.05, delay=0.0, jitter=0.3)
    # through the proxy every lockstep exchange waits for the delayed frames (~0.5 s a step):
    # the 7.1 mission's first HOSTILE_STEPS only (whole, it took more than 45 minutes)
    for name, n, limit in (("small", 3, None), ("paper_7_1", 15, HOSTILE_STEPS)):
        for label, imp in (("clean link", None),
                           ("20 % loss, 5 % duplicates, 0-300 ms jitter", hostile)):
            with tempfile.TemporaryDirectory() as tmp:
                try:
                    r = lockstep_mission(MISSIONS / f"{name}.mission.toml",
                                         MISSIONS / f"{name}.world.toml", Path(tmp), seed=1,
                                         impairment=imp, wall_timeout=3600.0, max_steps=limit)
                except TimeoutError as exc:
                    lines.append(f"| `{name}`, lockstep, {label} | stalled: {exc} | | | | | |")
                    continue
            raw[f"{name} {label}"] = r
            c, t = r["companion"], r["truth"] or {}
            lost = 100.0 * (c["lost_scans"] + c["incomplete_scans"]) / max(c["steps"], 1)
            clean = raw.get(f"{name} clean link")
            ratio = "" if imp is None or clean is None or limit is not None else \
                f" ({c['steps'] / clean['companion']['steps']:.2f}x clean)"
            shown = label if limit is None else f"{label}, the first {limit:,} steps"
            lines.append(f"| `{name}`, software vehicle, lockstep, {shown} | {r['found']}/{n} | "
                         f"{c['end']} | {c['steps']}{ratio} | - | collisions "
                         f"{t.get('collisions', '-')}, wall {r['wall_s']:.0f} s | {lost:.1f} % |")
    text = "\n".join([
        "The companion as deployed: `python -m companion run` with the MAVLink backend. ArduSub "
        "SITL (`python -m harness.sitl`, `missions/sitl_small`: a 200 m x 200 m slab 40 m deep, 3 "
        "targets; ArduSub's own autopilot at `--speedup 10`, the sonar as the sensors-only "
        "component on its own link, the companion started before ArduSub has a position; the "
        "planned speed is ArduSub's WPNAV_SPEED, 1 m/s). The software vehicle in lockstep on "
        "`missions/small` (300 m cube, 3 targets, 1 obstacle) and the section 7.1 mission (15 "
        f"targets; its first {HOSTILE_STEPS:,} steps), seed 1, clean and through the hostile-link "
        "proxy (both directions impaired; "
        "every lockstep exchange waits for the delayed frames, hence the wall time).",
        "",
        "| run | targets | end | steps | GUIDED at (sim s) | mean speed / planned (m/s) | "
        "scans lost or incomplete |",
        "|---|---|---|---|---|---|---|",
        *lines])
    return text, raw


def _latency(mission: str, steps: int, strategy: str = "paper", prior: bool = False) -> dict:
    """Per-step latency of the core (map update + decision + planning) and runner speed
    (``prior``: the mission carries the prior benchmark's box, :data:`PRIOR_BOX`).

    The searcher's set-up is timed first; then a 300-step flight of another one (not
    timed), so that compiled kernels are loaded (or compiled) and caches are warm; then the
    timed mission, wall clock and this process's CPU time (the machine may be shared: CPU
    time is what the mission itself cost).
    """
    cfg = _cfg(mission)
    if prior:
        cfg = dataclasses.replace(cfg, prior=(PRIOR_TOLD,))
    world = load_world(MISSIONS / "paper_7_1.world.toml", cfg.area)
    built = []
    with tempfile.TemporaryDirectory() as empty, mock.patch.dict(os.environ,
                                                                 COMPANION_CACHE_DIR=empty):
        for _ in range(2):  # a first process on this machine, then a later one
            tight_layout.cache_clear()
            t0 = time.perf_counter()
            searcher = STRATEGIES[strategy](cfg)
            built.append(time.perf_counter() - t0)
    run_mission(STRATEGIES[strategy](cfg), cfg, world, seed=7, max_steps=300)
    t0, c0 = time.perf_counter(), time.process_time()
    rec, _ = run_mission(searcher, cfg, world, seed=7, max_steps=steps, timing=True)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    core_ms = np.array(rec.core_seconds) * 1e3
    return {
        "cells": searcher.grid.n_cells,
        "build_s": built[0],
        "build_cached_s": built[1],
        "steps": rec.steps,
        "core_mean_ms": float(core_ms.mean()),
        "core_p50_ms": float(np.percentile(core_ms, 50)),
        "core_p99_ms": float(np.percentile(core_ms, 99)),
        "core_max_ms": float(core_ms.max()),
        "steps_per_s": rec.steps / wall,
        "steps_per_cpu_s": rec.steps / cpu,
    }


def speed(steps: int) -> tuple[str, dict]:
    from companion.kernels import backend

    load = os.getloadavg()[0]
    raw = {f"{cells} `{strategy}`{', with a prior' if prior else ''}":
           _latency(mission, n, strategy, prior)
           for strategy, prior in (("paper", False), ("tour", False), ("tour", True))
           for cells, mission, n in (("100 m", "paper_7_1.mission.toml", steps),
                                     ("10 m", "fine_10m.mission.toml", max(steps // 10, 300)))}
    lines = ["| cells, strategy | grid cells | searcher built (s): first / cached | steps timed | "
             "runner steps/s (sonar + core + kinematics): wall / CPU | core mean (ms) | "
             "the rest of a step, mean (ms) | core p50 (ms) | core p99 (ms) | core max (ms) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for k, v in raw.items():
        lines.append(f"| {k} | {v['cells']:,} | {v['build_s']:.2f} / {v['build_cached_s']:.2f} | "
                     f"{v['steps']} | "
                     f"{v['steps_per_s']:,.0f} / {v['steps_per_cpu_s']:,.0f} | "
                     f"{v['core_mean_ms']:.3f} | {1e3 / v['steps_per_s'] - v['core_mean_ms']:.3f} | "
                     f"{v['core_p50_ms']:.3f} | {v['core_p99_ms']:.3f} | {v['core_max_ms']:.1f} |")
    text = "\n".join([
        f"One core, section 7.1 world (seed 7), kernels: {backend()}. 'searcher built': "
        "the strategy's set-up before the first step (the tour's lane layout, a numerical "
        "descent, and its segment map: every sample point's lane and segment), first with an "
        "empty disk cache (the first mission over this section on a machine), then with the "
        "layout the first kept there (every later process). 'core' = map "
        "update + suspects + decision + planning for one step (`Searcher.step`); runner = the "
        "whole in-process mission (mission executive, "
        "simulated sonar, autopilot and kinematics), after a 300-step flight that is not timed "
        "(kernels loaded, caches warm); wall clock and the process's CPU time (they differ when "
        f"other work shares the machine: 1-minute load average {load:.1f} on "
        f"{os.cpu_count()} CPUs at the start). 'With a prior': the mission carries the prior "
        f"section's box {PRIOR_BOX[0]} .. {PRIOR_BOX[1]} at weight 16 (the tour then weighs "
        "every way in at each decision, and a likely hole against the runs: a decision step "
        "costs more, 'core mean' is the cost amortised over the steps). 'The rest of a step': "
        "the runner's wall time per step less the core's mean (the simulated sonar, the "
        "autopilot and kinematics, the safety checks, the mission executive). Aims: >= 20,000 "
        "steps/s at 100 m cells (0.05 ms for the whole step), <= 5 ms p99 per step at 10 m; "
        "<= 10 ms per step at 10 m, amortised.",
        "", *lines])
    return text, raw


TITLES = {"table3": "Table 3 protocol: steps to find all 15 targets",
          "mismatch": "Model mismatch: the true sonar is not what the mission assumes",
          "stress": "Stress worlds: corners, dense obstacles, no targets, a worse sonar",
          "prior": "A prior: targets where the mission says they are likely",
          "realworld": "Real autopilot and lossy link",
          "table5": "Table 5: attraction sources on and off, per target",
          "table6": "Table 6: total uncertainty every 600 steps",
          "speed": "Speed",
          "pose_filter": "Pose filter: fused against raw over noise, outliers and dropouts",
          "resume": "Crash and resume",
          "soak": "Hostile input: a mission under 100,000 fuzz frames at each process",
          "kernels": "Compiled per-scan kernels (numba) against the numpy reference",
          "campaign": "Campaign throughput: local workers and a Dask cluster",
          "lockstep": "Lockstep over MAVLink: the companion and the software vehicle as processes",
          "startup": "Start-up: the command lines' wall time and memory"}


def render(saved: dict, out: Path, store_name: str, quick: bool) -> None:
    """Write the results page from the stored sections."""
    page = ["# Benchmark results", "",
            f"Generated by `python benchmarks/run.py{' --quick' if quick else ''}` "
            f"(sections can be redone alone with `--only NAME`; `--render` rebuilds this page "
            f"from the stored sections) on {platform.machine()} / Python "
            f"{platform.python_version()} / numpy {np.__version__}. Raw records: "
            f"`benchmarks/{store_name}`.", ""]
    for name in ("table3", "stress", "prior", "mismatch", "realworld", "resume", "soak",
                 "pose_filter", "table5", "table6", "speed", "kernels", "campaign", "lockstep",
                 "startup"):
        if name in saved:
            page += [f"## {TITLES[name]}", "",
                     f"_Measured {saved[name]['date']}, {saved[name]['seconds']} s._", "",
                     saved[name]["text"], ""]
    out.write_text("\n".join(page))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="few trials, for a smoke run")
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "RESULTS.md")
    ap.add_argument("--only", choices=list(TITLES), action="append")
    ap.add_argument("--trials", type=int, help="Table 3 scenarios (default 100; fewer to compare "
                    "against the stored records without replacing them, with --out elsewhere)")
    ap.add_argument("--reuse", action="store_true",
                    help="table3: keep the stored records of rows run before with the same seeds "
                         "(only for strategies that have not changed since)")
    ap.add_argument("--render", action="store_true", help="only rebuild the page from the stored sections")
    ap.add_argument("--ardusub", default=os.environ.get("ARDUSUB_BIN"),
                    help="ArduSub SITL binary for the real-autopilot rows (default $ARDUSUB_BIN)")
    args = ap.parse_args()
    n3, n5, n6, nm, ns = (4, 2, 2, 2, 600) if args.quick else (100, 10, 10, 20, 6000)
    n_stress = 2 if args.quick else 4
    # the per-target mean has a long tail: more seeds (the tour's prior constants were chosen
    # on seeds 0-39, lanes.PRIOR_REACH; 40-79 were not used to choose them)
    n_prior = 2 if args.quick else 80
    n3 = args.trials or n3
    # realworld only on request (--only realworld): it needs ArduSub SITL, and its lossy-link
    # missions take a wall-clock hour (every lockstep exchange waits for the delayed frames)
    todo = args.only or ["speed", "kernels", "campaign", "pose_filter", "resume", "soak", "table6",
                         "table5", "mismatch", "stress", "prior", "table3", "lockstep", "startup"]
    store = args.out.parent / ("results-quick.json" if args.quick else "results.json")
    saved = json.loads(store.read_text()) if store.exists() and (args.only or args.render) else {}
    if args.render:
        render(saved, args.out, store.name, args.quick)
        return 0
    stored3 = saved.get("table3", {}).get("raw") if args.reuse else None
    for name in todo:
        t0 = time.perf_counter()
        fn = {"table3": lambda: table3(n3, args.workers, stored3),
              "table5": lambda: table5(n5, args.workers),
              "table6": lambda: table6(n6, args.workers), "speed": lambda: speed(ns),
              "mismatch": lambda: mismatch(nm, args.workers),
              "stress": lambda: stress(n_stress, args.workers),
              "prior": lambda: prior(n_prior, args.workers),
              "realworld": lambda: realworld(args.ardusub),
              "pose_filter": pose_filter.section, "resume": resume.section,
              "soak": soak.section, "kernels": kernels.section, "campaign": campaign.section,
              "lockstep": lockstep.lockstep_section, "startup": lockstep.startup_section}[name]
        text, raw = fn()
        saved[name] = {"text": text, "raw": raw, "date": time.strftime("%Y-%m-%d %H:%M"),
                       "seconds": round(time.perf_counter() - t0)}
        print(f"{name}: {saved[name]['seconds']} s", file=sys.stderr)
        print(text, file=sys.stderr)
        store.write_text(json.dumps(saved, indent=1))
    render(saved, args.out, store.name, args.quick)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
