"""The frame index a replay reads through: the same report as pymavlink's robust parser, frame
for frame, on every real log, a cut-short copy and a log of signed, MAVLink 1 and bad frames;
a damaged file is left to the parser."""

from __future__ import annotations

import json
import struct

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
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[: len(data) // 2 + 7])
    assert indexed(cut)
    r = replay(cut)
    assert any("not a whole message (cut short?)" in n for n in r.notes)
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
