"""The avoider's decision step on its own, in milliseconds: command shaping, every row of the
transition table walked with a real scene, and the fault rules (a stop is not the end)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import companion.core.avoider as avoider
from companion.core.airframe_guard import Limit, Violation
from companion.core.avoider import (
    INJECTED,
    RULES,
    TABLE,
    Action,
    AvoiderConfig,
    AvoiderState,
    Event,
    State,
    TransitionError,
    inject,
    step,
)
from companion.core.scene import Ownship, Scene, Track, TrackSource, VehicleStatus
from companion.core.threats import alert_threats, conflicts
from guidance.cone import closest_of_states
from guidance.frames import G_M_S2
from guidance.kinematics import normal_acceleration_m_s2
from guidance.limits import VehicleLimits, shape_command

LIM = VehicleLimits(
    max_load_factor_g=0.5,
    max_speed_m_s=12,
    max_climb_rate_m_s=3,
    max_descent_rate_m_s=2,
    max_tangential_accel_m_s2=3,
)
CFG = AvoiderConfig(limits=LIM, alert_confirm_s=0.0)
vec = st.lists(st.floats(-40, 40), min_size=3, max_size=3).map(np.array)


@given(vec, vec, st.floats(0.05, 2.0))
def test_no_setpoint_exceeds_the_limits_or_implies_more_than_the_load_factor(raw, vel, tau):
    vel = vel * 0.25  # a current velocity the vehicle can have
    cmd = shape_command(raw, vel, LIM, tau)
    assert np.all(np.isfinite(cmd))
    assert np.linalg.norm(cmd) <= LIM.max_speed_m_s + 1e-9
    assert -LIM.max_climb_rate_m_s - 1e-9 <= cmd[2] <= LIM.max_descent_rate_m_s + 1e-9
    implied = (cmd - vel) / tau
    assert float(normal_acceleration_m_s2(implied, vel)) / G_M_S2 <= 0.5 + 1e-6


def test_a_nan_command_is_refused():
    with pytest.raises(ValueError, match="not finite"):
        shape_command(np.array([math.nan, 0, 0]), np.zeros(3), LIM, 0.3)


# ----- scenes ------------------------------------------------------------------------------

HEAD_ON = Track("X", np.array([300.0, 1.0, 0.0]), np.array([-8.0, 0.0, 0.0]), 10.0)
STALLING = Violation(Limit.AIRSPEED_LOW, 12.5, 15.0, 0.1)
"""What the airframe guard says of a fixed-wing slowing below its floor."""
FAR = Track("F", np.array([3000.0, 3000.0, 0.0]), np.array([0.0, 0.0, 0.0]), 10.0)
AWAY = replace(HEAD_ON, position_m=np.array([300.0, 1.0, 0.0]), velocity_m_s=np.array([8.0, 0, 0]))
"""HEAD_ON turned round: flying away ahead of the ownship, never closer."""
STOPPED = replace(HEAD_ON, position_m=np.array([150.0, 1.0, 0.0]), velocity_m_s=np.zeros(3))
"""HEAD_ON stopped dead 150 m ahead, still on the course flown (so that course cannot simply be
held): flying the plan on against it (its velocity change added to the tangent's) would take
the ownship past its speed limit, so it is planned for again."""


def scene(t, tracks=(HEAD_ON,), own_t=None, own_v=(8.0, 0.0, 0.0), **vehicle):
    vehicle.setdefault("mode", "MISSION")
    vehicle.setdefault("setpoint_gap_s", 0.05)
    return Scene.of(
        t,
        Ownship(t if own_t is None else own_t, np.zeros(3), np.array(own_v)),
        VehicleStatus(**vehicle),
        tuple(tracks),
        ownship_radius_m=5.0,
    )


def ours(t, tracks=(HEAD_ON,), **kw):
    """The vehicle in the companion's mode."""
    kw.setdefault("mode", "OFFBOARD")
    kw.setdefault("companion_mode", True)
    return scene(t, tracks, **kw)


def avoiding(cfg=CFG, seen=True):
    """An AVOIDING state with a real plan against HEAD_ON (taken at t = 0)."""
    d, s = step(scene(0.0), AvoiderState(), cfg)
    assert (d.state, d.action) == (State.AVOIDING, Action.TAKE_OVER)
    if seen:
        d, s = step(ours(0.1), s, cfg)
        assert s.companion_mode_seen
    return s


def recovering():
    return replace(avoiding(), state=State.RECOVERING, since_s=0.2)


def suspended(**kw):
    d, s = step(ours(0.3, own_t=-1.0), avoiding(), CFG)
    assert (d.state, d.action) == (State.SUSPENDED, Action.STOP)
    return replace(s, **kw)


def yielded():
    d, s = step(ours(0.3, mode="POSCTL", companion_mode=False), avoiding(), CFG)
    assert d.state is State.YIELDED
    return s


def alert():
    d, s = step(scene(0.0), AvoiderState(), replace(CFG, alert_confirm_s=5.0))
    assert d.state is State.ALERT
    return s


def no_plan(monkeypatch):
    monkeypatch.setattr(avoider, "plan_avoidance", lambda *a: (None, "nothing flyable"))


def then_no_plan(monkeypatch, built):
    """``built`` (state, scene, config), and from now on a planner that finds nothing."""
    no_plan(monkeypatch)
    return built


# ----- the table ---------------------------------------------------------------------------


def test_the_table_lists_exactly_the_pairs_the_rules_can_produce():
    produced = {(s, e) for rule in RULES for s in rule.states for e in rule.events}
    produced |= {(s, e) for s in State for e in INJECTED}
    assert set(TABLE) == produced


def test_a_pair_outside_the_table_raises(monkeypatch):
    monkeypatch.setitem(avoider.TABLE, (State.CLEAR, Event.NO_THREAT), None)
    del avoider.TABLE[(State.CLEAR, Event.NO_THREAT)]
    with pytest.raises(TransitionError, match="no transition"):
        step(scene(0.0, tracks=()), AvoiderState(), CFG)


# Each row: (name, builder of (state, scene, config) or an injected event), expected event.
# The builders take pytest's monkeypatch for the rows that need a planner that finds nothing.
def _rows():
    cfg_slow = replace(CFG, alert_confirm_s=5.0)
    disarmed = {"armed": False}
    rows = {
        # CLEAR
        (State.CLEAR, Event.STALE): lambda mp: (AvoiderState(), scene(1.0, own_t=0.0), CFG),
        (State.CLEAR, Event.INELIGIBLE): lambda mp: (AvoiderState(), scene(0, **disarmed), CFG),
        (State.CLEAR, Event.NO_FLYABLE_PLAN): lambda mp: then_no_plan(
            mp, (AvoiderState(), scene(0.0), CFG)
        ),
        (State.CLEAR, Event.THREAT_CONFIRMED): lambda mp: (AvoiderState(), scene(0.0), CFG),
        (State.CLEAR, Event.THREAT): lambda mp: (AvoiderState(), scene(0.0), cfg_slow),
        (State.CLEAR, Event.NO_THREAT): lambda mp: (AvoiderState(), scene(0.0, (FAR,)), CFG),
        # ALERT
        (State.ALERT, Event.STALE): lambda mp: (alert(), scene(2.0, own_t=0.0), CFG),
        (State.ALERT, Event.INELIGIBLE): lambda mp: (alert(), scene(0.1, **disarmed), CFG),
        (State.ALERT, Event.NO_FLYABLE_PLAN): lambda mp: then_no_plan(
            mp, (alert(), scene(0.1), CFG)
        ),
        (State.ALERT, Event.THREAT_CONFIRMED): lambda mp: (alert(), scene(0.1), CFG),
        (State.ALERT, Event.THREAT): lambda mp: (alert(), scene(0.1), cfg_slow),
        (State.ALERT, Event.FADING): lambda mp: (
            replace(alert(), threat_ids=(), release_since_s=0.5),
            scene(1.0, (FAR,)),
            CFG,
        ),
        # Released for clear_hysteresis_s (a threat that has just gone is FADING first).
        (State.ALERT, Event.NO_THREAT): lambda mp: (
            replace(alert(), threat_ids=(), release_since_s=0.1),
            scene(2.2, (FAR,)),
            CFG,
        ),
        # AVOIDING
        (State.AVOIDING, Event.STALE): lambda mp: (avoiding(), ours(0.3, own_t=-1.0), CFG),
        (State.AVOIDING, Event.OVERRIDE): lambda mp: (
            avoiding(),
            ours(0.3, mode="POSCTL", companion_mode=False, failsafe_gap_s=1.0),
            CFG,
        ),
        (State.AVOIDING, Event.AUTOPILOT_REBOOTED): lambda mp: (
            avoiding(),
            ours(0.3, mode="POSCTL", companion_mode=False, companion_mode_s=0.1, rebooted_s=0.25),
            CFG,
        ),
        (State.AVOIDING, Event.AUTOPILOT_FAILSAFE): lambda mp: (
            avoiding(),
            ours(0.3, mode="POSCTL", companion_mode=False, failsafe_gap_s=1.0, setpoint_gap_s=1.2),
            CFG,
        ),
        (State.AVOIDING, Event.TAKEOVER_FAILED): lambda mp: (
            avoiding(seen=False),
            scene(3.5),
            CFG,
        ),
        (State.AVOIDING, Event.AIRFRAME_LIMIT): lambda mp: (
            avoiding(),
            ours(0.3, airframe=STALLING),
            CFG,
        ),
        (State.AVOIDING, Event.REPLAN): lambda mp: (
            avoiding(),
            ours(1.5, (replace(HEAD_ON, velocity_m_s=np.array([-8.0, 3.0, 0.0])),)),
            CFG,
        ),
        (State.AVOIDING, Event.NO_BETTER_PLAN): lambda mp: then_no_plan(
            mp, (avoiding(), ours(1.5, (STOPPED,)), CFG)
        ),
        # The binding track last seen flying away vanishes (one that would cross the course
        # back is remembered: test_a_threat_whose_reports_stop_...).
        (State.AVOIDING, Event.CLEAR_TO_RESUME): lambda mp: (
            step(ours(0.2, (AWAY,)), avoiding(), CFG)[1],
            ours(0.3, ()),
            CFG,
        ),
        (State.AVOIDING, Event.THREAT_CONFIRMED): lambda mp: (avoiding(), ours(0.3), CFG),
        (State.AVOIDING, Event.THREAT): lambda mp: (
            replace(avoiding(), threat_since_s=0.25),
            ours(0.3),
            replace(CFG, alert_confirm_s=0.5),
        ),
        (State.AVOIDING, Event.NO_THREAT): lambda mp: (
            replace(avoiding(), threat_ids=()),
            ours(0.3, (FAR, HEAD_ON), own_v=(8.0, 40.0, 0.0)),
            CFG,
        ),
        # RECOVERING
        (State.RECOVERING, Event.STALE): lambda mp: (recovering(), ours(1.0, own_t=0.0), CFG),
        (State.RECOVERING, Event.OVERRIDE): lambda mp: (
            recovering(),
            ours(0.3, mode="POSCTL", companion_mode=False, failsafe_gap_s=1.0),
            CFG,
        ),
        (State.RECOVERING, Event.AUTOPILOT_REBOOTED): lambda mp: (
            recovering(),
            ours(0.3, mode="LOITER", companion_mode=False, companion_mode_s=0.2, rebooted_s=0.3),
            CFG,
        ),
        (State.RECOVERING, Event.AUTOPILOT_FAILSAFE): lambda mp: (
            recovering(),
            ours(0.3, mode="POSCTL", companion_mode=False, failsafe_gap_s=1.0, setpoint_gap_s=2.0),
            CFG,
        ),
        (State.RECOVERING, Event.HANDED_BACK): lambda mp: (recovering(), scene(0.3, ()), CFG),
        (State.RECOVERING, Event.AIRFRAME_LIMIT): lambda mp: (
            recovering(),
            ours(0.3, airframe=STALLING),
            CFG,
        ),
        (State.RECOVERING, Event.INELIGIBLE): lambda mp: (
            recovering(),
            ours(0.3, **disarmed),
            CFG,
        ),
        (State.RECOVERING, Event.NO_FLYABLE_PLAN): lambda mp: then_no_plan(
            mp, (recovering(), ours(0.3), CFG)
        ),
        (State.RECOVERING, Event.THREAT_CONFIRMED): lambda mp: (recovering(), ours(0.3), CFG),
        (State.RECOVERING, Event.THREAT): lambda mp: (
            replace(recovering(), threat_since_s=0.25),
            ours(0.3),
            replace(CFG, alert_confirm_s=0.5),
        ),
        # (Nothing seen before: HEAD_ON vanishing here would be a track lost in a drop-out.)
        (State.RECOVERING, Event.NO_THREAT): lambda mp: (
            replace(recovering(), seen=None),
            ours(0.3, (FAR,)),
            CFG,
        ),
        # SUSPENDED
        (State.SUSPENDED, Event.STALE): lambda mp: (suspended(), ours(0.5, own_t=-1.0), CFG),
        (State.SUSPENDED, Event.OVERRIDE): lambda mp: (
            suspended(),
            scene(0.5, mode="ALTCTL", failsafe_gap_s=1.0, setpoint_gap_s=0.4),
            CFG,
        ),
        (State.SUSPENDED, Event.AUTOPILOT_REBOOTED): lambda mp: (
            suspended(),
            scene(0.5, mode="POSCTL", companion_mode_s=0.1, rebooted_s=0.45),
            CFG,
        ),
        (State.SUSPENDED, Event.AUTOPILOT_FAILSAFE): lambda mp: (
            suspended(),
            scene(1.5, mode="POSCTL", failsafe_gap_s=1.0, setpoint_gap_s=1.3),
            CFG,
        ),
        (State.SUSPENDED, Event.HOLD_OFF): lambda mp: (
            suspended(resume_after_s=5.0),
            ours(0.5),
            CFG,
        ),
        # The threat has passed: flying away (one that merely vanished from the reports is
        # remembered, flown on: test_a_threat_lost_while_the_companion_is_stopped_...).
        (State.SUSPENDED, Event.CLEAR_TO_RESUME): lambda mp: (
            suspended(),
            ours(0.5, (AWAY,)),
            CFG,
        ),
        (State.SUSPENDED, Event.RESUME_PLAN): lambda mp: (
            suspended(),
            ours(0.5, own_v=(0.0, 8.0, 0.0)),  # flying clear of it, the course back is not
            CFG,
        ),
        (State.SUSPENDED, Event.RESUME_BLOCKED): lambda mp: (
            suspended(plan=None),
            ours(0.5, own_v=(0.0, 8.0, 0.0)),
            CFG,
        ),
        (State.SUSPENDED, Event.FADING): lambda mp: (
            suspended(release_since_s=0.4, suspended_ours=False),
            scene(0.5, (AWAY,), mode="MISSION"),
            CFG,
        ),
        (State.SUSPENDED, Event.INELIGIBLE): lambda mp: (suspended(), ours(0.5, **disarmed), CFG),
        (State.SUSPENDED, Event.NO_FLYABLE_PLAN): lambda mp: then_no_plan(
            mp, (suspended(), ours(0.5), CFG)
        ),
        (State.SUSPENDED, Event.THREAT_CONFIRMED): lambda mp: (suspended(), ours(0.5), CFG),
        (State.SUSPENDED, Event.THREAT): lambda mp: (
            suspended(threat_since_s=0.45),
            ours(0.5),
            replace(CFG, alert_confirm_s=0.5),
        ),
        (State.SUSPENDED, Event.NO_THREAT): lambda mp: (
            suspended(threat_ids=(), suspended_ours=False),
            scene(0.5, (FAR, AWAY), mode="MISSION"),
            CFG,
        ),
        # YIELDED
        (State.YIELDED, Event.STALE): lambda mp: (yielded(), scene(2.0, own_t=0.0), CFG),
        (State.YIELDED, Event.STILL_YIELDED): lambda mp: (yielded(), scene(0.5), CFG),
        (State.YIELDED, Event.FADING): lambda mp: (
            replace(yielded(), release_since_s=0.4, threat_ids=()),
            scene(0.5, (FAR,)),
            CFG,
        ),
        (State.YIELDED, Event.INELIGIBLE): lambda mp: (
            replace(yielded(), yielded_ids=()),
            scene(0.5, **disarmed),
            CFG,
        ),
        (State.YIELDED, Event.NO_FLYABLE_PLAN): lambda mp: then_no_plan(
            mp, (replace(yielded(), yielded_ids=()), scene(0.5), CFG)
        ),
        (State.YIELDED, Event.THREAT_CONFIRMED): lambda mp: (
            replace(yielded(), yielded_ids=()),
            scene(0.5),
            CFG,
        ),
        (State.YIELDED, Event.THREAT): lambda mp: (
            replace(yielded(), yielded_ids=(), threat_since_s=0.45),
            scene(0.5),
            replace(CFG, alert_confirm_s=0.5),
        ),
        (State.YIELDED, Event.NO_THREAT): lambda mp: (
            replace(yielded(), threat_ids=()),
            scene(0.5, (FAR,)),
            CFG,
        ),
    }
    for s in State:
        for e in INJECTED:
            rows[(s, e)] = e
    return rows


ROWS = _rows()


def _start(s: State) -> AvoiderState:
    return {
        State.CLEAR: AvoiderState,
        State.ALERT: alert,
        State.AVOIDING: avoiding,
        State.RECOVERING: recovering,
        State.SUSPENDED: suspended,
        State.YIELDED: yielded,
    }[s]()


def test_every_row_has_a_walk():
    assert set(ROWS) == set(TABLE)


@pytest.mark.parametrize("pair", sorted(TABLE, key=lambda p: (p[0].value, p[1].value)), ids=str)
def test_walk_the_row(pair, monkeypatch):
    state, event = pair
    how = ROWS[pair]
    if isinstance(how, Event):
        start = _start(state)
        d, after = inject(how, scene(5.0, ()), start, CFG, "from outside")
    else:
        start, sc, cfg = how(monkeypatch)
        assert start.state is state
        d, after = step(sc, start, cfg)
    assert d.event is event, d.reason
    assert (d.state, d.action) == TABLE[pair]
    assert after.state is d.state
    if d.velocity_cmd_m_s is not None:
        assert d.state in (State.AVOIDING, State.RECOVERING)
        assert np.all(np.isfinite(d.velocity_cmd_m_s))
    if d.state not in (State.AVOIDING, State.RECOVERING):
        assert d.velocity_cmd_m_s is None


# ----- behaviour ---------------------------------------------------------------------------


def test_alert_then_take_over_after_the_confirmation_time():
    cfg = replace(CFG, alert_confirm_s=0.5)
    d1, s1 = step(scene(0.0), AvoiderState(), cfg)
    assert (d1.state, d1.action) == (State.ALERT, Action.ANNOUNCE) and d1.threat_id == "X"
    d2, s2 = step(scene(0.3), s1, cfg)
    assert d2.state is State.ALERT and d2.action is Action.NONE
    d3, s3 = step(scene(0.6), s2, cfg)
    assert (d3.state, d3.action) == (State.AVOIDING, Action.TAKE_OVER)
    assert d3.restore_mode is None and s3.restore_mode == "MISSION"
    assert d3.velocity_cmd_m_s is not None and d3.plan.track_id == "X"
    assert "avoiding X" in d3.reason


def test_a_threat_close_in_time_is_confirmed_after_a_share_of_the_time_left():
    # 2.5 s from its closest approach: half a second would be a fifth of the time there is. The
    # threat is confirmed after alert_confirm_cpa_fraction of the time left instead.
    near = replace(HEAD_ON, position_m=np.array([40.0, 1.0, 0.0]))
    cfg = replace(CFG, alert_confirm_s=0.5, alert_confirm_cpa_fraction=0.1)
    d, s = step(scene(0.0, (near,)), AvoiderState(), cfg)
    assert d.state is State.ALERT and d.threat.cpa_time_s == pytest.approx(2.5, abs=0.01)
    d, s = step(scene(0.1, (near,)), s, cfg)
    assert d.state is State.ALERT
    d, s = step(scene(0.3, (near,)), s, cfg)
    assert (d.state, d.action) == (State.AVOIDING, Action.TAKE_OVER)
    # A fraction of 1 waits the whole half second here; a threat far off always does.
    whole = replace(cfg, alert_confirm_cpa_fraction=1.0)
    state = AvoiderState()
    for t in (0.0, 0.1, 0.3):
        d, state = step(scene(t, (near,)), state, whole)
        assert d.state is State.ALERT
    d, s = step(scene(0.0), AvoiderState(), cfg)
    d, s = step(scene(0.3), s, cfg)
    assert d.state is State.ALERT  # HEAD_ON: 18 s away


@pytest.mark.parametrize(
    ("vehicle", "why"),
    [({"armed": False}, "disarmed"), ({"landed": True}, "landed"), ({"mode": "LAND"}, "mode LAND")],
)
def test_never_takes_over_an_ineligible_vehicle(vehicle, why):
    state = AvoiderState()
    for t in (0.0, 0.1, 0.2):
        d, state = step(scene(t, **vehicle), state, CFG)
        assert d.action is not Action.TAKE_OVER and d.velocity_cmd_m_s is None
    assert d.event is Event.INELIGIBLE and why in d.reason


def test_stale_state_stops_at_once_and_fresh_data_plans_again_from_where_the_vehicle_is():
    s = avoiding()
    d, s = step(ours(0.7, own_t=0.1), s, CFG)
    assert (d.event, d.action, d.state) == (Event.STALE, Action.STOP, State.SUSPENDED)
    assert d.velocity_cmd_m_s is None and "0.60 s old" in d.reason
    assert s.restore_mode == "MISSION"
    # Data is fresh again and the threat is still there: a new plan, the vehicle taken again.
    d, s = step(ours(1.0), s, CFG)
    assert (d.event, d.action, d.state) == (
        Event.THREAT_CONFIRMED,
        Action.TAKE_OVER,
        State.AVOIDING,
    )
    assert d.previous is State.SUSPENDED and d.velocity_cmd_m_s is not None
    assert s.restore_mode == "MISSION"  # still the mission's, not the mode of the stop


@pytest.mark.parametrize(
    ("gap_s", "failsafe_s", "event", "state"),
    [
        (1.2, 1.0, Event.AUTOPILOT_FAILSAFE, State.SUSPENDED),  # PX4, setpoints stopped 1.2 s
        (0.05, 1.0, Event.OVERRIDE, State.YIELDED),  # PX4, setpoints flowing: a pilot
        (5.0, None, Event.OVERRIDE, State.YIELDED),  # ArduPilot: GUIDED never fails safe itself
    ],
)
def test_the_failsafe_rule_tells_the_autopilot_from_a_pilot(gap_s, failsafe_s, event, state):
    d, _s = step(
        ours(
            0.5,
            mode="POSCTL",
            companion_mode=False,
            setpoint_gap_s=gap_s,
            failsafe_gap_s=failsafe_s,
        ),
        avoiding(),
        CFG,
    )
    assert (d.event, d.state, d.action) == (event, state, Action.STOP)
    assert d.setpoint_gap_s == gap_s


def test_after_the_autopilot_failsafe_the_vehicle_is_taken_again_and_handed_back_to_the_mission():
    _, s = step(
        ours(0.5, mode="POSCTL", companion_mode=False, setpoint_gap_s=1.2, failsafe_gap_s=1.0),
        avoiding(),
        CFG,
    )
    assert s.state is State.SUSPENDED and s.fallback_mode == "POSCTL"
    d, s = step(scene(0.6, mode="POSCTL", failsafe_gap_s=1.0, setpoint_gap_s=1.3), s, CFG)
    assert (d.action, d.state) == (Action.TAKE_OVER, State.AVOIDING)
    assert s.restore_mode == "MISSION"


def test_a_pilot_changing_mode_while_suspended_after_a_failsafe_is_a_pilot():
    _, s = step(
        ours(0.5, mode="POSCTL", companion_mode=False, setpoint_gap_s=1.2, failsafe_gap_s=1.0),
        avoiding(),
        CFG,
    )
    d, s = step(
        scene(0.6, (), own_t=-5, mode="ALTCTL", setpoint_gap_s=9.0, failsafe_gap_s=1.0), s, CFG
    )
    assert d.event is Event.STALE  # stale first...
    d, s = step(scene(0.7, (), mode="ALTCTL", setpoint_gap_s=9.0, failsafe_gap_s=1.0), s, CFG)
    assert (d.event, d.state) == (Event.OVERRIDE, State.YIELDED)  # ... then the pilot's choice


def test_a_restart_explains_the_mode_it_brought_and_nothing_after_it():
    # Rebooted after the last heartbeat that showed OFFBOARD: the autopilot's doing.
    d, s = step(
        ours(0.5, mode="POSCTL", companion_mode=False, companion_mode_s=0.3, rebooted_s=0.45),
        avoiding(),
        CFG,
    )
    assert (d.event, d.state, s.fallback_mode) == (
        Event.AUTOPILOT_REBOOTED,
        State.SUSPENDED,
        "POSCTL",
    )
    assert "autopilot restarted" in d.reason
    # A later change of mode (POSCTL shown after the restart), with no new restart, is a
    # pilot's.
    later = {"companion_mode_s": 0.3, "rebooted_s": 0.45, "other_mode_s": 0.5}
    d, s = step(scene(0.7, (), mode="ALTCTL", **later), s, CFG)
    assert (d.event, d.state) == (Event.OVERRIDE, State.YIELDED)
    # Stopped on a lost heartbeat first, the restart not yet seen: the first mode the vehicle
    # shows after it is still the restart's, however the stop came about.
    d, s = step(ours(0.5, own_t=-1.0), avoiding(), CFG)
    assert (d.event, d.state) == (Event.STALE, State.SUSPENDED)
    restarted = {"companion_mode_s": 0.3, "other_mode_s": 0.3, "rebooted_s": 0.45}
    d, s = step(scene(0.9, mode="POSCTL", **restarted), s, CFG)
    assert (d.event, d.state, s.fallback_mode) == (
        Event.AUTOPILOT_REBOOTED,
        State.SUSPENDED,
        "POSCTL",
    )
    # A restart before the vehicle last showed OFFBOARD explains nothing now.
    d, _ = step(
        ours(0.5, mode="POSCTL", companion_mode=False, companion_mode_s=0.3, rebooted_s=0.2),
        avoiding(),
        CFG,
    )
    assert d.event is Event.OVERRIDE


def test_a_stop_decided_ahead_of_the_data_does_not_hold_off_the_next_fresh_state():
    # The stop was decided on a tick, the vehicle time extrapolated past what the autopilot
    # then sent (a simulator paused with its companion, say): the next fresh state plans again.
    d, s = step(ours(1.5, own_t=0.9), avoiding(), CFG)
    assert (d.event, d.state) == (Event.STALE, State.SUSPENDED)
    d, s = step(ours(1.0), s, CFG)
    assert (d.event, d.action) == (Event.THREAT_CONFIRMED, Action.TAKE_OVER)


def test_suspended_with_the_course_back_in_conflict_the_manoeuvre_is_taken_up_again():
    s = suspended()
    assert s.plan is not None  # kept through the stop
    clear_of_it = (0.0, 8.0, 0.0)  # where the vehicle flies now the intruder passes far off
    d, s = step(ours(0.5, own_v=clear_of_it), s, CFG)
    assert (d.event, d.state, d.action) == (Event.RESUME_PLAN, State.AVOIDING, Action.TAKE_OVER)
    assert d.plan.track_id == "X" and d.velocity_cmd_m_s is not None
    assert s.restore_mode == "MISSION"


def test_suspended_with_no_manoeuvre_to_take_up_the_encounter_is_kept_until_it_is_clear():
    s = suspended(plan=None)
    clear_of_it = (0.0, 8.0, 0.0)
    d, s = step(ours(0.5, own_v=clear_of_it), s, CFG)
    assert (d.event, d.state) == (Event.RESUME_BLOCKED, State.SUSPENDED)
    assert s.restore_mode == "MISSION"  # not released: the hand-back is still to come
    d, s = step(ours(0.6, (AWAY,), own_v=clear_of_it), s, CFG)
    assert (d.event, d.action, d.restore_mode) == (
        Event.CLEAR_TO_RESUME,
        Action.HAND_BACK,
        "MISSION",
    )


def test_a_refused_take_over_or_an_internal_error_drops_the_plan():
    d, s = step(scene(3.5), avoiding(seen=False), CFG)
    assert d.event is Event.TAKEOVER_FAILED and s.plan is None
    d, s = inject(Event.INTERNAL_ERROR, ours(1.0), avoiding(), CFG, "boom")
    assert s.state is State.SUSPENDED and s.plan is None


def test_a_refused_take_over_is_tried_again_after_the_retry_delay():
    s = avoiding(seen=False)
    d, s = step(scene(3.5), s, CFG)
    assert (d.event, d.state) == (Event.TAKEOVER_FAILED, State.SUSPENDED)
    d, s = step(scene(4.0), s, CFG)
    assert d.event is Event.HOLD_OFF and d.velocity_cmd_m_s is None
    d, s = step(scene(4.6), s, CFG)
    assert (d.action, d.state) == (Action.TAKE_OVER, State.AVOIDING)


def test_the_threat_passing_while_suspended_hands_the_vehicle_back():
    d, _s = step(ours(0.5, (AWAY,)), suspended(), CFG)
    assert (d.event, d.state, d.action) == (
        Event.CLEAR_TO_RESUME,
        State.RECOVERING,
        Action.HAND_BACK,
    )
    assert d.restore_mode == "MISSION"


def test_a_take_over_while_the_vehicle_goes_back_onto_its_mission_hands_back_to_that_course():
    # Handed back to the mission at 1 s while still flying the avoidance north (the mission's
    # course unknown: the course handed back to is the one taken at, east at 8 m/s), the
    # vehicle is taken again as it turns back. That take-over is to hand back to the course
    # east, not to the turn's velocity; once the vehicle has had time to get back onto it
    # (11.3 m/s of change at the escape's 3 m/s2, and its response), or in another mode than
    # the mission's (a pilot's choice, a restart's), to what it flies then.
    s = recovering()
    d, s = step(scene(1.0, (), own_v=(0.0, 8.0, 0.0), mission_mode="MISSION"), s, CFG)
    assert (d.event, d.state, d.action) == (Event.HANDED_BACK, State.CLEAR, Action.RELEASE)
    assert s.handed_back is not None and s.handed_back.mode == "MISSION"
    np.testing.assert_allclose(s.handed_back.course_m_s, [8.0, 0.0, 0.0])
    assert s.handed_back.until_s == pytest.approx(1.0 + 8.0 * math.sqrt(2.0) / 3.0 + 0.3)

    def taken(t: float, own_v: tuple[float, float, float], **vehicle) -> AvoiderState:
        ahead = np.array(own_v) / np.linalg.norm(own_v)
        track = Track("Y", 200.0 * ahead + [0.0, 0.0, 0.5], -8.0 * ahead, 10.0)
        vehicle.setdefault("mission_mode", "MISSION")
        d, taken = step(scene(t, (track,), own_v=own_v, **vehicle), s, CFG)
        assert (d.state, d.action) == (State.AVOIDING, Action.TAKE_OVER), d.reason
        return taken

    turning = (4.0, 6.0, 0.0)
    np.testing.assert_allclose(taken(1.5, turning).resume_velocity_m_s, [8.0, 0.0, 0.0])
    later = taken(5.5, (6.0, 2.0, 0.0))
    np.testing.assert_allclose(later.resume_velocity_m_s, [6.0, 2.0, 0.0])
    assert later.handed_back is None
    np.testing.assert_allclose(taken(1.5, turning, mode="POSCTL").resume_velocity_m_s, turning)
    restarted = taken(1.5, turning, rebooted_s=1.2)
    np.testing.assert_allclose(restarted.resume_velocity_m_s, turning)
    # A hand-back to another mode than the mission's keeps no course.
    other = replace(recovering(), restore_mode="LOITER")
    _, other = step(scene(1.0, (), own_v=(0.0, 8.0, 0.0), mode="LOITER"), other, CFG)
    assert other.state is State.CLEAR and other.handed_back is None


def test_shutdown_while_avoiding_relinquishes_with_the_mode_to_restore():
    d, s = inject(Event.SHUTDOWN, ours(1.0), avoiding(), CFG, "stopping")
    assert (d.state, d.action, d.restore_mode) == (State.CLEAR, Action.RELINQUISH, "MISSION")
    assert s.restore_mode is None and s.plan is None


def test_an_internal_error_suspends_and_planning_resumes_after_the_delay():
    d, s = inject(Event.INTERNAL_ERROR, ours(1.0), avoiding(), CFG, "boom")
    assert (d.state, d.action) == (State.SUSPENDED, Action.STOP)
    d, s = step(ours(1.5), s, CFG)
    assert d.event is Event.HOLD_OFF
    d, s = step(ours(2.1), s, CFG)
    assert d.action is Action.TAKE_OVER


def test_no_better_plan_is_not_asked_for_again_every_tick(monkeypatch):
    start = avoiding()
    no_plan(monkeypatch)
    turned = (STOPPED,)
    d, s = step(ours(1.5, turned), start, CFG)
    assert d.event is Event.NO_BETTER_PLAN
    d, s = step(ours(1.6, turned), s, CFG)
    assert d.event is not Event.NO_BETTER_PLAN  # the next try waits replan_min_interval_s


def test_the_plan_says_which_way_the_vehicle_itself_turns():
    s = avoiding()
    plan = s.plan
    v0 = np.array([8.0, 0.0, 0.0])
    after = plan.aim.own_velocity_after_m_s
    cross = v0[0] * after[1] - v0[1] * after[0]  # > 0: a right turn in NED
    assert plan.turn_word == ("right" if cross > 0 else "left")
    assert math.copysign(1.0, plan.heading_shift_rad) == math.copysign(1.0, cross)


# ----- no sequence of scenes breaks it -----------------------------------------------------

tick = st.fixed_dictionaries(
    {
        "dt": st.floats(0.02, 1.5),
        "stale": st.booleans(),
        "mode": st.sampled_from(["MISSION", "OFFBOARD", "POSCTL", "LAND", ""]),
        "armed": st.booleans(),
        "heartbeat": st.booleans(),
        "gap": st.floats(0.0, 3.0),
        "track_dx": st.floats(-200, 400),
        "track_dy": st.floats(-50, 50),
        "track": st.booleans(),
    }
)


@settings(max_examples=60)
@given(st.lists(tick, min_size=1, max_size=40))
def test_no_sequence_of_scenes_reaches_a_pair_outside_the_table(ticks):
    s, t = AvoiderState(), 0.0
    for k in ticks:
        t += k["dt"]
        tracks = (
            (Track("X", np.array([k["track_dx"], k["track_dy"], 0.0]), np.array([-8.0, 0, 0]), 10),)
            if k["track"]
            else ()
        )
        sc = Scene.of(
            t,
            Ownship(t - (1.0 if k["stale"] else 0.0), np.zeros(3), np.array([8.0, 0, 0])),
            VehicleStatus(
                armed=k["armed"],
                mode=k["mode"],
                companion_mode=k["mode"] == "OFFBOARD",
                heartbeat_ok=k["heartbeat"],
                setpoint_gap_s=k["gap"],
                failsafe_gap_s=1.0,
            ),
            tracks,
            ownship_radius_m=5.0,
        )
        d, s = step(sc, s, CFG)
        assert (d.previous, d.event) in TABLE
        if d.velocity_cmd_m_s is not None:
            v = d.velocity_cmd_m_s
            assert np.all(np.isfinite(v)) and np.linalg.norm(v) <= LIM.max_speed_m_s + 1e-9


def test_an_escape_for_want_of_a_feasible_turn_is_planned_again():
    from companion.core.planning import escape_plan

    s = avoiding()
    provisional = replace(escape_plan(ours(0.1), 0, CFG), provisional=True)
    s = replace(s, plan=provisional, last_plan_s=0.1)
    d, s = step(ours(0.5), s, CFG)
    assert d.event is not Event.REPLAN  # within replan_min_interval_s
    d, s = step(ours(1.2), s, CFG)
    assert d.event is Event.REPLAN and not s.plan.escape  # a turn onto a tangent now fits
    # A true escape (the track inside its circle) is re-chosen every tick instead.
    close = Track("T1", np.array([12.0, 2.0, 0.0]), np.array([-8.0, 0.0, 0.0]), 10.0)
    inside = escape_plan(ours(2.4, (close,)), 0, CFG)
    d, _ = step(ours(2.5, (close,)), replace(s, plan=inside, last_plan_s=0.0), CFG)
    assert d.event is not Event.REPLAN


def test_an_escape_out_of_the_circle_or_from_a_track_gone_is_planned_again():
    # Out of its circle, an escape would fly on straight away from it: past a new threat, or
    # holding its last heading blind once the track is no longer heard (a seed-2 noisy loss:
    # an escape from a dead-reckoned track held its heading 7 s into another intruder).
    from companion.core.planning import escape_plan

    close = Track("T1", np.array([12.0, 2.0, 0.0]), np.array([-8.0, 0.0, 0.0]), 10.0)
    s = replace(avoiding(), plan=escape_plan(ours(0.1, (close,)), 0, CFG), last_plan_s=0.1)
    away = Track("T1", HEAD_ON.position_m, HEAD_ON.velocity_m_s, 10.0)
    d, s2 = step(ours(1.5, (away,)), s, CFG)  # T1 300 m out and closing: out of its circle
    assert d.event is Event.REPLAN and "out of T1's protected circle" in d.reason
    assert not s2.plan.escape
    other = Track("T2", HEAD_ON.position_m, HEAD_ON.velocity_m_s, 10.0)
    d, s2 = step(ours(1.5, (other,)), s, CFG)  # T1 no longer heard, T2 a threat
    assert d.event is Event.REPLAN and "T1 no longer heard" in d.reason
    assert s2.plan.track_id == "T2" and not s2.plan.escape


def test_a_late_threat_on_the_way_to_b_is_planned_for_though_the_course_after_b_clears_it():
    # The law turns the vehicle 9 deg left over 18 s: the course after B clears a track
    # hovering 17 m right of the way ahead, but the vehicle reaches it in 4 s on the
    # velocity it flies now (a manoeuvring-campaign loss: a second intruder 2.8 s out was
    # checked against the course after B only, and planned for when already inside).
    s = avoiding()
    plan = s.plan
    assert plan.reached_s is None and plan.aim.t_reach_s > 15.0
    flown = s.intended_m_s
    ahead = flown * 4.0
    right = np.array([-flown[1], flown[0], 0.0]) / np.linalg.norm(flown)
    hover = Track("Y", ahead + 17.0 * right, np.zeros(3), 10.0)
    after = plan.aim.own_velocity_after_m_s
    alert_m = 15.0 + CFG.alert_radius_extra_m
    sc = ours(1.2, (HEAD_ON, hover))
    assert not conflicts(sc, after, CFG.alert_radius_extra_m, CFG.alert_horizon_s)
    assert conflicts(sc, flown, CFG.alert_radius_extra_m, CFG.alert_horizon_s)
    assert abs(float(np.cross(after / np.linalg.norm(after), hover.position_m)[2])) > alert_m
    d, s2 = step(sc, s, CFG)
    assert d.event is Event.REPLAN and "new threat Y" in d.reason
    # The plan made for it keeps Y outside its protected circle on the way to B too.
    ca, _ = closest_of_states(
        hover.position_m[None], np.zeros((1, 3)), np.zeros(3), s2.intended_m_s
    )
    assert float(ca.distance_m[0]) > 15.0
    # Past B the vehicle is on the course checked: no second look on the velocity flown.
    reached = replace(s, plan=replace(plan, reached_s=0.5))
    d, _ = step(sc, reached, CFG)
    assert d.event is not Event.REPLAN


def test_a_late_threat_answered_by_a_plan_does_not_replan_it_every_interval():
    # A track hovering beside the way to a head-on's B: the law's mid-turn velocity passes
    # through its alert radius. Planned for once, it is not a reason to plan again while the
    # plan it got is flown (it had been: seven re-plans a second apart, ending in an escape).
    hover = Track("Y", np.array([100.0, -5.0, 0.0]), np.zeros(3), 10.0)
    tracks = [HEAD_ON, hover]
    own_p, own_v = np.zeros(3), np.array([8.0, 0.0, 0.0])
    st, reasons, closest = AvoiderState(), [], math.inf
    for i in range(200):
        t = i * 0.1
        moved = tuple(replace(x, position_m=x.position_m + x.velocity_m_s * t) for x in tracks)
        rel = tuple(replace(x, position_m=x.position_m - own_p) for x in moved)
        mode = "OFFBOARD" if st.state is State.AVOIDING else "MISSION"
        d, st = step(
            scene(t, rel, own_v=own_v, mode=mode, companion_mode=mode == "OFFBOARD"), st, CFG
        )
        if d.event is Event.REPLAN and "new threat Y" in d.reason:
            reasons.append(d.reason)
        if d.velocity_cmd_m_s is not None:
            own_v = own_v + (d.velocity_cmd_m_s - own_v) * 0.1 / 0.5
        own_p = own_p + own_v * 0.1
        closest = min(closest, float(np.linalg.norm(moved[1].position_m - own_p)))
    assert 1 <= len(reasons) <= 2, reasons
    assert closest > 15.0  # the combined protected radius


def test_an_airframe_limit_stops_the_commanding_and_falls_back_to_the_mode_taken_from():
    d, s = step(ours(0.3, airframe=STALLING), avoiding(), CFG)
    assert (d.event, d.action, d.state) == (Event.AIRFRAME_LIMIT, Action.FALL_BACK, State.YIELDED)
    assert d.restore_mode == "MISSION" and d.velocity_cmd_m_s is None
    assert d.violation is STALLING and "airspeed 12.5 m/s below 15.0" in d.reason
    assert d.summary()["airframe"] == "airspeed_low"
    # Off the vehicle for the encounter, even where a pilot's override would be retaken.
    cfg = replace(CFG, retake_after_pilot_override=True)
    d, s = step(scene(0.5, mode="MISSION"), s, cfg)
    assert (d.event, d.state) == (Event.STILL_YIELDED, State.YIELDED)
    # Once that encounter is over, a new threat is acted on as ever.
    d, s = step(scene(1.0, (FAR,), mode="MISSION"), replace(s, threat_ids=()), cfg)
    assert d.state is State.CLEAR and not s.airframe_fallback


def test_the_airframe_fallback_can_be_a_named_safe_mode():
    cfg = replace(CFG, airframe_fallback_mode="RTL")
    d, _ = step(ours(0.3, airframe=STALLING), avoiding(cfg), cfg)
    assert (d.action, d.restore_mode) == (Action.FALL_BACK, "RTL")


def test_a_vehicle_not_following_the_command_is_planned_for_again_from_its_flown_state():
    s = avoiding()
    cmd = s.intended_m_s
    lag = LIM.max_normal_accel_m_s2 * CFG.velocity_time_constant_s
    # Following within the response's lag plus the tolerance: no watch.
    near = cmd + np.array([0.0, lag + 0.5 * CFG.follow_tolerance_m_s, 0.0])
    d, s1 = step(ours(0.5, own_v=tuple(near)), replace(s, last_plan_s=-10.0), CFG)
    assert s1.off_command_since_s is None and d.event is not Event.REPLAN
    # Held 4 m/s slower than asked (an autopilot's own speed cap, say).
    slow = tuple(cmd * (1.0 - 4.0 / np.linalg.norm(cmd)))
    s = replace(s, last_plan_s=-10.0)
    t = 0.5
    while True:
        d, s = step(ours(t, own_v=slow), s, CFG)
        if d.event is Event.REPLAN:
            break
        assert t < 0.5 + CFG.follow_timeout_s + 0.2, "never planned again"
        t = round(t + 0.1, 9)
    assert t >= 0.5 + CFG.follow_timeout_s - 1e-9
    assert "off the command" in d.reason and "from the flown state" in d.reason
    assert s.off_command_since_s is None  # the watch starts again on the new plan


def test_the_follow_watch_can_be_turned_off():
    cfg = replace(CFG, follow_tolerance_m_s=math.inf)
    s = avoiding(cfg)
    slow = tuple(s.intended_m_s * 0.2)
    for k in range(40):
        d, s = step(ours(0.5 + 0.1 * k, own_v=slow), s, cfg)
        assert "off the command" not in d.reason


def test_a_threat_whose_reports_stop_is_still_avoided_and_cleared_before_the_hand_back():
    # The head-on track times out (its reports stop: a drop-out) while avoided. Flown on from
    # where it was last seen it is still the threat, avoided as one, and it would still cross
    # the course back: no hand-back until it has passed it, though the scene holds no track
    # at all. One that was flying away does not hold the hand-back.
    start = avoiding()
    d, st = step(ours(0.3, ()), start, CFG)
    assert d.state is State.AVOIDING and d.event is Event.THREAT_CONFIRMED, d.reason
    assert d.threat is not None and d.threat.id == "X"
    assert [lost.id for lost in st.lost] == ["X"]
    d, st = step(ours(0.4, ()), st, CFG)
    assert d.state is State.AVOIDING and [lost.id for lost in st.lost] == ["X"]
    assert d.velocity_cmd_m_s is not None  # still flying the plan against it
    # After the alert horizon it is forgotten, and the course back is taken.
    d, st = step(ours(0.3 + CFG.alert_horizon_s + 0.2, ()), st, CFG)
    assert d.state is State.RECOVERING, d.reason
    assert st.lost == ()
    away = avoiding()
    _, away = step(ours(0.2, (AWAY,)), away, CFG)
    d, _ = step(ours(0.3, ()), away, CFG)
    assert d.state is State.RECOVERING, d.reason


def test_a_threat_that_noise_drops_between_reports_is_confirmed_from_when_it_first_showed():
    # Noisy tracks: the closest approach jumps in and out of the release radius from one
    # report to the next. The alert fades (held for clear_hysteresis_s) instead of ending, and
    # keeps its start, so the threat is confirmed alert_confirm_s after it first showed; a
    # seed-3 noisy encounter flickered alert -> clear for 5 s and was confirmed too late.
    cfg = replace(CFG, alert_confirm_s=0.5)
    s = AvoiderState()
    events = []
    for i, present in enumerate([1, 0, 0, 1, 0, 1]):
        d, s = step(scene(0.1 * i, (HEAD_ON,) if present else (FAR,)), s, cfg)
        events.append(d.event)
    assert events[:3] == [Event.THREAT, Event.FADING, Event.FADING]
    assert events[3:] == [Event.THREAT, Event.FADING, Event.THREAT_CONFIRMED]  # at 0.5 s
    # Gone for the whole hysteresis: the alert ends, and a new threat starts its count anew.
    s, t = replace(AvoiderState(), state=State.ALERT), 0.0
    d, s = step(scene(t, (HEAD_ON,)), s, cfg)
    for t in (0.1, 1.0, 2.0, 2.2):
        d, s = step(scene(t, (FAR,)), s, cfg)
    assert (d.event, s.state, s.threat_since_s) == (Event.NO_THREAT, State.CLEAR, None)
    d, s = step(scene(2.6, (HEAD_ON,)), s, cfg)
    d, s = step(scene(3.0, (HEAD_ON,)), s, cfg)
    assert d.event is Event.THREAT  # 0.4 s into the new one


def test_a_plan_is_made_anew_for_an_exact_track_its_course_passes_at_the_bare_radius():
    # small-uas encounters 47558 and 72007 of 100,000: a straight track known exactly has no
    # alert margin, and the course flown passed one 0.4 m outside its protected radius; the
    # law's last fraction of a degree and the altitude guard's change of climb spent that.
    s = avoiding()
    plan = replace(s.plan, reached_s=0.5)  # on the tangent: the course is what is flown
    s = replace(s, plan=plan)
    course = plan.aim.own_velocity_after_m_s
    side = np.array([-course[1], course[0], 0.0]) / np.linalg.norm(course)
    quarter_m = CFG.course_radius_extra_m
    for off_m, replans in ((15.0 + 0.4, True), (15.0 + quarter_m + 0.4, False)):
        hover = Track("Z", course * 12.0 + off_m * side, np.zeros(3), 10.0)
        sc = replace(ours(1.2, (HEAD_ON, hover)), acceleration_m_s2=np.zeros(2))
        # The alert's own test finds no threat there: known exactly, it has no margin.
        assert not alert_threats(sc, CFG.alert_radius_extra_m, CFG.alert_horizon_s, course)
        d, _ = step(sc, s, CFG)
        assert (d.event is Event.REPLAN and "new threat Z" in d.reason) is replans, d.reason


def test_a_threat_close_to_its_closest_approach_is_planned_for_inside_the_interval():
    # A track first heard 2 s ahead on the velocity flown, half a second after the plan was
    # made: waiting out replan_min_interval_s for it passed a late-reported intruder 1.6 m
    # inside (a small-uas-noisy loss). It is planned for at once, and once.
    s = avoiding()
    flown = s.intended_m_s
    right = np.array([-flown[1], flown[0], 0.0]) / np.linalg.norm(flown)
    late = Track("Z", flown * 2.0 + 3.0 * right, np.zeros(3), 10.0)
    sc = ours(0.5, (HEAD_ON, late))
    d, s2 = step(sc, s, CFG)
    assert d.event is Event.REPLAN and "new threat Z" in d.reason
    assert "Z" in s2.heard_ids
    d, _ = step(ours(0.6, (HEAD_ON, late)), s2, CFG)
    assert d.event is not Event.REPLAN  # planned with it: the interval again
    # Off, or with its closest approach further than urgent_replan_s: it waits the interval.
    d, _ = step(sc, s, replace(CFG, urgent_replan_s=0.0))
    assert d.event is not Event.REPLAN
    d, _ = step(sc, s, replace(CFG, urgent_replan_s=1.5))
    assert d.event is not Event.REPLAN
    # Nor does a track heard when the plan was made (it was planned with, threat or not).
    d, _ = step(sc, replace(s, heard_ids=frozenset({"X", "Z"})), CFG)
    assert d.event is not Event.REPLAN


@pytest.mark.parametrize("source", [TrackSource.ADSB, TrackSource.OBSTACLE])
def test_ids_new_every_tick_do_not_re_plan_every_tick(source):
    # A proximity sensor's ids are sectors (the same wall has a new one as the vehicle turns),
    # and a forged or churning transmitter can give one aircraft a new id every report: the
    # re-plan interval gives way at most once an interval, and never for an obstacle.
    s = avoiding()
    flown = s.intended_m_s
    right = np.array([-flown[1], flown[0], 0.0]) / np.linalg.norm(flown)
    replans = 0
    for i in range(20):
        t = 0.2 + 0.1 * i
        churned = Track(f"Z{i}", flown * 2.8 + 3.0 * right, np.zeros(3), 10.0, source=source)
        d, s = step(ours(t, (HEAD_ON, churned)), s, CFG)
        replans += d.event is Event.REPLAN
    # Two seconds: a re-plan each interval, and (aircraft only) one each interval gives way to.
    assert replans <= (4 if source is TrackSource.ADSB else 2), replans
    assert replans >= 1


def test_an_escape_is_traded_for_a_turn_into_a_turning_track_only_if_the_escape_clears_it(
    monkeypatch,
):
    # Out of a provisional escape (no turn fitted), the re-plan's turn is refused when its
    # course runs into a track turning now and the escape's own course does not; it is taken
    # when the escape's would run into it too, when it runs into none, and when the escaped
    # track is gone (the escape would hold its last heading blind).
    from companion.core.planning import escape_plan

    turn = avoiding().plan
    escape = replace(escape_plan(scene(0.0), 0, CFG), provisional=True)
    s = replace(avoiding(), plan=escape, last_plan_s=-10.0)
    monkeypatch.setattr(avoider, "plan_avoidance", lambda *_: (turn, "avoiding X: the turn"))

    def hits(turn_enters, escape_enters):
        def enters(_scene, velocity_m_s, _cfg):
            is_turn = np.allclose(velocity_m_s, turn.aim.own_velocity_after_m_s)
            return (
                "enters T's radius in 3.0 s"
                if (turn_enters if is_turn else escape_enters)
                else None
            )

        monkeypatch.setattr(avoider, "turn_enters_turning", enters)

    hits(True, False)
    d, s2 = step(ours(1.5), s, CFG)
    assert d.event is Event.NO_BETTER_PLAN and d.reason.endswith(": escaping on"), d.reason
    assert s2.plan.escape and s2.last_plan_s == 1.5  # tried again after the interval
    for turn_enters, escape_enters in ((True, True), (False, False)):
        hits(turn_enters, escape_enters)
        d, s2 = step(ours(1.5), s, CFG)
        assert d.event is Event.REPLAN and s2.plan is turn, d.reason
    # The escaped track gone (and none lost to put back): the turn is taken.
    hits(True, False)
    d, s2 = step(ours(1.5, (FAR,)), replace(s, seen=None, lost=()), CFG)
    assert d.event is Event.REPLAN and not s2.plan.escape, d.reason
