"""The MAVLink link: a pymavlink connection from a URL, read and written without blocking the
event loop, reopened with backoff when it fails; MAVLink 2 frames decoded by one parser that
lives as long as the link (so that signing's per-stream history is never thrown away).

UDP is read and written on pymavlink's socket directly, because pymavlink's ``mavudp`` answers
every address that ever sent it a datagram (``udpin``) and accepts datagrams from anyone
(``udpout``). Here a ``udpin`` link answers only the autopilot it was locked onto
(``lock_to``), and a ``udpout`` link accepts only datagrams from the peer it sends to.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
import time
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.service.signing import SigningClock, SigningParser, state_path

log = logging.getLogger("angleshift.link")

MAX_READS_PER_WAKEUP = 16
"""Datagrams (or stream reads) taken per readable callback before control returns to the
event loop, so that a flood cannot starve the ticker and the supervisor."""
STREAM_READ_BYTES = 4096
"""Bytes asked for per read on a TCP or serial link."""
UDP_MAX_DATAGRAM = 65535
MAX_PEERS = 256
"""(system, component) source addresses remembered on a udpin link; beyond, the one heard
longest ago is forgotten (never the autopilot locked onto, which comes back with its next
message anyway)."""
REFUSAL_SAY_EVERY_S = 10.0
"""A kind of signing refusal is logged at most this often (and counted always)."""
INVALID_SIGNATURE = "Invalid signature"
"""pymavlink's reason for a frame refused by the signing check (counted in
``rejected_unsigned``, not in ``bad_frames``)."""

Address = tuple[str, int]


def open_connection(url: str, system_id: int, component_id: int):
    """A pymavlink connection for ``url``: udpin:/udpout:/tcp:/tcpin: as pymavlink spells
    them, or a serial device with its baud rate after a comma (``/dev/ttyAMA0,921600``)."""
    kwargs: dict = {"source_system": system_id, "source_component": component_id}
    if url.startswith("tcp:"):
        # One attempt: pymavlink's own retries print to stdout and sleep in the event loop;
        # the link's reopening with backoff is the retry.
        kwargs["retries"] = 0
    if url.startswith("/"):
        # A serial device, opened as one: mavlink_connection picks a reader by the path's
        # spelling (a regular file is read as a log, anything under a /bin/ directory is run
        # as a program).
        device, _, baud = url.partition(",")
        return mavutil.mavserial(device, baud=int(baud) if baud else 115200, **kwargs)
    return mavutil.mavlink_connection(url, **kwargs)


def transport(url: str) -> str:
    """How the link moves bytes for ``url``: "udpin" (listen; pymavlink's "udp:" too),
    "udpout" (send to one peer), "tcp" (client), or "pymavlink" (serial, tcpin, udpbcast:
    pymavlink's own reads and writes)."""
    if url.startswith(("udpin:", "udp:")):
        return "udpin"
    if url.startswith("udpout:"):
        return "udpout"
    if url.startswith("tcp:"):
        return "tcp"
    return "pymavlink"


def discard_buffered(parser: mav.MAVLink) -> None:
    """Drop the bytes a parser holds (a partial or broken frame), keeping everything else,
    signing's per-stream timestamps above all."""
    parser.buf = bytearray()
    parser.buf_index = 0
    parser.expected_length = mav.HEADER_LEN_V1 + 2
    parser.have_prefix_error = False


class Link:
    """One MAVLink link. Each readable callback reads at most ``max_reads`` datagrams (or
    stream reads) and hands over the messages decoded, in arrival order: to ``on_batch`` as
    one list if it is set, else one by one to ``on_message``."""

    def __init__(
        self,
        url: str,
        system_id: int,
        component_id: int,
        on_message: Callable[[object], None] | None,
        reconnect_max_s: float = 10.0,
        on_batch: Callable[[list], None] | None = None,
    ) -> None:
        self.url = url
        self.codec = mav.MAVLink(None, system_id, component_id)
        self.system_id = system_id
        self.component_id = component_id
        self.on_message = on_message
        self.on_batch = on_batch
        self.reconnect_max_s = reconnect_max_s
        self.max_reads = MAX_READS_PER_WAKEUP
        self.more_waiting = False
        """The last read stopped at ``max_reads`` datagrams: more may be waiting."""
        self.conn = None
        self.parser = SigningParser()
        self.transport = transport(url)
        self.datagrams = url.startswith("udp")
        self.bad_frames = 0
        """Corrupt frames, garbage, unknown messages and partial frames at a datagram's end."""
        self.sent = 0
        self.received = 0
        self.rejected_unsigned = 0
        """With require_signed: frames refused as unsigned, wrongly signed or replayed."""
        self.refused: dict[str, int] = {}
        """``rejected_unsigned`` by why: unsigned, wrong_key, replayed, stale_stream."""
        self._refusal_said: dict[str, float] = {}
        self._seen_refusals = (0, 0, 0)
        self.foreign_datagrams = 0
        """udpout: datagrams from an address other than the peer's, dropped unread."""
        self.unrouted = 0
        """udpin: messages not sent because no address may receive them (see ``lock_to``)."""
        self.connected = asyncio.Event()
        self.on_frame_out: Callable[[bytes], None] | None = None
        self.on_frame_in: Callable[[bytes], None] | None = None
        self.signing_clock: SigningClock | None = None
        self._failed = asyncio.Event()
        self._require_signed = False
        self._sock: socket.socket | None = None
        self._peer: Address | None = None
        self._heard: OrderedDict[tuple[int, int], Address] = OrderedDict()
        self._latest: Address | None = None
        self._locked: tuple[int, int] | None = None

    # ----- signing --------------------------------------------------------------------------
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
        self._say_refusal(msg_id)
        return False

    def _say_refusal(self, msg_id: int) -> None:
        """Count a refused frame by why (the parser's counters tell a signed frame's fault)
        and log it, at most once per REFUSAL_SAY_EVERY_S per why: someone may be attacking."""
        p = self.parser
        now = (p.bad_signatures, p.replays, p.stale_new_streams)
        moved = [new > old for new, old in zip(now, self._seen_refusals, strict=True)]
        self._seen_refusals = now
        why = next(
            (w for w, m in zip(("wrong_key", "replayed", "stale_stream"), moved, strict=True) if m),
            "unsigned",
        )
        self.refused[why] = self.refused.get(why, 0) + 1
        t = time.monotonic()
        if t - self._refusal_said.get(why, -REFUSAL_SAY_EVERY_S) < REFUSAL_SAY_EVERY_S:
            return
        self._refusal_said[why] = t
        name = mav.mavlink_map[msg_id].msgname if msg_id in mav.mavlink_map else str(msg_id)
        log.warning(
            "event=signing_refused url=%s why=%s msg=%s count=%d total=%d",
            self.url,
            why,
            name,
            self.refused[why],
            self.rejected_unsigned,
        )

    # ----- peers ----------------------------------------------------------------------------
    def lock_to(self, system_id: int, component_id: int) -> None:
        """From now on a udpin link sends only to the address (system_id, component_id) was
        last heard from: the autopilot the daemon locked onto. Without effect on other
        transports, whose peer is fixed."""
        self._locked = (system_id, component_id)

    def peer_address(self) -> Address | None:
        """Where the next message goes on a UDP link (None: nowhere yet)."""
        if self.transport == "udpout":
            return self._peer
        if self._locked is not None:
            return self._heard.get(self._locked)
        return self._latest

    def _remember(self, msg, addr: Address) -> None:
        ids = (msg.get_srcSystem(), msg.get_srcComponent())
        self._heard[ids] = addr
        self._heard.move_to_end(ids)
        while len(self._heard) > MAX_PEERS:
            oldest = next(iter(self._heard))
            if oldest == self._locked:
                self._heard.move_to_end(oldest)
                continue
            del self._heard[oldest]
        self._latest = addr

    def _destination(self, msg) -> Address | None:
        if self.transport != "udpin" or self._locked is not None:
            return self.peer_address()
        # Before the lock only our heartbeat goes out, to the latest sender of a valid frame:
        # enough for a router or autopilot that waits to hear a peer, and never a command
        # (or a copy per stranger) to an address nobody chose.
        if msg.get_msgId() == mav.MAVLINK_MSG_ID_HEARTBEAT:
            return self._latest
        return None

    # ----- writing --------------------------------------------------------------------------
    def send(self, msg) -> bool:
        """Encode and write one message; False if the link is down or nobody may receive it."""
        if self.conn is None:
            return False
        dest = None
        if self.transport in ("udpin", "udpout"):
            dest = self._destination(msg)
            if dest is None:
                self.unrouted += 1
                return False
        if self.signing_clock is not None:
            self.codec.signing.timestamp = self.signing_clock.next()
        buf = msg.pack(self.codec)
        self.codec.seq = (self.codec.seq + 1) % 256  # pack() leaves the sequence to the sender
        try:
            if dest is not None:
                self._sock.sendto(buf, dest)
            else:
                self.conn.write(buf)
        except BlockingIOError:
            return False  # the socket's buffer is full: this frame is lost, the link is not
        except OSError as exc:
            log.warning("event=link_write_failed url=%s error=%r", self.url, str(exc))
            self._failed.set()
            return False
        self.sent += 1
        if self.on_frame_out:
            self.on_frame_out(buf)
        return True

    # ----- reading --------------------------------------------------------------------------
    def poll(self) -> int:
        """Read whatever is waiting now, at most ``max_reads`` datagrams (used before judging
        the link silent); how many reads it took (``max_reads``: there may be more)."""
        if self.conn is None:
            return 0
        return self._readable()

    def _recv(self) -> tuple[bytes, Address | None] | None:
        """One datagram or stream read, with its source on UDP; None when nothing is waiting
        (or the link failed)."""
        try:
            if self.transport in ("udpin", "udpout"):
                return self._sock.recvfrom(UDP_MAX_DATAGRAM)
            if self.transport == "tcp":
                data = self._sock.recv(STREAM_READ_BYTES)
                if not data:
                    raise ConnectionResetError("connection closed by the peer")
                return data, None
            data = self.conn.recv(STREAM_READ_BYTES)
            return (bytes(data), None) if data else None
        except (BlockingIOError, InterruptedError):
            return None
        except ConnectionRefusedError:
            return None  # an ICMP "port unreachable" for an earlier datagram: nobody there yet
        except OSError as exc:
            log.warning("event=link_read_failed url=%s error=%r", self.url, str(exc))
            self._failed.set()
            return None

    def _readable(self) -> int:
        batch: list = []
        reads = 0
        for _ in range(self.max_reads):
            got = self._recv()
            if got is None:
                break
            reads += 1
            data, addr = got
            if self.transport == "udpout" and addr != self._peer:
                self.foreign_datagrams += 1  # counted against the budget: a flood cannot hold us
                continue
            self._parse(data, addr, batch)
        # Whether the read budget ran out with more perhaps waiting: a reader judging how
        # old its data is must not judge it before reading what has already arrived.
        self.more_waiting = reads >= self.max_reads
        if not batch:
            return reads
        if self.on_batch is not None:
            self.on_batch(batch)
        else:
            for m in batch:
                self.on_message(m)
        return reads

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

    def _parse(self, data: bytes, addr: Address | None, batch: list) -> None:
        msgs, broken = self._decode(data)
        # A datagram holds whole frames: what is left at its end is a broken frame, and it
        # must not be glued to the next datagram. Only the bytes go, never the parser.
        if broken or (self.datagrams and self.parser.buf_len() > 0):
            self.bad_frames += 1
            discard_buffered(self.parser)
        for m in msgs:
            name = m.get_type()
            if name == "BAD_DATA":
                if m.reason != INVALID_SIGNATURE:
                    self.bad_frames += 1
                continue
            if name.startswith("UNKNOWN_"):
                self.bad_frames += 1
                continue
            self.received += 1
            if addr is not None and self.transport == "udpin":
                self._remember(m, addr)
            if self.on_frame_in:
                self.on_frame_in(m.get_msgbuf())
            batch.append(m)

    # ----- life cycle -----------------------------------------------------------------------
    def _opened(self) -> None:
        """Take the socket of a UDP or TCP connection, and resolve a udpout peer once."""
        self._sock = getattr(self.conn, "port", None) if self.transport != "pymavlink" else None
        if self.transport == "udpout":
            host, port = self.conn.destination_addr
            self._peer = (socket.gethostbyname(host), int(port))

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
                self._opened()
            except (OSError, ValueError) as exc:
                if self.conn is not None:
                    with contextlib.suppress(Exception):
                        self.conn.close()
                    self.conn = None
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
                self._sock = None
            log.warning("event=link_down url=%s retry_s=%.1f", self.url, backoff)
            await asyncio.sleep(backoff)
            backoff = min(backoff * 2, self.reconnect_max_s)
