"""Ground-station control of the companion (companion.control) against the lockstep software vehicle.

The companion runs in-process on two links: A to the lockstep software vehicle,
C to an independent pymavlink ground station (255, 190) on its own socket. From
that ground station: the companion's parameters (list, read, a good and an
out-of-range set), ``--wait-start``, pause (no steps, the vehicle holds) and
continue, live NAMED_VALUE_FLOAT values, and abort (the mission ends
"aborted", the on-exit hold is sent).
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from companion.control import BY_NAME, TUNABLES
from companion.dialect import connect, mavlink
from companion.link.statustext import StatusTextAssembler
from companion.mission import load_mission
from companion.process import Companion, CompanionOptions, CompanionResult
from tests.test_sim_vehicle_mavlink import MISSION, free_udp_port, spawn_vehicle, stop

US = (1, 191)


class Station:
    """A ground station on its own link to the companion: everything it hears is kept."""

    def __init__(self, port: int) -> None:
        self.conn = connect(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
        # everything the companion routes comes here at lockstep speed: a roomy receive buffer,
        # so that an answer is not among the datagrams the kernel drops while the test is busy
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.heard: list[Any] = []
        self.assembler = StatusTextAssembler()
        self._texts: list[str] = []

    def _keep(self, m: Any) -> None:
        self.heard.append(m)
        if self.ours("STATUSTEXT")(m) and (text := self.assembler.add(m)) is not None:
            self._texts.append(text)

    def beat(self) -> None:
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def listen(self, seconds: float) -> list[Any]:
        out, end = [], time.monotonic() + seconds
        while time.monotonic() < end:
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is not None and m.get_type() != "BAD_DATA":
                out.append(m)
                self._keep(m)
        return out

    def wait(self, match: Callable[[Any], bool], timeout: float = 5.0) -> Any:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is None or m.get_type() == "BAD_DATA":
                continue
            self._keep(m)
            if match(m):
                return m
        raise AssertionError("the ground station did not hear what it waited for")

    def ours(self, kind: str) -> Callable[[Any], bool]:
        return lambda m: m.get_type() == kind and (m.get_srcSystem(), m.get_srcComponent()) == US

    def command(self, command: int, *params: float) -> int:
        p = (list(params) + [0.0] * 7)[:7]
        self.conn.mav.command_long_send(*US, command, 0, *p)
        ack = self.wait(lambda m: self.ours("COMMAND_ACK")(m) and m.command == command)
        assert (ack.target_system, ack.target_component) == (255, 190)
        return int(ack.result)

    def param_set(self, name: str, value: float) -> float:
        self.conn.mav.param_set_send(*US, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
        return float(self.wait(lambda m: self.ours("PARAM_VALUE")(m) and m.param_id == name).param_value)

    def texts(self) -> list[str]:
        """Our STATUSTEXTs heard so far, chunks put together."""
        return list(self._texts)

    def wait_text(self, part: str, timeout: float = 5.0) -> None:
        end = time.monotonic() + timeout
        while not any(part in t for t in self._texts):
            assert time.monotonic() < end, f"no STATUSTEXT with {part!r}: {self._texts}"
            self.listen(0.1)


@pytest.fixture
def mission() -> Iterator[tuple[Companion, Station, list[CompanionResult]]]:
    """The companion (--wait-start) running in a thread over links A and C; the ground station."""
    a, c = free_udp_port(), free_udp_port()
    opts = CompanionOptions(connect=(f"udpin:127.0.0.1:{a}", f"udpin:127.0.0.1:{c}"), lockstep=True,
                            max_steps=5000, timeout=10.0, wait_start=True,
                            strategy="paper")  # its gain weights are tuned in a test
    companion = Companion(load_mission(MISSION), opts)
    gcs = Station(c)
    results: list[CompanionResult] = []
    thread = threading.Thread(target=lambda: results.append(companion.run()), daemon=True)
    vehicle = spawn_vehicle("--connect", f"udpout:127.0.0.1:{a}", "--lockstep")
    thread.start()
    try:
        gcs.beat()  # the companion learns the station's link
        gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191, 15)
        gcs.beat()
        yield companion, gcs, results
    finally:
        if thread.is_alive():
            gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        thread.join(15)
        stop(vehicle)
        gcs.conn.close()


def _steps(companion: Companion) -> int:
    ex = companion.executive
    return 0 if ex is None else ex.record.steps


def _wait_steps(companion: Companion, n: int, timeout: float = 15.0) -> None:
    end = time.monotonic() + timeout
    while _steps(companion) < n:
        assert time.monotonic() < end, f"only {_steps(companion)} steps"
        time.sleep(0.05)


def test_parameters_list_read_and_set_from_a_ground_station(mission):
    companion, gcs, _ = mission
    gcs.conn.mav.param_request_list_send(*US)
    values = {}
    end = time.monotonic() + 5
    while len(values) < len(TUNABLES) and time.monotonic() < end:
        for m in gcs.listen(0.2):
            if gcs.ours("PARAM_VALUE")(m):
                values[m.param_id] = m
    assert sorted(values) == sorted(t.name for t in TUNABLES)
    assert {m.param_count for m in values.values()} == {len(TUNABLES)}
    assert sorted(m.param_index for m in values.values()) == list(range(len(TUNABLES)))
    assert {m.param_type for m in values.values()} == {mavlink.MAV_PARAM_TYPE_REAL32}
    assert values["AUV_MID_W2"].param_value == pytest.approx(0.2)
    assert values["AUV_WATCHDOG"].param_value == pytest.approx(3.0)
    # read by name and by index
    gcs.conn.mav.param_request_read_send(*US, b"AUV_PHASE_LATE", -1)
    m = gcs.wait(lambda m: gcs.ours("PARAM_VALUE")(m) and m.param_id == "AUV_PHASE_LATE")
    assert m.param_value == pytest.approx(0.8)
    index = [t.name for t in TUNABLES].index("AUV_DONE_UNC")
    gcs.conn.mav.param_request_read_send(*US, b"", index)
    m = gcs.wait(lambda m: gcs.ours("PARAM_VALUE")(m) and m.param_index == index)
    assert m.param_id == "AUV_DONE_UNC"
    # an out-of-range set: answered with the current value and a reason, nothing changes
    assert gcs.param_set("AUV_MID_W2", 1.5) == pytest.approx(0.2)
    assert gcs.param_set("AUV_PHASE_MID", 0.95) == pytest.approx(0.5)  # above phase_late
    assert gcs.param_set("AUV_APPROACH_MAX", 2.5) == 600
    gcs.listen(0.3)
    texts = gcs.texts()
    assert any("AUV_MID_W2 not set: must be <= 1.0" in t for t in texts), texts
    assert any("AUV_PHASE_MID not set: phase_mid must not exceed phase_late" in t for t in texts)
    assert companion.backend.control.tuning.cfg.gain.mid[1] == 0.2
    # a good set reaches the searcher and the executive
    assert gcs.param_set("AUV_MID_W2", 0.3) == pytest.approx(0.3)
    assert gcs.param_set("AUV_WATCHDOG", 5.0) == 5.0
    assert gcs.param_set("AUV_CONFIRM_DIST", 12.0) == 12.0
    searcher = companion.searcher
    assert searcher.gain.params.mid == pytest.approx((0.4, 0.3, 0.1, 0.4, 0.1))  # float32 wire
    assert searcher.cfg.suspect.confirm_distance == 12.0 == searcher.tracker.params.confirm_distance
    assert companion.executive is not None and companion.executive.watchdog == 5.0
    assert companion.cfg.planner.speed == 2.0  # the rest of the mission as flown is kept
    # an unknown name is dropped, counted, and told
    gcs.conn.mav.param_set_send(*US, b"SIM_POS_NOISE", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
    gcs.wait_text("no parameter 'SIM_POS_NOISE'")
    assert companion.backend.control.ignored["PARAM_SET:unknown"] == 1


def test_wait_start_pause_continue_abort_and_live_values(mission):
    companion, gcs, results = mission
    gcs.listen(1.0)
    assert _steps(companion) == 0 and not companion.backend.guided  # --wait-start: nothing engaged
    assert gcs.command(mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 0) == \
        mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # not started
    assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_DENIED
    assert gcs.command(mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 7) == mavlink.MAV_RESULT_DENIED
    assert gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4) == mavlink.MAV_RESULT_UNSUPPORTED
    assert gcs.command(mavlink.MAV_CMD_MISSION_START) == mavlink.MAV_RESULT_ACCEPTED
    _wait_steps(companion, 30)
    # live values, once per vehicle second, from our component
    live: dict[str, list[float]] = {}
    for m in gcs.listen(1.5) + gcs.heard:
        if gcs.ours("NAMED_VALUE_FLOAT")(m):
            live.setdefault(m.name, []).append(m.value)
    assert set(live) == {"AUV_COV", "AUV_UNC", "AUV_FOUND", "AUV_SUSP"}
    assert all(0.0 < v <= 1.0 for v in live["AUV_COV"][-3:])
    assert all(v > 0 for v in live["AUV_UNC"]) and live["AUV_UNC"][-1] < live["AUV_UNC"][0]
    assert all(v >= 0 and v == int(v) for v in live["AUV_FOUND"] + live["AUV_SUSP"])
    # pause: no step advances, the vehicle holds
    assert gcs.command(mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 0) == mavlink.MAV_RESULT_ACCEPTED
    gcs.listen(0.5)
    paused_at, skipped = _steps(companion), companion.executive.record.paused_steps
    held = [np.array([m.x, m.y, m.z]) for m in gcs.listen(2.0)
            if m.get_type() == "LOCAL_POSITION_NED" and m.get_srcComponent() == 1]
    assert _steps(companion) == paused_at
    assert companion.executive.record.paused_steps > skipped + 10  # the vehicle's clock went on
    assert len(held) > 30  # noisy reports (and their outliers): the median of each third
    first, last = (np.median(np.array(part), axis=0) for part in (held[:len(held) // 3],
                                                                   held[-len(held) // 3:]))
    assert float(np.linalg.norm(last - first)) < 0.5
    # continue: the search goes on
    assert gcs.command(mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 1) == mavlink.MAV_RESULT_ACCEPTED
    _wait_steps(companion, paused_at + 20)
    # abort: the mission ends "aborted", the on-exit hold is applied and told
    assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mavlink.MAV_RESULT_ACCEPTED
    gcs.wait_text("aborted by the ground station, vehicle told to hold")
    end = time.monotonic() + 10
    while not results and time.monotonic() < end:
        time.sleep(0.05)
    (res,) = results
    assert res.end == "aborted" and res.summary()["end"] == "aborted"
    assert paused_at + 20 <= res.steps < 5000
    texts = gcs.texts()
    assert "companion: paused, vehicle holding" in texts and "companion: search continues" in texts


def test_a_set_that_breaks_a_table_changes_nothing():
    from companion.config import MissionConfig
    from companion.control import LiveParams, Tuning
    from companion.params import ConfigError

    tuning = Tuning(MissionConfig(), LiveParams())
    for name, value in (("AUV_LATE_W1", -0.1), ("AUV_WATCHDOG", 0.0), ("AUV_CONFIRM_DIST", 500.0),
                        ("AUV_PHASE_LATE", 0.3), ("AUV_APPROACH_MAX", 0.0)):
        with pytest.raises(ConfigError, match=name):
            tuning.with_value(BY_NAME[name], value)
    assert tuning == Tuning(MissionConfig(), LiveParams())
    assert all(len(t.name) <= 16 and not t.name.startswith(("SIM_", "WPNAV_")) for t in TUNABLES)
