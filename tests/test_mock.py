"""The mock autopilot on the wire, driven by a plain pymavlink client."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_mock import MockAutopilot, mock_config_from_dict
from tests.mavclient import Client

OFFBOARD = 6 << 16


def scenario(flavour="px4", start="landed", frame="multirotor", **mock):
    data = {
        "duration_s": 600,
        "ownship": {"position_m": [0, 0, -20], "velocity_m_s": [0, 0, 0], "radius_m": 5},
        "intruders": [
            {"id": "X1", "position_m": [500, 0, -40], "velocity_m_s": [-10, 0, 0], "radius_m": 10}
        ],
        "limits": {"max_load_factor_g": 0.5, "max_speed_m_s": 12, "max_climb_rate_m_s": 3},
        "mock": {"start": start, "frame": frame, **mock},
    }
    if frame == "fixed_wing":
        data["ownship"]["velocity_m_s"] = [18, 0, 0]
        data["limits"].update(min_speed_m_s=14, max_speed_m_s=25, max_load_factor_g=1.0)
    return mock_config_from_dict(data, flavour)


@pytest.fixture
async def px4():
    async with MockAutopilot(scenario("px4"), speedup=20) as ap:
        client = Client(f"udpout:{ap.address[0]}:{ap.address[1]}")
        await client.recv("HEARTBEAT")
        yield ap, client
        client.close()


async def stream(ap, client, vel, seconds, rate_hz=20.0):
    """Send velocity setpoints at rate_hz of vehicle time for ``seconds`` of vehicle time."""
    end = ap.t_s + seconds
    while ap.t_s < end:
        client.velocity(*vel)
        nxt = ap.t_s + 1.0 / rate_hz
        await ap.wait_for(lambda n=nxt: ap.t_s >= n, 1.0)


async def test_px4_arm_takeoff_offboard_velocity_and_failsafe_when_the_stream_stops(px4):
    ap, c = px4
    hb = await c.recv("HEARTBEAT")
    assert hb.autopilot == mav.MAV_AUTOPILOT_PX4 and hb.type == mav.MAV_TYPE_QUADROTOR
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == mav.MAV_COMP_ID_AUTOPILOT1
    assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert await c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert await c.command(mav.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6, 488 + 10) == 0
    await ap.wait_for(lambda: ap.mode == "LOITER", 20, "takeoff to end in LOITER")
    assert ap.vehicle.pos[2] == pytest.approx(-10, abs=0.3)
    # OFFBOARD is refused until setpoints stream.
    assert await c.command(mav.MAV_CMD_DO_SET_MODE, 129, 6, 0) == (
        mav.MAV_RESULT_TEMPORARILY_REJECTED
    )
    await stream(ap, c, (3.0, 0.0, 0.0), 0.5)
    assert await c.command(mav.MAV_CMD_DO_SET_MODE, 129, 6, 0) == mav.MAV_RESULT_ACCEPTED
    hb = await c.recv("HEARTBEAT", where=lambda m: m.custom_mode == OFFBOARD)
    assert hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    start = ap.vehicle.pos.copy()
    await stream(ap, c, (3.0, 0.0, 0.0), 6.0)
    moved = ap.vehicle.pos - start
    assert moved[0] > 14.0 and abs(moved[1]) < 0.5  # north at ~3 m/s once the response settles
    np.testing.assert_allclose(ap.vehicle.vel, [3, 0, 0], atol=0.05)
    # Stop streaming: after COM_OF_LOSS_T (1 s) PX4 falls back to Position and stops.
    stopped_at = ap.t_s
    await ap.wait_for(lambda: ap.mode != "OFFBOARD", 3, "offboard failsafe")
    assert ap.mode == "POSCTL" and 0.9 <= ap.t_s - stopped_at <= 1.2
    text = await c.recv("STATUSTEXT", where=lambda m: "offboard" in m.text.lower())
    assert text.severity == mav.MAV_SEVERITY_CRITICAL
    await ap.run_for(5)
    assert np.linalg.norm(ap.vehicle.vel) < 0.2


async def test_ardupilot_guided_velocity_expires_after_guid_timeout():
    async with MockAutopilot(scenario("ardupilot", start="airborne"), speedup=20) as ap:
        c = Client(f"udpout:{ap.address[0]}:{ap.address[1]}")
        hb = await c.recv("HEARTBEAT")
        assert hb.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert mavutil.mode_mapping_acm[hb.custom_mode] == "LOITER"
        assert await c.command(mav.MAV_CMD_DO_SET_MODE, 1, 4) == mav.MAV_RESULT_ACCEPTED
        await c.recv("HEARTBEAT", where=lambda m: m.custom_mode == 4)
        await stream(ap, c, (0.0, 4.0, 0.0), 5.0)
        np.testing.assert_allclose(ap.vehicle.vel, [0, 4, 0], atol=0.05)
        last = ap.t_s
        await ap.wait_for(lambda: ap.stack.setpoint is None, 5, "guided timeout")
        assert ap.mode == "GUIDED" and 2.9 <= ap.t_s - last <= 3.2  # GUID_TIMEOUT = 3 s
        await ap.run_for(6)
        assert np.linalg.norm(ap.vehicle.vel) < 0.2
        c.close()


async def test_commands_are_acked_with_real_result_codes(px4):
    ap, c = px4
    assert await c.command(mav.MAV_CMD_DO_SET_MODE, 129, 99, 0) == mav.MAV_RESULT_DENIED
    assert await c.command(mav.MAV_CMD_DO_FENCE_ENABLE, 1) == mav.MAV_RESULT_UNSUPPORTED
    assert await c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert await c.command(mav.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6, 488 + 5) == 0
    await ap.wait_for(lambda: ap.vehicle.pos[2] < -3, 10)
    assert await c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_DENIED
    assert ap.armed
    assert await c.command(mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED
    await ap.wait_for(lambda: not ap.armed, 30, "land and auto-disarm")
    assert ap.vehicle.on_ground
    # REQUEST_MESSAGE for AUTOPILOT_VERSION: PX4 advertises bytewise parameter encoding.
    assert await c.command(mav.MAV_CMD_REQUEST_MESSAGE, 148) == mav.MAV_RESULT_ACCEPTED
    ver = await c.recv("AUTOPILOT_VERSION")
    assert ver.capabilities & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert ver.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert await c.command(mav.MAV_CMD_REQUEST_MESSAGE, 300) == mav.MAV_RESULT_UNSUPPORTED


async def test_parameters_list_read_and_set(px4):
    ap, c = px4
    c.send(c.codec.param_request_list_encode(1, 1))
    first = await c.recv("PARAM_VALUE")
    total = first.param_count
    names = {first.param_id}
    while len(names) < total:
        names.add((await c.recv("PARAM_VALUE")).param_id)
    assert {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MIS_TAKEOFF_ALT"} <= names
    c.send(c.codec.param_set_encode(1, 1, b"COM_OF_LOSS_T", 0.5, mav.MAV_PARAM_TYPE_REAL32))
    echo = await c.recv("PARAM_VALUE", where=lambda m: m.param_id == "COM_OF_LOSS_T")
    assert echo.param_value == 0.5 and ap.stack.params.get("COM_OF_LOSS_T") == 0.5
    # An INT32 in PX4's bytewise encoding.
    wire = struct.unpack("<f", struct.pack("<i", 3))[0]
    c.send(c.codec.param_set_encode(1, 1, b"COM_OBL_RC_ACT", wire, mav.MAV_PARAM_TYPE_INT32))
    echo = await c.recv("PARAM_VALUE", where=lambda m: m.param_id == "COM_OBL_RC_ACT")
    assert struct.unpack("<i", struct.pack("<f", echo.param_value))[0] == 3
    c.send(c.codec.param_request_read_encode(1, 1, b"MIS_TAKEOFF_ALT", -1))
    assert (
        await c.recv("PARAM_VALUE", where=lambda m: m.param_id == "MIS_TAKEOFF_ALT")
    ).param_value == 2.5


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
async def test_mission_upload_and_flight_in_auto(flavour):
    async with MockAutopilot(scenario(flavour, start="airborne"), speedup=40) as ap:
        c = Client(f"udpout:{ap.address[0]}:{ap.address[1]}")
        await c.recv("HEARTBEAT")
        lat0, lon0, _ = ap.config.home
        wps = [(0, 0), (60, 0), (60, 60)] if flavour == "ardupilot" else [(60, 0), (60, 60)]
        c.send(c.codec.mission_count_encode(1, 1, len(wps), 0))
        for _ in wps:
            req = await c.recv("MISSION_REQUEST_INT")
            n, e = wps[req.seq]
            lat = round((lat0 + n / 111_200) * 1e7)
            lon = round((lon0 + e / (111_200 * math.cos(math.radians(lat0)))) * 1e7)
            c.send(
                c.codec.mission_item_int_encode(
                    1,
                    1,
                    req.seq,
                    mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    mav.MAV_CMD_NAV_WAYPOINT,
                    0,
                    1,
                    0,
                    0,
                    0,
                    math.nan,
                    lat,
                    lon,
                    20.0,
                    0,
                )
            )
        ack = await c.recv("MISSION_ACK")
        assert ack.type == mav.MAV_MISSION_ACCEPTED
        assert await c.command(mav.MAV_CMD_MISSION_START, 0) == mav.MAV_RESULT_ACCEPTED
        last = len(wps) - 1
        reached = await c.recv("MISSION_ITEM_REACHED", 30, lambda m: m.seq == last)
        assert reached.seq == last
        np.testing.assert_allclose(ap.vehicle.pos[:2], [60, 60], atol=3.0)
        # Download it back.
        c.send(c.codec.mission_request_list_encode(1, 1, 0))
        assert (await c.recv("MISSION_COUNT")).count == len(wps)
        c.close()


async def test_set_message_interval_changes_the_rate_in_vehicle_time(px4):
    ap, c = px4
    assert await c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 200_000) == 0  # 5 Hz
    await c.recv("GLOBAL_POSITION_INT")
    t0, n0 = ap.t_s, c.counts["GLOBAL_POSITION_INT"]
    await ap.run_for(4.0)
    rate = (c.counts["GLOBAL_POSITION_INT"] - n0) / (ap.t_s - t0)
    assert rate == pytest.approx(5.0, abs=0.5)
    assert await c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 33, -1) == 0
    assert await c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000) == mav.MAV_RESULT_DENIED


async def test_a_setpoint_beyond_the_load_factor_is_flown_at_the_limit():
    async with MockAutopilot(scenario("px4", start="airborne"), speedup=20) as ap:
        c = Client(f"udpout:{ap.address[0]}:{ap.address[1]}")
        await c.recv("HEARTBEAT")
        await stream(ap, c, (10.0, 0.0, 0.0), 0.3)
        assert await c.command(mav.MAV_CMD_DO_SET_MODE, 129, 6, 0) == 0
        await stream(ap, c, (10.0, 0.0, 0.0), 6.0)
        ap.vehicle.max_load_factor_seen_g = 0.0
        await stream(ap, c, (0.0, 10.0, 0.0), 6.0)  # a 90 degree turn at once
        assert 0.45 < ap.vehicle.max_load_factor_seen_g <= 0.5 + 1e-9
        c.close()


async def test_speedup_1_and_20_fly_the_same_trajectory():
    # Compared from the moment OFFBOARD is in: the command's round trip takes wall time, which
    # at 20x on a busy host is a varying stretch of vehicle time flown on the first setpoint;
    # the setpoints after it are paced on vehicle time.
    tracks = []
    for speedup in (1.0, 20.0):
        async with MockAutopilot(scenario("px4", start="airborne"), speedup=speedup) as ap:
            c = Client(f"udpout:{ap.address[0]}:{ap.address[1]}")
            await c.recv("HEARTBEAT")
            await stream(ap, c, (4.0, 0.0, 0.0), 0.3)
            assert await c.command(mav.MAV_CMD_DO_SET_MODE, 129, 6, 0) == 0
            await stream(ap, c, (4.0, 0.0, 0.0), 1.5)
            start = ap.vehicle.pos.copy()
            await stream(ap, c, (0.0, -4.0, -1.0), 1.5)
            tracks.append(ap.vehicle.pos - start)
            c.close()
    np.testing.assert_allclose(tracks[0], tracks[1], atol=0.5)


async def test_bad_input_is_ignored_or_nacked_never_a_crash(px4):
    ap, c = px4
    c.raw(b"\xfd\x09\x00\x00\x00garbage that is no frame" + bytes(range(256)))
    good = c.codec.heartbeat_encode(6, 8, 0, 0, 0).pack(c.codec)
    c.raw(good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]]))  # CRC broken
    c.send(
        c.codec.set_position_target_local_ned_encode(
            0, 1, 1, 1, 0x09C7, 0, 0, 0, math.nan, 0, 0, 0, 0, 0, 0, 0
        )
    )
    c.send(
        c.codec.set_position_target_local_ned_encode(
            0, 1, 1, 1, 0x09C7, 0, 0, 0, math.inf, 0, 0, 0, 0, 0, 0, 0
        )
    )
    c.send(c.codec.command_long_encode(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0))
    ack = await c.recv("COMMAND_ACK")
    assert ack.command == 31999 and ack.result == mav.MAV_RESULT_UNSUPPORTED
    c.send(
        c.codec.command_long_encode(7, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    )  # for another system: not ours
    await ap.run_for(1.5)
    assert ap.stats["bad_frames"] >= 1
    assert ap.stats["ignored_setpoints"] == 2 and ap.stack.setpoint is None
    assert ap.stats["handler_errors"] == 0
    assert not ap.armed
    hb = await c.recv("HEARTBEAT")  # still alive
    assert hb.get_srcSystem() == 1


async def test_adsb_reports_carry_the_intruder_in_mavlink_units(px4):
    ap, c = px4
    m = await c.recv("ADSB_VEHICLE")
    truth = ap.traffic.intruders[0]
    lat, _, alt = ap.config.home
    assert m.ICAO_address == truth.icao and m.callsign.strip() == "X1"
    assert m.flags & mav.ADSB_FLAGS_VALID_COORDS and m.flags & mav.ADSB_FLAGS_VALID_VELOCITY
    assert m.altitude_type == mav.ADSB_ALTITUDE_TYPE_GEOMETRIC
    assert m.altitude == pytest.approx((alt + 40) * 1000, abs=500)  # mm AMSL
    assert m.heading == 18000  # flying south, cdeg
    assert m.hor_velocity == 1000 and m.ver_velocity == 0  # cm/s
    assert abs(m.lat - round((lat + truth.position_m[0] / 111_200) * 1e7)) < 3000
    assert m.get_srcSystem() == 1  # the autopilot's own ids, as ArduPilot does


async def test_pilot_takeover_switches_mode_as_the_rc_would():
    async with MockAutopilot(scenario("ardupilot", start="airborne"), speedup=20) as ap:
        c = Client(f"udpout:{ap.address[0]}:{ap.address[1]}")
        await c.recv("HEARTBEAT")
        assert await c.command(mav.MAV_CMD_DO_SET_MODE, 1, 4) == 0
        ap.pilot_takeover("LOITER")
        hb = await c.recv("HEARTBEAT", where=lambda m: m.custom_mode == 5)
        assert mavutil.mode_mapping_acm[hb.custom_mode] == "LOITER"
        assert ap.stack.mode_source == "pilot"
        c.close()


async def test_every_frame_in_and_out_is_recorded_to_a_readable_tlog(tmp_path):
    path = tmp_path / "rec.tlog"
    async with MockAutopilot(scenario("px4"), speedup=20, record=path) as ap:
        c = Client(f"udpout:{ap.address[0]}:{ap.address[1]}")
        await c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        await ap.run_for(2.0)
        c.close()
    log = mavutil.mavlink_connection(str(path))
    seen = {}
    while (m := log.recv_match()) is not None:
        key = (m.get_srcSystem(), m.get_type())
        seen[key] = seen.get(key, 0) + 1
    assert seen[(1, "HEARTBEAT")] >= 2 and seen[(1, "COMMAND_ACK")] == 1
    assert seen[(255, "COMMAND_LONG")] == 1 and seen[(255, "HEARTBEAT")] == 1


async def test_fixed_wing_cannot_hover_and_turns_by_banking():
    async with MockAutopilot(
        scenario("px4", start="airborne", frame="fixed_wing"), speedup=20
    ) as ap:
        c = Client(f"udpout:{ap.address[0]}:{ap.address[1]}")
        hb = await c.recv("HEARTBEAT")
        assert hb.type == mav.MAV_TYPE_FIXED_WING
        await ap.run_for(5)  # holding: an orbit, never a hover
        assert ap.vehicle.speed_m_s >= 14 - 1e-6
        # Velocity setpoints are not a fixed-wing's: ignored. Attitude is.
        c.velocity(0, 0, 0)
        await c.recv("STATUSTEXT", where=lambda m: "fixed-wing" in m.text)
        q = [math.cos(0.3), math.sin(0.3), 0, 0]  # 34 deg right bank
        ap.vehicle.max_load_factor_seen_g = 0.0
        for _ in range(3):
            c.send(c.codec.set_attitude_target_encode(0, 1, 1, 0b111, q, 0, 0, 0, 0.5))
            await ap.run_for(0.1)
        assert await c.command(mav.MAV_CMD_DO_SET_MODE, 129, 6, 0) == 0
        h0 = ap.vehicle.yaw
        for _ in range(40):
            c.send(c.codec.set_attitude_target_encode(0, 1, 1, 0b111, q, 0, 0, 0, 0.5))
            await ap.run_for(0.1)
        turned = (ap.vehicle.yaw - h0) % (2 * math.pi)
        assert 0.5 < turned < math.pi  # right turn
        assert ap.vehicle.max_load_factor_seen_g <= 1.0 + 1e-9
        assert abs(ap.vehicle.roll) <= math.radians(35) + 1e-6
        assert ap.vehicle.speed_m_s >= 14 - 1e-6
        c.close()


def test_the_tlog_writer_stamps_each_frame_with_big_endian_microseconds(tmp_path):
    from sitl_mock.tlog import TlogWriter

    frame = mav.MAVLink(None, 1, 1).heartbeat_encode(6, 8, 0, 0, 0).pack(mav.MAVLink(None, 1, 1))
    writer = TlogWriter(tmp_path / "sub" / "one.tlog")
    writer.write(frame, wall_time_s=1_700_000_000.25)
    writer.close()
    writer.close()
    raw = (tmp_path / "sub" / "one.tlog").read_bytes()
    assert struct.unpack(">Q", raw[:8])[0] == 1_700_000_000_250_000
    assert raw[8:] == frame and writer.frames == 1
    m = mavutil.mavlink_connection(str(tmp_path / "sub" / "one.tlog")).recv_match()
    assert m.get_type() == "HEARTBEAT" and m._timestamp == pytest.approx(1_700_000_000.25)
