"""Telemetry messages of the mock, built from the flight stack's state (MAVLink units here).

Every builder takes ``t_s``, the autopilot's boot clock (s), for the time stamps."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_mock.flightstack import FlightStack
from sitl_mock.geodesy import ned_to_geodetic
from sitl_mock.modes import Flavour, Frame

SENSORS = (
    mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mav.MAV_SYS_STATUS_SENSOR_GPS
    | mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mav.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mav.MAV_SYS_STATUS_AHRS
    | mav.MAV_SYS_STATUS_SENSOR_BATTERY
)

CAPABILITIES = (
    mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)


def _cdeg(rad: float) -> int:
    return round(math.degrees(rad) % 360.0 * 100) % 36000


class Telemetry:
    """Builds each stream's message for the stack at sim time t_s."""

    def __init__(self, stack: FlightStack, codec) -> None:
        self.stack = stack
        self.codec = codec
        self.boot_status_s = 0.0
        """For this long after boot (s of the boot clock) the heartbeat says MAV_STATE_BOOT."""
        self._geo_cache: tuple[tuple[float, ...], tuple[int, int, float]] | None = None

    def _geo(self) -> tuple[int, int, float]:
        """The vehicle's (lat degE7, lon degE7, altitude m), converted once per position: the
        streams due in one step share it."""
        pos = tuple(float(x) for x in self.stack.vehicle.pos)
        if self._geo_cache is None or self._geo_cache[0] != pos:
            lat, lon, alt = ned_to_geodetic(self.stack.vehicle.pos, self.stack.home)
            geo = (round(float(lat) * 1e7), round(float(lon) * 1e7), float(alt))
            self._geo_cache = (pos, geo)
        return self._geo_cache[1]

    def heartbeat(self, t_s: float):
        s = self.stack
        status = mav.MAV_STATE_ACTIVE if s.armed else mav.MAV_STATE_STANDBY
        if t_s < self.boot_status_s:
            status = mav.MAV_STATE_BOOT
        return self.codec.heartbeat_encode(
            s.table.mav_type,
            s.table.autopilot,
            s.table.base_mode(s.mode, s.armed),
            s.table.custom_mode(s.mode),
            status,
            3,
        )

    def sys_status(self, t_s: float):
        remaining = self._battery_remaining()
        return self.codec.sys_status_encode(
            SENSORS,
            SENSORS,
            SENSORS,
            250,
            round(self._voltage(remaining) * 1000),
            1500 if self.stack.armed else 50,
            remaining,
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def _battery_remaining(self) -> int:
        v = self.stack.vehicle
        return max(0, min(100, round(100 * (1 - v.energy_used_s / v.airframe.battery_capacity_s))))

    @staticmethod
    def _voltage(remaining: int) -> float:
        return 4 * (3.5 + 0.7 * remaining / 100)

    def attitude(self, t_s: float):
        v = self.stack.vehicle
        return self.codec.attitude_encode(
            int(t_s * 1000), v.roll, v.pitch, v.yaw, *(float(r) for r in v.rates)
        )

    def attitude_quaternion(self, t_s: float):
        v = self.stack.vehicle
        cr, sr = math.cos(v.roll / 2), math.sin(v.roll / 2)
        cp, sp = math.cos(v.pitch / 2), math.sin(v.pitch / 2)
        cy, sy = math.cos(v.yaw / 2), math.sin(v.yaw / 2)
        return self.codec.attitude_quaternion_encode(
            int(t_s * 1000),
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            *(float(r) for r in v.rates),
        )

    def global_position_int(self, t_s: float):
        v = self.stack.vehicle
        lat, lon, alt = self._geo()
        return self.codec.global_position_int_encode(
            int(t_s * 1000),
            lat,
            lon,
            round(alt * 1000),
            round(-v.pos[2] * 1000),
            round(v.vel[0] * 100),
            round(v.vel[1] * 100),
            round(v.vel[2] * 100),
            _cdeg(v.yaw),
        )

    def local_position_ned(self, t_s: float):
        v = self.stack.vehicle
        return self.codec.local_position_ned_encode(
            int(t_s * 1000), *(float(x) for x in v.pos), *(float(x) for x in v.vel)
        )

    def vfr_hud(self, t_s: float):
        v = self.stack.vehicle
        ground = math.hypot(v.vel[0], v.vel[1])
        _, _, alt = self._geo()
        throttle = 0 if not self.stack.armed else min(100, 45 + round(ground * 2))
        airspeed = ground
        if v.airframe.frame is Frame.FIXED_WING:
            airspeed = v.airspeed_m_s  # no wind: the speed through the air, climbs included
            if v.aero is not None:
                throttle = round(100 * v.aero.throttle)
        return self.codec.vfr_hud_encode(
            airspeed,
            ground,
            round(math.degrees(v.yaw) % 360) % 360,
            throttle,
            alt,
            -float(v.vel[2]),
        )

    def extended_sys_state(self, t_s: float):
        return self.codec.extended_sys_state_encode(
            mav.MAV_VTOL_STATE_UNDEFINED, self.stack.landed_state
        )

    def home_position(self, t_s: float):
        lat, lon, alt = self.stack.home
        return self.codec.home_position_encode(
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int(t_s * 1e6),
        )

    def gps_raw_int(self, t_s: float):
        v = self.stack.vehicle
        lat, lon, alt = self._geo()
        ground = math.hypot(v.vel[0], v.vel[1])
        cog = _cdeg(math.atan2(v.vel[1], v.vel[0])) if ground > 0.2 else 65535
        return self.codec.gps_raw_int_encode(
            int(t_s * 1e6),
            mav.GPS_FIX_TYPE_3D_FIX,
            lat,
            lon,
            round(alt * 1000),
            80,
            120,
            round(ground * 100),
            cog,
            14,
        )

    def battery_status(self, t_s: float):
        remaining = self._battery_remaining()
        cell = round(self._voltage(remaining) / 4 * 1000)
        used_mah = round(self.stack.vehicle.energy_used_s / 3600 * 15000)
        return self.codec.battery_status_encode(
            0,
            mav.MAV_BATTERY_FUNCTION_ALL,
            mav.MAV_BATTERY_TYPE_LIPO,
            32767,
            [cell] * 4 + [65535] * 6,
            1500 if self.stack.armed else 50,
            used_mah,
            -1,
            remaining,
        )

    def altitude(self, t_s: float):
        v = self.stack.vehicle
        _, _, alt = self._geo()
        h = -float(v.pos[2])
        return self.codec.altitude_encode(int(t_s * 1e6), alt, alt, h, h, math.nan, h)

    def mission_current(self, t_s: float):
        s = self.stack
        return self.codec.mission_current_encode(s.mission_current, len(s.mission))

    def autopilot_version(self):
        s = self.stack
        if s.table.flavour is Flavour.PX4:
            caps = CAPABILITIES | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
            version = (1 << 24) | (15 << 16) | (0 << 8) | mav.FIRMWARE_VERSION_TYPE_OFFICIAL
        else:
            caps = CAPABILITIES | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
            version = (4 << 24) | (5 << 16) | (0 << 8) | mav.FIRMWARE_VERSION_TYPE_OFFICIAL
        return self.codec.autopilot_version_encode(
            caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x4D4F434B, [0] * 18
        )


STREAMS = {
    "HEARTBEAT": Telemetry.heartbeat,
    "SYS_STATUS": Telemetry.sys_status,
    "ATTITUDE": Telemetry.attitude,
    "ATTITUDE_QUATERNION": Telemetry.attitude_quaternion,
    "GLOBAL_POSITION_INT": Telemetry.global_position_int,
    "LOCAL_POSITION_NED": Telemetry.local_position_ned,
    "VFR_HUD": Telemetry.vfr_hud,
    "EXTENDED_SYS_STATE": Telemetry.extended_sys_state,
    "HOME_POSITION": Telemetry.home_position,
    "GPS_RAW_INT": Telemetry.gps_raw_int,
    "BATTERY_STATUS": Telemetry.battery_status,
    "ALTITUDE": Telemetry.altitude,
    "MISSION_CURRENT": Telemetry.mission_current,
}
"""Every stream the mock can send, by message name."""

STREAM_IDS = {getattr(mav, f"MAVLINK_MSG_ID_{name}"): name for name in STREAMS}
