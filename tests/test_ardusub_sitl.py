"""The companion against ArduPilot's own ArduSub SITL (skipped unless ``ARDUSUB_BIN`` names the binary).

ArduSub is the autopilot, the project's sonar runs as the sensors-only component on its own link,
the companion joins both links itself (no router of any other kind) and is started before ArduSub
has a position estimate; all at 20x real time. The small shallow mission (ArduSub's sea floor is
~50 m down) must end by itself with every target confirmed, flying at least 75 % of the planned
speed, with at most 1 % of the search's scans lost (harness/sitl.py runs it and measures from the
companion's tlog; the companion's own counters must agree).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from harness.sitl import can_isolate

ROOT = Path(__file__).resolve().parents[1]
ARDUSUB = os.environ.get("ARDUSUB_BIN")

pytestmark = [
    pytest.mark.skipif(not ARDUSUB or not Path(ARDUSUB).exists(), reason="ARDUSUB_BIN not set"),
    pytest.mark.skipif(not can_isolate(), reason="no private network namespace (unshare -n)"),
]


def test_every_target_confirmed_on_ardusub_sitl_with_the_sonar_on_its_own_link(tmp_path):
    p = subprocess.run([sys.executable, "-m", "harness.sitl", "--ardusub", str(ARDUSUB),
                        "--out", str(tmp_path), "--isolate", "--timeout", "400", "--speedup", "20"],
                       cwd=ROOT, capture_output=True, text=True, timeout=480)
    result = json.loads((tmp_path / "result.json").read_text())
    assert p.returncode == 0, result.get("companion_output")
    summary, measured = result["companion"], result["measured"]
    assert summary["end"] == "done" and summary["targets_confirmed"] == 3
    assert summary["false_suspects"] == 0 and summary["vehicle_reboots"] == 0
    assert measured["guided_at_s"] > 30.0  # GUIDED was refused until ArduSub had a position
    assert measured["speed_ratio"] >= 0.75
    assert measured["scans_lost_or_incomplete_pct"] <= 1.0
    assert summary["incomplete_scans"] + summary["lost_scans"] <= 0.01 * summary["steps"]
