"""The mock's vehicle and traffic models, without a socket: the numbers the flights rest on."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_mock.airframe import (
    STANDARD_GRAVITY_M_S2,
    Airframe,
    MockLimits,
    flyable_target,
    load_factor_g,
    track,
)
from sitl_mock.encounter import Body, Manoeuvre
from sitl_mock.modes import Frame
from sitl_mock.traffic import scripted_velocity
from sitl_mock.vehicle import Vehicle

DT = 0.02
SMALL_UAS = MockLimits(
    max_load_factor_g=0.5,
    max_speed_m_s=12.0,
    max_climb_rate_m_s=3.0,
    max_descent_rate_m_s=2.0,
    max_tangential_accel_m_s2=3.0,
)


def fly(vel, target, seconds, tau=0.3, limits=SMALL_UAS):
    """Velocity history and accelerations of ``seconds`` of tracking ``target``."""
    v = np.array(vel, dtype=float)
    vels, accels = [], []
    for _ in range(round(seconds / DT)):
        v_new, a = track(v, target, DT, tau, limits)
        vels.append(v_new)
        accels.append((a, v))
        v = v_new
    return np.array(vels), accels


def test_multirotor_follows_a_small_step_as_a_first_order_lag():
    # 1 m/s more, tau 0.5 s: the demand (2 m/s^2) is inside every limit, so after one time
    # constant 1 - 1/e of the step is flown (the discrete lag: 1 - (1 - dt/tau)^(tau/dt)).
    vels, _ = fly([2.0, 0.0, 0.0], [3.0, 0.0, 0.0], 0.5, tau=0.5)
    expected = 2.0 + (1.0 - (1.0 - DT / 0.5) ** 25)
    assert vels[-1][0] == pytest.approx(expected, abs=1e-9)
    assert expected == pytest.approx(2.0 + (1.0 - math.exp(-1.0)), abs=0.01)
    np.testing.assert_allclose(vels[-1][1:], 0.0, atol=1e-12)


def test_a_sharp_turn_is_flown_at_the_load_factor_limit():
    _, accels = fly([10.0, 0.0, 0.0], [0.0, 10.0, 0.0], 3.0)
    loads = [load_factor_g(a, v) for a, v in accels]
    assert max(loads) <= 0.5 + 1e-9
    assert max(loads) > 0.499  # the limit binds: the demand was far beyond it


def test_speeding_up_is_held_to_the_tangential_limit():
    vels, _ = fly([2.0, 0.0, 0.0], [12.0, 0.0, 0.0], 1.0)
    along = np.diff(vels[:, 0]) / DT
    np.testing.assert_allclose(along[:20], 3.0, atol=1e-9)  # 10 m/s more wanted in 0.3 s


def test_speed_and_vertical_rates_stay_within_the_band():
    vels, _ = fly([0.0, 0.0, 0.0], [30.0, 0.0, 0.0], 20.0)
    assert np.linalg.norm(vels, axis=1).max() <= 12.0 + 1e-9
    assert vels[-1][0] == pytest.approx(12.0, abs=1e-6)
    up, _ = fly([0.0, 0.0, 0.0], [0.0, 0.0, -10.0], 10.0)
    down, _ = fly([0.0, 0.0, 0.0], [0.0, 0.0, 10.0], 10.0)
    assert up[:, 2].min() >= -3.0 - 1e-9 and up[-1][2] == pytest.approx(-3.0, abs=1e-6)
    assert down[:, 2].max() <= 2.0 + 1e-9 and down[-1][2] == pytest.approx(2.0, abs=1e-6)
    np.testing.assert_allclose(flyable_target([0, 0, -10], SMALL_UAS), [0, 0, -3])


def test_from_a_hover_the_whole_acceleration_is_held_to_the_smaller_limit():
    # At rest there is no flight path to split the demand along: 0.5 g (4.9 m/s^2) and 3 m/s^2
    # both apply to the whole of it.
    _, a = track(np.zeros(3), [12.0, 12.0, 0.0], DT, 0.3, SMALL_UAS)
    assert np.linalg.norm(a) == pytest.approx(3.0, abs=1e-9)
    assert a[0] == pytest.approx(a[1])


def test_a_fixed_wing_never_slows_below_its_minimum_airspeed():
    limits = MockLimits(max_load_factor_g=1.0, min_speed_m_s=14.0, max_speed_m_s=25.0)
    airframe = Airframe(frame=Frame.FIXED_WING, limits=limits, max_bank_rad=math.radians(30))
    vehicle = Vehicle(airframe, [0, 0, -60], [18, 0, 0], on_ground=False)
    speeds = []
    for _ in range(round(20 / DT)):
        vehicle.step_velocity(DT, [0.0, 0.0, 0.0])  # asked to hover: it cannot
        speeds.append(vehicle.speed_m_s)
    assert min(speeds) >= 14.0 - 1e-9 and speeds[-1] == pytest.approx(14.0, abs=1e-6)
    # Its bank limit caps the load factor: g tan(30 deg) = 0.577 g, below the 1 g allowed.
    assert airframe.flown_limits().max_load_factor_g == pytest.approx(math.tan(math.radians(30)))
    assert airframe.flown_limits().max_turn_accel_m_s2 == pytest.approx(
        STANDARD_GRAVITY_M_S2 * math.tan(math.radians(30))
    )


def test_limits_refuse_a_minimum_speed_at_or_above_the_maximum():
    with pytest.raises(ValueError, match="min_speed_m_s"):
        MockLimits(min_speed_m_s=15.0, max_speed_m_s=15.0)


def _turner(**manoeuvre) -> Body:
    return Body(
        "T", np.zeros(3), np.array([10.0, 0.0, 0.0]), 10.0, (Manoeuvre(5.0, 2.0, **manoeuvre),)
    )


def test_a_positive_turn_rate_turns_an_intruder_right_over_its_window():
    body = _turner(turn_rate_rad_s=0.2)
    v = body.velocity_m_s
    for k in range(round(10.0 / DT)):
        v = scripted_velocity(body, v, k * DT, DT)
        if k * DT < 5.0:
            np.testing.assert_allclose(v, [10, 0, 0], atol=1e-12)  # not yet
    heading = math.atan2(v[1], v[0])
    assert heading == pytest.approx(0.4, abs=1e-9)  # 0.2 rad/s for [5, 7): north toward east
    assert np.linalg.norm(v) == pytest.approx(10.0, abs=1e-9) and v[2] == 0.0


def test_a_climb_rate_is_positive_up_and_lasts_its_window():
    body = _turner(climb_rate_m_s=2.0)
    assert scripted_velocity(body, body.velocity_m_s, 4.99, DT)[2] == 0.0
    assert scripted_velocity(body, body.velocity_m_s, 5.0, DT)[2] == -2.0  # NED: up is -z
    assert scripted_velocity(body, np.array([10.0, 0.0, -2.0]), 7.0, DT)[2] == -2.0  # kept
    assert not body.manoeuvres[0].active(7.0)
