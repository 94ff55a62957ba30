"""Command line of the harness (installed: ``auv-harness``): ``python -m harness batch ...``
(in-process missions), ``python -m harness proxy ...`` (a hostile UDP link, :mod:`harness.proxy`)
and ``python -m harness up ...`` (one SITL loopback mission with ground-station ports,
:mod:`harness.up`).

``batch`` runs missions in-process (the companion's mission executive over the
simulator's models), prints a progress bar and a summary table, and can
write JSON. Errors in files or arguments are one line on stderr and exit
status 2. ``batch`` and ``up`` take ``-q`` (warnings only, no progress bar; ``up`` hands it
to the companion) and ``-v`` (debug messages too), as the companion's commands do.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from companion.cli_args import (
    add_verbosity,
    add_version,
    configure_logging,
    positive_int,
    prog_name,
    quiet_broken_pipe,
)
from companion.config import MissionConfig
from companion.mission import load_mission
from companion.params import ConfigError, from_mapping
from companion.progress import Progress, SearchBar
from companion.strategies import DEFAULT_STRATEGY, STRATEGIES
from harness import proxy, up
from harness.runner import TrialResult, run_trial
from sim_vehicle.world import RandomTargets, World, empty_world_warning, load_world

__all__ = ["main", "build_parser", "configure", "summarise"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=prog_name("harness"),
        description="The companion's search and the software vehicle's models, joined in-process.",
    )
    add_version(p)
    sub = p.add_subparsers(dest="command", required=True)
    b = sub.add_parser(
        "batch",
        help="run missions in-process with the simulator's models",
        description="Run N missions in-process (1 step = 1 s = 2 m) and summarise them.",
    )
    b.add_argument("--mission", required=True, type=Path, help="mission file (TOML): the belief")
    g = b.add_mutually_exclusive_group(required=True)
    g.add_argument("--world", type=Path,
                   help="world file (TOML): targets, obstacles and the simulator's truth")
    g.add_argument("--random-targets", type=positive_int, metavar="N",
                   help="N random targets in the whole area, no obstacles")
    b.add_argument("--trials", type=positive_int, default=1, help="missions to run (default 1)")
    b.add_argument("--seed", type=int, default=0, help="seed of the first trial; trial i uses seed+i")
    b.add_argument("--strategy", choices=sorted(STRATEGIES), default=DEFAULT_STRATEGY,
                   help="tour (default: the covering lanes flown as the maps say), paper (the "
                        "paper's gain function), hexlanes, lawnmower or coverage (section 7.2)")
    b.add_argument("--no-attraction", action="store_true", help="attraction sources off (7.3 exp. 2)")
    b.add_argument("--no-revisit", action="store_true", help="revisit pheromone off")
    b.add_argument("--max-steps", type=positive_int, help="give up after this many steps")
    b.add_argument("--json", type=Path, metavar="OUT", help="write every trial's record here")
    add_verbosity(b)
    proxy.add_parser(sub)
    up.add_parser(sub)
    return p


def configure(args: argparse.Namespace) -> tuple[MissionConfig, World]:
    """Mission config and world for a ``batch`` invocation (raises ConfigError)."""
    cfg = load_mission(args.mission)
    if args.world is not None:
        world = load_world(args.world, cfg.area)
        warning = empty_world_warning(world, cfg.mission.expected_targets)
        if warning:
            print(warning, file=sys.stderr)
        n = world.random.count if world.random is not None else len(world.targets)
    else:
        empty = World(targets=np.zeros((0, 3)), obstacle_centres=np.zeros((0, 3)),
                      obstacle_radii=np.zeros(0), name="random")
        spec = from_mapping(RandomTargets, {"count": args.random_targets}, "--random-targets")
        world = dataclasses.replace(empty, random=spec)
        n = args.random_targets
    mission = dataclasses.replace(cfg.mission, expected_targets=n)
    if args.max_steps is not None:
        mission = dataclasses.replace(mission, max_steps=args.max_steps)
    cfg = dataclasses.replace(
        cfg,
        mission=mission,
        attraction=dataclasses.replace(cfg.attraction, enabled=not args.no_attraction),
        revisit=dataclasses.replace(cfg.revisit, enabled=not args.no_revisit),
    )
    return cfg, world


def _quantile(values: Sequence[float], q: float) -> float:
    s = sorted(values)
    i = min(len(s) - 1, max(0, round(q * (len(s) - 1))))
    return s[i]


def summarise(results: list[TrialResult]) -> dict:
    """Aggregate figures over trials: steps to all targets (mean/median/p90), safety, suspects."""
    done = [r.steps_to_all for r in results if r.steps_to_all is not None]
    return {
        "trials": len(results),
        "all_found": len(done),
        "steps_mean": round(statistics.fmean(done), 1) if done else None,
        "steps_median": statistics.median(done) if done else None,
        "steps_p90": _quantile(done, 0.9) if done else None,
        "collisions": sum(r.collisions for r in results),
        "left_area": sum(r.left_area for r in results),
        "false_suspects_mean": round(statistics.fmean(r.false_suspects for r in results), 2),
        "min_clearance": min(r.min_clearance for r in results),
    }


def _clearance(metres: float, width: int = 0) -> str:
    """A clearance for the table: metres, or "-" when there was no obstacle to clear (inf)."""
    return f"{metres:>{width}.1f}" if math.isfinite(metres) else f"{'-':>{width}}"


def _table(results: list[TrialResult], summary: dict) -> str:
    head = f"{'seed':>6} {'found':>7} {'steps_to_all':>12} {'path_m':>9} {'false':>5} " \
           f"{'clear_m':>8} {'coll':>4}"
    lines = [head, "-" * len(head)]
    for r in results:
        found = sum(f is not None for f in r.found_steps)
        lines.append(
            f"{r.seed:>6} {found:>3}/{r.targets:<3} {str(r.steps_to_all or '-'):>12} "
            f"{r.path_length:>9.0f} {r.false_suspects:>5} {_clearance(r.min_clearance, 8)} "
            f"{r.collisions:>4}"
        )
    lines.append("-" * len(head))
    steps = (f"mean {summary['steps_mean']}, median {summary['steps_median']}, "
             f"p90 {summary['steps_p90']}") if summary["all_found"] else "- (no trial found all)"
    clear = summary["min_clearance"]
    lines.append(
        f"all found in {summary['all_found']}/{summary['trials']} trials; steps to all: {steps}; "
        f"collisions {summary['collisions']}, left area {summary['left_area']}, "
        f"false suspects/trial {summary['false_suspects_mean']}, min clearance "
        + (f"{clear:.1f} m" if math.isfinite(clear) else "- (no obstacle)")
    )
    return "\n".join(lines)


def _batch(args: argparse.Namespace) -> int:
    cfg, world = configure(args)
    results: list[TrialResult] = []
    enabled = None if not args.quiet else False
    if args.trials == 1:
        with Progress(100, f"{args.strategy} seed {args.seed}", enabled=enabled,
                      counts=False) as bar:
            search = SearchBar(bar, cfg.mission.max_steps, cfg.mission.expected_targets, every=50)
            r = run_trial(cfg, world, seed=args.seed, strategy=args.strategy, on_step=search.tick)
            search.show(r.steps, sum(f is not None for f in r.found_steps), r.coverage)
            results.append(r)
    else:
        with Progress(args.trials, f"{args.strategy} trials", enabled=enabled) as bar:
            for i in range(args.trials):
                r = run_trial(cfg, world, seed=args.seed + i, strategy=args.strategy)
                results.append(r)
                bar.update(1, note=f"last: {r.steps_to_all or 'not all found'}")
    summary = summarise(results)
    print(f"mission {cfg.name}, world {world.name}, strategy {args.strategy}")
    print(_table(results, summary))
    if args.json is not None:
        payload = {"mission": str(args.mission), "world": str(args.world) if args.world else None,
                   "strategy": args.strategy, "attraction": not args.no_attraction,
                   "revisit": not args.no_revisit,
                   "summary": {k: None if isinstance(v, float) and not math.isfinite(v) else v
                               for k, v in summary.items()},  # JSON has no inf
                   "trials": [r.to_json() for r in results]}
        args.json.write_text(json.dumps(payload, indent=1))
    return 0


@quiet_broken_pipe
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args)
    try:
        return {"proxy": proxy.run, "up": up.run}.get(args.command, _batch)(args)
    except (ConfigError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
