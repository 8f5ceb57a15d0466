"""A fixed-wing through the core, in milliseconds: the turn and what each autopilot is sent for
it, the heights and speeds held, the pacing of ArduPlane's commands, and the airframe guard."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.airframe_guard import GuardSettings, GuardState, Limit, Sample, observe
from companion.core.autopilot import LINE_TYPE_MASK, PATH_TYPE_MASK, Adapter
from companion.core.avoider import Action, Decision, Event, State
from companion.core.clock import VehicleClock
from companion.core.fixed_wing import (
    airspeed_target_m_s,
    altitude_step_m,
    heading_target_rad,
    lateral_limit_m_s2,
    turn_of,
)
from companion.core.scene import Ownship, Scene, VehicleStatus
from companion.core.session import Session, SessionSettings
from guidance.frames import G_M_S2
from guidance.limits import VehicleLimits

LIM = VehicleLimits(
    max_load_factor_g=1.0,
    max_speed_m_s=28.0,
    min_speed_m_s=15.0,
    max_climb_rate_m_s=3.0,
    max_descent_rate_m_s=2.0,
    max_tangential_accel_m_s2=2.0,
)
BANK = math.radians(35)
ORIGIN = (47.397742, 8.545594, 488.0)


# ----- the turn, the course target, the speeds and heights held ------------------------------


def test_the_turn_is_the_commands_change_across_the_track_within_bank_and_load_factor():
    north = np.array([22.0, 0.0, 0.0])
    t = turn_of([22.0, 2.0, 0.0], north, 1.0, LIM, BANK)
    assert t.lateral_accel_m_s2 == pytest.approx(2.0) and t.turn_rate_rad_s > 0  # right
    assert t.course_rad == 0.0 and t.ground_speed_m_s == 22.0
    hard_left = turn_of([0.0, -22.0, 0.0], north, 1.0, LIM, BANK)
    cap = G_M_S2 * math.tan(BANK)  # 35 deg of bank is less than the 1 g allowed
    assert lateral_limit_m_s2(LIM, BANK) == pytest.approx(cap)
    assert hard_left.lateral_accel_m_s2 == pytest.approx(-cap)
    assert hard_left.bank_rad == pytest.approx(-BANK)


def test_arduplanes_course_target_leads_by_what_its_heading_loop_makes_the_bank():
    north = np.array([22.0, 0.0, 0.0])
    t = turn_of([22.0, 30.0, 0.0], north, 1.0, LIM, math.radians(30))
    # GUIDED_P 5000: 50 deg of bank per rad of error, so 30 deg of bank needs 0.6 rad.
    assert math.degrees(heading_target_rad(t, 5000.0)) == pytest.approx(30 / 50 * 180 / math.pi)
    left = turn_of([22.0, -30.0, 0.0], north, 1.0, LIM, math.radians(30))
    assert math.degrees(heading_target_rad(left)) == pytest.approx(360 - 34.377, abs=0.01)
    straight = turn_of(north, north, 1.0, LIM, BANK)
    assert heading_target_rad(straight) == 0.0  # the course it flies


def test_the_airspeed_held_keeps_the_stall_margin_and_both_bands():
    assert airspeed_target_m_s(22.0, LIM, 2.0) == 22.0
    assert airspeed_target_m_s(11.2, LIM, 2.0) == 17.0  # never the 11.2 m/s of the old hand-back
    assert airspeed_target_m_s(30.5, LIM, 2.0) == 28.0
    assert airspeed_target_m_s(16.0, LIM, 2.0, (18.0, 25.0)) == 20.0  # the autopilot's floor
    assert airspeed_target_m_s(27.0, LIM, 2.0, (None, 25.0)) == 25.0


def test_the_altitude_held_moves_only_within_the_climb_limits_and_half_the_band():
    assert altitude_step_m(100.0, 100.0, 5.0, 1.0, LIM, 25.0) == 103.0  # climb limit 3 m/s
    assert altitude_step_m(100.0, 100.0, -5.0, 1.0, LIM, 25.0) == 98.0  # descent limit 2 m/s
    assert altitude_step_m(111.0, 100.0, 3.0, 1.0, LIM, 12.5) == 112.5  # the band
    assert altitude_step_m(100.0, 100.0, 0.0, 3.0, LIM, 25.0) == 100.0


# ----- the airframe guard -----------------------------------------------------------------------

GUARD = GuardSettings(min_airspeed_m_s=15.0, max_airspeed_m_s=28.0, max_bank_rad=BANK)


def watch(samples):
    state, found = GuardState(), []
    for s in samples:
        v, state = observe(state, s, GUARD)
        found.append(v)
    return found


def sample(t, airspeed=22.0, altitude=100.0, course=0.0, roll=0.0, wanted=None):
    return Sample(t, airspeed, altitude, 100.0, course, roll, wanted)


def test_a_sustained_low_airspeed_is_a_violation_a_dip_is_not():
    dip = [sample(0.1 * k, airspeed=14.0 if 3 <= k < 8 else 22.0) for k in range(30)]
    assert not any(watch(dip))  # 0.5 s below the floor
    slow = watch([sample(0.1 * k, airspeed=14.0) for k in range(15)])
    assert slow[9] is None and slow[10] is not None  # after airframe_confirm_s (1 s)
    v = slow[10]
    assert (v.limit, v.value, v.bound, v.since_s) == (Limit.AIRSPEED_LOW, 14.0, 15.0, 0.0)
    assert v.text() == "airspeed 14.0 m/s below 15.0"


def test_the_altitude_band_and_the_bank_limit_are_watched():
    low = watch([sample(0.1 * k, altitude=100.0 - 30.0) for k in range(12)])
    assert low[-1].limit is Limit.ALTITUDE and low[-1].value == -30.0
    steep = watch([sample(0.1 * k, roll=math.radians(-50)) for k in range(12)])
    assert steep[-1].limit is Limit.BANK
    assert not any(watch([sample(0.1 * k, roll=math.radians(-44)) for k in range(12)]))


def test_a_turn_asked_for_and_flown_the_other_way_is_not_followed():
    rate = math.radians(10)  # asked: 10 deg/s to the right
    wrong = watch([sample(0.1 * k, course=-0.1 * k * rate, wanted=rate) for k in range(50)])
    # The rate is measured from the second sample on; 4 s of it (turn_follow_timeout_s).
    assert wrong[40] is None and wrong[41].limit is Limit.NOT_FOLLOWING
    right = watch([sample(0.1 * k, course=0.1 * k * rate * 0.8, wanted=rate) for k in range(60)])
    assert not any(right)
    lagging = [sample(0.1 * k, course=0.0, wanted=rate) for k in range(20)]  # a 2 s roll-in
    assert not any(watch(lagging))


# ----- the session: what each autopilot is sent ---------------------------------------------


def session(flavour: str) -> Session:
    s = Session(
        SessionSettings(limits=LIM, max_bank_rad=BANK, velocity_time_constant_s=1.0),
        VehicleClock(),
    )
    s.connected(Adapter(flavour, True), 1)
    return s


def flight(t, velocity=(22.0, 0.0, 0.0), mode="GUIDED", airspeed=21.0):
    own = Ownship(t, np.array([0.0, 0.0, -100.0]), np.array(velocity), airspeed_m_s=airspeed)
    status = VehicleStatus(mode=mode, companion_mode=mode in ("GUIDED", "OFFBOARD"))
    return Scene(t_s=t, ownship=own, vehicle=status, origin=ORIGIN)


def decision(t, action, cmd=(22.0, 5.0, 0.0), state=State.AVOIDING, **kw):
    return Decision(
        t, state, State.CLEAR, Event.THREAT_CONFIRMED, action, "test",
        velocity_cmd_m_s=None if cmd is None else np.array(cmd), **kw,
    )  # fmt: skip


def run(s: Session, t0: float, t1: float, scene: Scene) -> list:
    out = []
    for k in range(round((t1 - t0) / 0.05)):
        s._scene = scene
        out += s.tick(t0 + 0.05 * k)
    return out


def test_arduplane_gets_its_commands_only_in_guided_one_at_a_time_and_again_each_second():
    s = session("ardupilot")
    s.mode_seen("AUTO")
    out = s.decided(decision(0.0, Action.TAKE_OVER), flight(0.0, mode="AUTO"))
    assert [m.get_type() for m in out if m.get_type() != "STATUSTEXT"] == []
    before = run(s, 0.0, 0.3, flight(0.0, mode="AUTO"))
    assert {m.get_type() for m in before} == {"COMMAND_LONG"}  # DO_SET_MODE GUIDED only
    s.mode_seen("GUIDED")
    sent = [m for m in run(s, 0.3, 1.25, flight(0.3)) if m.get_type() == "COMMAND_INT"]
    kinds = [m.command for m in sent]
    assert kinds[:3] == [
        mav.MAV_CMD_GUIDED_CHANGE_HEADING,
        mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE,
        mav.MAV_CMD_GUIDED_CHANGE_SPEED,
    ]
    heading, altitude, speed = sent[:3]
    assert heading.param1 == mav.HEADING_TYPE_COURSE_OVER_GROUND
    # 5 m/s^2 to the right is 27 deg of bank: 0.54 rad of error at GUIDED_P 5000.
    assert heading.param2 == pytest.approx(math.degrees(math.atan(5 / G_M_S2) / 0.8727), abs=0.1)
    assert heading.param3 == pytest.approx(G_M_S2 * math.tan(BANK))
    assert altitude.frame == mav.MAV_FRAME_GLOBAL and altitude.z == pytest.approx(588.0)
    assert altitude.param3 == 2.0  # the slower of the climb and descent limits
    assert (speed.param1, speed.param2) == (mav.SPEED_TYPE_AIRSPEED, 21.0)
    assert len(sent) == 3  # nothing changed: nothing more within the second
    again = [m.command for m in run(s, 1.3, 2.35, flight(1.3)) if m.get_type() == "COMMAND_INT"]
    assert sorted(again) == sorted(kinds[:3])  # each standing command refreshed once


def test_arduplanes_heading_is_sent_again_when_the_turn_asked_for_changes():
    s = session("ardupilot")
    s.mode_seen("GUIDED")
    s.decided(decision(0.0, Action.TAKE_OVER), flight(0.0))
    run(s, 0.0, 0.3, flight(0.0))
    s.decided(decision(0.3, Action.COMMAND, cmd=(22.0, -6.0, 0.0)), flight(0.3))
    out = [m for m in run(s, 0.35, 0.45, flight(0.35)) if m.get_type() == "COMMAND_INT"]
    assert len(out) == 1 and out[0].command == mav.MAV_CMD_GUIDED_CHANGE_HEADING
    assert out[0].param2 > 300  # now left of north


def test_a_stop_in_guided_releases_arduplanes_heading_and_says_so():
    s = session("ardupilot")
    s.mode_seen("GUIDED")
    s.decided(decision(0.0, Action.TAKE_OVER), flight(0.0))
    run(s, 0.0, 0.2, flight(0.0))
    stop = Decision(1.0, State.SUSPENDED, State.AVOIDING, Event.STALE, Action.STOP, "stale")
    out = s.decided(stop, flight(1.0))
    release = [m for m in out if m.get_type() == "COMMAND_INT"]
    assert len(release) == 1 and release[0].param1 == mav.HEADING_TYPE_DEFAULT
    assert any("heading released" in t for t in s.texts)
    assert not [m for m in run(s, 1.0, 3.0, flight(1.0)) if m.get_type() == "COMMAND_INT"]


def test_px4_gets_a_path_through_the_aircraft_curving_with_the_turn_at_the_altitude_held():
    s = session("px4")
    s.mode_seen("MISSION")
    out = s.decided(decision(0.0, Action.TAKE_OVER), flight(0.0, mode="MISSION"))
    path = [m for m in out if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT"]
    assert len(path) == 1  # the prestream starts at once
    p = path[0]
    assert p.coordinate_frame == mav.MAV_FRAME_GLOBAL_INT and p.type_mask == PATH_TYPE_MASK
    assert (p.lat_int, p.lon_int) == (round(ORIGIN[0] * 1e7), round(ORIGIN[1] * 1e7))
    assert p.alt == pytest.approx(588.0)
    assert (p.vx, p.vy, p.vz) == pytest.approx((22.0, 0.0, 0.0))  # the ground speed, north
    assert (p.afx, p.afy) == pytest.approx((0.0, 5.0))  # 5 m/s^2 to the right
    s.decided(decision(0.1, Action.COMMAND, cmd=(22.0, 0.0, 0.0)), flight(0.1))
    straight = run(s, 0.1, 0.2, flight(0.1))
    assert straight[-1].type_mask == LINE_TYPE_MASK  # no curvature to give
