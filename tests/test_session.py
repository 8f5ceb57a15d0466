"""The session alone (no socket): the setpoint stream across phase changes, its pacing in
vehicle time, and STATUSTEXT chunking."""

from __future__ import annotations

import itertools
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.autopilot import Adapter
from companion.core.avoider import Action, Decision, Event, State
from companion.core.clock import VehicleClock
from companion.core.scene import Ownship, Scene, VehicleStatus
from companion.core.session import Session, SessionSettings, statustext_chunks
from guidance.frames import G_M_S2
from guidance.limits import VehicleLimits

LIM = VehicleLimits(
    max_load_factor_g=0.5,
    max_speed_m_s=12.0,
    max_climb_rate_m_s=3.0,
    max_descent_rate_m_s=2.0,
    max_tangential_accel_m_s2=3.0,
)
RATE_HZ = 20.0


def _session() -> Session:
    clock = VehicleClock()
    clock.observe(0.0)
    s = Session(SessionSettings(setpoint_rate_hz=RATE_HZ, limits=LIM), clock)
    s.connected(Adapter("px4", False), 1)
    s.mode_seen("OFFBOARD")
    return s


def _decision(t: float, action: Action, state: State, cmd) -> Decision:
    return Decision(
        t_s=t,
        state=state,
        previous=State.AVOIDING,
        event=Event.THREAT,
        action=action,
        reason="",
        velocity_cmd_m_s=None if cmd is None else np.asarray(cmd, dtype=float),
        vehicle_mode="OFFBOARD",
    )


def _scene(t: float) -> Scene:
    return Scene(t, Ownship(t, np.zeros(3), np.array([8.0, 0.0, 0.0])), VehicleStatus())


def _setpoints(messages) -> list[np.ndarray]:
    return [
        np.array([m.vx, m.vy, m.vz])
        for m in messages
        if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    ]


velocity = st.tuples(st.floats(-12, 12), st.floats(-12, 12), st.floats(-3, 2)).map(np.array)
phase = st.tuples(
    st.sampled_from([Action.TAKE_OVER, Action.REPLAN, Action.COMMAND, Action.HAND_BACK]),
    velocity,
    st.integers(1, 30),  # ticks of the stream this phase lasts
)


@settings(max_examples=60)
@given(velocity, st.lists(phase, min_size=1, max_size=8))
def test_setpoints_never_step_more_than_the_limits_allow_across_phase_changes(start, phases):
    s = _session()
    t, period = 0.0, 1.0 / RATE_HZ
    sent: list[tuple[float, np.ndarray]] = []
    first = True
    for action, cmd, ticks in phases:
        state = State.RECOVERING if action is Action.HAND_BACK else State.AVOIDING
        if first:
            cmd, action = start, Action.TAKE_OVER
            first = False
        out = s.decided(_decision(t, action, state, cmd), _scene(t))
        sent += [(t, v) for v in _setpoints(out)]
        for _ in range(ticks):
            t = round(t + period, 9)
            sent += [(t, v) for v in _setpoints(s.tick(t))]
    times = [a for a, _ in sent]
    assert all(b - a >= period - 1e-9 for a, b in itertools.pairwise(times))
    for (t0, a), (t1, b) in itertools.pairwise(sent):
        dt = t1 - t0
        step = b - a
        speed = float(np.linalg.norm(a))
        along = float(step @ a) / speed if speed > 1e-3 else 0.0
        normal = math.sqrt(max(float(step @ step) - along * along, 0.0))
        assert normal / dt <= LIM.max_normal_accel_m_s2 * (1 + 1e-6) + 1e-9
        assert np.linalg.norm(b) <= LIM.max_speed_m_s + 1e-9
        assert -LIM.max_climb_rate_m_s - 1e-9 <= b[2] <= LIM.max_descent_rate_m_s + 1e-9


def test_setpoints_are_evenly_spaced_in_vehicle_time_and_each_a_new_value():
    s = _session()
    out = s.decided(_decision(0.0, Action.TAKE_OVER, State.AVOIDING, [8.0, 0.0, 0.0]), _scene(0))
    s.decided(_decision(0.0, Action.COMMAND, State.AVOIDING, [0.0, 8.0, 0.0]), _scene(0))
    stamps = [m.time_boot_ms for m in out if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    values = _setpoints(out)
    t = 0.0
    for _ in range(40):
        t = round(t + 0.01, 9)  # ticked faster than the rate: only due setpoints go out
        msgs = s.tick(t)
        stamps += [m.time_boot_ms for m in msgs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
        values += _setpoints(msgs)
    assert np.diff(stamps).tolist() == [50] * (len(stamps) - 1)
    # Turning 90 degrees at 0.5 g takes longer than these 0.4 s: every setpoint moves on.
    assert all(np.linalg.norm(b - a) > 0 for a, b in itertools.pairwise(values))
    normal, along = 0.5 * G_M_S2 * 0.05, LIM.max_tangential_accel_m_s2 * 0.05
    assert max(np.linalg.norm(b - a) for a, b in itertools.pairwise(values)) <= (
        math.hypot(normal, along) * 1.0001
    )


def test_a_stop_ends_the_stream_at_once_and_the_next_starts_afresh():
    s = _session()
    s.decided(_decision(0.0, Action.TAKE_OVER, State.AVOIDING, [8.0, 0.0, 0.0]), _scene(0))
    stop = _decision(0.1, Action.STOP, State.SUSPENDED, None)
    assert _setpoints(s.decided(stop, _scene(0.1))) == []
    assert _setpoints(s.tick(0.2)) == [] and s.sent is None


def test_a_take_over_sends_its_first_setpoint_before_saying_so():
    # What the take-over says goes to the GCS after the setpoint: the setpoint is what the
    # vehicle is waiting for, and a long text is several messages.
    s = _session()
    take = _decision(0.0, Action.TAKE_OVER, State.AVOIDING, [8.0, 0.0, 0.0])
    out = s.decided(take, _scene(0))
    kinds = [m.get_type() for m in out]
    assert kinds[0] == "SET_POSITION_TARGET_LOCAL_NED" and "STATUSTEXT" in kinds, kinds


def test_a_long_status_text_is_sent_as_mavlink_2_chunks_of_one_id():
    text = "angleshift: " + "x" * 120
    chunks = statustext_chunks(mav.MAV_SEVERITY_INFO, text, 7)
    assert [c.chunk_seq for c in chunks] == [0, 1, 2]
    assert {c.id for c in chunks} == {7}
    assert "".join(c.text for c in chunks) == text
    assert len(statustext_chunks(mav.MAV_SEVERITY_INFO, "short", 8)) == 1
    assert statustext_chunks(mav.MAV_SEVERITY_INFO, "short", 8)[0].id == 0
    exact = statustext_chunks(mav.MAV_SEVERITY_INFO, "y" * 100, 9)
    assert [len(c.text) for c in exact] == [50, 50, 0]  # an empty chunk says it has ended


def _plan(track: str = "X1"):
    from companion.core.planning import plan_avoidance
    from companion.core.settings import AvoiderConfig

    own = Ownship(0.0, np.zeros(3), np.array([8.0, 0.0, 0.0]))
    scene = Scene(
        0.0,
        own,
        VehicleStatus(),
        ids=(track,),
        position_m=np.array([[300.0, 5.0, 0.0]]),
        velocity_m_s=np.array([[-8.0, 0.0, 0.0]]),
        radius_m=np.array([15.0]),
    )
    plan, why = plan_avoidance(scene, (track,), AvoiderConfig(limits=LIM))
    assert plan is not None, why
    return plan


def _texts(messages) -> list[str]:
    return [m.text for m in messages if m.get_type() == "STATUSTEXT"]


def test_a_replan_to_much_the_same_turn_is_not_said_again():
    from dataclasses import replace

    s = _session()
    plan = _plan()
    take = replace(_decision(0.0, Action.TAKE_OVER, State.AVOIDING, [8, 0, 0]), plan=plan)
    assert len(_texts(s.decided(take, _scene(0)))) == 1
    said = []
    for k in range(1, 8):  # every 3 s, beyond the per-kind interval
        t = 3.0 * k
        again = replace(plan, heading_shift_rad=plan.heading_shift_rad * (1 + 0.01 * k))
        d = replace(_decision(t, Action.REPLAN, State.AVOIDING, [8, 0, 0]), plan=again)
        said += _texts(s.decided(d, _scene(t)))
    assert said == []
    other = replace(_decision(30.0, Action.REPLAN, State.AVOIDING, [8, 0, 0]), plan=_plan("X2"))
    assert _texts(s.decided(other, _scene(30.0))) == [
        f"angleshift: replan X2: {other.plan.turn_word} "
        f"{abs(math.degrees(other.plan.heading_shift_rad)):.0f} deg"
    ]
