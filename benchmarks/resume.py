"""Crash and resume: a companion killed mid-mission, started again, against the same mission whole.

    python benchmarks/resume.py        # prints the results section (markdown)

``python -m companion run --checkpoint FILE --checkpoint-every 1`` against the software vehicle,
both as processes over UDP (:func:`harness.links.interrupted_mission`): once uninterrupted, once
SIGKILLed when its checkpoint holds half the uninterrupted mission's steps and started again with
the same command. Steps are the vehicle's (the steps it flew, those the dead companion missed
included). Lockstep is deterministic (same seed, same mission); in real time (``--speedup 25``)
the vehicle flies on while the companion restarts, and the two runs differ by timing as well.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from harness.links import interrupted_mission  # noqa: E402

MISSIONS = ROOT / "missions"
CASES = (("small", 3, True), ("small", 3, False))


def _row(name: str, n: int, lockstep: bool, label: str, r: dict, whole: dict | None) -> str:
    c, t = r["companion"] or {}, r["truth"] or {}
    extra = "" if whole is None else f" ({100 * (t['steps'] / whole['truth']['steps'] - 1):+.1f} %)"
    return (f"| `{name}` | {'lockstep' if lockstep else 'real time x25'} | {label} | "
            f"{c.get('targets_confirmed', '-')}/{n} | {c.get('end', '-')} | "
            f"{c.get('resumed_at_step') or '-'} | {t.get('steps', '-')}{extra} | "
            f"{t.get('collisions', '-')} |")


def section() -> tuple[str, dict]:
    raw: dict = {}
    rows = []
    for name, n, lockstep in CASES:
        mission, world = MISSIONS / f"{name}.mission.toml", MISSIONS / f"{name}.world.toml"
        key = f"{name} {'lockstep' if lockstep else 'real time'}"
        with tempfile.TemporaryDirectory() as tmp:
            whole = interrupted_mission(mission, world, Path(tmp) / "whole", kill_at=None,
                                        lockstep=lockstep, wall_timeout=1800.0)
            half = (whole["companion"] or {}).get("steps", 0) // 2
            cut = interrupted_mission(mission, world, Path(tmp) / "cut", kill_at=max(half, 1),
                                      lockstep=lockstep, wall_timeout=1800.0)
        raw[key] = {"whole": whole, "killed at half": cut}
        rows += [_row(name, n, lockstep, "uninterrupted", whole, None),
                 _row(name, n, lockstep, "SIGKILL at half, restarted", cut, whole)]
    text = "\n".join([
        (__doc__ or "").split("\n\n", 2)[2].strip().replace("\n", " "), "",
        "| mission | clock | run | targets | end | resumed at step | vehicle steps | collisions |",
        "|---|---|---|---|---|---|---|---|", *rows])
    return text, raw


if __name__ == "__main__":
    print(section()[0])
