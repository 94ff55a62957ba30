"""Bad mission and world files: one clear line naming the file and the field, never a traceback.

Every case is a real file on disk read by the real loaders (and, for the command lines, the
real processes): limits on what the grid, the sonar lattice and the world would allocate,
checked before anything is allocated; numeric fields out of range; files that are missing,
not UTF-8, binary or not TOML; obstacles containing the start or a target. Every shipped
mission/world pair still loads.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from companion.config import TABLES, MissionConfig
from companion.mission import MAX_FILE_BYTES, load_mission, read_toml
from companion.params import ConfigError
from sim_vehicle.mavlink.params import ParamStore
from sim_vehicle.truth import Truth
from sim_vehicle.world import empty_world_warning, load_world

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"
#: the 300 m cube of 27 cells with three targets and one obstacle
SMALL = read_toml(MISSIONS / "small.mission.toml")
SMALL_WORLD = MISSIONS / "small.world.toml"
#: worlds whose mission has another name (the rest pair by name)
PAIRS = {"fine_10m": "paper_7_1", "paper_table3_inner": "paper_table3",
         "stress_corners": "paper_table3", "stress_obstacles": "paper_table3"}


def _value(v: object) -> str:
    """One TOML value: a number (``nan`` too), a string or a list of them."""
    if isinstance(v, list):
        return "[" + ", ".join(map(_value, v)) + "]"
    return "nan" if v != v else json.dumps(v)


def _toml(data: dict) -> str:
    """``data`` (top-level scalars and one level of tables) as TOML text."""
    top = [f"{k} = {_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    tables = [f"[{k}]\n" + "".join(f"{f} = {_value(x)}\n" for f, x in v.items())
              for k, v in data.items() if isinstance(v, dict)]
    return "\n".join(top) + "\n" + "\n".join(tables)


def _mission(tmp_path: Path, changes: dict) -> Path:
    """The small mission with ``changes`` ({section: {field: value}}) written to a file."""
    data = {k: dict(v) if isinstance(v, dict) else v for k, v in SMALL.items()}
    for section, fields in changes.items():
        data.setdefault(section, {}).update(fields)
    path = tmp_path / "x.mission.toml"
    path.write_text(_toml(data))
    return path


def _load_pair(mission: Path, world: Path) -> tuple[MissionConfig, Truth]:
    """What the vehicle loads: the mission, the world in its area, the truth of both."""
    cfg = load_mission(mission)
    w = load_world(world, cfg.area)
    return cfg, Truth.of(cfg, w.truth, w.source)


def _one_line(err: pytest.ExceptionInfo, path: Path, *parts: str) -> str:
    line = str(err.value)
    assert line.startswith(str(path)), line
    assert "\n" not in line
    for part in parts:
        assert part in line, line
    return line


# --- mission files -------------------------------------------------------------------------

MISSION_CASES = [
    # memory limits, checked before allocating
    ({"area": {"size": [1e6, 1e6, 1e6]}}, "[area] cell", "1e+12 cells, more than the limit 4,000,000"),
    ({"area": {"cell": 0.001}}, "[area] cell", "2.7e+16 cells, more than the limit 4,000,000"),
    ({"sonar": {"sample_spacing": 0.01}}, "[sonar] sample_spacing", "more than the limit 16,000,000"),
    ({"area": {"size": [100.0, 100.0, 100.0], "cell": 1.0}, "sonar": {"sample_spacing": 1.0}},
     "[sonar] range", "cells of 1 m in one scan, more than the limit 50,000"),
    ({"sonar": {"sample_spacing": 1.5}}, "[sonar] sample_spacing",
     "in one scan, more than the limit 1,000,000"),
    ({"sonar": {"sample_spacing": 5.0}}, "[sonar] sample_spacing",
     ("scan tables of 8,000 x", "more than the limit 5,000,000")),
    ({"attraction": {"influence": 1e4}}, "[attraction] influence", "more than the limit 50,000"),
    ({"mission": {"max_steps": 10**12}}, "max_steps", "must be <= 10000000"),
    ({"mission": {"expected_targets": 10**6}}, "expected_targets", "must be <= 1000"),
    # the step
    ({"planner": {"step": 1e-9}}, "step", "must be >= 0.001"),
    ({"planner": {"step": 0.0015}}, "[planner] step", "not a whole number of milliseconds"),
    ({"planner": {"step": 0.001, "speed": 0.1}}, "[planner] step",
     "1,000,000 steps to cross one 100 m cell, more than the limit 10,000"),
    ({"planner": {"step": 100.0, "speed": 10.0}}, "[planner] step",
     "flies 1000 m a step, longer than the area's smallest side 300 m"),
    # lengths, coordinates, ranges
    ({"suspect": {"cluster_radius": 1e300}}, "[suspect] cluster_radius",
     "longer than the limit 1e+07 m"),
    ({"planner": {"safety_margin": 1e8}}, "[planner] safety_margin", "longer than the limit"),
    ({"area": {"origin": [1e300, 0.0, 0.0]}}, "origin", "must be <= 10000000.0"),
    ({"area": {"cell": 400.0}}, "[area]", "cell 400 is larger than the size"),
    ({"sonar": {"range": 1e300}}, "range", "must be <= 1000.0"),
    ({"planner": {"speed": 20.0}}, "speed", "must be <= 10.0"),
    ({"planner": {"azimuth_step": 400.0}}, "azimuth_step", "must be <= 180.0"),
    ({"planner": {"size_exponent": 300.0}}, "size_exponent", "must be <= 3.0"),
    ({"gain": {"early": [0.6, -0.1, 0.2, 0.1, 0.0]}}, "early", "must be >= 0.0"),
    ({"sonar": {"pd": float("nan")}}, "pd", "must be finite"),
    ({"probability": {"p0": 0.95}}, "[probability] p0", "p_max = 0.9"),
    ({"attraction": {"A": 1.9}}, "[attraction]", "A + mu * max(B, source_value) = 2.35 must be < 2"),
    ({"revisit": {"mu": 2.0}}, "[revisit]", "A + release_value + mu * B = 3.2 must be < 2"),
]


@pytest.mark.parametrize("changes, field, message", MISSION_CASES,
                         ids=[f"{i}-{field}" for i, (_, field, _) in enumerate(MISSION_CASES)])
def test_a_bad_mission_is_one_line_naming_file_field_and_limit(tmp_path, changes, field, message):
    path = _mission(tmp_path, changes)
    with pytest.raises(ConfigError) as err:
        load_mission(path)
    _one_line(err, path, field, *((message,) if isinstance(message, str) else message))


# --- files that are not TOML -----------------------------------------------------------------

FILE_CASES = [
    (b"name = \"\xff\xfe\"\n", ("not UTF-8 text (byte 0xff at offset 8)",)),
    (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", ("not UTF-8 text (byte 0x89 at offset 0)",)),
    (b"\x00\x01\x02\x03", ("not valid TOML",)),
    (b"[area]\nsize = [300, 300\n", ("not valid TOML", "(at end of document, after line 2)")),
    (b"name = \"x\"\n[area]\ncell = \n", ("not valid TOML", "line 3")),
    (b"name = " + b"[" * 100_000, ("not valid TOML: arrays or tables nested too deeply",)),
    (b"#" * (MAX_FILE_BYTES + 1), ("longer than 10,000,000 bytes",)),
]


@pytest.mark.parametrize("loader", ["mission", "world"])
@pytest.mark.parametrize("content, message", FILE_CASES)
def test_a_file_that_is_not_toml_text_is_named(tmp_path, loader, content, message):
    path = tmp_path / f"x.{loader}.toml"
    path.write_bytes(content)
    with pytest.raises(ConfigError) as err:
        load_mission(path) if loader == "mission" else load_world(path)
    _one_line(err, path, *message)


@pytest.mark.parametrize("loader", [load_mission, load_world])
def test_a_missing_or_unreadable_file_is_named(tmp_path, loader):
    with pytest.raises(ConfigError) as err:
        loader("/dev/zero")  # a device that never ends: refused after MAX_FILE_BYTES
    _one_line(err, Path("/dev/zero"), "longer than")
    with pytest.raises(ConfigError) as err:
        loader(tmp_path / "missing.toml")
    _one_line(err, tmp_path / "missing.toml", "no such file")
    with pytest.raises(ConfigError) as err:
        loader(tmp_path)
    _one_line(err, tmp_path, "cannot read")


# --- world files -----------------------------------------------------------------------------

OBSTACLE = "[[obstacles]]\ncenter = [150.0, 150.0, 120.0]\nradius = 20.0\n"
TARGET = "[[targets]]\nposition = [80.0, 210.0, 60.0]\n"

WORLD_CASES = [
    ("[random_targets]\ncount = 1000000000\n", "[random_targets]", "count: must be <= 1000"),
    (OBSTACLE * 1001, "obstacles", "1,001 blocks, more than the limit 1,000"),
    (TARGET * 1001, "targets", "1,001 blocks, more than the limit 1,000"),
    (TARGET + "[[obstacles]]\ncenter = [150.0, 150.0, 120.0]\nradius = 1e300\n",
     "obstacles[0].radius", "at most the area's diagonal 519.615 m, got 1e+300"),
    (TARGET + "[[obstacles]]\ncenter = [150.0, 150.0, 1e300]\nradius = 10\n",
     "obstacles[0].center", "lies beyond 1e+07 m of the origin"),
    (TARGET + OBSTACLE + "[[obstacles]]\ncenter = [10.0, 10.0, 10.0]\nradius = 30\n",
     "obstacles[1]", "contains the vehicle's start [0.0, 0.0, 0.0]"),
    (OBSTACLE + "[[obstacles]]\ncenter = [80.0, 200.0, 60.0]\nradius = 15\n" + TARGET,
     "targets[0].position", "lies inside an obstacle: obstacles[1] (center [80.0, 200.0, 60.0]"),
    # the simulated truth: checked against the mission (Truth.of), as the vehicle does
    (TARGET + "[motion]\nstep = 1e-9\n", "[motion] step", "not a whole number of milliseconds"),
    (TARGET + "[sonar]\nsample_spacing = 0.01\n", "[sonar] sample_spacing",
     "more than the limit 16,000,000"),
    (TARGET + "[sonar]\ncell = 0.001\n", "[sonar] cell", "more than the limit 4,000,000"),
]


@pytest.mark.parametrize("text, field, message", WORLD_CASES,
                         ids=[f"{i}-{f}" for i, (_, f, _) in enumerate(WORLD_CASES)])
def test_a_bad_world_is_one_line_naming_file_and_field(tmp_path, text, field, message):
    world = tmp_path / "x.world.toml"
    world.write_text(text)
    with pytest.raises(ConfigError) as err:
        _load_pair(MISSIONS / "small.mission.toml", world)
    _one_line(err, world, field, message)


def test_an_empty_world_is_a_warning_not_an_error(tmp_path):
    world = tmp_path / "x.world.toml"
    world.write_text('name = "empty"\n' + OBSTACLE)
    cfg, _ = _load_pair(MISSIONS / "small.mission.toml", world)
    w = load_world(world, cfg.area)
    line = empty_world_warning(w, cfg.mission.expected_targets)
    assert line == (f"warning: {world}: no targets ([[targets]] or [random_targets]) but the "
                    "mission expects 3; the search runs to max_steps")
    assert empty_world_warning(w, 0) is None
    assert empty_world_warning(load_world(SMALL_WORLD, cfg.area), 3) is None


def _pairs() -> list[tuple[Path, Path]]:
    out = []
    for mission in sorted(MISSIONS.glob("*.mission.toml")):
        stem = mission.name.split(".")[0]
        out.append((mission, MISSIONS / f"{PAIRS.get(stem, stem)}.world.toml"))
    for world in sorted(MISSIONS.glob("*.world.toml")):
        stem = world.name.split(".")[0]
        if stem in PAIRS:
            out.append((MISSIONS / f"{PAIRS[stem]}.mission.toml", world))
    return out


@pytest.mark.parametrize("mission, world", _pairs(), ids=lambda p: p.name)
def test_every_shipped_pair_loads_without_warning(mission, world):
    cfg, truth = _load_pair(mission, world)
    assert empty_world_warning(load_world(world, cfg.area), cfg.mission.expected_targets) is None
    ParamStore(truth)  # the vehicle's parameter ranges accept it too


def test_every_shipped_file_is_in_a_pair():
    paired = {p for pair in _pairs() for p in pair}
    assert set(MISSIONS.glob("*.toml")) <= paired


# --- the vehicle's parameter ranges ----------------------------------------------------------

#: mission fields whose value the vehicle takes as its truth and range-checks as SIM_* parameters
VEHICLE_FIELDS = [("planner", "speed"), ("planner", "direct_turn"), ("sonar", "range"),
                  ("suspect", "confirm_distance")]


@pytest.mark.parametrize("section, name", VEHICLE_FIELDS)
def test_a_mission_at_the_end_of_its_ranges_is_accepted_by_the_vehicle(tmp_path, section, name):
    """A mission that loads never fails later at the vehicle's start with a line naming no file."""
    f = {f.name: f for f in dataclasses.fields(TABLES[section])}[name]
    lo, hi = f.metadata["lo"], f.metadata["hi"]
    for value in (lo + 1e-9 if f.metadata.get("lo_open") else lo, hi):
        # one sample point a cell, so that the longest sonar range stays within the lattice limits
        changes = {"sonar": {"sample_spacing": 100.0}}
        changes.setdefault(section, {})[name] = value
        cfg = load_mission(_mission(tmp_path, changes))
        store = ParamStore(Truth.of(cfg))  # raises ValueError when a SIM_* range refuses it
        assert store.truth == Truth.of(cfg)


# --- the command lines -----------------------------------------------------------------------

def _cli(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, MAVLINK20="1")
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=60)


def _one_error_line(p: subprocess.CompletedProcess, path: Path, *parts: str) -> None:
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {path}"), p.stderr
    for part in parts:
        assert part in lines[0], p.stderr


@pytest.fixture
def huge(tmp_path: Path) -> Path:
    return _mission(tmp_path, {"area": {"cell": 0.001}})


def test_companion_run_exits_2_with_one_line(huge):
    p = _cli("companion", "run", "--mission", str(huge), "--connect", "udpin:127.0.0.1:9")
    _one_error_line(p, huge, "[area] cell", "more than the limit 4,000,000")


def test_sim_vehicle_exits_2_with_one_line(tmp_path, huge):
    p = _cli("sim_vehicle", "--mission", str(huge), "--world", str(SMALL_WORLD),
             "--connect", "udpout:127.0.0.1:9")
    _one_error_line(p, huge, "[area] cell", "more than the limit 4,000,000")
    world = tmp_path / "x.world.toml"
    world.write_text(TARGET + "[motion]\nstep = 1e-9\n")  # refused where the truth is built
    p = _cli("sim_vehicle", "--mission", str(MISSIONS / "small.mission.toml"), "--world", str(world),
             "--connect", "udpout:127.0.0.1:9")
    _one_error_line(p, world, "[motion] step", "milliseconds")


def test_harness_batch_exits_2_with_one_line_and_warns_of_an_empty_world(tmp_path, huge):
    p = _cli("harness", "batch", "--mission", str(huge), "--world", str(SMALL_WORLD))
    _one_error_line(p, huge, "[area] cell")
    p = _cli("harness", "batch", "--mission", str(MISSIONS / "small.mission.toml"),
             "--random-targets", "1000000000")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip() == "error: --random-targets: count: must be <= 1000, got 1000000000"
    world = tmp_path / "empty.world.toml"
    world.write_text('name = "empty"\n')
    p = _cli("harness", "batch", "--mission", str(MISSIONS / "small.mission.toml"), "--world",
             str(world), "--max-steps", "3", "--quiet")
    assert p.returncode == 0, p.stderr
    assert p.stderr.strip() == empty_world_warning(load_world(world), 3)


def test_sim_vehicle_warns_of_an_empty_world_and_runs(tmp_path):
    world = tmp_path / "empty.world.toml"
    world.write_text('name = "empty"\n')
    p = _cli("sim_vehicle", "--mission", str(MISSIONS / "small.mission.toml"), "--world", str(world),
             "--connect", "udpout:127.0.0.1:9", "--speedup", "50", "--duration", "1")
    assert p.returncode == 0, p.stderr
    assert p.stderr.splitlines()[0] == empty_world_warning(load_world(world), 3)
    assert "Traceback" not in p.stderr


def test_a_tlog_in_a_missing_folder_is_one_error_line(tmp_path):
    tlog = tmp_path / "nowhere" / "x.tlog"
    out = subprocess.run(
        [sys.executable, "-m", "companion", "run", "--mission",
         str(ROOT / "missions" / "small.mission.toml"), "--connect", "udpin:127.0.0.1:0",
         "--tlog", str(tlog)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip() == f"error: telemetry log {tlog}: No such file or directory"
