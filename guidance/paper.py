"""The paper's two simulation cases (sections 3.4 and 4.2), as scenarios in NED.

Table 1 is missing from the paper; it is reconstructed here from the facts the text states (see
docs/paper-notes.md): the ownship at the origin flying north (path angle pi/2) at 200 m/s, the
obstacle 10 km west and 10 km north flying east at 200 m/s. Then R0 = 10 sqrt(2) km,
v_rel = 200 sqrt(2) m/s toward the obstacle, r_Bu0 = sqrt(R0^2 - (4 km)^2) = 13.56 km,
theta_Bu(t0) = 3 pi/4 + asin(4 / (10 sqrt 2)) = 2.643 rad and T_reach = 48 s, as stated.

Table 2 as printed gives the obstacle the ownship's own direction (both angles reversed: the
two reversals cancel) and so a zero relative velocity; the text's v_rel0 = 200 m/s at
psi_rel0 = pi/4 needs it flying exactly opposite the ownship, which is what is used.

Both are given in the paper's frame (x east, y north, z up; angles counter-clockwise from +x)
and converted to NED here.
"""

from __future__ import annotations

import math

import numpy as np

from guidance.frames import enu_to_ned
from guidance.limits import VehicleLimits
from guidance.scenario import AvoidanceSettings, Body, Scenario

PAPER_RADIUS_M = 2000.0
"""R_P, the radius of the UAV and of the obstacle (both cases)."""

PAPER_LOAD_FACTOR_G = 5.0
"""n, the permissible load factor (both cases)."""

_NO_SPEED_LIMITS = dict(
    max_speed_m_s=math.inf,
    min_speed_m_s=0.0,
    max_climb_rate_m_s=math.inf,
    max_descent_rate_m_s=math.inf,
    max_tangential_accel_m_s2=math.inf,
)


def _paper_body(name: str, pos_enu_m, speed: float, path_rad: float, climb_rad: float) -> Body:
    direction = np.array(
        [
            math.cos(climb_rad) * math.cos(path_rad),
            math.cos(climb_rad) * math.sin(path_rad),
            math.sin(climb_rad),
        ]
    )
    return Body(
        id=name,
        position_m=enu_to_ned(np.asarray(pos_enu_m, dtype=float)),
        velocity_m_s=enu_to_ned(speed * direction),
        radius_m=PAPER_RADIUS_M,
    )


def paper_2d() -> Scenario:
    """Section 3.4, with Table 1 reconstructed: eq 13 with N = 4, b1 = 0.15, the CCW tangent."""
    return Scenario(
        name="paper-2d",
        duration_s=60.0,
        step_s=0.01,
        ownship=_paper_body("uav", (0.0, 0.0, 0.0), 200.0, math.pi / 2.0, 0.0),
        intruders=(_paper_body("obstacle", (-10_000.0, 10_000.0, 0.0), 200.0, 0.0, 0.0),),
        limits=VehicleLimits(max_load_factor_g=PAPER_LOAD_FACTOR_G, **_NO_SPEED_LIMITS),
        avoidance=AvoidanceSettings(
            separation_margin_m=0.0,
            alert_horizon_s=math.inf,
            alert_confirm_s=0.0,  # the paper's law starts at t0, the first tick
            fixed_nav_gain=4.0,
            fixed_b1_per_s=0.15,
            # The paper turns counter-clockwise in its frame: a left turn (side -1) in NED.
            fixed_side=-1,
            resume=False,
            # The paper's space has no ground and no altitude band.
            min_altitude_agl_m=-math.inf,
            altitude_band_m=math.inf,
        ),
    )


def paper_3d() -> Scenario:
    """Section 4.2, Table 2 with the obstacle flying opposite: horizontal B_xy, N = 4, b1 = 0.09."""
    climb = math.atan(math.sqrt(2.0) / 2.0)
    return Scenario(
        name="paper-3d",
        duration_s=100.0,
        step_s=0.01,
        ownship=_paper_body("uav", (0.0, 0.0, 0.0), 100.0, math.pi / 4.0, climb),
        intruders=(
            _paper_body(
                "obstacle", (10_000.0, 10_000.0, 10_000.0), 100.0, 5.0 * math.pi / 4.0, -climb
            ),
        ),
        limits=VehicleLimits(max_load_factor_g=PAPER_LOAD_FACTOR_G, **_NO_SPEED_LIMITS),
        avoidance=AvoidanceSettings(
            separation_margin_m=0.0,
            alert_horizon_s=math.inf,
            alert_confirm_s=0.0,  # the paper's law starts at t0, the first tick
            fixed_nav_gain=4.0,
            fixed_b1_per_s=0.09,
            # sigma_1 = pi/4 - asin(2 R_P / R0): clockwise in the paper's frame, right in NED.
            fixed_side=1,
            resume=False,
            min_altitude_agl_m=-math.inf,
            altitude_band_m=math.inf,
        ),
    )


PAPER_CASES = {"paper-2d": paper_2d, "paper-3d": paper_3d}
