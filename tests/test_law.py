import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from guidance.law import (
    b1_bounds,
    commanded_angle_rad,
    commanded_turn_rate_rad_s,
    deviation_rad,
    paper_parameters,
)

THETA0_2D = 3 * math.pi / 4 + math.asin(4000 / (10_000 * math.sqrt(2)))  # 2.643 rad


def test_paper_rule_starts_on_the_current_relative_velocity_and_ends_on_the_tangent():
    p = paper_parameters(THETA0_2D, 3 * math.pi / 4, 4.0, 0.15)
    assert round(THETA0_2D, 3) == 2.643
    assert math.isclose(p.c_rad, -3.0 * THETA0_2D)
    assert math.isclose(p.b0_rad, 3 * math.pi / 4 - THETA0_2D)
    # eq 25: at t0 the law reproduces psi_rel(t0); section 3.2: equilibrium c / (1 - N) = theta0.
    assert math.isclose(float(commanded_angle_rad(p, THETA0_2D, 0.0)), 3 * math.pi / 4)
    assert math.isclose(p.c_rad / (1 - p.nav_gain), THETA0_2D)
    # With the deviation gone and the sight angle on theta0, the command is theta0.
    assert math.isclose(float(commanded_angle_rad(p, THETA0_2D, 1e3)), THETA0_2D)


def test_b1_band_of_the_paper_2d_case():
    b0 = 3 * math.pi / 4 - THETA0_2D
    t_reach = math.sqrt(200e6 - 16e6) / (200 * math.sqrt(2))
    lo, hi = b1_bounds(b0, t_reach, 200 * math.sqrt(2), 5.0)
    assert math.isclose(lo, math.log(abs(b0) / 1e-4) / t_reach)  # eq 15 with |b0|
    assert math.isclose(hi, 5.0 * 9.80665 / (abs(b0) * 200 * math.sqrt(2)))  # eq 19
    assert 0.165 < lo < 0.167 and 0.604 < hi < 0.605
    # The paper's b1 = 0.15 sits just under the eq 15 bound: the deviation is 2.1e-4 at T_reach.
    assert lo > 0.15
    assert 2.0e-4 < abs(b0) * math.exp(-0.15 * t_reach) < 2.2e-4


def test_nothing_to_settle_gives_zero_lower_bound():
    assert b1_bounds(0.0, 10.0, 10.0, 1.0) == (0.0, math.inf)


@pytest.mark.parametrize(
    ("n", "b1", "message"),
    [(2.0, 0.1, "nav_gain N = 2.0: must be > 2"), (3.0, 0.0, "b1 = 0.0: must be > 0")],
)
def test_parameters_outside_the_paper_conditions_are_refused(n, b1, message):
    with pytest.raises(ValueError, match=message):
        paper_parameters(0.0, 0.1, n, b1)


def test_law_is_immune_to_the_angle_wrap():
    p = paper_parameters(math.pi - 0.01, math.pi - 0.2, 4.0, 0.5)
    near = commanded_angle_rad(p, -math.pi + 0.01, 0.0)  # 0.02 rad past theta0, across +-pi
    assert math.isclose(float(near), math.pi - 0.01 + 4 * 0.02 + (-0.19), abs_tol=1e-9)


@given(st.floats(2.1, 8), st.floats(0.01, 2), st.floats(-1, 1), st.floats(0, 20))
def test_turn_rate_is_the_derivative_of_eq13(n, b1, b0, t):
    p = paper_parameters(0.3, 0.3 + b0, n, b1)
    theta_rate = 0.01
    h = 1e-6
    num = (
        commanded_angle_rad(p, 0.3 + theta_rate * (t + h), t + h)
        - commanded_angle_rad(p, 0.3 + theta_rate * (t - h), t - h)
    ) / (2 * h)
    assert math.isclose(
        float(commanded_turn_rate_rad_s(p, theta_rate, t)), float(num), rel_tol=1e-4, abs_tol=1e-7
    )
    assert math.isclose(float(deviation_rad(p, 0.0)), p.b0_rad)
