"""The mock as a process: ``python -m sitl_mock``."""

from __future__ import annotations

import asyncio
import signal
import socket
import subprocess
import sys

import pytest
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
        "flavour, frame, home, level_pitch_deg, max_bank_deg, mission_m, mode, obstacles, "
        "ownship_icao, params, proximity, rates_hz, report, signing, stall_speed_m_s, start, "
        "time_constant_s, traffic)"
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


def _run_mock(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sitl_mock", "--duration", "1", "--speedup", "20", *args],
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
    )


def test_a_busy_port_is_one_line_and_status_2():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("127.0.0.1", 0))
        port = holder.getsockname()[1]
        proc = _run_mock("--connect", f"udpin:127.0.0.1:{port}")
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        f"sitl_mock: --connect 'udpin:127.0.0.1:{port}': Address already in use"
    )


def test_bad_command_line_values_are_one_line_and_status_2(tmp_path):
    cases = [
        (("--connect", "udpout:127.0.0.1:99999"), "expected udpout:HOST:PORT with a port 0-65535"),
        (("--connect", "udpout:no-such-host.invalid:14550"), "cannot resolve host"),
        (("--connect", "carrier-pigeon"), "not a link (use udpin:HOST:PORT, udpout:HOST:PORT"),
        (("--pilot-takeover", "soon"), "expected SECONDS or SECONDS:MODE"),
        (("--pilot-takeover", "5:HOVER"), "'HOVER' is not one of"),
        (("--speedup", "0"), "--speedup 0: must be a number above 0"),
        (("--record", str(tmp_path)), f"--record {str(tmp_path)!r}: Is a directory"),
        (("--scenario", str(tmp_path / "none.yaml")), "no such file"),
    ]
    for args, message in cases:
        proc = _run_mock("--connect", "udpout:127.0.0.1:9", *args)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2, (args, proc.stderr)
        assert len(lines) == 1 and lines[0].startswith("sitl_mock: ") and message in lines[0], (
            args,
            proc.stderr,
        )


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 0)])
async def test_a_signal_stops_it_cleanly_with_one_line(sig, status):
    port = _free_udp_port()
    proc = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "sitl_mock",
        "--connect",
        f"udpin:127.0.0.1:{port}",
        "--speedup",
        "5",
        stderr=asyncio.subprocess.PIPE,
    )
    try:
        banner = await asyncio.wait_for(proc.stderr.readline(), 20)
        assert banner.startswith(b"sitl_mock: px4 multirotor on udpin:127.0.0.1:")
        c = Client(f"udpout:127.0.0.1:{port}")
        await c.recv("HEARTBEAT", 10)  # flying, not starting up
        c.close()
        proc.send_signal(sig)
        rest = (await asyncio.wait_for(proc.stderr.read(), 20)).decode()
        assert await asyncio.wait_for(proc.wait(), 20) == status
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
    assert "Traceback" not in rest
    lines = rest.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sitl_mock: stopped at ")
    assert f"({sig.name})" in lines[0]
