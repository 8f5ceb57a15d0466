"""The minimum-angle-shift guidance law (eq 13) and its parameter bounds (eq 15, 19, 20).

The law commands the angle of the relative velocity in the avoidance plane:

    psi_rel(t) = N * theta_Bu(t) + c + b0 * exp(-b1 * t)                       (eq 13)

with theta_Bu the line-of-sight angle from the ownship to the aim point B, which is fixed in the
intruder's frame. With ``c = -(N - 1) * theta_Bu(t0)`` the sight angle's stable equilibrium
``c / (1 - N)`` is the initial tangent direction itself (section 3.2), and with
``b0 = psi_rel(t0) - theta_Bu(t0)`` the law starts from the current relative velocity (eq 25).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from guidance.frames import G_M_S2, wrap_pi

MIN_NAV_GAIN = 2.0
"""N must exceed this for the sight-angle rate to decay at B (section 3.1)."""

DEFAULT_SETTLE_EPSILON_RAD = 1e-4
"""The paper's epsilon: the pre-conditioning term must fall below it by T_reach (eq 14)."""


@dataclass(frozen=True)
class LawParameters:
    """Parameters of eq 13 for one engagement; angles in the plane's own convention (rad)."""

    nav_gain: float
    """N, the proportional-navigation coefficient (> 2)."""
    c_rad: float
    """c, the constant deviation angle: -(N - 1) * theta0."""
    b0_rad: float
    """b0, the initial deviation: psi0 - theta0 (eq 12 with the c above)."""
    b1_per_s: float
    """b1, the decay rate of the pre-conditioning term (eq 11), 1/s."""
    theta0_rad: float
    """theta_Bu(t0): the tangent direction the relative velocity must end on."""
    psi0_rad: float
    """psi_rel(t0): the relative velocity angle when the law starts."""


def paper_parameters(
    theta0_rad: float, psi0_rad: float, nav_gain: float, b1_per_s: float
) -> LawParameters:
    """The paper's parameter rule: c = -(N - 1) * theta0, b0 = psi0 - theta0 (section 3.4)."""
    if not nav_gain > MIN_NAV_GAIN:
        raise ValueError(f"nav_gain N = {nav_gain}: must be > {MIN_NAV_GAIN} (section 3.1)")
    if not b1_per_s > 0.0:
        raise ValueError(f"b1 = {b1_per_s}: must be > 0 so that the deviation decays (eq 11)")
    b0 = float(wrap_pi(psi0_rad - theta0_rad))
    return LawParameters(
        nav_gain=float(nav_gain),
        c_rad=-(nav_gain - 1.0) * float(theta0_rad),
        b0_rad=b0,
        b1_per_s=float(b1_per_s),
        theta0_rad=float(theta0_rad),
        psi0_rad=float(psi0_rad),
    )


def b1_bounds(
    b0_rad: float,
    t_reach_s: float,
    rel_speed_m_s: float,
    max_load_factor_g: float,
    epsilon_rad: float = DEFAULT_SETTLE_EPSILON_RAD,
) -> tuple[float, float]:
    """The band of eq 20 for b1 (1/s): (eq 15 lower bound, eq 19 upper bound), with |b0|.

    Lower: the deviation ``|b0| exp(-b1 T)`` must fall below epsilon by T_reach (eq 14-15).
    Upper: the deviation's own initial turn rate ``|b0| b1`` must fit the load factor (eq 18-19).
    The upper bound ignores the N * theta_dot part of the turn rate, so it is necessary, not
    sufficient: ``guidance.synthesis`` checks the whole turn rate.
    When |b0| <= epsilon there is nothing to settle and the lower bound is 0.
    """
    b0 = abs(b0_rad)
    lower = math.log(b0 / epsilon_rad) / t_reach_s if b0 > epsilon_rad else 0.0
    upper = math.inf if b0 == 0.0 else max_load_factor_g * G_M_S2 / (b0 * rel_speed_m_s)
    return lower, upper


def deviation_rad(params: LawParameters, t_s: ArrayLike) -> NDArray[np.float64]:
    """The time-varying deviation f(t) = b0 exp(-b1 t) (eq 11), rad; t from the law's start."""
    return params.b0_rad * np.exp(-params.b1_per_s * np.asarray(t_s, dtype=float))


def commanded_angle_rad(
    params: LawParameters, theta_rad: ArrayLike, t_s: ArrayLike
) -> NDArray[np.float64]:
    """Eq 13: the commanded relative-velocity angle (rad) for the current sight angle to B.

    Written as ``theta0 + N * wrap(theta - theta0) + f(t)``, which is eq 13 with
    ``c = -(N - 1) theta0`` but immune to the 2*pi ambiguity of a raw ``N * theta``.
    """
    delta = wrap_pi(np.asarray(theta_rad, dtype=float) - params.theta0_rad)
    return params.theta0_rad + params.nav_gain * delta + deviation_rad(params, t_s)


def commanded_turn_rate_rad_s(
    params: LawParameters, theta_rate_rad_s: ArrayLike, t_s: ArrayLike
) -> NDArray[np.float64]:
    """Time derivative of eq 13: psi_dot = N theta_dot - b0 b1 exp(-b1 t) (eq 16-17), rad/s."""
    return params.nav_gain * np.asarray(theta_rate_rad_s, dtype=float) - params.b1_per_s * (
        deviation_rad(params, t_s)
    )


PAPER_NAV_GAIN = 4.0
"""N in both of the paper's simulation cases."""


def paper_b1_per_s(lower_per_s: float, upper_per_s: float, t_reach_s: float) -> float:
    """The paper's rule for b1 made a number: it asks only for b1 inside the eq 20 band. Taken
    here as the smoothest admissible value, 5 % above the eq 15 bound, capped by eq 19; when
    the band is empty, eq 19 wins (the airframe's limit before settling); with nothing to
    settle (lower bound 0), 1 / T_reach. 1/s."""
    b1 = 1.05 * lower_per_s if lower_per_s > 0.0 else 1.0 / max(t_reach_s, 1e-3)
    return float(min(b1, upper_per_s))


def plain_pn_parameters(theta0_rad: float, psi0_rad: float, nav_gain: float) -> LawParameters:
    """Plain proportional navigation toward B, the law the paper improves on:
    psi_dot = N theta_dot from the current relative velocity, i.e. eq 13 with the deviation
    b0 held (b1 = 0) instead of decaying, so nothing pre-conditions the approach to B."""
    if not nav_gain > MIN_NAV_GAIN:
        raise ValueError(f"nav_gain N = {nav_gain}: must be > {MIN_NAV_GAIN} (section 3.1)")
    return LawParameters(
        nav_gain=float(nav_gain),
        c_rad=-(nav_gain - 1.0) * float(theta0_rad),
        b0_rad=float(wrap_pi(psi0_rad - theta0_rad)),
        b1_per_s=0.0,
        theta0_rad=float(theta0_rad),
        psi0_rad=float(psi0_rad),
    )
