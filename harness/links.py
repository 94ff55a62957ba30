"""A lockstep MAVLink mission, on a clean link or through the hostile-link proxy.

The software vehicle runs as its own process (``python -m sim_vehicle --lockstep``),
the companion in this one (:class:`companion.process.Companion`), and, when an
:class:`~harness.proxy.Impairment` is given, every datagram between them goes
through a :class:`~harness.proxy.LossyProxy` impaired the same way in both
directions. Used by the lossy-link test and the benchmarks.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from companion.mission import load_mission
from companion.process import Companion, CompanionOptions, CompanionResult
from harness.proxy import Impairment, LossyProxy

__all__ = ["lockstep_mission", "free_udp_port"]

ROOT = Path(__file__).resolve().parents[1]


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that is free now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def lockstep_mission(mission: Path, world: Path, out: Path, *, seed: int = 0,
                     impairment: Impairment | None = None, proxy_seed: int = 1,
                     wall_timeout: float = 600.0) -> dict:
    """Fly one lockstep mission; its figures: the companion's summary, the vehicle's ground truth
    (collisions, area exits), wall time and, through the proxy, its counters.

    TimeoutError when the mission has not ended after ``wall_timeout`` s: through the hostile
    proxy a lockstep exchange has been seen to stall for good (the vehicle sends its step's scan
    again, the companion hears it and does not answer; not understood yet)."""
    out.mkdir(parents=True, exist_ok=True)
    port, report = free_udp_port(), out / "vehicle.json"
    companion = Companion(load_mission(mission),
                          CompanionOptions(connect=f"udpin:127.0.0.1:{port}", lockstep=True,
                                           timeout=15.0, link_timeout=20.0))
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
