"""The autopilot link drops mid-search: the companion waits, reopens it and carries on the same search.

A lockstep software vehicle listens on TCP (as ArduSub SITL and a MAVLink
router's TCP server do); the companion connects to it. The vehicle is killed
(SIGKILL: its socket closes under the companion) and a fresh one, rebooted,
listens on the same port a moment later. The companion, one process with its
maps intact, must see the link closed, say the vehicle is silent, reopen the
connection with backoff, see the reboot, re-engage and find every target of
the same search.

Small ones: the transport's backoff (a TCP peer gone, attempts doubling to
the cap, the link reopened when a peer listens again), a TCP server link
taking the next peer, and the give-up option.
"""

from __future__ import annotations

import logging
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from companion.dialect import connect, mavlink
from companion.executive.mavlink import MavlinkBackend
from companion.link import LinkTimeout
from companion.link import transport as transport_module
from companion.link.transport import Transport
from companion.mission import load_mission
from companion.process import Companion, CompanionOptions
from tests.test_sim_vehicle_mavlink import ROOT, stop

SMALL = ROOT / "missions" / "small.mission.toml"
KILL_AT = 20


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def listening(port: int) -> bool:
    """Whether a TCP socket listens on ``port`` (read from /proc, so that no connection of a
    probe is taken for the companion's by the vehicle)."""
    rows = Path("/proc/net/tcp").read_text().splitlines()[1:]
    return any(r.split()[1].endswith(f":{port:04X}") and r.split()[3] == "0A" for r in rows)


def test_the_search_goes_on_after_the_link_drops_and_comes_back(caplog, monkeypatch):
    monkeypatch.setattr(transport_module, "REOPEN_BACKOFF", (0.2, 0.4))  # doubling: tested below
    port = free_tcp_port()
    vehicles: list[subprocess.Popen] = []
    coverage: list[float] = []

    def start() -> None:
        vehicles.append(subprocess.Popen(
            [sys.executable, "-m", "sim_vehicle", "--mission", str(SMALL), "--world",
             str(ROOT / "missions" / "small.world.toml"), "--lockstep", "--seed", "1",
             "--connect", f"tcpin:127.0.0.1:{port}"], cwd=ROOT,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))

    def on_step(step: int, searcher) -> None:
        coverage.append(searcher.maps.coverage)
        if step == KILL_AT:
            vehicles[0].kill()
            vehicles[0].wait()
            threading.Thread(target=start, daemon=True).start()

    start()
    for _ in range(200):  # the companion's first connect is made once the vehicle listens
        if listening(port):
            break
        time.sleep(0.02)
    companion = Companion(load_mission(SMALL), CompanionOptions(
        connect=f"tcp:127.0.0.1:{port}", lockstep=True, timeout=10.0, link_timeout=0.5),
        on_step=on_step)
    out: list = []
    runner = threading.Thread(target=lambda: out.append(companion.run()), daemon=True)
    # the companion's loggers at INFO whatever an earlier test in this process set (a CLI's -q)
    with caplog.at_level(logging.INFO, logger="companion"):
        runner.start()
        runner.join(timeout=60)
    for v in vehicles:
        stop(v)
    assert out, "the companion did not finish the search after the link came back"
    (res,) = out
    assert res.end == "done" and len(res.found) == 3 and res.steps > KILL_AT
    assert res.reboots == 1
    link: Transport = companion.backend.link
    assert link.reopened == 1 and not link.down
    log = caplog.text
    assert f"link tcp:127.0.0.1:{port} lost" in log and "reopened" in log
    assert "nothing from the vehicle for 0.5 s; waiting for it" in log
    assert "vehicle heard again after" in log
    # the same search: the maps were kept across the drop
    assert all(b >= a for a, b in zip(coverage, coverage[1:], strict=False))


def _peer(port: int):
    """A MAVLink TCP server on ``port`` (a vehicle, a router), pymavlink's own."""
    return connect(f"tcpin:127.0.0.1:{port}", source_system=1, source_component=1)


def _pump_until(link: Transport, done, timeout: float = 3.0) -> list:
    heard, end = [], time.monotonic() + timeout
    while not done() and time.monotonic() < end:
        heard += link.pump(0.02)
    return heard


def test_a_closed_tcp_link_is_reopened_with_backoff(monkeypatch, caplog):
    monkeypatch.setattr(transport_module, "REOPEN_BACKOFF", (0.05, 0.2))
    port = free_tcp_port()
    peer = _peer(port)
    link = Transport(f"tcp:127.0.0.1:{port}", system=1, component=191)
    try:
        with caplog.at_level(logging.INFO, logger="companion.link.transport"):
            peer.recv_msg()  # accepts the connection
            peer.close()  # the peer goes away: the next pumps see the end of the stream
            _pump_until(link, lambda: caplog.text.count("next attempt in 0.2 s") == 2)
            assert link.down and "lost (closed by the other end)" in caplog.text
            # doubling from the first delay up to the cap, one line per attempt
            assert re.findall(r"next attempt in ([0-9.]+) s", caplog.text) == ["0.1", "0.2", "0.2"]
            link.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                    mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # nowhere: not raised
            peer = _peer(port)  # back, on the same port
            _pump_until(link, lambda: not link.down)
            assert link.reopened == 1 and "reopened" in caplog.text
        link.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                                0, 0, 0)
        assert peer.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0) is not None
        peer.mav.heartbeat_send(mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                0, 0, 0)
        heard = _pump_until(link, lambda: False, timeout=0.3)
        assert [m.get_type() for m in heard] == ["HEARTBEAT"]
    finally:
        link.close()
        peer.close()


def test_the_companion_gives_up_only_when_told_to(caplog):
    port = free_tcp_port()
    peer = _peer(port)
    backend = MavlinkBackend(load_mission(SMALL), CompanionOptions(
        connect=f"tcp:127.0.0.1:{port}", wait_start=True, link_timeout=0.2, give_up_after=0.6))
    try:
        peer.recv_msg()
        peer.mav.heartbeat_send(mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                0, 0, 0)
        _pump_until(backend.link, lambda: backend.cmd is not None)
        t0 = time.monotonic()
        with caplog.at_level(logging.WARNING), pytest.raises(LinkTimeout, match="for 0.6 s"):
            backend.next_observation(stale_after=3.0)
        assert 0.6 <= time.monotonic() - t0 < 1.5
        assert "nothing from the vehicle for 0.2 s; waiting for it" in caplog.text
        text = peer.recv_match(type="STATUSTEXT", blocking=True, timeout=2.0)
        assert text is not None and text.text.startswith("companion: nothing from the vehicle")
    finally:
        backend.close()
        peer.close()


def test_a_tcp_server_link_takes_the_next_peer_after_one_leaves(caplog):
    port = free_tcp_port()
    link = Transport(f"tcpin:127.0.0.1:{port}", system=1, component=191)
    try:
        for n in range(2):  # a peer, then the same peer restarted
            peer = connect(f"tcp:127.0.0.1:{port}", source_system=1, source_component=1)
            peer.mav.heartbeat_send(mavlink.MAV_TYPE_SUBMARINE,
                                    mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, n)
            heard = _pump_until(link, lambda: False, timeout=0.3)
            assert [m.system_status for m in heard] == [n]
            peer.close()
            with caplog.at_level(logging.WARNING):
                _pump_until(link, lambda: "listening again" in caplog.text)
            assert "the peer closed its connection; listening again" in caplog.text
            caplog.clear()
    finally:
        link.close()


def test_a_tcp_autopilot_not_up_at_the_start_is_connected_when_it_comes(monkeypatch):
    """A service started before its autopilot: the refused connect is retried, not an exit."""
    monkeypatch.setattr(transport_module, "REOPEN_BACKOFF", (0.1, 0.2))
    port = free_tcp_port()
    t = Transport([f"tcp:127.0.0.1:{port}"], system=255, component=191)
    try:
        assert t.down and t.pump(0.05) == []  # refused: down, nothing heard, no exception
        server = socket.socket()
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind(("127.0.0.1", port))
        server.listen(1)
        deadline = time.monotonic() + 5.0
        while t.down and time.monotonic() < deadline:
            t.pump(0.05)
        assert not t.down and t.reopened == 1
        peer, _ = server.accept()
        t.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                             0, 0, 0)
        assert peer.recv(1024)  # the link works
        peer.close()
        server.close()
    finally:
        t.close()
    with pytest.raises(ValueError, match="cannot open"):  # a malformed URL stays an error
        Transport(["tcp:127.0.0.1:notaport"], system=255, component=191)
