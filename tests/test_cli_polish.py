"""The command lines as a user meets them: ``--version``, program names, a closed pipe, start-up
cost, ``companion init``.

Every command runs as a real process from the repository (``python -m ...``, and the console
scripts as pip generates them: ``sys.argv[0]`` set to the script's name, then ``main()``).
"""

from __future__ import annotations

import os
import struct
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest

from companion import cli_args
from companion.cli_args import BROKEN_PIPE_STATUS, DISTRIBUTION

ROOT = Path(__file__).resolve().parents[1]
#: the console scripts of pyproject.toml, as their generated wrappers run them
SCRIPTS = {"auv-companion": "companion.cli", "auv-sim-vehicle": "sim_vehicle.cli",
           "auv-harness": "harness.cli"}
MODULES = ("companion", "sim_vehicle", "harness")


def _run(args: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=60, **kw)


def _script(name: str, *args: str) -> subprocess.CompletedProcess:
    code = (f"import sys; from {SCRIPTS[name]} import main; sys.argv[0] = {name!r}; "
            "sys.exit(main())")
    return _run(["-c", code, *args])


@pytest.mark.parametrize("module", MODULES)
def test_version_of_every_module(module):
    res = _run(["-m", module, "--version"])
    assert res.returncode == 0, res.stderr
    assert res.stdout == f"python -m {module} {version(DISTRIBUTION)}\n"


def test_console_script_version_is_named_after_the_script():
    res = _script("auv-companion", "--version")
    assert res.returncode == 0 and res.stdout == f"auv-companion {version(DISTRIBUTION)}\n", res.stderr


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_console_scripts_have_their_own_names(name):
    usage = _script(name, "--help")
    assert usage.returncode == 0 and usage.stdout.startswith(f"usage: {name} ")
    assert "python -m" not in usage.stdout.splitlines()[0]


def test_console_script_subcommand_usage_is_named_after_the_script():
    res = _script("auv-companion", "run", "--help")
    assert res.returncode == 0 and res.stdout.startswith("usage: auv-companion run ")


def test_version_without_installed_metadata_says_unknown(monkeypatch):
    monkeypatch.setattr(cli_args, "DISTRIBUTION", "no-such-distribution-installed")
    assert cli_args.package_version() == "unknown"


def _tlog(path: Path) -> Path:
    """A small real telemetry log: heartbeats and status texts, as a ground station records."""
    from companion.dialect import mavlink

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out = b""
    for i in range(5):
        stamp = struct.pack(">Q", 1_700_000_000_000_000 + i * 1_000_000)
        hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_SUBMARINE,
                                               mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0, 3)
        out += stamp + hb.pack(mav)
        out += stamp + mavlink.MAVLink_statustext_message(6, f"step {i}".encode()).pack(mav)
    path.write_bytes(out)
    return path


def _into_closed_pipe(args: list[str]) -> subprocess.CompletedProcess:
    """Run with stdout a pipe whose reader is already gone (``| head`` that has finished)."""
    read, write = os.pipe()
    os.close(read)
    try:
        return subprocess.run([sys.executable, *args], cwd=ROOT, stdout=write,
                              stderr=subprocess.PIPE, text=True, timeout=60)
    finally:
        os.close(write)


@pytest.mark.parametrize("args,status", [
    (["-m", "companion", "params"], BROKEN_PIPE_STATUS),
    (["-m", "companion", "--version"], BROKEN_PIPE_STATUS),
    (["-m", "harness", "--version"], BROKEN_PIPE_STATUS),
    (["-m", "sim_vehicle", "--version"], BROKEN_PIPE_STATUS),
    # argparse's own help output ignores a failed write and exits 0
    (["-m", "companion", "run", "--help"], 0),
])
def test_closed_pipe_ends_quietly(args, status):
    res = _into_closed_pipe(args)
    assert res.returncode == status and res.stderr == ""


def test_review_into_closed_pipe_ends_quietly(tmp_path):
    log = _tlog(tmp_path / "gcs.tlog")
    ok = _run(["-m", "companion", "review", str(log), "--quiet"])
    assert ok.returncode == 0 and "MAV_TYPE_SUBMARINE" in ok.stdout  # the log is a real one
    res = _into_closed_pipe(["-m", "companion", "review", str(log), "--quiet"])
    assert res.returncode == BROKEN_PIPE_STATUS and res.stderr == ""


def test_a_broken_pipe_that_is_not_stdout_is_not_swallowed():
    # e.g. a TCP link whose peer went away: stdout is fine, so the error must surface
    code = ("import sys\nfrom companion.cli_args import quiet_broken_pipe\n"
            "@quiet_broken_pipe\ndef main():\n    print('working')\n"
            "    raise BrokenPipeError(32, 'socket')\nsys.exit(main())\n")
    res = _run(["-c", code])
    assert res.returncode == 1 and "BrokenPipeError" in res.stderr and res.stdout == "working\n"


def _loaded(args: list[str]) -> list[str]:
    res = _run(["-X", "importtime", *args])
    assert res.returncode == 0, res.stderr
    return [ln.rsplit("|", 1)[-1].strip() for ln in res.stderr.splitlines() if "|" in ln]


HEAVY = ("scipy", "filterpy", "companion.dialect.auv_search", "pymavlink")


@pytest.mark.parametrize("args", [["run", "--help"], ["review", "--help"], ["--help"],
                                  ["--version"]])
def test_help_loads_neither_scipy_nor_filterpy_nor_the_dialect(args):
    loaded = _loaded(["-m", "companion", *args])
    assert "companion.cli" in loaded  # the trace is real
    declared = {"run": "companion.run_command", "review": "companion.review.command"}.get(args[0])
    assert declared is None or declared in loaded
    assert not [m for m in loaded if any(m == h or m.startswith(h + ".") for h in HEAVY)]


def test_the_run_machinery_does_load_them():
    # the check above can fail: importing what `run` runs brings all of them in
    loaded = _loaded(["-c", "import companion.process"])
    assert {"scipy", "filterpy", "companion.dialect.auv_search"} <= set(loaded)


def test_init_copies_the_examples_and_never_overwrites(tmp_path):
    target = tmp_path / "missions"
    res = _run(["-m", "companion", "init", str(target)])
    assert res.returncode == 0, res.stderr
    shipped = sorted(p.name for p in (ROOT / "missions").glob("*.toml"))
    assert sorted(p.name for p in target.iterdir()) == shipped
    assert (target / "small.mission.toml").read_bytes() == (ROOT / "missions/small.mission.toml").read_bytes()
    # an edited file is kept, and nothing else is written either
    (target / "small.mission.toml").write_text("# mine\n")
    (target / "small.world.toml").unlink()
    again = _run(["-m", "companion", "init", str(target)])
    assert again.returncode == 2 and again.stderr.startswith("error: ") and "nothing copied" in again.stderr
    assert (target / "small.mission.toml").read_text() == "# mine\n"
    assert not (target / "small.world.toml").exists()


def test_init_into_a_file_is_an_error(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    res = _run(["-m", "companion", "init", str(f)])
    assert res.returncode == 2 and "not a directory" in res.stderr and f.read_text() == "x"


def test_an_initialised_mission_flies_in_process(tmp_path):
    assert _run(["-m", "companion", "init", str(tmp_path)]).returncode == 0
    res = _run(["-m", "harness", "batch", "--mission", str(tmp_path / "small.mission.toml"),
                "--world", str(tmp_path / "small.world.toml"), "--max-steps", "50", "--quiet"])
    assert res.returncode == 0 and "mission" in res.stdout, res.stderr
