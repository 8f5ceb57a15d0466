"""Ingest of the track sources beyond ADS-B: Remote ID, UTM and the proximity sensors.

Each message from the wire (packed and parsed by pymavlink): good values in SI, every special
value, and bad values rejected, counted and named by their field.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.ingest import Ingest, IngestSettings, TrafficReport
from companion.core.scene import TrackSource
from companion.core.sources import ObstacleFrame, ObstaclePoint, ObstacleScan, id_number

MAC = [0x02, 0x4D, 0x4F, 0x43, 0x4B, 0x01] + [0] * 14
RID = "RID-024D4F434B01"
UTC_S = 1_735_693_200.0 + 1234.5  # 2025-01-01 01:20:34.5 UTC
GEOID_M = 47.3


def wire(msg, system=1, component=1):
    """``msg`` as it arrives: packed by (system, component), parsed."""
    codec = mav.MAVLink(None, system, component)
    return mav.MAVLink(None, 0, 0).parse_buffer(msg.pack(codec))[0]


def locked(**settings) -> Ingest:
    """Ingest locked onto the autopilot (1, 1), at boot time 100 s, knowing UTC and the
    geoid separation from the autopilot's SYSTEM_TIME and GPS_RAW_INT."""
    ing = Ingest(IngestSettings(target_system=1, **settings))
    ing(wire(mav.MAVLink_heartbeat_message(2, 12, 129, 0, 4, 3)))
    assert ing.locked
    ing(wire(mav.MAVLink_system_time_message(int(UTC_S * 1e6), 100_000)))
    gps = mav.MAVLink_gps_raw_int_message(
        100_000_000, 3, 473977420, 85455940, 500_000, 80, 120, 0, 0, 14,
        round((500 + GEOID_M) * 1000),
    )  # fmt: skip
    ing(wire(gps))
    return ing


def remote_id(**over):
    f = dict(
        target_system=0,
        target_component=0,
        id_or_mac=MAC,
        status=mav.MAV_ODID_STATUS_AIRBORNE,
        direction=9000,
        speed_horizontal=800,
        speed_vertical=100,
        latitude=473987420,
        longitude=85455940,
        altitude_barometric=505.0,
        altitude_geodetic=547.3,
        height_reference=mav.MAV_ODID_HEIGHT_REF_OVER_TAKEOFF,
        height=30.0,
        horizontal_accuracy=mav.MAV_ODID_HOR_ACC_3_METER,
        vertical_accuracy=mav.MAV_ODID_VER_ACC_3_METER,
        barometer_accuracy=mav.MAV_ODID_VER_ACC_10_METER,
        speed_accuracy=mav.MAV_ODID_SPEED_ACC_1_METERS_PER_SECOND,
        timestamp=(UTC_S - 2.5) % 3600.0,
        timestamp_accuracy=mav.MAV_ODID_TIME_ACC_0_2_SECOND,
    )
    f.update(over)
    # From an on-board receiver: the vehicle's own system, an ODID transceiver component.
    return wire(mav.MAVLink_open_drone_id_location_message(*f.values()), 1, 236)


def only(events):
    assert len(events) == 1, events
    return events[0]


# ----- OPEN_DRONE_ID_LOCATION ---------------------------------------------------------------


def test_remote_id_report_in_si_with_its_accuracies_and_age():
    ing = locked()
    r = only(ing(remote_id()))
    assert isinstance(r, TrafficReport) and r.source is TrackSource.REMOTE_ID
    assert r.id == RID and r.number == id_number(RID)
    assert (r.lat_deg, r.lon_deg) == (47.398742, 8.545594)
    # Geodetic (WGS-84) brought to mean sea level by the autopilot's geoid separation.
    assert r.alt_source == "geodetic" and r.alt_m == pytest.approx(500.0, abs=1e-3)
    np.testing.assert_allclose(r.velocity_m_s, [0.0, 8.0, -1.0], atol=1e-9)  # east, climbing
    assert r.horizontal_accuracy_m == pytest.approx(3.0 / 2.448)
    assert r.vertical_accuracy_m == pytest.approx(3.0 / 1.96)
    assert r.speed_accuracy_m_s == pytest.approx(1.0 / 1.96)
    assert r.age_s == pytest.approx(2.5, abs=1e-3)
    assert ing.stats.rejected == {}


def test_remote_id_special_values():
    ing = locked()
    baro = only(ing(remote_id(altitude_geodetic=-1000.0)))
    assert baro.alt_source == "barometric" and baro.alt_m == 505.0
    assert baro.vertical_accuracy_m == pytest.approx(10.0 / 1.96)  # barometer_accuracy's
    neither = only(ing(remote_id(altitude_geodetic=-1000.0, altitude_barometric=-1000.0)))
    assert (
        neither.alt_m is None and neither.alt_source == "" and neither.vertical_accuracy_m is None
    )
    assert only(ing(remote_id(direction=36100))).velocity_m_s is None
    assert only(ing(remote_id(speed_horizontal=25500))).velocity_m_s is None
    hover = only(ing(remote_id(speed_horizontal=0, direction=36100, speed_vertical=-50)))
    np.testing.assert_allclose(hover.velocity_m_s, [0.0, 0.0, 0.5])
    level = only(ing(remote_id(speed_vertical=6300)))
    assert level.velocity_m_s[2] == 0.0
    fast = only(ing(remote_id(speed_horizontal=25425, direction=0)))  # "at least 254.25 m/s"
    assert fast.velocity_m_s[0] == pytest.approx(254.25)
    unknown = only(ing(remote_id(horizontal_accuracy=0, vertical_accuracy=0, speed_accuracy=0)))
    assert (unknown.horizontal_accuracy_m, unknown.vertical_accuracy_m) == (None, None)
    assert unknown.speed_accuracy_m_s is None
    assert only(ing(remote_id(timestamp=float(0xFFFF)))).age_s == 0.0
    # Across the hour: stamped at 59:59.0 of the hour before, read at 20:34.5.
    wrap = only(ing(remote_id(timestamp=(UTC_S - 1234.5 - 1.0) % 3600.0)))
    assert wrap.age_s == pytest.approx(1235.5, abs=1e-3)
    # Ahead of the vehicle's UTC within the stamp's accuracy: clocks differ, age 0.
    assert only(ing(remote_id(timestamp=(UTC_S + 0.1) % 3600.0))).age_s == 0.0
    assert ing.stats.rejected == {}
    # Every status is a drone where it says: ground, emergency, Remote ID failure.
    for status in range(5):
        assert only(ing(remote_id(status=status))).id == RID


def test_remote_id_without_utc_or_geoid_takes_age_zero_and_the_altitude_as_given():
    ing = Ingest()
    r = only(ing(remote_id()))
    assert r.age_s == 0.0 and r.alt_m == pytest.approx(547.3, abs=1e-3)


def test_remote_id_of_the_vehicle_itself_is_dropped():
    ing = locked(ownship_remote_id="024D4F434B01")
    assert ing(remote_id()) == [] and ing.stats.own_remote_id == 1
    assert ing(remote_id(id_or_mac=[0] * 20)) == [] and ing.stats.own_remote_id == 2
    serial = list(b"1581F5FJD239C00DW22E")
    assert only(ing(remote_id(id_or_mac=serial))).id == "RID-1581F5FJD239C00DW22E"


@pytest.mark.parametrize(
    ("fieldname", "over"),
    [
        ("latitude/longitude", dict(latitude=0, longitude=0)),
        ("latitude", dict(latitude=950_000_000)),
        ("longitude", dict(longitude=-1_900_000_000)),
        ("direction", dict(direction=36050)),
        ("speed_horizontal", dict(speed_horizontal=26000)),
        ("speed_vertical", dict(speed_vertical=-7000)),
        ("altitude_geodetic", dict(altitude_geodetic=30_000.0)),
        ("altitude_geodetic", dict(altitude_geodetic=math.nan)),
        ("altitude_barometric", dict(altitude_barometric=-2000.0)),
        ("timestamp", dict(timestamp=4000.0)),
    ],
)
def test_impossible_remote_id_values_are_rejected_counted_and_named(fieldname, over, caplog):
    ing = locked()
    assert ing(remote_id(**over)) == []
    assert ing.stats.rejected == {("OPEN_DRONE_ID_LOCATION", fieldname): 1}
    assert f"field={fieldname}" in caplog.text and RID in caplog.text


def test_remote_id_speed_over_the_track_limit_and_odd_fields_are_counted():
    ing = locked(max_track_speed_m_s=50.0)
    assert ing(remote_id(speed_horizontal=6000)) == []
    assert ing.stats.rejected == {("OPEN_DRONE_ID_LOCATION", "speed_horizontal"): 1}
    # A class the enum does not have, or a stamp far ahead: counted, the report stands.
    r = only(ing(remote_id(horizontal_accuracy=13, timestamp=(UTC_S + 30.0) % 3600.0)))
    assert r.horizontal_accuracy_m is None and r.age_s == 0.0
    assert ing.stats.rejected[("OPEN_DRONE_ID_LOCATION", "horizontal_accuracy")] == 1
    assert ing.stats.rejected[("OPEN_DRONE_ID_LOCATION", "timestamp")] == 1


# ----- UTM_GLOBAL_POSITION ------------------------------------------------------------------

UAS_ID = [0xA5, 0x5A, 0xA0, 0x00, 0x01] + [0] * 13
UTM = "UTM-A55AA00001"
ALL_FLAGS = (
    mav.UTM_DATA_AVAIL_FLAGS_TIME_VALID
    | mav.UTM_DATA_AVAIL_FLAGS_UAS_ID_AVAILABLE
    | mav.UTM_DATA_AVAIL_FLAGS_POSITION_AVAILABLE
    | mav.UTM_DATA_AVAIL_FLAGS_ALTITUDE_AVAILABLE
    | mav.UTM_DATA_AVAIL_FLAGS_RELATIVE_ALTITUDE_AVAILABLE
    | mav.UTM_DATA_AVAIL_FLAGS_HORIZONTAL_VELO_AVAILABLE
    | mav.UTM_DATA_AVAIL_FLAGS_VERTICAL_VELO_AVAILABLE
)


def utm(system=100, component=1, **over):
    f = dict(
        time=int((UTC_S - 0.75) * 1e6),
        uas_id=UAS_ID,
        lat=473987420,
        lon=85465940,
        alt=round((530 + GEOID_M) * 1000),
        relative_alt=30_000,
        vx=-800,
        vy=0,
        vz=-150,
        h_acc=1500,
        v_acc=3000,
        vel_acc=50,
        next_lat=0,
        next_lon=0,
        next_alt=0,
        update_rate=50,
        flight_state=mav.UTM_FLIGHT_STATE_AIRBORNE,
        flags=ALL_FLAGS,
    )
    f.update(over)
    return wire(mav.MAVLink_utm_global_position_message(*f.values()), system, component)


def test_utm_report_in_si_with_its_sigmas_and_age():
    ing = locked()
    r = only(ing(utm()))
    assert r.source is TrackSource.UTM and r.id == UTM and r.number == id_number(UTM)
    assert (r.lat_deg, r.lon_deg) == (47.398742, 8.546594)
    assert r.alt_m == pytest.approx(530.0, abs=1e-3) and r.alt_source == "geodetic"
    np.testing.assert_allclose(r.velocity_m_s, [-8.0, 0.0, -1.5])
    assert (r.horizontal_accuracy_m, r.vertical_accuracy_m, r.speed_accuracy_m_s) == (
        1.5,
        3.0,
        0.5,
    )
    assert r.age_s == pytest.approx(0.75, abs=1e-3)
    assert ing.stats.rejected == {}


def test_utm_fields_are_used_only_with_their_flags():
    ing = locked()
    no_alt = only(ing(utm(flags=ALL_FLAGS & ~mav.UTM_DATA_AVAIL_FLAGS_ALTITUDE_AVAILABLE)))
    assert no_alt.alt_m is None and no_alt.vertical_accuracy_m is None
    flat = only(ing(utm(flags=ALL_FLAGS & ~mav.UTM_DATA_AVAIL_FLAGS_VERTICAL_VELO_AVAILABLE)))
    np.testing.assert_allclose(flat.velocity_m_s, [-8.0, 0.0, 0.0])
    no_vel = only(ing(utm(flags=ALL_FLAGS & ~mav.UTM_DATA_AVAIL_FLAGS_HORIZONTAL_VELO_AVAILABLE)))
    assert no_vel.velocity_m_s is None
    untimed = only(ing(utm(flags=ALL_FLAGS & ~mav.UTM_DATA_AVAIL_FLAGS_TIME_VALID, time=0)))
    assert untimed.age_s == 0.0
    # A zero standard deviation is unspecified, not exact.
    zero = only(ing(utm(h_acc=0, v_acc=0, vel_acc=0)))
    assert (zero.horizontal_accuracy_m, zero.vertical_accuracy_m, zero.speed_accuracy_m_s) == (
        None,
        None,
        None,
    )
    assert ing.stats.rejected == {}


@pytest.mark.parametrize(
    ("fieldname", "over"),
    [
        ("uas_id", dict(flags=ALL_FLAGS & ~mav.UTM_DATA_AVAIL_FLAGS_UAS_ID_AVAILABLE)),
        ("uas_id", dict(uas_id=[0] * 18)),
        ("flags", dict(flags=ALL_FLAGS & ~mav.UTM_DATA_AVAIL_FLAGS_POSITION_AVAILABLE)),
        ("lat/lon", dict(lat=0, lon=0)),
        ("lat", dict(lat=-950_000_000)),
        ("alt", dict(alt=40_000_000)),
        ("vx/vy/vz", dict(vx=32000, vy=32000)),
    ],
)
def test_impossible_utm_values_are_rejected_counted_and_named(fieldname, over):
    ing = locked(max_track_speed_m_s=350.0)
    assert ing(utm(**over)) == []
    assert ing.stats.rejected == {("UTM_GLOBAL_POSITION", fieldname): 1}


def test_utm_of_the_vehicle_itself_is_dropped_wherever_it_comes_from():
    ing = locked()
    assert ing(utm(system=1, component=1)) == [] and ing.stats.own_utm == 1  # the autopilot's
    assert ing(utm(system=200, component=1)) == [] and ing.stats.own_utm == 2  # relayed
    other = [0x11] * 18
    assert only(ing(utm(system=1, component=191, uas_id=other))).id == "UTM-" + "11" * 18


def test_utm_time_ahead_of_the_vehicle_is_counted_and_read_as_now():
    ing = locked()
    r = only(ing(utm(time=int((UTC_S + 5.0) * 1e6))))
    assert r.age_s == 0.0 and ing.stats.rejected == {("UTM_GLOBAL_POSITION", "time"): 1}


# ----- OBSTACLE_DISTANCE, OBSTACLE_DISTANCE_3D ----------------------------------------------


def scan(component=158, **over):
    distances = [1000, 0, 4001, 0xFFFF] + [0xFFFF] * 68
    f = dict(
        time_usec=0,
        sensor_type=mav.MAV_DISTANCE_SENSOR_LASER,
        distances=distances,
        increment=5,
        min_distance=20,
        max_distance=4000,
        increment_f=0.0,
        angle_offset=-10.0,
        frame=mav.MAV_FRAME_BODY_FRD,
    )
    f.update(over)
    return wire(mav.MAVLink_obstacle_distance_message(*f.values()), 1, component)


def test_obstacle_distance_in_si_with_its_special_values():
    ing = locked()
    s = only(ing(scan()))
    assert isinstance(s, ObstacleScan) and s.sensor == 158 and s.frame is ObstacleFrame.BODY
    assert len(s.bearing_rad) == 72
    np.testing.assert_allclose(np.degrees(s.bearing_rad[:4]), [-10.0, -5.0, 0.0, 5.0])
    assert s.distance_m[0] == 10.0  # cm -> m
    assert s.distance_m[1] == 0.0  # touching the sensor: an obstacle
    assert math.isinf(s.distance_m[2])  # max_distance + 1: nothing there
    assert np.isnan(s.distance_m[3:]).all()  # UINT16_MAX: unknown
    assert (s.min_distance_m, s.max_distance_m) == (0.2, 40.0)
    assert s.t_boot_s is None  # a companion's boot clock is not the autopilot's
    assert ing.stats.rejected == {}


def test_obstacle_distance_frames_increments_and_times():
    ing = locked()
    assert only(ing(scan(frame=mav.MAV_FRAME_GLOBAL))).frame is ObstacleFrame.UNSET
    assert only(ing(scan(frame=mav.MAV_FRAME_LOCAL_NED))).frame is ObstacleFrame.NORTH
    fine = only(ing(scan(increment=5, increment_f=-2.5, angle_offset=0.0)))
    np.testing.assert_allclose(np.degrees(fine.bearing_rad[:3]), [0.0, -2.5, -5.0])  # ccw
    assert len(only(ing(scan(increment=10))).bearing_rad) == 36  # one turn at most
    # The autopilot's own stamp is its boot time; a UNIX stamp goes through its UTC.
    own = only(ing(scan(component=1, time_usec=99_500_000)))
    assert own.t_boot_s == pytest.approx(99.5)
    unix = only(ing(scan(time_usec=int((UTC_S - 0.2) * 1e6))))
    assert unix.t_boot_s == pytest.approx(99.8, abs=1e-6)
    assert ing.stats.rejected == {}


@pytest.mark.parametrize(
    ("fieldname", "over"),
    [
        ("frame", dict(frame=mav.MAV_FRAME_BODY_NED)),
        ("increment_f", dict(increment=0, increment_f=0.0)),
        ("increment_f", dict(increment_f=math.inf)),
        ("angle_offset", dict(angle_offset=math.nan)),
        ("max_distance", dict(max_distance=0)),
        ("max_distance", dict(min_distance=500, max_distance=400)),
    ],
)
def test_unreadable_obstacle_distance_is_rejected_counted_and_named(fieldname, over):
    ing = locked()
    assert ing(scan(**over)) == []
    assert ing.stats.rejected == {("OBSTACLE_DISTANCE", fieldname): 1}


def test_a_distance_that_is_no_range_is_counted_and_only_its_element_unused():
    ing = locked()
    s = only(ing(scan(distances=[1000, 5000] + [0xFFFF] * 70)))
    assert s.distance_m[0] == 10.0 and np.isnan(s.distance_m[1])
    assert ing.stats.rejected == {("OBSTACLE_DISTANCE", "distances"): 1}


def test_scans_are_read_only_from_the_vehicles_own_system():
    ing = locked()
    other = wire(mav.MAVLink_obstacle_distance_message(0, 0, [100] * 72, 5, 20, 4000), 7, 158)
    assert ing(other) == [] and ing.stats.foreign_obstacles == 1
    assert Ingest()(scan()) == []  # nobody's own system before the autopilot is known


def point(component=158, **over):
    f = dict(
        time_boot_ms=5000,
        sensor_type=mav.MAV_DISTANCE_SENSOR_INFRARED,
        frame=mav.MAV_FRAME_BODY_FRD,
        obstacle_id=7,
        x=6.0,
        y=-2.0,
        z=0.5,
        min_distance=0.3,
        max_distance=20.0,
    )
    f.update(over)
    return wire(mav.MAVLink_obstacle_distance_3d_message(*f.values()), 1, component)


def test_obstacle_distance_3d_in_si():
    ing = locked()
    p = only(ing(point()))
    assert isinstance(p, ObstaclePoint) and p.frame is ObstacleFrame.BODY
    np.testing.assert_allclose(p.offset_m, [6.0, -2.0, 0.5])
    assert (p.obstacle_id, p.scan_ms, p.sensor, p.t_boot_s) == (7, 5000, 158, None)
    assert only(ing(point(obstacle_id=0xFFFF))).obstacle_id is None
    offset = only(ing(point(frame=mav.MAV_FRAME_LOCAL_OFFSET_NED)))
    assert offset.frame is ObstacleFrame.NORTH
    assert only(ing(point(component=1, time_boot_ms=99_000))).t_boot_s == 99.0
    assert ing.stats.rejected == {}


@pytest.mark.parametrize(
    ("fieldname", "over"),
    [
        ("frame", dict(frame=mav.MAV_FRAME_GLOBAL)),
        ("x/y/z", dict(x=30.0)),  # beyond max_distance
        ("x/y/z", dict(x=0.1, y=0.0, z=0.0)),  # inside min_distance
        ("x/y/z", dict(x=0.0, y=0.0, z=0.0, min_distance=0.0)),
        ("x/y/z", dict(y=math.nan)),
    ],
)
def test_unreadable_obstacle_distance_3d_is_rejected_counted_and_named(fieldname, over):
    ing = locked()
    assert ing(point(**over)) == []
    assert ing.stats.rejected == {("OBSTACLE_DISTANCE_3D", fieldname): 1}
