"""A fault-injecting MAVLink relay for the tests: a UDP proxy on loopback between the mock
autopilot (its ``udpin`` link) and the daemon (``udpout`` to the relay).

    relay = Relay()
    host, port = await relay.start(mock.address, lambda: mock.t_s)  # udpout:host:port for
                                                                       # the daemon
    relay.drop(TO_DAEMON, between_s=(12, 13))  # a one-second gap of vehicle time
    relay.rewrite("ATTITUDE", time_boot_ms=lambda ms: ms + 3_600_000, count=1)
    relay.inject(heartbeat, sysid=42, compid=1)

Both directions are forwarded datagram by datagram. A datagram no active rule applies to goes
through untouched; otherwise it is split into MAVLink frames by their headers (no CRC check),
and each rule sees the frames of its direction and message types in its time window. A frame is
decoded with pymavlink only to be rewritten, and re-packed with the same system, component and
sequence (and signed, with a key) so that its CRC is right. Bytes that are not a whole frame
pass through as they are, unless a rule that applies to every type says otherwise.

Windows are in vehicle time (the ``vehicle_time`` callable, the mock's own clock) or in wall
time (``time.monotonic()`` since the relay started), per rule.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import random
import socket
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mav

TO_DAEMON = "to_daemon"
"""Frames from the mock (the autopilot's telemetry) on their way to the daemon."""
TO_MOCK = "to_mock"
"""Frames from the daemon (setpoints, commands) on their way to the mock."""
BOTH = "both"

Address = tuple[str, int]
Window = tuple[float, float]


# ----- frames ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Frame:
    """One MAVLink frame as bytes (or bytes that are no whole frame: ``msgid`` None)."""

    data: bytes
    msgid: int | None = None

    @property
    def name(self) -> str | None:
        """The message's type name, None for bytes that are not a known frame."""
        if self.msgid is None:
            return None
        cls = mav.mavlink_map.get(self.msgid)
        return cls.msgname if cls is not None else None

    @property
    def signed(self) -> bool:
        return self.data[0] == mav.PROTOCOL_MARKER_V2 and bool(self.data[2] & 1)


def split_frames(data: bytes) -> list[Frame]:
    """The frames of a datagram, by their headers (MAVLink 2 and 1); what is left that is not a
    whole frame comes last, as one opaque ``Frame``."""
    frames: list[Frame] = []
    i, n = 0, len(data)
    while i < n:
        magic = data[i]
        if magic == mav.PROTOCOL_MARKER_V2 and i + 10 <= n:
            size = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
            msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        elif magic == mav.PROTOCOL_MARKER_V1 and i + 6 <= n:
            size, msgid = 8 + data[i + 1], data[i + 5]
        else:
            break
        if i + size > n:
            break
        frames.append(Frame(bytes(data[i : i + size]), msgid))
        i += size
    if i < n:
        frames.append(Frame(bytes(data[i:])))
    return frames


def decode(frame: Frame):
    """The pymavlink message of a frame (its signature is not checked), or None."""
    parser = mav.MAVLink(None, 0, 0)
    parser.robust_parsing = True
    msgs = parser.parse_buffer(frame.data) or []
    ok = [m for m in msgs if m.get_type() != "BAD_DATA"]
    return ok[0] if ok else None


def pack(
    msg,
    sysid: int,
    compid: int,
    seq: int = 0,
    key: bytes | None = None,
    timestamp: int | None = None,
    link_id: int = 0,
) -> bytes:
    """``msg`` as a frame from (sysid, compid): signed with ``key`` at ``timestamp`` if given."""
    codec = mav.MAVLink(None, sysid, compid)
    codec.seq = seq % 256
    if key is not None:
        codec.signing.secret_key = key
        codec.signing.sign_outgoing = True
        codec.signing.link_id = link_id
        codec.signing.timestamp = timestamp if timestamp is not None else 1
    return msg.pack(codec)


# ----- rules -------------------------------------------------------------------------------
@dataclass
class Rule:
    """What to do to the frames of some directions and types, in a time window."""

    kind: str
    directions: frozenset[str]
    types: frozenset[str] | None = None
    """Message type names; None: every frame, broken bytes included."""
    between_s: Window | None = None
    clock: str = "vehicle"
    count: int | None = None
    """Apply to at most this many frames."""
    params: dict = field(default_factory=dict)
    matched: int = 0
    """Frames this rule was applied to."""

    def active(self, relay: Relay, direction: str) -> bool:
        if direction not in self.directions:
            return False
        if self.count is not None and self.matched >= self.count:
            return False
        if self.between_s is None:
            return True
        t = relay.now(self.clock)
        return self.between_s[0] <= t < self.between_s[1]

    def wants(self, frame: Frame) -> bool:
        return self.types is None or frame.name in self.types


def _directions(direction: str) -> frozenset[str]:
    if direction == BOTH:
        return frozenset({TO_DAEMON, TO_MOCK})
    if direction not in (TO_DAEMON, TO_MOCK):
        raise ValueError(f"direction {direction!r}: use TO_DAEMON, TO_MOCK or BOTH")
    return frozenset({direction})


def _types(types: str | Iterable[str] | None) -> frozenset[str] | None:
    if types is None:
        return None
    return frozenset({types} if isinstance(types, str) else types)


# ----- the relay ---------------------------------------------------------------------------
class _Side:
    """One bound non-blocking UDP socket, drained whole on every wakeup (asyncio's datagram
    transport reads one datagram per loop iteration, and a relay that lags adds latency)."""

    def __init__(self, host: str, on_datagram: Callable[[bytes, Address], None]) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, 0))
        self.sock.setblocking(False)
        self.on_datagram = on_datagram
        asyncio.get_running_loop().add_reader(self.sock.fileno(), self._readable)

    @property
    def address(self) -> Address:
        return self.sock.getsockname()[:2]

    def _readable(self) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue  # "port unreachable" while the mock restarts: that datagram is lost
            self.on_datagram(data, addr)

    def sendto(self, data: bytes, addr: Address) -> None:
        # A full buffer or a peer not there (yet) loses the datagram, as UDP does.
        with contextlib.suppress(OSError):
            self.sock.sendto(data, addr)

    def close(self) -> None:
        asyncio.get_running_loop().remove_reader(self.sock.fileno())
        self.sock.close()


class Relay:
    """A UDP proxy between the mock and the daemon, with fault hooks (``fly_live(via=...)``
    starts and closes it)."""

    def __init__(self, seed: int = 1) -> None:
        self.upstream: Address | None = None
        """Where the mock listens."""
        self.vehicle_time: Callable[[], float] | None = None
        self.rules: list[Rule] = []
        self.daemon: Address | None = None
        """Where the daemon speaks from (learnt from its first datagram)."""
        self.random = random.Random(seed)
        self.forwarded = {TO_DAEMON: 0, TO_MOCK: 0}
        """Datagrams sent on, per direction (injections included)."""
        self.injected = 0
        self.flooded = 0
        """Frames sent by ``flood``."""
        self.captured: dict[str, list[Frame]] = {}
        self._captures: list[
            tuple[frozenset[str], frozenset[str] | None, list[Frame], int | None]
        ] = []
        self._down: _Side | None = None
        self._up: _Side | None = None
        self._waiting: list[bytes] = []
        """Injections to the daemon before it was heard: sent first, as soon as it is."""
        self._held: dict[str, list[Frame]] = {TO_DAEMON: [], TO_MOCK: []}
        self._tasks: set[asyncio.Task] = set()
        self._seq = itertools.count()
        self._wall0 = time.monotonic()

    # ----- life cycle -----------------------------------------------------------------------
    async def start(
        self,
        upstream: Address,
        vehicle_time: Callable[[], float] | None = None,
        host: str = "127.0.0.1",
    ) -> Address:
        """Open both sockets toward the mock at ``upstream``; the address the daemon is to
        send to. ``vehicle_time`` reads the vehicle's clock (the mock's sim time)."""
        self.upstream = upstream
        self.vehicle_time = vehicle_time
        self._down = _Side(host, self._from_daemon)
        self._up = _Side(host, self._from_mock)
        self._wall0 = time.monotonic()
        return self.address

    @property
    def address(self) -> Address:
        """Where the daemon sends to."""
        return self._down.address

    @property
    def mock_peer(self) -> Address:
        """Where the mock hears the relay from (its peer)."""
        return self._up.address

    async def close(self) -> None:
        tasks = list(self._tasks)
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        for side in (self._down, self._up):
            if side is not None:
                side.close()
        self._down = self._up = None

    def now(self, clock: str = "vehicle") -> float:
        """Vehicle time (``vehicle_time()``), or wall seconds since the start."""
        if clock == "vehicle":
            if self.vehicle_time is None:
                raise ValueError("a vehicle-time window needs Relay(vehicle_time=...)")
            return self.vehicle_time()
        return time.monotonic() - self._wall0

    # ----- the hooks ------------------------------------------------------------------------
    def _rule(self, kind: str, direction: str, types, between_s, clock, count, **params) -> Rule:
        rule = Rule(kind, _directions(direction), _types(types), between_s, clock, count, params)
        self.rules.append(rule)
        return rule

    def drop(
        self,
        direction: str = BOTH,
        between_s: Window | None = None,
        types: str | Iterable[str] | None = None,
        clock: str = "vehicle",
        count: int | None = None,
    ) -> Rule:
        """Lose the frames (every frame, or those of ``types``) in the window."""
        return self._rule("drop", direction, types, between_s, clock, count)

    def delay(
        self,
        direction: str,
        seconds: float,
        between_s: Window | None = None,
        types: str | Iterable[str] | None = None,
        clock: str = "vehicle",
        count: int | None = None,
    ) -> Rule:
        """Hold the frames for ``seconds`` (of the rule's clock), then send them on."""
        return self._rule("delay", direction, types, between_s, clock, count, seconds=seconds)

    def duplicate(
        self,
        direction: str,
        between_s: Window | None = None,
        types: str | Iterable[str] | None = None,
        copies: int = 1,
        clock: str = "vehicle",
        count: int | None = None,
    ) -> Rule:
        """Send the frames ``copies`` more times, at once."""
        return self._rule("duplicate", direction, types, between_s, clock, count, copies=copies)

    def reorder(
        self,
        direction: str,
        between_s: Window | None = None,
        types: str | Iterable[str] | None = None,
        clock: str = "vehicle",
        count: int | None = None,
    ) -> Rule:
        """Swap each frame with the next one of the rule (the first is held until then)."""
        return self._rule("reorder", direction, types, between_s, clock, count)

    def corrupt(
        self,
        direction: str,
        between_s: Window | None = None,
        types: str | Iterable[str] | None = None,
        nbytes: int = 1,
        clock: str = "vehicle",
        count: int | None = None,
    ) -> Rule:
        """Flip ``nbytes`` random bytes of each frame (past its magic byte)."""
        return self._rule("corrupt", direction, types, between_s, clock, count, nbytes=nbytes)

    def rewrite(
        self,
        types: str | Iterable[str],
        direction: str = TO_DAEMON,
        between_s: Window | None = None,
        clock: str = "vehicle",
        count: int | None = None,
        key: bytes | None = None,
        **fields,
    ) -> Rule:
        """Set fields of the frames (a value, or a function of the old value) and re-pack
        them (signed with ``key`` if given, the frame's own timestamp kept)."""
        return self._rule(
            "rewrite", direction, types, between_s, clock, count, fields=fields, key=key
        )

    def capture(
        self,
        direction: str = TO_DAEMON,
        types: str | Iterable[str] | None = None,
        limit: int | None = None,
    ) -> list[Frame]:
        """A list that receives every frame forwarded in ``direction`` (of ``types``), the
        first ``limit`` of them if given."""
        got: list[Frame] = []
        self._captures.append((_directions(direction), _types(types), got, limit))
        return got

    def inject(
        self,
        msg,
        sysid: int = 1,
        compid: int = mav.MAV_COMP_ID_AUTOPILOT1,
        to: str = TO_DAEMON,
        key: bytes | None = None,
        timestamp: int | None = None,
        link_id: int = 0,
    ) -> bytes:
        """Send ``msg`` as if from (sysid, compid), signed with ``key`` at ``timestamp`` if
        given; to the daemon before it is heard, it waits and goes first."""
        data = pack(msg, sysid, compid, next(self._seq), key, timestamp, link_id)
        self.send_raw(data, to)
        return data

    def send_raw(self, data: bytes, to: str = TO_DAEMON) -> None:
        """Send bytes as one datagram (garbage, a replayed frame, several frames at once)."""
        self.injected += 1
        if to == TO_DAEMON and self.daemon is None:
            self._waiting.append(bytes(data))
            return
        self._send(bytes(data), to)

    def flood(
        self,
        frames: list[bytes],
        per_wall_s: float,
        per_datagram: int = 20,
        burst_s: float = 0.1,
        to: str = TO_DAEMON,
        between_s: Window | None = None,
        clock: str = "vehicle",
    ) -> asyncio.Task:
        """Send ``frames`` round and round, ``per_wall_s`` frames a wall second: a burst every
        ``burst_s`` wall seconds, in datagrams of ``per_datagram`` frames (as a router batches
        them), while the window lasts (or until the relay closes)."""
        return self._task(
            self._flood(frames, per_wall_s, per_datagram, burst_s, to, between_s, clock)
        )

    def every(
        self, period_s: float, action: Callable[[], object], clock: str = "vehicle"
    ) -> asyncio.Task:
        """Call ``action()`` every ``period_s`` of the clock (an injection repeated)."""
        return self._task(self._every(period_s, action, clock))

    def _task(self, coro) -> asyncio.Task:
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    async def _flood(self, frames, per_wall_s, per_datagram, burst_s, to, between_s, clock) -> None:
        pool = itertools.cycle(frames)
        per_burst = max(round(per_wall_s * burst_s / per_datagram), 1)
        while True:
            t = self.now(clock)
            if between_s is not None and t >= between_s[1]:
                return
            if between_s is None or t >= between_s[0]:
                for _ in range(per_burst):
                    self.send_raw(b"".join(next(pool) for _ in range(per_datagram)), to)
                self.flooded += per_burst * per_datagram
            await asyncio.sleep(burst_s)

    async def _every(self, period_s: float, action, clock: str) -> None:
        due = self.now(clock)
        while True:
            if self.now(clock) >= due:
                action()
                due += period_s
            await asyncio.sleep(0.002)

    # ----- forwarding -----------------------------------------------------------------------
    def _from_daemon(self, data: bytes, addr: Address) -> None:
        first = self.daemon is None
        self.daemon = addr
        if first:
            for waiting in self._waiting:
                self._send(waiting, TO_DAEMON)
            self._waiting.clear()
        self._relay(data, TO_MOCK)

    def _from_mock(self, data: bytes, addr: Address) -> None:
        if addr != self.upstream:
            return
        self._relay(data, TO_DAEMON)

    def _send(self, data: bytes, to: str) -> None:
        if self._up is None:
            return  # closed
        if to == TO_MOCK:
            self._up.sendto(data, self.upstream)
        elif self.daemon is not None:
            self._down.sendto(data, self.daemon)
        else:
            return
        self.forwarded[to] += 1

    def _relay(self, data: bytes, direction: str) -> None:
        rules = [r for r in self.rules if r.active(self, direction)]
        if not rules and not self._captures:
            self._send(data, direction)
            return
        out: list[Frame] = []
        for frame in split_frames(data):
            out += self._apply(frame, rules, direction)
        for directions, types, got, limit in self._captures:
            if direction in directions and (limit is None or len(got) < limit):
                got += [f for f in out if types is None or f.name in types][
                    : None if limit is None else limit - len(got)
                ]
        self._captures = [c for c in self._captures if c[3] is None or len(c[2]) < c[3]]
        if out:
            self._send(b"".join(f.data for f in out), direction)

    def _apply(self, frame: Frame, rules: list[Rule], direction: str) -> list[Frame]:
        frames = [frame]
        for rule in rules:
            if rule.count is not None and rule.matched >= rule.count:
                continue
            kept: list[Frame] = []
            for f in frames:
                if not rule.wants(f):
                    kept.append(f)
                    continue
                rule.matched += 1
                kept += self._one(rule, f, direction)
            frames = kept
        return frames

    def _one(self, rule: Rule, f: Frame, direction: str) -> list[Frame]:
        kind, p = rule.kind, rule.params
        if kind == "drop":
            return []
        if kind == "duplicate":
            return [f] * (1 + p["copies"])
        if kind == "corrupt":
            data = bytearray(f.data)
            for _ in range(p["nbytes"]):
                if len(data) > 1:
                    i = self.random.randrange(1, len(data))
                    data[i] ^= self.random.randrange(1, 256)
            return [Frame(bytes(data), f.msgid)]
        if kind == "rewrite":
            return [self._rewritten(f, p["fields"], p["key"])]
        if kind == "delay":
            self._task(self._later(f, direction, rule))
            return []
        if kind == "reorder":
            held = self._held[direction]
            if not held:
                held.append(f)
                return []
            return [f, held.pop()]
        raise ValueError(kind)

    def _rewritten(self, f: Frame, fields: dict, key: bytes | None) -> Frame:
        msg = decode(f)
        if msg is None:
            return f
        for name, value in fields.items():
            setattr(msg, name, value(getattr(msg, name)) if callable(value) else value)
        timestamp = None
        if f.signed:
            timestamp = int.from_bytes(f.data[-12:-6], "little")
        data = pack(
            msg,
            msg.get_srcSystem(),
            msg.get_srcComponent(),
            msg.get_seq(),
            key if f.signed or key is not None else None,
            timestamp,
            f.data[-13] if f.signed else 0,
        )
        return Frame(data, f.msgid)

    async def _later(self, f: Frame, direction: str, rule: Rule) -> None:
        due = self.now(rule.clock) + rule.params["seconds"]
        while self.now(rule.clock) < due:
            await asyncio.sleep(0.001)
        self._send(f.data, direction)


def stamp_of(frame: Frame) -> int | None:
    """The signing timestamp of a signed frame, or None."""
    return int.from_bytes(frame.data[-12:-6], "little") if frame.signed else None
