"""Replay: real logs, corrupted logs, determinism against a live run, audit."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.offline.live import fly_live
from companion.offline.replay import ReplayError, replay
from tests.test_daemon import ENCOUNTERS, mission_north

TLOGS = Path(__file__).resolve().parents[2] / "shared" / "tlogs"
if not TLOGS.is_dir():  # CI lays shared/ beside the clone
    TLOGS = Path(__file__).resolve().parents[1].parent / "shared" / "tlogs"
REAL = sorted(TLOGS.glob("*.tlog")) if TLOGS.is_dir() else []
needs_logs = pytest.mark.skipif(not REAL, reason=f"real tlogs not found at {TLOGS}")


@needs_logs
@pytest.mark.parametrize("path", REAL, ids=lambda p: p.stem)
def test_real_logs_replay_and_report_their_content(path):
    expected = json.loads(path.with_suffix(".summary.json").read_text())
    r = replay(path)
    assert r.messages == expected["total"]
    assert r.bad_frames == expected["bad_data"]
    assert r.duration_s == pytest.approx(expected["duration_s"], abs=0.01)
    hb_types = {v[0] for v in expected["heartbeats"].values()}
    assert r.vehicle["type"] in hb_types
    assert len(r.tracks_seen) == expected["has"].get("adsb_unique_icao", 0)
    if "speedup5" in path.name:
        # Recorded from a simulator five times faster than real time.
        assert r.vehicle_duration_s / r.duration_s == pytest.approx(5.0, rel=0.05)


@needs_logs
def test_corrupted_copies_are_replayed_with_what_was_skipped(tmp_path):
    src = TLOGS / "arducopter_sitl_guided_adsb_speedup1.tlog"
    data = bytearray(src.read_bytes())
    full = replay(src)
    truncated = tmp_path / "truncated.tlog"
    truncated.write_bytes(data[: len(data) // 2 + 7])
    r = replay(truncated)
    assert 0 < r.messages < full.messages
    assert not any("cut short" in n for n in full.notes)
    assert any("not a whole message (cut short?)" in n for n in r.notes), r.notes
    flipped = bytearray(data)
    rng = np.random.default_rng(3)
    for i in rng.integers(100, len(data) - 100, 200):
        flipped[i] ^= 0x5A
    f = tmp_path / "flipped.tlog"
    f.write_bytes(flipped)
    r = replay(f)
    assert r.bad_frames > 0 and any("bad frames" in n for n in r.notes)
    assert r.messages > full.messages * 0.9
    spliced = tmp_path / "spliced.tlog"
    spliced.write_bytes(data[:50_000] + b"\x00garbage\xfd\xfe" * 300 + data[50_000:])
    r = replay(spliced)
    assert r.messages >= full.messages - 5 and r.bad_frames > 0
    back = tmp_path / "backwards.tlog"
    back.write_bytes(data[200_000:300_000] + data[:100_000])
    r = replay(back)
    assert any("backwards" in n or "restarted" in n for n in r.notes)


def test_not_a_tlog_is_an_error_with_a_clear_message(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("this is a text file, not telemetry\n" * 50)
    with pytest.raises(ReplayError, match="not a tlog"):
        replay(text)
    with pytest.raises(ReplayError, match="no such file"):
        replay(tmp_path / "missing.tlog")
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    proc = subprocess.run(
        [sys.executable, "-m", "companion.cli", "replay", str(empty)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2 and "empty file, not a tlog" in proc.stderr
    assert "Traceback" not in proc.stderr


async def test_replay_reproduces_the_live_decisions_tick_by_tick(tmp_path):
    record = tmp_path / "flight.tlog"
    config = mission_north(ENCOUNTERS["head_on"])
    live = await fly_live(config, speedup=10, record=record, duration_s=45)
    assert live.took_over
    replayed = replay(record, live.daemon.config)
    theirs = live.daemon.message_decisions
    ours = [d for d in replayed.decisions if d.t_s >= theirs[0].t_s]
    assert len(theirs) > 300
    # The last messages may have been recorded but not read before the daemon stopped.
    assert 0 <= len(ours) - len(theirs) <= 2
    n = len(theirs)
    for a, b in zip(ours[:n], theirs, strict=True):
        assert (a.t_s, a.state, a.event, a.action) == (b.t_s, b.state, b.event, b.action)
        if b.velocity_cmd_m_s is not None:
            np.testing.assert_array_equal(a.velocity_cmd_m_s, b.velocity_cmd_m_s)
    assert len(replayed.episodes) == 1 and replayed.episodes[0].threat == "A00001"
    # Audit: the setpoints recorded then match the decisions now.
    audited = replay(record, live.daemon.config, audit=True)
    assert audited.audit["agree"], audited.audit["differences"]
    assert audited.audit["recorded_setpoints"] > 100


async def test_replay_command_writes_json_csv_and_plot(tmp_path):
    record = tmp_path / "flight.tlog"
    await fly_live(
        mission_north(ENCOUNTERS["crossing_from_left"]), speedup=10, record=record, duration_s=40
    )
    out = tmp_path / "r"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "companion.cli",
            "replay",
            str(record),
            "--json",
            f"{out}.json",
            "--csv",
            f"{out}.csv",
            "--plot",
            f"{out}.png",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "avoidance episodes: 1" in proc.stdout and "A00001" in proc.stdout
    doc = json.loads(Path(f"{out}.json").read_text())
    for key in (
        "messages",
        "bad_frames",
        "duration_s",
        "vehicle_duration_s",
        "vehicle",
        "tracks_seen",
        "episodes",
    ):
        assert key in doc
    ep = doc["episodes"][0]
    assert set(ep) >= {
        "start_s",
        "end_s",
        "threat",
        "direction",
        "heading_shift_rad",
        "min_separation_m",
        "max_load_factor_g",
    }
    assert ep["direction"] in ("left", "right") and ep["min_separation_m"] > 15
    rows = Path(f"{out}.csv").read_text().splitlines()
    assert rows[0].startswith("t_s,state,event,action") and len(rows) > 300
    assert Path(f"{out}.png").read_bytes()[:4] == b"\x89PNG"
