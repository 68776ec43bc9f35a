"""MAVLink 2 signing, one implementation for the pilot's link and the SITL's: the key (64
hex digits, or a passphrase hashed as MAVProxy's ``signing setup`` does), the signing
timestamp, and the signature check that verifies the hash before it trusts the timestamp.

pymavlink's own check records a frame's timestamp before it checks the hash, so one forged
frame with a far-future timestamp would make every real frame after it look like a replay;
``verify_signature`` is what both ends install instead.
"""

from __future__ import annotations

import contextlib
import hashlib
import threading

# MAVLink signing timestamps: units of 10 us since 2015-01-01 00:00 UTC.
SIGNING_EPOCH_S = 1420070400
# A new stream may start at most this far behind our timestamp (10 us units: one minute),
# as pymavlink's check allows.
_NEW_STREAM_SLACK = 6000 * 1000


def key_from_passphrase(passphrase: str) -> bytes:
    """32-byte signing key = SHA-256 of the passphrase (as MAVProxy's ``signing setup``)."""
    return hashlib.sha256(passphrase.encode()).digest()


def parse_signing_key(text: str) -> bytes:
    """64 hex digits are the raw 32-byte key; anything else is a passphrase (SHA-256).
    An empty (or all-blank) text is a ValueError."""
    t = text.strip()
    if len(t) == 64:
        try:
            return bytes.fromhex(t)
        except ValueError:
            pass
    if not t:
        raise ValueError("empty key")
    return key_from_passphrase(t)


def signing_timestamp(unix_s: float) -> int:
    """The signing timestamp for UNIX time ``unix_s`` (the initial outgoing one)."""
    return int((max(unix_s, SIGNING_EPOCH_S) - SIGNING_EPOCH_S) * 100_000)


def verify_signature(
    mav,  # a pymavlink MAVLink object with signing set up
    msgbuf: bytearray,
    src_system: int,
    src_component: int,
    timestamp_lock: threading.Lock | None = None,
) -> bool:
    """Whether the signed frame ``msgbuf`` from (``src_system``, ``src_component``) is
    genuine: the hash first, then the timestamp (no replay on its stream, a new stream not
    far in the past). Only a genuine frame advances ``mav.signing``'s timestamps.
    ``timestamp_lock`` guards our outgoing timestamp where sends on other threads advance
    it (the pilot's link); None where one thread does both (the SITL)."""
    h = hashlib.new("sha256")
    h.update(mav.signing.secret_key)
    h.update(msgbuf[:-6])
    if h.digest()[:6] != bytes(msgbuf[-6:]):
        return False
    tlow, thigh = mav.mav_sign_unpacker.unpack(msgbuf[-12:-6])
    timestamp = tlow + (thigh << 32)
    stream_key = (msgbuf[-13], src_system, src_component)
    last = mav.signing.stream_timestamps.get(stream_key)
    if last is not None and timestamp <= last:
        return False  # replay
    if last is None and timestamp + _NEW_STREAM_SLACK < mav.signing.timestamp:
        return False  # a new stream more than a minute in the past
    mav.signing.stream_timestamps[stream_key] = timestamp
    with timestamp_lock if timestamp_lock is not None else contextlib.nullcontext():
        mav.signing.timestamp = max(mav.signing.timestamp, timestamp)
    return True
