"""MAVLink 2 message signing: the key file, and arming one pymavlink encoder/decoder with it.

A key is 32 raw bytes (MAVLink's secret key; MAVProxy's ``signing setup
PASSPHRASE`` uses the SHA-256 of the passphrase, so ``printf %s PASSPHRASE |
sha256sum | xxd -r -p > key.bin`` gives the same key). Once a key is set:

* every message sent carries the 13-byte signature block (link id, 48-bit
  timestamp, SHA-256 signature), which needs MAVLink 2 (hence
  :mod:`companion.dialect` sets ``MAVLINK20``);
* every message received must be signed with the same key and a timestamp
  newer than the last from its stream; anything else becomes pymavlink's
  BAD_DATA and is dropped (counted in ``mav.signing.reject_count`` /
  ``badsig_count``). Unsigned ``RADIO_STATUS`` is accepted, as ArduPilot does,
  since telemetry radios inject it unsigned.

The timestamp starts from the wall clock (10 us units since 2015-01-01 UTC,
as the MAVLink signing spec requires, so a restarted sender is not mistaken
for a replay) and rises by one per message.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from companion.dialect import mavlink

__all__ = ["KEY_LENGTH", "load_key", "sign"]

KEY_LENGTH = 32  #: bytes
_EPOCH_2015 = 1420070400  # unix time of 2015-01-01 00:00 UTC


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


def _allow_unsigned(mav: Any, msg_id: int) -> bool:
    return msg_id == mavlink.MAVLINK_MSG_ID_RADIO_STATUS


def sign(mav: mavlink.MAVLink, key: bytes, link_id: int = 0) -> None:
    """Sign everything ``mav`` sends and reject what it decodes unsigned (see module notes)."""
    if len(key) != KEY_LENGTH:
        raise ValueError(f"a signing key is {KEY_LENGTH} raw bytes, got {len(key)}")
    if not 0 <= link_id <= 255:
        raise ValueError(f"link id must be in 0..255, got {link_id}")
    s = mav.signing
    s.secret_key = bytes(key)
    s.sign_outgoing = True
    s.allow_unsigned_callback = _allow_unsigned
    s.link_id = link_id
    s.timestamp = max(s.timestamp, int((max(time.time(), _EPOCH_2015) - _EPOCH_2015) * 100_000))
