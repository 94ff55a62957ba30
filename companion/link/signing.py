"""MAVLink 2 message signing: the key file, and arming one pymavlink encoder/decoder with it.

A key is 32 raw bytes (MAVLink's secret key; MAVProxy's ``signing setup
PASSPHRASE`` uses the SHA-256 of the passphrase, so ``printf %s PASSPHRASE |
sha256sum | xxd -r -p > key.bin`` gives the same key). Once a key is set:

* every message sent carries the 13-byte signature block (link id, 48-bit
  timestamp, SHA-256 signature), which needs MAVLink 2 (hence
  :mod:`companion.dialect` sets ``MAVLINK20``);
* every message received must be signed with the same key and pass the
  timestamp rules below; anything else becomes pymavlink's BAD_DATA and is
  dropped. Unsigned ``RADIO_STATUS`` is accepted, as ArduPilot does, since
  telemetry radios inject it unsigned.

The timestamp starts from the wall clock (10 us units since 2015-01-01 UTC,
so that a restarted sender is not mistaken for a replay) and rises by one per
message sent.

Receiving (:class:`SignatureGuard`, installed in place of pymavlink's
``check_signature``). pymavlink's own check records a frame's timestamp in
the stream table before it looks at the signature, so a forged frame with a
far-future timestamp made every later genuine frame of that stream look like
a replay; and a genuine frame from a far-future clock dragged our timestamp
along, after which no new stream was young enough. Here a signed frame is
judged by :func:`signature_verdict`, in this order, and nothing is recorded
unless it passes all of it:

1. the signature: the first 6 bytes of SHA-256(key + header + payload + CRC +
   link id + timestamp) must match (``bad_signature`` otherwise; a frame
   signed with another key is one of these);
2. its stream, the (link id, system, component) triple: a timestamp not above
   the stream's last accepted one is a ``replay``; the first frame of a stream
   unknown so far may be at most :data:`NEW_STREAM_WINDOW` behind our own
   timestamp (``stale_stream``, one minute, the protocol's rule);
3. its clock: at most :data:`MAX_AHEAD` in front of our time, the later of our
   signing timestamp and the wall clock (``too_far_ahead``).

Only then does the stream's timestamp become the frame's and our own signing
timestamp rise to it if it is behind. Unsigned frames refused are counted as
``unsigned``. The counts by reason are the dict ``mav.signing.rejections``
(keys :data:`REJECTION_REASONS`); pymavlink's counters keep their meaning:
``goodsig_count`` signed frames accepted, ``badsig_count`` signed frames
refused for any of the reasons above, ``reject_count`` frames dropped (refused
and not an allowed unsigned kind), ``unsigned_count`` frames let through
unsigned. A signed ``RADIO_STATUS`` that fails is counted under its reason and
still let through as unsigned.

Why one minute ahead: two machines whose clocks are set agree far better than
that, and a sender runs ahead of the wall clock only when it sends more than
100,000 messages a second, so no genuine peer is refused; a glitching or
hostile clock can then push any stream, and our own timestamp, at most one
minute per accepted frame, instead of years in one frame. The cost: a peer
whose clock is more than a minute ahead of ours is not heard at all (its
frames all count as ``too_far_ahead``), so a vehicle and a companion that sign
need clocks within a minute of each other.
"""

from __future__ import annotations

import hashlib
import hmac
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from companion.dialect import mavlink

__all__ = ["KEY_LENGTH", "MAX_AHEAD", "NEW_STREAM_WINDOW", "REJECTION_REASONS", "SignatureGuard",
           "load_key", "sign", "signature_verdict", "signing_time"]

KEY_LENGTH = 32  #: bytes
TICKS_PER_S = 100_000  #: signing timestamps count 10 us units
#: the first timestamp of a new stream may be this far behind ours (ticks; one minute)
NEW_STREAM_WINDOW = 60 * TICKS_PER_S
#: a timestamp further ahead of our time than this is refused (ticks; one minute, see module notes)
MAX_AHEAD = 60 * TICKS_PER_S
#: the keys of ``mav.signing.rejections``
REJECTION_REASONS = ("bad_signature", "replay", "stale_stream", "too_far_ahead", "unsigned")
_EPOCH_2015 = 1420070400  # unix time of 2015-01-01 00:00 UTC
_SIGNATURE = 6  # bytes of SHA-256 a frame carries
_BLOCK = 13  # link id, 6-byte timestamp, signature


def load_key(path: Path) -> bytes:
    """The 32-byte key in file ``path``; ValueError naming the file otherwise."""
    path = Path(path)
    try:
        key = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"signing key {path}: {exc.strerror or exc}") from exc
    if len(key) != KEY_LENGTH:
        raise ValueError(f"signing key {path}: must hold exactly {KEY_LENGTH} raw bytes, has {len(key)}")
    return key


def signing_time(unix: float | None = None) -> int:
    """The signing timestamp of wall-clock time ``unix`` (now by default): 10 us ticks since 2015."""
    now = time.time() if unix is None else unix
    return int((max(now, _EPOCH_2015) - _EPOCH_2015) * TICKS_PER_S)


def signature_verdict(key: bytes, frame: bytes | bytearray, last: int | None, ours: int,
                      now: int) -> str | None:
    """Why the signed MAVLink 2 ``frame`` is refused (one of :data:`REJECTION_REASONS`), or None.

    ``last``: the last timestamp accepted from the frame's stream (None: a new
    stream); ``ours``: our signing timestamp; ``now``: :func:`signing_time`.
    """
    digest = hashlib.sha256(key)
    digest.update(frame[:-_SIGNATURE])
    if not hmac.compare_digest(digest.digest()[:_SIGNATURE], bytes(frame[-_SIGNATURE:])):
        return "bad_signature"
    stamp = _timestamp(frame)
    if last is not None and stamp <= last:
        return "replay"
    if last is None and stamp + NEW_STREAM_WINDOW < ours:
        return "stale_stream"
    if stamp > max(ours, now) + MAX_AHEAD:
        return "too_far_ahead"
    return None


def _timestamp(frame: bytes | bytearray) -> int:
    return int.from_bytes(frame[1 - _BLOCK:-_SIGNATURE], "little")


class SignatureGuard:
    """The receive side of signing for one pymavlink ``MAVLink`` object's ``signing`` state.

    :meth:`check_signature` replaces the object's own (same arguments, True to
    accept) and :meth:`allow_unsigned` is its ``allow_unsigned_callback``;
    ``rejections`` counts refusals by reason (module notes). ``clock`` gives
    the wall-clock signing time.
    """

    def __init__(self, signing: Any, clock: Callable[[], int] = signing_time) -> None:
        self.signing = signing
        self.clock = clock
        self.rejections: dict[str, int] = dict.fromkeys(REJECTION_REASONS, 0)
        # pymavlink asks allow_unsigned about a signed frame just refused, too: not "unsigned"
        self._signed_refused = False

    def check_signature(self, frame: bytearray, system: int, component: int) -> bool:
        s = self.signing
        stream = (frame[-_BLOCK], system, component)  # pymavlink's key order
        reason = signature_verdict(s.secret_key, frame, s.stream_timestamps.get(stream),
                                   s.timestamp, self.clock())
        if reason is not None:
            self.rejections[reason] += 1
            self._signed_refused = True
            return False
        stamp = _timestamp(frame)
        s.stream_timestamps[stream] = stamp
        s.timestamp = max(s.timestamp, stamp)
        return True

    def allow_unsigned(self, mav: Any, msg_id: int) -> bool:
        allowed = msg_id == mavlink.MAVLINK_MSG_ID_RADIO_STATUS
        if self._signed_refused:
            self._signed_refused = False
        elif not allowed:
            self.rejections["unsigned"] += 1
        return allowed


def sign(mav: mavlink.MAVLink, key: bytes, link_id: int = 0) -> None:
    """Sign everything ``mav`` sends and accept only what passes the checks of the module notes."""
    if len(key) != KEY_LENGTH:
        raise ValueError(f"a signing key is {KEY_LENGTH} raw bytes, got {len(key)}")
    if not 0 <= link_id <= 255:
        raise ValueError(f"link id must be in 0..255, got {link_id}")
    s = mav.signing
    guard = SignatureGuard(s)
    s.secret_key = bytes(key)
    s.sign_outgoing = True
    s.allow_unsigned_callback = guard.allow_unsigned
    s.link_id = link_id
    s.timestamp = max(s.timestamp, signing_time())
    s.rejections = guard.rejections
    mav.check_signature = guard.check_signature
