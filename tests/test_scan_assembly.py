"""Scan assembly over a bad link: ``companion.link.codec.ScanAssembler`` with frames lost,
duplicated, delayed and reordered, contacts before their summary, late scans, id wrap.

Frames are packed and parsed with the project's dialect (``companion.dialect``), as
the sonar component (1, 158) would send them.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

import pytest

from companion.dialect import mavlink
from companion.link.codec import (
    ID_WINDOW,
    MAX_EARLY_CONTACTS,
    MAX_PENDING,
    QUIET_TIMEOUTS,
    SCAN_ID_MODULUS,
    AssembledScan,
    ScanAssembler,
)
from companion.observations import ContactKind

_SENDER = mavlink.MAVLink(None, srcSystem=1, srcComponent=158)
_RECEIVER = mavlink.MAVLink(None)


def _wire(m) -> object:
    """``m`` packed by the sonar and parsed back, as a receiver gets it."""
    return _RECEIVER.parse_char(m.pack(_SENDER))


def _summary(scan_id: int, count: int, t: int | None = None):
    t = 1000 * (scan_id % 1000) if t is None else t
    return _wire(mavlink.MAVLink_auv_sonar_scan_message(t, scan_id, 1.0, 2.0, float(scan_id % 1000),
                                                        100.0, 0.9, 0.1, count))


def _contact(scan_id: int, index: int, t: int | None = None):
    """Contact ``index`` of scan ``scan_id``: obstacle when ``index`` is odd, at (index, id, 5)."""
    t = 1000 * (scan_id % 1000) if t is None else t
    kind = mavlink.AUV_CONTACT_KIND_OBSTACLE if index % 2 else mavlink.AUV_CONTACT_KIND_TARGET
    return _wire(mavlink.MAVLink_auv_sonar_contact_message(t, scan_id, index, kind, float(index),
                                                           float(scan_id % 1000), 5.0, 1.5, 0.0))


def _scan(scan_id: int, count: int, t: int | None = None) -> list:
    """One scan's frames as sent: summary, then contacts 0 … count - 1."""
    return [_summary(scan_id, count, t)] + [_contact(scan_id, i, t) for i in range(count)]


def _feed(a: ScanAssembler, frames: list) -> list[AssembledScan]:
    return [done for f in frames for done in a.add(f)]


def _assert_scan_is(done: AssembledScan, scan_id: int, count: int) -> None:
    """``done`` is scan ``scan_id`` complete, with the contacts :func:`_contact` made, in index order."""
    assert done.complete and done.scan_id == scan_id and done.expected == count
    assert done.lost_contacts == 0 and done.scan.time == done.time_ms / 1000.0
    assert [c.position.tolist() for c in done.scan.contacts] == [
        [float(i), float(scan_id % 1000), 5.0] for i in range(count)]
    assert [c.kind for c in done.scan.contacts] == [
        ContactKind.OBSTACLE if i % 2 else ContactKind.TARGET for i in range(count)]


def _counters(a: ScanAssembler) -> tuple[int, ...]:
    return a.lost_scans, a.lost_contacts, a.orphans, a.duplicates, a.late_contacts


COUNTS = [0, 2, 1, 3, 0, 4]


def test_in_order_each_scan_is_returned_by_its_last_frame():
    a = ScanAssembler()
    for sid, n in enumerate(COUNTS):
        frames = _scan(sid, n)
        assert _feed(a, frames[:-1]) == []
        if n:
            assert a.pending_time_ms == 1000 * sid
        (done,) = a.add(frames[-1])
        _assert_scan_is(done, sid, n)
        assert a.pending_time_ms is None
    assert _counters(a) == (0, 0, 0, 0, 0) and a.flush() == []


def test_shuffled_frames_of_several_scans_are_all_assembled():
    frames = [f for sid, n in enumerate(COUNTS) for f in _scan(sid, n)]
    for seed in range(20):
        random.Random(seed).shuffle(frames)
        a = ScanAssembler()
        done = _feed(a, frames)
        assert sorted(d.scan_id for d in done) == list(range(len(COUNTS)))
        for d in done:
            _assert_scan_is(d, d.scan_id, COUNTS[d.scan_id])
        assert _counters(a) == (0, 0, 0, 0, 0) and a.pending_time_ms is None


def test_duplicates_are_applied_once_and_counted():
    a = ScanAssembler()
    s = _scan(0, 3)
    # summary twice while pending, a contact twice while pending, everything again once finished
    done = _feed(a, [s[0], s[0], s[1], s[1], s[2], s[3]] + s)
    assert len(done) == 1
    _assert_scan_is(done[0], 0, 3)
    assert a.duplicates == 2 + 4 and a.late_contacts == 0 and a.orphans == 0
    early = _contact(1, 0)
    assert _feed(a, [early, early]) == [] and a.duplicates == 7  # a contact waiting twice
    (one,) = _feed(a, _scan(1, 1)[:1])
    _assert_scan_is(one, 1, 1)


def test_contacts_before_their_summary_are_kept_and_joined():
    a = ScanAssembler()
    assert _feed(a, [_contact(1, 1), _contact(1, 0), _contact(1, 7)]) == []
    assert a.pending_time_ms is None  # no summary yet: nothing is pending
    (done,) = a.add(_summary(1, 2))  # its contacts were all there: complete with the summary
    _assert_scan_is(done, 1, 2)
    assert a.orphans == 1  # index 7 of a 2-contact scan
    # contacts whose summary never comes wait no longer than the timeout (the sonar silent after
    # them: QUIET_TIMEOUTS timeouts of the vehicle's clock)
    a.add(_contact(2, 0, t=2000))
    assert a.expire(7000) == [] and a.orphans == 1
    assert a.expire(7001) == [] and a.orphans == 2
    assert a.add(_summary(2, 1, t=2000)) == [] and a.pending_time_ms == 2000


def test_contacts_waiting_for_a_summary_are_bounded():
    a = ScanAssembler()
    for k in range(MAX_EARLY_CONTACTS + 5):
        a.add(_contact(10 + k, 0))
    assert a.orphans == 5  # the oldest waiting were dropped
    assert a.add(_summary(10, 1)) == [] and a.pending_time_ms is not None
    (done,) = a.add(_summary(15, 1))
    _assert_scan_is(done, 15, 1)


def test_a_lost_contact_is_finished_by_expire_not_by_the_next_summary():
    a = ScanAssembler(timeout_ms=1000)
    _feed(a, [_summary(0, 3, t=1000), _contact(0, 0, t=1000), _contact(0, 2, t=1000)])
    assert _feed(a, _scan(4, 0, t=2001)) != [] and a.lost_scans == 3  # ids 1, 2, 3 never came
    assert a.pending_time_ms == 1000  # scan 0 still waits: the newer summary does not end it
    assert a.expire(2000) == []  # exactly timeout_ms old: not yet
    (late,) = a.expire(2001)  # the sonar has sent a frame more than timeout_ms later: now
    assert late.scan_id == 0 and not late.complete and late.scan is None
    assert late.expected == 3 and late.lost_contacts == 1 and a.lost_contacts == 1
    assert a.pending_time_ms is None and a.expire(10_000) == []
    a.add(_contact(0, 1, t=1000))  # the lost one, too late
    a.add(_contact(0, 0, t=1000))  # one it had
    a.add(_contact(0, 5, t=1000))  # one it never announced
    assert (a.late_contacts, a.duplicates, a.orphans) == (1, 1, 1)
    assert _counters(a) == (3, 1, 1, 1, 1)


def test_a_sonar_lagging_the_vehicles_clock_loses_no_contact():
    """The timeout runs on the sonar's own clock: telemetry seconds ahead of it (its own link
    slower, its process kept waiting) ends nothing; only a sonar gone quiet is given up on."""
    a = ScanAssembler(timeout_ms=1000)
    s = _scan(0, 2, t=1000)
    _feed(a, s[:2])
    assert a.expire(1000 + QUIET_TIMEOUTS * 1000) == [] and a.pending_time_ms == 1000
    (done,) = a.add(s[2])
    _assert_scan_is(done, 0, 2)
    _feed(a, _scan(1, 2, t=2000)[:2])
    (quiet,) = a.expire(2001 + QUIET_TIMEOUTS * 1000)
    assert quiet.scan_id == 1 and not quiet.complete and a.lost_contacts == 1


def test_expire_and_flush_finish_oldest_first_and_flush_drops_waiting_contacts():
    a = ScanAssembler(timeout_ms=500)
    _feed(a, [_summary(3, 1, t=3000), _summary(1, 1, t=1000), _summary(2, 1, t=2000), _contact(9, 0)])
    assert a.pending_time_ms == 1000
    assert [d.scan_id for d in a.expire(2600)] == [1, 2] and a.pending_time_ms == 3000
    _feed(a, [_summary(5, 1, t=5000), _summary(4, 1, t=4000)])
    assert [d.scan_id for d in a.flush()] == [3, 4, 5] and a.pending_time_ms is None
    assert a.lost_contacts == 5 and a.orphans == 1  # scan 9's contact will not be joined now


def test_pending_scans_are_bounded():
    a = ScanAssembler()
    forced = _feed(a, [_summary(sid, 1) for sid in range(MAX_PENDING + 3)])
    assert [d.scan_id for d in forced] == [0, 1, 2] and not any(d.complete for d in forced)


def test_a_late_scan_is_delivered_and_no_longer_lost():
    a = ScanAssembler()
    _feed(a, _scan(5, 1) + _scan(6, 0) + _scan(9, 2))
    assert a.lost_scans == 2  # 7, 8
    (late,) = _feed(a, _scan(7, 2))  # from the past: its own time and pose
    _assert_scan_is(late, 7, 2)
    assert late.time_ms == 7000 and late.position.tolist() == [1.0, 2.0, 7.0]
    assert a.lost_scans == 1
    (first,) = _feed(a, _scan(3, 1))  # before the first one seen: 4 is lost now
    _assert_scan_is(first, 3, 1)
    assert a.lost_scans == 2
    assert _feed(a, _scan(7, 2) + _scan(3, 1)) == []  # they are remembered: duplicates
    assert a.duplicates == 5 and a.late_contacts == 0
    (back,) = _feed(a, _scan(8, 0))
    assert back.scan_id == 8 and a.lost_scans == 1


def test_a_summary_older_than_the_window_is_dropped():
    a = ScanAssembler()
    _feed(a, _scan(0, 0) + _scan(ID_WINDOW, 0, t=ID_WINDOW * 1000))
    assert a.lost_scans == ID_WINDOW - 1
    assert _feed(a, _scan(0, 0)) == [] and a.duplicates == 1  # too old to tell from a duplicate
    assert _feed(a, [_contact(0, 0)]) == [] and a.orphans == 1
    (last_in,) = _feed(a, _scan(1, 0))  # the oldest id the window still holds
    assert last_in.scan_id == 1 and a.lost_scans == ID_WINDOW - 2


def test_scan_ids_wrap_at_uint32():
    top = SCAN_ID_MODULUS - 2
    a = ScanAssembler()
    ids = [top, top + 1, 1, 2]  # 0 (the wrap of top + 2) is lost, then arrives late
    done = _feed(a, [f for k, sid in enumerate(ids) for f in _scan(sid % SCAN_ID_MODULUS, 1, t=1000 * k)])
    assert [d.scan_id for d in done] == [top, top + 1, 1, 2] and a.lost_scans == 1
    (zero,) = _feed(a, _scan(0, 1, t=1500))
    _assert_scan_is(zero, 0, 1)
    assert a.lost_scans == 0 and _feed(a, _scan(top, 1, t=0)) == [] and a.duplicates == 2


def test_a_sender_restarting_its_count_starts_a_new_sequence():
    a = ScanAssembler()
    _feed(a, _scan(10, 0, t=10_000) + _scan(11, 0, t=11_000) + [_summary(12, 2, t=12_000)])
    forced = _feed(a, _scan(0, 1, t=13_000))  # behind in id, later in time: not a late scan
    assert [(d.scan_id, d.complete) for d in forced] == [(12, False), (0, True)]
    assert a.lost_scans == 0 and a.duplicates == 0
    (again,) = _feed(a, _scan(11, 0, t=14_000))  # an id of the old count, a new scan
    assert again.time_ms == 14_000 and a.lost_scans == 10  # 1 … 10 of the new count


@pytest.mark.parametrize(("timeout", "error"), [(0, ValueError), (-5, ValueError), (1.5, TypeError),
                                                (True, TypeError), (None, TypeError)])
def test_timeout_is_validated(timeout, error):
    with pytest.raises(error, match="timeout_ms"):
        ScanAssembler(timeout_ms=timeout)


def test_other_messages_are_ignored():
    a = ScanAssembler()
    assert a.add(_wire(mavlink.MAVLink_attitude_message(2500, 0, 0, 0, 0, 0, 0))) == []
    assert _counters(a) == (0, 0, 0, 0, 0)


# --- a lossy, duplicating, reordering link -----------------------------------------------------


@dataclass(frozen=True)
class _Frame:
    arrival_ms: float
    scan_id: int
    part: int  # -1: the summary, else the contact index
    msg: object


def _lossy_link(rng: random.Random, counts: list[int], max_delay_ms: float) -> list[_Frame]:
    """Scans at 1 Hz through a link that drops 20 %, duplicates 5 % and delays each copy
    0 … ``max_delay_ms``.

    The delays reorder frames within that window (a scan's summary may come after its
    contacts, and the end of one scan after the start of the next)."""
    out = []
    for sid, n in enumerate(counts):
        t = 1000 * sid
        for part, msg in enumerate(_scan(sid, n), start=-1):
            if rng.random() < 0.20:
                continue
            copies = 2 if rng.random() < 0.05 else 1
            out += [_Frame(t + part + 1 + rng.uniform(0, max_delay_ms), sid, part, msg)
                    for _ in range(copies)]
    return sorted(out, key=lambda f: f.arrival_ms)


@pytest.mark.parametrize(("seed", "max_delay_ms"), [(1, 300), (2, 300), (3, 300), (4, 2500)])
def test_lossy_reordering_link(seed, max_delay_ms):
    """Within the timeout (300 ms): every scan whose frames all came is complete, exactly once.
    Beyond it (2.5 s): some come too late, but nothing is delivered twice or wrong, and every
    frame is still accounted for once."""
    rng = random.Random(seed)
    counts = [rng.randrange(5) for _ in range(400)]
    frames = _lossy_link(rng, counts, max_delay_ms)
    timely = max_delay_ms + 10 < 1000  # + the contacts' send offsets
    a = ScanAssembler(timeout_ms=1000)
    by_add: dict[int, int] = {}  # scan id -> the frame whose add() returned it
    by_expire: set[int] = set()
    done: list[AssembledScan] = []
    for k, f in enumerate(frames):
        for d in a.expire(int(f.arrival_ms)):  # the vehicle's clock, as telemetry tells it
            by_expire.add(d.scan_id)
            done.append(d)
        for d in a.add(f.msg):
            by_add[d.scan_id] = k
            done.append(d)
    flushed = a.flush()
    done += flushed
    by_flush = {d.scan_id for d in flushed}

    arrived: dict[int, set[int]] = {}
    first_copy: dict[tuple[int, int], int] = {}
    for k, f in enumerate(frames):
        arrived.setdefault(f.scan_id, set()).add(f.part)
        first_copy.setdefault((f.scan_id, f.part), k)
    with_summary = {sid for sid, parts in arrived.items() if -1 in parts}
    whole = {sid for sid in with_summary if len(arrived[sid]) == counts[sid] + 1}

    ids = [d.scan_id for d in done]
    assert len(ids) == len(set(ids)) and set(ids) == with_summary  # each scan once, if it was announced
    assert {d.scan_id for d in done if d.complete} <= whole
    for d in done:
        if d.complete:  # at once: by the frame that completed it
            _assert_scan_is(d, d.scan_id, counts[d.scan_id])
            assert by_add[d.scan_id] == max(first_copy[(d.scan_id, p)] for p in arrived[d.scan_id])
        else:
            assert d.scan_id in by_expire | by_flush or not timely  # only by the timeout (or the end)
            assert d.lost_contacts >= counts[d.scan_id] - len(arrived[d.scan_id] - {-1})
    assert len(whole) > 0.3 * len(counts) and len(with_summary) < len(counts)

    # the counters add up
    assert a.lost_scans == (max(with_summary) - min(with_summary) + 1) - len(with_summary)
    assert a.lost_contacts == sum(d.lost_contacts for d in done)
    applied = sum(d.expected - d.lost_contacts for d in done)
    assert len(frames) == len(done) + applied + a.duplicates + a.late_contacts + a.orphans
    if timely:
        assert {d.scan_id for d in done if d.complete} == whole
        assert all(d.lost_contacts == counts[d.scan_id] - len(arrived[d.scan_id] - {-1}) for d in done)
        assert a.duplicates == len(frames) - len(first_copy)  # no contact late, none orphaned twice
        assert a.late_contacts == 0
        assert a.orphans == sum(1 for sid, parts in arrived.items() if -1 not in parts for p in parts)
    else:
        assert a.late_contacts > 0 and len({d.scan_id for d in done if d.complete}) < len(whole)


# --- contacts several to a frame (AUV_SONAR_CONTACTS) -----------------------------------------

def _batch(scan_id: int, first: int, count: int, t: int | None = None):
    """Contacts ``first`` … ``first + count - 1`` of scan ``scan_id`` in one AUV_SONAR_CONTACTS,
    each as :func:`_contact` makes it."""
    parts = [_contact(scan_id, first + j, t) for j in range(count)]
    pad = 10 - count
    def column(name: str) -> list:
        return [getattr(c, name) for c in parts] + [0] * pad
    return _wire(mavlink.MAVLink_auv_sonar_contacts_message(
        parts[0].time_boot_ms, scan_id, first, count, column("kind"), column("x"), column("y"),
        column("z"), column("sigma"), column("radius")))


def test_contacts_ten_to_a_frame_assemble_the_same_scan():
    a = ScanAssembler()
    done = _feed(a, [_summary(4, 23), _batch(4, 0, 10), _batch(4, 10, 10), _batch(4, 20, 3)])
    assert len(done) == 1
    _assert_scan_is(done[0], 4, 23)
    assert _counters(a) == (0, 0, 0, 0, 0)


def test_contacts_in_both_kinds_of_frame_and_out_of_order_count_once():
    a = ScanAssembler()
    frames = [_batch(5, 4, 6), _contact(5, 5), _summary(5, 12), _contact(5, 0), _batch(5, 0, 4),
              _batch(5, 10, 2)]
    done = _feed(a, frames)
    _assert_scan_is(done[0], 5, 12)
    assert a.duplicates == 2  # contact 5 and contact 0 came twice


def test_a_lost_frame_of_ten_leaves_the_scan_incomplete_by_ten():
    a = ScanAssembler()
    assert _feed(a, [_summary(6, 25), _batch(6, 0, 10), _batch(6, 20, 5)]) == []
    (done,) = a.flush()
    assert not done.complete and done.lost_contacts == 10 and a.lost_contacts == 10


def test_a_frame_of_contacts_past_the_scan_count_is_refused_contact_by_contact():
    a = ScanAssembler()
    done = _feed(a, [_summary(7, 3), _batch(7, 0, 5)])  # indices 3 and 4 belong to no scan
    _assert_scan_is(done[0], 7, 3)
    assert a.orphans == 2


def test_frame_of_contacts_fields_checked_as_each_contact_and_its_count():
    from companion.link.codec import FieldLimits, check_fields

    limits = FieldLimits.of((0.0, 0.0, 0.0), (300.0, 300.0, 300.0), 100.0, 64)
    assert check_fields(_batch(8, 0, 10), limits) is None
    bad = _batch(8, 0, 3)
    bad.count = 0
    assert check_fields(bad, limits) == "bad_count"
    bad.count = 11
    assert check_fields(bad, limits) == "bad_count"
    nan = _batch(8, 0, 3)
    nan.z[2] = float("nan")
    assert check_fields(nan, limits) == "not_finite"
    far = _batch(8, 60, 5)
    assert check_fields(far, limits) == "bad_index"  # index 64 is past the most a scan holds
    # one contact in the middle of the frame out of the area or of size
    for field, value, reason in (("y", 1400.5, "out_of_area"), ("x", -1100.5, "out_of_area"),
                                 ("sigma", -0.5, "bad_size"), ("radius", 1000.5, "bad_size")):
        odd = _batch(8, 0, 5)
        getattr(odd, field)[2] = value
        assert check_fields(odd, limits) == reason, field
        single = _contact(8, 2)
        setattr(single, field, value)
        assert check_fields(single, limits) == reason, field


def test_a_frame_of_contacts_is_refused_whole_when_its_first_is():
    """Its contacts share a scan and a stamp and their indices rise: when the first cannot
    belong to the scan, none can, and the frame is refused before anything else (each contact
    counted); a frame whose first can is not refused, and add refuses the rest one by one."""
    a = ScanAssembler()
    _feed(a, [_summary(9, 3)])
    assert a.refuse(_batch(9, 3, 5)) and a.orphans == 5  # indices 3-7 of a 3-contact scan
    assert not a.refuse(_batch(9, 1, 4)) and a.orphans == 5
    done = a.add(_batch(9, 1, 4))
    assert a.orphans == 7 and not done  # 3 and 4 refused; contact 0 still to come
    _assert_scan_is(a.add(_contact(9, 0))[0], 9, 3)
