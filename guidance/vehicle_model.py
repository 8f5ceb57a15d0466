"""The vehicle model on one vehicle, compiled: the one definition of its maths.

The ownship tracks a velocity command with a first-order (or dead-beat) response whose
acceleration is clamped to the load factor and the tangential limit, and whose velocity is held
within the speed band and the vertical rates. These scalar functions are that model; the
parameter synthesis' prediction (``guidance.synthesis``) calls them inside its compiled loop,
and the array functions of ``guidance.limits`` and the simulator's batch step
(``guidance.sim``) loop them over their rows. Vectors are 3-tuples (NED), so nothing is
allocated per step. Everything is ``@njit(cache=True)``: compiled once, then loaded from the
cache (``guidance.compiled.warm_up`` does both ahead of use).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from guidance.frames import G_M_S2

Vec3 = tuple[float, float, float]

MOVING_SPEED_M_S = 1e-3
"""Below this speed the vehicle has no direction to be normal to: the whole acceleration is
held to the smaller of the two limits."""


class ModelLimits(NamedTuple):
    """``guidance.limits.VehicleLimits`` as the compiled code takes it (floats, SI)."""

    max_normal_accel_m_s2: float
    max_tangential_accel_m_s2: float
    max_speed_m_s: float
    min_speed_m_s: float
    max_climb_rate_m_s: float
    max_descent_rate_m_s: float


@njit(cache=True)
def dot3(a: Vec3, b: Vec3) -> float:
    """Dot product of two 3-vectors."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True)
def norm3(a: Vec3) -> float:
    """Euclidean norm of a 3-vector."""
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@njit(cache=True)
def limit_velocity_1(v: Vec3, lim: ModelLimits) -> Vec3:
    """Clamp one velocity command (NED m/s): the vertical rate first, then the speed scaled
    into the band along the command's own direction (its heading is kept). A non-finite
    command raises ValueError: a NaN must never reach an actuator."""
    if not (math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])):
        raise ValueError("velocity command is not finite")
    x, y = v[0], v[1]
    z = min(max(v[2], -lim.max_climb_rate_m_s), lim.max_descent_rate_m_s)
    speed = math.sqrt(x * x + y * y + z * z)
    if speed > lim.max_speed_m_s:
        s = lim.max_speed_m_s / speed
        return (x * s, y * s, z * s)
    if lim.min_speed_m_s > 0.0 and 1e-9 < speed < lim.min_speed_m_s:
        s = lim.min_speed_m_s / speed
        return (x * s, y * s, z * s)
    return (x, y, z)


@njit(cache=True)
def limit_acceleration_1(a: Vec3, v: Vec3, lim: ModelLimits) -> Vec3:
    """Clamp one acceleration (m/s^2) at velocity ``v``: its normal part to the load factor
    (scaled down, never up), its part along the velocity to the tangential limit."""
    n_cap = lim.max_normal_accel_m_s2
    t_cap = lim.max_tangential_accel_m_s2
    speed = norm3(v)
    if speed > MOVING_SPEED_M_S:
        vh = (v[0] / speed, v[1] / speed, v[2] / speed)
        a_t = dot3(a, vh)
        a_n = (a[0] - a_t * vh[0], a[1] - a_t * vh[1], a[2] - a_t * vh[2])
        k = min(1.0, n_cap / max(norm3(a_n), 1e-300))
        a_t = min(max(a_t, -t_cap), t_cap)
        return (a_n[0] * k + a_t * vh[0], a_n[1] * k + a_t * vh[1], a_n[2] * k + a_t * vh[2])
    k = min(1.0, min(n_cap, t_cap) / max(norm3(a), 1e-300))
    return (a[0] * k, a[1] * k, a[2] * k)


@njit(cache=True)
def track_velocity_1(
    v: Vec3, cmd: Vec3, dt_s: float, lim: ModelLimits, time_constant_s: float
) -> tuple[Vec3, Vec3, Vec3]:
    """One step of one vehicle tracking a velocity command within its limits.

    It wants ``(cmd - v) / max(tau, dt)`` (first-order, or dead-beat with tau = 0), gets that
    clamped by :func:`limit_acceleration_1`, and the new velocity is held to the top speed
    (scaled along itself, which only lowers the normal part) and, for a vehicle with a minimum
    speed (a fixed-wing: it turns, it does not slow below its stall margin), at or above the
    minimum (raised along the old velocity, which leaves the normal part as it was). Returns
    (new velocity m/s, the acceleration applied m/s^2, the acceleration wanted m/s^2)."""
    c = limit_velocity_1(cmd, lim)
    lag = max(time_constant_s, dt_s)
    want = ((c[0] - v[0]) / lag, (c[1] - v[1]) / lag, (c[2] - v[2]) / lag)
    acc = limit_acceleration_1(want, v, lim)
    new = (v[0] + acc[0] * dt_s, v[1] + acc[1] * dt_s, v[2] + acc[2] * dt_s)
    speed = norm3(new)
    if speed > lim.max_speed_m_s:
        s = lim.max_speed_m_s / speed
        new = (new[0] * s, new[1] * s, new[2] * s)
        acc = ((new[0] - v[0]) / dt_s, (new[1] - v[1]) / dt_s, (new[2] - v[2]) / dt_s)
    elif speed < lim.min_speed_m_s:
        v_speed = norm3(v)
        if v_speed > MOVING_SPEED_M_S:
            vh = (v[0] / v_speed, v[1] / v_speed, v[2] / v_speed)
            b = dot3(new, vh)
            # |new + d vh| = min speed, d >= 0: the speed made up along the old velocity.
            d = -b + math.sqrt(max(b * b - speed * speed + lim.min_speed_m_s**2, 0.0))
            new = (new[0] + d * vh[0], new[1] + d * vh[1], new[2] + d * vh[2])
            acc = ((new[0] - v[0]) / dt_s, (new[1] - v[1]) / dt_s, (new[2] - v[2]) / dt_s)
    return new, acc, want


@njit(cache=True)
def normal_acceleration_1(a: Vec3, v: Vec3) -> float:
    """Magnitude (m/s^2) of the part of ``a`` normal to ``v``; all of it when ``v`` is 0."""
    speed = norm3(v)
    if speed > 1e-9:
        vh = (v[0] / speed, v[1] / speed, v[2] / speed)
        along = dot3(a, vh)
        return norm3((a[0] - along * vh[0], a[1] - along * vh[1], a[2] - along * vh[2]))
    return norm3(a)


@njit(cache=True)
def guard_vertical_1(
    vz_m_s: float, height_m: float, low_m: float, high_m: float, gain_per_s: float
) -> float:
    """A vertical speed command (NED m/s, > 0 descends) held inside the heights ``low_m`` ..
    ``high_m`` above home of a vehicle at ``height_m`` (m): a descent of at most ``gain_per_s``
    times the height above ``low_m``, a climb of at most that times the room below ``high_m``
    (a bound is met exponentially, never crossed; below ``low_m`` a climb is forced)."""
    # max() then min(), as Python's builtins choose: the first unless the other is beyond it.
    climb = -gain_per_s * (high_m - height_m)
    v = climb if climb > vz_m_s else vz_m_s
    descent = gain_per_s * (height_m - low_m)
    return descent if descent < v else v


@njit(cache=True)
def shape_command_1(raw: Vec3, v: Vec3, lim: ModelLimits, time_constant_s: float) -> Vec3:
    """Clamp one velocity command (NED m/s) so that a vehicle at ``v`` tracking it with a
    first-order response of ``time_constant_s`` never pulls more than the load factor, and so
    that it is within the speed and climb limits (``guidance.limits.shape_command``). A
    non-finite command raises ValueError."""
    cmd = limit_velocity_1(raw, lim)
    tau = max(time_constant_s, 1e-3)
    want = ((cmd[0] - v[0]) / tau, (cmd[1] - v[1]) / tau, (cmd[2] - v[2]) / tau)
    acc = limit_acceleration_1(want, v, lim)
    out = limit_velocity_1((v[0] + acc[0] * tau, v[1] + acc[1] * tau, v[2] + acc[2] * tau), lim)
    # The last clamp can add a normal component when the vehicle is outside its own limits
    # (descending too fast, say). Then blend from the current velocity scaled into the limits
    # (a change along the velocity: no normal acceleration) toward ``out``, as far as the load
    # factor allows; both ends are within the limits, so every blend is.
    cap = lim.max_normal_accel_m_s2 * tau
    if normal_acceleration_1((out[0] - v[0], out[1] - v[1], out[2] - v[2]), v) > cap:
        scale = 1.0
        speed = norm3(v)
        if speed > lim.max_speed_m_s:
            scale = min(scale, lim.max_speed_m_s / speed)
        if v[2] > lim.max_descent_rate_m_s:
            scale = min(scale, lim.max_descent_rate_m_s / v[2])
        if -v[2] > lim.max_climb_rate_m_s:
            scale = min(scale, lim.max_climb_rate_m_s / -v[2])
        sv = (v[0] * scale, v[1] * scale, v[2] * scale)
        d = (out[0] - sv[0], out[1] - sv[1], out[2] - sv[2])
        rest = normal_acceleration_1(d, v)
        lam = min(1.0, cap / rest) if rest > 0.0 else 1.0
        out = (sv[0] + lam * d[0], sv[1] + lam * d[1], sv[2] + lam * d[2])
    if not (math.isfinite(out[0]) and math.isfinite(out[1]) and math.isfinite(out[2])):
        raise ValueError("velocity command is not finite")
    return out


@njit(cache=True)
def row(x: NDArray[np.float64], i: int) -> Vec3:
    """Row ``i`` of an (M, 3) array as a 3-vector."""
    return (x[i, 0], x[i, 1], x[i, 2])


@njit(cache=True)
def set_row(x: NDArray[np.float64], i: int, v: Vec3) -> None:
    """Write a 3-vector into row ``i`` of an (M, 3) array."""
    x[i, 0], x[i, 1], x[i, 2] = v[0], v[1], v[2]


# ----- the same functions over the rows of (M, 3) arrays ------------------------------------


@njit(cache=True)
def limit_velocity_rows(v: NDArray[np.float64], lim: ModelLimits) -> NDArray[np.float64]:
    """:func:`limit_velocity_1` on each row of ``v`` (M, 3)."""
    out = np.empty_like(v)
    for i in range(v.shape[0]):
        set_row(out, i, limit_velocity_1(row(v, i), lim))
    return out


@njit(cache=True)
def limit_acceleration_rows(
    a: NDArray[np.float64], v: NDArray[np.float64], lim: ModelLimits
) -> NDArray[np.float64]:
    """:func:`limit_acceleration_1` on each row of ``a`` and ``v`` (M, 3)."""
    out = np.empty_like(a)
    for i in range(a.shape[0]):
        set_row(out, i, limit_acceleration_1(row(a, i), row(v, i), lim))
    return out


@njit(cache=True)
def track_velocity_rows(
    v: NDArray[np.float64],
    cmd: NDArray[np.float64],
    dt_s: float,
    lim: ModelLimits,
    time_constant_s: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """:func:`track_velocity_1` on each row (M, 3); also the normal load factor (g) of the
    acceleration wanted, and of the one applied, both against the velocity before the step.

    Returns (new velocity, applied acceleration, wanted acceleration, (M, 2) load factors
    [applied, wanted])."""
    new_v = np.empty_like(v)
    accel = np.empty_like(v)
    want = np.empty_like(v)
    load = np.empty((v.shape[0], 2))
    for i in range(v.shape[0]):
        vi = row(v, i)
        nv, ac, wa = track_velocity_1(vi, row(cmd, i), dt_s, lim, time_constant_s)
        set_row(new_v, i, nv)
        set_row(accel, i, ac)
        set_row(want, i, wa)
        load[i, 0] = normal_acceleration_1(ac, vi) / G_M_S2
        load[i, 1] = normal_acceleration_1(wa, vi) / G_M_S2
    return new_v, accel, want, load
