"""With uncertain tracks the plan is a commitment: the law flies against the binding track as
planned while its estimate stays within the uncertainties, and plans again when it leaves
them or the course no longer clears it (companion.core.planning.planned_track, off_plan_m)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from companion.core.avoider import Action, AvoiderConfig, AvoiderState, Event, State, step
from companion.core.planning import avoidance_command
from companion.core.scene import Ownship, Scene, Track, VehicleStatus
from guidance.limits import VehicleLimits
from guidance.track_filter import TrackFilterSettings
from tests.campaign_encounter import fly
from tests.test_avoider import CFG as EXACT_CFG
from tests.test_avoider import HEAD_ON, STOPPED, avoiding, ours

LIM = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=12, max_tangential_accel_m_s2=3)
TRACKS = TrackFilterSettings(position_sigma_m=4.0, velocity_sigma_m_s=0.2)
CFG = AvoiderConfig(limits=LIM, alert_confirm_s=0.0, tracks=TRACKS)
DT = 0.1
UNCERTAINTY_M = 8.0
"""What the world would widen each track by: 2 sigma of 4 m."""


def _scene(t, own_p, own_v, track_p, track_v=(-8.0, 0.0, 0.0), mode="MISSION"):
    track = Track("X", np.asarray(track_p, float), np.asarray(track_v, float), 10.0)
    sc = Scene.of(
        t,
        Ownship(t, np.asarray(own_p, float), np.asarray(own_v, float)),
        VehicleStatus(mode=mode, companion_mode=mode == "OFFBOARD", setpoint_gap_s=0.05),
        (track,),
        ownship_radius_m=5.0,
    )
    return replace(
        sc, radius_m=sc.radius_m + UNCERTAINTY_M, uncertainty_m=np.full(1, UNCERTAINTY_M)
    )


def _fly(noise_m, jump_at_s=None, jump_m=0.0, seconds=8.0):
    """Take over against a head-on track and fly the commands (a vehicle that follows), its
    reported position off the truth by ``noise_m`` (a fresh error each second, as a 1 Hz
    receiver's), and by ``jump_m`` more east from ``jump_at_s``."""
    rng = np.random.default_rng(7)
    own_p, own_v = np.zeros(3), np.array([10.0, 0.0, 0.0])
    st = AvoiderState()
    error = np.zeros(3)
    decisions = []
    for i in range(int(seconds / DT)):
        t = i * DT
        if i % 10 == 0:
            error = np.append(rng.uniform(-noise_m, noise_m, 2), 0.0)
        truth = np.array([300.0 - 8.0 * t, 3.0, 0.0])
        if jump_at_s is not None and t >= jump_at_s:
            truth = truth + np.array([0.0, jump_m, 0.0])
        mode = "MISSION" if i == 0 else "OFFBOARD"
        d, st = step(_scene(t, own_p, own_v, truth + error, mode=mode), st, CFG)
        decisions.append(d)
        if d.velocity_cmd_m_s is not None:
            own_v = d.velocity_cmd_m_s
        own_p = own_p + own_v * DT
    return decisions


def test_noise_within_the_uncertainty_changes_neither_the_plan_nor_the_commands():
    calm, noisy = _fly(0.0), _fly(3.0)
    assert calm[0].action is Action.TAKE_OVER and noisy[0].action is Action.TAKE_OVER
    assert not [d for d in noisy if d.action is Action.REPLAN]
    # The take-over saw the noisy estimate, so the plans differ a little; from then on each
    # flies its own plan smoothly: no command jumps with the reports.
    cmds = np.array([d.velocity_cmd_m_s for d in noisy if d.velocity_cmd_m_s is not None])
    step_m_s = np.linalg.norm(np.diff(cmds, axis=0), axis=1)
    assert step_m_s.max() < 0.3  # m/s per tick: the turn, not a report's 3 m jump
    assert all(d.state is State.AVOIDING for d in noisy[1:])


def test_a_track_leaving_its_planned_path_into_the_turn_is_planned_for_again():
    # The plan turns right (east); the track is found 12 m further east than planned: the
    # course would no longer clear it by its alert radius, so the plan is anchored on it.
    decisions = _fly(0.0, jump_at_s=3.0, jump_m=12.0)
    replans = [d for d in decisions if d.action is Action.REPLAN]
    assert replans and replans[0].t_s >= 3.0
    assert replans[0].event is Event.REPLAN and "planned path" in replans[0].reason
    # Found 25 m west instead (away from the turn), the course still clears it: kept as is.
    away = _fly(0.0, jump_at_s=3.0, jump_m=-25.0)
    assert not [d for d in away if d.action is Action.REPLAN]


def test_exact_tracks_are_followed_as_before():
    exact = replace(CFG, tracks=TrackFilterSettings())
    sc = replace(_scene(0.0, np.zeros(3), [10.0, 0, 0], [300.0, 3.0, 0.0]), uncertainty_m=None)
    d, _ = step(sc, AvoiderState(), exact)
    assert d.plan is not None and d.plan.track_position_m is None
    d, _ = step(_scene(0.0, np.zeros(3), [10.0, 0, 0], [300.0, 3.0, 0.0]), AvoiderState(), CFG)
    assert d.plan is not None and d.plan.track_position_m is not None


def test_a_manoeuvre_that_leaves_the_plan_clear_keeps_it_and_one_that_does_not_plans_again():
    start = avoiding(EXACT_CFG)
    # Speeding up and edging sideways, still in conflict with the course flown now: the plan
    # is flown on, relative to its new velocity.
    turned = replace(HEAD_ON, velocity_m_s=np.array([-11.0, 1.2, 0.0]))
    d, _ = step(ours(1.5, (turned,)), start, EXACT_CFG)
    assert d.action is Action.REPLAN and "kept" in d.reason
    assert d.plan.hold_m_s is None
    assert d.plan.aim.angle_shift_rad == start.plan.aim.angle_shift_rad  # the same aim point
    np.testing.assert_allclose(d.plan.track_velocity_m_s, [-11.0, 1.2, 0.0])
    np.testing.assert_allclose(
        d.plan.aim.own_velocity_after_m_s,
        start.plan.aim.own_velocity_after_m_s + np.array([-3.0, 1.2, 0]),
    )
    # Stopped dead ahead: the plan flown on would break the speed limit.
    d, _ = step(ours(1.5, (STOPPED,)), start, EXACT_CFG)
    assert d.action is Action.REPLAN and "kept" not in d.reason


def test_an_intruder_turning_away_leaves_the_course_held_until_it_turns_back():
    start = avoiding(EXACT_CFG)
    # Turning 3 m/s sideways (an intruder avoiding too): the course flown now clears it by
    # the whole margin, so that course is held, and the intruder's turns are not followed.
    away = replace(HEAD_ON, velocity_m_s=np.array([-8.0, 3.0, 0.0]))
    d, held = step(ours(1.5, (away,)), start, EXACT_CFG)
    assert d.action is Action.REPLAN and "holding the course" in d.reason
    course = held.plan.hold_m_s
    assert course is not None
    np.testing.assert_allclose(course, start.intended_m_s)
    cmd = avoidance_command(ours(1.6, (away,)), held.plan, None, EXACT_CFG)
    assert cmd.phase == "tangent"
    np.testing.assert_allclose(cmd.intended_m_s, course)  # flown as it is, not eq 13
    # The course back is clear of it too: handed back once it has flown steady for
    # clear_hysteresis_s (it is the track most likely to turn back), no chase of its turns.
    d, _ = step(ours(1.6, (away,)), held, EXACT_CFG)
    assert d.state is State.AVOIDING, d.reason
    steady = 1.5 + EXACT_CFG.clear_hysteresis_s
    d, _ = step(ours(steady, (away,)), held, EXACT_CFG)
    assert d.state is State.RECOVERING, d.reason
    # It turns back into the course held: planned again.
    back = replace(
        HEAD_ON, position_m=np.array([150.0, 20.0, 0.0]), velocity_m_s=np.array([-8.0, -1.0, 0.0])
    )
    d, _ = step(ours(3.0, (back,)), held, EXACT_CFG)
    assert d.action is Action.REPLAN and "into the course held" in d.reason, d.reason


def test_an_estimate_drifting_across_the_tangent_within_the_uncertainties_is_planned_for():
    # Found 11 m further east at 1 s, long before B (15 s away): within the uncertainties of
    # the planned path (11.3 m), so not "off its planned path", but the tangent the law steers
    # to would pass it inside its widened radius. Planned again at once, not once on the
    # tangent (a seed-3 noisy loss: a slow overtake whose law ran 25 s against a path the
    # estimate had left by 15 m). 9 m still clears the widened radius: kept.
    decisions = _fly(0.0, jump_at_s=1.0, jump_m=11.0)
    replans = [d for d in decisions if d.action is Action.REPLAN]
    assert replans and replans[0].t_s < 1.5
    assert "no longer cleared on the course flown" in replans[0].reason
    assert decisions[int(1.0 / DT)].plan.reached_s is None
    assert not [d for d in _fly(0.0, jump_at_s=1.0, jump_m=9.0) if d.action is Action.REPLAN]


def test_an_uncertainty_growing_while_the_track_goes_unheard_does_not_replan_the_turn():
    # A drop-out: the estimate flies on as planned while its uncertainty swells (a widening of
    # 8 m at the take-over, 30 m three seconds later). Nothing the plan knew has moved, so the
    # turn is flown on; planning against the swollen circle each second turned vehicles round.
    own_p, own_v = np.zeros(3), np.array([10.0, 0.0, 0.0])
    st = AvoiderState()
    replans = []
    for i in range(40):
        t = i * DT
        widening = UNCERTAINTY_M + (22.0 * (t - 1.0) / 3.0 if t > 1.0 else 0.0)
        sc = _scene(
            t, own_p, own_v, [300.0 - 8.0 * t, 3.0, 0.0], mode="MISSION" if i == 0 else "OFFBOARD"
        )
        sc = replace(
            sc,
            radius_m=sc.radius_m - UNCERTAINTY_M + widening,
            uncertainty_m=np.full(1, widening),
        )
        d, st = step(sc, st, CFG)
        replans += [d] if d.action is Action.REPLAN else []
        if d.velocity_cmd_m_s is not None:
            own_v = d.velocity_cmd_m_s
        own_p = own_p + own_v * DT
    assert st.state is State.AVOIDING and not replans


def _turned(east_m, deg):
    """HEAD_ON 150 m ahead and ``east_m`` east of the course, its heading turned ``deg``
    (positive clockwise, seen from above) in the 1.5 s since the plan took its velocity."""
    a = np.radians(deg)
    return replace(
        HEAD_ON,
        position_m=np.array([150.0, east_m, 0.0]),
        velocity_m_s=np.array([-8.0 * np.cos(a), 8.0 * np.sin(a), 0.0]),
    )


def _first_replan(track, turn_continues_s):
    cfg = replace(EXACT_CFG, turn_continues_s=turn_continues_s)
    d, _ = step(ours(1.5, (track,)), avoiding(cfg), cfg)
    assert d.action is Action.REPLAN, d.reason
    return d


def test_a_plan_is_held_or_kept_through_a_turn_only_if_it_clears_the_turn_going_on():
    # 60 m east, turned 12 deg toward the course: on its straight path it passes clear of the
    # course flown by the whole margin, so that course was held; turning on at 8 deg/s it
    # crosses it, so it is not.
    toward = _turned(60.0, -12.0)
    assert "holding the course" in _first_replan(toward, 0.0).reason
    d = _first_replan(toward, 5.0)
    assert "holding the course" not in d.reason and d.plan.hold_m_s is None
    # 40 m east, turned 20 deg toward it: the plan flown on against its new velocity clears
    # its straight path, so it was kept; turning on it does not, so it is planned again.
    sharper = _turned(40.0, -20.0)
    assert "kept" in _first_replan(sharper, 0.0).reason
    d = _first_replan(sharper, 5.0)
    assert "kept" not in d.reason and "re-planning" in d.reason
    # Turning away (as an intruder that avoids too): the course is still held.
    assert "holding the course" in _first_replan(_turned(-40.0, -12.0), 5.0).reason


@pytest.mark.parametrize(
    ("seed", "index"),
    [
        # A noisy intruder turning toward the ownship at 11 deg/s: the course was held as
        # clear of its straight path with 1.6 s of the turn to come, the conflict seen again
        # 2.3 s before the closest approach, slowed down into: 2.96 m inside.
        (1, 318),
        # A 92 deg turn at 9.5 deg/s: the plan kept and re-anchored at each step of it, the
        # last time 1.2 s before a closest approach 6.8 m off: 4.54 m inside.
        (2, 993),
    ],
)
def test_the_turning_intruders_encounters_once_lost_keep_separation(seed, index):
    _, clearance = fly(index, "small-uas-all", seed=seed)
    assert clearance.min() >= 0.0
