"""Mission log review against a real flight: the companion and the software vehicle over
loopback write the ``.tlog``; ``python -m companion review`` must tell the same story
as the companion's own summary, the vehicle's ground truth and ``mavlogdump.py``;
the HTML page must parse in headless Chromium (when installed)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections.abc import Iterator
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from companion.mission import load_mission
from companion.review import read_tlog, review
from sim_vehicle.world import load_world
from tests.test_sim_vehicle_mavlink import MISSION, ROOT, WORLD, free_udp_port, spawn_vehicle, stop

STEPS = 420  # the first target of the 7.1 world is confirmed at step ~369 (seed 1)


@pytest.fixture(scope="module")
def flight(tmp_path_factory) -> Iterator[tuple[Path, dict, dict]]:
    """``(tlog, companion summary, vehicle report)`` of one lockstep flight."""
    d = tmp_path_factory.mktemp("flight")
    port = free_udp_port()
    tlog, summary, report = d / "companion.tlog", d / "summary.json", d / "vehicle.json"
    comp = subprocess.Popen(
        [sys.executable, "-m", "companion", "run", "--mission", str(MISSION),
         "--connect", f"udpin:127.0.0.1:{port}", "--lockstep", "--max-steps", str(STEPS),
         "--tlog", str(tlog), "--json", str(summary), "--quiet"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    vehicle = spawn_vehicle("--connect", f"udpout:127.0.0.1:{port}", "--lockstep", "--seed", "1",
                            "--report", str(report))
    try:
        _, err = comp.communicate(timeout=120)
        assert comp.returncode == 0, err
    finally:
        stop(comp)
        stop(vehicle)
    yield tlog, json.loads(summary.read_text()), json.loads(report.read_text())


def _review_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "companion", "review", *args, "--quiet"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_review_tells_the_flight_as_the_companion_and_the_vehicle_saw_it(flight, tmp_path):
    tlog, summary, truth = flight
    out_json, out_html = tmp_path / "review.json", tmp_path / "review.html"
    res = _review_cli(str(tlog), "--mission", str(MISSION), "--json", str(out_json),
                      "--html", str(out_html))
    assert res.returncode == 0, res.stderr
    assert "targets confirmed" in res.stdout
    r = json.loads(out_json.read_text())
    assert r["setpoints"] == summary["steps"] == STEPS
    assert r["incomplete_scans"] == 0 and r["lost_scans"] == 0
    assert r["path_m"] == pytest.approx(summary["path_m"], abs=0.2)
    assert r["path_m"] == pytest.approx(truth["distance_m"], abs=0.5)
    assert r["max_speed_mps"] <= 2.0 + 1e-3
    assert r["area_exits"] == 0 and truth["area_exits"] == 0
    assert r["turn_violations"] == 0
    assert r["coverage"] == pytest.approx(summary["coverage"], abs=2e-3)
    assert r["setpoint_miss_median_m"] == 0.0  # lockstep: feasible setpoints are flown exactly
    # the confirmed targets are real targets of the world file
    assert r["targets_confirmed"] == summary["targets_confirmed"] >= 1
    cfg = load_mission(MISSION)
    targets = np.asarray(load_world(WORLD, cfg.area).targets, dtype=float)
    for c in r["confirmed"]:
        assert np.linalg.norm(targets - np.array(c["position"]), axis=1).min() < 1.0
    # obstacles seen by the sonar were kept clear of by more than the safety margin
    assert r["obstacles"] and r["min_clearance_m"] > cfg.planner.safety_margin
    # the replayed uncertainty falls from the start's 512 * 1 (k = 1) as cells are seen
    u = [c["total_uncertainty"] for c in r["curve"]]
    assert u[0] == pytest.approx(512.0) and all(np.diff(u) < 0)


def test_review_counts_agree_with_mavlogdump(flight):
    tlog, _, _ = flight
    log = read_tlog(tlog)
    dump = subprocess.run(
        [str(Path(sys.executable).parent / "mavlogdump.py"), "--types", "LOCAL_POSITION_NED,HEARTBEAT",
         "--show-source", str(tlog)], capture_output=True, text=True, timeout=60, check=True).stdout
    lines = dump.splitlines()
    assert len(log.positions) == sum("LOCAL_POSITION_NED" in ln and ln.endswith("srcComponent=1")
                                     for ln in lines)
    assert log.counts["HEARTBEAT"] == sum("HEARTBEAT" in ln for ln in lines)
    assert log.vehicle == "MAV_TYPE_SUBMARINE" and log.sysid == 1
    assert [m for _, m, _ in log.modes][-1] == "GUIDED" and log.modes[-1][2]
    # the companion announced its search events; the confirmation is among them
    ours = [t.text for t in log.texts if t.component == 191]
    assert any(t.startswith("companion: approach suspect at") for t in ours)
    assert any(t.startswith("companion: target confirmed at") for t in ours)


class _Tags(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tags: list[str] = []

    def handle_starttag(self, tag: str, attrs) -> None:
        self.tags.append(tag)


def test_html_report_has_the_plots_and_renders_in_chromium(flight, tmp_path):
    tlog, _, _ = flight
    page = tmp_path / "review.html"
    assert _review_cli(str(tlog), "--mission", str(MISSION), "--html", str(page)).returncode == 0
    tags = _Tags()
    tags.feed(page.read_text())
    assert tags.tags.count("svg") == 3 and tags.tags.count("polyline") >= 4
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("headless Chromium not installed (apt-get install chromium)")
    args = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"]
    blank = subprocess.run([*args, "--dump-dom", "about:blank"], capture_output=True, text=True,
                           timeout=60)
    if "<html" not in blank.stdout:
        pytest.skip(f"Chromium does not start here: {blank.stderr.strip()[-200:]}")
    dom = subprocess.run([*args, "--dump-dom", page.as_uri()], capture_output=True, text=True,
                         timeout=60).stdout
    assert dom.count("<svg") == 3 and "<polyline" in dom and "Mission review" in dom
    png = tmp_path / "review.png"
    subprocess.run([*args, f"--screenshot={png}", "--window-size=1200,1400", page.as_uri()],
                   capture_output=True, timeout=60)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_review_without_the_mission_still_reports(flight):
    tlog, summary, _ = flight
    r = review(read_tlog(tlog))
    assert r.area_exits is None and not r.curve and r.top_view is None
    assert r.setpoints == summary["steps"]


@pytest.mark.parametrize("content", [None, b"", b"this is not a telemetry log\n" * 50])
def test_unreadable_logs_are_one_error_line(tmp_path, content):
    path = tmp_path / "bad.tlog"
    if content is not None:
        path.write_bytes(content)
    res = _review_cli(str(path))
    assert res.returncode == 2
    assert res.stderr.startswith("error: ") and res.stderr.count("\n") == 1 and str(path) in res.stderr


def test_review_help():
    res = subprocess.run([sys.executable, "-m", "companion", "review", "--help"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and "--html" in res.stdout and "--mission" in res.stdout


def test_turn_violations_are_counted_from_the_track():
    from companion.config import MissionConfig
    from companion.link.codec import AssembledScan
    from companion.observations import Scan
    from companion.review.tlog import MissionLog

    moves = [(2, 0, 0)] * 3 + [(0, 0, 2)] + [(2 * np.cos(0.35), 2 * np.sin(0.35), 0)]  # 20 deg: ok
    moves += [(0, 2, 0)]  # ~70 deg at once: breaks Eq. 29-32
    p = np.array([400.0, 400.0, 400.0])
    scans = []
    for i, m in enumerate([(0, 0, 0), *moves]):
        p = p + np.array(m, dtype=float)
        scans.append(AssembledScan(i, 1000 * i, p.copy(), 0, 0, Scan(float(i), p.copy(), 100.0)))
    r = review(MissionLog(Path("synthetic.tlog"), scans=scans), MissionConfig())
    assert r.turn_violations == 1 and r.area_exits == 0 and r.path_length == pytest.approx(12.0)
