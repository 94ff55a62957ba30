"""A mission against the real ArduSub SITL: ArduSub, the sonar component and the companion.

ArduPilot's ArduSub built for software-in-the-loop (the binary is not part of
the project; give its path) is the autopilot. The project's sonar and camera
run as the software vehicle's sensors-only component, placed where ArduSub
says the vehicle is, on their own link to the companion (ArduSub does not
forward the project's dialect between its ports). The companion connects to
both — ArduSub's SERIAL0 (TCP 5760, which ArduSub waits on before it boots)
and the sonar's UDP link — with no router of any other kind, and is started
before ArduSub has a position estimate (its GUIDED is refused for the first
~41 s; the companion waits and retries).

ArduSub listens on every interface, so :func:`main` with ``--isolate`` runs
the three processes in a private network namespace (``unshare -n``, root or
user namespaces needed). The result (JSON, also printed) has the companion's
summary, the sonar's report and figures measured from the companion's
``.tlog``: the mean speed over the search against the planned speed, and
the share of scans lost or incomplete.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

from companion.review.tlog import read_tlog
from harness.stack import ROOT, ardusub_mission, can_isolate, run_isolated, run_stack

__all__ = ["run_ardusub_mission", "main", "can_isolate"]


def _measure(tlog: Path, planned_speed: float) -> dict:
    """Speed over the search and scan losses, from the companion's log (the scans of the search:
    from GUIDED on; before it, the first frames of a link just opened may come in a burst)."""
    log = read_tlog(tlog)
    guided = [t for t, mode, armed in log.modes if mode == "GUIDED" and armed]
    sp = log.setpoints
    scans = [a for a in log.scans if guided and a.time_ms >= 1000 * guided[0]]
    out: dict = {"scans": len(scans), "lost_scans": log.lost_scans,
                 "incomplete_scans": sum(not a.complete for a in scans)}
    total = out["scans"] + out["lost_scans"]
    out["scans_lost_or_incomplete_pct"] = round(
        100.0 * (out["lost_scans"] + out["incomplete_scans"]) / max(total, 1), 2)
    if guided and len(sp) >= 2:
        t0, t1 = max(guided[0], sp[0, 0]), sp[-1, 0]
        pos = log.positions[(log.positions[:, 0] >= t0) & (log.positions[:, 0] <= t1)]
        if len(pos) >= 2 and t1 > t0:
            path = float(np.linalg.norm(np.diff(pos[:, 1:], axis=0), axis=1).sum())
            speed = path / float(pos[-1, 0] - pos[0, 0])
            out |= {"search_s": round(float(pos[-1, 0] - pos[0, 0]), 1), "path_m": round(path, 1),
                    "mean_speed": round(speed, 3), "planned_speed": planned_speed,
                    "speed_ratio": round(speed / planned_speed, 3),
                    "guided_at_s": round(guided[0], 1)}
    return out


def run_ardusub_mission(ardusub: Path, mission: Path, world: Path, out: Path, *,
                        speedup: float = 10.0, seed: int = 0, max_steps: int | None = None,
                        timeout: float = 600.0, position_only: bool = False) -> dict:
    """Run one mission (see the module docstring) in the current network namespace; the result."""
    out.mkdir(parents=True, exist_ok=True)
    extra = ["--quiet", *(("--max-steps", str(max_steps)) if max_steps is not None else ()),
             *(("--position-only",) if position_only else ())]
    output = out / "companion.log"
    children = ardusub_mission(ardusub, mission, world, out, speedup=speedup, seed=seed,
                               report=out / "sonar.json", extra=extra, companion_output=output)
    status = run_stack(children, "companion", timeout)
    result: dict = {"companion_exit": status, "companion_output": output.read_text()[-2000:]}
    for name in ("companion", "sonar"):
        f = out / f"{name}.json"
        result[name] = json.loads(f.read_text()) if f.exists() else None
    if (out / "companion.tlog").exists() and result["companion"]:
        # the speed the companion planned at: the mission's, lowered to ArduSub's WPNAV_SPEED
        result["measured"] = _measure(out / "companion.tlog", result["companion"]["planned_speed"])
    (out / "result.json").write_text(json.dumps(result, indent=1) + "\n")
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m harness sitl", description=__doc__.splitlines()[0])
    p.add_argument("--ardusub", type=Path, default=os.environ.get("ARDUSUB_BIN"),
                   help="the ArduSub SITL binary (default: $ARDUSUB_BIN)")
    p.add_argument("--mission", type=Path, default=ROOT / "missions" / "sitl_small.mission.toml")
    p.add_argument("--world", type=Path, default=ROOT / "missions" / "sitl_small.world.toml")
    p.add_argument("--out", type=Path, required=True, help="folder for logs and result.json")
    p.add_argument("--speedup", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-steps", type=int)
    p.add_argument("--timeout", type=float, default=600.0, help="wall s for the whole mission")
    p.add_argument("--position-only", action="store_true",
                   help="the companion sends bare position setpoints (no velocity feed-forward)")
    p.add_argument("--isolate", action="store_true",
                   help="run in a private network namespace (unshare -n)")
    args = p.parse_args(argv)
    if args.ardusub is None or not Path(args.ardusub).exists():
        print("error: no ArduSub SITL binary (--ardusub or ARDUSUB_BIN)", file=sys.stderr)
        return 2
    if args.isolate:
        inner = [a for a in (argv if argv is not None else sys.argv[1:]) if a != "--isolate"]
        return run_isolated(["-m", "harness.sitl", *inner])
    result = run_ardusub_mission(Path(args.ardusub).resolve(), args.mission.resolve(),
                                 args.world.resolve(), args.out.resolve(), speedup=args.speedup,
                                 seed=args.seed, max_steps=args.max_steps, timeout=args.timeout,
                                 position_only=args.position_only)
    print(json.dumps({k: v for k, v in result.items() if k != "companion_output"}, indent=1))
    return 0 if result["companion_exit"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
