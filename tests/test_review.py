"""Mission log review against a real flight: the companion and the software vehicle over
loopback write the ``.tlog``; ``python -m companion review`` must tell the same story
as the companion's own summary, the vehicle's ground truth and ``mavlogdump.py``;
the HTML page must parse in headless Chromium (when installed)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from collections.abc import Iterator
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from companion.decision.gain import TERMS
from companion.dialect import mavlink
from companion.mission import load_mission
from companion.review import read_tlog, review
from companion.review.tlog import _Reader
from sim_vehicle.world import load_world
from tests.review_logs import fly, gain_decisions, merge_by_vehicle_time, vehicle_texts
from tests.test_sim_vehicle_mavlink import MISSION, ROOT, WORLD

STEPS = 420  # the first target of the 7.1 world is confirmed at step ~369 (seed 1)


@pytest.fixture(scope="module")
def flight(tmp_path_factory) -> Iterator[tuple[Path, dict, dict]]:
    """``(tlog, companion summary, vehicle report)`` of one lockstep flight."""
    yield fly(tmp_path_factory.mktemp("flight"), STEPS)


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
        self.sources: list[str] = []  # what the page would fetch

    def handle_starttag(self, tag: str, attrs) -> None:
        self.tags.append(tag)
        self.sources += [v or "" for k, v in attrs if k in ("src", "href") and tag != "a"]


#: console lines of headless Chromium's software GL that say nothing about the page
_BENIGN = ("GL Driver Message", "WebGL", "Canvas2D", "willReadFrequently")


@pytest.fixture(scope="module")
def chromium() -> list[str]:
    """The headless Chromium command line; skips when there is none that starts."""
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.skip("headless Chromium not installed (apt-get install chromium)")
    args = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"]
    blank = subprocess.run([*args, "--dump-dom", "about:blank"], capture_output=True, text=True,
                           timeout=60)
    if "<html" not in blank.stdout:
        pytest.skip(f"Chromium does not start here: {blank.stderr.strip()[-200:]}")
    return args


def render(chromium: list[str], page: Path) -> tuple[str, list[str]]:
    """The DOM of ``page`` after its scripts ran, and every console message it caused
    (but the software-GL chatter of :data:`_BENIGN`)."""
    res = subprocess.run([*chromium, "--enable-logging=stderr", "--v=0", "--virtual-time-budget=15000",
                          "--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=120)
    console = [ln for ln in res.stderr.splitlines()
               if ":CONSOLE" in ln and not any(b in ln for b in _BENIGN)]
    return res.stdout, console


def test_the_console_check_sees_errors_and_warnings(chromium, tmp_path):
    page = tmp_path / "bad.html"
    page.write_text("<html><body><script>console.warn('odd'); undefined_function();</script></body></html>")
    _, console = render(chromium, page)
    assert any("odd" in ln for ln in console) and any("undefined_function" in ln for ln in console)


def test_static_html_report_has_the_plots_and_renders_in_chromium(flight, tmp_path, chromium):
    tlog, _, _ = flight
    page = tmp_path / "review.html"
    assert _review_cli(str(tlog), "--mission", str(MISSION), "--html", str(page),
                       "--static").returncode == 0
    tags = _Tags()
    tags.feed(page.read_text())
    assert tags.tags.count("svg") == 3 and tags.tags.count("polyline") >= 4
    dom, console = render(chromium, page)
    assert dom.count("<svg") == 3 and "<polyline" in dom and "Mission review" in dom
    assert console == []
    png = tmp_path / "review.png"
    subprocess.run([*chromium, f"--screenshot={png}", "--window-size=1200,1400", page.as_uri()],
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


# --- the decision explanation, the vehicle's events and the interactive page ----------------

FAILSAFE = "setpoint lost 3.0 s: holding position"  # the software vehicle's words
AREA_EXIT = "LEFT THE AREA (#1) at (0, 400, 400)"


@pytest.fixture(scope="module")
def decided(flight, tmp_path_factory) -> tuple[Path, list]:
    """``(tlog, decision records)``: the flight's log — with the AUV_DECISION the companion sent
    at each gain decision — and two failsafes and an area exit from the vehicle, each where the
    vehicle's clock reached its time; the records are the same mission's decisions in-process."""
    tlog, _, _ = flight
    d = tmp_path_factory.mktemp("decided")
    texts = vehicle_texts([(100_000, mavlink.MAV_SEVERITY_WARNING, FAILSAFE),
                           (101_000, mavlink.MAV_SEVERITY_INFO, "setpoints resumed"),
                           (150_000, mavlink.MAV_SEVERITY_WARNING, FAILSAFE),
                           (200_000, mavlink.MAV_SEVERITY_CRITICAL, AREA_EXIT)])
    return merge_by_vehicle_time(tlog, d / "decided.tlog", texts), gain_decisions(STEPS)


def test_the_companions_decisions_come_back_from_its_log(decided):
    tlog, records = decided
    log = read_tlog(tlog)  # the values are float32 on the wire
    assert len(records) >= 3 and len(log.decisions) == len(records)
    for (t, back), rec in zip(log.decisions, records, strict=True):
        assert (back.step, back.cell, back.phase) == (rec.step, rec.cell, rec.phase)
        assert back.gain == pytest.approx(rec.gain, rel=1e-6)
        assert list(back.contributions) == list(TERMS)
        assert dict(back.contributions) == pytest.approx(dict(rec.contributions), rel=1e-6, abs=1e-7)
        assert t == log.scans[rec.step].time_ms / 1000.0
    assert log.dropped["AUV_DECISION"] == 0


def test_malformed_decisions_are_dropped_and_counted(decided, tmp_path):
    tlog, _ = decided
    frames: list[bytes] = []

    class _Sink:
        def write(self, buf: bytes) -> None:
            frames.append(bytes(buf))

    enc = mavlink.MAVLink(_Sink(), srcSystem=1, srcComponent=191)
    enc.auv_decision_send(5000, 5, 1, 1, 1, 0, 0.5, 9, [0.1] * 8)  # 9 terms in 8 slots
    enc.auv_decision_send(5000, 5, 1, 1, 1, 0, float("nan"), 5, [0.1] * 8)
    enc.auv_decision_send(5000, 5, 1, 1, 1, 0, 0.5, 5, [float("inf")] + [0.1] * 7)
    bad = merge_by_vehicle_time(tlog, tmp_path / "bad.tlog", [(5000, f) for f in frames])
    good, log = read_tlog(tlog), read_tlog(bad)
    assert log.dropped["AUV_DECISION"] == 3
    assert log.decisions == good.decisions and len(log.scans) == len(good.scans)


def test_review_counts_the_vehicles_events_and_names_severities(decided, tmp_path):
    tlog, records = decided
    out_json, page = tmp_path / "r.json", tmp_path / "r.html"
    res = _review_cli(str(tlog), "--mission", str(MISSION), "--json", str(out_json),
                      "--html", str(page), "--static")
    assert res.returncode == 0, res.stderr
    rows = {ln.split("  ")[1].strip(): ln.split("  ")[-1].strip() for ln in res.stdout.splitlines()
            if ln.startswith("  ") and "  " in ln.strip()}
    r = json.loads(out_json.read_text())
    assert rows["reported: failsafes / area exits / collisions"] == "2 / 1 / 0"
    assert rows["gain decisions logged"] == str(len(records))
    # the camera row counts the confirming looks the events list shows
    assert rows["camera looks: confirmed / nothing / out of range / unanswered"].startswith(
        f"{r['targets_confirmed']} / ")
    text = page.read_text()
    assert "WARNING: " + FAILSAFE in text and "CRITICAL: " + AREA_EXIT in text
    assert "[4]" not in text and "[6]" not in text and "INFO: companion: target confirmed" in text
    assert text.count('class="ev failsafe"') == 2 and text.count('class="ev area-exit"') == 1


def _plotly_divs(dom: str) -> int:
    """How many plots plotly drew: the ``div`` elements it gave the class ``js-plotly-plot``."""
    return len(re.findall(r'<div[^>]*class="[^"]*\bjs-plotly-plot\b', dom))


def test_interactive_page_explains_decisions_and_renders_in_chromium(decided, tmp_path, chromium):
    tlog, records = decided
    page = tmp_path / "review.html"
    res = _review_cli(str(tlog), "--mission", str(MISSION), "--html", str(page))
    assert res.returncode == 0, res.stderr
    text = page.read_text()
    size = page.stat().st_size
    print(f"interactive page: {size} bytes")
    tags = _Tags()
    tags.feed(text)
    assert tags.sources == [] and tags.tags.count("script") >= 8  # plotly.js embedded: offline
    assert size > 3_000_000  # ... which is most of the page
    for kind in ("failsafe (2)", "area exit (1)", "confirmed (1)", "mode ("):
        assert kind in text
    assert "seen fraction" in text and "time (s)" in text and "depth (m)" in text  # colourbars
    for rec in records:  # each decision's chosen cell and terms are in its hover text
        assert f"step {rec.step}\\u003cbr\\u003ecell {list(rec.cell)}" in text  # JSON-escaped <br>
    for name in TERMS:
        assert f'"name":"{name}"' in text
    dom, console = render(chromium, page)
    assert console == [], console
    assert _plotly_divs(dom) == 7 and "main-svg" in dom  # plan, 3D, 2 side, coverage, decisions, events


def test_two_logs_are_compared_side_by_side(flight, decided, tmp_path, chromium):
    a, b = decided[0], flight[0]
    out_json, page = tmp_path / "c.json", tmp_path / "c.html"
    res = _review_cli(str(a), str(b), "--mission", str(MISSION), "--json", str(out_json),
                      "--html", str(page))
    assert res.returncode == 0, res.stderr
    head = res.stdout.splitlines()[0].split()
    assert head == [a.name, b.name]
    assert "2 / 1 / 0" in res.stdout and "0 / 0 / 0" in res.stdout  # per run: failsafes/exits/collisions
    runs = json.loads(out_json.read_text())
    assert [x["log"] for x in runs] == [str(a), str(b)] and runs[0]["path_m"] == runs[1]["path_m"]
    text = page.read_text()
    assert f"plan view: {a.name}" in text and f"plan view: {b.name}" in text
    assert f'"name":"{a.name}: depth"' in text and f'"name":"{b.name}: depth"' in text  # overlaid
    dom, console = render(chromium, page)
    assert console == [], console
    # plan and 3D per run, side views and coverage overlaid, each run's decisions, events
    assert _plotly_divs(dom) == 2 + 2 + 2 + 1 + 2 + 1


def test_without_plotly_the_static_page_is_written(flight, tmp_path):
    tlog, _, _ = flight
    page = tmp_path / "static.html"
    code = ("import sys; sys.modules['plotly'] = None; from companion.cli import main; "
            "sys.exit(main(sys.argv[1:]))")
    run = [sys.executable, "-c", code, "review", "--quiet"]
    res = subprocess.run([*run, str(tlog), "--mission", str(MISSION), "--html", str(page)], cwd=ROOT,
                         capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert page.read_text().count("<svg") == 3 and "plotly" not in page.read_text()
    res = subprocess.run([*run, str(tlog), str(tlog), "--html", str(page)], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and res.stderr.startswith("error: ") and "plotly" in res.stderr


def test_more_than_two_logs_is_one_error_line(flight):
    tlog, _, _ = flight
    res = _review_cli(str(tlog), str(tlog), str(tlog))
    assert res.returncode == 2 and res.stderr.startswith("error: ") and res.stderr.count("\n") == 1


def test_scans_in_a_burst_behind_the_autopilots_clock_are_read_whole():
    """Regression (the ArduSub SITL test): the sonar's first frames came in a burst while
    ArduSub's clock was 14 s ahead; the log's reader finished each scan before its contacts,
    logged just after it, were read (5 scans counted incomplete that were whole in flight). A
    contact that never came still makes its scan incomplete."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    sonar = mavlink.MAVLink(None, srcSystem=1, srcComponent=158)

    def msg(link, m):
        return link.decode(bytearray(m.pack(link)))

    reader = _Reader(Path("burst.tlog"))
    reader.add(msg(mav, mav.local_position_ned_encode(62_305, 0, 0, 0, 0, 0, 0)))
    for sid, t in ((2, 48_295), (3, 49_295)):
        reader.add(msg(sonar, sonar.auv_sonar_scan_encode(t, sid, 0, 0, 0, 100, 0.9, 0.1, 2)))
        for i in range(2 if sid == 2 else 1):  # scan 3's second contact never comes
            reader.add(msg(sonar, sonar.auv_sonar_contact_encode(
                t, sid, i, mavlink.AUV_CONTACT_KIND_TARGET, 10.0 * i, 0, 0, 1.0, 0.0)))
    reader.add(msg(sonar, sonar.auv_sonar_scan_encode(51_295, 4, 0, 0, 0, 100, 0.9, 0.1, 0)))
    scans = {a.scan_id: a for a in reader.finish().scans}
    assert scans[2].complete and not scans[3].complete and scans[4].complete
