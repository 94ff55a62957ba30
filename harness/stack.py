"""The processes of a SITL mission, started and stopped as one: vehicle, sensors, companion.

A mission is a list of :class:`Child` processes started in order (each may
be given a few wall seconds to come up before the next starts) and one of
them, the companion, whose exit ends the mission. The builders here give the
command lines both front ends use: :mod:`harness.sitl` (ArduSub SITL for the
benchmark) and :mod:`harness.up` (``python -m harness up``, the one command a
user runs). Nothing is decided by the children's output; they talk MAVLink.

Every child gets a session of its own, so a Ctrl-C typed in the terminal
reaches only the process that started them; :func:`run_stack` then stops
them itself, the companion first with SIGTERM (it tells the vehicle to hold
and writes its summary and checkpoint), then the others in reverse order of
starting, also with SIGTERM (the software vehicle writes its report); a child
that does not end in time is killed.
"""

from __future__ import annotations

import contextlib
import shlex
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

__all__ = ["Child", "companion", "software_vehicle", "ardusub_mission", "run_stack",
           "can_isolate", "run_isolated", "ROOT", "SONAR_PORT"]

ROOT = Path(__file__).resolve().parents[1]
ARDUSUB_HOME = "33.810313,-118.393867,0,185"  # ArduSub's home must be at the surface (altitude 0)
ARDUSUB_LINK = "tcp:127.0.0.1:5760"  # ArduSub's SERIAL0, which it waits on before it boots
SONAR_PORT = 14560  # the sensors-only component's own link to the companion
#: wall s a child gets to end after SIGTERM before it is killed (the companion may first have to
#: tell the vehicle to hold and write its checkpoint)
STOP_GRACE = 20.0


@dataclass(frozen=True)
class Child:
    """One process of a mission: its name, command line, where its output goes (``output``: a
    file for stdout and stderr; None: this process's own), the wall seconds to wait after
    starting it before the next one starts, and its working directory."""

    name: str
    argv: tuple[str, ...]
    output: Path | None = None
    settle: float = 0.0
    cwd: Path = ROOT


def companion(mission: Path, connects: Sequence[str], out: Path, *, lockstep: bool = False,
              extra: Sequence[str] = (), output: Path | None = None, settle: float = 0.0) -> Child:
    """``python -m companion run`` on ``connects`` (in order; the first is the autopilot's), its
    telemetry log ``out/companion.tlog`` and summary ``out/companion.json``."""
    argv = [sys.executable, "-m", "companion", "run", "--mission", str(mission)]
    for url in connects:
        argv += ["--connect", url]
    argv += ["--tlog", str(out / "companion.tlog"), "--json", str(out / "companion.json"),
             "--timeout", "20", *(("--lockstep",) if lockstep else ()), *extra]
    return Child("companion", tuple(argv), output, settle)


def software_vehicle(mission: Path, world: Path, connect: str, report: Path, *, seed: int,
                     lockstep: bool, speedup: float, output: Path) -> Child:
    """The bundled vehicle (``python -m sim_vehicle``) on ``connect``, its report in ``report``."""
    clock = ("--lockstep",) if lockstep else ("--speedup", f"{speedup:g}")
    return Child("vehicle", (sys.executable, "-m", "sim_vehicle", "--mission", str(mission),
                             "--world", str(world), "--seed", str(seed), "--connect", connect,
                             "--report", str(report), *clock), output)


def _ardusub(binary: Path, out: Path, *, speedup: float) -> Child:
    """ArduPilot's ArduSub SITL (vectored frame, wiped parameters plus ``sub.parm`` beside the
    binary when there is one), running in ``out``, its output in ``out/ardusub.log``."""
    parm = binary.parent / "sub.parm"
    defaults = ("--defaults", str(parm)) if parm.exists() else ()
    return Child("ardusub", (str(binary), "--model", "vectored", "--home", ARDUSUB_HOME,
                             "--speedup", f"{speedup:g}", "-I0", "-w", *defaults),
                 out / "ardusub.log", settle=1.0, cwd=out)


def _sensors_only(mission: Path, world: Path, report: Path, *, seed: int, output: Path) -> Child:
    """The software vehicle's sonar and camera only, placed where ArduSub (its second serial
    port) says the vehicle is, sending to the companion on :data:`SONAR_PORT`."""
    return Child("sensors", (sys.executable, "-m", "sim_vehicle", "--sensors-only",
                             "--autopilot", "tcp:127.0.0.1:5762",
                             "--connect", f"udpout:127.0.0.1:{SONAR_PORT}", "--mission", str(mission),
                             "--world", str(world), "--seed", str(seed), "--report", str(report)),
                 output)


def ardusub_mission(binary: Path, mission: Path, world: Path, out: Path, *, speedup: float,
                    seed: int, report: Path, gcs: Sequence[str] = (), extra: Sequence[str] = (),
                    companion_output: Path | None = None) -> list[Child]:
    """ArduSub SITL, then the companion on ArduSub's SERIAL0, the sensors' link and the ``gcs``
    links (started before ArduSub has a position estimate: it waits and retries GUIDED), then
    the sensors-only component (its report in ``report``); the companion is named "companion"."""
    links = (ARDUSUB_LINK, f"udpin:127.0.0.1:{SONAR_PORT}", *gcs)
    return [_ardusub(binary, out, speedup=speedup),
            companion(mission, links, out, extra=extra, output=companion_output, settle=2.0),
            _sensors_only(mission, world, report, seed=seed, output=out / "sensors.log")]


@contextlib.contextmanager
def _outputs(children: Sequence[Child]) -> Iterator[dict[str, IO[str]]]:
    files: dict[str, IO[str]] = {}
    try:
        for c in children:
            if c.output is not None:
                files[c.name] = c.output.open("w")
        yield files
    finally:
        for f in files.values():
            f.close()


def _stop(proc: subprocess.Popen, grace: float) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(grace)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run_stack(children: Sequence[Child], main: str, timeout: float | None = None) -> int:
    """Start ``children`` in order, wait for the one named ``main`` to end (at most ``timeout``
    wall s: ``subprocess.TimeoutExpired``) and stop the others (see the module notes); ``main``'s
    exit status. However this ends (an exception, a KeyboardInterrupt), every child is stopped
    before it returns; SIGINT and SIGTERM are ignored while they are."""
    procs: dict[str, subprocess.Popen] = {}
    with _outputs(children) as files:
        try:
            for c in children:
                out = files.get(c.name)
                procs[c.name] = subprocess.Popen(
                    c.argv, cwd=c.cwd, stdin=subprocess.DEVNULL, stdout=out,
                    stderr=subprocess.STDOUT if out is not None else None, start_new_session=True)
                time.sleep(c.settle)
            return procs[main].wait(timeout)
        finally:
            previous = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
            try:
                if main in procs:
                    _stop(procs[main], STOP_GRACE)
                for name in reversed(list(procs)):
                    _stop(procs[name], STOP_GRACE / 2)
            finally:
                for s, handler in previous.items():
                    signal.signal(s, handler)


def can_isolate() -> bool:
    """True when ``unshare -n`` works here (a private network namespace for ArduSub)."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    probe = subprocess.run(["unshare", "-n", "true"], capture_output=True, timeout=10)
    return probe.returncode == 0


def run_isolated(command: Sequence[str]) -> int:
    """Run ``python COMMAND`` in a private network namespace with only loopback up (ArduSub
    listens on every interface); its exit status."""
    inner = f"ip link set lo up && exec {shlex.join([sys.executable, *command])}"
    return subprocess.run(["unshare", "-n", "sh", "-c", inner], cwd=ROOT).returncode
