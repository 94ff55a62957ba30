"""``python -m harness up``: a whole SITL loopback mission from one command.

It starts the vehicle — the bundled software vehicle, or with ``--ardusub BIN``
ArduPilot's ArduSub SITL plus the software vehicle's sensors-only component —
and the companion (``python -m companion run``) with a link to the vehicle, a
``udpout:`` link to each ``--gcs-port`` on 127.0.0.1, a telemetry log and a
checkpoint in ``--out``. The companion routes between its links, so a ground
station listening on such a port (QGroundControl does on 14550;
``mavproxy.py --master udpin:127.0.0.1:14550 --target-system 1``, which also shows the
companion's STATUSTEXT) sees the vehicle and the companion and can talk to both. It
prints where to connect, the companion's progress shows in the terminal, and it ends
when the mission does, or on Ctrl-C/SIGTERM: then the companion is stopped first with SIGTERM (the vehicle is
told to hold, the summary and checkpoint are written) and the vehicle after it
(it writes its report). The same command with the same ``--out`` carries on a
stopped search from its checkpoint. Last, the review page is made from the log.

What ``--out`` holds at the end: ``companion.tlog``, ``companion.json`` (the
summary), ``vehicle.json`` (the vehicle's or sensors' ground-truth report),
``review.html`` (and the review's text, ``review.txt``), ``search.ckpt`` and
the children's output (``*.log``). The exit status is the companion's (0: the
mission ended), or 130/143 when the command itself was stopped.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import FrameType

from companion.cli_args import add_verbosity, positive_int
from companion.mission import load_mission
from harness.links import free_udp_port
from harness.stack import (
    ROOT,
    Child,
    ardusub_mission,
    can_isolate,
    companion,
    run_isolated,
    run_stack,
    software_vehicle,
)
from sim_vehicle.world import load_world

__all__ = ["add_parser", "run", "plan", "connect_block"]

DEFAULT_GCS_PORT = 14550
#: what ``--out`` holds at the end, each with what it is
OUTPUTS = {"companion.tlog": "telemetry log", "companion.json": "companion summary",
           "vehicle.json": "vehicle report", "review.html": "review page"}


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _port(text: str) -> int:
    value = int(text)
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be a UDP port 1..65535, got {text}")
    return value


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``up`` subcommand to a command line's subparsers."""
    p = sub.add_parser(
        "up", help="one SITL loopback mission: vehicle, companion and ground-station ports",
        description="Start the software vehicle (or ArduSub SITL with the sensors-only "
                    "component) and the companion, with UDP ports for a ground station; end with "
                    "the mission or Ctrl-C, leaving the log, summary, vehicle report and review "
                    "page in --out.")
    p.add_argument("--mission", required=True, type=Path, help="mission file (TOML): the belief")
    p.add_argument("--world", required=True, type=Path,
                   help="world file (TOML): targets, obstacles and the simulator's truth")
    p.add_argument("--ardusub", type=Path, metavar="BIN",
                   help="ArduSub SITL binary: fly ArduSub with the sensors-only component")
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--speedup", type=_positive, default=1.0, metavar="N",
                       help="run the vehicle N times faster than real time (default 1)")
    clock.add_argument("--lockstep", action="store_true",
                       help="the software vehicle waits for the companion every step")
    p.add_argument("--gcs-port", type=_port, action="append", metavar="PORT",
                   help=f"UDP port on 127.0.0.1 a ground station listens on (repeatable; default "
                        f"{DEFAULT_GCS_PORT})")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="folder for the log, summary, report, checkpoint and review page "
                        "(default runs/up-DATE-TIME)")
    p.add_argument("--seed", type=int, default=0, help="the vehicle's random seed (default 0)")
    p.add_argument("--max-steps", type=positive_int, help="the companion stops after this many steps")
    p.add_argument("--isolate", action="store_true",
                   help="with --ardusub: run in a private network namespace (unshare -n; a ground "
                        "station must then run inside it too)")
    add_verbosity(p)
    return p


def plan(args: argparse.Namespace, out: Path) -> list[Child]:
    """The processes of the mission ``args`` describe, in starting order; the companion is named
    "companion"."""
    gcs = [f"udpout:127.0.0.1:{port}" for port in args.gcs_port]
    extra = ["--checkpoint", str(out / "search.ckpt"),
             *(("--max-steps", str(args.max_steps)) if args.max_steps is not None else ()),
             *(("-v",) if args.verbose else ("-q",) if args.quiet else ())]
    report = out / "vehicle.json"
    if args.ardusub is not None:
        return ardusub_mission(args.ardusub, args.mission, args.world, out, speedup=args.speedup,
                               seed=args.seed, report=report, gcs=gcs, extra=extra)
    link = free_udp_port()
    return [companion(args.mission, [f"udpin:127.0.0.1:{link}", *gcs], out,
                      lockstep=args.lockstep, extra=extra, settle=0.5),
            software_vehicle(args.mission, args.world, f"udpout:127.0.0.1:{link}", report,
                             seed=args.seed, lockstep=args.lockstep, speedup=args.speedup,
                             output=out / "vehicle.log")]


def connect_block(args: argparse.Namespace, out: Path) -> str:
    """What the user is told before the mission starts: what runs, where to connect, the log
    and how to stop."""
    vehicle = f"ArduSub SITL ({args.ardusub}) + sensors-only component" if args.ardusub \
        else "software vehicle"
    clock = "lockstep" if args.lockstep else f"speedup {args.speedup:g}"
    lines = [f"harness up: {vehicle} ({clock}) + companion, mission {args.mission}"]
    lines += [f"  GCS:  connect QGroundControl/MAVProxy to udp:127.0.0.1:{port}  "
              f"(mavproxy.py --master udpin:127.0.0.1:{port} --target-system 1)"
              for port in args.gcs_port]
    lines += [f"  tlog: {out / 'companion.tlog'}",
              f"  stop: Ctrl-C (the vehicle holds; summary, report and review page go to {out})"]
    return "\n".join(lines)


def _review(args: argparse.Namespace, out: Path) -> None:
    tlog = out / "companion.tlog"
    if not tlog.exists():
        return
    with (out / "review.txt").open("w") as text:
        subprocess.run([sys.executable, "-m", "companion", "review", str(tlog), "--mission",
                        str(args.mission), "--html", str(out / "review.html")],
                       cwd=ROOT, stdout=text, stderr=subprocess.STDOUT, check=False)


def run(args: argparse.Namespace) -> int:
    """Run the ``up`` subcommand (see the module notes). Raises ``ConfigError``/``ValueError``
    for bad files or options, before anything starts."""
    if args.isolate and args.ardusub is None:
        raise ValueError("--isolate is for --ardusub (ArduSub listens on every interface)")
    if args.ardusub is not None:
        if args.lockstep:
            raise ValueError("--lockstep is the software vehicle's; ArduSub SITL runs with --speedup")
        if not args.ardusub.is_file():
            raise ValueError(f"ArduSub SITL binary {args.ardusub}: no such file")
    load_world(args.world, load_mission(args.mission).area)  # bad files: one line, nothing started
    if args.isolate:
        if not can_isolate():
            raise ValueError("--isolate: unshare -n does not work here")
        inner = [a for a in sys.argv[1:] if a != "--isolate"]
        return run_isolated(["-m", "harness", *inner])
    args.gcs_port = args.gcs_port or [DEFAULT_GCS_PORT]
    out = (args.out or Path("runs") / time.strftime("up-%Y%m%d-%H%M%S")).resolve()
    out.mkdir(parents=True, exist_ok=True)
    args.mission, args.world = args.mission.resolve(), args.world.resolve()
    if args.ardusub is not None:
        args.ardusub = args.ardusub.resolve()
    print(connect_block(args, out), flush=True)
    stopped_by = [signal.SIGINT]  # a KeyboardInterrupt is SIGINT unless the handler says SIGTERM

    def stop(signum: int, frame: FrameType | None) -> None:
        stopped_by[0] = signal.Signals(signum)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)
    stopped: signal.Signals | None = None
    try:
        status = run_stack(plan(args, out), "companion")
    except KeyboardInterrupt:
        stopped = stopped_by[0]
        status = 128 + stopped
    finally:
        signal.signal(signal.SIGTERM, previous)
    try:
        _review(args, out)
    except KeyboardInterrupt:  # a second Ctrl-C: no review page
        pass
    left = [f"  {name:<15} {what}" for name, what in OUTPUTS.items() if (out / name).exists()]
    how = f"companion exit {status}" if stopped is None else f"stopped by {stopped.name}"
    print(f"harness up: {how}; left in {out}:", *left, sep="\n", flush=True)
    return status if status >= 0 else 128 - status

