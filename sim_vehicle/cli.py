"""Command line of the software vehicle (``python -m sim_vehicle`` / ``auv-sim-vehicle``).

Examples::

    python -m sim_vehicle --mission missions/paper_7_1.mission.toml \\
        --world missions/paper_7_1.world.toml --connect udpout:127.0.0.1:14550
    python -m sim_vehicle ... --lockstep --seed 3
    python -m sim_vehicle ... --sensor-connect udpout:127.0.0.1:14560
    python -m sim_vehicle ... --sensors-only --autopilot udpin:0.0.0.0:14551

Bad input (unreadable files, bad values) ends with one ``error:`` line and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

from companion.cli_args import add_version, prog_name, quiet_broken_pipe
from companion.mission import load_mission
from companion.params import ConfigError
from sim_vehicle.world import empty_world_warning, load_world

__all__ = ["main", "build_parser"]


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _sysid(text: str) -> int:
    value = int(text)
    if not 1 <= value <= 255:
        raise argparse.ArgumentTypeError(f"must be 1..255, got {text}")
    return value


def _origin(text: str) -> tuple[float, float, float]:
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be LAT,LON,ALT, got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise argparse.ArgumentTypeError(f"latitude/longitude out of range: {text!r}")
    return lat, lon, alt


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        if sep and name:
            return name, float(value)
    except ValueError:
        pass
    raise argparse.ArgumentTypeError(f"must be NAME=NUMBER, got {text!r}")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog_name("sim_vehicle"), description=(
        "ArduSub-like software vehicle with simulated sonar and camera, over MAVLink 2."))
    add_version(p)
    p.add_argument("--mission", required=True, type=Path, help="mission file (TOML)")
    p.add_argument("--world", required=True, type=Path, help="world file (TOML, ground truth)")
    p.add_argument("--connect", help="pymavlink connection string to the companion/GCS, e.g. "
                   "udpout:127.0.0.1:14550, udpin:0.0.0.0:14551, tcp:HOST:PORT, tcpin:0.0.0.0:P")
    p.add_argument("--sensor-connect", metavar="URL",
                   help="the sonar/camera component's own link: its scans, verdicts and heartbeat "
                   "go only there and camera requests are taken from there (default: --connect)")
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--speedup", type=_positive, default=1.0,
                       help="vehicle clock runs X times real time (default 1)")
    clock.add_argument("--lockstep", action="store_true",
                       help="advance one step only when the companion has answered the last one")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--sysid", type=_sysid, default=1, help="MAVLink system id (default 1)")
    p.add_argument("--origin", type=_origin, default=(-35.363261, 149.165230, 0.0),
                   help="LAT,LON,ALT of the local origin for GLOBAL_POSITION_INT")
    p.add_argument("--duration", type=_positive, help="stop after this many vehicle seconds")
    p.add_argument("--param", type=_param, action="append", default=[], metavar="NAME=VALUE",
                   help="set a vehicle parameter (SIM_*) at boot, as PARAM_SET would; repeatable")
    p.add_argument("--report", type=Path, help="write the ground-truth summary (JSON) here")
    p.add_argument("--signing-key", type=Path, metavar="FILE",
                   help="MAVLink 2 signing: sign with this 32-byte key, accept only signed messages")
    p.add_argument("--sensors-only", action="store_true",
                   help="run only the sonar/camera component against --autopilot")
    p.add_argument("--autopilot", help="connection string of the external autopilot "
                   "(with --sensors-only)")
    return p


@quiet_broken_pipe
def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.sensors_only != (args.autopilot is not None):
        parser.error("--sensors-only and --autopilot go together")
    if not args.sensors_only and not args.connect:
        parser.error("--connect is required (except with --sensors-only)")
    if args.sensors_only and (args.sensor_connect or args.param):
        parser.error("--sensor-connect and --param are for the full vehicle")
    from companion.link.signing import load_key
    from sim_vehicle.mavlink.runner import RunOptions, run_sensors_only, run_vehicle

    try:
        mission = load_mission(args.mission)
        world = load_world(args.world, mission.area)
        key = None if args.signing_key is None else load_key(args.signing_key)
    except (ConfigError, ValueError) as exc:
        parser.exit(2, f"error: {exc}\n")
    warning = empty_world_warning(world, mission.mission.expected_targets)
    if warning:
        print(warning, file=sys.stderr)
    opts = RunOptions(connect=args.connect, sysid=args.sysid, speedup=args.speedup,
                      lockstep=args.lockstep, seed=args.seed, origin=args.origin,
                      duration=args.duration, report=args.report, autopilot=args.autopilot,
                      sensor_connect=args.sensor_connect, params=tuple(args.param),
                      signing_key=key)
    # SIGTERM and SIGINT both end the run with its report; SIGINT explicitly, since a process
    # started in the background of a shell script inherits it ignored
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        run = run_sensors_only if args.sensors_only else run_vehicle
        summary = run(mission, world, opts)
    except ValueError as exc:
        parser.exit(2, f"error: {exc}\n")
    json.dump(summary, sys.stdout)
    sys.stdout.write("\n")
    return 0
