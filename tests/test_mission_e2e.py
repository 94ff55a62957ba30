"""End to end, in-process: the paper's missions with the default (paper) configuration."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.mission import load_mission
from companion.planning.turn_limits import turn_ok
from harness.results import read_results
from harness.runner import run_trial
from sim_vehicle.world import load_world

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"


@pytest.fixture(scope="module")
def paper_7_1():
    cfg = load_mission(MISSIONS / "paper_7_1.mission.toml")
    world = load_world(MISSIONS / "paper_7_1.world.toml", cfg.area)
    return cfg, world


def test_section_7_1_finds_all_15_targets_without_collision(paper_7_1):
    cfg, world = paper_7_1
    track: list[np.ndarray] = []
    r = run_trial(cfg, world, seed=1, strategy="paper",
                  on_step=lambda step, s: track.append(s.last_position.copy()))
    assert r.steps_to_all is not None, r.found_steps
    # the flown path obeys Eq. 29-32 and the climb limit at every step, never exceeds 2 m/step
    moves = np.diff(np.array(track), axis=0)
    lengths = np.linalg.norm(moves, axis=1)
    assert lengths.max() <= cfg.step_length + 1e-9
    dirs = [m / n for m, n in zip(moves, lengths, strict=True) if n > 1e-6]
    bad = [i for i in range(1, len(dirs)) if not turn_ok(dirs[i - 1], dirs[i], cfg.planner)]
    assert not bad and r.turn_violations == 0
    assert r.infeasible_setpoints == 0  # every step flown exactly, the first from the start yaw too
    assert all(s is not None for s in r.found_steps) and r.targets == 15
    assert r.collisions == 0 and r.left_area == 0
    assert r.min_clearance > cfg.planner.safety_margin - 1.0
    # Table 6 sampling: one value every 600 steps, starting at 512 cells of uncertainty 1
    assert r.uncertainty[0] == pytest.approx(512.0)
    # (a contact can make a cell uncertain again, so the curve need not be monotone)
    assert all(0.0 <= u <= 512.0 for u in r.uncertainty) and r.uncertainty[-1] < 100.0


def test_same_seed_same_mission(paper_7_1):
    cfg, world = paper_7_1
    a = run_trial(cfg, world, seed=3, strategy="paper", max_steps=1500)
    b = run_trial(cfg, world, seed=3, strategy="paper", max_steps=1500)
    assert a == b
    c = run_trial(cfg, world, seed=4, strategy="paper", max_steps=1500)
    assert c.path_length != a.path_length or c.found_steps != a.found_steps


@pytest.mark.parametrize("strategy", ["coverage", "lawnmower"])
def test_baselines_start_and_stay_safe(paper_7_1, strategy):
    cfg, world = paper_7_1
    r = run_trial(cfg, world, seed=2, strategy=strategy, max_steps=3000)
    assert r.collisions == 0 and r.left_area == 0
    # the pattern keeps the vehicle moving at cruise speed (no stall at waypoints)
    assert r.path_length >= 0.95 * cfg.step_length * r.steps
    assert r.uncertainty[-1] < r.uncertainty[0] - 30  # a 3000-step sweep sees ~60 cells
    # the points never in view: more than a searched cell may leave of its own, fewer than all
    per, left = 64, (1.0 - cfg.status.searched_fraction) * 64
    searched = round(r.coverage * 512)
    assert (512 - searched) * left < r.unseen < (512 - searched) * per + searched * left + 1


def _cli(*args: str, package: str = "companion") -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", package, *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=120)


def _batch(*args: str) -> subprocess.CompletedProcess:
    return _cli("batch", *args, package="harness")


def test_batch_cli_writes_json_per_trial(tmp_path):
    out = tmp_path / "r.json"
    p = _batch("--mission", "missions/paper_7_1.mission.toml", "--world",
             "missions/paper_7_1.world.toml", "--trials", "2", "--seed", "5", "--max-steps", "400",
             "--json", str(out), "--no-revisit", "--strategy", "paper")
    assert p.returncode == 0, p.stderr
    assert "steps_to_all" in p.stdout and "all found in 0/2 trials" in p.stdout
    header, trials, summaries = read_results(out)
    assert sorted(t["seed"] for t in trials) == [5, 6]
    t = trials[0]
    for key in ("steps_to_all", "found_steps", "path_length", "false_suspects", "min_clearance",
                "collisions", "uncertainty"):
        assert key in t
    assert t["steps_to_all"] is None and len(t["found_steps"]) == 15
    assert header["no_revisit"] is True and summaries[0]["summary"]["trials"] == 2


def test_bad_mission_file_is_one_clear_line(tmp_path):
    bad = tmp_path / "bad.mission.toml"
    bad.write_text("[sonar]\npd = 1.5\n")
    p = _batch("--mission", str(bad), "--random-targets", "3")
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert "bad.mission.toml" in p.stderr and "pd" in p.stderr
    p = _batch("--mission", str(tmp_path / "missing.toml"), "--random-targets", "3")
    assert p.returncode == 2 and "no such file" in p.stderr and "Traceback" not in p.stderr


def test_every_command_has_help():
    for args in (("--help",), ("run", "--help"), ("review", "--help"), ("params", "--help")):
        p = _cli(*args)
        assert p.returncode == 0 and "usage" in p.stdout.lower()
    for args in (("--help",), ("batch", "--help")):
        p = _cli(*args, package="harness")
        assert p.returncode == 0 and "usage" in p.stdout.lower()


def test_mission_reference_page_is_current():
    from companion.cli import params_markdown

    page = (ROOT / "docs" / "mission-reference.md").read_text()
    hint = "regenerate: python -m companion params > docs/mission-reference.md"
    assert page.strip() == params_markdown().strip(), hint
