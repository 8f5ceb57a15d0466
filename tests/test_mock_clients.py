"""Independent MAVLink clients fly the mock: MAVSDK 4.x (native binding) and MAVProxy."""

from __future__ import annotations

import asyncio
import re
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sitl_mock import MockAutopilot, mock_config_from_dict

mavsdk = pytest.importorskip("mavsdk", reason="mavsdk (the 4.x native binding) is a test extra")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.asyncio.plugins.transponder import TransponderAsync  # noqa: E402
from mavsdk.plugins.offboard import VelocityNedYaw  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode  # noqa: E402

SCENARIO = {
    "duration_s": 600,
    "ownship": {"position_m": [0, 0, -20], "velocity_m_s": [0, 0, 0]},
    "intruders": [{"id": "X1", "position_m": [500, 0, -40], "velocity_m_s": [-10, 0, 0]}],
    "limits": {"max_load_factor_g": 1.0, "max_speed_m_s": 12},
    "mock": {"start": "landed"},
}


async def first(gen, predicate=lambda _: True):
    """The first item of a MAVSDK subscription that satisfies predicate (then unsubscribe)."""
    async for item in gen:
        if predicate(item):
            return item
    raise AssertionError("subscription ended")


async def test_mavsdk_connects_reads_telemetry_sees_traffic_arms_and_flies_offboard():
    async with MockAutopilot(mock_config_from_dict(SCENARIO, "px4"), speedup=4) as ap:
        host, port = ap.address
        conf = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        async with Mavsdk(conf) as sdk:
            await sdk.add_any_connection(f"udpout://{host}:{port}")
            system = await sdk.first_autopilot(10.0)
            assert system is not None
            tel = TelemetryAsync(system)
            pos = await asyncio.wait_for(
                first(tel.subscribe_position(), lambda p: p.latitude_deg == p.latitude_deg), 10
            )
            assert pos.latitude_deg == pytest.approx(ap.config.home[0], abs=1e-6)
            assert pos.absolute_altitude_m == pytest.approx(ap.config.home[2], abs=0.1)
            vel = await asyncio.wait_for(first(tel.subscribe_velocity_ned()), 5)
            assert vel.north_m_s == 0.0
            att = await asyncio.wait_for(first(tel.subscribe_attitude_euler()), 5)
            assert abs(att.roll_deg) < 1.0
            assert await asyncio.wait_for(first(tel.subscribe_flight_mode()), 5) == (
                FlightMode.POSCTL
            )
            assert await asyncio.wait_for(first(tel.subscribe_armed()), 5) is False
            adsb = await asyncio.wait_for(
                first(TransponderAsync(system).subscribe_transponder()), 5
            )
            assert adsb.icao_address == ap.traffic.intruders[0].icao
            assert adsb.horizontal_velocity_m_s == pytest.approx(10.0)
            assert adsb.heading_deg == pytest.approx(180.0)

            action = ActionAsync(system)
            await action.arm()
            assert ap.armed
            await action.set_takeoff_altitude(8.0)  # PARAM_SET MIS_TAKEOFF_ALT, echoed
            await action.takeoff()
            await ap.wait_for(lambda: ap.mode == "LOITER", 30, "takeoff")
            assert ap.vehicle.pos[2] == pytest.approx(-8.0, abs=0.3)

            offboard = OffboardAsync(system)
            await offboard.set_velocity_ned(VelocityNedYaw(2.0, -1.0, 0.0, 0.0))
            await offboard.start()
            assert await asyncio.wait_for(
                first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD), 5
            )
            start = ap.vehicle.pos.copy()
            await ap.run_for(6.0)
            moved = ap.vehicle.pos - start
            assert ap.mode == "OFFBOARD"
            assert moved[0] == pytest.approx(11.4, abs=1.0) and moved[1] == pytest.approx(
                -5.7, abs=0.6
            )
            np.testing.assert_allclose(ap.vehicle.vel, [2.0, -1.0, 0.0], atol=0.05)
            await offboard.stop()

    # The handshakes MAVSDK needed, from component 195 (its companion-computer id):
    # REQUEST_MESSAGE (512) for AUTOPILOT_VERSION and more, SET_MESSAGE_INTERVAL (511),
    # COMPONENT_ARM_DISARM (400) with param2 NaN, NAV_TAKEOFF (22), DO_SET_MODE (176) as
    # (129, 6, 0), PARAM_SET of MIS_TAKEOFF_ALT, PING, and the 20 Hz setpoint stream.
    commands = {c for _, c in ap.commands_seen}
    assert {512, 400, 22, 176} <= commands
    assert ap.received_names["SET_POSITION_TARGET_LOCAL_NED"] > 20
    assert ap.received_names["PARAM_SET"] >= 1
    assert ap.stats["handler_errors"] == 0


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def test_mavproxy_connects_non_interactively_and_reports_mode_and_position(tmp_path):
    exe = shutil.which("mavproxy.py") or shutil.which(
        "mavproxy.py", path=str(Path(sys.executable).parent)
    )
    if exe is None:
        pytest.skip("MAVProxy (a test extra) is not installed")
    port = _free_udp_port()
    config = mock_config_from_dict(dict(SCENARIO, mock={"start": "airborne"}), "ardupilot")
    async with MockAutopilot(config, connect=[f"udpout:127.0.0.1:{port}"], speedup=2) as ap:
        # --master=udp: listens; MAVProxy writes its mav.tlog into its working directory.
        proc = await asyncio.create_subprocess_exec(
            sys.executable,
            exe,
            f"--master=udp:127.0.0.1:{port}",
            "--non-interactive",
            "--cmd=watch GLOBAL_POSITION_INT",
            stdin=subprocess.DEVNULL,
            cwd=tmp_path,
            stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.STDOUT,
        )
        lines: list[str] = []
        position = None

        async def read_until_mode_and_position():
            nonlocal position
            while not (position and any("Mode LOITER" in x for x in lines)):
                raw = await proc.stdout.readline()
                if not raw:
                    return
                line = raw.decode(errors="replace")
                lines.append(line)
                if m := re.search(
                    r"GLOBAL_POSITION_INT \{.*lat : (-?\d+), lon : (-?\d+).*"
                    r"relative_alt : (-?\d+)",
                    line,
                ):
                    position = tuple(int(g) for g in m.groups())

        try:
            await asyncio.wait_for(read_until_mode_and_position(), 30)
        finally:
            proc.terminate()
            await proc.wait()
        text = "".join(lines)
        assert "Detected vehicle 1:1" in text and "Mode LOITER" in text, text[-2000:]
        assert position is not None, text[-2000:]
        lat, lon, rel_alt_mm = position
        assert lat == round(ap.config.home[0] * 1e7) and lon == round(ap.config.home[1] * 1e7)
        assert rel_alt_mm == pytest.approx(20_000, abs=100)
