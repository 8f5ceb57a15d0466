"""The mock as a process: ``python -m sitl_mock``."""

from __future__ import annotations

import asyncio
import socket
import subprocess
import sys

from pymavlink import mavutil

from tests.mavclient import Client


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_help_documents_every_option():
    out = subprocess.run(
        [sys.executable, "-m", "sitl_mock", "--help"], capture_output=True, text=True, check=True
    ).stdout
    for option in (
        "--connect",
        "--flavour",
        "--scenario",
        "--speedup",
        "--record",
        "--duration",
        "--pilot-takeover",
        "--verbose",
    ):
        assert option in out, option
    assert "udpin:" in out and "udpout:" in out


def test_bad_scenario_is_one_line_and_status_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "duration_s: 10\nownship: {position_m: [0, 0], velocity_m_s: [1, 0]}\n"
        "intruders: [{position_m: [9, 9], velocity_m_s: [0, 0]}]\n"
        "mock: {flavor: px4}\n"
    )
    proc = subprocess.run(
        [sys.executable, "-m", "sitl_mock", "--scenario", str(bad), "--duration", "1"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        "sitl_mock: scenario: unknown key 'mock.flavor' (allowed: absent, cruise_speed_m_s, "
        "flavour, frame, home, max_bank_deg, mission_m, mode, ownship_icao, params, rates_hz, "
        "report, signing, start, time_constant_s, traffic)"
    )


async def test_process_serves_a_client_and_the_pilot_takes_over(tmp_path):
    port = _free_udp_port()
    record = tmp_path / "flight.tlog"
    proc = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "sitl_mock",
        "--connect",
        f"udpin:127.0.0.1:{port}",
        "--flavour",
        "ardupilot",
        "--speedup",
        "5",
        "--duration",
        "30",
        "--pilot-takeover",
        "2:RTL",
        "--record",
        str(record),
        stderr=asyncio.subprocess.PIPE,
    )
    try:
        banner = await asyncio.wait_for(proc.stderr.readline(), 20)
        assert b"sitl_mock: ardupilot multirotor" in banner
        c = Client(f"udpout:127.0.0.1:{port}")
        hb = await c.recv("HEARTBEAT", 10)
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        hb = await c.recv(
            "HEARTBEAT", 10, lambda m: mavutil.mode_mapping_acm[m.custom_mode] == "RTL"
        )
        took = await asyncio.wait_for(proc.stderr.readline(), 10)
        assert b"pilot takes over" in took and b"RTL" in took
        c.close()
    finally:
        proc.terminate()
        await proc.wait()
    assert record.stat().st_size > 1000
