"""Soak: a lockstep mission while both processes are flooded with fuzz frames.

    python benchmarks/soak.py [--frames N] [--seed S]

The software vehicle runs as its own process (``python -m sim_vehicle
--lockstep``), the companion in this one, on loopback UDP, as
:func:`harness.links.lockstep_mission` flies them; a fuzzer thread sends
``frames`` datagrams to each process while the mission runs (to the
companion's listening port, and to the vehicle's port as the companion sees
it). The frames (:func:`fuzz_frames`) are, per datagram:

* a frame with a valid CRC (pymavlink encodes it) of a message the receiver
  handles — every message of the project's dialect and the common messages
  the companion or the vehicle acts on — with random field values: floats of
  random bits, NaN, infinities, huge and plausible numbers; integers of
  random bits, boundary values (0, 1, the type's limits) and small numbers.
  One time in four the frame comes from the peer's own ids, with integers of
  random bits only: a plausible stamp, mode or step from the peer's own ids
  *is* the peer as far as any receiver can tell (only signing tells them
  apart), so those are left out; else from random ids;
* one of the cases that once ended a mission: a scan with a NaN pose or an
  infinite range, a contact with a NaN position, a position stamped
  2**32 - 1, setpoints and step answers stamped far ahead;
* random bytes, or a valid frame with some bytes changed (its CRC then fails).

The figures: frames sent to each process, each one's rejections by reason
(the companion's summary, the vehicle's report), and the mission's outcome
(targets confirmed, steps, collisions, area exits) beside the same mission
and seed without fuzz.
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from companion.dialect import mavlink  # noqa: E402
from companion.mission import load_mission  # noqa: E402
from companion.process import Companion, CompanionOptions, CompanionResult  # noqa: E402
from harness.links import free_udp_port, lockstep_mission  # noqa: E402

__all__ = ["TO_COMPANION", "TO_VEHICLE", "random_message", "fuzz_frames", "fuzzed_mission",
           "section"]

MISSION = ROOT / "missions" / "small.mission.toml"
WORLD = ROOT / "missions" / "small.world.toml"
FRAMES = 100_000

#: what the companion reads from the vehicle, and the vehicle's ids
TO_COMPANION = (("AUV_SONAR_SCAN", "AUV_SONAR_CONTACT", "AUV_SONAR_CONTACTS", "AUV_CAMERA_VERDICT",
                 "HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT", "SYSTEM_TIME",
                 "SYS_STATUS", "STATUSTEXT", "COMMAND_ACK", "PARAM_VALUE", "AUV_STEP_DONE",
                 "AUV_CAMERA_REQUEST"), ((1, 1), (1, 158)))
#: what the vehicle reads from the companion, and the companion's ids
TO_VEHICLE = (("COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_POSITION_TARGET_LOCAL_NED",
               "REQUEST_DATA_STREAM", "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET",
               "AUV_STEP_DONE", "AUV_CAMERA_REQUEST", "HEARTBEAT", "STATUSTEXT",
               "AUV_SONAR_SCAN", "AUV_CAMERA_VERDICT"), ((1, 191),))

_INT_BITS = {"int8_t": (8, True), "uint8_t": (8, False), "int16_t": (16, True),
             "uint16_t": (16, False), "int32_t": (32, True), "uint32_t": (32, False),
             "int64_t": (64, True), "uint64_t": (64, False)}
_SPECIAL = (math.nan, math.inf, -math.inf, 0.0, -0.0, 3.4e38, -3.4e38, 1e-38, 1.0)


def _class(kind: str) -> Any:
    return getattr(mavlink, f"MAVLink_{kind.lower()}_message")


def _number(rng: np.random.Generator, ftype: str, boundaries: bool = True) -> Any:
    """One random value of MAVLink type ``ftype``: random bits, a special or plausible float, and
    with ``boundaries`` a boundary or small integer."""
    u = rng.random()
    if ftype in ("float", "double"):
        if u < 0.3:
            return float(np.frombuffer(rng.bytes(4), dtype=np.float32)[0])
        if u < 0.6:
            return _SPECIAL[int(rng.integers(len(_SPECIAL)))]
        return float(rng.uniform(-50.0, 350.0))
    if ftype == "char":
        return bytes(rng.integers(32, 127, size=int(rng.integers(0, 17)), dtype=np.uint8))
    bits, signed = _INT_BITS[ftype]
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    if boundaries and u < 0.2:
        return int((lo, hi, 0, 1)[int(rng.integers(4))])
    if boundaries and u < 0.5:
        return int(rng.integers(0, min(hi, 1_000_000) + 1))
    return lo + int.from_bytes(rng.bytes(bits // 8), "little") % (hi - lo + 1)


def random_message(rng: np.random.Generator, kind: str, boundaries: bool = True) -> Any:
    """A ``kind`` message with random field values (see the module docstring); without
    ``boundaries`` its integers are uniformly random bits."""
    cls = _class(kind)
    values = []
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))  # in wire order
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        n = lengths[name]
        if ftype == "char":
            values.append(_number(rng, ftype)[: n or None])
        elif n:
            values.append([_number(rng, ftype, boundaries) for _ in range(n)])
        else:
            values.append(_number(rng, ftype, boundaries))
    return cls(*values)


def _problem_cases(stamp: int) -> list[tuple[Any, tuple[int, int]]]:
    """The messages that once ended a mission, each with the ids it pretends to come from."""
    m, big = mavlink, 0xFFFFFFFF
    return [
        (m.MAVLink_auv_sonar_scan_message(stamp, 7, math.nan, 0.0, 0.0, 100.0, 0.9, 0.1, 0), (1, 158)),
        (m.MAVLink_auv_sonar_scan_message(stamp, 7, 10.0, 10.0, 10.0, math.inf, 0.9, 0.1, 0), (1, 158)),
        (m.MAVLink_auv_sonar_contact_message(stamp, 7, 0, 0, math.nan, 0.0, 0.0, 2.0, 0.0), (1, 158)),
        (m.MAVLink_local_position_ned_message(big, 10.0, 10.0, 10.0, 0.0, 0.0, 0.0), (1, 1)),
        (m.MAVLink_set_position_target_local_ned_message(
            big, 1, 1, m.MAV_FRAME_LOCAL_NED, 0x0DF8, 150.0, 150.0, 150.0, *[0.0] * 8), (1, 191)),
        (m.MAVLink_auv_step_done_message(big, 1, 1), (1, 191)),
        (m.MAVLink_auv_step_done_message(big, 1, 1), (9, 9)),
        (m.MAVLink_command_long_message(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, math.nan, *[0.0] * 6),
         (1, 191)),
        (m.MAVLink_command_long_message(1, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, math.nan, 1e5,
                                        *[0.0] * 5), (1, 191)),
        (m.MAVLink_auv_camera_request_message(stamp, 1, 158, 1, math.nan, math.inf, 0.0), (1, 191)),
    ]


def _pack(msg: Any, src: tuple[int, int]) -> bytes:
    return bytes(msg.pack(mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])))


def fuzz_frames(rng: np.random.Generator, n: int, to: tuple[tuple[str, ...], tuple]) -> list[bytes]:
    """``n`` fuzz datagrams for a receiver (:data:`TO_COMPANION` or :data:`TO_VEHICLE`)."""
    kinds, ids = to
    out: list[bytes] = []
    while len(out) < n:
        u = rng.random()
        if u < 0.75:
            own = rng.random() < 0.25
            msg = random_message(rng, kinds[int(rng.integers(len(kinds)))], boundaries=not own)
            src = ids[int(rng.integers(len(ids)))] if own else \
                (int(rng.integers(1, 256)), int(rng.integers(0, 256)))
            out.append(_pack(msg, src))
        elif u < 0.85:
            cases = _problem_cases(int(rng.integers(0, 1 << 32)))
            out.append(_pack(*cases[int(rng.integers(len(cases)))]))
        elif u < 0.93:
            frame = bytearray(_pack(random_message(rng, kinds[int(rng.integers(len(kinds)))]),
                                    ids[0]))
            for i in rng.integers(0, len(frame), size=int(rng.integers(1, 4))):
                frame[i] = int(rng.integers(256))
            out.append(bytes(frame))
        else:
            out.append(bytes(rng.bytes(int(rng.integers(1, 280)))))
    return out


class _Fuzzer(threading.Thread):
    """Sends its frames to the companion and the vehicle, from when the companion has heard the
    vehicle (the mission has begun), at most ``rate`` a second to each."""

    def __init__(self, companion: tuple[str, int], vehicle: Callable[[], tuple[str, int] | None],
                 to_companion: list[bytes], to_vehicle: list[bytes], rate: float) -> None:
        super().__init__(daemon=True)
        self.companion, self.vehicle = companion, vehicle
        self.frames = (to_companion, to_vehicle)
        self.rate, self.sent = rate, [0, 0]
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.stop = threading.Event()
        self.finished: float | None = None  # monotonic s when the last frame went

    def run(self) -> None:
        while (vehicle := self.vehicle()) is None:  # the mission starts when both are up
            if self.stop.wait(0.01):
                return
        where = (self.companion, vehicle)
        t0, k = time.monotonic(), 0
        while not self.stop.is_set() and any(s < len(f) for s, f in zip(self.sent, self.frames,
                                                                          strict=True)):
            for i in (0, 1):
                if self.sent[i] < len(self.frames[i]):
                    try:
                        self.sock.sendto(self.frames[i][self.sent[i]], where[i])
                    except OSError:
                        pass  # a full buffer: the datagram is lost, as on any link
                    self.sent[i] += 1
            k += 1
            if (ahead := k / self.rate - (time.monotonic() - t0)) > 0:
                time.sleep(ahead)
        if not self.stop.is_set():
            self.finished = time.monotonic()
        self.sock.close()


def fuzzed_mission(mission: Path, world: Path, out: Path, *, frames: int, seed: int = 0,
                   rate: float = 8000.0, fuzz_seed: int = 1, wall_timeout: float = 300.0) -> dict:
    """Fly one lockstep mission while ``frames`` fuzz datagrams go to each process (at most
    ``rate`` a second to each); its figures, as :func:`harness.links.lockstep_mission`'s plus
    the frames sent to each process and whether the last went before the mission ended."""
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(fuzz_seed)
    to_c, to_v = fuzz_frames(rng, frames, TO_COMPANION), fuzz_frames(rng, frames, TO_VEHICLE)
    port, report = free_udp_port(), out / "vehicle.json"
    companion = Companion(load_mission(mission),
                          CompanionOptions(connect=f"udpin:127.0.0.1:{port}", lockstep=True,
                                           timeout=15.0, link_timeout=20.0))
    conn = companion.backend.link.links[0]

    def vehicle_address() -> tuple[str, int] | None:
        try:  # the companion's thread adds to the set as it hears new peers
            heard = [a for a in tuple(conn.clients) if a != fuzzer.sock.getsockname()]
        except RuntimeError:
            return None
        return heard[0] if heard else None

    fuzzer = _Fuzzer(("127.0.0.1", port), vehicle_address, to_c, to_v, rate)
    fuzzer.sock.bind(("127.0.0.1", 0))
    t0 = time.monotonic()
    vehicle = subprocess.Popen(
        [sys.executable, "-m", "sim_vehicle", "--mission", str(mission), "--world", str(world),
         "--lockstep", "--seed", str(seed), "--connect", f"udpout:127.0.0.1:{port}",
         "--report", str(report)], cwd=ROOT, stdout=subprocess.DEVNULL,
        stderr=(out / "vehicle.err").open("w"))
    done: list[CompanionResult] = []
    runner = threading.Thread(target=lambda: done.append(companion.run()), daemon=True)
    try:
        runner.start()
        fuzzer.start()
        runner.join(wall_timeout)
        if not done:
            raise TimeoutError(f"the fuzzed mission did not end within {wall_timeout:g} s")
        ended = time.monotonic()
    finally:
        fuzzer.stop.set()
        vehicle.send_signal(2)  # SIGINT: the vehicle writes its ground-truth report
        try:
            vehicle.wait(10)
        except subprocess.TimeoutExpired:
            vehicle.kill()
    res = done[0]
    return {"companion": res.summary(), "found": len(res.found),
            "truth": json.loads(report.read_text()) if report.exists() else None,
            "wall_s": round(time.monotonic() - t0, 1),
            "fuzz": {"to_companion": fuzzer.sent[0], "to_vehicle": fuzzer.sent[1],
                     "all_sent_before_the_end": fuzzer.finished is not None
                     and fuzzer.finished < ended}}


def _outcome(r: dict) -> dict:
    s, t = r["companion"], r["truth"] or {}
    return {"end": s["end"], "targets": r["found"], "steps": s["steps"],
            "collisions": t.get("collisions"), "area_exits": t.get("area_exits"),
            "wall_s": r["wall_s"]}


def _reasons(rejected: dict) -> str:
    top = sorted(rejected.items(), key=lambda kv: -kv[1])
    return ", ".join(f"`{k}` {v:,}" for k, v in top[:8]) + (
        f", … ({len(top) - 8} more reasons)" if len(top) > 8 else "")


def section(frames: int = FRAMES, seed: int = 0, out: Path | None = None) -> tuple[str, dict]:
    """The soak: the same lockstep mission (``missions/small.*``, seed ``seed``) without fuzz and
    with ``frames`` fuzz datagrams at each process; markdown and the raw figures."""
    out = out or Path(tempfile.mkdtemp(prefix="soak-"))
    clean = lockstep_mission(MISSION, WORLD, out / "clean", seed=seed)
    fuzzed = fuzzed_mission(MISSION, WORLD, out / "fuzzed", frames=frames, seed=seed)
    raw = {"clean": clean, "fuzzed": fuzzed}
    rows = [("clean link", clean, {"to_companion": 0, "to_vehicle": 0}),
            ("fuzzed", fuzzed, fuzzed["fuzz"])]
    lines = [
        f"`missions/small.*` (300 m cube, 3 targets, 1 obstacle), vehicle seed {seed}, lockstep "
        f"over loopback UDP; `python benchmarks/soak.py --frames {frames}`. The fuzzer sends "
        "valid-CRC frames of every dialect message and the common messages each side acts on "
        "with random, boundary, NaN, infinite and huge field values, the messages that once ended "
        "a mission, and random or corrupted bytes (see `benchmarks/soak.py`).",
        "",
        "| run | frames to companion | frames to vehicle | messages the companion decoded "
        "| end | targets | steps | collisions | area exits | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r, f in rows:
        o = _outcome(r)
        lines.append(f"| {name} | {f['to_companion']:,} | {f['to_vehicle']:,} | "
                     f"{r['companion']['messages_received']:,} | {o['end']} | "
                     f"{o['targets']}/3 | {o['steps']} | {o['collisions']} | {o['area_exits']} | "
                     f"{o['wall_s']} |")
    c_rej, v_rej = fuzzed["companion"]["rejected"], (fuzzed["truth"] or {}).get("rejected", {})
    lines += [
        "",
        f"Rejected by the companion: {sum(c_rej.values()):,} messages ({_reasons(c_rej)}).",
        "",
        f"Rejected by the vehicle: {sum(v_rej.values()):,} messages ({_reasons(v_rej)}).",
        "",
        "Every fuzz frame was sent while the mission ran: "
        f"{'yes' if fuzzed['fuzz']['all_sent_before_the_end'] else 'no'}. Most frames never "
        "reach a check: a corrupted frame fails its CRC, a frame of another system is routed, "
        "not read (the companion), and the kernel drops datagrams a busy receiver has no room "
        "for. Without fuzz, rejected by the companion: "
        f"{clean['companion']['rejected']}; by the vehicle: "
        f"{(clean['truth'] or {}).get('rejected', {})}.",
        "",
    ]
    return "\n".join(lines), raw


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=FRAMES, help="fuzz frames to each process")
    p.add_argument("--seed", type=int, default=0, help="the vehicle's seed")
    p.add_argument("--json", type=Path, help="write the raw figures here")
    args = p.parse_args(argv)
    text, raw = section(args.frames, args.seed)
    print(text)
    if args.json is not None:
        args.json.write_text(json.dumps(raw, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
