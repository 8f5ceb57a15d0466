"""The fault-injecting relay itself, over loopback sockets: what it forwards, drops, rewrites and
injects is what the fault tests say it does."""

from __future__ import annotations

import asyncio
import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from tests.relay import TO_DAEMON, TO_MOCK, Relay, decode, split_frames, stamp_of

KEY = bytes(range(32))
TIMEOUT_S = 10.0


def codec(system: int = 1, component: int = 1, key: bytes | None = None) -> mav.MAVLink:
    c = mav.MAVLink(None, system, component)
    if key is not None:
        c.signing.secret_key = key
        c.signing.sign_outgoing = True
        c.signing.timestamp = 1000
    return c


def attitude(c: mav.MAVLink, ms: int) -> bytes:
    return c.attitude_encode(ms, 0.1, 0.2, 0.3, 0, 0, 0).pack(c)


def heartbeat(c: mav.MAVLink) -> bytes:
    return c.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0, 0).pack(c)


class Peer:
    """A plain UDP socket on loopback: the mock's side or the daemon's."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def send(self, data: bytes, to) -> None:
        self.sock.sendto(data, to)

    async def recv(self, n: int = 1) -> list[bytes]:
        got: list[bytes] = []
        deadline = time.monotonic() + TIMEOUT_S
        while len(got) < n and time.monotonic() < deadline:
            try:
                got.append(self.sock.recv(65535))
            except BlockingIOError:
                await asyncio.sleep(0.001)
        return got

    async def quiet(self, seconds: float = 0.05) -> list[bytes]:
        """Whatever arrives within ``seconds``."""
        await asyncio.sleep(seconds)
        got = []
        while True:
            try:
                got.append(self.sock.recv(65535))
            except BlockingIOError:
                return got


@pytest.fixture
async def rig():
    mock, daemon, relay = Peer(), Peer(), Relay()
    vehicle = {"t": 0.0}
    to = await relay.start(mock.address, lambda: vehicle["t"])
    daemon.send(heartbeat(codec(1, 191)), to)  # the daemon speaks first, as a udpout link does
    assert len(await mock.recv()) == 1
    yield mock, daemon, relay, to, vehicle
    await relay.close()
    mock.sock.close()
    daemon.sock.close()


def test_frames_are_split_by_their_headers_and_broken_bytes_kept_whole():
    c1, c2 = codec(), codec(3, 1, KEY)
    v1 = mav.MAVLink(None, 7, 1)
    v1.robust_parsing = True
    old = v1.heartbeat_encode(1, 3, 0, 0, 0).pack(v1, force_mavlink1=True)
    data = attitude(c1, 1) + heartbeat(c2) + old + b"\xfd\x09garbage"
    frames = split_frames(data)
    assert [f.name for f in frames] == ["ATTITUDE", "HEARTBEAT", "HEARTBEAT", None]
    assert frames[1].signed and stamp_of(frames[1]) == 1000 and not frames[0].signed
    assert b"".join(f.data for f in frames) == data


async def test_both_ways_are_forwarded_and_injections_to_an_unheard_daemon_wait(rig):
    mock, daemon, relay, _, _ = rig
    mock.send(attitude(codec(), 5), relay.mock_peer)
    (got,) = await daemon.recv()
    assert decode(split_frames(got)[0]).time_boot_ms == 5
    late = Relay()
    try:
        to2 = await late.start(mock.address)
        first = late.inject(mav.MAVLink_heartbeat_message(1, 3, 0, 0, 0, 3), sysid=42)
        daemon.send(heartbeat(codec(1, 191)), to2)
        (got,) = await daemon.recv()
        assert got == first  # sent the moment the daemon was heard, before anything else
        assert decode(split_frames(got)[0]).get_srcSystem() == 42
    finally:
        await late.close()


async def test_drop_by_type_in_a_window_of_vehicle_time(rig):
    mock, daemon, relay, _, vehicle = rig
    relay.drop(TO_DAEMON, between_s=(10.0, 11.0), types="ATTITUDE")
    c = codec()
    for t, ms in ((9.9, 1), (10.5, 2), (11.0, 3)):
        vehicle["t"] = t
        mock.send(attitude(c, ms) + heartbeat(c), relay.mock_peer)
        await asyncio.sleep(0.01)
    got = [f for d in await daemon.quiet() for f in split_frames(d)]
    assert [(f.name, decode(f).time_boot_ms if f.name == "ATTITUDE" else None) for f in got] == [
        ("ATTITUDE", 1),
        ("HEARTBEAT", None),
        ("HEARTBEAT", None),  # the heartbeat of the same datagram went through
        ("ATTITUDE", 3),
        ("HEARTBEAT", None),
    ]


async def test_rewrite_repacks_with_a_valid_crc_and_keeps_the_header(rig):
    mock, daemon, relay, _, _ = rig
    rule = relay.rewrite("ATTITUDE", time_boot_ms=lambda ms: ms + 3_600_000, count=1)
    c = codec(1, 1)
    c.seq = 41
    mock.send(attitude(c, 500), relay.mock_peer)
    mock.send(attitude(c, 600), relay.mock_peer)
    got = await daemon.recv(2)
    strict = mav.MAVLink(None, 0, 0)  # a CRC error would raise here
    first, second = (strict.parse_buffer(g)[0] for g in got)
    assert first.time_boot_ms == 3_600_500 and second.time_boot_ms == 600
    assert (first.get_srcSystem(), first.get_srcComponent(), first.get_seq()) == (1, 1, 41)
    assert first.roll == pytest.approx(0.1) and rule.matched == 1


async def test_a_signed_frame_rewritten_with_the_key_still_verifies(rig):
    mock, daemon, relay, _, _ = rig
    relay.rewrite("ATTITUDE", yaw=1.5, key=KEY)
    mock.send(attitude(codec(1, 1, KEY), 7), relay.mock_peer)
    (got,) = await daemon.recv()
    check = mav.MAVLink(None, 0, 0)
    check.signing.secret_key = KEY
    msg = check.parse_buffer(got)[0]
    assert msg.yaw == pytest.approx(1.5) and check.signing.goodsig_count == 1
    assert stamp_of(split_frames(got)[0]) == 1000  # the frame's own timestamp kept


async def test_inject_signs_with_the_given_key_and_timestamp(rig):
    _, daemon, relay, _, _ = rig
    msg = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0, 4, 3)
    sent = relay.inject(msg, sysid=1, compid=1, key=b"\x01" * 32, timestamp=123_456_789)
    (got,) = await daemon.recv()
    assert got == sent and stamp_of(split_frames(got)[0]) == 123_456_789
    check = mav.MAVLink(None, 0, 0)
    check.signing.secret_key = KEY  # not the key it was signed with
    check.robust_parsing = True
    assert check.parse_buffer(got)[0].get_type() == "BAD_DATA"


async def test_corrupt_duplicate_reorder_and_delay(rig):
    mock, daemon, relay, _, _ = rig
    c = codec()
    up = relay.mock_peer
    relay.corrupt(TO_DAEMON, types="ATTITUDE", nbytes=3, count=1)
    mock.send(attitude(c, 1), up)
    (bad,) = await daemon.recv()
    parser = mav.MAVLink(None, 0, 0)
    parser.robust_parsing = True
    assert [m.get_type() for m in parser.parse_buffer(bad) or []] in ([], ["BAD_DATA"])
    relay.duplicate(TO_DAEMON, types="HEARTBEAT", copies=2, count=1)
    mock.send(heartbeat(c), up)
    assert len(split_frames(b"".join(await daemon.recv()))) == 3
    relay.reorder(TO_DAEMON, types="ATTITUDE", count=2)
    mock.send(attitude(c, 10), up)
    mock.send(attitude(c, 11), up)
    got = [decode(f).time_boot_ms for d in await daemon.recv() for f in split_frames(d)]
    assert got == [11, 10]
    relay.delay(TO_MOCK, 0.1, clock="wall", count=1)
    began = time.monotonic()
    daemon.send(heartbeat(codec(1, 191)), relay.address)
    assert len(await mock.recv()) == 1 and time.monotonic() - began >= 0.1
    mock.send(b"\x00\x01 not mavlink", up)  # unknown bytes pass as they are
    assert await daemon.recv() == [b"\x00\x01 not mavlink"]
