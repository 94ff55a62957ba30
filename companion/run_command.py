"""``python -m companion run``: the companion process against a vehicle, with progress and a summary.

The arguments are declared here and added to the main parser by
:mod:`companion.cli`; :func:`run_command` runs :func:`companion.process.run_companion`
and prints the summary. Link failures (no heartbeat, a command refused or
unanswered, ``--give-up-after`` seconds of silence) are one ``error:`` line and exit
status 1; bad files or values exit 2 (as every subcommand). A vehicle that falls silent
is waited for, its link reopened, and the search carried on
(:mod:`companion.executive.mavlink`).

SIGINT (Ctrl-C) and SIGTERM (``systemctl stop``, ``docker stop``) stop the
search cleanly: the vehicle is told the ``--on-exit`` action, the summary,
the ``--json`` result and the ``--checkpoint`` are written, and the exit
status is 128 + the signal's number (130, 143). A second signal while that
happens ends the process at once.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import signal
import sys
from pathlib import Path

from companion.cli_args import ON_EXIT, add_verbosity, positive_int
from companion.progress import Progress, SearchBar
from companion.strategies import DEFAULT_STRATEGY, STRATEGIES

__all__ = ["add_run_arguments", "run_command"]


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        if not sep or not name:
            raise ValueError
        return name.strip().upper(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}") from None


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    """The ``run`` subcommand's options."""
    p.add_argument("--mission", required=True, type=Path, help="mission file (TOML)")
    p.add_argument("--connect", required=True, action="append", metavar="URL",
                   help="pymavlink connection string, e.g. udpin:127.0.0.1:14550, tcp:HOST:5760 or "
                        "/dev/ttyACM0,115200; repeat for several links (autopilot, sensors, ground "
                        "stations): the companion routes between them as MAVLink routes")
    p.add_argument("--baudrate", type=positive_int, default=115200,
                   help="serial baud rate for a device given without one (default 115200)")
    p.add_argument("--strategy", choices=sorted(STRATEGIES), default=DEFAULT_STRATEGY,
                   help="tour (default: the covering lanes flown as the maps say), paper (the "
                        "paper's gain function), hexlanes, tightlanes, lawnmower or coverage (section 7.2)")
    p.add_argument("--lockstep", action="store_true",
                   help="answer every step of a --lockstep software vehicle")
    p.add_argument("--tlog", type=Path, metavar="OUT", help="write every message sent and received")
    p.add_argument("--max-steps", type=positive_int, help="stop after this many steps")
    p.add_argument("--sysid", type=int, help="vehicle system id (default: the first autopilot's)")
    p.add_argument("--planner-pose", choices=("scan", "filter"), default="scan",
                   help="position the planner uses: the scan's sensor pose (default) or the "
                        "fused LOCAL_POSITION_NED estimate")
    p.add_argument("--watchdog", type=float, default=3.0, metavar="S",
                   help="hold after S vehicle seconds without scan or position (default 3)")
    p.add_argument("--on-done", choices=("hold", "surface"), default="hold",
                   help="what the vehicle does when the search is done (default hold)")
    p.add_argument("--param", type=_param, action="append", default=[], metavar="NAME=VALUE",
                   help="PARAM_SET before starting (repeatable), e.g. SIM_POS_NOISE=0")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="wall seconds to wait for the heartbeat and each command answer")
    p.add_argument("--link-timeout", type=float, default=30.0, metavar="S",
                   help="wall seconds without a message of the vehicle before it is said to be "
                        "silent (log, STATUSTEXT); the companion then waits for it, reopening a "
                        "TCP or serial link that closed, and carries on the search (default 30)")
    p.add_argument("--give-up-after", type=float, metavar="S",
                   help="end the run (exit 1) after S wall seconds of silence from the vehicle "
                        "(default: never give up)")
    p.add_argument("--signing-key", type=Path, metavar="FILE",
                   help="MAVLink 2 signing: sign with this 32-byte key, accept only signed messages")
    p.add_argument("--position-only", action="store_true",
                   help="bare position setpoints, without the planned velocity as feed-forward")
    p.add_argument("--checkpoint", type=Path, metavar="FILE",
                   help="keep the search state in FILE and resume from it after a crash or "
                        "stop: a checkpoint of the same, unfinished mission is carried on, one of "
                        "another mission is refused")
    p.add_argument("--checkpoint-every", type=positive_int, default=10, metavar="STEPS",
                   help="search steps between checkpoints (default 10; also written at the end)")
    p.add_argument("--on-exit", choices=ON_EXIT, default=ON_EXIT[0],
                   help="what the vehicle is told when the companion is stopped (SIGINT/SIGTERM) "
                        "mid-search: hold where it is (default), surface, or disarm")
    p.add_argument("--wait-start", action="store_true",
                   help="connect, then wait for a ground station's MAV_CMD_MISSION_START to the "
                        "companion's component before engaging the vehicle and searching "
                        "(default: start at once)")
    p.add_argument("--json", type=Path, metavar="OUT", help="write the summary here")
    add_verbosity(p)


def run_command(args: argparse.Namespace) -> int:
    """Run the companion as the parsed ``args`` say; print the summary; exit status."""
    from companion.mission import load_mission

    cfg = load_mission(args.mission)  # a bad mission file is told before the run machinery loads
    # the run machinery (dialect, pose filter, scipy) is imported here, not for ``run --help``
    from companion.checkpoint import CheckpointPolicy
    from companion.link import LinkError
    from companion.link.signing import load_key
    from companion.process import CompanionOptions, run_companion

    if args.max_steps is not None:
        cfg = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission,
                                                                   max_steps=args.max_steps))
    opts = CompanionOptions(
        connect=tuple(args.connect), baud=args.baudrate, strategy=args.strategy, sysid=args.sysid,
        lockstep=args.lockstep,
        tlog=args.tlog, planner_pose=args.planner_pose, watchdog=args.watchdog,
        on_done=args.on_done, params=tuple(args.param), timeout=args.timeout,
        link_timeout=args.link_timeout, give_up_after=args.give_up_after,
        signing_key=None if args.signing_key is None else load_key(args.signing_key),
        setpoint_velocity=not args.position_only, wait_start=args.wait_start)
    policy = None if args.checkpoint is None else CheckpointPolicy(args.checkpoint,
                                                                   args.checkpoint_every)
    n = cfg.mission.expected_targets
    stopped_by: list[int] = []

    def stop(signum: int, _frame: object) -> None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)  # a second signal ends the process at once
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        stopped_by.append(signum)
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    with Progress(100, f"{args.strategy} over MAVLink", enabled=False if args.quiet else None,
                  counts=False) as bar:
        search = SearchBar(bar, cfg.mission.max_steps, n, every=20)
        try:
            result = run_companion(cfg, opts, on_step=search.tick, checkpoint=policy,
                                   on_exit=args.on_exit)
            search.show(result.steps, len(result.found), result.coverage)
        except LinkError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:  # before the search started: nothing to save
            print("interrupted", file=sys.stderr)
            return 128 + (stopped_by[0] if stopped_by else signal.SIGINT)
    summary = result.summary()
    print(f"mission {cfg.name}, strategy {args.strategy}, vehicle system {summary['sysid']}: "
          f"{summary['steps']} steps ({summary['end']}), {summary['targets_confirmed']}/{n} "
          f"targets confirmed, {summary['false_suspects']} false suspects, coverage "
          f"{summary['coverage']:.0%}, path {summary['path_m']:.0f} m")
    print(f"link: {summary['messages_sent']} sent, {summary['messages_received']} received, "
          f"{summary['incomplete_scans']} incomplete scans, {summary['lost_scans']} lost, "
          f"{summary['backlog_scans']} folded in behind a newer one; pose "
          f"reports fused {summary['pose_accepted']}, gated out {summary['pose_rejected']}; "
          f"watchdog holds {summary['watchdog_trips']}")
    critical = [t for _, sev, t in result.statustexts if sev <= 2]
    if critical:
        print("vehicle CRITICAL: " + "; ".join(critical))
    if args.json is not None:
        args.json.write_text(json.dumps(summary, indent=1) + "\n")
    if stopped_by:
        print(f"stopped by {signal.Signals(stopped_by[0]).name}; vehicle told to {args.on_exit}",
              file=sys.stderr)
        return 128 + stopped_by[0]
    return 0
