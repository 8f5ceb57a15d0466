import math

import numpy as np
import pytest

from guidance.frames import G_M_S2
from guidance.kinematics import normal_acceleration_m_s2
from guidance.limits import (
    VehicleLimits,
    limit_acceleration,
    limit_velocity,
    track_velocity,
    velocity_within_limits,
)

LIM = VehicleLimits(
    max_load_factor_g=0.5,
    max_speed_m_s=12.0,
    max_climb_rate_m_s=3.0,
    max_descent_rate_m_s=2.0,
    max_tangential_accel_m_s2=2.0,
)


def test_acceleration_is_held_to_the_load_factor_and_the_tangential_limit():
    v = np.array([10.0, 0.0, 0.0])
    a = limit_acceleration([10.0, 30.0, 0.0], v, LIM)
    assert math.isclose(float(normal_acceleration_m_s2(a, v)), 0.5 * G_M_S2)
    assert math.isclose(a[0], 2.0)
    # From rest: the whole acceleration is held to the smaller limit.
    a0 = limit_acceleration([0.0, 30.0, 0.0], np.zeros(3), LIM)
    assert math.isclose(float(np.linalg.norm(a0)), 2.0)


def test_velocity_command_is_clamped_and_nan_is_refused():
    v = limit_velocity([20.0, 0.0, -10.0], LIM)
    # Climb clamped to 3 m/s first, then the speed scaled to 12 m/s along that direction.
    assert math.isclose(float(np.linalg.norm(v)), 12.0)
    assert math.isclose(v[2] / v[0], -3.0 / 20.0)
    assert bool(velocity_within_limits(v, LIM))
    with pytest.raises(ValueError, match="not finite"):
        limit_velocity([math.nan, 0.0, 0.0], LIM)


def test_tracking_a_sharp_command_turns_at_the_limit_never_beyond():
    v = np.array([10.0, 0.0, 0.0])
    worst = 0.0
    for _ in range(200):
        new_v, accel, _ = track_velocity(v, [0.0, 10.0, 0.0], 0.02, LIM, 0.3)
        worst = max(worst, float(normal_acceleration_m_s2(accel, v)) / G_M_S2)
        v = new_v
    assert worst <= 0.5 + 1e-9
    assert worst > 0.49  # it does use the limit
    assert np.linalg.norm(v - [0.0, 10.0, 0.0]) < 0.5


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"max_load_factor_g": 0.0}, "max_load_factor_g = 0.0: must be a positive number"),
        ({"max_speed_m_s": math.nan}, "max_speed_m_s = nan"),
        ({"min_speed_m_s": 20.0}, "min_speed_m_s = 20.0: must be >= 0 and below"),
    ],
)
def test_bad_limits_name_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        VehicleLimits(**kwargs)
