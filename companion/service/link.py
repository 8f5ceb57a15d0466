"""The MAVLink link: a pymavlink connection from a URL, read and written without blocking the
event loop, reopened with backoff when it fails; MAVLink 2 frames decoded by one parser that
lives as long as the link (so that signing's per-stream history is never thrown away)."""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from pathlib import Path

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.service.signing import SigningClock, SigningParser, state_path

log = logging.getLogger("angleshift.link")


def open_connection(url: str, system_id: int, component_id: int):
    """A pymavlink connection for ``url``: udpin:/udpout:/tcp:/tcpin: as pymavlink spells
    them, or a serial device with its baud rate after a comma (``/dev/ttyAMA0,921600``)."""
    kwargs = {"source_system": system_id, "source_component": component_id}
    if url.startswith("/") and "," in url:
        device, baud = url.rsplit(",", 1)
        return mavutil.mavlink_connection(device, baud=int(baud), **kwargs)
    return mavutil.mavlink_connection(url, **kwargs)


def discard_buffered(parser: mav.MAVLink) -> None:
    """Drop the bytes a parser holds (a partial or broken frame), keeping everything else,
    signing's per-stream timestamps above all."""
    parser.buf = bytearray()
    parser.buf_index = 0
    parser.expected_length = mav.HEADER_LEN_V1 + 2
    parser.have_prefix_error = False


class Link:
    """One MAVLink link. ``on_message`` is called with each decoded message."""

    def __init__(
        self,
        url: str,
        system_id: int,
        component_id: int,
        on_message: Callable[[object], None],
        reconnect_max_s: float = 10.0,
    ) -> None:
        self.url = url
        self.codec = mav.MAVLink(None, system_id, component_id)
        self.system_id = system_id
        self.component_id = component_id
        self.on_message = on_message
        self.reconnect_max_s = reconnect_max_s
        self.conn = None
        self.parser = SigningParser()
        self.datagrams = url.startswith("udp")
        self.bad_frames = 0
        self.sent = 0
        self.received = 0
        self.connected = asyncio.Event()
        self.on_frame_out: Callable[[bytes], None] | None = None
        self.on_frame_in: Callable[[bytes], None] | None = None
        self.signing_clock: SigningClock | None = None
        self._failed = asyncio.Event()
        self._require_signed = False
        self.rejected_unsigned = 0

    def enable_signing(
        self,
        key: bytes,
        link_id: int = 0,
        require_signed: bool = False,
        state_file: str | Path | None = None,
    ) -> None:
        """Sign every message we send with ``key``; with ``require_signed``, refuse every
        message that arrives unsigned, wrongly signed or replayed (RADIO_STATUS, which radios
        send unsigned, excepted). Our timestamps are kept in ``state_file`` (None or "":
        $STATE_DIRECTORY/signing-timestamp, or not kept outside systemd)."""
        self._require_signed = require_signed
        self.signing_clock = SigningClock(state_path(state_file))
        self.codec.signing.secret_key = key
        self.codec.signing.link_id = link_id
        self.codec.signing.sign_outgoing = True
        self.codec.signing.timestamp = self.signing_clock.current()
        # The same parser as before: enabling signing must not forget anything either.
        self.parser.signing.secret_key = key
        self.parser.signing.allow_unsigned_callback = self._allow_unsigned
        self.parser.own_timestamp = self.signing_clock.current
        self.parser.on_verified = self.signing_clock.observe

    def _allow_unsigned(self, _mav, msg_id: int) -> bool:
        if not self._require_signed or msg_id == mav.MAVLINK_MSG_ID_RADIO_STATUS:
            return True
        self.rejected_unsigned += 1
        return False

    def send(self, msg) -> bool:
        """Encode and write one message; False if the link is down."""
        if self.conn is None:
            return False
        if self.signing_clock is not None:
            self.codec.signing.timestamp = self.signing_clock.next()
        buf = msg.pack(self.codec)
        self.codec.seq = (self.codec.seq + 1) % 256  # pack() leaves the sequence to the sender
        try:
            self.conn.write(buf)
        except OSError as exc:
            log.warning("event=link_write_failed url=%s error=%r", self.url, str(exc))
            self._failed.set()
            return False
        self.sent += 1
        if self.on_frame_out:
            self.on_frame_out(buf)
        return True

    def poll(self) -> None:
        """Read whatever is waiting now (used before judging the link silent)."""
        if self.conn is not None:
            self._readable()

    def _readable(self) -> None:
        for _ in range(64):
            try:
                data = self.conn.recv()
            except OSError as exc:
                log.warning("event=link_read_failed url=%s error=%r", self.url, str(exc))
                self._failed.set()
                return
            if not data:
                return
            msgs, broken = self._decode(bytes(data))
            # A datagram holds whole frames: what is left at its end is a broken frame, and it
            # must not be glued to the next datagram. Only the bytes go, never the parser.
            if broken or (self.datagrams and self.parser.buf_len() > 0):
                self.bad_frames += 1
                discard_buffered(self.parser)
            for m in msgs:
                name = m.get_type()
                if name == "BAD_DATA" or name.startswith("UNKNOWN_"):
                    self.bad_frames += 1
                    continue
                self.received += 1
                if self.on_frame_in:
                    self.on_frame_in(m.get_msgbuf())
                self.on_message(m)

    def _decode(self, data: bytes) -> tuple[list, bool]:
        """The messages in ``data`` and whether the parser raised on it (pymavlink raises
        more than MAVError on hostile bytes; the messages before the failure are kept)."""
        msgs = []
        try:
            m = self.parser.parse_char(data)
            while m is not None:
                msgs.append(m)
                m = self.parser.parse_char(b"")
        except Exception:
            return msgs, True
        return msgs, False

    async def run(self) -> None:
        """Keep the link open until cancelled, reopening it with backoff after a failure;
        on the way out, the last signing timestamp is saved."""
        try:
            await self._run()
        finally:
            if self.signing_clock is not None:
                self.signing_clock.save()

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        backoff = 0.5
        while True:
            try:
                self.conn = open_connection(self.url, self.system_id, self.component_id)
            except (OSError, ValueError) as exc:
                log.warning(
                    "event=link_open_failed url=%s error=%r retry_s=%.1f",
                    self.url,
                    str(exc),
                    backoff,
                )
                await asyncio.sleep(backoff)
                backoff = min(backoff * 2, self.reconnect_max_s)
                continue
            fd = self.conn.fd
            loop.add_reader(fd, self._readable)
            self._failed.clear()
            self.connected.set()
            log.info("event=link_up url=%s", self.url)
            backoff = 0.5
            try:
                await self._failed.wait()
            finally:
                loop.remove_reader(fd)
                self.connected.clear()
                with contextlib.suppress(Exception):
                    self.conn.close()
                self.conn = None
            log.warning("event=link_down url=%s retry_s=%.1f", self.url, backoff)
            await asyncio.sleep(backoff)
            backoff = min(backoff * 2, self.reconnect_max_s)
