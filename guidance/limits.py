"""Airframe limits, and their application to accelerations and velocity commands.

The maths of the vehicle model is ``guidance.vehicle_model`` (compiled, one vehicle at a time);
the functions here apply it to arrays of any leading shape.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from guidance.frames import G_M_S2
from guidance.vehicle_model import (
    ModelLimits,
    limit_acceleration_rows,
    limit_velocity_1,
    limit_velocity_rows,
    shape_command_1,
    track_velocity_rows,
)


@dataclass(frozen=True)
class VehicleLimits:
    """What the airframe can fly. NED: a climb is a negative z velocity."""

    max_load_factor_g: float = 2.0
    """Acceleration normal to the velocity, in g, gravity excluded."""
    max_speed_m_s: float = 15.0
    min_speed_m_s: float = 0.0
    """A fixed-wing's stall margin; 0 for a vehicle that hovers."""
    max_climb_rate_m_s: float = 3.0
    max_descent_rate_m_s: float = 2.0
    max_tangential_accel_m_s2: float = 5.0
    """Acceleration along the velocity (speeding up or slowing down)."""

    def __post_init__(self) -> None:
        for name in (
            "max_load_factor_g",
            "max_speed_m_s",
            "max_climb_rate_m_s",
            "max_descent_rate_m_s",
            "max_tangential_accel_m_s2",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) or value == math.inf) or not value > 0.0:
                raise ValueError(f"{name} = {value}: must be a positive number")
        if not 0.0 <= self.min_speed_m_s < self.max_speed_m_s:
            raise ValueError(
                f"min_speed_m_s = {self.min_speed_m_s}: must be >= 0 and below "
                f"max_speed_m_s = {self.max_speed_m_s}"
            )

    @property
    def max_normal_accel_m_s2(self) -> float:
        """The load-factor limit as an acceleration, m/s^2."""
        return self.max_load_factor_g * G_M_S2


def model_limits(limits: VehicleLimits) -> ModelLimits:
    """The limits as the compiled vehicle model takes them (``guidance.vehicle_model``),
    worked out once per limits value (they are frozen) and kept on it."""
    cached = limits.__dict__.get("_model_limits")
    if cached is None:
        cached = limits.__dict__["_model_limits"] = _model_limits(limits)
    return cached


def _model_limits(limits: VehicleLimits) -> ModelLimits:
    return ModelLimits(
        float(limits.max_normal_accel_m_s2),
        float(limits.max_tangential_accel_m_s2),
        float(limits.max_speed_m_s),
        float(limits.min_speed_m_s),
        float(limits.max_climb_rate_m_s),
        float(limits.max_descent_rate_m_s),
    )


def _rows(x: NDArray, shape: tuple[int, ...]) -> NDArray[np.float64]:
    # A fresh C-ordered float64 (M, 3) array: always the one type the compiled functions were
    # compiled (and warmed up) for, never a read-only or strided view that would compile anew.
    if x.shape != shape:
        x = np.broadcast_to(x, shape)
    return np.array(x, dtype=np.float64, order="C").reshape(-1, 3)


def limit_acceleration(
    accel_m_s2: ArrayLike, vel_m_s: ArrayLike, limits: VehicleLimits
) -> NDArray[np.float64]:
    """Clamp an acceleration (..., 3) m/s^2: its normal part to the load factor, its part along
    the velocity to the tangential limit. From (near) rest there is no normal direction, so the
    whole acceleration is held to the smaller of the two limits
    (:func:`guidance.vehicle_model.limit_acceleration_1` on each vector)."""
    a = np.asarray(accel_m_s2, dtype=float)
    v = np.asarray(vel_m_s, dtype=float)
    shape = np.broadcast_shapes(a.shape, v.shape)
    out = limit_acceleration_rows(_rows(a, shape), _rows(v, shape), model_limits(limits))
    return out.reshape(shape)


def _not_finite(v: NDArray) -> ValueError:
    return ValueError(f"velocity command {np.asarray(v).tolist()} is not finite")


def limit_velocity(vel_m_s: ArrayLike, limits: VehicleLimits) -> NDArray[np.float64]:
    """Clamp a velocity command (..., 3) NED m/s to the climb/descent rates and speed band.

    The vertical rate is clamped first, then the speed is scaled along the command's own
    direction (so the heading of the command is kept). Non-finite commands raise ValueError:
    a NaN must never reach an actuator (:func:`guidance.vehicle_model.limit_velocity_1` on each
    vector).
    """
    v = np.asarray(vel_m_s, dtype=float)
    try:
        if v.shape == (3,):  # one command, every tick: without the row machinery
            return np.array(
                limit_velocity_1((float(v[0]), float(v[1]), float(v[2])), model_limits(limits))
            )
        out = limit_velocity_rows(_rows(v, v.shape), model_limits(limits))
    except ValueError:
        raise _not_finite(v) from None
    return out.reshape(v.shape)


def velocity_within_limits(
    vel_m_s: ArrayLike, limits: VehicleLimits, tol: float = 1e-6
) -> NDArray[np.bool_]:
    """Whether velocities (..., 3) NED m/s respect the speed band and vertical-rate limits."""
    v = np.asarray(vel_m_s, dtype=float)
    speed = np.linalg.norm(v, axis=-1)
    return (
        (speed <= limits.max_speed_m_s + tol)
        & (speed >= limits.min_speed_m_s - tol)
        & (v[..., 2] >= -limits.max_climb_rate_m_s - tol)
        & (v[..., 2] <= limits.max_descent_rate_m_s + tol)
    )


def track_velocity(
    vel_m_s: ArrayLike,
    cmd_m_s: ArrayLike,
    dt_s: float,
    limits: VehicleLimits,
    time_constant_s: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """One step of vehicles (..., 3) tracking velocity commands within their limits.

    The vehicle wants ``(cmd - v) / max(tau, dt)`` (a first-order response, or a dead-beat one
    with tau = 0), gets it clamped by :func:`limit_acceleration`, and the result is held within
    the speed band (scaling along the new velocity, which only lowers the normal part).
    Returns (new velocity m/s, the acceleration applied m/s^2, the acceleration wanted m/s^2);
    :func:`guidance.vehicle_model.track_velocity_1` on each vehicle.
    """
    v = np.asarray(vel_m_s, dtype=float)
    cmd = np.asarray(cmd_m_s, dtype=float)
    shape = np.broadcast_shapes(v.shape, cmd.shape)
    try:
        new_v, accel, want, _ = track_velocity_rows(
            _rows(v, shape),
            _rows(cmd, shape),
            float(dt_s),
            model_limits(limits),
            float(time_constant_s),
        )
    except ValueError:
        raise _not_finite(cmd) from None
    return new_v.reshape(shape), accel.reshape(shape), want.reshape(shape)


def shape_command(
    raw_m_s: NDArray, vel_m_s: NDArray, limits: VehicleLimits, time_constant_s: float
) -> NDArray[np.float64]:
    """Clamp a velocity command (NED m/s) so that an autopilot tracking it with a first-order
    response of ``time_constant_s`` never pulls more than the load-factor limit, and so that it
    is within the speed and climb limits (:func:`guidance.vehicle_model.shape_command_1`).
    Raises ValueError on a non-finite command."""
    r = np.asarray(raw_m_s, dtype=float)
    v = np.asarray(vel_m_s, dtype=float)
    try:
        out = shape_command_1(
            (float(r[0]), float(r[1]), float(r[2])),
            (float(v[0]), float(v[1]), float(v[2])),
            model_limits(limits),
            float(time_constant_s),
        )
    except ValueError:
        raise _not_finite(r) from None
    return np.array(out)
