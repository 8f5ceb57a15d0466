"""The frame index a replay reads through: the same report as pymavlink's robust parser, frame
for frame, on every real log, a cut-short copy and a log of signed, MAVLink 1 and bad frames;
a damaged file is left to the parser."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.offline.replay import replay
from companion.offline.tlog_index import TlogIndex
from tests.test_replay import REAL, TLOGS, needs_logs

SITL = TLOGS / "arducopter_sitl_guided_adsb_speedup1.tlog"


def report(path, **kw) -> str:
    doc = replay(path, **kw).to_json()
    doc.pop("path")
    return json.dumps(doc, sort_keys=True, default=str)


def indexed(path) -> bool:
    index = TlogIndex.open(path)
    if index is None:
        return False
    index.close()
    return True


@needs_logs
@pytest.mark.parametrize("path", REAL, ids=lambda p: p.stem)
def test_every_real_log_is_indexed_and_replays_as_through_the_parser(path):
    assert indexed(path)
    assert report(path) == report(path, indexed=False)


@needs_logs
def test_a_log_cut_inside_a_frame_is_indexed_up_to_it(tmp_path):
    data = SITL.read_bytes()
    whole = TlogIndex.open(SITL)
    assert whole is not None
    i = int(np.argmax((whole.offsets > len(data) // 2) & (whole.ends - whole.offsets > 40)))
    start = int(whole.offsets[i])
    whole.close()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[: start + 30])  # inside that frame's payload
    assert indexed(cut)
    r = replay(cut)
    assert any("not a whole message (cut short?)" in n for n in r.notes)
    assert report(cut) == report(cut, indexed=False)
    # Cut inside the recorder time or header of a frame, or with bytes after the last frame,
    # the file goes to the parser (what it counts of such a tail is its own).
    for end in (start + 5, start + 12):
        cut.write_bytes(data[:end])
        assert not indexed(cut)
        assert report(cut) == report(cut, indexed=False)


@needs_logs
def test_a_damaged_log_is_left_to_the_parser(tmp_path):
    data = SITL.read_bytes()
    spliced = tmp_path / "spliced.tlog"
    spliced.write_bytes(data[:50_000] + b"\x00garbage\xfd\xfe" * 300 + data[50_000:])
    mid_frame = tmp_path / "mid_frame.tlog"
    mid_frame.write_bytes(data[200_000:300_000])
    for p in (spliced, mid_frame):
        assert not indexed(p)
        assert report(p) == report(p, indexed=False)


def _frames() -> list[bytes]:
    """Heartbeats and positions of an autopilot (1/1) and an ADS-B report, as MAVLink 2 signed,
    MAVLink 2 unsigned and MAVLink 1 frames, with some CRCs broken and some types the pipeline
    does not read."""
    signed = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    signed.signing.secret_key = bytes(range(32))
    signed.signing.sign_outgoing = True
    signed.signing.timestamp = 1
    plain = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    old = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    old.WIRE_PROTOCOL_VERSION = "1.0"
    frames = []
    for k in range(120):
        link = (signed, plain, old)[k % 3]
        hb = mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 129, 0, mav.MAV_STATE_ACTIVE, 3
        )
        pos = mav.MAVLink_global_position_int_message(
            k * 100, 473977420, 85455940 + k * 10, 500_000, 30_000, 500, 0, 0, 9000
        )
        imu = mav.MAVLink_raw_imu_message(k, 1, 2, 3, 4, 5, 6, 7, 8, 9)
        adsb = mav.MAVLink_adsb_vehicle_message(
            0xA00001, 473987420, 85455940, 0, 530_000, 9000, 1000, 0, b"INTR", 14, 1, 0x1FF, 0
        )
        for m in (hb, pos, imu, adsb) if k % 5 == 0 else (pos, imu):
            frame = bytearray(m.pack(link))
            if k % 17 == 3:
                frame[-3 if link is not signed else -16] ^= 0xFF  # a broken CRC
            frames.append(bytes(frame))
    return frames


def test_signed_mavlink1_and_bad_frames_read_as_through_the_parser(tmp_path):
    log = tmp_path / "mixed.tlog"
    t0 = 1_700_000_000_000_000
    log.write_bytes(
        b"".join(struct.pack(">Q", t0 + 50_000 * i) + f for i, f in enumerate(_frames()))
    )
    assert indexed(log)
    r = replay(log)
    assert report(log) == report(log, indexed=False)
    assert r.bad_frames > 0 and r.by_type["RAW_IMU"] > 0 and r.own_t
    assert r.tracks_seen == {"A00001"}
    index = TlogIndex.open(log)
    assert index is not None
    assert np.array_equal(index.t_s, (t0 + 50_000 * np.arange(len(index.t_s))) * 1e-6)
    index.close()


@needs_logs
def test_a_log_larger_than_the_index_bound_is_read_frame_by_frame(monkeypatch):
    from companion.offline import tlog_index

    small = TLOGS / "yakup_fork_arducopter_sitl_mav.tlog"
    monkeypatch.setattr(tlog_index, "INDEX_MAX_BYTES", small.stat().st_size - 1)
    assert not indexed(small)
    assert report(small) == report(small, indexed=False)


def _record(t_us: int, frame: bytes) -> bytes:
    return struct.pack(">Q", t_us) + frame


def _frame(msg, incompat_flags: int = 0) -> bytes:
    """``msg`` as a MAVLink 2 frame from 1/1, with ``incompat_flags`` and its CRC made again."""
    b = bytearray(msg.pack(mav.MAVLink(None, srcSystem=1, srcComponent=1)))
    if incompat_flags:
        b[2] = incompat_flags
        crc = mav.x25crc(bytes(b[1:-2]))
        crc.accumulate(bytes((msg.crc_extra,)))
        b[-2:] = struct.pack("<H", crc.crc)
    return bytes(b)


T0_US = 1_700_000_000_000_000
HB = mav.MAVLink_heartbeat_message(2, 3, 81, 0, 4, 3)
TIME = mav.MAVLink_system_time_message(0, 1000)


def _position(ms: int):
    return mav.MAVLink_global_position_int_message(
        ms, 473977420, 85455940, 600000, 10000, 100, 0, 0, 0
    )


def _crafted() -> dict[str, bytes]:
    good = b"".join(
        _record(T0_US + i * 100_000, _frame(HB if i % 2 else _position(i * 100))) for i in range(20)
    )
    bad = bytearray(_frame(TIME))
    bad[-1] ^= 0xFF
    day_us = 86_400 * 10**6
    adsb = mav.MAVLink_adsb_vehicle_message(
        0xABC, 473977420, 85455940, 0, 600000, 0, 0, 0, b"TEST", 0, 1, 0, 0
    )
    return {
        "junk_after_the_last_frame": good + b"\x00" * 20,
        "two_bad_frames_the_second_a_time_jump": good
        + _record(T0_US, bytes(bad))
        + _record(T0_US + 10**13, bytes(bad))
        + good,
        "an_unknown_incompatibility_flag": good + _record(T0_US, _frame(HB, 2)) + good,
        "a_second_session_ten_days_on": _record(T0_US, _frame(HB))
        + _record(T0_US + 1000, _frame(_position(1000)))
        + _record(T0_US + 10 * day_us, _frame(mav.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0)))
        + _record(T0_US + 10 * day_us, bytes(bad))
        + _record(T0_US + 10 * day_us + 1000, _frame(_position(2000))),
        "cut_in_the_first_frame_of_a_type": good + _record(T0_US, _frame(adsb))[:20],
    }


@pytest.mark.parametrize("name", sorted(_crafted()))
def test_crafted_damage_reads_as_through_the_parser(tmp_path, name):
    log = tmp_path / f"{name}.tlog"
    log.write_bytes(_crafted()[name])
    r = replay(log)
    assert report(log) == report(log, indexed=False)
    assert r.messages > 0
    if name == "a_second_session_ten_days_on":
        assert r.messages == 4 and r.vehicle["type"] == "MAV_TYPE_QUADROTOR"


@needs_logs
@pytest.mark.parametrize(
    "name", ["bin/flight.tlog", "flight.bin", "flight.log", "at_11:03:34.tlog.1"]
)
def test_a_tlog_is_read_as_one_whatever_its_path_says(tmp_path, name):
    # pymavlink's mavlink_connection picks a reader by the path's spelling: under a bin/
    # directory it runs the file as a program, .bin is a DataFlash log, a colon a socket.
    src = TLOGS / "yakup_fork_arducopter_sitl_mav.tlog"
    path = tmp_path / name
    path.parent.mkdir(exist_ok=True)
    path.write_bytes(src.read_bytes())
    damaged = path.with_name("damaged_" + path.name)
    damaged.write_bytes(src.read_bytes() + b"\x00junk")  # read by the parser, not the index
    assert report(path) == report(src)
    assert not indexed(damaged)
    assert replay(damaged).messages == replay(src).messages


@needs_logs
def test_a_log_reads_the_same_in_a_fresh_process_as_after_another_log(tmp_path):
    # pymavlink's readers start on MAVLink 1 definitions and switch for good at the first
    # MAVLink 2 frame: a MAVLink 1 log ending in a message above id 255 lost it when alone.
    C = mav.MAVLink_utm_global_position_message
    fields = dict.fromkeys(C.fieldnames, 0)
    fields.update(time=T0_US, uas_id=b"\x01" * 18, lat=473977420, lon=85455940, flags=0xFF)
    utm = C(**fields).pack(mav.MAVLink(None, srcSystem=7, srcComponent=1))
    v1 = (TLOGS / "uavlogviewer_vtol.tlog").read_bytes()
    log = tmp_path / "v1_then_v2.tlog"
    log.write_bytes(v1 + struct.pack(">Q", struct.unpack(">Q", v1[:8])[0] + 1000) + utm)
    code = (
        "import sys; from companion.offline.replay import replay; "
        "print(replay(sys.argv[1]).by_type['UTM_GLOBAL_POSITION'])"
    )
    fresh = {k: v for k, v in os.environ.items() if k != "MAVLINK20"}  # set by a switch
    alone = subprocess.run(
        [sys.executable, "-c", code, str(log)],
        capture_output=True,
        text=True,
        check=True,
        env=fresh,
    )
    assert alone.stdout.split()[-1] == "1"
    assert replay(log).by_type["UTM_GLOBAL_POSITION"] == 1


def test_a_file_pymavlink_cannot_index_leaves_no_file_open(tmp_path):
    log = tmp_path / "cut.tlog"
    log.write_bytes(_crafted()["cut_in_the_first_frame_of_a_type"])
    fds = Path("/proc/self/fd")
    import gc

    gc.disable()  # pymavlink's log and its parser refer to each other: only gc would close it
    try:
        before = len(list(fds.iterdir()))
        assert all(TlogIndex.open(log) is None for _ in range(5))
        assert len(list(fds.iterdir())) == before
    finally:
        gc.enable()
