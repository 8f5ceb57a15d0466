"""The service as a user runs it: ``angleshift run`` against ``python -m sitl_mock``, the
configuration checks, and what ingest does with impossible input."""

from __future__ import annotations

import asyncio
import json
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.ingest import Ingest, IngestSettings, TrafficReport
from companion.core.scene import TrackSource
from companion.core.world import World, WorldSettings
from companion.service.config import ConfigError, config_from_dict, load_config

ROOT = Path(__file__).resolve().parents[1]


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def test_run_flies_the_mock_process_and_stops_cleanly_on_sigterm():
    # The companion starts first, as it boots before the autopilot on a vehicle: the mock's
    # traffic is on its way from the mock's first second (10 s of vehicle time to the alert
    # at 10x), so a daemon that came up after the mock on a busy machine met it too late.
    port = _port()
    daemon = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "companion.cli",
        "run",
        "--connect",
        f"udpout:127.0.0.1:{port}",
        "--config",
        str(ROOT / "systemd/angleshift.yaml"),
        "--log-format",
        "json",
        stderr=asyncio.subprocess.PIPE,
    )
    mock = None
    events: list[dict] = []
    try:

        async def read_until(event: str, cause: str | None = None) -> None:
            while True:
                line = await daemon.stderr.readline()
                if not line:
                    return
                rec = json.loads(line)
                events.append(rec)
                if rec.get("event") == event and (cause is None or rec.get("cause") == cause):
                    return

        # Listening, warmed up, waiting for an autopilot: now the autopilot starts.
        await asyncio.wait_for(read_until("waiting"), 120)
        mock = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "sitl_mock",
            "--scenario",
            str(ROOT / "companion/offline/scenarios/demo.yaml"),
            "--connect",
            f"udpin:127.0.0.1:{port}",
            "--speedup",
            "10",
            "--duration",
            "100",
            stderr=asyncio.subprocess.DEVNULL,
        )
        await asyncio.wait_for(read_until("release", "handed_back"), 60)
        daemon.send_signal(signal.SIGTERM)
        _, rest = await asyncio.wait_for(daemon.communicate(), 20)
        events += [json.loads(x) for x in rest.decode().splitlines() if x.strip()]
    finally:
        for p in (daemon, mock):
            if p is None:
                continue
            if p.returncode is None:
                p.kill()
            await p.wait()
    names = [e.get("event") for e in events]
    assert "autopilot" in names and "take_over" in names
    take = next(e for e in events if e.get("event") == "take_over")
    assert take["threat"] == "A00001" and "avoiding A00001" in take["reason"]
    assert "mode_request" in names and "stopped" in names
    assert daemon.returncode == 0


def test_example_config_is_valid_and_bad_keys_are_named(tmp_path):
    cfg = load_config(ROOT / "systemd/angleshift.yaml")
    assert cfg.limits.max_load_factor_g == 0.5 and cfg.connection.component_id == 191
    for body, message in (
        (
            {"safety": {"state_timeout": 1}},
            "unknown key 'safety.state_timeout' (did you mean 'safety.state_timeout_s'? allowed: "
            "state_timeout_s, heartbeat_timeout_s, track_timeout_s, max_tracks, "
            "max_track_range_m, max_track_speed_m_s, obstacle_timeout_s, max_obstacles, "
            "retake_after_pilot_override, takeover_timeout_s, follow_tolerance_m_s, "
            "follow_timeout_s, max_altitude_error_m, airframe_confirm_s, bank_tolerance_deg, "
            "turn_follow_timeout_s, airframe_fallback, excluded_modes)",
        ),
        (
            {"limits": {"max_load_factor_g": -2}},
            "'limits.max_load_factor_g' = -2: must be a number from 0.05 to 10 (g)",
        ),
        (
            {"vehicle": {"frame": "heli"}},
            "'vehicle.frame' = 'heli': must be one of multirotor, fixed_wing",
        ),
        (
            {"connection": {"component_id": 300}},
            "'connection.component_id' = 300: must be a whole number from 1 to 255",
        ),
        (
            {"connection": {"heartbeat_rate_hz": 1.0e300}},
            "'connection.heartbeat_rate_hz' = 1e+300: must be a number from 0.1 to 10 (Hz)",
        ),
        (
            {"safety": {"state_timeout_s": 1.0e300}},
            "'safety.state_timeout_s' = 1e+300: must be a number from 0.05 to 5 (s)",
        ),
        (
            {"connection": {"system_id": True}},
            "'connection.system_id' = true: must be a whole number from 1 to 255",
        ),
        (
            {"connection": {"setpoint_rate_hz": "20"}},
            "'connection.setpoint_rate_hz' = '20': must be a number from 1 to 100 (Hz)",
        ),
        (
            {"traffic": {"ownship_icao": "zz"}},
            "'traffic.ownship_icao' = 'zz': must be a 24-bit ICAO address (1 to 0xFFFFFF, "
            "e.g. 0x4CA1E2)",
        ),
        (
            {"safety": {"excluded_modes": ["RTL", "landd"]}},
            "'safety.excluded_modes[1]' = 'landd': not a PX4 or ArduPilot mode (did you mean "
            "LAND? e.g. LAND, RTL, MANUAL)",
        ),
        (
            {"radio": {}},
            "unknown section 'radio' (allowed: connection, vehicle, limits, avoidance, safety, "
            "traffic, logging, recording, signing)",
        ),
        (
            {"connection": {"url": "udp:14540"}},
            "'connection.url' = 'udp:14540': expected SCHEME:HOST:PORT, e.g. udpin:127.0.0.1:14540",
        ),
        (
            {"connection": {"url": "serial:/dev/ttyS0"}},
            "'connection.url' = 'serial:/dev/ttyS0': scheme 'serial': use one of udpin, udpout, "
            "udp, udpbcast, tcp, tcpin, or a /dev/ path",
        ),
        (
            {"signing": {"key_file": "/etc/angle\x00shift.key"}},
            "'signing.key_file' = '/etc/angle\\x00shift.key': must be a file path without NUL or "
            "control characters",
        ),
        (
            {"vehicle": {"frame": "fixed_wing"}},
            "'limits.min_speed_m_s' = 0.0: a fixed_wing needs its minimum airspeed: above 0 (m/s)",
        ),
        (
            {"limits": {"min_speed_m_s": 14}},
            "'limits.min_speed_m_s' = 14: must be below max_speed_m_s = 12 (m/s)",
        ),
    ):
        with pytest.raises(ConfigError) as info:
            config_from_dict(body)
        assert str(info.value) == f"config: {message}"
    bad = tmp_path / "bad.yaml"
    bad.write_text("limits: {max_speed_m_s: fast}\n")
    proc = subprocess.run(
        [sys.executable, "-m", "companion.cli", "check-config", str(bad)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr == (
        f"angleshift check-config: {bad}: 'limits.max_speed_m_s' = 'fast': must be a number "
        "from 0.1 to 600 (m/s)\n"
    )
    run = subprocess.run(
        [sys.executable, "-m", "companion.cli", "run", "--connect", "bogus:url"],
        capture_output=True,
        text=True,
        check=False,
        timeout=30,
    )
    assert run.returncode == 2 and run.stderr.strip() == (
        "angleshift run: --connect 'bogus:url': scheme 'bogus': use one of udpin, udpout, udp, "
        "udpbcast, tcp, tcpin, or a /dev/ path"
    )


def _adsb(codec, **over):
    f = dict(
        ICAO_address=0x4CA1E2,
        lat=473980000,
        lon=85460000,
        altitude_type=mav.ADSB_ALTITUDE_TYPE_GEOMETRIC,
        altitude=520_000,
        heading=9000,
        hor_velocity=1000,
        ver_velocity=0,
        callsign=b"TEST",
        emitter_type=1,
        tslc=1,
        flags=(
            mav.ADSB_FLAGS_VALID_COORDS
            | mav.ADSB_FLAGS_VALID_ALTITUDE
            | mav.ADSB_FLAGS_VALID_HEADING
            | mav.ADSB_FLAGS_VALID_VELOCITY
        ),
        squawk=1200,
    )
    f.update(over)
    msg = codec.adsb_vehicle_encode(*f.values())
    return mav.MAVLink(None, 0, 0).parse_buffer(msg.pack(codec))[0]


def test_impossible_adsb_values_are_rejected_counted_and_named(caplog):
    codec = mav.MAVLink(None, 1, 1)
    ing = Ingest(IngestSettings(ownship_icao=0xC0FFEE))
    good = ing(_adsb(codec))
    assert isinstance(good[0], TrafficReport)
    np.testing.assert_allclose(good[0].velocity_m_s, [0.0, 10.0, 0.0], atol=1e-9)  # east
    assert good[0].alt_m == 520.0 and good[0].age_s == 1.0
    cases = {
        "lat": dict(lat=950_000_000),
        "hor_velocity": dict(hor_velocity=60000),
        "heading": dict(heading=40000),
        "altitude": dict(altitude=90_000_000),
        "flags": dict(flags=0),
    }
    for fieldname, over in cases.items():
        assert ing(_adsb(codec, **over)) == [], fieldname
        assert ing.stats.rejected[("ADSB_VEHICLE", fieldname)] == 1
    assert "field=lat value=95.0" in caplog.text and "4CA1E2" in caplog.text
    assert ing(_adsb(codec, ICAO_address=0xC0FFEE)) == [] and ing.stats.own_transponder == 1
    # Valid coordinates without a velocity: a track whose velocity is estimated later.
    no_vel = ing(_adsb(codec, flags=mav.ADSB_FLAGS_VALID_COORDS))
    assert no_vel[0].velocity_m_s is None and no_vel[0].alt_m is None


def test_track_table_is_bounded_and_evicts_the_farthest():
    w = World(WorldSettings(max_tracks=3, track_timeout_s=5.0))
    w.origin = (47.0, 8.0, 500.0)
    for i, north_m in enumerate((100, 2000, 300, 400)):
        lat = 47.0 + north_m / 111_195.0
        w.update(TrafficReport(f"T{i}", TrackSource.ADSB, lat, 8.0, 500.0, np.zeros(3), 0.0), 10.0)
    assert set(w.tracks) == {"T0", "T2", "T3"} and w.evicted == 1
    assert w.scene(16.0).ids == ()  # all older than track_timeout_s
