"""The deployment kit (``deploy/``, ``docs/deployment.md``) and the packaging it installs.

* the systemd unit: ``systemd-analyze verify`` (where systemd is) and, everywhere, the keys
  that make it restart with a backoff, resume from its checkpoint and count SIGTERM's 143 as
  a clean stop; its command line, with the example environment file, parses;
* the Dockerfile: its entry point is a console script of ``pyproject.toml``, its command
  parses, the BlueOS labels are JSON of the shape BlueOS reads;
* every ``auv-companion`` command line in ``docs/deployment.md`` parses with the real parser;
* ``pyproject.toml`` lists every package and ships the example missions.
"""

from __future__ import annotations

import configparser
import json
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from companion.cli import build_parser, examples_dir

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
UNIT = ROOT / "deploy/systemd/auv-companion.service"
ENV = ROOT / "deploy/systemd/companion.env"
DOCKERFILE = ROOT / "deploy/Dockerfile"
DOC = ROOT / "docs/deployment.md"
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _unit() -> configparser.ConfigParser:
    cp = configparser.ConfigParser(interpolation=None, strict=False, delimiters=("=",))
    cp.optionxform = str  # type: ignore[assignment,method-assign]  # keys are case-sensitive
    cp.read_string(UNIT.read_text().replace("\\\n", " "))  # systemd's line continuation
    return cp


def _env() -> dict[str, str]:
    lines = [ln for ln in ENV.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    return dict(ln.split("=", 1) for ln in lines)


def _expand(command: str, env: dict[str, str]) -> list[str]:
    """systemd's expansion of ExecStart: ${VAR} is one word, $VAR splits on whitespace."""
    words: list[str] = []
    for word in shlex.split(command):
        if re.fullmatch(r"\$[A-Za-z_]\w*", word):
            words += env[word[1:]].split()
        else:
            words.append(re.sub(r"\$\{(\w+)\}", lambda m: env[m.group(1)], word))
    return words


def test_unit_restarts_with_backoff_and_counts_sigterm_as_clean():
    unit = _unit()
    service = unit["Service"]
    assert service["Restart"] == "on-failure"
    assert float(service["RestartSec"]) > 0
    assert int(unit["Unit"]["StartLimitBurst"]) >= 1 and int(unit["Unit"]["StartLimitIntervalSec"]) > 0
    assert "143" in service["SuccessExitStatus"].split()
    assert "2" in service["RestartPreventExitStatus"].split()  # a bad mission is not retried
    assert service["EnvironmentFile"].startswith("/etc/auv-companion/")
    assert unit["Install"]["WantedBy"] == "multi-user.target"


def test_unit_command_resumes_the_same_mission_from_its_checkpoint():
    argv = _expand(_unit()["Service"]["ExecStart"], _env())
    assert Path(argv[0]).name == "auv-companion" and argv[0] != "auv-companion"  # absolute path
    args = build_parser().parse_args(argv[1:])
    mission = _env()["AUV_MISSION"]
    assert args.command == "run"
    assert args.checkpoint == Path(f"/var/lib/auv-companion/{mission}.ckpt")
    assert args.mission == Path(f"/etc/auv-companion/{mission}.mission.toml")
    assert args.connect == ["/dev/ttyACM0,115200"] and args.on_exit == "hold"
    assert (examples_dir() / f"{mission}.mission.toml").is_file()  # `init` provides it


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze here")
def test_systemd_analyze_verifies_the_unit(tmp_path):
    # verify also checks that ExecStart's program exists: point it at this Python
    unit = tmp_path / "auv-companion.service"
    unit.write_text(UNIT.read_text().replace("/opt/auv-companion/bin/auv-companion", sys.executable))
    res = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0 and "auv-companion.service" not in res.stderr, res.stderr


def _instructions() -> list[tuple[str, str]]:
    text = re.sub(r"\\\n", "", DOCKERFILE.read_text())
    out = []
    for ln in text.splitlines():
        if ln.strip() and not ln.lstrip().startswith("#"):
            word, _, rest = ln.strip().partition(" ")
            out.append((word.upper(), rest.strip()))
    return out


def _labels() -> dict[str, str]:
    labels = {}
    for word, rest in _instructions():
        if word == "LABEL":
            key, _, value = rest.partition("=")
            labels[key] = shlex.split(value)[0]
    return labels


def test_dockerfile_entrypoint_is_a_console_script_and_its_command_parses():
    ins = dict(_instructions())
    entry, cmd = json.loads(ins["ENTRYPOINT"]), json.loads(ins["CMD"])
    assert entry == ["auv-companion"] and entry[0] in PYPROJECT["project"]["scripts"]
    args = build_parser().parse_args(cmd)
    assert args.command == "run" and args.checkpoint == Path("/var/lib/auv-companion/mission.ckpt")
    assert ins["USER"] not in ("root", "0")
    assert ins["FROM"].startswith("python:") and ins["FROM"].endswith("-slim")


def test_blueos_labels_are_json_as_blueos_reads_them():
    labels = _labels()
    assert labels["version"] == PYPROJECT["project"]["version"]
    assert labels["type"] in ("device-integration", "example", "theme", "other", "tool")
    assert re.fullmatch(r"core >= \d+(\.\d+)*", labels["requirements"])
    permissions = json.loads(labels["permissions"])
    host = permissions["HostConfig"]
    assert host["NetworkMode"] == "host"
    assert [d["PathOnHost"] for d in host["Devices"]] == ["/dev/ttyACM0"]
    assert any(b.endswith(":/var/lib/auv-companion:rw") for b in host["Binds"])
    authors = json.loads(labels["authors"])
    assert authors and all(set(a) == {"name", "email"} for a in authors)
    assert json.loads(labels["company"])["name"]
    tags = json.loads(labels["tags"])
    assert 0 < len(tags) <= 10 and all(re.fullmatch(r"[a-z0-9-]+", t) for t in tags)
    assert "{tag_name}" in labels["readme"] and labels["readme"].endswith("docs/deployment.md")


def _documented_command_lines() -> list[list[str]]:
    """The companion's arguments of every ``auv-companion`` (or ``docker run ... IMAGE``)
    command in the page's shell blocks."""
    blocks = re.findall(r"```sh\n(.*?)```", DOC.read_text(), flags=re.S)
    found = []
    for block in blocks:
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            if words[:1] == ["auv-companion"] or words[:1] == ["/opt/auv-companion/bin/auv-companion"]:
                found.append(words[1:])
            elif words[:2] == ["docker", "run"]:
                image = next(i for i, w in enumerate(words) if w.startswith("auv-companion:"))
                found.append(words[image + 1:])
            elif words[:2] == ["sudo", "/opt/auv-companion/bin/auv-companion"]:
                found.append(words[2:])
    return found


def test_documented_command_lines_parse():
    lines = _documented_command_lines()
    assert len(lines) >= 4 and {a[0] for a in lines} >= {"run", "init"}
    for argv in lines:
        build_parser().parse_args(argv)  # exits (fails the test) on a bad line


def test_documented_connection_strings_are_the_units_and_images():
    doc = DOC.read_text()
    for url in ("/dev/ttyACM0,115200", "udpin:0.0.0.0:14550", "udpout:127.0.0.1:14550"):
        assert f"`{url}`" in doc


def test_every_package_is_listed_and_the_missions_are_shipped():
    tool = PYPROJECT["tool"]["setuptools"]
    on_disk = {".".join(p.parent.relative_to(ROOT).parts)
               for pkg in ("companion", "sim_vehicle", "harness")
               for p in (ROOT / pkg).rglob("__init__.py")}
    listed = set(tool["packages"])
    assert on_disk <= listed, f"add to [tool.setuptools] packages: {sorted(on_disk - listed)}"
    assert listed - on_disk == {"companion.examples"}
    assert tool["package-dir"]["companion.examples"] == "missions"
    assert tool["package-data"]["companion.examples"] == ["*.toml"]
    assert examples_dir() == ROOT / "missions"  # a checkout reads them where they are


def test_license_is_an_spdx_string_with_its_file():
    project = PYPROJECT["project"]
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
    assert any(r.startswith("setuptools>=77") for r in PYPROJECT["build-system"]["requires"])


def test_the_cache_is_kept_where_the_service_and_the_image_may_write():
    """A home the unit protects, or a container's own layer, would lose the lane layout kept
    there (seconds of work at every start for a large area)."""
    service = _unit()["Service"]
    assert service["Environment"] == f"COMPANION_CACHE_DIR=/var/cache/{service['CacheDirectory']}"
    ins = dict(_instructions())
    volume, (name, value) = ins["VOLUME"], ins["ENV"].split("=", 1)
    assert name == "COMPANION_CACHE_DIR" and value.startswith(volume + "/")
