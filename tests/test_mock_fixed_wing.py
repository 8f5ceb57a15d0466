"""The mock's fixed-wing reads the companion's setpoints the autopilot's way, per flavour: what
ArduPlane's GUIDED and PX4's fixed-wing OFFBOARD do with each (docs/fixed-wing.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_mock import MockAutopilot, mock_config_from_dict
from sitl_mock.fw_offboard import attitude_axes
from tests.mavclient import Client

G = 9.80665
SPEEDUP = 20.0
QUIET = {"ATTITUDE": 2, "GLOBAL_POSITION_INT": 2, "LOCAL_POSITION_NED": 0, "VFR_HUD": 1}
"""Telemetry kept low: the client reads every message, and an ACK must not wait behind them."""
GUIDED = 15
OFFBOARD = 6 << 16
MIN_SPEED, MAX_SPEED, CRUISE = 15.0, 28.0, 22.0


def plane(flavour: str, course_deg: float = 90.0, **mock):
    """A fixed-wing at 100 m, 22 m/s on ``course_deg``: the numbers of the ArduPlane 4.6 SITL
    flight the old attitude setpoints were flown on (15-28 m/s, 1 g, 35 deg of bank)."""
    c = math.radians(course_deg)
    data = {
        "duration_s": 600,
        "ownship": {
            "position_m": [0, 0, -100],
            "velocity_m_s": [CRUISE * math.cos(c), CRUISE * math.sin(c), 0],
            "radius_m": 10,
        },
        "intruders": [{"id": "FAR", "position_m": [9000, 0, -100], "velocity_m_s": [0, 0, 0]}],
        "limits": {
            "max_load_factor_g": 1.0,
            "min_speed_m_s": MIN_SPEED,
            "max_speed_m_s": MAX_SPEED,
            "max_climb_rate_m_s": 3,
            "max_descent_rate_m_s": 2,
            "max_tangential_accel_m_s2": 2,
        },
        "mock": {
            "start": "airborne",
            "frame": "fixed_wing",
            "max_bank_deg": 35,
            "rates_hz": QUIET,
            **mock,
        },
    }
    return mock_config_from_dict(data, flavour)


def quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def todays_attitude(command, velocity, tau=1.0):
    """The attitude setpoint the service sent a fixed-wing before it gave turns instead: bank
    for the turn, pitch = the command's flight-path angle, yaw = the present course, thrust =
    the commanded speed mapped onto the speed band (type_mask 0x07)."""
    course = math.atan2(velocity[1], velocity[0])
    normal = np.array([-math.sin(course), math.cos(course)])
    cap = min(G * math.tan(math.radians(35)), G)
    a = max(-cap, min(cap, float((command[:2] - velocity[:2]) @ normal) / tau))
    pitch = math.atan2(-command[2], max(math.hypot(command[0], command[1]), 1e-3))
    speed = float(np.linalg.norm(command))
    thrust = max(0.0, min(1.0, (speed - MIN_SPEED) / (MAX_SPEED - MIN_SPEED)))
    return math.atan2(a, G), pitch, course, thrust


class Flight:
    """What the mock flew, sampled every step (its truth); and a stream sent from the mock's
    own steps (``every_s`` of vehicle time), so that a loaded machine cannot space it out."""

    def __init__(self, ap: MockAutopilot, send=None, every_s: float = 0.05) -> None:
        self.send, self.every_s, self.next_s = send, every_s, ap.t_s
        self.t: list[float] = []
        self.airspeed: list[float] = []
        self.height: list[float] = []
        self.roll: list[float] = []
        self.course: list[float] = []
        self.rudder: list[float] = []
        self.positions: list[np.ndarray] = []
        ap.on_step = self.sample

    def distance(self, point) -> list[float]:
        """Horizontal distance from ``point`` (NED m) at each sample."""
        return [float(np.linalg.norm(p - point[:2])) for p in self.positions]

    def sample(self, ap: MockAutopilot) -> None:
        v = ap.vehicle
        if self.send is not None and ap.t_s >= self.next_s - 1e-9:
            self.send()
            self.next_s += self.every_s
        self.positions.append(v.pos[:2].copy())
        self.t.append(ap.t_s)
        self.airspeed.append(v.airspeed_m_s)
        self.height.append(-float(v.pos[2]))
        self.roll.append(v.roll)
        self.course.append(math.atan2(v.vel[1], v.vel[0]))
        self.rudder.append(v.aero.rudder if v.aero is not None else 0.0)


async def into_guided(ap: MockAutopilot) -> Client:
    c = Client(f"udpout:{ap.address[0]}:{ap.address[1]}")
    await c.recv("HEARTBEAT")
    assert await c.command(mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == mav.MAV_RESULT_ACCEPTED
    return c


async def test_todays_attitude_setpoints_pin_arduplanes_rudder_and_stall_it_out_of_its_height():
    # The avoider asks for a left turn of 30 deg off the present velocity, the speed as
    # measured: the stream the service used to send, read the way ArduPlane reads it.
    async with MockAutopilot(plane("ardupilot"), speedup=SPEEDUP) as ap:
        c = await into_guided(ap)
        c30, s30 = math.cos(math.radians(30)), math.sin(math.radians(30))
        rot = np.array([[c30, s30], [-s30, c30]])  # 30 deg to the left

        def send() -> None:
            v = ap.vehicle.vel.copy()
            command = np.array([*(rot @ v[:2]), v[2]])
            roll, pitch, yaw, thrust = todays_attitude(command, v)
            q = quaternion(roll, pitch, yaw)
            c.send(c.codec.set_attitude_target_encode(0, 1, 1, 0b111, q, 0, 0, 0, thrust))

        flight = Flight(ap, send)
        await ap.run_for(40.0)
        c.close()
    rudder = np.array(flight.rudder[50:])
    assert np.all(np.abs(rudder) == 1.0)  # the course (90 deg and more) read as full rudder
    turned = math.degrees(flight.course[-1] - flight.course[0]) % 360
    assert 30 < turned < 180  # right, while every message asked for a left bank
    assert min(flight.airspeed) < MIN_SPEED - 1  # the open thrust loop ran the speed down
    assert max(flight.height) - min(flight.height) > 40  # and the aircraft out of its height
    assert flight.height[-1] < 100 - 40


async def test_change_heading_turns_within_its_limit_while_tecs_keeps_speed_and_height():
    async with MockAutopilot(plane("ardupilot"), speedup=SPEEDUP) as ap:
        c = await into_guided(ap)
        limit = G * math.tan(math.radians(30))
        cog = mav.HEADING_TYPE_COURSE_OVER_GROUND
        speed, heading = mav.MAV_CMD_GUIDED_CHANGE_SPEED, mav.MAV_CMD_GUIDED_CHANGE_HEADING
        assert await c.command_int(heading, cog, 270.0, limit) == mav.MAV_RESULT_ACCEPTED
        assert await c.command_int(speed, 0, 22, 2) == mav.MAV_RESULT_ACCEPTED
        alt = mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE
        assert await c.command_int(alt, 0, 0, 2, z=488 + 100) == mav.MAV_RESULT_ACCEPTED
        await ap.run_for(3.0)  # GUIDED circled its entry point until the heading came
        flight = Flight(ap)
        await ap.run_for(30.0)
        c.close()
    course = math.degrees(flight.course[-1]) % 360
    assert course == pytest.approx(270, abs=2)  # 180 deg round, the shorter way (left or right)
    assert max(abs(r) for r in flight.roll) <= math.radians(30) + 1e-4  # p3 is a float32
    assert min(flight.airspeed) > MIN_SPEED and max(flight.airspeed) < 22.5
    assert max(abs(h - 100) for h in flight.height) < 2.0


async def test_guided_commands_need_guided_and_command_int_and_sane_values():
    async with MockAutopilot(plane("ardupilot", mode="AUTO", mission_m=[[3000, 0, -100]])) as ap:
        c = Client(f"udpout:{ap.address[0]}:{ap.address[1]}")
        await c.recv("HEARTBEAT")
        heading = mav.MAV_CMD_GUIDED_CHANGE_HEADING
        assert await c.command_int(heading, 0, 90, 5) == mav.MAV_RESULT_FAILED  # in AUTO
        assert await c.command(mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == mav.MAV_RESULT_ACCEPTED
        assert await c.command(heading, 0, 90, 5) == mav.MAV_RESULT_UNSUPPORTED  # COMMAND_LONG
        assert await c.command_int(heading, 0, 360, 5) == mav.MAV_RESULT_DENIED
        assert await c.command_int(heading, 5, 90, 5) == mav.MAV_RESULT_DENIED
        speed = mav.MAV_CMD_GUIDED_CHANGE_SPEED
        assert await c.command_int(speed, 0, MIN_SPEED - 1, 0) == mav.MAV_RESULT_FAILED
        assert await c.command_int(speed, 1, 20, 0) == mav.MAV_RESULT_DENIED  # ground speed
        alt = mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE
        assert await c.command_int(alt, 0, 0, 1, z=0.0) == mav.MAV_RESULT_DENIED
        c.close()


async def test_a_heading_has_no_timeout_until_released_then_guided_circles_its_target():
    async with MockAutopilot(plane("ardupilot", course_deg=0.0), speedup=SPEEDUP) as ap:
        c = await into_guided(ap)
        start = ap.vehicle.pos.copy()
        heading = mav.MAV_CMD_GUIDED_CHANGE_HEADING
        assert await c.command_int(heading, 0, 0.0, 5.0) == mav.MAV_RESULT_ACCEPTED
        await ap.run_for(20.0)  # far longer than any setpoint timeout
        assert ap.vehicle.pos[0] - start[0] > 380  # north, all the way
        assert abs(math.degrees(math.atan2(ap.vehicle.vel[1], ap.vehicle.vel[0]))) < 1
        released = mav.HEADING_TYPE_DEFAULT
        assert await c.command_int(heading, released) == mav.MAV_RESULT_ACCEPTED
        await ap.run_for(60.0)
        # Back round the target GUIDED set when it was entered: WP_LOITER_RAD, or as tight as
        # 35 deg of bank allows at 22 m/s (70 m), and then some for the loop's own error.
        flight = Flight(ap)
        await ap.run_for(20.0)
        c.close()
    radius = ap.stack.params.get("WP_LOITER_RAD")
    assert flight.course  # sampled
    assert all(radius <= d <= 2.2 * radius for d in flight.distance(start))
    assert sum(abs(np.diff(np.unwrap(flight.course)))) > math.pi  # circling


def test_arduplane_takes_the_yaw_whenever_the_attitude_is_used():
    # (roll, pitch, yaw as rudder, throttle) taken from each type_mask (docs/fixed-wing.md).
    assert attitude_axes(0b0000_0111) == (True, True, True, True)  # the old mask: rudder too
    assert attitude_axes(0b1000_0100) == (True, True, False, True)  # 132
    assert attitude_axes(0b1100_0110) == (True, False, False, False)  # 198: roll only
    assert attitude_axes(0b1111_1111) == (False, False, False, False)


async def test_px4_flies_attitude_as_body_angles_and_ignores_the_yaw_in_the_air():
    # Pitch 0 as a body angle on an airframe that flies level at -3.4 deg: a climb. The yaw
    # sent (west) is not flown; thrust is a throttle with no speed hold behind it.
    async with MockAutopilot(plane("px4", course_deg=0.0), speedup=SPEEDUP) as ap:
        c = Client(f"udpout:{ap.address[0]}:{ap.address[1]}")
        await c.recv("HEARTBEAT")
        q = quaternion(0.0, 0.0, math.radians(270))

        def send() -> None:
            c.send(c.codec.set_attitude_target_encode(0, 1, 1, 0b111, q, 0, 0, 0, 0.7))

        flight = Flight(ap, send, every_s=0.1)
        await ap.run_for(0.5)
        assert await c.command(mav.MAV_CMD_DO_SET_MODE, 129, 6, 0) == mav.MAV_RESULT_ACCEPTED
        await ap.run_for(2.0)  # the bank of the hold it came from rolls out
        course, height = flight.course[-1], flight.height[-1]
        await ap.run_for(8.0)
        c.close()
    assert ap.mode == "OFFBOARD"
    assert abs(math.degrees(flight.course[-1] - course)) < 2  # not turned toward the yaw
    assert flight.height[-1] - height > 4  # climbing on a level body pitch


async def test_px4_flies_a_path_with_its_curvature_and_holds_its_altitude():
    # The line through the aircraft along its course, curving right at 3 m/s^2 (radius
    # v^2 / a = 161 m at 22 m/s): the course turns at a / v = 7.8 deg/s.
    async with MockAutopilot(plane("px4", course_deg=0.0), speedup=SPEEDUP) as ap:
        c = Client(f"udpout:{ap.address[0]}:{ap.address[1]}")
        await c.recv("HEARTBEAT")
        home = ap.config.home

        def send() -> None:
            v = ap.vehicle
            course = math.atan2(v.vel[1], v.vel[0])
            n, e = math.cos(course), math.sin(course)
            lat = home[0] + math.degrees(v.pos[0] / 6_367_000)
            lon = home[1] + math.degrees(v.pos[1] / (6_389_000 * math.cos(math.radians(home[0]))))
            c.send(
                c.codec.set_position_target_global_int_encode(
                    0, 1, 1, mav.MAV_FRAME_GLOBAL_INT, 0x0C00, round(lat * 1e7), round(lon * 1e7),
                    home[2] + 100, 22 * n, 22 * e, 0, -3 * e, 3 * n, 0, 0, 0,
                )
            )  # fmt: skip

        flight = Flight(ap, send)
        await ap.run_for(0.4)
        assert await c.command(mav.MAV_CMD_DO_SET_MODE, 129, 6, 0) == mav.MAV_RESULT_ACCEPTED
        await ap.run_for(3.0)  # rolled into the path's curvature
        turned_from = (flight.t[-1], flight.course[-1], len(flight.t))
        await ap.run_for(7.0)
        c.close()
    assert ap.mode == "OFFBOARD"
    rate = ((flight.course[-1] - turned_from[1]) % (2 * math.pi)) / (flight.t[-1] - turned_from[0])
    assert math.degrees(rate) == pytest.approx(math.degrees(3 / 22), rel=0.1)
    assert max(abs(h - 100) for h in flight.height) < 1.5
    bank = max(abs(r) for r in flight.roll[turned_from[2] :])
    assert math.degrees(bank) == pytest.approx(math.degrees(math.atan(3 / G)), abs=1.0)
