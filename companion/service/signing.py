"""MAVLink 2 signing: the key file, the check of incoming signatures, and the timestamps we sign
with.

pymavlink 2.4.50 records a frame's timestamp before it has checked the frame's signature, so
one frame signed with the wrong key can make every genuine frame after it look old (see
docs/signing.md). ``SigningParser`` checks the signature first and lets only a verified frame
move a stream's timestamp. ``SigningClock`` gives outgoing timestamps in MAVLink's units (10 µs
since 2015-01-01 00:00:00 UTC) that never repeat, not even across a crash: it writes a value
ahead to a state file and never signs beyond what is written.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import logging
import os
import stat
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mav

log = logging.getLogger("angleshift.signing")

MAVLINK_EPOCH_UNIX_S = 1_420_070_400
"""2015-01-01 00:00:00 UTC, the zero of MAVLink 2 signing timestamps, in Unix seconds."""
TICKS_PER_S = 100_000
"""Signing timestamps count 10 µs ticks."""
MAX_TIMESTAMP = (1 << 48) - 1
"""The timestamp field is 48 bits wide."""
NEW_STREAM_MAX_LAG_TICKS = 60 * TICKS_PER_S
"""A stream not seen before may start at most one minute behind our own timestamp (the
MAVLink 2 signing rules)."""
RESERVE_AHEAD_S = 20.0
"""How far ahead of the last timestamp used the state file is written: a crash then costs at
most this jump forward (well inside the one-minute window peers allow a new stream), and
the file is written about every RESERVE_AHEAD_S / 2 seconds while we sign."""
STATE_FILE_NAME = "signing-timestamp"
MAX_KEY_FILE_BYTES = 1024
"""A key is 64 hex digits or a passphrase; a larger file is not a key file."""
SIGNATURE_BLOCK_LEN = 13
"""link id (1 byte), timestamp (6), signature (6), at the end of a signed frame."""


# ----- the key file ---------------------------------------------------------------------------
class KeyFileError(ValueError):
    """A key file that is refused; the one-line message names ``signing.key_file``, the path,
    what is wrong and the fix."""


_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte MAVLink 2 signing key in ``path``: 64 hex digits, or a passphrase whose
    SHA-256 is the key (as MAVProxy's ``signing setup`` makes it). Refused (``KeyFileError``)
    unless it is a regular file, readable, at most MAX_KEY_FILE_BYTES bytes, and neither
    readable nor writable by group or others."""
    p = str(path)
    where = f"config: 'signing.key_file' = {p!r}"
    try:
        # O_NONBLOCK: opening a FIFO must not wait for a writer; the type is checked next.
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    except FileNotFoundError:
        raise KeyFileError(f"{where}: no such file") from None
    except OSError as exc:
        raise KeyFileError(
            f"{where}: cannot be read ({exc.strerror}): make it readable by the service's user "
            f"only (chown, then chmod 600 {p})"
        ) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = next((name for test, name in _KINDS if test(st.st_mode)), "not a regular file")
            raise KeyFileError(
                f"{where}: is {kind}, not a regular file: point it at the file holding the key"
            )
        if st.st_mode & 0o077:
            raise KeyFileError(
                f"{where}: is readable or writable by group or others "
                f"(mode {stat.S_IMODE(st.st_mode):04o}): chmod 600 {p}"
            )
        if st.st_size > MAX_KEY_FILE_BYTES:
            raise KeyFileError(
                f"{where}: is {st.st_size} bytes, more than a key needs "
                f"(at most {MAX_KEY_FILE_BYTES}): point it at the file holding the key"
            )
        raw = os.read(fd, MAX_KEY_FILE_BYTES + 1)
    except OSError as exc:
        raise KeyFileError(f"{where}: cannot be read ({exc.strerror})") from None
    finally:
        os.close(fd)
    try:
        text = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise KeyFileError(
            f"{where}: is not text: write 64 hex digits or a passphrase in it"
        ) from None
    if not text:
        raise KeyFileError(f"{where}: the file is empty: write 64 hex digits or a passphrase")
    with contextlib.suppress(ValueError):
        key = bytes.fromhex(text)
        if len(key) == 32:
            return key
    return hashlib.sha256(text.encode()).digest()


# ----- timestamps -----------------------------------------------------------------------------
def mavlink_timestamp(unix_s: float) -> int:
    """A Unix time (s) as a signing timestamp (10 µs ticks since 2015-01-01 UTC), clamped to
    the field's range (a board whose clock reads 1970 gives 0)."""
    ticks = int((unix_s - MAVLINK_EPOCH_UNIX_S) * TICKS_PER_S)
    return min(max(ticks, 0), MAX_TIMESTAMP)


def state_path(configured: str | Path | None) -> Path | None:
    """Where the last signing timestamp is kept: ``configured`` if given, else
    $STATE_DIRECTORY/signing-timestamp (systemd's ``StateDirectory=``), else None (not kept)."""
    if configured:
        return Path(configured)
    directory = os.environ.get("STATE_DIRECTORY", "")
    if directory:
        return Path(directory.split(":")[0]) / STATE_FILE_NAME
    return None


def read_state(path: Path) -> int | None:
    """The timestamp stored in ``path``, or None if there is none (or it is unreadable)."""
    try:
        text = path.read_text(encoding="ascii").strip()
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        log.warning("event=signing_state_unreadable path=%s error=%r", path, str(exc))
        return None
    if not text.isdigit() or int(text) > MAX_TIMESTAMP:
        log.warning("event=signing_state_unreadable path=%s error=%r", path, "not a timestamp")
        return None
    return int(text)


def write_state(path: Path, value: int) -> None:
    """Store ``value`` in ``path`` durably: a temporary file, fsync, rename, fsync of the
    directory, so that a power cut leaves the old value or the new one, never neither."""
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o600)
    try:
        os.write(fd, f"{value}\n".encode("ascii"))
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)
    dfd = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


class SigningClock:
    """The timestamps we sign with: strictly increasing, in MAVLink ticks, never behind the
    wall clock, and never reused after a restart or a crash.

    pymavlink signs with ``signing.timestamp`` and adds one per frame; it never reads a
    clock. The link sets ``signing.timestamp = clock.next()`` before each frame instead.
    With a state file, every timestamp handed out is at most the value written to the file
    (``reserved``); the next reservation (last + RESERVE_AHEAD_S) is written in a worker thread
    when half of the current one is used, so the event loop does not wait on an fsync.
    """

    def __init__(
        self,
        state_file: Path | None,
        wall_s: Callable[[], float] = time.time,
        reserve_ahead_s: float = RESERVE_AHEAD_S,
    ) -> None:
        self.state_file = state_file
        self._wall_s = wall_s
        self._ahead = int(reserve_ahead_s * TICKS_PER_S)
        stored = read_state(state_file) if state_file is not None else None
        self._last = stored if stored is not None else 0
        """The last timestamp handed out (or the stored one: the next is above it)."""
        self._reserved = stored if stored is not None else -1
        """The highest timestamp known to be in the state file."""
        self._pending: Future | None = None
        self._executor: ThreadPoolExecutor | None = None
        self._lock = threading.Lock()
        self.write_failures = 0
        if state_file is None:
            log.warning(
                "event=signing_timestamps_not_kept hint=%r",
                "set signing.state_file (or run under systemd with StateDirectory=) so that "
                "a restart cannot sign behind what the autopilot has seen",
            )

    def current(self) -> int:
        """Our own timestamp now (ticks): what a new incoming stream is compared with."""
        return max(mavlink_timestamp(self._wall_s()), self._last)

    def next(self) -> int:
        """The timestamp for the next frame (ticks): max(now, last + 1), reserved first."""
        ts = min(max(mavlink_timestamp(self._wall_s()), self._last + 1), MAX_TIMESTAMP)
        if self.state_file is not None:
            self._reserve_for(ts)
        self._last = ts
        return ts

    def observe(self, peer_ts: int) -> None:
        """A verified incoming frame's timestamp: we next sign above it (the signing rules)."""
        self._last = max(self._last, min(peer_ts, MAX_TIMESTAMP))

    def flush(self) -> None:
        """Wait for a reservation being written."""
        pending = self._pending
        if pending is not None:
            pending.result()
            self._pending = None

    def save(self) -> None:
        """At shutdown: write the last timestamp used (not the reservation), so that the next
        start does not jump ahead; the worker thread is stopped."""
        self.flush()
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None
        if self.state_file is not None and self._last > 0:
            self._write(self._last)
            self._reserved = self._last

    def _reserve_for(self, ts: int) -> None:
        if self._pending is not None and self._pending.done():
            self._pending = None
        if ts > self._reserved:
            # The reservation written in the background is late (or this is the first frame,
            # or a peer moved us ahead): write one now, before signing beyond the file.
            self.flush()
            if ts > self._reserved:
                self._write(ts + self._ahead)
        if ts > self._reserved - self._ahead // 2 and self._pending is None:
            if self._executor is None:
                self._executor = ThreadPoolExecutor(1, thread_name_prefix="signing-state")
            self._pending = self._executor.submit(self._write, ts + self._ahead)

    def _write(self, value: int) -> None:
        with self._lock:
            try:
                write_state(self.state_file, value)
            except OSError as exc:
                # Keep signing: the wall clock still moves the timestamps on; a restart after
                # a crash may then sign behind what a peer has seen, and is refused by it.
                self.write_failures += 1
                log.warning(
                    "event=signing_state_write_failed path=%s error=%r",
                    self.state_file,
                    str(exc),
                )
            self._reserved = max(self._reserved, value)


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
