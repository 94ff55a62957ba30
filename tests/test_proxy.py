"""The hostile-link proxy (harness.proxy): the seeded core's statistics and reproducibility, and
the UDP shell between two real pymavlink ends on loopback, in a thread and as a process."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from companion.dialect import connect, mavlink
from harness.cli import main
from harness.proxy import ImpairedChannel, Impairment, LossyProxy, direction_rngs
from tests.test_sim_vehicle_mavlink import ROOT, free_udp_port

# --- the core --------------------------------------------------------------------------------------


def _run(imp: Impairment, seed: int, n: int = 5000, gap: float = 0.01):
    """n numbered datagrams ``gap`` s apart through a channel: (channel, [(release, arrival, i)])."""
    ch = ImpairedChannel(imp, seed)
    out = ch.schedule((i * gap, i.to_bytes(4, "big")) for i in range(n))
    return ch, [(t, int.from_bytes(d, "big") * gap, int.from_bytes(d, "big")) for t, d in out]


def test_core_matches_the_rates_and_is_reproducible_for_a_seed():
    imp = Impairment(loss=0.2, duplicate=0.05, delay=0.1, jitter=0.3)
    ch, out = _run(imp, seed=7)
    st = ch.stats
    kept = st.received - st.dropped
    assert st.received == 5000 and st.in_flight == 0
    assert st.delivered == kept + st.duplicated == len(out)
    assert abs(st.dropped / st.received - 0.2) < 0.025  # ~4 sigma
    assert abs(st.duplicated / kept - 0.05) < 0.015
    delays = np.array([t - a for t, a, _ in out])
    assert delays.min() >= 0.1 and delays.max() <= 0.4 + 1e-12 and st.max_delay == delays.max()
    assert abs(delays.mean() - 0.25) < 0.01  # delay + jitter / 2
    times = [t for t, _, _ in out]
    assert times == sorted(times)  # released in time order
    numbers = [i for _, _, i in out]
    assert numbers != sorted(numbers)  # jitter 0.3 s >> 0.01 s between datagrams: reordered
    assert _run(imp, seed=7)[1] == out
    assert _run(imp, seed=8)[1] != out


def test_core_zero_rates_pass_everything_at_once_and_in_order():
    ch, out = _run(Impairment(), seed=1, n=500)
    assert out == [(i * 0.01, i * 0.01, i) for i in range(500)]
    assert ch.stats.dropped == ch.stats.duplicated == 0 and ch.stats.max_delay == 0.0


def test_core_jitter_below_the_gap_keeps_order_and_extremes_do_what_they_say():
    _, out = _run(Impairment(delay=0.5, jitter=0.009), seed=2, n=1000)
    assert [i for _, _, i in out] == list(range(1000))
    ch, out = _run(Impairment(loss=1.0), seed=3, n=100)
    assert out == [] and ch.stats.dropped == 100
    ch, out = _run(Impairment(duplicate=1.0), seed=3, n=100)
    assert [i for _, _, i in out] == sorted(2 * list(range(100))) and ch.stats.duplicated == 100


def test_core_releases_when_due_and_counts_the_real_hold():
    ch = ImpairedChannel(Impairment(delay=1.0), 0)
    assert ch.push(b"x", 10.0) == 1 and ch.next_due() == 11.0
    assert ch.pop_due(10.9) == [] and ch.stats.in_flight == 1
    assert ch.pop_due(11.25) == [b"x"] and ch.stats.max_delay == 1.25 and ch.next_due() is None


@pytest.mark.parametrize("kw", [{"loss": -0.1}, {"loss": 1.5}, {"duplicate": float("nan")},
                                {"delay": -1.0}, {"jitter": float("inf")}, {"loss": "0.1"}])
def test_bad_rates_are_refused(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        Impairment(**kw)


# --- the UDP shell, pymavlink on both ends ---------------------------------------------------------


def _ends(proxy: LossyProxy, target_port: int):
    """(client, target): a udpout client of the proxy, and the udpin end the proxy forwards to."""
    target = connect(f"udpin:127.0.0.1:{target_port}", source_system=1, source_component=1)
    client = connect(f"udpout:127.0.0.1:{proxy.listen_address[1]}", source_system=255,
                     source_component=190)
    return client, target


def _heartbeats(link) -> list[int]:
    """The numbers (custom_mode) of the HEARTBEATs waiting on ``link``."""
    got = []
    while (m := link.recv_msg()) is not None:
        if m.get_type() == "HEARTBEAT":
            got.append(m.custom_mode)
    return got


def _exchange(proxy: LossyProxy, target_port: int, n: int, gap: float, settle: float):
    """n numbered HEARTBEATs client -> target, ``gap`` s apart; the target answers each one it gets
    with the same number. Returns (numbers the target got, numbers the client got back)."""
    client, target = _ends(proxy, target_port)
    at_target: list[int] = []
    at_client: list[int] = []

    def poll() -> None:
        new = _heartbeats(target)
        for i in new:
            target.mav.heartbeat_send(mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                      0, i, 0)
        at_target.extend(new)
        at_client.extend(_heartbeats(client))

    try:
        for i in range(n):
            client.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, i, 0)
            time.sleep(gap)
            poll()
        end = time.monotonic() + settle  # then on until nothing is in flight (a loaded machine)

        def flying() -> bool:
            return bool(proxy.forward.stats.in_flight or proxy.back.stats.in_flight)

        while time.monotonic() < end or (flying() and time.monotonic() < end + 5.0):
            time.sleep(0.01)
            poll()
    finally:
        client.close()
        target.close()
    return at_target, at_client


def test_proxy_loses_duplicates_and_reorders_as_seeded_and_each_direction_on_its_own():
    n, seed = 400, 11
    forward = Impairment(loss=0.2, duplicate=0.05, jitter=0.05)
    port = free_udp_port()
    with LossyProxy(0, ("127.0.0.1", port), forward, Impairment(), seed=seed) as p:
        at_target, at_client = _exchange(p, port, n, gap=0.002, settle=0.3)
    fwd, back = p.forward.stats, p.back.stats
    # the target got what the proxy's counters say, and exactly the datagrams the seed keeps
    assert fwd.received == n and fwd.in_flight == 0 and fwd.delivered == len(at_target)
    predict = ImpairedChannel(forward, direction_rngs(seed)[0])
    kept = {i for i in range(n) if predict.push(b"", 0.0)}
    assert set(at_target) == kept and fwd.dropped == n - len(kept)
    assert abs(fwd.dropped / n - 0.2) < 0.1
    assert len(at_target) - len(kept) == fwd.duplicated > 0
    assert at_target != sorted(at_target)  # jitter 50 ms >> 2 ms between datagrams
    assert 0.03 < fwd.max_delay < 0.05 + 0.2  # the jitter plus the scheduler's slack
    # the way back had no impairment: every answer, once, in order
    assert at_client == at_target
    assert back.received == back.delivered == len(at_target) and back.dropped == back.duplicated == 0


def test_proxy_with_zero_rates_passes_everything_in_order():
    port = free_udp_port()
    with LossyProxy(0, ("127.0.0.1", port)) as p:
        at_target, at_client = _exchange(p, port, 200, gap=0.001, settle=0.1)
    assert at_target == at_client == list(range(200))
    assert p.forward.stats.delivered == p.back.stats.delivered == 200
    assert p.forward.stats.max_delay < 0.2  # the scheduler's slack only


# --- the command line ------------------------------------------------------------------------------


@pytest.mark.parametrize("option, value, message", [
    ("--loss", "1.5", "--loss: must be a probability in [0, 1]"),
    ("--back-jitter", "-1", "--back-jitter: must be a finite number of seconds >= 0"),
    ("--delay", "soon", "--delay: not a number"),
    ("--listen", "70000", "--listen: UDP port must be in 1..65535"),
])
def test_cli_refuses_bad_values(option, value, message, capsys):
    args = {"--listen": "14551", "--target": "127.0.0.1:14550", option: value}
    with pytest.raises(SystemExit) as exc:
        main(["proxy", *(x for kv in args.items() for x in kv)])
    assert exc.value.code == 2 and message in capsys.readouterr().err


def test_cli_refuses_a_target_it_cannot_use(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["proxy", "--listen", "14551", "--target", "14550"])
    assert exc.value.code == 2 and "expected HOST:PORT" in capsys.readouterr().err
    assert main(["proxy", "--listen", "14551", "--target", "no-such-host.invalid:14550"]) == 2
    assert "cannot resolve host" in capsys.readouterr().err


def test_cli_process_relays_and_prints_its_counters_on_sigint_and_sigterm():
    ports = [(free_udp_port(), free_udp_port()) for _ in range(2)]
    procs = [subprocess.Popen(
        [sys.executable, "-m", "harness", "proxy", "--listen", str(listen),
         "--target", f"127.0.0.1:{target}", "--seed", "1"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for listen, target in ports]
    try:
        for proc in procs:
            assert proc.stdout is not None and "proxy listening on" in proc.stdout.readline()
        (listen, target_port), _ = ports
        target = connect(f"udpin:127.0.0.1:{target_port}", source_system=1, source_component=1)
        client = connect(f"udpout:127.0.0.1:{listen}", source_system=255, source_component=190)
        got: list[int] = []
        for i in range(20):
            client.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, i, 0)
            time.sleep(0.005)
            got += _heartbeats(target)
        time.sleep(0.1)
        got += _heartbeats(target)
        client.close()
        target.close()
        assert got == list(range(20))
        procs[0].send_signal(signal.SIGTERM)
        procs[1].send_signal(signal.SIGINT)
        (out_term, err_term), (out_int, err_int) = (p.communicate(timeout=10) for p in procs)
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert procs[0].returncode == 0, err_term
    assert f"-> 127.0.0.1:{target_port}: received 20, dropped 0, duplicated 0, delivered 20" in out_term
    assert procs[1].returncode == 0, err_int
    assert "received 0, dropped 0, duplicated 0, delivered 0" in out_int
