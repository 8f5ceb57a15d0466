"""The mock's proximity sensor and its Remote ID and UTM traffic, read as the standards say
(decoded by pymavlink alone, not by the companion)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_mock import MockConfigError, mock_config_from_dict
from sitl_mock.encounter import Body
from sitl_mock.geodesy import geodetic_to_ned
from sitl_mock.proximity import Obstacle, ProximityConfig, ProximitySensor, wedge_range_m
from sitl_mock.traffic import UTC_AT_START_S, Intruder, Traffic, TrafficConfig

HOME = (47.397742, 8.545594, 488.0)


def decoded(msg, system=1, component=1):
    codec = mav.MAVLink(None, system, component)
    return mav.MAVLink(None, 0, 0).parse_buffer(msg.pack(codec))[0]


# ----- the proximity sensor -----------------------------------------------------------------


def test_the_nearest_surface_in_a_wedge():
    pole = np.array([20.0, 0.0])
    five = math.radians(5.0)
    assert wedge_range_m(pole, 1.0, -five / 2, five / 2) == pytest.approx(19.0)  # centred
    # Beside the wedge: the edge ray grazes the circle further along.
    beside = wedge_range_m(np.array([20.0, 1.5]), 1.0, -five / 2, five / 2)
    d, delta = math.hypot(20.0, 1.5), math.atan2(1.5, 20.0) - five / 2
    assert beside == pytest.approx(d * math.cos(delta) - math.sqrt(1 - (d * math.sin(delta)) ** 2))
    assert wedge_range_m(np.array([20.0, 5.0]), 1.0, -five / 2, five / 2) is None  # missed
    assert wedge_range_m(np.array([-20.0, 0.0]), 1.0, -five / 2, five / 2) is None  # behind
    assert wedge_range_m(np.array([0.5, 0.0]), 1.0, 0.0, five) == 0.0  # inside it


def test_a_scan_is_encoded_as_obstacle_distance_says():
    sensor = ProximitySensor(
        ProximityConfig(sectors=36, increment_deg=10.0, max_distance_m=40.0, min_distance_m=0.5),
        (Obstacle("POLE", np.array([0.0, 25.0]), 1.0),),  # due east
    )
    codec = mav.MAVLink(None, 1, 158)
    facing_east = decoded(sensor.due(0.0, 12.5, np.zeros(3), math.radians(90.0), codec), 1, 158)
    assert facing_east.get_type() == "OBSTACLE_DISTANCE"
    assert facing_east.frame == mav.MAV_FRAME_BODY_FRD and facing_east.time_usec == 12_500_000
    assert (facing_east.increment, facing_east.increment_f) == (10, 10.0)
    assert (facing_east.min_distance, facing_east.max_distance) == (50, 4000)
    d = list(facing_east.distances)
    assert d[0] == 2400  # straight ahead, cm
    assert d[18] == 4001  # behind: nothing within range (max_distance + 1)
    assert d[36:] == [0xFFFF] * 36  # past the sensor's sectors: not used
    assert sensor.due(0.05, 12.55, np.zeros(3), 0.0, codec) is None  # 10 Hz: not yet
    facing_north = sensor.distances_cm(np.zeros(3), 0.0)
    assert facing_north[9] == 2400 and facing_north[0] == 4001  # 90 deg to the right
    north_aligned = ProximitySensor(ProximityConfig(frame="local_ned"), sensor.obstacles)
    scan = decoded(north_aligned.due(0.0, 1.0, np.zeros(3), math.radians(90.0), codec))
    assert scan.frame == mav.MAV_FRAME_LOCAL_NED and scan.distances[18] == 2400  # 90 deg


def test_scenario_keys_for_obstacles_and_the_sensor():
    base = {
        "duration_s": 10,
        "ownship": {"position_m": [0, 0, -30], "velocity_m_s": [8, 0, 0]},
        "intruders": [{"id": "X1", "position_m": [500, 0, -30], "velocity_m_s": [-8, 0, 0]}],
        "mock": {
            "obstacles": [{"id": "POLE", "position_m": [150, 1], "radius_m": 3}],
            "proximity": {"rate_hz": 5, "max_distance_m": 60},
            "report": {"X1": "remote_id"},
        },
    }
    c = mock_config_from_dict(base)
    assert c.obstacles[0].id == "POLE" and c.obstacles[0].radius_m == 3
    assert c.proximity == ProximityConfig(rate_hz=5, max_distance_m=60)
    assert c.report == {"X1": "remote_id"}
    assert mock_config_from_dict({**base, "mock": {}}).proximity is None

    def error(**mock):
        data = copy.deepcopy(base)
        data["mock"].update(mock)
        with pytest.raises(MockConfigError) as info:
            mock_config_from_dict(data)
        return str(info.value)

    assert error(report={"X1": "lidar"}) == (
        "scenario: 'mock.report.X1' = 'lidar': must be one of adsb, system, remote_id, utm"
    )
    assert error(obstacles=[{"position_m": [1, 2, 3]}]) == (
        "scenario: 'mock.obstacles[0].position_m' = [1, 2, 3]: must be [north, east]"
    )
    assert error(proximity={"sectors": 72, "increment_deg": 10}) == (
        "scenario: 'mock.proximity.sectors' = 72: times increment_deg = 10 must not exceed 360 deg"
    )
    assert error(proximity={"min_distance_m": 50, "max_distance_m": 40}) == (
        "scenario: 'mock.proximity.min_distance_m' = 50.0: must be below max_distance_m = 40"
    )
    assert error(proximity={"max_distance_m": 1000}) == (
        "scenario: 'mock.proximity.max_distance_m' = 1000: must be a number above 0 and at most "
        "600 m"
    )


# ----- Remote ID and UTM traffic ------------------------------------------------------------


def traffic(report, velocity=(0.0, -8.0, 1.0)):
    body = Body("X1", np.array([100.0, 200.0, -40.0]), np.array(velocity), 10.0)
    it = Intruder(body, 0xA00001, "X1", report, 100, body.position_m, body.velocity_m_s)
    return Traffic([it], TrafficConfig(rate_hz=2.0), HOME)


def test_remote_id_is_sent_by_the_vehicles_own_receiver_in_the_standards_units():
    ((msg, system, component),) = traffic("remote_id").due_from(10.0, mav.MAVLink(None, 1, 1))
    assert (system, component) == (0, mav.MAV_COMP_ID_ODID_TXRX_1)  # 0: the mock's own system
    r = decoded(msg, 1, component)
    assert list(r.id_or_mac[:6]) == [0x02, 0x4D, 0x4F, 0x43, 0x4B, 0x01] and not any(
        r.id_or_mac[6:]
    )
    assert r.status == mav.MAV_ODID_STATUS_AIRBORNE
    assert r.direction == 27000 and r.speed_horizontal == 800  # west, cdeg and cm/s
    assert r.speed_vertical == -100  # up positive: the intruder descends at 1 m/s
    ned = geodetic_to_ned(r.latitude / 1e7, r.longitude / 1e7, r.altitude_geodetic, HOME)
    np.testing.assert_allclose(ned, [100.0, 200.0, -40.0], atol=0.02)
    assert r.altitude_barometric == pytest.approx(r.altitude_geodetic)
    assert r.height == pytest.approx(40.0, abs=0.01)
    assert r.height_reference == mav.MAV_ODID_HEIGHT_REF_OVER_TAKEOFF
    assert r.horizontal_accuracy == mav.MAV_ODID_HOR_ACC_1_METER
    assert r.timestamp == pytest.approx((UTC_AT_START_S + 10.0) % 3600.0)
    assert r.timestamp_accuracy == mav.MAV_ODID_TIME_ACC_0_1_SECOND
    ((hover, _, _),) = traffic("remote_id", (0.0, 0.0, 0.0)).due_from(0.0, mav.MAVLink(None, 1, 1))
    assert decoded(hover).direction == 36100 and decoded(hover).speed_horizontal == 0


def test_utm_is_sent_as_the_intruders_own_system_with_its_flags_and_sigmas():
    ((msg, system, component),) = traffic("utm").due_from(10.0, mav.MAVLink(None, 1, 1))
    assert (system, component) == (100, mav.MAV_COMP_ID_AUTOPILOT1)
    u = decoded(msg, system, component)
    assert list(u.uas_id[:5]) == [0xA5, 0x5A, 0xA0, 0x00, 0x01]
    assert u.time == round((UTC_AT_START_S + 10.0) * 1e6)
    assert (u.vx, u.vy, u.vz) == (0, -800, 100)  # NED cm/s
    ned = geodetic_to_ned(u.lat / 1e7, u.lon / 1e7, u.alt / 1000.0, HOME)
    np.testing.assert_allclose(ned, [100.0, 200.0, -40.0], atol=0.02)
    assert (u.h_acc, u.v_acc, u.vel_acc) == (1000, 1000, 10)  # standard deviations, mm, cm/s
    assert u.update_rate == 50 and u.flight_state == mav.UTM_FLIGHT_STATE_AIRBORNE
    for flag in (
        mav.UTM_DATA_AVAIL_FLAGS_TIME_VALID,
        mav.UTM_DATA_AVAIL_FLAGS_UAS_ID_AVAILABLE,
        mav.UTM_DATA_AVAIL_FLAGS_POSITION_AVAILABLE,
        mav.UTM_DATA_AVAIL_FLAGS_ALTITUDE_AVAILABLE,
        mav.UTM_DATA_AVAIL_FLAGS_HORIZONTAL_VELO_AVAILABLE,
        mav.UTM_DATA_AVAIL_FLAGS_VERTICAL_VELO_AVAILABLE,
    ):
        assert u.flags & flag
    assert not u.flags & mav.UTM_DATA_AVAIL_FLAGS_NEXT_WAYPOINT_AVAILABLE
