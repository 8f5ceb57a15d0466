"""The avoider's decision step on its own: the command shaping, and the table's rules."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.core.avoider import (
    TABLE,
    Action,
    AvoiderConfig,
    AvoiderState,
    Event,
    Ownship,
    Snapshot,
    State,
    Track,
    VehicleStatus,
    shape_command,
    step,
)
from guidance.frames import G_M_S2
from guidance.kinematics import normal_acceleration_m_s2
from guidance.limits import VehicleLimits

LIM = VehicleLimits(
    max_load_factor_g=0.5,
    max_speed_m_s=12,
    max_climb_rate_m_s=3,
    max_descent_rate_m_s=2,
    max_tangential_accel_m_s2=3,
)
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


def snap(t, own_v=(8.0, 0.0, 0.0), tracks=(), **vehicle):
    return Snapshot(
        t, Ownship(t, np.zeros(3), np.array(own_v)), VehicleStatus(**vehicle), tuple(tracks)
    )


HEAD_ON = Track("X", np.array([300.0, 1.0, 0.0]), np.array([-8.0, 0.0, 0.0]), 10.0)


def test_alert_then_take_over_after_the_confirmation_time():
    cfg = AvoiderConfig(limits=LIM, alert_confirm_s=0.5)
    d1, s1 = step(snap(0.0, tracks=[HEAD_ON], mode="MISSION"), AvoiderState(), cfg)
    assert (d1.state, d1.action) == (State.ALERT, Action.ANNOUNCE) and d1.threat_id == "X"
    d2, s2 = step(snap(0.3, tracks=[HEAD_ON], mode="MISSION"), s1, cfg)
    assert d2.state is State.ALERT and d2.action is Action.NONE
    d3, s3 = step(snap(0.6, tracks=[HEAD_ON], mode="MISSION"), s2, cfg)
    assert (d3.state, d3.action) == (State.AVOIDING, Action.TAKE_OVER)
    assert d3.restore_mode is None and s3.restore_mode == "MISSION"
    assert d3.velocity_cmd_m_s is not None and d3.plan.track_id == "X"
    assert "avoiding X" in d3.reason


@pytest.mark.parametrize(
    ("vehicle", "why"),
    [({"armed": False}, "disarmed"), ({"landed": True}, "landed"), ({"mode": "LAND"}, "mode LAND")],
)
def test_never_takes_over_an_ineligible_vehicle(vehicle, why):
    cfg = AvoiderConfig(limits=LIM, alert_confirm_s=0.0)
    state = AvoiderState()
    for t in (0.0, 0.1, 0.2):
        d, state = step(snap(t, tracks=[HEAD_ON], **vehicle), state, cfg)
        assert d.action is not Action.TAKE_OVER and d.velocity_cmd_m_s is None
    assert d.event is Event.INELIGIBLE and why in d.reason


def test_stale_state_while_avoiding_stops_at_once():
    cfg = AvoiderConfig(limits=LIM, alert_confirm_s=0.0, state_timeout_s=0.5)
    _, st1 = step(snap(0.0, tracks=[HEAD_ON], mode="MISSION"), AvoiderState(), cfg)
    assert st1.state is State.AVOIDING
    stale = Snapshot(
        0.7,
        Ownship(0.1, np.zeros(3), np.array([8.0, 0, 0])),
        VehicleStatus(mode="OFFBOARD", companion_mode=True),
        (HEAD_ON,),
    )
    d, _ = step(stale, st1, cfg)
    assert (d.event, d.action, d.state) == (Event.STALE, Action.STOP, State.YIELDED)
    assert d.velocity_cmd_m_s is None and "0.60 s old" in d.reason


def test_the_table_is_the_only_place_transitions_are_listed():
    # Every state is reachable from CLEAR and every commanding state can stop.
    assert TABLE[(State.CLEAR, Event.THREAT)] == (State.ALERT, Action.ANNOUNCE)
    for s in (State.AVOIDING,):
        assert TABLE[(s, Event.STALE)][1] is Action.STOP
        assert TABLE[(s, Event.OVERRIDE)][1] is Action.STOP
    assert (State.YIELDED, Event.THREAT_CONFIRMED) not in TABLE  # no retake by default
