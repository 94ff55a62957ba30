"""The simulator's truth apart from the companion's belief (sim_vehicle.truth).

The mission file is what the companion believes; the world file's ``[sonar]``,
``[motion]`` and ``[camera]`` tables and the vehicle's ``SIM_*`` parameters are
what the simulated vehicle really is, defaulting to the mission's values.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from companion.config import MissionConfig
from companion.mission import load_mission
from companion.observations import ContactKind
from companion.params import ConfigError
from harness.runner import SimBackend, run_trial
from sim_vehicle.mavlink.simulation import Simulation
from sim_vehicle.truth import Truth
from sim_vehicle.world import load_world

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
MISSION = load_mission(MISSIONS / "paper_7_1.mission.toml")


def _world(tmp_path: Path, extra: str):
    base = (MISSIONS / "paper_7_1.world.toml").read_text()
    path = tmp_path / "w.world.toml"
    path.write_text(base + "\n" + extra if extra.startswith("[") else extra + base)
    return load_world(path, MISSION.area)


def test_the_truth_is_the_mission_where_the_world_says_nothing(tmp_path):
    plain = load_world(MISSIONS / "paper_7_1.world.toml", MISSION.area)
    t = Truth.of(MISSION, plain.truth)
    s, p = MISSION.sonar, MISSION.planner
    assert (t.sonar.range, t.sonar.pd, t.sonar.pf) == (s.range, s.pd, s.pf)
    assert (t.motion.speed, t.motion.direct_turn, t.motion.max_climb) == \
        (p.speed, p.direct_turn, p.max_climb)
    assert t.camera.range == MISSION.suspect.confirm_distance
    w = _world(tmp_path, "[sonar]\npd = 0.7\npf = 0.2\n[motion]\nspeed = 1.5\n")
    t = Truth.of(MISSION, w.truth, w.source)
    assert (t.sonar.pd, t.sonar.pf, t.motion.speed) == (0.7, 0.2, 1.5)
    assert t.sonar.range == s.range and t.motion.direct_turn == p.direct_turn  # the rest: mission


@pytest.mark.parametrize("extra, field", [
    ("[sonar]\npd = 1.5\n", "pd"),
    ("[sonar]\ndepth = 3\n", "depth"),
    ("[motion]\nspeed = 0\n", "speed"),
    ("[camera]\nrange = 'far'\n", "range"),
    ("sonar = 3\n", "[sonar]"),
])
def test_a_bad_truth_table_is_one_line_naming_file_and_field(tmp_path, extra, field):
    with pytest.raises(ConfigError) as err:
        _world(tmp_path, extra)
    assert "w.world.toml" in str(err.value) and field in str(err.value)


def test_a_sonar_cell_that_does_not_tile_the_area_is_refused(tmp_path):
    w = _world(tmp_path, "[sonar]\ncell = 300\n")
    with pytest.raises(ConfigError, match="cell"):
        Truth.of(MISSION, w.truth, w.source)


def test_the_vehicle_flies_its_true_speed_not_the_planned_one(tmp_path):
    w = _world(tmp_path, "[motion]\nspeed = 1.0\n")
    slow = run_trial(MISSION, w, seed=1, max_steps=200)
    assert slow.path_length <= 200 * 1.0 + 1e-6
    assert slow.infeasible_setpoints > 150  # the planner (2 m/s) asks for more than it can fly
    fast = run_trial(MISSION, load_world(MISSIONS / "paper_7_1.world.toml", MISSION.area), seed=1,
                     max_steps=200)
    assert fast.path_length > 1.9 * 200 and fast.infeasible_setpoints == 0


def _false_contacts(backend: SimBackend, steps: int) -> int:
    """Target contacts farther than 15 m from every true target, flying north-east-down."""
    truth, false = backend.sim.world.targets, 0
    for _ in range(steps):
        obs = backend.next_observation(3.0)
        for c in obs.scan.contacts:
            if c.kind is ContactKind.TARGET and np.linalg.norm(truth - c.position, axis=1).min() > 15:
                false += 1
        backend.send_setpoint(obs.position + np.array([1.0, 1.0, 1.0]), obs.time)
    return false


def test_the_sonar_reports_as_the_truth_says_while_the_map_assumes_the_mission(tmp_path):
    """A true sonar without false alarms (pf 0) reports none, while the companion's mission
    still says pf 0.1; the matched sonar reports some."""
    perfect = SimBackend(MISSION, _world(tmp_path, "[sonar]\npf = 0.0\n"), seed=3)
    assert perfect.suite.sonar.params.pf == 0.0 and MISSION.sonar.pf == 0.1
    assert _false_contacts(perfect, 100) == 0
    matched = SimBackend(MISSION, load_world(MISSIONS / "paper_7_1.world.toml", MISSION.area), 3)
    assert _false_contacts(matched, 100) > 5  # few cells in view near the start corner


def test_sim_parameters_set_the_truth_never_the_mission():
    world = load_world(MISSIONS / "paper_7_1.world.toml", MISSION.area)
    sim = Simulation(MISSION, world, seed=0)
    sim.set_param("SIM_SONAR_PD", 0.3)
    sim.set_param("SIM_SPEED", 1.0)
    sim.set_param("SIM_CAM_RANGE", 4.0)
    sim.set_param("SIM_WP_ACCEL", 0.0)  # the bare position target below flown at full speed
    assert (sim.truth.sonar.pd, sim.truth.motion.speed, sim.truth.camera.range) == (0.3, 1.0, 4.0)
    assert MISSION.sonar.pd == 0.9 and MISSION.planner.speed == 2.0
    ap, start = sim.autopilot, sim.motion.position
    ap.arm(True, 0.0, start)
    ap.set_mode(4, 0.0, start)
    ap.set_position_target(1, 0x0DF8, start + np.array([10.0, 0.0, 0.0]), np.zeros(3), 0.0)
    sim.begin_step(0.0)
    assert np.linalg.norm(sim.motion.position - start) == pytest.approx(1.0)  # the true speed


def test_defaults_reproduce_the_belief_exactly():
    """With no truth given, the simulator is the mission: the same cfg under another name."""
    cfg = dataclasses.replace(MissionConfig(), name="other")
    assert Truth.of(cfg) == Truth.of(MissionConfig())
