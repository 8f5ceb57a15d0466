"""MAVLink 2 signing: a signature counts before its timestamp does, our own timestamps are in
MAVLink's units and never repeat across restarts, and a key file that is not private is
refused in one line."""

from __future__ import annotations

import hashlib
import logging
import os
import stat
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.service import signing
from companion.service.config import CompanionConfig, ConfigError, config_from_dict
from companion.service.signing import (
    NEW_STREAM_MAX_LAG_TICKS,
    TICKS_PER_S,
    KeyFileError,
    SigningClock,
    SigningParser,
    load_signing_key,
    mavlink_timestamp,
    read_state,
    state_path,
)

KEY = bytes(range(32))
WRONG_KEY = b"\x01" * 32
NOW = 3_000_000_000_000
"""Our own timestamp in these tests (ticks: early 2024)."""


def signed(ts: int, key: bytes = KEY, system: int = 1, component: int = 1, link_id: int = 0):
    """A HEARTBEAT frame signed with ``key`` at timestamp ``ts``."""
    codec = mav.MAVLink(None, system, component)
    codec.signing.secret_key = key
    codec.signing.link_id = link_id
    codec.signing.sign_outgoing = True
    codec.signing.timestamp = ts
    msg = codec.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0, 0)
    return msg.pack(codec)


def unsigned(msg_name: str = "heartbeat", system: int = 1) -> bytes:
    codec = mav.MAVLink(None, system, 1)
    if msg_name == "radio_status":
        msg = codec.radio_status_encode(200, 190, 100, 50, 40, 0, 0)
    else:
        msg = codec.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0, 0)
    return msg.pack(codec)


def required(parser: mav.MAVLink) -> mav.MAVLink:
    """``parser`` with our key and every unsigned or wrongly signed frame refused."""
    parser.robust_parsing = True
    parser.signing.secret_key = KEY
    parser.signing.allow_unsigned_callback = lambda _m, msg_id: (
        msg_id == mav.MAVLINK_MSG_ID_RADIO_STATUS
    )
    return parser


def ours() -> SigningParser:
    return required(SigningParser(own_timestamp=lambda: NOW))


def accepted(parser: mav.MAVLink, frame: bytes) -> bool:
    names = [m.get_type() for m in parser.parse_buffer(frame) or []]
    return names in (["HEARTBEAT"], ["RADIO_STATUS"])


# ----- incoming signatures ---------------------------------------------------------------------
def test_one_wrong_key_frame_with_a_high_timestamp_denies_nothing():
    p = ours()
    assert accepted(p, signed(NOW))
    assert not accepted(p, signed(NOW + 10**9, key=WRONG_KEY))
    assert all(accepted(p, signed(NOW + i)) for i in range(1, 6))
    assert p.bad_signatures == 1 and p.signing.stream_timestamps[(0, 1, 1)] == NOW + 5


def test_a_wrong_key_frame_on_a_new_stream_does_not_poison_it():
    p = ours()
    assert not accepted(p, signed(NOW + 10**9, key=WRONG_KEY, system=2))
    assert (0, 2, 1) not in p.signing.stream_timestamps
    assert accepted(p, signed(NOW, system=2)) and accepted(p, signed(NOW + 1, system=2))


def test_plain_pymavlink_is_denied_by_one_wrong_key_frame():
    """What docs/signing.md reports upstream (pymavlink 2.4.50): the timestamp of a frame is
    stored before its signature is checked."""
    p = required(mav.MAVLink(None, 0, 0))
    assert accepted(p, signed(NOW))
    assert not accepted(p, signed(NOW + 10**9, key=WRONG_KEY))
    genuine = [accepted(p, signed(NOW + i)) for i in range(1, 6)]
    assert genuine == [False] * 5, "pymavlink now checks the signature first: see docs/signing.md"


def test_a_replayed_or_older_frame_is_refused():
    p = ours()
    frame = signed(NOW + 1)
    assert accepted(p, frame)
    assert not accepted(p, frame)
    assert not accepted(p, signed(NOW))
    assert p.replays == 2
    assert accepted(p, signed(NOW + 2))


def test_a_new_stream_may_start_at_most_a_minute_behind_our_timestamp():
    p = ours()
    assert NEW_STREAM_MAX_LAG_TICKS == 60 * TICKS_PER_S
    assert not accepted(p, signed(NOW - NEW_STREAM_MAX_LAG_TICKS - 1, system=3))
    assert p.stale_new_streams == 1 and (0, 3, 1) not in p.signing.stream_timestamps
    assert accepted(p, signed(NOW - NEW_STREAM_MAX_LAG_TICKS, system=3))


def test_streams_are_told_apart_by_link_id_system_and_component():
    p = ours()
    assert accepted(p, signed(NOW + 100))
    assert accepted(p, signed(NOW + 50, link_id=1))
    assert accepted(p, signed(NOW + 50, component=2))
    assert accepted(p, signed(NOW + 50, system=2))
    assert not accepted(p, signed(NOW + 50))


def test_unsigned_frames_are_refused_when_required_except_radio_status():
    p = ours()
    assert not accepted(p, unsigned())
    assert accepted(p, unsigned("radio_status"))


def test_verified_timestamps_are_told_and_wrong_ones_are_not():
    seen = []
    p = required(SigningParser(own_timestamp=lambda: NOW, on_verified=seen.append))
    accepted(p, signed(NOW + 7))
    accepted(p, signed(NOW + 10**9, key=WRONG_KEY))
    accepted(p, signed(NOW + 7))
    assert seen == [NOW + 7]


# ----- our timestamps ---------------------------------------------------------------------------
def test_timestamps_are_10_microsecond_ticks_since_2015():
    assert mavlink_timestamp(1_420_070_400.0) == 0
    assert mavlink_timestamp(1_420_070_401.5) == 150_000
    assert mavlink_timestamp(1_704_067_200.0) == 28_399_680_000_000  # 2024-01-01 UTC
    assert mavlink_timestamp(0.0) == 0  # a board whose clock still reads 1970


class Wall:
    """A wall clock the test moves (Unix seconds)."""

    def __init__(self, t: float = 1_704_067_200.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def test_timestamps_start_after_the_stored_one_or_at_now(tmp_path):
    state = tmp_path / "signing-timestamp"
    wall = Wall()
    now = mavlink_timestamp(wall.t)
    state.write_text(f"{now + 5_000}\n")
    assert SigningClock(state, wall).next() == now + 5_001  # the clock was set back
    state.write_text(f"{now - 5_000}\n")
    c = SigningClock(state, wall)
    assert c.next() == now and c.next() == now + 1  # strictly increasing within a tick


def test_every_timestamp_handed_out_is_covered_by_the_state_file(tmp_path, monkeypatch):
    state = tmp_path / "signing-timestamp"
    writes = []
    real_write = signing.write_state
    monkeypatch.setattr(signing, "write_state", lambda p, v: (writes.append(v), real_write(p, v)))
    wall = Wall()
    clock = SigningClock(state, wall, reserve_ahead_s=10.0)
    last = 0
    for _ in range(4000):  # 200 s at 20 frames a second
        wall.t += 0.05
        ts = clock.next()
        assert ts > last
        assert read_state(state) >= ts  # never beyond what is on disk
        last = ts
    clock.flush()
    assert 15 <= len(writes) <= 45  # about one write per 5 s, not one per frame
    # A crash now, and a restart on a board whose clock went back an hour:
    restarted = SigningClock(state, Wall(wall.t - 3600.0))
    assert restarted.next() > last


def test_shutdown_saves_the_last_timestamp_so_a_restart_does_not_jump(tmp_path):
    state = tmp_path / "signing-timestamp"
    wall = Wall()
    clock = SigningClock(state, wall)
    for _ in range(10):
        last = clock.next()
    assert read_state(state) > last  # the reservation ahead
    clock.save()
    assert read_state(state) == last
    assert SigningClock(state, wall).next() == last + 1
    assert stat.S_IMODE(state.stat().st_mode) == 0o600


def test_a_peer_timestamp_ahead_of_ours_moves_ours_on(tmp_path):
    wall = Wall()
    clock = SigningClock(tmp_path / "s", wall)
    peer = mavlink_timestamp(wall.t) + 30 * TICKS_PER_S
    clock.observe(peer)
    assert clock.next() == peer + 1
    assert read_state(tmp_path / "s") > peer


def test_an_unwritable_state_file_is_logged_and_signing_goes_on(tmp_path, caplog):
    caplog.set_level(logging.WARNING, "angleshift.signing")
    clock = SigningClock(tmp_path / "missing-dir" / "s", Wall())
    a, b = clock.next(), clock.next()
    clock.flush()
    assert b == a + 1 and clock.write_failures >= 1
    assert "event=signing_state_write_failed" in caplog.text


def test_a_corrupt_state_file_is_logged_and_the_wall_clock_used(tmp_path, caplog):
    caplog.set_level(logging.WARNING, "angleshift.signing")
    state = tmp_path / "s"
    state.write_text("garbage\n")
    wall = Wall()
    assert SigningClock(state, wall).next() == mavlink_timestamp(wall.t)
    assert "event=signing_state_unreadable" in caplog.text


def test_the_state_file_is_the_configured_one_or_in_the_state_directory(monkeypatch, tmp_path):
    monkeypatch.setenv("STATE_DIRECTORY", f"{tmp_path}/a:{tmp_path}/b")
    assert state_path("/x/y") == Path("/x/y")
    assert state_path("") == tmp_path / "a" / "signing-timestamp"
    monkeypatch.delenv("STATE_DIRECTORY")
    assert state_path(None) is None


def test_the_state_file_is_a_configuration_key(tmp_path):
    cfg = config_from_dict({"signing": {"state_file": str(tmp_path / "ts")}})
    assert cfg.signing.state_file == str(tmp_path / "ts")
    assert CompanionConfig().signing.state_file == ""
    with pytest.raises(ConfigError, match=r"'signing.state_file' = .*: its directory does not"):
        config_from_dict({"signing": {"state_file": str(tmp_path / "no" / "ts")}})


# ----- the key file -----------------------------------------------------------------------------
def key_file(tmp_path: Path, text: str = KEY.hex(), mode: int = 0o600) -> Path:
    p = tmp_path / "signing.key"
    p.write_text(text)
    p.chmod(mode)
    return p


def test_a_private_key_file_gives_the_key_in_either_format(tmp_path):
    assert load_signing_key(key_file(tmp_path)) == KEY
    assert load_signing_key(key_file(tmp_path, "correct horse\n", 0o400)) == (
        hashlib.sha256(b"correct horse").digest()
    )


def refusal(path) -> str:
    with pytest.raises(KeyFileError) as err:
        load_signing_key(path)
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(f"config: 'signing.key_file' = '{path}': ")
    return message


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o620, 0o602, 0o660])
def test_a_key_file_open_to_group_or_others_is_refused(tmp_path, mode):
    p = key_file(tmp_path, mode=mode)
    assert refusal(p).endswith(
        f"is readable or writable by group or others (mode {mode:04o}): chmod 600 {p}"
    )


def test_a_key_file_larger_than_a_key_is_refused(tmp_path):
    p = key_file(tmp_path, "x" * 2000)
    assert "is 2000 bytes, more than a key needs (at most 1024)" in refusal(p)


def test_a_fifo_is_refused_without_waiting_for_a_writer(tmp_path):
    p = tmp_path / "fifo"
    os.mkfifo(p, 0o600)
    assert "is a FIFO, not a regular file: point it at the file holding the key" in refusal(p)


def test_a_device_is_refused():
    assert "is a character device, not a regular file" in refusal("/dev/zero")


def test_a_directory_or_a_symlink_to_one_is_refused(tmp_path):
    d = tmp_path / "keys"
    d.mkdir(mode=0o700)
    link = tmp_path / "link"
    link.symlink_to(d)
    assert "is a directory, not a regular file" in refusal(d)
    assert "is a directory, not a regular file" in refusal(link)


def test_an_unreadable_key_file_is_refused(tmp_path, monkeypatch):
    p = key_file(tmp_path)

    def denied(*_args, **_kw):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(signing.os, "open", denied)  # root reads anything: pretend we are not
    message = refusal(p)
    monkeypatch.undo()
    assert message.endswith(
        f"cannot be read (Permission denied): make it readable by the service's user only "
        f"(chown, then chmod 600 {p})"
    )


def test_an_empty_or_missing_key_file_is_refused(tmp_path):
    assert refusal(key_file(tmp_path, "\n")).endswith(
        "the file is empty: write 64 hex digits or a passphrase"
    )
    assert refusal(tmp_path / "nope").endswith("no such file")


def test_the_configuration_refuses_a_key_file_in_one_line(tmp_path):
    p = key_file(tmp_path, mode=0o644)
    with pytest.raises(ConfigError) as err:
        config_from_dict({"signing": {"key_file": str(p)}})
    assert str(err.value) == (
        f"config: 'signing.key_file' = '{p}': is readable or writable by group or others "
        f"(mode 0644): chmod 600 {p}"
    )
