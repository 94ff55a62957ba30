"""The main loops: the full software vehicle, and the sensors alone against an external autopilot.

Vehicle time advances in ticks of :data:`~.nodes.TICK`; at every whole step
(the true ``motion.step`` s, by default the mission's ``planner.step``) the
vehicle sends that step's telemetry and sonar scan, then, in lockstep, waits
for the companion's answer before starting the next step (protocol in
``docs/sim_vehicle.md``). Otherwise vehicle time follows the wall clock times
``speedup``.

Links: the autopilot (component 1) talks on ``connect``. The sensors
(component 158) talk there too, or, with ``sensor_connect``, only on that
link of their own (scans, verdicts and their heartbeat go out there, camera
requests are taken from there). With two links the autopilot forwards
between them what ArduSub would (:mod:`.routing`). Every sensor frame goes
through a :class:`~.delay.DelayLine` (``SIM_SNS_LAT``, ``SIM_SNS_JIT``) on a
clock of wall seconds times ``speedup``, i.e. vehicle seconds; in lockstep,
where vehicle time stands still while the vehicle waits for the answer that
the delayed scan is needed for, on plain wall seconds.

In lockstep the safety checks (ground-truth bookkeeping: collisions, area
exits) of a step's ticks (its start included) are made at the next step's
start, in one pass over the true positions of those ticks, once that step's
telemetry and scan have gone out:
the companion plans meanwhile, instead of waiting for them. The counts are
the same; only a collision's STATUSTEXT comes after the next scan. Also for
speed in lockstep, with the same outcome: a step's telemetry is written
before the sonar scans (the companion reads it meanwhile); the ticks within
a step at which neither a stream nor the setpoint-loss failsafe can fall due
are passed over at once (:func:`_pass_quiet_ticks`); a stream whose rate was
set while the vehicle waited is sent at that step start; and the wait for
the answer looks for it without sleeping for its first
:data:`~companion.link.transport.LOCKSTEP_SPIN` s.
"""

from __future__ import annotations

import json
import logging
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.config import MissionConfig
from companion.dialect import mavlink as M
from companion.link.cache import REBOOT, MessageCache
from companion.link.statustext import Rejections, send_statustext
from companion.link.transport import LOCKSTEP_SPIN
from sim_vehicle.mavlink.delay import DelayLine
from sim_vehicle.mavlink.link import DelayedWriter, Link, poll_links
from sim_vehicle.mavlink.nodes import (
    AUTOPILOT_COMPONENT,
    SENSOR_COMPONENT,
    TICK,
    SensorNode,
    VehicleNode,
)
from sim_vehicle.mavlink.routing import Router
from sim_vehicle.mavlink.sensors import SensorSuite
from sim_vehicle.mavlink.simulation import Simulation, rng_streams
from sim_vehicle.mavlink.streams import StreamSchedule
from sim_vehicle.randomness import link_rng
from sim_vehicle.truth import Truth
from sim_vehicle.world import World

__all__ = ["RunOptions", "PositionReports", "run_vehicle", "run_sensors_only"]

log = logging.getLogger(__name__)

_HEARTBEAT_WALL = 1.0  # s: heartbeats keep coming while lockstep waits
#: wall s: the sensors-only component stops when its autopilot has been silent this long (its
#: link is gone: a closed TCP connection would otherwise keep the loop spinning)
AUTOPILOT_SILENCE = 30.0
#: wall s: while lockstep waits this long for the step's answer, the step's scan is sent again
#: (over a lossy link the scan or the answer may have been lost; both are idempotent)
LOCKSTEP_RESEND = 0.1
#: wall s: in lockstep the sensors heartbeat once per vehicle second but at most this often (a
#: vehicle second passes in a few wall ms; ground stations time links out in wall seconds)
LOCKSTEP_SENSOR_BEAT_WALL = 0.1


@dataclass(frozen=True)
class RunOptions:
    """How to run: link URLs, ids, clock (``speedup`` or ``lockstep``), end time, report file.

    ``sensor_connect``: the sensors' own link (None: they share ``connect``);
    ``params``: (name, value) of vehicle parameters set at boot, in order.
    """

    connect: str | None
    sysid: int = 1
    speedup: float = 1.0
    lockstep: bool = False
    seed: int = 0
    origin: tuple[float, float, float] = (-35.363261, 149.165230, 0.0)
    duration: float | None = None
    report: Path | None = None
    autopilot: str | None = None
    sensor_connect: str | None = None
    params: tuple[tuple[str, float], ...] = ()
    signing_key: bytes | None = field(default=None, repr=False)


class _Clock:
    """Vehicle time in integer ticks, paced against the wall clock unless in lockstep."""

    def __init__(self, speedup: float, lockstep: bool) -> None:
        self.tick_ms = int(round(TICK * 1000))
        self.speedup = speedup
        self.lockstep = lockstep
        self.t_ms = 0
        self.wall0 = time.monotonic()

    @property
    def now(self) -> float:
        return self.t_ms / 1000.0

    def wall_left(self) -> float:
        """Wall seconds until the current tick is due (0 in lockstep)."""
        if self.lockstep:
            return 0.0
        return self.wall0 + self.now / self.speedup - time.monotonic()


def run_vehicle(mission: MissionConfig, world: World, opts: RunOptions) -> dict:
    """Run the full software vehicle until ``opts.duration`` (vehicle s) or KeyboardInterrupt."""
    if opts.connect is None:
        raise ValueError("the vehicle needs a connection string (RunOptions.connect)")
    sim = Simulation(mission, world, opts.seed)
    for name, value in opts.params:  # ParamRejected is a ValueError
        if name not in sim.params.names():
            raise ValueError(f"unknown parameter {name!r} (known: {', '.join(sim.params.names())})")
        sim.set_param(name, value)
    link = Link(opts.connect, opts.sysid, AUTOPILOT_COMPONENT, opts.signing_key)
    links = [link]
    if opts.sensor_connect is not None:
        links.append(Link(opts.sensor_connect, opts.sysid, SENSOR_COMPONENT, opts.signing_key))
    sensor_link = links[-1]
    router = Router(opts.sysid, AUTOPILOT_COMPONENT, len(links))
    rate = 1.0 if opts.lockstep else opts.speedup
    line = DelayLine(link_rng(opts.seed), sim.params.vehicle.sensor_latency,
                     sim.params.vehicle.sensor_jitter)
    writer = DelayedWriter(sensor_link, line, lambda: time.monotonic() * rate, rate)
    suite = SensorSuite(sim.truth, sim.area, sim.world, sim.rng_sonar)

    def params_changed() -> None:
        suite.configure(sim.truth)
        line.configure(sim.params.vehicle.sensor_latency, sim.params.vehicle.sensor_jitter)
        sensors.contacts_per_frame = int(sim.params.vehicle.contacts_per_frame)

    def tell(text: str) -> None:
        log.warning("%s", text)
        vehicle.text(text, M.MAV_SEVERITY_WARNING)

    rejections = Rejections("sim_vehicle", tell)
    vehicle = VehicleNode(sim, link.encoder(AUTOPILOT_COMPONENT), opts.origin,
                          on_params=params_changed, lockstep=opts.lockstep, rejections=rejections)
    sensors = SensorNode(suite, sensor_link.encoder(SENSOR_COMPONENT, writer), sim.true_position,
                         rejections)
    sensors.contacts_per_frame = int(sim.params.vehicle.contacts_per_frame)
    clock = _Clock(opts.speedup, opts.lockstep)
    step_ms = int(round(sim.step_length * 1000))

    def receive(i: int, msg: Any) -> None:
        if msg.get_srcSystem() == opts.sysid and msg.get_srcComponent() in (
                AUTOPILOT_COMPONENT, SENSOR_COMPONENT):
            return
        frame = bytes(msg.get_msgbuf())
        for j in router.forward(msg, i):
            links[j].write(frame)
        if i == 0:  # with a sensor link, the step's answer counts only on the autopilot's
            vehicle.handle(msg, clock.now)
        if links[i] is sensor_link:
            sensors.handle(msg, clock.now)

    def dispatch(wait: float, spin: float = 0.0) -> None:
        """Handle what arrives within ``wait`` wall s (returning once something did; the first
        ``spin`` s looking without sleeping), sending delayed sensor frames as they fall due
        meanwhile."""
        deadline = time.monotonic() + wait
        while True:
            writer.flush()
            timeout = deadline - time.monotonic()
            if (due := writer.wall_to_next()) is not None:
                timeout = min(timeout, due)
            got = poll_links(links, max(timeout, 0.0), spin)
            for i, msg in got:
                receive(i, msg)
            if got or time.monotonic() >= deadline:
                break
        writer.flush()
        rejections.flush()

    def heartbeats() -> None:
        vehicle.send(M.MAVLINK_MSG_ID_HEARTBEAT, clock.now)
        sensors.heartbeat()

    last_beat, sensor_beat = time.monotonic(), -math.inf
    end = math.inf if opts.duration is None else opts.duration + 1e-9
    try:
        while clock.now <= end:
            if not opts.lockstep:  # in lockstep messages are handled at step starts only
                dispatch(0.0)
            now = clock.now
            if clock.t_ms % step_ms == 0:
                vehicle.send_due(now)
                if opts.lockstep:  # the companion reads the telemetry while the sonar scans
                    link.flush()
                sensors.send_scan(now)
                if now % 1.0 == 0.0 and not (
                        opts.lockstep and time.monotonic() - sensor_beat < LOCKSTEP_SENSOR_BEAT_WALL):
                    sensors.heartbeat()
                    sensor_beat = time.monotonic()
                vehicle.gate.expect(vehicle.stamp(now))
                if opts.lockstep:
                    dispatch(0.0)  # the step's burst goes out
                    vehicle.check_noted_safety()  # while the companion plans
                asked = time.monotonic()
                while opts.lockstep and not vehicle.gate.answered:
                    dispatch(0.05, LOCKSTEP_SPIN)
                    wall = time.monotonic()
                    if wall - last_beat >= _HEARTBEAT_WALL:
                        heartbeats()
                        last_beat = wall
                    if wall - asked >= LOCKSTEP_RESEND:
                        sensors.resend_scan()
                        writer.flush()
                        asked = wall
                if opts.lockstep:  # a stream whose rate was set while waiting: at once
                    vehicle.send_due(now)
                vehicle.begin_step(now)
            else:
                vehicle.check_setpoints(now)
                vehicle.send_due(now)
            if opts.lockstep:
                sim.note_safety(now)
            else:
                vehicle.check_safety(now)
            writer.flush()
            clock.t_ms += clock.tick_ms
            if opts.lockstep:
                _pass_quiet_ticks(clock, step_ms, sim, vehicle.streams, end)
            while (left := clock.wall_left()) > 0:
                dispatch(min(left, 0.05))
    except KeyboardInterrupt:
        pass
    finally:
        vehicle.check_noted_safety()
        for each in links:
            each.close()
    return _report(sim.summary() | {"scans": suite.scan_id, "seed": opts.seed,
                                    "rejected": rejections.as_dict()}, opts)


def _pass_quiet_ticks(clock: _Clock, step_ms: int, sim: Simulation, streams: StreamSchedule,
                      end: float) -> None:
    """Lockstep: move ``clock`` on over the ticks before the next step start (and ``end``, vehicle
    s) at which neither the setpoint-loss failsafe nor a stream can fall due, noting each for
    the safety checks: all that such a tick does in lockstep (no message is read within a
    step), without going through the loop for each."""
    quiet = min(streams.quiet_until - 1e-6, sim.autopilot.loss_at())
    t = clock.t_ms
    stop = -(-t // step_ms) * step_ms
    while t < stop and (now := t / 1000.0) < quiet and now <= end:  # as clock.now
        sim.note_safety(now)
        t += clock.tick_ms
    clock.t_ms = t


def _report(summary: dict, opts: RunOptions) -> dict:
    """Write ``summary`` to ``opts.report`` (when given) and return it."""
    if opts.report is not None:
        opts.report.write_text(json.dumps(summary, indent=2) + "\n")
    return summary


class PositionReports:
    """The external autopilot's LOCAL_POSITION_NED, believed only when finite and stamped by its
    clock (:meth:`~companion.link.MessageCache.admit`: not far ahead, not going back, a reboot
    followed); the others are dropped into ``rejections``."""

    def __init__(self, rejections: Rejections) -> None:
        self.rejections = rejections
        self.clock = MessageCache()

    def believe(self, msg: Any) -> bool:
        if not all(math.isfinite(v) for v in (msg.x, msg.y, msg.z)):
            self.rejections.drop("LOCAL_POSITION_NED:not_finite")
            return False
        reason = self.clock.admit("position", msg.time_boot_ms, boot_clock=True)
        if reason == REBOOT:
            self.clock.restart()
            reason = self.clock.admit("position", msg.time_boot_ms, boot_clock=True)
        if reason is not None:
            self.rejections.drop(f"LOCAL_POSITION_NED:{reason}", f"t {msg.time_boot_ms} ms")
            return False
        self.clock.update(msg)
        return True


def run_sensors_only(mission: MissionConfig, world: World, opts: RunOptions) -> dict:
    """Sonar and camera only, placed where the external autopilot at ``opts.autopilot`` says.

    Scans go to ``opts.connect`` when given, else back over the autopilot link;
    one per ``motion.step`` of the autopilot's own ``time_boot_ms``.
    """
    assert opts.autopilot is not None
    auto = Link(opts.autopilot, opts.sysid, SENSOR_COMPONENT, opts.signing_key)
    out = Link(opts.connect, opts.sysid, SENSOR_COMPONENT, opts.signing_key) if opts.connect else auto
    rng_world, rng_sonar, _ = rng_streams(opts.seed)
    world = world.draw_targets(rng_world, mission.area)
    truth = Truth.of(mission, world.truth, world.source)
    suite = SensorSuite(truth, mission.area, world, rng_sonar)
    pose: dict[str, np.ndarray] = {}
    enc = out.encoder(SENSOR_COMPONENT)

    def tell(text: str) -> None:
        log.warning("%s", text)
        send_statustext(enc, M.MAV_SEVERITY_WARNING, text)

    rejections = Rejections("sim_vehicle", tell)
    sensors = SensorNode(suite, enc, lambda _t: pose.get("p"), rejections)
    reports = PositionReports(rejections)
    step_ms = int(round(truth.motion.step * 1000))
    last_step, last_beat, asked = -1, 0.0, 0.0
    links = (auto,) if out is auto else (auto, out)
    heard = time.monotonic()
    try:
        while True:
            if time.monotonic() - heard > AUTOPILOT_SILENCE:
                print(f"sim_vehicle: autopilot silent for {AUTOPILOT_SILENCE:g} s, stopping",
                      file=sys.stderr)
                raise KeyboardInterrupt
            for link in links:
                msgs = link.poll(0.02 if link is auto else 0.0)
                if link is auto and msgs:
                    heard = time.monotonic()
                for msg in msgs:
                    # positions only from the autopilot's own link: a router (the companion)
                    # forwards them to the sensors' link too, later, and the two copies
                    # interleaved would run the clock back and forth
                    if link is auto and msg.get_type() == "LOCAL_POSITION_NED" and \
                            msg.get_srcSystem() == opts.sysid and \
                            msg.get_srcComponent() == AUTOPILOT_COMPONENT and reports.believe(msg):
                        pose["p"] = np.array([msg.x, msg.y, msg.z], dtype=float)
                        step = msg.time_boot_ms // step_ms
                        if step != last_step:
                            last_step = step
                            sensors.send_scan(msg.time_boot_ms / 1000.0)
                            if opts.duration is not None and \
                                    msg.time_boot_ms / 1000.0 >= opts.duration:
                                raise KeyboardInterrupt
                    sensors.handle(msg, last_step * truth.motion.step)
            rejections.flush()
            wall = time.monotonic()
            if wall - last_beat >= _HEARTBEAT_WALL:
                sensors.heartbeat()
                last_beat = wall
            if wall - asked >= 5.0 and "p" not in pose:  # ask the autopilot for positions
                auto.encoder(SENSOR_COMPONENT).command_long_send(
                    opts.sysid, AUTOPILOT_COMPONENT, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 250000, 0, 0, 0, 0, 0)
                asked = wall
    except KeyboardInterrupt:
        pass
    finally:
        auto.close()
        if out is not auto:
            out.close()
    return _report({"scans": suite.scan_id, "seed": opts.seed, "rejected": rejections.as_dict()},
                   opts)
