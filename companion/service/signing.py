"""MAVLink 2 signing: the check of incoming signatures.

pymavlink 2.4.50 records a frame's timestamp before it has checked the frame's signature, so
one frame signed with the wrong key can make every genuine frame after it look old (see
docs/signing.md). ``SigningParser`` checks the signature first and lets only a verified frame
move a stream's timestamp.
"""

from __future__ import annotations

import hashlib
import hmac
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mav

TICKS_PER_S = 100_000
"""Signing timestamps count 10 µs ticks."""
NEW_STREAM_MAX_LAG_TICKS = 60 * TICKS_PER_S
"""A stream not seen before may start at most one minute behind our own timestamp (the
MAVLink 2 signing rules)."""
SIGNATURE_BLOCK_LEN = 13
"""link id (1 byte), timestamp (6), signature (6), at the end of a signed frame."""


# ----- incoming signatures ---------------------------------------------------------------------
class SigningParser(mav.MAVLink):
    """pymavlink's MAVLink 2 parser (robust parsing on), with ``check_signature`` replaced:
    the signature is verified first, then the timestamp rules apply, and only then is the
    stream's timestamp stored. One parser is meant to serve a link for its whole life, so
    that the per-stream history (``signing.stream_timestamps``) is never lost.

    ``own_timestamp`` gives our own timestamp (ticks) for the new-stream rule;
    ``on_verified`` is told each verified frame's timestamp."""

    def __init__(
        self,
        own_timestamp: Callable[[], int] | None = None,
        on_verified: Callable[[int], None] | None = None,
    ) -> None:
        super().__init__(None, 0, 0)
        self.robust_parsing = True
        self.own_timestamp = own_timestamp or (lambda: self.signing.timestamp)
        self.on_verified = on_verified
        self.bad_signatures = 0
        """Frames whose signature is not that of our key."""
        self.replays = 0
        """Correctly signed frames not newer than the last one of their stream."""
        self.stale_new_streams = 0
        """Correctly signed first frames of a stream more than a minute behind our timestamp."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        """Whether a signed frame is ours and new (the name and arguments are pymavlink's)."""
        key = self.signing.secret_key
        if key is None or len(msgbuf) < SIGNATURE_BLOCK_LEN:
            return False
        expected = hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(expected, bytes(msgbuf[-6:])):
            self.bad_signatures += 1
            return False
        link_id = msgbuf[-13]
        timestamp = int.from_bytes(msgbuf[-12:-6], "little")
        stream = (link_id, srcSystem, srcComponent)
        last = self.signing.stream_timestamps.get(stream)
        if last is not None:
            if timestamp <= last:
                self.replays += 1
                return False
        elif timestamp + NEW_STREAM_MAX_LAG_TICKS < self.own_timestamp():
            self.stale_new_streams += 1
            return False
        self.signing.stream_timestamps[stream] = timestamp
        self.signing.timestamp = max(self.signing.timestamp, timestamp)
        if self.on_verified is not None:
            self.on_verified(timestamp)
        return True
