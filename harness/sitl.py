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
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from companion.review.tlog import read_tlog

__all__ = ["run_ardusub_mission", "main", "can_isolate"]

ROOT = Path(__file__).resolve().parents[1]
HOME = "33.810313,-118.393867,0,185"  # ArduSub's home must be at the surface (altitude 0)
SONAR_PORT = 14560


def can_isolate() -> bool:
    """True when ``unshare -n`` works here (a private network namespace for ArduSub)."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    probe = subprocess.run(["unshare", "-n", "true"], capture_output=True, timeout=10)
    return probe.returncode == 0


def _measure(tlog: Path, planned_speed: float) -> dict:
    """Speed over the search and scan losses, from the companion's log."""
    log = read_tlog(tlog)
    guided = [t for t, mode, armed in log.modes if mode == "GUIDED" and armed]
    sp = log.setpoints
    out: dict = {"scans": len(log.scans), "lost_scans": log.lost_scans,
                 "incomplete_scans": sum(not a.complete for a in log.scans)}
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
    py = sys.executable
    parm = ardusub.parent / "sub.parm"
    defaults = ["--defaults", str(parm)] if parm.exists() else []
    procs: list[subprocess.Popen] = []
    log = (out / "ardusub.log").open("w")
    try:
        procs.append(subprocess.Popen(
            [str(ardusub), "--model", "vectored", "--home", HOME, "--speedup", f"{speedup:g}",
             "-I0", "-w", *defaults], cwd=out, stdout=log, stderr=subprocess.STDOUT))
        time.sleep(1.0)
        companion = [py, "-m", "companion", "run", "--mission", str(mission),
                     "--connect", "tcp:127.0.0.1:5760",
                     "--connect", f"udpin:127.0.0.1:{SONAR_PORT}",
                     "--tlog", str(out / "companion.tlog"), "--json", str(out / "companion.json"),
                     "--quiet", "--timeout", "20"]
        if max_steps is not None:
            companion += ["--max-steps", str(max_steps)]
        if position_only:
            companion.append("--position-only")
        comp = subprocess.Popen(companion, cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        procs.append(comp)
        time.sleep(2.0)
        procs.append(subprocess.Popen(
            [py, "-m", "sim_vehicle", "--sensors-only", "--autopilot", "tcp:127.0.0.1:5762",
             "--connect", f"udpout:127.0.0.1:{SONAR_PORT}", "--mission", str(mission),
             "--world", str(world), "--seed", str(seed), "--report", str(out / "sonar.json")],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=(out / "sonar.err").open("w")))
        stdout, stderr = comp.communicate(timeout=timeout)
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(2)  # SIGINT: the sonar writes its report
                try:
                    p.wait(5)
                except subprocess.TimeoutExpired:
                    p.kill()
        log.close()
    result: dict = {"companion_exit": comp.returncode, "companion_stdout": stdout.strip(),
                    "companion_stderr": stderr.strip()[-2000:]}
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
        cmd = f"ip link set lo up && exec {sys.executable} -m harness.sitl " + \
            " ".join(f"'{a}'" for a in inner)
        return subprocess.run(["unshare", "-n", "sh", "-c", cmd], cwd=ROOT).returncode
    result = run_ardusub_mission(Path(args.ardusub).resolve(), args.mission.resolve(),
                                 args.world.resolve(), args.out.resolve(), speedup=args.speedup,
                                 seed=args.seed, max_steps=args.max_steps, timeout=args.timeout,
                                 position_only=args.position_only)
    print(json.dumps({k: v for k, v in result.items() if k != "companion_stderr"}, indent=1))
    return 0 if result["companion_exit"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
