"""Fuzzing the vehicle's receive path (hypothesis), and both processes during a mission (UDP).

In process: every message the vehicle's autopilot and sensor nodes act on (commands, mode,
setpoints, stream and parameter requests, lockstep answers, camera requests) and others, with
field values drawn by hypothesis, from the engaged companion's ids or any others, decoded off
the bytes and handed to the nodes' handlers; random bytes and corrupted frames too. Nothing may
raise, and a dropped message is counted once and changes nothing.

Over UDP: a lockstep mission on ``missions/small.*`` — ``python -m sim_vehicle`` and the
companion — while fuzz frames (:func:`benchmarks.soak.fuzz_frames`) go to both processes: every
target is still found, with no collision and no area exit.
"""

from __future__ import annotations

from typing import Any

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from benchmarks.soak import TO_VEHICLE, fuzzed_mission
from companion.dialect import mavlink as M
from companion.mission import load_mission
from sim_vehicle.mavlink.nodes import SensorNode, VehicleNode
from sim_vehicle.mavlink.sensors import SensorSuite
from sim_vehicle.mavlink.simulation import Simulation
from sim_vehicle.world import load_world
from tests.test_fuzz_companion import decode_all, messages, packed, sources
from tests.test_hostile_input import MISSION, US, WORLD, Sent, engage

FUZZ = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
KINDS = TO_VEHICLE[0]


def nodes() -> tuple[VehicleNode, SensorNode]:
    """The small mission's autopilot (lockstep, engaged by the companion) and sensor nodes."""
    mission = load_mission(MISSION)
    sim = Simulation(mission, load_world(WORLD, mission.area), seed=0)
    out = Sent()
    node = VehicleNode(sim, M.MAVLink(out, srcSystem=1, srcComponent=1), (0.0, 0.0, 0.0),
                       lockstep=True)
    engage(node)
    node.gate.expect(1000)
    suite = SensorSuite(sim.truth, sim.area, sim.world, sim.rng_sonar)
    sensors = SensorNode(suite, M.MAVLink(out, srcSystem=1, srcComponent=158), sim.true_position,
                         node.rejections)
    return node, sensors


NODE, SENSORS = nodes()


def state(node: VehicleNode) -> tuple:
    """What a message may change in the vehicle."""
    ap, sim = node.sim.autopilot, node.sim
    return (ap.mode, ap.armed, None if ap.setpoint is None else ap.setpoint.tolist(),
            ap.setpoint_velocity.tolist(), ap.legs, ap.failsafe,
            tuple(sim.params.get(n) for n in sim.params.names()), dict(node.streams.intervals),
            node.gate.last, frozenset(node.gate.partners))


def deliver(msg: Any) -> None:
    before, n = state(NODE), NODE.rejections.total
    NODE.handle(msg, 1.0)
    SENSORS.handle(msg, 1.0)
    if NODE.rejections.total > n:
        assert NODE.rejections.total == n + 1
        assert state(NODE) == before, NODE.rejections.as_dict()


@FUZZ
@given(msg=messages(KINDS), src=sources((US,)))
# a camera request near float32's limits: its distance from the vehicle is beyond float32
@example(msg=M.MAVLink_auv_camera_request_message(0, 0, 0, 0, 0.0, 2.4e38, 2.4e38), src=US)
def test_any_message_with_any_fields(msg, src):
    for m in decode_all(packed(msg, src)):
        deliver(m)


@FUZZ
@given(data=st.binary(max_size=600))
def test_random_bytes(data):
    for m in decode_all(data):
        deliver(m)


@FUZZ
@given(msg=messages(KINDS), src=sources((US,)),
       changes=st.lists(st.tuples(st.integers(0, 300), st.integers(0, 255)), min_size=1, max_size=4))
def test_valid_frames_with_bytes_changed(msg, src, changes):
    frame = bytearray(packed(msg, src))
    for at, value in changes:
        frame[at % len(frame)] = value
    for m in decode_all(bytes(frame)):
        deliver(m)


def test_a_mission_under_fuzz_at_both_processes_finds_every_target(tmp_path):
    r = fuzzed_mission(MISSION, WORLD, tmp_path, frames=4000, rate=4000.0, wall_timeout=60.0)
    s, truth = r["companion"], r["truth"]
    assert r["fuzz"] == {"to_companion": 4000, "to_vehicle": 4000, "all_sent_before_the_end": True}
    assert s["end"] == "done" and r["found"] == 3
    assert truth["collisions"] == 0 and truth["area_exits"] == 0 and truth["mode"] == "GUIDED"
    assert sum(s["rejected"].values()) > 0 and sum(truth["rejected"].values()) > 0
