"""Closed-loop properties of the simulated avoidance."""

import math
from dataclasses import replace

import numpy as np
from hypothesis import assume, given
from hypothesis import strategies as st

from companion.evaluation.closed_loop import fly
from companion.offline.simreport import engagements
from guidance.aim import Plane
from guidance.frames import wrap_pi
from guidance.limits import VehicleLimits
from guidance.scenario import AvoidanceSettings, Body, Manoeuvre, Scenario

LIM = VehicleLimits(
    max_load_factor_g=0.5,
    max_speed_m_s=18.0,
    max_climb_rate_m_s=3.0,
    max_descent_rate_m_s=2.0,
    max_tangential_accel_m_s2=4.0,
)


def encounter(t_cpa, miss, speed, heading, own_speed=10.0, radius=(5.0, 10.0), **kw):
    """Ownship north; intruder placed for a closest approach of ``miss`` m at ``t_cpa`` s."""
    own_v = np.array([own_speed, 0.0, 0.0])
    iv = speed * np.array([math.cos(heading), math.sin(heading), 0.0])
    rel = own_v - iv
    u = rel / np.linalg.norm(rel)
    perp = np.array([-u[1], u[0], 0.0])
    return Body("intruder", rel * t_cpa + perp * miss, iv, radius[1], kw.pop("manoeuvres", ())), (
        Body("own", np.zeros(3), own_v, radius[0])
    )


def scenario(intruders, own, duration=60.0, tau=0.3, **avoid):
    # A 5 m margin, and the vehicle taken on the first tick a threat is seen.
    avoid = {"separation_margin_m": 5.0, "alert_confirm_s": 0.0, **avoid}
    return Scenario(
        name="t",
        duration_s=duration,
        step_s=0.05,
        ownship=own,
        intruders=tuple(intruders),
        limits=LIM,
        avoidance=AvoidanceSettings(**avoid),
        velocity_time_constant_s=tau,
    )


def check_result(res):
    radius = res.scenario.protected_radius_m
    assert np.all(res.separation_m.min(axis=0) >= radius), "entered a protected circle"
    assert res.max_load_factor_g <= LIM.max_load_factor_g + 1e-9


@given(
    t_cpa=st.floats(12.0, 30.0),
    miss=st.floats(-14.0, 14.0),
    speed=st.floats(0.0, 12.0),
    heading=st.floats(-math.pi, math.pi),
    own_speed=st.floats(5.0, 14.0),
    margin=st.floats(5.0, 15.0),
)
def test_random_encounters_keep_separation_and_the_limit_and_end_on_the_tangent(
    t_cpa, miss, speed, heading, own_speed, margin
):
    closure = math.hypot(own_speed - speed * math.cos(heading), speed * math.sin(heading))
    assume(closure >= 2.0)
    intruder, own = encounter(t_cpa, miss, speed, heading, own_speed)
    # The feasible envelope: seen in time (well outside the circle) and closing at a real speed.
    assume(np.linalg.norm(intruder.position_m) > 3.0 * (15.0 + margin))
    # Flown to B, not handed back before it once clear: the law's own end is what is checked.
    avoid = dict(separation_margin_m=margin, alert_horizon_s=30.0, early_hand_back=False)
    res = fly(scenario([intruder], own, **avoid))
    recs = engagements(res)
    assert recs, "a collision course must be engaged"
    rec = recs[-1]
    assume(rec.synthesis is not None and rec.synthesis.feasible)
    check_result(res)
    assert rec.reached_s is not None
    i = int(np.argmin(np.abs(res.t_s - rec.reached_s)))
    rel = res.own_vel_m_s[i] - res.obs_vel_m_s[i, 0]
    psi = math.atan2(rel[1], rel[0])
    assert abs(float(wrap_pi(psi - rec.params.theta0_rad))) < 0.02, "not parallel to the tangent"


def test_head_on_hands_back_to_the_cruise_velocity():
    intruder, own = encounter(20.0, 0.0, 8.0, math.pi)
    res = fly(scenario([intruder], own, duration=70.0))
    check_result(res)
    assert res.phase[-1] == "clear" and res.controller.handed_back
    np.testing.assert_allclose(res.own_vel_m_s[-1], own.velocity_m_s, atol=0.05)
    assert engagements(res)[0].aim.side == 1  # tie: right, as the rules of the air


def test_the_simulated_autopilot_tells_the_avoider_its_mission(monkeypatch):
    # The service knows the mission's course (and a multirotor's mission speed) from the
    # autopilot; the simulated one says the same of the mission it flies, its cruise velocity.
    import companion.evaluation.closed_loop as closed_loop

    seen = []
    real = closed_loop.step
    monkeypatch.setattr(
        closed_loop, "step", lambda sc, st, cfg: (seen.append(sc), real(sc, st, cfg))[1]
    )
    intruder, own = encounter(20.0, 0.0, 8.0, math.pi)
    fly(scenario([intruder], own, duration=5.0))
    v = seen[-1].vehicle
    assert v.mission_mode == "MISSION" and v.mission_speed_m_s == 10.0
    np.testing.assert_allclose(v.mission_course * v.mission_speed_m_s, own.velocity_m_s)
    # A fixed-wing's autopilot gives no mission speed: the speed taken at stands for it.
    seen.clear()
    fixed = scenario([intruder], own, duration=5.0)
    fly(replace(fixed, limits=replace(LIM, min_speed_m_s=8.0)))
    assert seen[-1].vehicle.mission_speed_m_s is None
    assert seen[-1].vehicle.mission_course is not None


def test_three_intruders_at_once_all_stay_clear():
    a, own = encounter(18.0, 0.0, 8.0, math.pi)
    b, _ = encounter(18.0, 20.0, 7.0, math.pi / 2)
    c, _ = encounter(20.0, -10.0, 6.0, -math.pi / 2)
    res = fly(scenario([a, b, c], own, duration=70.0))
    check_result(res)
    assert engagements(res)


def test_intruder_turning_mid_avoidance_is_re_engaged_and_missed():
    turn = (Manoeuvre(start_s=6.0, duration_s=4.0, turn_rate_rad_s=-0.25),)
    intruder, own = encounter(20.0, 10.0, 8.0, math.pi - 1.0, manoeuvres=turn)
    res = fly(scenario([intruder], own, duration=70.0))
    check_result(res)


def aloft(body: Body, height_m: float, below_m: float = 0.0) -> Body:
    """``body`` ``height_m`` above the ground (and ``below_m`` lower), NED."""
    p = np.add(body.position_m, [0.0, 0.0, below_m - height_m])
    return Body(body.id, p, body.velocity_m_s, body.radius_m, body.manoeuvres)


def test_vertical_plane_is_used_when_allowed_and_cheaper():
    # 50 m up, inside a 10 m altitude band either way; the intruder 12 m below the way: the
    # climb over it (about 8 m) fits the band.
    intruder, own = encounter(20.0, 0.0, 8.0, math.pi)
    intruder, own = aloft(intruder, 50.0, below_m=12.0), aloft(own, 50.0)
    res = fly(scenario([intruder], own, allow_vertical=True))
    check_result(res)
    rec = engagements(res)[0]
    assert rec.aim.basis.plane is Plane.VERTICAL
    assert res.own_pos_m[:, 2].min() < -55.0  # it climbed (NED: up is negative)
    assert res.own_pos_m[:, 2].min() >= -60.0 - 1e-6  # within the band
    assert np.all(res.own_vel_m_s[:, 2] >= -LIM.max_climb_rate_m_s - 1e-9)


def test_a_climb_the_altitude_band_would_stop_short_is_not_planned():
    # Intruder 10 m below the ownship's way: the climb over it needs more than 4 m of band, so
    # the turn is flown instead, and separation is kept (before, the climb was planned, the
    # guard held the vehicle at the band's edge, and the intruder passed inside).
    intruder, own = encounter(20.0, 0.0, 8.0, math.pi)
    intruder, own = aloft(intruder, 50.0, below_m=10.0), aloft(own, 50.0)
    res = fly(scenario([intruder], own, allow_vertical=True, altitude_band_m=4.0))
    check_result(res)
    assert engagements(res)[0].aim.basis.plane is Plane.HORIZONTAL


def test_no_threat_means_no_engagement():
    intruder, own = encounter(20.0, 200.0, 8.0, math.pi)
    res = fly(scenario([intruder], own, duration=40.0))
    assert not engagements(res)
    assert set(res.phase) == {"clear"}
    assert res.max_load_factor_g == 0.0


def test_starting_inside_the_protected_circle_escapes_along_the_line_of_sight():
    own = Body("own", np.zeros(3), np.array([10.0, 0.0, 0.0]), 5.0)
    intruder = Body("intruder", np.array([8.0, 3.0, 0.0]), np.array([0.0, 0.0, 0.0]), 10.0)
    res = fly(scenario([intruder], own, duration=20.0))
    first = res.controller.plans()[0]
    assert first.t_s <= 0.05  # taken on the first ticks: alert, then take-over
    assert first.phase == "escape" and "inside the protected circle" in first.reason
    escaping = np.array([d.phase == "escape" for d in res.controller.decisions])
    rel = res.obs_pos_m[escaping, 0] - res.own_pos_m[escaping]
    push = res.cmd_vel_m_s[escaping] - res.own_vel_m_s[escaping]
    away = -np.einsum("ki,ki->k", push, rel) / np.linalg.norm(rel, axis=1)
    assert np.all(away > 0)  # every escape command pushes away from the intruder
    assert res.separation_m[-1, 0] > 15.0
    assert res.max_load_factor_g <= LIM.max_load_factor_g + 1e-9
    assert res.controller.handed_back


def test_the_vehicle_is_handed_back_before_a_far_aim_point_once_clear():
    """A stationary obstacle dead ahead: the course back clears once the vehicle is aside,
    before B is reached."""
    intruder, own = encounter(25.0, 0.0, 0.0, 0.0, own_speed=7.0)
    early = fly(scenario([intruder], own, duration=60.0))
    late = fly(scenario([intruder], own, duration=60.0, early_hand_back=False))
    for res in (early, late):
        check_result(res)
        assert res.controller.handed_back

    def back(res):
        return next(d.t_s for d in res.controller.decisions if d.action.name == "HAND_BACK")

    assert back(early) < back(late)


def test_a_converging_intruder_is_let_past_by_a_speed_change_flown_on_course():
    # Ahead on the left, converging on the course at 10.9 m/s: slowing on course changes the
    # velocity less than turning onto the same tangent. Flown closed loop, the course stays
    # north, the speed dips and comes back, and separation is kept within the limits.
    rel, vo = np.array([22.0, -93.4, 0.0]), np.array([8.8, 6.3, 0.0])
    own = Body("own", np.zeros(3), np.array([10.0, 0.0, 0.0]), 5.0)
    intruder = Body("intruder", rel, vo, 10.0)
    res = fly(scenario([intruder], own, duration=40.0, separation_margin_m=10.0))
    check_result(res)
    assert res.separation_m.min() >= 25.0 - 0.5  # the protected radius plus the margin
    slowed = [d for d in res.controller.decisions if "slow to" in d.reason]
    assert slowed, "no speed change was planned"
    ctl = np.array(res.controller.commanding)
    course = np.arctan2(res.own_vel_m_s[:, 1], res.own_vel_m_s[:, 0])
    assert np.abs(np.degrees(wrap_pi(course[ctl]))).max() < 1.0
    speed = np.linalg.norm(res.own_vel_m_s[:, :2], axis=1)
    assert speed[ctl].min() < 9.5 and abs(speed[-1] - 10.0) < 0.1
    assert res.controller.handed_back
