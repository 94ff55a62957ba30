"""Lockstep speed of the two processes over loopback UDP, and the command lines' start-up.

    python benchmarks/lockstep.py            # prints both results sections (markdown)
    python benchmarks/lockstep.py lockstep   # one of them

``lockstep``: ``python -m companion run --lockstep`` against ``python -m sim_vehicle
--lockstep`` on ``missions/small`` (300 m cube, 100 m cells; vehicle seed fixed), clean
loopback UDP, the processes started as ``harness up`` starts them. Steps/s is the mission's
steps over the wall time from the first sonar scan after the companion's first answer to the
last scan, in the companion's telemetry log (the loop alone: start-up, connecting, engaging
and the first search step's one-offs are not in it); each figure is the best of ``ROUNDS``
missions. The log also gives the messages per step each way, by type, and the median wall
time of each side's turn (scan to answer, answer to the next scan: :func:`turnarounds`).
Each process's CPU time (``os.wait4``; the least of the missions) less that of a
``SHORT``-step mission (the least of ``ROUNDS``: the start-up's CPU time varies by tenths of
a second), per further step, is its CPU per step (start-up and connecting cancel out). Two
more missions, whole and short, run both processes under ``cProfile`` for the breakdown of
each one's loop per step (again the difference of the two): waiting for the other (looking
for its frames for ``LOCKSTEP_SPIN``, then asleep in ``select``: the looking is CPU time, so
each process's CPU per step includes it), reading and decoding, acting on what was read,
encoding and sending, and, of the companion, the search core (``Searcher.step``), of the
vehicle, the sonar and the safety checks. The profiler slows both (its figures are for the
shares, not the speed). Each mission's result (steps, end, targets, path, the vehicle's
final position) is kept, so a change of the link can be checked not to change the mission.
A bare loopback round trip between two processes (:func:`round_trip_ms`) gives the floor of
a step's two wake-ups; one more mission, at 10 m cells (:data:`FINE`), how the loop fares
when a scan has hundreds of contacts.

All of them run with a byte-code cache written by a first run (as the start-up's).

``startup``: wall time and peak RSS of each command of :data:`COMMANDS`, best of ``STARTS``
runs, measured by a small Python process that starts it (:data:`TIMER`: a peak RSS counts
the memory of the process a child was forked from, so not from this big one), after one
run that writes the byte-code cache
(into a scratch ``PYTHONPYCACHEPREFIX``: this machine's environment may forbid writing
``__pycache__``, and a fresh compile of the 34,000-line dialect module is not what a user
waits for once installed).
"""

from __future__ import annotations

import os
import pstats
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from companion.link.transport import LOCKSTEP_SPIN  # noqa: E402
from sim_vehicle.mavlink.runner import LOCKSTEP_RESEND  # noqa: E402

MISSIONS = ROOT / "missions"
MISSION = "small"
SEED = 1
ROUNDS = 3
#: steps of the short mission whose CPU time is taken as the processes' fixed cost
SHORT = 100
STARTS = 5
#: the 10 m-cell mission timed too (mission, world, steps): hundreds of contacts a scan
FINE = ("fine_10m", "paper_7_1", 150)
#: bare loopback round trips timed (:func:`round_trip_ms`)
ROUND_TRIPS = 2000
COMPANION_COMPONENT = 191
#: the commands timed by ``startup`` (after ``python``)
COMMANDS: dict[str, tuple[str, ...]] = {
    "python -m companion --help": ("-m", "companion", "--help"),
    "python -m companion run --help": ("-m", "companion", "run", "--help"),
    "python -m sim_vehicle --help": ("-m", "sim_vehicle", "--help"),
    "python -m harness --help": ("-m", "harness", "--help"),
    'python -c "import companion.cli"': ("-c", "import companion.cli"),
}


# --- the telemetry log --------------------------------------------------------------------

def read_tlog(path: Path) -> list[tuple[int, int, int]]:
    """(unix µs, source component, message id) of every frame of the ``.tlog`` at ``path``."""
    data = path.read_bytes()
    out, i = [], 0
    while i + 8 < len(data):
        (stamp,) = struct.unpack_from(">Q", data, i)
        magic, n = data[i + 8], data[i + 9]
        if magic == 0xFD:  # MAVLink 2: 10-byte header, CRC, optional 13-byte signature
            comp = data[i + 14]
            msgid = data[i + 15] | data[i + 16] << 8 | data[i + 17] << 16
            size = 12 + n + (13 if data[i + 10] & 1 else 0)
        else:  # MAVLink 1: 6-byte header, CRC
            comp, msgid, size = data[i + 12], data[i + 13], 8 + n
        out.append((stamp, comp, msgid))
        i += 8 + size
    return out


def _names() -> dict[int, str]:
    from companion.dialect import mavlink

    return {i: c.msgname for i, c in mavlink.mavlink_map.items()}


def log_figures(path: Path) -> dict:
    """Steps/s of the loop and the messages per step each way (see the module docstring)."""
    frames = read_tlog(path)
    names = _names()
    scan_id = next(i for i, n in names.items() if n == "AUV_SONAR_SCAN")
    answers = {i for i, n in names.items()
               if n in ("SET_POSITION_TARGET_LOCAL_NED", "AUV_STEP_DONE")}
    every = [t for t, c, m in frames if m == scan_id and c != COMPANION_COMPONENT]
    # engaged: the scans after the companion's first answer (before it, the vehicle sends the
    # first step's scan again and again; the first answer waits for one-offs)
    answered = next((t for t, c, m in frames if m in answers and c == COMPANION_COMPONENT),
                    every[0])
    scans = [t for t in every if t > answered] or every[-1:]
    steps = len(scans) - 1
    span = (scans[-1] - scans[0]) / 1e6
    first, last = scans[0], scans[-1]
    inside = [(c, m) for t, c, m in frames if first <= t < last]
    sent = Counter(names.get(m, str(m)) for c, m in inside if c == COMPANION_COMPONENT)
    got = Counter(names.get(m, str(m)) for c, m in inside if c != COMPANION_COMPONENT)
    per = max(steps, 1)
    think, turn = turnarounds(frames, scan_id, answers)
    before = [t for t in every if t < answered]
    return {"scans": steps + 1, "loop_s": round(span, 3),
            "steps_per_s": round(steps / span, 1) if span else 0.0,
            "engaging_scans": len(before),
            "engaging_s": round((answered - every[0]) / 1e6, 3),
            "first_answer_ms": round((answered - before[-1]) / 1e3, 1) if before else 0.0,
            "companion_turn_ms": round(statistics.median(think) / 1e3, 3),
            "vehicle_turn_ms": round(statistics.median(turn) / 1e3, 3),
            "to_vehicle_per_step": round(sum(sent.values()) / per, 2),
            "to_companion_per_step": round(sum(got.values()) / per, 2),
            "to_vehicle": {k: round(v / per, 2) for k, v in sent.most_common()},
            "to_companion": {k: round(v / per, 2) for k, v in got.most_common()}}


def turnarounds(frames: list[tuple[int, int, int]], scan_id: int,
                answers: set[int]) -> tuple[list[int], list[int]]:
    """Wall µs, as the companion's log stamps them, from each scan to the companion's answer
    (the companion's turn) and from each answer to the next scan (the vehicle's turn, the
    two processes' wake-ups and loopback included)."""
    think, turn = [], []
    scan = answer = None
    for stamp, comp, msgid in frames:
        if msgid == scan_id and comp != COMPANION_COMPONENT:
            if answer is not None:
                turn.append(stamp - answer)
            scan, answer = stamp, None
        elif msgid in answers and comp == COMPANION_COMPONENT and scan is not None \
                and answer is None:
            think.append(stamp - scan)
            answer = stamp
    return think or [0], turn or [0]


# --- one mission --------------------------------------------------------------------------

def _free_port() -> int:
    from harness.links import free_udp_port

    return free_udp_port()


#: ``python -c MEASURED ARGS`` runs ``python ARGS`` (its stdout to /dev/null; a SIGTERM passed
#: on) and prints its wall s, CPU s (user + system), peak RSS (KiB) and exit status. A small
#: parent, since a child's peak RSS counts the memory of the process it was forked from.
MEASURED = """
import os, signal, sys, time
child = []
signal.signal(signal.SIGTERM, lambda *_: child and os.kill(child[0], signal.SIGTERM))
null = os.open(os.devnull, os.O_WRONLY)
t0 = time.perf_counter()
child.append(os.posix_spawn(sys.executable, [sys.executable, *sys.argv[1:]], os.environ,
                            file_actions=[(os.POSIX_SPAWN_DUP2, null, 1)]))
_, status, usage = os.wait4(child[0], 0)
print(time.perf_counter() - t0, usage.ru_utime + usage.ru_stime, usage.ru_maxrss,
      os.waitstatus_to_exitcode(status))
"""


def bytecode_env(cache: str) -> dict[str, str]:
    """This environment with the byte-code cache in ``cache`` and written (see the module
    docstring)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPYCACHEPREFIX"] = cache
    return env


def mission(out: Path, *, profile: bool = False, mission_name: str = MISSION,
            world_name: str | None = None, seed: int = SEED, max_steps: int | None = None,
            timeout: float = 600.0, env: dict[str, str] | None = None) -> dict:
    """One lockstep mission of the two processes (the companion stopping after ``max_steps``
    when given; the world ``missions/WORLD_NAME.world.toml``, by default the mission's own
    name; ``env``: their environment); its figures (module docstring), each process's CPU
    seconds and peak RSS."""
    import json

    out.mkdir(parents=True, exist_ok=True)
    port = _free_port()

    def run(module: str, name: str) -> list[str]:  # ``python -m module``, profiled or not
        return [sys.executable, "-c", MEASURED,
                *(("-c", PROFILED, str(out / f"{name}.prof"), module) if profile
                  else ("-m", module))]

    files = (MISSIONS / f"{mission_name}.mission.toml",
             MISSIONS / f"{world_name or mission_name}.world.toml")
    companion = [*run("companion", "companion"), "run",
                 "--mission", str(files[0]), "--connect", f"udpin:127.0.0.1:{port}", "--lockstep",
                 "--tlog", str(out / "companion.tlog"), "--json", str(out / "companion.json"),
                 "--timeout", "20", "--quiet",
                 *(("--max-steps", str(max_steps)) if max_steps else ())]
    vehicle = [*run("sim_vehicle", "vehicle"), "--mission", str(files[0]),
               "--world", str(files[1]), "--seed", str(seed), "--lockstep",
               "--connect", f"udpout:127.0.0.1:{port}", "--report", str(out / "vehicle.json")]
    t0 = time.monotonic()
    with (out / "companion.err").open("w") as c_err, (out / "vehicle.err").open("w") as v_err:
        comp = subprocess.Popen(companion, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                                stderr=c_err, text=True)
        veh = subprocess.Popen(vehicle, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                               stderr=v_err, text=True)
        try:
            c_use = _reap(comp, timeout)
        finally:
            wall = time.monotonic() - t0
            for p in (comp, veh):
                if p.returncode is None:
                    p.terminate()  # the vehicle writes its report (and its profile)
            v_use = _reap(veh, 30.0)
            if comp.returncode is None:
                _reap(comp, 30.0)
    c = json.loads((out / "companion.json").read_text())
    v = json.loads((out / "vehicle.json").read_text())
    result = {"steps": c["steps"], "end": c["end"], "targets": c["targets_confirmed"],
              "path_m": c["path_m"], "vehicle_steps": v["steps"],
              "final_position": [round(x, 3) for x in v["final_position"]],
              "collisions": v["collisions"], "wall_s": round(wall, 2),
              "cpu_s": {"companion": round(c_use[0], 3), "vehicle": round(v_use[0], 3)},
              "rss_mib": {"companion": round(c_use[1], 1), "vehicle": round(v_use[1], 1)}}
    result |= log_figures(out / "companion.tlog")
    if profile:
        result["profile_s"] = {"companion": breakdown(out / "companion.prof", COMPANION_PARTS),
                               "vehicle": breakdown(out / "vehicle.prof", VEHICLE_PARTS)}
    return result


def _reap(proc: subprocess.Popen, timeout: float) -> tuple[float, float]:
    """Wait at most ``timeout`` s for ``proc`` (run by :data:`MEASURED`) to end; the CPU s
    and peak RSS (MiB) of the process it ran."""
    out, _ = proc.communicate(timeout=timeout)
    fields = out.split()
    return float(fields[1]), float(fields[2]) / 1024.0  # KiB on Linux


# --- profiles -----------------------------------------------------------------------------

#: ``python -c PROFILED OUT MODULE ARGS``: ``python -m MODULE ARGS`` under ``cProfile`` timing
#: CPU time (not wall time: a wait for the other process costs nothing), the profile in OUT
PROFILED = """
import cProfile, runpy, sys, time
out, module = sys.argv[1:3]
sys.argv = [module, *sys.argv[3:]]
profile = cProfile.Profile(time.process_time)
profile.enable()
try:
    runpy.run_module(module, run_name="__main__", alter_sys=True)
    code = 0
except SystemExit as exc:
    code = exc.code
finally:
    profile.disable()
    profile.dump_stats(out)
sys.exit(code)
"""

#: (part, file suffix, function name, how): "cum" counts the function's cumulative time, "tot"
#: its own; the loop is the first row, each later row is taken out of "other" (the loop's rest)
COMPANION_PARTS = (
    ("loop", "companion/executive/executive.py", "run", "cum"),
    ("waiting", "companion/link/transport.py", "wait_readable", "cum"),
    ("search core", "companion/strategies/base.py", "step", "cum"),
    ("read + decode", "companion/link/transport.py", "drain", "cum"),
    ("act on messages", "companion/executive/mavlink.py", "_on_message", "cum"),
    ("encode + send", "pymavlink/mavutil.py", "write", "cum"),
)
VEHICLE_PARTS = (
    ("loop", "sim_vehicle/mavlink/runner.py", "run_vehicle", "cum"),
    ("waiting", "companion/link/transport.py", "wait_readable", "cum"),
    ("sonar scan", "sim_vehicle/mavlink/sensors.py", "scan", "cum"),
    ("read + decode", "companion/link/transport.py", "drain", "cum"),
    ("act on messages", "sim_vehicle/mavlink/nodes.py", "handle", "cum"),
    ("encode + send", "pymavlink/mavutil.py", "write", "cum"),
    ("safety checks", "sim_vehicle/safety.py", "check_many", "cum"),
)


def breakdown(path: Path, parts: tuple[tuple[str, str, str, str], ...]) -> dict[str, float]:
    """CPU seconds of each part of ``parts`` in the profile at ``path``, and ``other``."""
    stats = pstats.Stats(str(path)).stats  # type: ignore[attr-defined]
    found: dict[str, float] = {}
    for name, suffix, func, how in parts:
        found[name] = sum(tt if how == "tot" else ct
                          for (file, _line, fn), (_cc, _nc, tt, ct, _callers) in stats.items()
                          if fn == func and file.endswith(suffix))
    found["other"] = found["loop"] - sum(v for k, v in found.items() if k != "loop")
    return found


def lockstep_section(rounds: int = ROUNDS) -> tuple[str, dict]:
    """The ``lockstep`` results section (markdown) and its raw figures."""
    raw: dict = {"runs": [], "load": [os.getloadavg()[0]]}
    with tempfile.TemporaryDirectory() as tmp:
        env = bytecode_env(str(Path(tmp) / "pycache"))
        mission(Path(tmp) / "warm-up", max_steps=1, env=env)  # writes the byte-code cache
        for r in range(rounds):
            raw["runs"].append(mission(Path(tmp) / f"run{r}", env=env))
        raw["shorts"] = [mission(Path(tmp) / f"short{r}", max_steps=SHORT, env=env)
                         for r in range(rounds)]
        raw["profiled"] = mission(Path(tmp) / "profiled", profile=True, env=env)
        raw["profiled_short"] = mission(Path(tmp) / "profiled_short", profile=True,
                                        max_steps=SHORT, env=env)
        raw["fine"] = mission(Path(tmp) / "fine", mission_name=FINE[0], world_name=FINE[1],
                              max_steps=FINE[2], env=env)
    raw["round_trip_ms"] = round(round_trip_ms(), 4)
    raw["load"].append(os.getloadavg()[0])
    best = max(raw["runs"], key=lambda r: r["steps_per_s"])
    raw["cpu_ms_per_step"] = {
        proc: round(1e3 * (min(r["cpu_s"][proc] for r in raw["runs"])
                           - min(r["cpu_s"][proc] for r in raw["shorts"]))
                    / (best["steps"] - raw["shorts"][0]["steps"]), 3)
        for proc in ("companion", "vehicle")}
    cpu = raw["cpu_ms_per_step"]
    same = all(_outcome(r) == _outcome(best) for r in [*raw["runs"], raw["profiled"]])
    raw["best"] = best
    whole, part = raw["profiled"], raw["profiled_short"]
    prof = raw["profile_ms_per_step"] = {
        proc: {k: round(1e3 * (v - part["profile_s"][proc][k]) / (whole["steps"] - part["steps"]),
                        3) for k, v in whole["profile_s"][proc].items()}
        for proc in ("companion", "vehicle")}
    rows = []
    for proc in ("companion", "vehicle"):
        p = prof[proc]
        rows.append(f"| {proc} | {p['loop']:.2f} | {p['waiting']:.2f} | " + " | ".join(
            f"{p[k]:.2f}" for k in ("read + decode", "act on messages", "encode + send")) +
            f" | {p.get('search core', p.get('sonar scan', 0.0)):.2f} | "
            f"{p.get('safety checks', 0.0):.2f} | {p['other']:.2f} |")
    fine = raw["fine"]
    types = ", ".join(f"{k} {v:g}" for k, v in best["to_companion"].items())
    back = ", ".join(f"{k} {v:g}" for k, v in best["to_vehicle"].items())
    text = "\n".join([
        f"`python -m companion run --lockstep` against `python -m sim_vehicle --lockstep`, "
        f"`missions/{MISSION}` (300 m cube, 100 m cells, 3 targets), vehicle seed {SEED}, clean "
        "loopback UDP, the two processes taking turns. Steps/s: the mission's steps over the wall "
        "time from the first sonar scan after the companion's first answer to the last scan, in "
        "the companion's telemetry log (start-up and engaging excluded: until the companion's "
        "first answer the vehicle sends the first step's scan again every "
        f"{LOCKSTEP_RESEND:g} s, {best['engaging_scans']} sends in {best['engaging_s']:.2f} s, "
        "and the first answer, "
        f"{best['first_answer_ms']:.0f} ms after its scan, waits for "
        "one-offs, such as the compiled kernels loaded from numba's cache at the first scan, "
        "0.11 s of an in-process mission's first step); best of "
        f"{rounds} missions (load average "
        f"{raw['load'][0]:.1f} at the start, {raw['load'][1]:.1f} at the end, on "
        f"{os.cpu_count()} cores shared with other processes). "
        f"Every mission {'ended the same' if same else 'did NOT end the same'}: "
        f"{best['steps']} steps, {best['end']}, {best['targets']}/3 targets, path "
        f"{best['path_m']} m.",
        "",
        "| lockstep steps/s | loop wall (s) | whole run wall, start-up included (s) | "
        "CPU per step: companion / vehicle (ms) | peak RSS: companion / vehicle (MiB) | "
        "messages per step to the companion | to the vehicle |",
        "|---|---|---|---|---|---|---|",
        f"| {best['steps_per_s']:,.0f} | {best['loop_s']:.2f} | {best['wall_s']:.1f} | "
        f"{cpu['companion']:.2f} / {cpu['vehicle']:.2f} | "
        f"{best['rss_mib']['companion']:.0f} / {best['rss_mib']['vehicle']:.0f} | "
        f"{best['to_companion_per_step']:.2f} | {best['to_vehicle_per_step']:.2f} |",
        "",
        f"Median wall time of a step's two turns: from the scan to the answer "
        f"{best['companion_turn_ms']:.2f} ms (the companion), from the answer to the next scan "
        f"{best['vehicle_turn_ms']:.2f} ms (the vehicle, both wake-ups, loopback), as the "
        "companion's telemetry log stamps them. A bare loopback round trip between two Python "
        "processes (each waits in `select`, then reads and sends one 200-byte datagram), the "
        f"floor of those wake-ups: {raw['round_trip_ms']:.3f} ms (mean of {ROUND_TRIPS:,}).",
        "",
        f"CPU per step: each process's CPU time (user + system) over the whole run, less that "
        f"of a {SHORT}-step run (start-up, connecting), per further step (the least of "
        f"{rounds} runs each). It includes each wait's first {LOCKSTEP_SPIN * 1e3:g} ms, spent "
        "looking for the other's frames without sleeping (`LOCKSTEP_SPIN`; the core is yielded "
        "to any other process between looks): a process busy for the other's whole turn; the "
        "work alone is the profile's loop less its waiting, below.",
        "",
        f"Per step, to the companion: {types}. To the vehicle: {back}.",
        "",
        f"At 10 m cells (`missions/{FINE[0]}` over the section 7.1 world, the first "
        f"{FINE[2]} steps, once): {fine['steps_per_s']:,.0f} steps/s, "
        f"{fine['to_companion_per_step']:,.0f} messages per step to the companion, of them "
        f"{fine['to_companion'].get('AUV_SONAR_CONTACTS', 0):,.1f} AUV_SONAR_CONTACTS and "
        f"{fine['to_companion'].get('AUV_SONAR_CONTACT', 0):,.1f} AUV_SONAR_CONTACT (at 10 m "
        "cells a scan sees thousands of cells, and pf = 0.1 makes hundreds of false contacts; "
        "the vehicle sends up to 10 in a frame); the turns "
        f"{fine['companion_turn_ms']:.1f} ms (the companion) and "
        f"{fine['vehicle_turn_ms']:.1f} ms (the vehicle).",
        "",
        "Where each process's CPU goes in a step (CPU ms per step under `cProfile`, its "
        f"overhead included: a whole and a {SHORT}-step mission, per further step).",
        "",
        "| process | loop | waiting (looking for the other's frames) | read + decode | "
        "act on messages | encode + send | search core / sonar | safety checks | other |",
        "|---|---|---|---|---|---|---|---|---|",
        *rows])
    return text, raw


def round_trip_ms(n: int = ROUND_TRIPS) -> float:
    """Mean wall ms of a bare loopback UDP round trip between this process and a forked echo
    (each side waits in ``select``, then ``recvfrom`` and ``sendto`` one 200-byte datagram):
    the floor of a lockstep step's two wake-ups."""
    import select
    import socket

    here, there = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for sock in (here, there):
        sock.bind(("127.0.0.1", 0))
    if (child := os.fork()) == 0:  # the echo
        try:
            for _ in range(n):
                select.select([there], [], [], 5.0)
                there.sendto(there.recvfrom(2048)[0], here.getsockname())
        finally:
            os._exit(0)
    t0 = time.perf_counter()
    for _ in range(n):
        here.sendto(bytes(200), there.getsockname())
        select.select([here], [], [], 5.0)
        here.recvfrom(2048)
    elapsed = time.perf_counter() - t0
    os.waitpid(child, 0)
    for sock in (here, there):
        sock.close()
    return 1e3 * elapsed / n


def _outcome(r: dict) -> tuple:
    return r["steps"], r["end"], r["targets"], r["path_m"], r["final_position"]


# --- start-up -----------------------------------------------------------------------------

def _start(args: tuple[str, ...], env: dict[str, str]) -> tuple[float, float]:
    """Wall s and peak RSS (MiB) of one run of ``python ARGS`` (see :data:`MEASURED`)."""
    out = subprocess.run([sys.executable, "-c", MEASURED, *args], cwd=ROOT, env=env,
                         capture_output=True, text=True, check=True).stdout.split()
    if int(out[3]) != 0:
        raise RuntimeError(f"python {' '.join(args)} exited {out[3]}")
    return float(out[0]), float(out[2]) / 1024.0  # KiB on Linux


def startup_section(starts: int = STARTS) -> tuple[str, dict]:
    """The ``startup`` results section (markdown) and its raw figures."""
    raw: dict = {}
    with tempfile.TemporaryDirectory() as cache:
        env = bytecode_env(cache)
        for label, args in COMMANDS.items():
            _start(args, env)  # writes the byte-code cache
            runs = [_start(args, env) for _ in range(starts)]
            raw[label] = {"wall_s": round(min(w for w, _ in runs), 3),
                          "wall_median_s": round(statistics.median(w for w, _ in runs), 3),
                          "rss_mib": round(min(m for _, m in runs), 1)}
    rows = [f"| `{label}` | {r['wall_s']:.3f} | {r['wall_median_s']:.3f} | {r['rss_mib']:.0f} |"
            for label, r in raw.items()]
    text = "\n".join([
        f"Each command run {starts} times after one run that wrote its byte-code cache; wall "
        "time from start to exit and the peak resident set of the process (`os.wait4` in a "
        "small parent). "
        f"Load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} shared cores.",
        "",
        "| command | best wall (s) | median wall (s) | peak RSS (MiB) |",
        "|---|---|---|---|",
        *rows])
    return text, raw


SECTIONS = {"lockstep": lockstep_section, "startup": startup_section}

if __name__ == "__main__":
    for name in sys.argv[1:] or list(SECTIONS):
        print(SECTIONS[name]()[0])
        print()
