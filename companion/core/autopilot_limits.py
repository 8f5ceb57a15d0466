"""The limits the autopilot itself applies to a companion's velocity commands, from its
parameters, and the tighter of them and the configured ones.

A plan the autopilot will not fly is not flown: asked for 11.35 m/s, an ArduCopter with
WPNAV_SPEED 10 held 10.35 on a course 7 degrees off, and the separation came out 53 m instead
of the planned 60. The parameters are read at connection (PARAM_REQUEST_READ); their units as
stored and their meaning are in docs/autopilot-interfaces.md. Fixed-wing limits are airspeeds
and bank angles, which the fixed-wing interface takes care of: nothing here for them.
"""

from __future__ import annotations

import math
from dataclasses import replace

from guidance.frames import G_M_S2
from guidance.limits import VehicleLimits

MULTIROTOR_PARAMS = {
    "px4": ("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_TILTMAX_AIR"),
    "ardupilot": (
        "WPNAV_SPEED",
        "WPNAV_SPEED_UP",
        "WPNAV_SPEED_DN",
        "WPNAV_ACCEL",
        "ANGLE_MAX",
        "PSC_ANGLE_MAX",
    ),
}
"""What each flavour's multirotor is asked for at connection."""


def autopilot_caps(flavour: str, fixed_wing: bool, params: dict[str, float]) -> dict[str, float]:
    """The caps the autopilot's parameters put on the service's limits, in SI, by the
    ``VehicleLimits`` field they cap; a parameter not (yet) read caps nothing."""
    if fixed_wing:
        return {}
    caps: dict[str, float] = {}

    def cap(field: str, value: float | None) -> None:
        if value is not None and math.isfinite(value) and value > 0.0:
            caps[field] = min(caps.get(field, math.inf), value)

    p = params.get
    if flavour == "px4":
        # PX4 clamps offboard velocity setpoints to these, and the tilt to MPC_TILTMAX_AIR.
        cap("max_speed_m_s", p("MPC_XY_VEL_MAX"))
        cap("max_climb_rate_m_s", p("MPC_Z_VEL_MAX_UP"))
        cap("max_descent_rate_m_s", p("MPC_Z_VEL_MAX_DN"))
        tilt = p("MPC_TILTMAX_AIR")  # deg
        if tilt is not None and 0.0 < tilt < 90.0:
            cap("max_load_factor_g", math.tan(math.radians(tilt)))
        return caps
    cm = 0.01

    def scaled(name: str, by: float) -> float | None:
        value = p(name)
        return None if value is None else value * by

    cap("max_speed_m_s", scaled("WPNAV_SPEED", cm))
    cap("max_climb_rate_m_s", scaled("WPNAV_SPEED_UP", cm))
    cap("max_descent_rate_m_s", scaled("WPNAV_SPEED_DN", cm))
    accel = p("WPNAV_ACCEL")  # cm/s^2: ArduCopter's whole horizontal acceleration
    if accel is not None:
        cap("max_load_factor_g", accel * cm / G_M_S2)
        cap("max_tangential_accel_m_s2", accel * cm)
    # The lean limit: PSC_ANGLE_MAX (deg) when set, else ANGLE_MAX (cdeg).
    lean = p("PSC_ANGLE_MAX")
    lean_deg = lean if lean is not None and lean > 0 else scaled("ANGLE_MAX", 0.01)
    if lean_deg is not None and 0.0 < lean_deg < 90.0:
        cap("max_load_factor_g", math.tan(math.radians(lean_deg)))
    return caps


def tighter(limits: VehicleLimits, caps: dict[str, float]) -> VehicleLimits:
    """``limits`` with each capped field lowered to its cap (never raised)."""
    changes = {field: value for field, value in caps.items() if value < getattr(limits, field)}
    if "max_speed_m_s" in changes and changes["max_speed_m_s"] <= limits.min_speed_m_s:
        del changes["max_speed_m_s"]  # a cap below the speed floor is a misreading: keep ours
    return replace(limits, **changes) if changes else limits
