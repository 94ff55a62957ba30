"""Fuzzing the companion's receive path (hypothesis).

Every message of the project's dialect and every common message the companion acts on, with
field values drawn by hypothesis (NaN, infinities, huge and boundary values included), encoded
by pymavlink with a valid CRC, from the vehicle's own ids or any others; random bytes; and
valid frames with bytes changed. Each is decoded off the bytes as the link decodes it and handed
to the backend's listeners (the code the transport runs for every message). Nothing may raise,
and a message that is dropped is counted once and changes nothing else.
"""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from benchmarks.soak import TO_COMPANION
from companion.dialect import mavlink as M
from companion.executive import MavlinkBackend
from tests.test_hostile_input import AP, SONAR, adopted_backend, feed, position, state

_INTS = {"int8_t": (-(1 << 7), (1 << 7) - 1), "uint8_t": (0, 255), "int16_t": (-(1 << 15), (1 << 15) - 1),
         "uint16_t": (0, 0xFFFF), "int32_t": (-(1 << 31), (1 << 31) - 1), "uint32_t": (0, 0xFFFFFFFF),
         "int64_t": (-(1 << 63), (1 << 63) - 1), "uint64_t": (0, (1 << 64) - 1)}
FUZZ = settings(max_examples=500, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _value(ftype: str, n: int) -> st.SearchStrategy:
    if ftype == "char":
        return st.binary(max_size=n or 1)
    one = (st.floats(width=32) if ftype == "float" else st.floats()) if ftype in ("float", "double") \
        else st.integers(*_INTS[ftype])
    return st.lists(one, min_size=n, max_size=n) if n else one


def message(kind: str) -> st.SearchStrategy:
    """A ``kind`` message with every field drawn by hypothesis."""
    cls = getattr(M, f"MAVLink_{kind.lower()}_message")
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    fields = [_value(t, lengths[f]) for f, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)]
    return st.tuples(*fields).map(lambda values: cls(*values))


def messages(kinds: tuple[str, ...]) -> st.SearchStrategy:
    return st.sampled_from(kinds).flatmap(message)


def sources(own: tuple[tuple[int, int], ...]) -> st.SearchStrategy:
    return st.sampled_from(own) | st.tuples(st.integers(1, 255), st.integers(0, 255))


def decode_all(data: bytes) -> list[Any]:
    """Every message the link would decode from ``data`` (BAD_DATA dropped, as it drops it)."""
    p = M.MAVLink(None)
    p.robust_parsing = True
    return [m for m in p.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]


def packed(msg: Any, src: tuple[int, int]) -> bytes:
    return bytes(msg.pack(M.MAVLink(None, srcSystem=src[0], srcComponent=src[1])))


@pytest.fixture(scope="module")
def backend():
    b = adopted_backend()
    yield b
    b.close()


def deliver(b: MavlinkBackend, msg: Any) -> None:
    """Hand ``msg`` to the backend; dropped means counted once, nothing else changed."""
    before, n = state(b), b.rejections.total
    for listener in b.link.listeners:
        listener(msg)
    if b.rejections.total > n:
        assert b.rejections.total == n + 1
        assert state(b) == before, b.rejections.as_dict()


@FUZZ
@given(msg=messages(TO_COMPANION[0]), src=sources((AP, SONAR)))
def test_any_message_with_any_fields(backend, msg, src):
    for m in decode_all(packed(msg, src)):
        deliver(backend, m)


@FUZZ
@given(data=st.binary(max_size=600))
def test_random_bytes(backend, data):
    for m in decode_all(data):
        deliver(backend, m)


@FUZZ
@given(msg=messages(TO_COMPANION[0]), src=sources((AP, SONAR)),
       changes=st.lists(st.tuples(st.integers(0, 300), st.integers(0, 255)), min_size=1, max_size=4))
def test_valid_frames_with_bytes_changed(backend, msg, src, changes):
    frame = bytearray(packed(msg, src))
    for at, value in changes:
        frame[at % len(frame)] = value
    for m in decode_all(bytes(frame)):
        deliver(backend, m)


def test_the_backend_still_takes_the_vehicle_after_the_fuzz(backend):
    """Whatever came before, the vehicle's own stream is still believed (no lock-out)."""
    t = (backend.cache.now_ms or 0) + 1000
    for k in range(3):
        feed(backend, position(t + 250 * k), AP)
    feed(backend, position(t + 750), AP)
    assert backend.filter.time == (t + 750) / 1000.0
