"""A lockstep MAVLink mission, on a clean link or through the hostile-link proxy.

The software vehicle runs as its own process (``python -m sim_vehicle --lockstep``),
the companion in this one (:class:`companion.process.Companion`), and, when an
:class:`~harness.proxy.Impairment` is given, every datagram between them goes
through a :class:`~harness.proxy.LossyProxy` impaired the same way in both
directions. Used by the lossy-link test and the benchmarks. The companion's and
the proxy's modules are imported by the functions that run them, so that
:func:`free_udp_port` (``harness up``) costs no more than the socket module.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from companion.process import CompanionResult
    from harness.proxy import Impairment

__all__ = ["lockstep_mission", "interrupted_mission", "checkpoint_steps", "free_udp_port"]

ROOT = Path(__file__).resolve().parents[1]


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that is free now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def lockstep_mission(mission: Path, world: Path, out: Path, *, seed: int = 0,
                     impairment: Impairment | None = None, proxy_seed: int = 1,
                     wall_timeout: float = 600.0, max_steps: int | None = None) -> dict:
    """Fly one lockstep mission (at most ``max_steps``; None: the mission's own limit); its
    figures: the companion's summary, the vehicle's ground truth (collisions, area exits), wall
    time and, through the proxy, its counters.

    TimeoutError when the mission has not ended after ``wall_timeout`` s (a lockstep exchange
    that stalled for good: the vehicle and the companion both resend, so it should not)."""
    from companion.mission import load_mission
    from companion.process import Companion, CompanionOptions
    from harness.proxy import LossyProxy

    out.mkdir(parents=True, exist_ok=True)
    port, report = free_udp_port(), out / "vehicle.json"
    companion = Companion(load_mission(mission),
                          CompanionOptions(connect=f"udpin:127.0.0.1:{port}", lockstep=True,
                                           timeout=15.0, link_timeout=20.0, max_steps=max_steps))
    proxy = None if impairment is None else \
        LossyProxy(0, ("127.0.0.1", port), impairment, impairment, seed=proxy_seed)
    target = port if proxy is None else proxy.__enter__().listen_address[1]
    t0 = time.monotonic()
    vehicle = subprocess.Popen(
        [sys.executable, "-m", "sim_vehicle", "--mission", str(mission), "--world", str(world),
         "--lockstep", "--seed", str(seed), "--connect", f"udpout:127.0.0.1:{target}",
         "--report", str(report)], cwd=ROOT, stdout=subprocess.DEVNULL,
        stderr=(out / "vehicle.err").open("w"))  # a file: an unread pipe would fill and block it
    done: list[CompanionResult] = []
    runner = threading.Thread(target=lambda: done.append(companion.run()), daemon=True)
    try:
        runner.start()
        runner.join(wall_timeout)
        if not done:
            raise TimeoutError(f"the lockstep mission did not end within {wall_timeout:g} s")
        res = done[0]
    finally:
        vehicle.terminate()  # SIGTERM: the vehicle writes its ground-truth report
        try:
            vehicle.wait(10)
        except subprocess.TimeoutExpired:
            vehicle.kill()
        if proxy is not None:
            proxy.__exit__(None, None, None)
    result = {"companion": res.summary(), "found": len(res.found),
              "truth": json.loads(report.read_text()) if report.exists() else None,
              "wall_s": round(time.monotonic() - t0, 1)}
    if proxy is not None:
        result["proxy"] = {"to_companion": proxy.forward.stats.as_dict(),
                           "to_vehicle": proxy.back.stats.as_dict()}
    return result


def _companion_process(mission: Path, port: int, out: Path, extra: tuple[str, ...]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "companion", "run", "--mission", str(mission), "--connect",
         f"udpin:127.0.0.1:{port}", "--quiet", "--json", str(out / "result.json"),
         "--timeout", "15", *extra], cwd=ROOT, stdout=subprocess.DEVNULL,
        stderr=(out / "companion.err").open("a"))


def checkpoint_steps(path: Path) -> int:
    """Steps recorded in the checkpoint at ``path``; -1 before the first is written."""
    from companion.checkpoint import load

    return load(path).record.steps if path.exists() else -1  # written atomically: whole or none


def interrupted_mission(mission: Path, world: Path, out: Path, *, kill_at: int | None,
                        seed: int = 1, lockstep: bool = True, speedup: float = 25.0,
                        companion_args: tuple[str, ...] = (), wall_timeout: float = 300.0) -> dict:
    """One mission of ``python -m companion run`` (checkpointing every step) against the software
    vehicle, both as processes over UDP; with ``kill_at``, the companion is SIGKILLed once its
    checkpoint holds that many steps and started again with the same command.

    The companion's summary (``companion``, of the last one), the vehicle's ground truth
    (``truth``: steps flown, collisions, ...) and the companions' exit statuses (``exits``)."""
    out.mkdir(parents=True, exist_ok=True)
    port, report, ckpt = free_udp_port(), out / "vehicle.json", out / "search.ckpt"
    args = ("--checkpoint", str(ckpt), "--checkpoint-every", "1", *companion_args,
            *(("--lockstep",) if lockstep else ()))
    companion = _companion_process(mission, port, out, args)
    vehicle = subprocess.Popen(
        [sys.executable, "-m", "sim_vehicle", "--mission", str(mission), "--world", str(world),
         "--seed", str(seed), "--connect", f"udpout:127.0.0.1:{port}", "--report", str(report),
         *(("--lockstep",) if lockstep else ("--speedup", str(speedup)))],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=(out / "vehicle.err").open("w"))
    exits = []
    deadline = time.monotonic() + wall_timeout
    try:
        if kill_at is not None:
            while checkpoint_steps(ckpt) < kill_at and companion.poll() is None:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"no checkpoint of step {kill_at} within {wall_timeout:g} s")
                time.sleep(0.05)
            companion.kill()
            exits.append(companion.wait())
            companion = _companion_process(mission, port, out, args)
        exits.append(companion.wait(max(deadline - time.monotonic(), 1.0)))
    finally:
        for p in (companion, vehicle):
            if p.poll() is None:
                p.terminate()  # the vehicle writes its ground-truth report
                p.wait(10)
    result = out / "result.json"
    return {"companion": json.loads(result.read_text()) if result.exists() else None,
            "truth": json.loads(report.read_text()) if report.exists() else None,
            "exits": exits}
