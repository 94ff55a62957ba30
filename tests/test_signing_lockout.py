"""Signed links cannot be locked out: forged, far-future, replayed, unsigned and wrong-key frames are
refused without moving any timestamp, and genuine signed traffic keeps flowing after each.

Frames are real MAVLink 2 frames packed and signed by pymavlink; the last two tests attack the
receive path of each real process over loopback UDP: the software vehicle's (commanded by a
signed pymavlink peer) and the companion's (in a signed lockstep mission with the vehicle).
"""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Callable

import pytest

from companion.dialect import connect, mavlink
from companion.link.signing import (
    KEY_LENGTH,
    MAX_AHEAD,
    NEW_STREAM_WINDOW,
    REJECTION_REASONS,
    TICKS_PER_S,
    sign,
    signing_time,
)
from harness.links import free_udp_port
from tests.test_signing import KEY, _companion
from tests.test_sim_vehicle_mavlink import spawn_vehicle, stop

OTHER_KEY = bytes(KEY_LENGTH)
YEAR = 365 * 24 * 3600 * TICKS_PER_S
GCS = (255, 190)  # the system and component our genuine sender speaks as


def _encoder(key: bytes | None, stamp: int | None = None, source: tuple[int, int] = GCS,
             link_id: int = 0) -> mavlink.MAVLink:
    """A pymavlink encoder for ``source``, signing with ``key`` (None: unsigned) from ``stamp`` on."""
    enc = mavlink.MAVLink(None, srcSystem=source[0], srcComponent=source[1])
    if key is not None:
        sign(enc, key, link_id)
        if stamp is not None:
            enc.signing.timestamp = stamp
    return enc


def _heartbeat(enc: mavlink.MAVLink) -> bytes:
    return enc.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(enc)


def _unkeyed(frame: bytes) -> bytes:
    """``frame`` with a signature block but no key behind it: garbage in the signature bytes."""
    return frame[:-6] + b"\x5a" * 6


def _forged(stamp: int, source: tuple[int, int] = GCS) -> bytes:
    return _unkeyed(_heartbeat(_encoder(OTHER_KEY, stamp, source)))


def _receiver() -> mavlink.MAVLink:
    rx = mavlink.MAVLink(None)
    rx.robust_parsing = True  # as every mavutil connection: a refused frame is BAD_DATA
    sign(rx, KEY)
    return rx


def _kinds(rx: mavlink.MAVLink, frame: bytes) -> list[str]:
    return [m.get_type() for m in rx.parse_buffer(frame) or []]


def _state(rx: mavlink.MAVLink) -> tuple[dict, int]:
    return dict(rx.signing.stream_timestamps), rx.signing.timestamp


#: attack -> (the reason it is refused for, its frame on the genuine stream from the genuine
#: sender's next timestamp and the frame it sent last)
ATTACKS: dict[str, tuple[str, Callable[[int, bytes], bytes]]] = {
    "forged_far_future": ("bad_signature", lambda now, last: _forged(now + YEAR)),
    "keyed_far_future": ("too_far_ahead", lambda now, last: _heartbeat(_encoder(KEY, now + YEAR))),
    "wrong_key": ("bad_signature", lambda now, last: _heartbeat(_encoder(OTHER_KEY, now + 10))),
    "replay": ("replay", lambda now, last: last),
    "older_than_last": ("replay", lambda now, last: _heartbeat(_encoder(KEY, now - 5))),
    "unsigned": ("unsigned", lambda now, last: _heartbeat(_encoder(None))),
}


@pytest.mark.parametrize("attack", list(ATTACKS))
def test_an_attack_is_refused_moves_nothing_and_the_genuine_stream_goes_on(attack):
    rx, genuine = _receiver(), _encoder(KEY)
    last = _heartbeat(genuine)
    assert _kinds(rx, last) == ["HEARTBEAT"]
    reason, make = ATTACKS[attack]
    frame = make(genuine.signing.timestamp, last)
    before = _state(rx)
    for _ in range(3):
        assert _kinds(rx, frame) == ["BAD_DATA"]
    assert _state(rx) == before
    assert rx.signing.rejections == {r: 3 if r == reason else 0 for r in REJECTION_REASONS}
    for _ in range(3):
        assert _kinds(rx, _heartbeat(genuine)) == ["HEARTBEAT"]
    # and a stream never heard before is still welcome
    assert _kinds(rx, _heartbeat(_encoder(KEY, source=(1, 1)))) == ["HEARTBEAT"]


def test_a_forged_far_future_frame_on_a_new_stream_does_not_lock_it_out():
    rx = _receiver()
    for _ in range(3):
        assert _kinds(rx, _forged(signing_time() + YEAR)) == ["BAD_DATA"]
    assert rx.signing.stream_timestamps == {}
    assert _kinds(rx, _heartbeat(_encoder(KEY))) == ["HEARTBEAT"]


def test_a_keyed_far_future_frame_does_not_drag_our_clock_so_new_streams_stay_welcome():
    rx = _receiver()
    ours = rx.signing.timestamp
    assert _kinds(rx, _heartbeat(_encoder(KEY, ours + YEAR, source=(9, 9)))) == ["BAD_DATA"]
    assert rx.signing.timestamp == ours and rx.signing.stream_timestamps == {}
    assert _kinds(rx, _heartbeat(_encoder(KEY))) == ["HEARTBEAT"]
    assert rx.signing.rejections["too_far_ahead"] == 1


def test_a_clock_a_little_ahead_is_heard_and_our_timestamp_follows_it():
    rx = _receiver()
    ahead = max(rx.signing.timestamp, signing_time()) + MAX_AHEAD // 2
    assert _kinds(rx, _heartbeat(_encoder(KEY, ahead))) == ["HEARTBEAT"]
    assert rx.signing.timestamp == ahead
    assert rx.signing.stream_timestamps == {(0, *GCS): ahead}


def test_a_new_stream_may_start_up_to_a_minute_behind_us_not_more():
    rx = _receiver()
    ours = rx.signing.timestamp
    old = _heartbeat(_encoder(KEY, ours - NEW_STREAM_WINDOW - TICKS_PER_S, source=(2, 1)))
    assert _kinds(rx, old) == ["BAD_DATA"]
    assert rx.signing.rejections["stale_stream"] == 1 and rx.signing.stream_timestamps == {}
    recent = _heartbeat(_encoder(KEY, ours - NEW_STREAM_WINDOW // 2, source=(2, 1)))
    assert _kinds(rx, recent) == ["HEARTBEAT"]


def test_streams_are_told_apart_by_link_id_system_and_component():
    rx = _receiver()
    stamp = rx.signing.timestamp
    for source, link_id in ((GCS, 0), (GCS, 1), ((255, 191), 0), ((254, 190), 0)):
        assert _kinds(rx, _heartbeat(_encoder(KEY, stamp, source, link_id))) == ["HEARTBEAT"]
    assert len(rx.signing.stream_timestamps) == 4


def test_pymavlink_counters_keep_their_meaning():
    rx, genuine = _receiver(), _encoder(KEY)
    radio = _encoder(None).radio_status_encode(200, 190, 100, 90, 80, 0, 0)
    frames = [_heartbeat(genuine), _heartbeat(genuine), _forged(signing_time()), _heartbeat(_encoder(None)),
              radio.pack(_encoder(None))]
    assert [k for f in frames for k in _kinds(rx, f)] == \
        ["HEARTBEAT", "HEARTBEAT", "BAD_DATA", "BAD_DATA", "RADIO_STATUS"]
    s = rx.signing
    assert (s.goodsig_count, s.badsig_count, s.reject_count, s.unsigned_count) == (2, 1, 2, 1)
    assert s.rejections == {**dict.fromkeys(REJECTION_REASONS, 0), "bad_signature": 1, "unsigned": 1}


# --- over loopback UDP, the real processes --------------------------------------------------------

def _acks(gcs, until: int, timeout: float = 10.0) -> list[int]:
    """The commands of every COMMAND_ACK up to and including the first for command ``until``."""
    seen: list[int] = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if m is not None:
            seen.append(m.command)
            if m.command == until:
                return seen
    raise AssertionError(f"no COMMAND_ACK for {until} within {timeout} s (saw {seen})")


def test_the_vehicle_process_refuses_every_attack_and_keeps_obeying_its_signed_peer(tmp_path):
    """Attacks on the peer's own stream are take-off commands (which the vehicle would answer,
    UNSUPPORTED); after each, a genuine disarm command must be answered, and nothing else."""
    key = tmp_path / "key.bin"
    key.write_bytes(KEY)
    port = free_udp_port()
    gcs = connect(f"udpin:127.0.0.1:{port}", source_system=GCS[0], source_component=GCS[1])
    sign(gcs.mav, KEY)
    vehicle = spawn_vehicle("--connect", f"udpout:127.0.0.1:{port}", "--signing-key", str(key))
    takeoff, disarm = mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_COMPONENT_ARM_DISARM

    def command(enc: mavlink.MAVLink, cmd: int) -> bytes:
        return enc.command_long_encode(1, 1, cmd, 0, 0, 0, 0, 0, 0, 0, 0).pack(enc)

    try:
        assert gcs.wait_heartbeat(timeout=10) is not None  # signed, and the vehicle's address known
        now = gcs.mav.signing.timestamp
        attacks = [_unkeyed(command(_encoder(OTHER_KEY, now + YEAR), takeoff))] * 3
        attacks += [command(_encoder(KEY, now + YEAR), takeoff),
                    command(_encoder(OTHER_KEY, now + 10), takeoff), command(_encoder(None), takeoff)]
        for frame in attacks:
            gcs.write(frame)
            gcs.write(command(gcs.mav, disarm))
            assert _acks(gcs, disarm) == [disarm]
        genuine = command(gcs.mav, takeoff)
        gcs.write(genuine)
        assert _acks(gcs, takeoff) == [takeoff]
        for frame in (genuine, genuine):  # replayed
            gcs.write(frame)
        gcs.write(command(gcs.mav, disarm))
        assert _acks(gcs, disarm) == [disarm]
    finally:
        stop(vehicle)
        gcs.close()


class Attacker(threading.Thread):
    """Sends ``frames`` to 127.0.0.1:``port`` every 0.1 s until stopped; counts what comes back."""

    def __init__(self, port: int, frames: list[bytes]) -> None:
        super().__init__(daemon=True)
        self.port, self.frames, self.answers = port, frames, 0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.done = threading.Event()

    def run(self) -> None:
        while not self.done.wait(0.1):
            for frame in self.frames:
                self.sock.sendto(frame, ("127.0.0.1", self.port))
            try:
                while True:
                    self.sock.recv(65535)
                    self.answers += 1
            except BlockingIOError:  # all read
                pass

    def stop(self) -> None:
        self.done.set()
        self.join()
        self.sock.close()


def test_the_companion_process_flies_a_signed_mission_under_attack_on_the_vehicles_streams(tmp_path):
    """Forged and keyed far-future, wrong-key and unsigned frames as each vehicle component,
    ten rounds a second for the whole mission: the mission still completes."""
    key = tmp_path / "key.bin"
    key.write_bytes(KEY)
    port, summary = free_udp_port(), tmp_path / "s.json"
    far = signing_time() + YEAR
    frames = [f for source in ((1, 1), (1, 158), (1, 191))
              for f in (_forged(far, source), _heartbeat(_encoder(KEY, far, source)),
                        _heartbeat(_encoder(OTHER_KEY, far, source)),
                        _heartbeat(_encoder(None, source=source)))]
    comp = _companion(port, tmp_path, "--max-steps", "40", "--signing-key", str(key),
                      "--json", str(summary))
    attacker = Attacker(port, frames)
    attacker.start()
    time.sleep(0.5)  # a head start: attacks also land while the companion waits for the vehicle
    vehicle = spawn_vehicle("--connect", f"udpout:127.0.0.1:{port}", "--lockstep",
                            "--signing-key", str(key))
    try:
        _, err = comp.communicate(timeout=60)
    finally:
        attacker.stop()
        stop(comp)
        stop(vehicle)
    assert comp.returncode == 0, err
    assert json.loads(summary.read_text())["steps"] == 40
    assert attacker.answers > 0  # the companion heard the attacker: it answers it too
