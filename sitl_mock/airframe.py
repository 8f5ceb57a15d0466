"""The mock's airframe: what it can fly, and what it makes of what its autopilot asks.

The vehicle is a point mass. Its autopilot's velocity loop is a first-order lag: it asks for
the acceleration (target - velocity) / time constant. The airframe grants what it can of that
demand, split along its flight path:

* across the path (turning): at most its load factor, ``max_load_factor_g`` g;
* along the path (speeding up, slowing down): at most ``max_tangential_accel_m_s2``, and never so
  much that one step leaves the speed band (a fixed-wing cannot slow below its minimum airspeed,
  nothing flies faster than its maximum);
* from a hover there is no path to split along, so the whole demand is held to the smaller of
  the two limits.

The result is kept within the flight envelope (climb and descent rates, maximum speed). All of
it is in NED: metres, m/s, m/s^2; a climb is a negative z velocity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sitl_mock.aero import AeroModel
from sitl_mock.modes import Frame

STANDARD_GRAVITY_M_S2 = 9.80665
"""g, the unit of the load factor."""

_AT_REST_M_S = 1e-3
"""Below this speed the vehicle has no flight path to turn off: it is hovering."""


@dataclass(frozen=True)
class MockLimits:
    """The airframe's performance, from the scenario's ``limits:`` section."""

    max_load_factor_g: float = 2.0
    """Acceleration across the flight path, in g (gravity not counted)."""
    max_speed_m_s: float = 15.0
    min_speed_m_s: float = 0.0
    """Minimum airspeed of a fixed-wing; 0 for a vehicle that hovers."""
    max_climb_rate_m_s: float = 3.0
    max_descent_rate_m_s: float = 2.0
    max_tangential_accel_m_s2: float = 5.0
    """Acceleration along the flight path."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_speed_m_s < self.max_speed_m_s:
            raise ValueError(
                f"min_speed_m_s = {self.min_speed_m_s}: must be from 0 to below "
                f"max_speed_m_s = {self.max_speed_m_s}"
            )

    @property
    def max_turn_accel_m_s2(self) -> float:
        """The load factor as an acceleration across the flight path, m/s^2."""
        return self.max_load_factor_g * STANDARD_GRAVITY_M_S2


@dataclass(frozen=True)
class Airframe:
    """The mock airframe: its kind, performance and autopilot response."""

    frame: Frame = Frame.MULTIROTOR
    limits: MockLimits = field(default_factory=MockLimits)
    time_constant_s: float = 0.3
    """First-order velocity response of the autopilot."""
    max_bank_rad: float = math.radians(35.0)
    """Fixed-wing bank limit."""
    cruise_speed_m_s: float = 15.0
    """Fixed-wing cruise airspeed (no wind: airspeed = ground speed)."""
    battery_capacity_s: float = 1800.0
    """Endurance at hover/cruise, s: sets the reported battery state."""
    aero: AeroModel = field(default_factory=AeroModel)
    """A fixed-wing's aerodynamics, flown in the companion's mode (:mod:`sitl_mock.aero`)."""

    def flown_limits(self) -> MockLimits:
        """The limits the physics applies. A fixed-wing turns by banking, and a coordinated
        turn at bank b pulls g tan(b) across the path: its bank limit caps the load factor."""
        if self.frame is Frame.MULTIROTOR:
            return self.limits
        bank_g = math.tan(self.max_bank_rad)
        return replace(self.limits, max_load_factor_g=min(self.limits.max_load_factor_g, bank_g))


def _scaled_to(vec: NDArray, magnitude: float) -> NDArray:
    """``vec`` shortened to ``magnitude`` if it is longer."""
    n = float(np.linalg.norm(vec))
    return vec * (magnitude / n) if n > magnitude else vec


def flyable_target(target_m_s: ArrayLike, limits: MockLimits) -> NDArray[np.float64]:
    """A velocity target (NED m/s) as the autopilot passes it on: the vertical rate within the
    climb and descent rates, then the speed within the band, along the target's own direction."""
    v = np.array(target_m_s, dtype=float)
    v[2] = min(max(v[2], -limits.max_climb_rate_m_s), limits.max_descent_rate_m_s)
    speed = float(np.linalg.norm(v))
    if speed > limits.max_speed_m_s:
        v *= limits.max_speed_m_s / speed
    elif 1e-9 < speed < limits.min_speed_m_s:
        v *= limits.min_speed_m_s / speed
    return v


def granted_acceleration(
    demand_m_s2: ArrayLike, vel_m_s: ArrayLike, dt_s: float, limits: MockLimits
) -> NDArray[np.float64]:
    """What the airframe makes of an acceleration demand (NED m/s^2) for one step of ``dt_s``
    at velocity ``vel_m_s``: see the module docstring."""
    demand = np.asarray(demand_m_s2, dtype=float)
    vel = np.asarray(vel_m_s, dtype=float)
    speed = float(np.linalg.norm(vel))
    turn_cap = limits.max_turn_accel_m_s2
    along_cap = limits.max_tangential_accel_m_s2
    if speed < _AT_REST_M_S:
        return _scaled_to(demand, min(turn_cap, along_cap))
    path = vel / speed
    along = float(demand @ path)
    across = _scaled_to(demand - along * path, turn_cap)
    # The speed band, as bounds on this step's change of speed along the path; the tangential
    # limit wins where they conflict (a vehicle outside its band returns at that rate).
    faster = min(along_cap, max((limits.max_speed_m_s - speed) / dt_s, -along_cap))
    slower = -along_cap
    if limits.min_speed_m_s > 0.0:
        slower = max(slower, min((limits.min_speed_m_s - speed) / dt_s, along_cap))
    along = min(max(along, slower), faster)
    return across + along * path


def within_envelope(vel_m_s: ArrayLike, limits: MockLimits) -> NDArray[np.float64]:
    """A velocity (NED m/s) held to the climb and descent rates and the maximum speed.

    The maximum speed is kept by scaling the velocity down along itself, which only ever
    lessens the turn. The minimum speed is not imposed here: it bounds the acceleration along
    the path instead, so that a fixed-wing accelerating on its take-off run is not teleported
    to flying speed."""
    v = np.array(vel_m_s, dtype=float)
    v[2] = min(max(v[2], -limits.max_climb_rate_m_s), limits.max_descent_rate_m_s)
    return _scaled_to(v, limits.max_speed_m_s)


def accelerate(
    vel_m_s: ArrayLike, demand_m_s2: ArrayLike, dt_s: float, limits: MockLimits
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One step of ``dt_s`` under an acceleration demand: (new velocity m/s, the acceleration
    actually flown m/s^2), both NED."""
    vel = np.asarray(vel_m_s, dtype=float)
    new_v = within_envelope(
        vel + granted_acceleration(demand_m_s2, vel, dt_s, limits) * dt_s, limits
    )
    return new_v, (new_v - vel) / dt_s


def track(
    vel_m_s: ArrayLike,
    target_m_s: ArrayLike,
    dt_s: float,
    time_constant_s: float,
    limits: MockLimits,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One step of ``dt_s`` of the autopilot's first-order velocity loop chasing a target:
    (new velocity m/s, the acceleration flown m/s^2), both NED. A time constant shorter than
    the step is a step: the loop cannot close faster than it runs."""
    vel = np.asarray(vel_m_s, dtype=float)
    demand = (flyable_target(target_m_s, limits) - vel) / max(time_constant_s, dt_s)
    return accelerate(vel, demand, dt_s, limits)


def load_factor_g(accel_m_s2: ArrayLike, vel_m_s: ArrayLike) -> float:
    """The load factor (g) of an acceleration flown at a velocity: its part across the flight
    path; from a hover, all of it."""
    a = np.asarray(accel_m_s2, dtype=float)
    v = np.asarray(vel_m_s, dtype=float)
    speed = float(np.linalg.norm(v))
    if speed > _AT_REST_M_S:
        path = v / speed
        a = a - float(a @ path) * path
    return float(np.linalg.norm(a)) / STANDARD_GRAVITY_M_S2
