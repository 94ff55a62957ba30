"""Command line of the harness (installed: ``auv-harness``): ``python -m harness batch ...``
(in-process missions), ``python -m harness proxy ...`` (a hostile UDP link, :mod:`harness.proxy`)
and ``python -m harness up ...`` (one SITL loopback mission with ground-station ports,
:mod:`harness.up`).

``batch`` runs a campaign of missions (the companion's mission executive over the
simulator's models): every configuration of its ``--sweep`` (:mod:`harness.sweep`) times every
trial, in local worker processes or on a Dask cluster (:mod:`harness.campaign`), with a progress
bar over the whole campaign and a summary table at the end. With ``--json OUT`` each trial's
record is written as it finishes (:mod:`harness.results`) and the same command run again
resumes the campaign, running only the trials not in OUT. Ctrl-C or SIGTERM stops it (exit
130 / 143) with every finished trial kept. Errors in files or arguments, all checked before a
trial runs, are one line on stderr and exit status 2. ``batch`` and ``up`` take ``-q`` (warnings
only, no progress bar; ``up`` hands it to the companion) and ``-v`` (debug messages too), as
the companion's commands do.

Read so: a swept field is written into the mission file's tables as if the file said so; a
field the command line sets (``[mission] expected_targets`` from the world,
``max_steps`` with ``--max-steps``, ``enabled`` of ``[attraction]``/``[revisit]`` with
``--no-attraction``/``--no-revisit``) cannot also be swept. ``--no-attraction`` and
``--no-revisit`` turn a table off; without them the mission file's ``enabled`` holds.

Start-up stays small: what only ``batch`` runs (the campaign runner and with it the executive,
the simulator and the MAVLink dialect) is imported when a campaign starts, so ``--help`` and
``up``/``proxy`` do not load it.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import os
import signal
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from companion.cli_args import (
    add_verbosity,
    add_version,
    configure_logging,
    positive_int,
    prog_name,
    quiet_broken_pipe,
)
from companion.config import AreaParams
from companion.mission import read_toml
from companion.params import ConfigError, from_mapping
from companion.progress import Progress, SearchBar
from companion.strategies import DEFAULT_STRATEGY, STRATEGIES
from harness import proxy, up
from harness.results import ResultsFile, digest, trial_key
from harness.sweep import configurations, parse_sweep
from sim_vehicle.world import RandomTargets, World, empty_world_warning, load_world

if TYPE_CHECKING:
    from harness.campaign import Trial
    from harness.runner import TrialResult

__all__ = ["main", "build_parser", "configure", "campaign_header", "summarise"]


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
        description="Run a campaign of missions in-process (1 step = 1 s = 2 m): --trials seeds "
                    "for each --sweep configuration, on local workers or a Dask cluster, "
                    "and summarise them.",
    )
    b.add_argument("--mission", required=True, type=Path, help="mission file (TOML): the belief")
    g = b.add_mutually_exclusive_group(required=True)
    g.add_argument("--world", type=Path,
                   help="world file (TOML): targets, obstacles and the simulator's truth")
    g.add_argument("--random-targets", type=positive_int, metavar="N",
                   help="N random targets in the whole area, no obstacles")
    b.add_argument("--trials", type=positive_int, default=1,
                   help="missions to run (per configuration; default 1)")
    b.add_argument("--seed", type=int, default=0, help="seed of the first trial; trial i uses seed+i")
    b.add_argument("--strategy", choices=sorted(STRATEGIES), default=DEFAULT_STRATEGY,
                   help="tour (default: the covering lanes flown as the maps say), paper (the "
                        "paper's gain function), hexlanes, tightlanes, lawnmower or coverage (section 7.2)")
    b.add_argument("--no-attraction", action="store_true", help="attraction sources off (7.3 exp. 2)")
    b.add_argument("--no-revisit", action="store_true", help="revisit pheromone off")
    b.add_argument("--max-steps", type=positive_int, help="give up after this many steps")
    b.add_argument("--sweep", action="append", default=[], metavar="TABLE.FIELD=V1,V2,...",
                   help="run every trial for each of these values of a mission-file field "
                        "(e.g. sonar.pd=0.7,0.9); several: every combination")
    where = b.add_mutually_exclusive_group()
    where.add_argument("--workers", type=positive_int, default=os.cpu_count() or 1, metavar="N",
                       help="local worker processes (default: all cores, %(default)s here)")
    where.add_argument("--scheduler", metavar="tcp://HOST:8786",
                       help="run the trials on this Dask distributed cluster instead "
                            "(needs the campaign extra: dask[distributed])")
    b.add_argument("--json", type=Path, metavar="OUT",
                   help="write every trial's record here as it finishes (JSON Lines); the same "
                        "command again resumes the campaign, running only the missing trials")
    b.add_argument("--overwrite", action="store_true",
                   help="replace OUT even if it holds another campaign's results")
    add_verbosity(b)
    proxy.add_parser(sub)
    up.add_parser(sub)
    return p


def _world(args: argparse.Namespace, area: AreaParams) -> World:
    """The ``--world`` file checked against ``area``, or the ``--random-targets`` protocol."""
    if args.world is not None:
        return load_world(args.world, area)
    empty = World(targets=np.zeros((0, 3)), obstacle_centres=np.zeros((0, 3)),
                  obstacle_radii=np.zeros(0), name="random")
    spec = from_mapping(RandomTargets, {"count": args.random_targets}, "--random-targets")
    return dataclasses.replace(empty, random=spec)


def _set_by_options(args: argparse.Namespace) -> dict[str, str]:
    """The mission fields this ``batch`` invocation's options set (they cannot be swept)."""
    fields = {"mission.expected_targets": "the world's targets"}
    for name, option, given in (("mission.max_steps", "--max-steps", args.max_steps is not None),
                                ("attraction.enabled", "--no-attraction", args.no_attraction),
                                ("revisit.enabled", "--no-revisit", args.no_revisit)):
        if given:
            fields[name] = option
    return fields


def configure(args: argparse.Namespace) -> list[Trial]:
    """Every trial of a ``batch`` invocation, configuration by configuration (raises
    ConfigError or ValueError before anything runs)."""
    from harness.campaign import Trial

    sweeps = [parse_sweep(text) for text in args.sweep]
    set_by = _set_by_options(args)
    for sw in sweeps:
        if sw.name in set_by:
            raise ValueError(f"--sweep {sw.name}: set by {set_by[sw.name]}, cannot be swept")
    trials: list[Trial] = []
    worlds: dict[AreaParams, World] = {}
    for assignment, cfg in configurations(read_toml(args.mission), str(args.mission), sweeps):
        if cfg.area not in worlds:
            worlds[cfg.area] = _world(args, cfg.area)
            warning = empty_world_warning(worlds[cfg.area], cfg.mission.expected_targets)
            if warning and len(worlds) == 1:
                print(warning, file=sys.stderr)
        world = worlds[cfg.area]
        n = world.random.count if world.random is not None else len(world.targets)
        mission = dataclasses.replace(cfg.mission, expected_targets=n,
                                      max_steps=args.max_steps or cfg.mission.max_steps)
        cfg = dataclasses.replace(
            cfg, mission=mission,
            attraction=dataclasses.replace(cfg.attraction,
                                           enabled=cfg.attraction.enabled and not args.no_attraction),
            revisit=dataclasses.replace(cfg.revisit, enabled=cfg.revisit.enabled and not args.no_revisit),
        )
        trials += [Trial(assignment, cfg, world, args.seed + i, args.strategy)
                   for i in range(args.trials)]
    return trials


def campaign_header(args: argparse.Namespace) -> dict[str, Any]:
    """What makes two ``batch`` runs the same campaign (:mod:`harness.results`): the strategy,
    the mission and world files' contents and the options that change every trial."""
    return {"strategy": args.strategy,
            "mission": digest(read_toml(args.mission)),
            "world": None if args.world is None else digest(read_toml(args.world)),
            "random_targets": args.random_targets, "max_steps": args.max_steps,
            "no_attraction": args.no_attraction, "no_revisit": args.no_revisit}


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


def _config_table(rows: list[tuple[dict[str, Any], dict]]) -> str:
    """One line per configuration: its swept values and its summary."""
    names = list(rows[0][0])
    width = {n: max(len(n), *(len(str(a[n])) for a, _ in rows)) for n in names}
    cols = {"trials": "trials", "all found": "all_found", "mean": "steps_mean",
            "median": "steps_median", "p90": "steps_p90", "coll": "collisions",
            "left": "left_area", "false/trial": "false_suspects_mean"}
    widths = [*(width[n] for n in names), *(max(len(c), 7) for c in cols)]
    head = " ".join(f"{c:>{w}}" for c, w in zip([*names, *cols], widths, strict=True))
    lines = [head, "-" * len(head)]
    for a, s in rows:
        cells = [*(a[n] for n in names), *("-" if s[k] is None else s[k] for k in cols.values())]
        lines.append(" ".join(f"{str(c):>{w}}" for c, w in zip(cells, widths, strict=True)))
    return "\n".join(lines)


def _interrupt(signum: int, _frame: object) -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # a second signal ends the process at once
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    raise KeyboardInterrupt(signum)


def _run_campaign(args: argparse.Namespace, trials: list[Trial],
                  store: ResultsFile | None) -> list[tuple[dict[str, Any], list[TrialResult]]]:
    """Run the trials ``store`` does not hold yet under the progress bar (over the steps when
    the campaign is one mission in this process, else over the trials); each configuration's
    results, in the order planned."""
    from harness.campaign import connect, records
    from harness.runner import TrialResult

    planned = {trial_key(t.config, t.seed) for t in trials}
    found = {k: r for k, r in (store.done if store else {}).items() if k in planned}
    todo = [t for t in trials if trial_key(t.config, t.seed) not in found]
    enabled = None if not args.quiet else False
    per_step = len(trials) == 1 and len(todo) == 1 and args.scheduler is None
    with contextlib.ExitStack() as stack:
        client = None if args.scheduler is None else stack.enter_context(connect(args.scheduler))
        if store is not None:
            stack.enter_context(store)
        if per_step:
            t = trials[0]
            bar = stack.enter_context(Progress(100, f"{t.strategy} seed {t.seed}", enabled=enabled,
                                               counts=False))
            search = SearchBar(bar, t.cfg.mission.max_steps, t.cfg.mission.expected_targets,
                               every=50)
            stream = records(todo, on_step=search.tick)
        else:
            bar = stack.enter_context(Progress(len(trials), f"{args.strategy} trials",
                                               enabled=enabled))
            bar.set(len(found), f"{len(found)} already done" if found else None)
            stream = records(todo, workers=args.workers, client=client)
        for record in stack.enter_context(contextlib.closing(stream)):
            found[trial_key(record["config"], record["seed"])] = record
            if store is not None:
                store.add(record)
            if per_step:
                search.show(record["steps"], sum(f is not None for f in record["found_steps"]),
                            record["coverage"])
            else:
                bar.update(1, note=f"last: {record['steps_to_all'] or 'not all found'}")
        by_config: dict[str, tuple[dict[str, Any], list[TrialResult]]] = {}
        for t in trials:
            key = trial_key(t.config, t.seed)
            by_config.setdefault(key[0], (t.config, []))[1].append(TrialResult.from_json(found[key]))
        if store is not None:
            for config, results in by_config.values():
                store.add_summary(config, summarise(results))
    return list(by_config.values())


def _report(args: argparse.Namespace, trials: list[Trial],
            results: list[tuple[dict[str, Any], list[TrialResult]]]) -> None:
    """The trials' table (one configuration) or the configurations' table (a sweep)."""
    t = trials[0]
    print(f"mission {t.cfg.name}, world {t.world.name}, strategy {args.strategy}")
    if len(results) == 1:
        print(_table(results[0][1], summarise(results[0][1])))
    else:
        print(_config_table([(config, summarise(r)) for config, r in results]))


def _batch(args: argparse.Namespace) -> int:
    trials = configure(args)
    store = None if args.json is None else ResultsFile(args.json, campaign_header(args),
                                                       overwrite=args.overwrite)
    previous = {s: signal.signal(s, _interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        _report(args, trials, _run_campaign(args, trials, store))
    except KeyboardInterrupt as exc:
        signum = exc.args[0] if exc.args else signal.SIGINT
        kept = "nothing kept (no --json)" if store is None else \
            f"{len(store.done)} finished trials are in {args.json}; the same command resumes"
        print(f"\ninterrupted: {kept}", file=sys.stderr)
        return 128 + int(signum)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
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
