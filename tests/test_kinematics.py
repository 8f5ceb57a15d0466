import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from guidance.kinematics import (
    absolute_kinematics,
    normal_load_factor_g,
    ownship_rates,
    ownship_velocity,
    relative_kinematics,
)

angles = st.floats(-math.pi, math.pi)
speeds = st.floats(0.5, 300)


@given(speeds, angles, speeds, angles, angles, st.floats(10, 1e4))
def test_eq2_3_equal_eq4_5_with_the_relative_velocity(vu, pu, vo, po, theta, r):
    rel = np.array([vu * math.cos(pu) - vo * math.cos(po), vu * math.sin(pu) - vo * math.sin(po)])
    v_rel, psi_rel = float(np.hypot(*rel)), math.atan2(rel[1], rel[0])
    a = absolute_kinematics(r, theta, vu, pu, vo, po)
    b = relative_kinematics(r, theta, v_rel, psi_rel)
    np.testing.assert_allclose(a, b, atol=1e-9 * max(vu, vo))


@given(st.floats(1, 100), angles, st.floats(-0.5, 0.5), speeds, angles)
def test_eq27_28_are_the_rates_of_v_rel_plus_v_obs(v_rel, psi, psi_dot, vo, po):
    """Turning v_rel at psi_dot (eq 26) moves v_uav = v_rel + v_obs at the eq 27-28 rates."""
    v_obs = vo * np.array([math.cos(po), math.sin(po)])
    h = 1e-6

    def uav(p):
        return ownship_velocity(v_rel * np.array([math.cos(p), math.sin(p)]), v_obs)

    u0, u1, um = uav(psi), uav(psi + psi_dot * h), uav(psi - psi_dot * h)
    speed = float(np.hypot(*u0))
    if speed < 1.0:
        return
    speed_rate = (np.hypot(*u1) - np.hypot(*um)) / (2 * h)
    ang = math.atan2(u1[1], u1[0]) - math.atan2(um[1], um[0])
    ang_rate = (ang + math.pi) % (2 * math.pi) - math.pi
    v_dot, psi_u_dot = ownship_rates(v_rel * psi_dot, psi, math.atan2(u0[1], u0[0]), speed)
    assert math.isclose(float(v_dot), speed_rate, rel_tol=1e-4, abs_tol=1e-5)
    assert math.isclose(float(psi_u_dot), ang_rate / (2 * h), rel_tol=1e-4, abs_tol=1e-5)


def test_normal_load_factor_counts_only_the_turn():
    vel = np.array([20.0, 0.0, 0.0])
    assert math.isclose(float(normal_load_factor_g([3.0, 9.80665, 0.0], vel)), 1.0)
    assert float(normal_load_factor_g([5.0, 0.0, 0.0], vel)) == 0.0
    # From rest there is no normal direction: the whole acceleration counts.
    assert math.isclose(float(normal_load_factor_g([0.0, 9.80665, 0.0], np.zeros(3))), 1.0)
