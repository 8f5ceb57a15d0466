"""MAVLink 2 signing: a signature counts before its timestamp does."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.service.signing import NEW_STREAM_MAX_LAG_TICKS, TICKS_PER_S, SigningParser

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
