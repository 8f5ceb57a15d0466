"""The link over real loopback sockets: one parser for the link's whole life, answers only for
the autopilot, a udpout link deaf to strangers, bounded reads handed over in batches, and
signed frames that hold."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import socket
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.service.config import CompanionConfig, load_config
from companion.service.link import MAX_PEERS, MAX_READS_PER_WAKEUP, Link, open_connection
from companion.service.signing import SigningParser, mavlink_timestamp

ROOT = Path(__file__).resolve().parents[1]
KEY = bytes(range(32))
WRONG_KEY = b"\x01" * 32
TIMEOUT_S = 20.0
"""How long a test waits for the loopback traffic it expects: a bound, not a measurement."""


def codec_for(system: int, component: int = 1, key: bytes | None = None) -> mav.MAVLink:
    codec = mav.MAVLink(None, system, component)
    if key is not None:
        codec.signing.secret_key = key
        codec.signing.sign_outgoing = True
    return codec


def heartbeat(codec: mav.MAVLink, custom_mode: int = 0, ts: int | None = None) -> bytes:
    if ts is not None:
        codec.signing.timestamp = ts
    return codec.heartbeat_encode(
        mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, custom_mode, 0
    ).pack(codec)


def setpoint(codec: mav.MAVLink):
    return codec.set_position_target_local_ned_encode(
        0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0x09C7, 0, 0, 0, 1.0, 2.0, 0, 0, 0, 0, 0, 0
    )


def udp_socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def drain_until(sock: socket.socket, n: int) -> list[bytes]:
    """At least ``n`` datagrams from ``sock`` (everything waiting), or what came by the bound."""
    deadline = time.monotonic() + TIMEOUT_S
    got: list[bytes] = []
    while len(got) < n and time.monotonic() < deadline:
        got += drain(sock)
    return got


def drain(sock: socket.socket) -> list[bytes]:
    got = []
    while True:
        try:
            got.append(sock.recv(65535))
        except BlockingIOError:
            return got


async def until(predicate, what: str) -> None:
    deadline = time.monotonic() + TIMEOUT_S
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.002)


@contextlib.asynccontextmanager
async def running(link: Link):
    task = asyncio.create_task(link.run())
    try:
        await asyncio.wait_for(link.connected.wait(), TIMEOUT_S)
        yield link
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


def udpin(got: list | None = None, **kw) -> Link:
    return Link("udpin:127.0.0.1:0", 1, 191, (got if got is not None else []).append, **kw)


def address(link: Link) -> tuple[str, int]:
    return link.conn.port.getsockname()


# ----- who is answered ---------------------------------------------------------------------
def test_the_default_and_example_connection_listen_on_loopback_only():
    assert CompanionConfig().connection.url == "udpin:127.0.0.1:14540"
    assert load_config(ROOT / "systemd/angleshift.yaml").connection.url == "udpin:127.0.0.1:14540"


async def test_udpin_sends_setpoints_only_to_the_autopilot_it_locked_onto():
    link = udpin()
    autopilot = udp_socket()
    strangers = [udp_socket() for _ in range(200)]
    try:
        async with running(link):
            to = address(link)
            autopilot.sendto(heartbeat(codec_for(1)), to)
            await until(lambda: link.received == 1, "the autopilot's heartbeat")
            # 200 other source ports speak after the autopilot: each is, in turn, the latest.
            for i, s in enumerate(strangers):
                s.sendto(heartbeat(codec_for(2 + i % 200, 190)), to)
                if i % 20 == 19:
                    await until(lambda i=i: link.received == i + 2, "the strangers' heartbeats")
            link.lock_to(1, 1)
            for _ in range(20):
                assert link.send(setpoint(link.codec))
            assert link.send(link.codec.heartbeat_encode(18, 8, 0, 0, 4))
            parser = mav.MAVLink(None, 0, 0)
            names: list[str] = []
            await until(
                lambda: (
                    names.extend(
                        m.get_type() for d in drain(autopilot) for m in parser.parse_buffer(d) or []
                    )
                    or len(names) >= 21
                ),
                "the setpoints at the autopilot",
            )
            assert names == ["SET_POSITION_TARGET_LOCAL_NED"] * 20 + ["HEARTBEAT"]
            # Loopback delivers in order: whatever went to a stranger is there by now.
            assert [len(drain(s)) for s in strangers] == [0] * 200
    finally:
        for s in [autopilot, *strangers]:
            s.close()


async def test_before_the_lock_only_heartbeats_go_and_only_to_the_latest_sender():
    link = udpin()
    first, latest = udp_socket(), udp_socket()
    try:
        async with running(link):
            assert not link.send(link.codec.heartbeat_encode(18, 8, 0, 0, 4))  # nobody yet
            first.sendto(heartbeat(codec_for(1)), address(link))
            latest.sendto(heartbeat(codec_for(255, 190)), address(link))
            await until(lambda: link.received == 2, "two heartbeats")
            assert not link.send(setpoint(link.codec))  # a command before the lock: nowhere
            assert link.send(link.codec.heartbeat_encode(18, 8, 0, 0, 4))
            assert len(drain_until(latest, 1)) == 1
            assert drain(first) == []
            assert link.unrouted == 2 and link.sent == 1
    finally:
        first.close()
        latest.close()


async def test_the_lock_follows_the_autopilot_to_its_latest_address():
    link = udpin()
    old, new, other = udp_socket(), udp_socket(), udp_socket()
    try:
        async with running(link):
            old.sendto(heartbeat(codec_for(1)), address(link))
            await until(lambda: link.received == 1, "the autopilot")
            link.lock_to(1, 1)
            new.sendto(heartbeat(codec_for(1)), address(link))  # it moved (a router restart)
            other.sendto(heartbeat(codec_for(1, 100)), address(link))  # another component
            await until(lambda: link.received == 3, "the moved autopilot")
            assert link.peer_address() == new.getsockname()
            assert link.send(setpoint(link.codec))
            await until(lambda: drain(new) != [], "the setpoint at the new address")
            assert drain(old) == [] and drain(other) == []
    finally:
        for s in (old, new, other):
            s.close()


async def test_many_source_ids_never_push_out_the_autopilot_locked_onto():
    link = udpin()
    autopilot, stranger = udp_socket(), udp_socket()
    try:
        async with running(link):
            autopilot.sendto(heartbeat(codec_for(1)), address(link))
            await until(lambda: link.received == 1, "the autopilot")
            link.lock_to(1, 1)
            n = MAX_PEERS + 100
            for i in range(n):
                stranger.sendto(heartbeat(codec_for(2 + i // 200, i % 200)), address(link))
                if i % 50 == 49:
                    await until(lambda i=i: link.received == i + 2, "the strangers")
            await until(lambda: link.received == n + 1, "the strangers")
            assert len(link._heard) <= MAX_PEERS
            assert link.send(setpoint(link.codec))
            assert len(drain_until(autopilot, 1)) == 1 and drain(stranger) == []
    finally:
        autopilot.close()
        stranger.close()


async def test_a_udpout_link_drops_a_strangers_datagrams():
    peer, stranger = udp_socket(), udp_socket()
    got: list = []
    link = Link(f"udpout:127.0.0.1:{peer.getsockname()[1]}", 1, 191, got.append)
    try:
        async with running(link):
            assert link.send(link.codec.heartbeat_encode(18, 8, 0, 0, 4))
            _, link_addr = await recvfrom(peer)
            for _ in range(5):
                stranger.sendto(heartbeat(codec_for(1)), link_addr)  # even claiming to be it
            peer.sendto(heartbeat(codec_for(1, 1, None), custom_mode=7), link_addr)
            await until(lambda: link.received == 1, "the peer's heartbeat")
            assert link.foreign_datagrams == 5
            assert [m.custom_mode for m in got] == [7]
    finally:
        peer.close()
        stranger.close()


async def recvfrom(sock: socket.socket) -> tuple[bytes, tuple[str, int]]:
    """The next datagram at ``sock`` and where it came from."""
    return await asyncio.wait_for(asyncio.get_running_loop().sock_recvfrom(sock, 65535), TIMEOUT_S)


# ----- reading -------------------------------------------------------------------------------
async def test_reads_are_bounded_per_wakeup_and_handed_over_in_batches_in_order():
    batches: list[list] = []
    link = Link("udpin:127.0.0.1:0", 1, 191, None, on_batch=batches.append)
    assert link.max_reads == MAX_READS_PER_WAKEUP
    peer = udp_socket()
    try:
        async with running(link):
            codec = codec_for(1)
            for i in range(150):  # no await between: they queue up in the socket
                peer.sendto(heartbeat(codec, custom_mode=i), address(link))
            await until(lambda: link.received == 150, "150 heartbeats")
            assert [m.custom_mode for b in batches for m in b] == list(range(150))
            assert max(len(b) for b in batches) <= MAX_READS_PER_WAKEUP
            assert len(batches) >= 3
    finally:
        peer.close()


async def test_a_read_that_stops_at_its_budget_says_more_may_be_waiting():
    seen: list[bool] = []

    def batch(_msgs: list) -> None:
        seen.append(link.more_waiting)  # as each batch is handed over

    link = Link("udpin:127.0.0.1:0", 1, 191, None, on_batch=batch)
    peer = udp_socket()
    try:
        async with running(link):
            codec = codec_for(1)
            for i in range(2 * MAX_READS_PER_WAKEUP + 3):  # queued: two full reads and a rest
                peer.sendto(heartbeat(codec, custom_mode=i), address(link))
            await until(lambda: link.received == 2 * MAX_READS_PER_WAKEUP + 3, "the heartbeats")
            assert seen[0] is True and seen[-1] is False, seen
    finally:
        peer.close()


async def test_without_on_batch_messages_go_one_by_one_and_recording_sees_them():
    got: list = []
    frames_in: list[bytes] = []
    frames_out: list[bytes] = []
    link = udpin(got)
    link.on_frame_in, link.on_frame_out = frames_in.append, frames_out.append
    peer = udp_socket()
    try:
        async with running(link):
            codec = codec_for(1)
            sent = [heartbeat(codec, custom_mode=i) for i in range(3)]
            for frame in sent:
                peer.sendto(frame, address(link))
            await until(lambda: len(got) == 3, "three heartbeats")
            assert [m.custom_mode for m in got] == [0, 1, 2]
            assert frames_in == sent
            link.lock_to(1, 1)
            assert link.send(setpoint(link.codec))
            assert frames_out == drain_until(peer, 1)
    finally:
        peer.close()


async def test_garbage_and_partial_frames_are_counted_and_the_parser_is_kept():
    got: list = []
    link = udpin(got)
    parser = link.parser
    peer = udp_socket()
    try:
        async with running(link):
            codec = codec_for(1)
            good = heartbeat(codec, custom_mode=1)
            peer.sendto(b"\xfd\x09garbage, not MAVLink at all", address(link))
            peer.sendto(good + heartbeat(codec, custom_mode=2)[:9], address(link))  # cut short
            peer.sendto(heartbeat(codec, custom_mode=3), address(link))
            await until(lambda: len(got) == 2, "the two whole frames")
            assert [m.custom_mode for m in got] == [1, 3]
            assert link.bad_frames >= 2 and link.parser is parser
    finally:
        peer.close()


async def test_a_tcp_peer_closing_takes_the_link_down_and_it_comes_back():
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(2)
    server.setblocking(False)
    loop = asyncio.get_running_loop()
    got: list = []
    link = Link(f"tcp:127.0.0.1:{server.getsockname()[1]}", 1, 191, got.append)
    link.reconnect_max_s = 0.5
    try:
        async with running(link):
            conn, _ = await loop.sock_accept(server)
            await loop.sock_sendall(conn, heartbeat(codec_for(1), custom_mode=1))
            await until(lambda: len(got) == 1, "a heartbeat over TCP")
            conn.close()
            await until(lambda: not link.connected.is_set(), "the link going down")
            conn, _ = await loop.sock_accept(server)
            await asyncio.wait_for(link.connected.wait(), TIMEOUT_S)
            await loop.sock_sendall(conn, heartbeat(codec_for(1), custom_mode=2))
            await until(lambda: len(got) == 2, "a heartbeat after the reconnect")
            conn.close()
    finally:
        server.close()


# ----- signing -------------------------------------------------------------------------------
@pytest.fixture
def signed_link(tmp_path):
    got: list = []
    link = udpin(got)
    link.enable_signing(KEY, 0, require_signed=True, state_file=tmp_path / "signing-timestamp")
    return link, got


async def test_an_old_genuine_frame_replayed_after_garbage_is_refused(signed_link):
    link, got = signed_link
    peer = udp_socket()
    try:
        async with running(link):
            codec = codec_for(1, key=KEY)
            base = link.signing_clock.current()
            frames = {i: heartbeat(codec, custom_mode=i, ts=base + i) for i in range(1, 7)}
            for i in (1, 2, 3):
                peer.sendto(frames[i], address(link))
            peer.sendto(b"\xfd\x30\x00\x00garbage", address(link))
            peer.sendto(frames[4] + frames[5][:12], address(link))  # a partial frame at the end
            peer.sendto(frames[2], address(link))  # an old genuine frame, replayed
            peer.sendto(frames[6], address(link))
            await until(lambda: [m.custom_mode for m in got][-1:] == [6], "the last frame")
            assert [m.custom_mode for m in got] == [1, 2, 3, 4, 6]
            assert link.parser.replays == 1 and link.rejected_unsigned == 1
            assert link.bad_frames == 2  # the garbage and the partial frame; not the replay
    finally:
        peer.close()


async def test_one_wrong_key_frame_with_a_high_timestamp_does_not_shut_the_autopilot_out(
    signed_link,
):
    link, got = signed_link
    peer, attacker = udp_socket(), udp_socket()
    try:
        async with running(link):
            codec = codec_for(1, key=KEY)
            base = link.signing_clock.current()
            peer.sendto(heartbeat(codec, custom_mode=0, ts=base), address(link))
            await until(lambda: len(got) == 1, "the first genuine frame")
            forged = heartbeat(codec_for(1, key=WRONG_KEY), ts=base + 10**10)
            attacker.sendto(forged, address(link))
            for i in range(1, 6):
                peer.sendto(heartbeat(codec, custom_mode=i, ts=base + i), address(link))
            await until(lambda: len(got) == 6, "the genuine frames after the forged one")
            assert [m.custom_mode for m in got] == [0, 1, 2, 3, 4, 5]
            assert link.parser.bad_signatures == 1 and link.rejected_unsigned == 1
            # The forged frame moved nothing: neither the stream nor what we sign with.
            assert link.parser.signing.stream_timestamps[(0, 1, 1)] == base + 5
            assert link.signing_clock.current() < base + 10**10
    finally:
        peer.close()
        attacker.close()


async def test_unsigned_frames_are_refused_and_counted_radio_status_excepted(signed_link):
    link, got = signed_link
    peer = udp_socket()
    try:
        async with running(link):
            plain = codec_for(1)
            peer.sendto(heartbeat(plain), address(link))
            peer.sendto(
                plain.radio_status_encode(200, 190, 100, 50, 40, 0, 0).pack(plain), address(link)
            )
            await until(lambda: len(got) == 1, "the radio status")
            assert [m.get_type() for m in got] == ["RADIO_STATUS"]
            assert link.rejected_unsigned == 1 and link.bad_frames == 0
    finally:
        peer.close()


async def test_refusals_are_counted_by_why_and_said_once_each(signed_link, caplog):
    link, got = signed_link
    peer = udp_socket()
    try:
        async with running(link):
            codec = codec_for(1, key=KEY)
            base = link.signing_clock.current()
            genuine = heartbeat(codec, custom_mode=1, ts=base + 1)
            peer.sendto(genuine, address(link))
            for _ in range(3):
                peer.sendto(heartbeat(codec_for(1)), address(link))  # unsigned
                peer.sendto(heartbeat(codec_for(1, key=WRONG_KEY), ts=base + 10**9), address(link))
                peer.sendto(genuine, address(link))  # replayed
            peer.sendto(heartbeat(codec, custom_mode=2, ts=base + 2), address(link))
            await until(lambda: len(got) == 2, "the genuine frames")
            assert link.refused == {"unsigned": 3, "wrong_key": 3, "replayed": 3}
            assert link.rejected_unsigned == 9
    finally:
        peer.close()
    said = [r.getMessage() for r in caplog.records if "signing_refused" in r.getMessage()]
    assert len(said) == 3  # one line per why, however many frames
    assert any("why=wrong_key msg=HEARTBEAT count=1" in line for line in said)


async def test_what_we_sign_carries_mavlink_time_increasing_and_a_sequence(tmp_path):
    peer = udp_socket()
    link = Link(f"udpout:127.0.0.1:{peer.getsockname()[1]}", 1, 191, None)
    link.enable_signing(KEY, 3, state_file=tmp_path / "signing-timestamp")
    try:
        async with running(link):
            before = mavlink_timestamp(time.time())
            for _ in range(5):
                assert link.send(link.codec.heartbeat_encode(18, 8, 0, 0, 4))
            frames = drain_until(peer, 5)
            after = mavlink_timestamp(time.time())
    finally:
        peer.close()
    stamps = [int.from_bytes(f[-12:-6], "little") for f in frames]
    assert all(a < b for a, b in itertools.pairwise(stamps))
    assert before <= stamps[0] and stamps[-1] <= after + 5
    check = SigningParser(own_timestamp=lambda: after)
    check.signing.secret_key = KEY
    msgs = [check.parse_buffer(f)[0] for f in frames]
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"] * 5
    assert [m.get_seq() for m in msgs] == [0, 1, 2, 3, 4]
    assert all(m.get_signed() and m.get_link_id() == 3 for m in msgs)
    # Stopping the link saved the last timestamp: a restart signs after it.
    assert int((tmp_path / "signing-timestamp").read_text()) == stamps[-1]


def test_a_device_path_is_opened_as_a_serial_port_never_run_or_read_as_a_log(tmp_path):
    # pymavlink's mavlink_connection runs a file under a bin/ directory as a program and
    # reads a regular file as a log: a mistyped device path must do neither.
    marker = tmp_path / "ran"
    program = tmp_path / "bin" / "autopilot"
    program.parent.mkdir()
    program.write_text(f"#!/bin/sh\ntouch {marker}\n")
    program.chmod(0o755)
    for url in (str(program), f"{program},57600"):
        with pytest.raises(Exception, match="port"):
            open_connection(url, 1, 191)
    assert not marker.exists()
