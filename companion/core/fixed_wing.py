"""What the service asks of a fixed-wing's autopilot: a turn, and the height and airspeed its
energy controller (TECS) is to hold. Pure functions on values; SI units, NED, rad.

The avoider commands a velocity. A fixed-wing flies a course at an airspeed and a height that
its autopilot holds far better than a companion could (docs/fixed-wing.md), so the service
turns the velocity command into:

* the **turn**: the lateral acceleration the command implies through the response the avoider
  plans with, ``a = (v_cmd - v) . n / tau`` (n the unit normal to the present track, right
  positive), held to ``min(n_max g, g tan(bank_max))``: the load factor and the bank limit;
* for ArduPlane's MAV_CMD_GUIDED_CHANGE_HEADING, a **course target** ahead of the present
  course by the error its heading loop turns into that turn's bank: the loop banks GUIDED_P
  centidegrees per rad of error, so ``target = course + atan(a / g) / GUIDED_P``; a target left
  alone (a lost message) is only that lead ahead, and the aircraft then holds it;
* the **altitude** held: the altitude at the take-over; a vertical plan moves it at the plan's
  climb rate, within the climb and descent limits and never more than half the altitude band
  from the take-over altitude (the guard's band is the whole of it);
* the **airspeed** held (ArduPlane's MAV_CMD_GUIDED_CHANGE_SPEED): the airspeed at the
  take-over, within ``[min_speed + margin, max_speed]`` and within the autopilot's own band.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from guidance.frames import G_M_S2
from guidance.limits import VehicleLimits

GUIDED_P_DEFAULT = 5000.0
"""ArduPlane's GUIDED_P default: centidegrees of bank per rad of heading error."""


@dataclass(frozen=True)
class Turn:
    """The turn a velocity command asks of a fixed-wing now."""

    course_rad: float
    """The present course over ground, rad (clockwise from north)."""
    lateral_accel_m_s2: float
    """Across the track, right positive, within ``lateral_limit_m_s2``."""
    lateral_limit_m_s2: float
    ground_speed_m_s: float

    @property
    def turn_rate_rad_s(self) -> float:
        """The course rate this turn flies, rad/s (right positive)."""
        return self.lateral_accel_m_s2 / max(self.ground_speed_m_s, 1.0)

    @property
    def bank_rad(self) -> float:
        """The bank of a coordinated turn pulling this acceleration, rad."""
        return math.atan2(self.lateral_accel_m_s2, G_M_S2)


def lateral_limit_m_s2(limits: VehicleLimits, max_bank_rad: float) -> float:
    """The most lateral acceleration a fixed-wing may be asked for, m/s^2: its load factor
    and the g tan(bank) of its bank limit, whichever is less."""
    return min(limits.max_normal_accel_m_s2, G_M_S2 * math.tan(max_bank_rad))


def turn_of(
    command_m_s: ArrayLike,
    velocity_m_s: ArrayLike,
    time_constant_s: float,
    limits: VehicleLimits,
    max_bank_rad: float,
) -> Turn:
    """The turn that flies a velocity command (NED m/s) from a velocity (NED m/s) through a
    first-order response of ``time_constant_s``, within the lateral limit."""
    v = np.asarray(velocity_m_s, dtype=float)
    c = np.asarray(command_m_s, dtype=float)
    speed = math.hypot(v[0], v[1])
    course = math.atan2(v[1], v[0]) if speed > 0.1 else math.atan2(c[1], c[0])
    normal = np.array([-math.sin(course), math.cos(course)])
    cap = lateral_limit_m_s2(limits, max_bank_rad)
    accel = float((c[:2] - v[:2]) @ normal) / max(time_constant_s, 1e-3)
    return Turn(course, max(-cap, min(cap, accel)), cap, speed)


def heading_target_rad(turn: Turn, guided_p: float = GUIDED_P_DEFAULT) -> float:
    """The CHANGE_HEADING course (rad, in [0, 2 pi)) that ArduPlane's heading loop, banking
    ``guided_p`` centidegrees per rad of error, turns into the turn's bank."""
    gain = math.radians(max(guided_p, 1.0) / 100.0)  # rad of bank per rad of error
    lead = turn.bank_rad / gain
    lead = max(-0.9 * math.pi, min(0.9 * math.pi, lead))  # always the wanted way round
    return (turn.course_rad + lead) % (2.0 * math.pi)


def airspeed_target_m_s(
    airspeed_m_s: float,
    limits: VehicleLimits,
    margin_m_s: float,
    autopilot_band_m_s: tuple[float | None, float | None] = (None, None),
) -> float:
    """The airspeed to hold (m/s): ``airspeed_m_s`` within the configured band, raised by the
    stall margin, and within the autopilot's own band where it is known. Where the bands
    leave nothing between them, the upper bound wins (never above the maximum)."""
    lo = limits.min_speed_m_s + margin_m_s
    hi = limits.max_speed_m_s
    ap_lo, ap_hi = autopilot_band_m_s
    if ap_lo is not None and math.isfinite(ap_lo):
        lo = max(lo, ap_lo + margin_m_s)
    if ap_hi is not None and math.isfinite(ap_hi):
        hi = min(hi, ap_hi)
    return min(max(airspeed_m_s, lo), hi)


def altitude_step_m(
    altitude_m: float,
    takeover_altitude_m: float,
    climb_rate_m_s: float,
    dt_s: float,
    limits: VehicleLimits,
    band_m: float,
) -> float:
    """The held altitude (m, up) after ``dt_s`` of a climb (m/s up; negative: descent) within
    the climb and descent limits, kept within the band (m) of the take-over altitude."""
    rate = min(max(climb_rate_m_s, -limits.max_descent_rate_m_s), limits.max_climb_rate_m_s)
    moved = altitude_m + rate * max(dt_s, 0.0)
    return min(max(moved, takeover_altitude_m - band_m), takeover_altitude_m + band_m)
