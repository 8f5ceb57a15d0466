"""The loops a fixed-wing autopilot closes itself, as the mock runs them for both flavours.

* **TECS** (total energy control): throttle supplies the total energy rate that the height and
  speed targets need (climb within the climb and sink limits, speed change within a ramp);
  pitch shares it between height and speed, and gives speed priority when the throttle is at
  a stop (out of thrust and slow it gives up the height target and glides at its airspeed
  rather than stall). It knows its own
  airframe: the body pitch it asks for is the flight path it wants plus the angle of attack
  that lifts the load at the present speed.
* **Course to bank**: a proportional bank demand on the course error (the turn the shorter
  way round), within a bank limit.
* **Stall prevention** (ArduPlane's): below the minimum airspeed the bank is held to 25 deg;
  above it, to the bank whose load factor 1/cos(bank) stays under (V / V_min)^2.
* **Orbit** and **path** following: the course that converges on a circle or on a line.

Angles in rad, speeds in m/s, heights in m (up); the airframe's state is
:class:`sitl_mock.aero.AeroState`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sitl_mock.aero import AeroModel, AeroState, G, drag_g, trim_alpha_rad

STALL_PREVENTION_MIN_BANK_RAD = math.radians(25.0)


def wrap(angle_rad: float) -> float:
    """An angle wrapped into [-pi, pi)."""
    return (angle_rad + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class TecsLimits:
    """What TECS may ask for: m/s climb and sink, rad pitch, throttle 0..1, m/s^2 speed ramp."""

    climb_max_m_s: float
    sink_max_m_s: float
    pitch_min_rad: float = math.radians(-25.0)
    pitch_max_rad: float = math.radians(20.0)
    throttle_min: float = 0.0
    throttle_max: float = 1.0
    speed_accel_m_s2: float = 2.0
    min_airspeed_m_s: float = 0.0
    """Below this TECS gives speed priority whatever the throttle."""


@dataclass
class Tecs:
    """A TECS-like height and speed hold (its integrator is its only state)."""

    height_gain_per_s: float = 0.3
    speed_gain_per_s: float = 0.6
    energy_gain: float = 1.2
    integral_gain_per_s: float = 0.3
    integral: float = 0.0

    def reset(self) -> None:
        self.integral = 0.0

    def step(
        self,
        s: AeroState,
        climb_rate_m_s: float,
        accel_m_s2: float,
        height_target_m: float,
        speed_target_m_s: float,
        limits: TecsLimits,
        model: AeroModel,
        dt: float,
    ) -> tuple[float, float]:
        """(body pitch demand rad, throttle 0..1) for one step of ``dt`` s, given the present
        climb rate (m/s up) and acceleration along the path (m/s^2)."""
        v = s.airspeed_m_s
        height = -float(s.position_m[2])
        climb_d = self.height_gain_per_s * (height_target_m - height)
        climb_d = max(-limits.sink_max_m_s, min(limits.climb_max_m_s, climb_d))
        accel_d = self.speed_gain_per_s * (speed_target_m_s - v)
        accel_d = max(-limits.speed_accel_m_s2, min(limits.speed_accel_m_s2, accel_d))
        load = math.cos(s.gamma_rad) / max(math.cos(s.bank_rad), 0.2)
        # Throttle: the total energy rate (as a flight-path angle) the targets need.
        need = drag_g(v, load, s.rudder, model) + climb_d / v + accel_d / G
        error = (climb_d - climb_rate_m_s) / v + (accel_d - accel_m_s2) / G
        raw = (need + self.energy_gain * error + self.integral) / model.thrust_to_weight
        throttle = max(limits.throttle_min, min(limits.throttle_max, raw))
        if throttle == raw:  # no wind-up against a stop
            self.integral += self.integral_gain_per_s * error * dt
            self.integral = max(-0.3, min(0.3, self.integral))
        # Pitch: the flight path for the climb; at a throttle stop, or slow, speed comes first.
        # Out of thrust and slow (TECS's underspeed), the height is given up altogether.
        saturated = throttle in (limits.throttle_min, limits.throttle_max) and raw != throttle
        underspeed = raw > limits.throttle_max and v < speed_target_m_s - 1.0
        gamma_d = 0.0 if underspeed else math.asin(max(-0.9, min(0.9, climb_d / v)))
        weight = 1.0 if saturated or v < limits.min_airspeed_m_s else 0.15
        gamma_d -= weight * (accel_d - accel_m_s2) / G
        pitch = gamma_d + trim_alpha_rad(v, load, model)
        return max(limits.pitch_min_rad, min(limits.pitch_max_rad, pitch)), throttle


def course_to_bank(course_error_rad: float, gain: float, limit_rad: float) -> float:
    """A proportional bank demand (rad) on a course error (rad, wrapped: the shorter way)."""
    return max(-limit_rad, min(limit_rad, gain * wrap(course_error_rad)))


def stall_prevention_bank_rad(airspeed_m_s: float, min_airspeed_m_s: float) -> float:
    """ArduPlane's stall prevention: the most bank allowed at an airspeed (m/s)."""
    if min_airspeed_m_s <= 0.0 or airspeed_m_s < min_airspeed_m_s:
        return STALL_PREVENTION_MIN_BANK_RAD
    ratio = (min_airspeed_m_s / airspeed_m_s) ** 2
    return max(math.acos(min(ratio, 1.0)), STALL_PREVENTION_MIN_BANK_RAD)


def bank_for_accel(lateral_accel_m_s2: float) -> float:
    """The bank (rad) of a coordinated turn pulling a lateral acceleration (m/s^2)."""
    return math.atan2(lateral_accel_m_s2, G)


def orbit_course(position_m: NDArray, centre_m: NDArray, radius_m: float) -> float:
    """The course (rad) that converges on a clockwise circle of ``radius_m`` around
    ``centre_m`` (NED m) and flies round it."""
    rel = np.asarray(position_m[:2], dtype=float) - np.asarray(centre_m[:2], dtype=float)
    d = float(np.hypot(*rel))
    if d < 1e-3:
        rel, d = np.array([1.0, 0.0]), 1.0
    radial = rel / d
    tangent = np.array([-radial[1], radial[0]])
    k = max(-1.0, min(1.0, (d - radius_m) / radius_m))
    direction = tangent - k * radial
    return math.atan2(direction[1], direction[0])


def path_course(
    position_m: NDArray, point_m: NDArray, bearing_rad: float, lookahead_m: float
) -> float:
    """The course (rad) that converges on the line through ``point_m`` (NED m) along
    ``bearing_rad``, reaching it over about ``lookahead_m``."""
    rel = np.asarray(position_m[:2], dtype=float) - np.asarray(point_m[:2], dtype=float)
    right = np.array([-math.sin(bearing_rad), math.cos(bearing_rad)])
    cross_track = float(rel @ right)  # positive: right of the line
    return bearing_rad - math.atan2(cross_track, max(lookahead_m, 1.0))
