"""Planning over a scene: the altitude guard, the course the hand-back aims at, a held course
checked as flown."""

from __future__ import annotations

import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from companion.core.planning import (
    guard_altitude,
    resume_velocity,
    speed_change_enters,
    turn_enters_turning,
)
from companion.core.scene import Ownship, Scene, Track, VehicleStatus
from companion.core.settings import AvoiderConfig
from guidance.limits import VehicleLimits
from tests.campaign_encounter import fly

CFG = AvoiderConfig(min_altitude_agl_m=5.0, altitude_band_m=10.0)
LIM_SPEED = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=15.0, max_tangential_accel_m_s2=3.0)


def _scene(height_m, **vehicle) -> Scene:
    own = Ownship(0.0, np.zeros(3), np.array([8.0, 0.0, 0.0]), height_m=height_m)
    return Scene(0.0, own, VehicleStatus(**vehicle))


@pytest.mark.parametrize(
    ("height", "reference", "vz_in", "vz_out"),
    [
        (30.0, 30.0, 2.0, 2.0),  # inside the band: the command as it is
        (21.0, 30.0, 2.0, 0.5),  # a metre above the band's floor: descend no faster than 0.5
        (19.0, 30.0, 0.0, -0.5),  # below the band: climb back
        (42.0, 30.0, -1.0, 1.0),  # above it: descend back
        (6.0, 8.0, 2.0, 0.5),  # the floor above home wins over the band
        (3.0, 8.0, 0.0, -1.0),  # below the floor: climb
    ],
)
def test_the_altitude_guard_keeps_the_vehicle_in_its_band(height, reference, vz_in, vz_out):
    cmd = guard_altitude(np.array([8.0, 0.0, vz_in]), _scene(height), reference, CFG)
    assert cmd[2] == pytest.approx(vz_out)
    assert cmd[:2].tolist() == [8.0, 0.0]


def test_the_guard_leaves_a_vehicle_of_unknown_height_alone():
    cmd = np.array([8.0, 0.0, 2.0])
    assert guard_altitude(cmd, _scene(None), 30.0, CFG) is cmd


def test_the_mission_height_widens_the_band():
    # Taken at 30 m on a leg to a waypoint at 60 m: climbing toward it stays allowed.
    cmd = guard_altitude(np.array([8.0, 0.0, -2.0]), _scene(55.0, mission_height_m=60.0), 30.0, CFG)
    assert cmd[2] == -2.0


def test_handed_back_to_its_mission_the_vehicle_is_expected_on_the_missions_next_leg():
    east = np.array([0.0, 1.0, 0.0])
    scene = _scene(30.0, mission_mode="AUTO", mission_course=east, mission_speed_m_s=10.0)
    taken = np.array([8.0, 0.0, 0.0])
    np.testing.assert_allclose(resume_velocity(scene, taken, "AUTO"), [0.0, 10.0, 0.0])
    # Another mode, or no mission known: the velocity it was taken at.
    np.testing.assert_allclose(resume_velocity(scene, taken, "LOITER"), taken)
    bare = _scene(30.0, mission_mode="AUTO")
    np.testing.assert_allclose(resume_velocity(bare, taken, "AUTO"), taken)
    # No speed said: the speed it was taken at, along the leg.
    slow = _scene(30.0, mission_mode="AUTO", mission_course=east)
    np.testing.assert_allclose(resume_velocity(slow, taken, "AUTO"), [0.0, 8.0, 0.0])


def test_when_no_turn_onto_a_tangent_fits_the_limits_the_plan_is_the_escape():
    from companion.core.planning import plan_avoidance
    from companion.core.scene import Track
    from guidance.limits import VehicleLimits

    stiff = AvoiderConfig(limits=VehicleLimits(max_load_factor_g=0.05, max_speed_m_s=12.0))
    own = Ownship(0.0, np.zeros(3), np.array([8.0, 0.0, 0.0]), height_m=30.0)
    head_on = Track("X", np.array([120.0, 1.0, 0.0]), np.array([-8.0, 0.0, 0.0]), 10.0)
    scene = Scene.of(0.0, own, VehicleStatus(), [head_on], ownship_radius_m=5.0)
    plan, why = plan_avoidance(scene, ("X",), stiff)
    assert plan is not None and plan.escape and plan.provisional
    assert why.startswith("escaping X: no turn onto a tangent fits (infeasible:")


@pytest.mark.parametrize("index", [1561, 1893, 2409, 2751, 2928, 4067, 4871])
def test_the_late_threats_of_turning_intruders_once_lost_are_escaped_as_flown(index):
    # small-uas-manoeuvring, seed 1: an intruder turning toward the ownship becomes a threat
    # 3-5 s before its closest approach, no turn onto a tangent fits, and the vehicle escapes.
    # Judged as if flown at once, the escape's heading was a reversal the vehicle could not
    # fly in time (1893: 2.79 m inside, 2928 and 4067 induced); judged through the vehicle's
    # velocity going over to it, each keeps clear but 2751, whose intruder turned on through
    # 175 deg: judged against the track turning on as measured, it keeps clear too.
    _, clearance = fly(index, "small-uas-manoeuvring")
    assert clearance.min() >= 0.0


@pytest.mark.parametrize("index", [27737, 34221, 78250])
def test_a_plan_is_not_kept_against_a_track_that_threatens_on_the_velocity_flown(index):
    # small-uas-manoeuvring, seed 1, each an induced loss once: a second intruder, turning,
    # threatens 1-5 s ahead on the velocity flown and on the plan's course by the quarter
    # margin, not by the alert's own test on that course. Taken for the margin alone, the
    # re-plan's escape was refused ("keeping the plan") and the vehicle flew on into it
    # (27737: 0.78 m inside, 34221: 1.05 m, 78250 refused five times). A threat on the velocity
    # flown is not the margin alone: the escape is flown and each keeps clear.
    ctl, clearance = fly(index, "small-uas-manoeuvring")
    assert clearance.min() >= 0.0
    kept = [d for d in ctl.decisions if "keeping the plan" in d.reason and "escaping" in d.reason]
    assert not kept, kept[0].reason


def test_when_no_turn_fits_but_the_closest_approach_is_far_the_least_bad_turn_is_flown():
    # 300 m head-on: the closest approach is 19 s away, beyond the escape's look-ahead. An
    # escape there turned vehicles round; the least-bad turn is flown (shaped within the
    # limits like every command) and planned again.
    from companion.core.planning import ESCAPE_NEAR_FIELD_S, plan_avoidance
    from companion.core.scene import Track
    from guidance.limits import VehicleLimits

    stiff = AvoiderConfig(limits=VehicleLimits(max_load_factor_g=0.02, max_speed_m_s=12.0))
    own = Ownship(0.0, np.zeros(3), np.array([8.0, 0.0, 0.0]), height_m=30.0)
    head_on = Track("X", np.array([300.0, 1.0, 0.0]), np.array([-8.0, 0.0, 0.0]), 10.0)
    scene = Scene.of(0.0, own, VehicleStatus(), [head_on], ownship_radius_m=5.0)
    assert scene.closest.time_s[0] > ESCAPE_NEAR_FIELD_S
    plan, why = plan_avoidance(scene, ("X",), stiff)
    assert plan is not None and not plan.escape and plan.provisional
    assert plan.synthesis is not None and not plan.synthesis.flyable
    assert "no turn fits yet: infeasible:" in why and why.endswith("planning again)")
    assert abs(math.degrees(plan.heading_shift_rad)) < 15.0


def test_a_speed_change_is_planned_as_the_new_velocity_held_and_never_for_a_fixed_wing():
    from companion.core.planning import plan_avoidance
    from companion.core.scene import Track
    from companion.service.config import CompanionConfig, core_config
    from guidance.limits import VehicleLimits
    from tests.corefaults import Sim

    cfg = AvoiderConfig(limits=VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=15.0))
    own = Ownship(0.0, np.zeros(3), np.array([10.0, 0.0, 0.0]), height_m=30.0)
    converging = Track("X", np.array([22.0, -93.4, 0.0]), np.array([8.8, 6.3, 0.0]), 10.0)
    scene = Scene.of(0.0, own, VehicleStatus(), [converging], ownship_radius_m=5.0)
    plan, why = plan_avoidance(scene, ("X",), cfg)
    assert plan is not None and plan.aim.speed_change and why.endswith("slow to 8.6 m/s on course")
    np.testing.assert_array_equal(plan.hold_m_s, plan.aim.own_velocity_after_m_s)
    assert plan.reached_s is None and plan.synthesis is None and not plan.provisional
    # Said and reported as what it is: no turn, and no eq 13 parameters (none are flown).
    from companion.core.planning import plan_summary
    from companion.core.session import Session

    assert plan.turn_word == "slow" and plan.speed_change_m_s == pytest.approx(-1.4, abs=0.05)
    summary = plan_summary(plan)
    assert summary["turn"] == "slow" and summary["N"] is None and summary["b1"] is None
    said = Session._plan_text(SimpleNamespace(plan=plan, reason=why), "avoiding")
    assert said == "avoiding X: slow to 8.6 m/s on course"
    turned, why = plan_avoidance(scene, ("X",), replace(cfg, allow_speed_change=False))
    assert turned is not None and not turned.aim.speed_change and "left" in why

    # The service turns it off for a fixed-wing (configured, or said by its heartbeat).
    multi = Sim()
    multi.run(1.0)
    assert multi.pipe.adapter is not None and multi.pipe.config.avoider.allow_speed_change
    base = CompanionConfig()
    fixed = Sim(
        config=core_config(replace(base, vehicle=replace(base.vehicle, frame="fixed_wing")))
    )
    fixed.run(1.0)
    assert fixed.pipe.adapter is not None and fixed.pipe.adapter.fixed_wing
    assert not fixed.pipe.config.avoider.allow_speed_change


def test_a_held_course_is_checked_for_new_threats_as_the_altitude_guard_flies_it():
    # small-uas seed 1, encounter 29719 of 100,000: slowed to 1.6 m/s on course for one
    # intruder, the course held kept the take-over's 0.5 m/s descent, which the guard had
    # ended at the band's floor. A second intruder, climbing from below, passed that
    # descending course 2.5 m outside its alert radius and the level course flown 0.2 m inside
    # its protected radius: never a new threat on the course, so never planned for.
    ctl, clearance = fly(29719)
    assert clearance.min() > 5.0, clearance.min()  # 10.7 m
    assert any(
        d.event.value == "replan" and "new threat intruder2" in d.reason for d in ctl.decisions
    )


def test_two_crossing_tracks_do_not_take_turns_asking_for_the_same_plan():
    # small-uas seed 1, encounter 52827 of 100,000: speeding up on course for one intruder,
    # two others crossing ahead each counted as new on the course check. Each re-plan (the
    # same plan) answered only the newest, so the other asked again a second later: 21
    # re-plans in 20 s, and the vehicle came 0.2 m inside a radius at the end.
    ctl, clearance = fly(52827)
    replans = [d for d in ctl.decisions if d.event.value == "replan"]
    assert len(replans) <= 4, [d.reason for d in replans]
    assert clearance.min() > 0.0, clearance.min()


def test_a_change_of_speed_is_checked_through_its_deceleration_not_as_if_instant():
    # Slowing from 12 m/s to 0.5 at 3 m/s2 takes 3.8 s and 24 m; a track crossing 24 m ahead
    # 4 s from now is met on the way, though the new velocity, flown at once, passes it 22 m
    # clear.
    cfg = AvoiderConfig(limits=LIM_SPEED, separation_margin_m=10.0)
    crossing = Track("C", np.array([24.0, 40.0, 0.0]), np.array([0.0, -10.0, 0.0]), 10.0)
    fast = Ownship(0.0, np.zeros(3), np.array([12.0, 0.0, 0.0]), height_m=50.0)
    slow = Ownship(0.0, np.zeros(3), np.array([0.5, 0.0, 0.0]), height_m=50.0)
    after = np.array([0.5, 0.0, 0.0])
    hit = speed_change_enters(Scene.of(0.0, fast, VehicleStatus(), (crossing,), 5.0), after, cfg)
    assert hit is not None and hit.startswith("enters C's radius"), hit
    assert (
        speed_change_enters(Scene.of(0.0, slow, VehicleStatus(), (crossing,), 5.0), after, cfg)
        is None
    )


def test_a_change_of_speed_is_checked_against_a_track_turning_on_as_measured():
    # Slowing from 8 m/s to 3 on course: a track 40 m ahead and 20 m to the left, flying east
    # at 8 m/s, passes clear on its straight path; turning right at 15 deg/s, it comes onto
    # the course. Out of an escape from such a turn, a plan slowed on course into it.
    cfg = AvoiderConfig(limits=LIM_SPEED, separation_margin_m=10.0, alert_horizon_s=20.0)
    own = Ownship(0.0, np.zeros(3), np.array([8.0, 0.0, 0.0]), height_m=50.0)
    track = Track("T", np.array([40.0, -20.0, 0.0]), np.array([0.0, 8.0, 0.0]), 10.0)
    scene = Scene.of(0.0, own, VehicleStatus(), (track,), 5.0)
    after = np.array([3.0, 0.0, 0.0])
    assert speed_change_enters(scene, after, cfg) is None
    turning = replace(scene, turn_rate_rad_s=np.array([math.radians(15.0)]))
    hit = speed_change_enters(turning, after, cfg)
    assert hit is not None and hit.startswith("enters T's radius"), hit
    assert speed_change_enters(turning, after, replace(cfg, turn_continues_s=0.0)) is None


def test_a_turn_out_of_an_escape_is_checked_against_the_tracks_turning_now():
    # The course after B of a turn to the left (8 m/s north-east) against a track 40 m ahead
    # and 30 m to the right flying west: straight, it passes behind; turning left at 15 deg/s
    # it comes round onto that course. Only a track measured turning counts (the aim choice
    # already cleared the straight ones), and not once its turn is taken to stop.
    cfg = AvoiderConfig(limits=LIM_SPEED, separation_margin_m=10.0, alert_horizon_s=20.0)
    own = Ownship(0.0, np.zeros(3), np.array([8.0, 0.0, 0.0]), height_m=50.0)
    track = Track("T", np.array([40.0, 30.0, 0.0]), np.array([0.0, -8.0, 0.0]), 10.0)
    scene = Scene.of(0.0, own, VehicleStatus(), (track,), 5.0)
    after = np.array([8.0, 8.0, 0.0]) / math.sqrt(2.0)
    assert turn_enters_turning(scene, after, cfg) is None
    turning = replace(scene, turn_rate_rad_s=np.array([math.radians(-15.0)]))
    hit = turn_enters_turning(turning, after, cfg)
    assert hit is not None and hit.startswith("enters T's radius"), hit
    assert turn_enters_turning(turning, after, replace(cfg, turn_continues_s=0.0)) is None
    # A straight track on that course, entered first, is not this check's to judge: the
    # turning one is what it names.
    ahead = Track("S", np.array([20.0, 20.0, 0.0]), np.zeros(3), 10.0)
    both = Scene.of(0.0, own, VehicleStatus(), (ahead, track), 5.0)
    both = replace(both, turn_rate_rad_s=np.array([0.0, math.radians(-15.0)]))
    hit = turn_enters_turning(both, after, cfg)
    assert hit is not None and hit.startswith("enters T's radius"), hit
    straight = replace(both, turn_rate_rad_s=np.zeros(2))
    assert turn_enters_turning(straight, after, cfg) is None


def test_an_escape_is_not_traded_for_a_turn_into_an_intruder_turning_now():
    # small-uas-manoeuvring, seed 1, 10627 (an induced loss, 3.37 m inside): escaping the
    # second intruder as it turned toward the vehicle at 14 deg/s, the re-plan traded the
    # escape for a turn onto the first intruder's tangent that the aim choice, judging every
    # track straight, thought cleared the second; it came round into that course. Checked
    # against the turn going on (the escape's own course clearing it), the turn is refused
    # and the escape flown on.
    ctl, clearance = fly(10627, "small-uas-manoeuvring")
    assert clearance.min() >= 0.0
    refused = [d for d in ctl.decisions if d.reason.endswith(": escaping on")]
    assert refused and "enters intruder2's radius" in refused[0].reason, refused


@pytest.mark.parametrize("mission_known", [True, False])
def test_a_take_over_during_the_turn_back_hands_back_to_the_mission(mission_known, monkeypatch):
    # small-uas-manoeuvring, seed 1, 32185 (an induced loss, 0.15 m inside): handed back at
    # 24.9 s, the vehicle was taken again 0.1 s later while it turned back onto its mission
    # (123 deg toward -155, 13.5 m/s toward 6). That take-over remembered the turn's velocity
    # as the course to hand back to; the hand-back at 30.8 s was judged clear on it, and the
    # mission's course, flown instead, crossed the intruder's radius 2.8 s later. The hand-back
    # is judged on the mission's course: known, as the service knows it from the autopilot, or
    # (unknown) the course last handed back to, kept while the vehicle goes back onto it.
    from companion.evaluation.closed_loop import SimAutopilot

    if not mission_known:
        told = SimAutopilot.__post_init__

        def unknown(self):
            told(self)
            self._mission_course = None

        monkeypatch.setattr(SimAutopilot, "__post_init__", unknown)
    ctl, clearance = fly(32185, "small-uas-manoeuvring")
    assert clearance.min() >= 0.0, clearance.min()
    takes = [d.t_s for d in ctl.decisions if d.action.value == "take_over"]
    assert takes[:2] == pytest.approx([8.3, 25.0]), takes


def test_the_speed_change_that_met_a_second_intruder_while_slowing_is_not_flown():
    # small-uas seed 1, encounter 95185 of 100,000: a plan to slow from 12 m/s to 0.5 on
    # course for one intruder, judged at the new velocity, met a second 2.8 s later, 2.8 m
    # inside its protected radius, where no escape fitted.
    ctl, clearance = fly(95185)
    assert clearance.min() > 0.0, clearance.min()
    assert not any("slow to 0.5 m/s" in d.reason for d in ctl.decisions)
