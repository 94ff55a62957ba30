"""MAVProxy, a real ground station, shows the companion's STATUSTEXT and controls the companion.

The companion sits between the lockstep software vehicle and MAVProxy (as on
a vehicle whose router hands both the autopilot's link), waiting for a
start. MAVProxy prints a STATUSTEXT only from its target system and
component; started with ``--target-system 1`` its target component stays 0
(all components), so it shows the companion's texts (docs/companion.md,
"MAVProxy"). From MAVProxy, with ``vehicle 1:191``: the companion's
parameters fetched, read and set, the search started and paused; back on
``vehicle 1:0``, a continue sent to component 191 with MAVProxy's ``message``
module, and the companion's answer is shown.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from companion.control import TUNABLES
from tests.test_mavproxy import MAVPROXY, Console
from tests.test_sim_vehicle_mavlink import ROOT, free_udp_port, stop

SMALL = ROOT / "missions" / "small.mission.toml"


@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy not installed")
def test_mavproxy_shows_the_companions_texts_and_controls_it(tmp_path):
    vehicle_port, gcs_port = free_udp_port(), free_udp_port()
    vehicle = subprocess.Popen(
        [sys.executable, "-m", "sim_vehicle", "--mission", str(SMALL), "--world",
         str(ROOT / "missions" / "small.world.toml"), "--lockstep",
         "--connect", f"udpout:127.0.0.1:{vehicle_port}"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    companion = subprocess.Popen(
        [sys.executable, "-m", "companion", "run", "--mission", str(SMALL), "--lockstep",
         "--wait-start", "--quiet", "--connect", f"udpin:127.0.0.1:{vehicle_port}",
         "--connect", f"udpout:127.0.0.1:{gcs_port}"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    console = Console(["--master", f"udpin:127.0.0.1:{gcs_port}", "--target-system", "1",
                       "--state-basedir", str(tmp_path), "--nowait"], tmp_path)
    try:
        console.expect("Detected vehicle 1:191", 20)
        for line in ("set param_ftp 0", "module load message", "vehicle 1:191", "param fetch"):
            console.command(line)
        console.expect(f"Received {len(TUNABLES)} parameters", 10)
        console.command("param show AUV_WATCHDOG")
        console.expect("AUV_WATCHDOG     3.0", 5)
        console.command("param set AUV_WATCHDOG 5")
        console.expect("AP: companion: AUV_WATCHDOG = 5", 5)
        console.command("long MISSION_START")
        console.expect("MISSION_START: ACCEPTED", 5)
        console.expect("AP: companion: start: search starting", 5)
        console.command("long DO_PAUSE_CONTINUE 0")
        console.expect("AP: companion: paused, vehicle holding", 5)
        # the whole vehicle again: the autopilot's and the companion's texts both shown
        console.command("vehicle 1:0")
        console.expect("Set vehicle 1:0", 5)
        console.command("message COMMAND_LONG 1 191 193 0 1 0 0 0 0 0 0")  # DO_PAUSE_CONTINUE 1
        console.expect("AP: companion: search continues", 5)
    finally:
        console.close()
        stop(companion)
        stop(vehicle)
