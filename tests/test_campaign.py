"""Campaigns (``harness batch``): local workers and a Dask cluster give the serial run's records,
a stopped campaign resumes with only its missing trials, sweeps run every combination.

Every campaign here is the hostile-link test's tiny mission (a slab of 40 m cells) with two random
targets, a fraction of a second a trial, so that a test takes about a second.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from harness.cli import main
from harness.results import read_results, trial_key
from harness.sweep import configurations, parse_sweep
from tests.test_lossy_link import TINY_MISSION

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def mission(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.mission.toml"
    path.write_text(TINY_MISSION)
    return path


def _batch(mission: Path, out: Path, *extra: str, trials: int = 4) -> int:
    return main(["batch", "--mission", str(mission), "--random-targets", "2", "--trials",
                 str(trials), "--seed", "7", "--json", str(out), "--quiet", *extra])


def _by_key(path: Path) -> dict:
    return {trial_key(r["config"], r["seed"]): r for r in read_results(path)[1]}


def test_local_workers_give_the_serial_records(mission, tmp_path, capsys):
    assert _batch(mission, tmp_path / "serial.jsonl", "--workers", "1") == 0
    serial = capsys.readouterr().out
    assert _batch(mission, tmp_path / "parallel.jsonl", "--workers", "2") == 0
    assert capsys.readouterr().out == serial  # the same table, in seed order
    one, two = _by_key(tmp_path / "serial.jsonl"), _by_key(tmp_path / "parallel.jsonl")
    assert sorted(one) == [("{}", s) for s in (7, 8, 9, 10)]
    assert one == two
    assert len({r["steps"] for r in one.values()}) > 1  # the seeds gave different missions


def test_a_stopped_campaign_resumes_with_only_its_missing_trials(mission, tmp_path, capsys):
    full = tmp_path / "full.jsonl"
    assert _batch(mission, full) == 0
    lines = full.read_text().splitlines(keepends=True)
    assert len(lines) == 1 + 4 + 1  # header, 4 trials, the summary
    stopped = tmp_path / "stopped.jsonl"  # killed while the third trial was being written
    stopped.write_text("".join(lines[:3]) + lines[3][: len(lines[3]) // 2])
    assert _batch(mission, stopped) == 0
    again = stopped.read_text().splitlines(keepends=True)
    assert again[:3] == lines[:3]  # header and the two finished trials kept as they were
    ran = [json.loads(line) for line in again[3:-1]]
    assert sorted(r["seed"] for r in ran) == sorted(json.loads(x)["seed"] for x in lines[3:5])
    assert _by_key(stopped) == _by_key(full)
    assert read_results(stopped)[2] == read_results(full)[2]  # the same summary
    capsys.readouterr()
    # another campaign's file is refused (one line, file untouched) unless --overwrite
    before = stopped.read_bytes()
    assert _batch(mission, stopped, "--strategy", "coverage") == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {stopped} holds another campaign's results") and "strategy" in err
    assert "\n" not in err and stopped.read_bytes() == before
    assert _batch(mission, stopped, "--strategy", "coverage", "--overwrite", "--max-steps", "5",
                  trials=1) == 0
    assert [r["strategy"] for r in read_results(stopped)[1]] == ["coverage"]


def test_a_sweep_runs_every_combination_through_the_mission_loader(mission, tmp_path, capsys):
    out = tmp_path / "sweep.jsonl"
    assert _batch(mission, out, "--sweep", "sonar.pd=0.8,0.9", "--sweep", "planner.speed=2,1.5",
                  trials=2) == 0
    table = capsys.readouterr().out.splitlines()
    header, trials, summaries = read_results(out)
    combos = [{"sonar.pd": pd, "planner.speed": v} for pd in (0.8, 0.9) for v in (2.0, 1.5)]
    assert [s["config"] for s in summaries] == combos  # planned order: first sweep slowest
    assert sorted(trial_key(t["config"], t["seed"]) for t in trials) == sorted(
        trial_key(c, s) for c in combos for s in (7, 8))
    assert len(table) == 3 + len(combos) and table[-1].split()[:3] == ["0.9", "1.5", "2"]
    # a record is the mission with the swept values: the same as that mission file's
    written = tmp_path / "written.mission.toml"
    written.write_text(TINY_MISSION.replace("[sonar]\n", "[sonar]\npd = 0.8\n")
                       + "[planner]\nspeed = 1.5\n")
    assert _batch(written, tmp_path / "written.jsonl", trials=1) == 0
    direct = read_results(tmp_path / "written.jsonl")[1][0]
    assert _by_key(out)[trial_key(combos[1], 7)] == {**direct, "config": combos[1]}


@pytest.mark.parametrize("sweep, message", [
    ("sonar.pd=0.8,1.5", "--sweep planner.speed=2 sonar.pd=1.5: {m} [sonar]: pd: must be <= 1.0, got 1.5"),
    ("sonar.nope=1",
     "--sweep planner.speed=2 sonar.nope=1: {m} [sonar]: nope: unknown parameter (known: range"),
    ("nope.pd=1", "--sweep nope.pd=1: no table [nope] in a mission file (known: area, sonar"),
    ("sonar.pd", "--sweep 'sonar.pd': expected TABLE.FIELD=V1,V2,..."),
    ("sonar.pd=high", "--sweep sonar.pd=high: the values must be JSON values"),
    ("area.cell=50",
     "--sweep planner.speed=2 area.cell=50: {m} [area]: size (80.0, 80.0, 40.0) must be a multiple"),
    ("mission.expected_targets=1,2", "--sweep mission.expected_targets: set by the world's targets"),
    ("sonar.pd=0.9,0.90", "--sweep planner.speed=2 sonar.pd=0.9: the same configuration as an earlier one"),
])
def test_a_bad_sweep_is_one_line_before_anything_runs(mission, tmp_path, capsys, sweep, message):
    out = tmp_path / "never.jsonl"
    assert _batch(mission, out, "--sweep", "planner.speed=2,1.5", "--sweep", sweep) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: " + message.format(m=mission)) and err.count("\n") == 1, err
    assert not out.exists()


def test_sweep_values_are_named_as_the_loader_read_them(mission):
    data = {"area": {"size": [120.0, 120.0, 40.0], "cell": 40.0}}
    got = configurations(data, str(mission), [parse_sweep("sonar.range=100,50"),
                                              parse_sweep("area.start=[0,0,0],[40,40,0]")])
    assert [a for a, _ in got] == [{"sonar.range": r, "area.start": s} for r in (100.0, 50.0)
                                   for s in ([0.0, 0.0, 0.0], [40.0, 40.0, 0.0])]
    assert got[3][1].sonar.range == 50.0 and got[3][1].area.start == (40.0, 40.0, 0.0)


def test_a_dask_cluster_gives_the_in_process_records(mission, tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    import dask

    assert _batch(mission, tmp_path / "here.jsonl", "--workers", "1") == 0
    # worker processes forked from this one start with its imports (the spawned default
    # imports the whole stack anew in each worker: seconds)
    with dask.config.set({"distributed.worker.multiprocessing-method": "fork"}), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                     dashboard_address=":0") as cluster:
        assert _batch(mission, tmp_path / "there.jsonl", "--scheduler",
                      cluster.scheduler_address) == 0
        assert len(cluster.scheduler.workers) == 2
    assert _by_key(tmp_path / "there.jsonl") == _by_key(tmp_path / "here.jsonl")


def test_ctrl_c_stops_the_workers_and_keeps_every_finished_trial(mission, tmp_path):
    out = tmp_path / "stopped.jsonl"
    p = subprocess.Popen([sys.executable, "-m", "harness", "batch", "--mission", str(mission),
                          "--random-targets", "2", "--trials", "1000", "--workers", "2",
                          "--json", str(out), "--quiet"], cwd=ROOT, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "AUV_KERNELS": "numpy"})  # no numba to load: quicker
    try:
        deadline = time.monotonic() + 30
        while not (out.exists() and out.read_text().count("\n") >= 2):
            assert p.poll() is None and time.monotonic() < deadline, "no trial finished"
            time.sleep(0.02)
        workers = [int(x) for x in subprocess.run(["ps", "-o", "pid=", "--ppid", str(p.pid)],
                                                   capture_output=True, text=True).stdout.split()]
        assert len(workers) >= 2
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=10)
    finally:
        p.kill()
    assert p.returncode == 130, err
    kept = read_results(out)[1]
    assert 1 <= len(kept) < 1000
    assert err.strip() == f"interrupted: {len(kept)} finished trials are in {out}; the same " \
                          "command resumes"
    time.sleep(0.2)
    for pid in workers:  # stopped with the campaign
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
