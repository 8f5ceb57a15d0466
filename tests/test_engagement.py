"""Eq 13 toward B: what the law commands outside its plane."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from guidance.aim import choose_aim_point
from guidance.engagement import law_state
from guidance.limits import VehicleLimits

LIM = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=15.0)


@given(st.floats(-5.0, 5.0), st.floats(-1.0, 1.0), st.floats(0.0, 20.0))
def test_a_horizontal_avoidance_keeps_the_ownships_own_vertical_speed(climb, own_vz, t):
    # Planned against an intruder reported level; flown while its climb rate is reported as
    # anything (ADS-B noise): the ownship's vertical command stays its own.
    own_v = np.array([8.0, 0.0, own_vz])
    rel = np.array([[300.0, 1.0, 0.0]])
    level = np.array([[-8.0, 0.0, 0.0]])
    aim = choose_aim_point(own_v, rel, level, [15.0], [True], LIM, margin_m=10.0).aim
    assert aim is not None and aim.basis.plane.value == "horizontal"
    noisy = np.array([-8.0, 0.0, -climb])
    ls = law_state(aim, 3.0, aim.psi0_rad - aim.theta0_rad, 0.3, t, own_v * t, rel[0], noisy)
    assert ls.own_velocity_cmd_m_s[2] == np.float64(own_vz)
