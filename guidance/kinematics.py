"""Relative kinematics (eq 2-5, 21-22), the ownship velocity solution (eq 26-28), the path
of a track turning at a measured rate and of a vehicle changing velocity at a bounded rate."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from guidance.frames import G_M_S2, norm_last


def relative_kinematics(
    range_m: ArrayLike, theta_rad: ArrayLike, rel_speed_m_s: ArrayLike, psi_rel_rad: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Range rate (m/s) and sight-angle rate (rad/s) to a point fixed in the intruder's frame.

    Eq 4: r_dot = -v_rel cos(theta - psi_rel); eq 5: r theta_dot = v_rel sin(theta - psi_rel).
    With eq 13 substituted for psi_rel these are eq 21-22.
    """
    r = np.asarray(range_m, dtype=float)
    off = np.asarray(theta_rad, dtype=float) - np.asarray(psi_rel_rad, dtype=float)
    v = np.asarray(rel_speed_m_s, dtype=float)
    return -v * np.cos(off), v * np.sin(off) / r


def absolute_kinematics(
    range_m: ArrayLike,
    theta_rad: ArrayLike,
    own_speed_m_s: ArrayLike,
    own_angle_rad: ArrayLike,
    obs_speed_m_s: ArrayLike,
    obs_angle_rad: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eq 2-3: the same rates from both bodies' own speeds (m/s) and path angles (rad)."""
    th = np.asarray(theta_rad, dtype=float)
    vu, pu = np.asarray(own_speed_m_s, dtype=float), np.asarray(own_angle_rad, dtype=float)
    vo, po = np.asarray(obs_speed_m_s, dtype=float), np.asarray(obs_angle_rad, dtype=float)
    r_dot = vo * np.cos(th - po) - vu * np.cos(th - pu)
    theta_dot = (vu * np.sin(th - pu) - vo * np.sin(th - po)) / np.asarray(range_m, dtype=float)
    return r_dot, theta_dot


def ownship_velocity(rel_vel_m_s: ArrayLike, obs_vel_m_s: ArrayLike) -> NDArray[np.float64]:
    """The ownship velocity (m/s) that realises a relative velocity: v_uav = v_rel + v_obs.

    This is eq 27-28 integrated: against an intruder in uniform motion the relative
    acceleration is the ownship's own (section 3.3), so the ownship velocity is the commanded
    relative velocity plus the intruder's.
    """
    return np.asarray(rel_vel_m_s, dtype=float) + np.asarray(obs_vel_m_s, dtype=float)


def ownship_rates(
    rel_accel_m_s2: ArrayLike,
    psi_rel_rad: ArrayLike,
    psi_own_rad: ArrayLike,
    own_speed_m_s: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eq 27-28: ownship speed rate (m/s^2) and path-angle rate (rad/s).

    ``rel_accel_m_s2`` is a_rel = v_rel psi_rel_dot (eq 26), normal to the relative velocity.
    Its component along the ownship velocity changes the speed, the rest turns it.
    """
    a = np.asarray(rel_accel_m_s2, dtype=float)
    off = np.asarray(psi_rel_rad, dtype=float) - np.asarray(psi_own_rad, dtype=float)
    return -a * np.sin(off), a * np.cos(off) / np.asarray(own_speed_m_s, dtype=float)


def normal_acceleration_m_s2(accel_m_s2: ArrayLike, vel_m_s: ArrayLike) -> NDArray[np.float64]:
    """Magnitude (m/s^2) of the acceleration normal to the velocity; arrays (..., D).

    With no velocity to be normal to, the whole acceleration counts.
    """
    a = np.asarray(accel_m_s2, dtype=float)
    v = np.asarray(vel_m_s, dtype=float)
    speed = norm_last(v)[..., None]
    vhat = np.where(speed > 1e-9, v / np.maximum(speed, 1e-9), 0.0)
    along = (a * vhat).sum(axis=-1, keepdims=True) * vhat
    return norm_last(a - along)


def normal_load_factor_g(accel_m_s2: ArrayLike, vel_m_s: ArrayLike) -> NDArray[np.float64]:
    """The paper's "normal overload": acceleration normal to the velocity in g, gravity excluded."""
    return normal_acceleration_m_s2(accel_m_s2, vel_m_s) / G_M_S2


TURN_MIN_SPEED_M_S = 0.5
"""Below this horizontal speed a track's heading says nothing of a turn."""


def turning_offsets_m(
    velocity_m_s: ArrayLike,
    turn_rate_rad_s: ArrayLike,
    times_s: ArrayLike,
    turn_for_s: float,
) -> NDArray[np.float64]:
    """(K, T, 3) where each of K tracks is at each of ``times_s`` (s) from now, NED m from
    where it is: its horizontal velocity (``velocity_m_s``, (K, 3) NED m/s) turning at
    ``turn_rate_rad_s`` ((K,) rad/s, > 0 clockwise seen from above: heading increasing) for
    ``turn_for_s`` (s), then straight; its speed and climb rate as now. A turn at a constant
    rate is an arc of radius speed / rate, flown in closed form."""
    v = np.asarray(velocity_m_s, dtype=float).reshape(-1, 3)
    w = np.asarray(turn_rate_rad_s, dtype=float).reshape(-1)[:, None]
    t = np.asarray(times_s, dtype=float).reshape(-1)[None, :]
    speed = np.hypot(v[:, 0], v[:, 1])[:, None]
    h0 = np.arctan2(v[:, 1], v[:, 0])[:, None]
    tau = np.minimum(t, max(float(turn_for_s), 0.0))
    turning = np.abs(w) > 1e-9
    w_safe = np.where(turning, w, 1.0)
    h = h0 + w * tau
    # The arc: integral of speed * (cos h, sin h) over the turn; straight where no rate.
    north = np.where(turning, speed / w_safe * (np.sin(h) - np.sin(h0)), speed * np.cos(h0) * tau)
    east = np.where(turning, speed / w_safe * (np.cos(h0) - np.cos(h)), speed * np.sin(h0) * tau)
    after = t - tau
    north = north + speed * np.cos(h) * after
    east = east + speed * np.sin(h) * after
    return np.stack([north, east, v[:, 2:3] * t], axis=-1)


def track_offsets_m(
    velocity_m_s: NDArray[np.float64],
    turn_rate_rad_s: NDArray[np.float64] | None,
    times_s: NDArray[np.float64],
    turn_for_s: float,
) -> NDArray[np.float64]:
    """(K, T, 3) where each of K tracks is at each of ``times_s`` (s) from now, NED m from
    where it is: straight on at ``velocity_m_s`` ((K, 3) NED m/s), or, when any has a measured
    ``turn_rate_rad_s`` ((K,) rad/s), each on its arc (:func:`turning_offsets_m`)."""
    if turn_rate_rad_s is None or not turn_rate_rad_s.any():
        return velocity_m_s[:, None, :] * times_s[None, :, None]
    return turning_offsets_m(velocity_m_s, turn_rate_rad_s, times_s, turn_for_s)


def ramped_offsets_m(
    own_velocity_m_s: NDArray[np.float64],
    courses_m_s: NDArray[np.float64],
    times_s: NDArray[np.float64],
    accel_m_s2: float,
) -> NDArray[np.float64]:
    """(J, T, 3) where the vehicle is at each of ``times_s`` (s) after going over from
    ``own_velocity_m_s`` to each course of ``courses_m_s`` ((J, 3), NED m/s) at
    ``accel_m_s2`` (m/s^2) along the change, then flying it: NED m from here (inf or 0: each
    course flown at once)."""
    change = courses_m_s - own_velocity_m_s  # (J, 3)
    if not math.isfinite(accel_m_s2) or accel_m_s2 <= 0.0:
        return courses_m_s[:, None, :] * times_s[None, :, None]
    ramp = np.sqrt(np.einsum("ij,ij->i", change, change)) / accel_m_s2  # (J,) s
    t = times_s[None, :]
    r = np.maximum(ramp[:, None], 1e-12)
    # The change's share flown by t: t^2 / 2T while it ramps, t - T/2 after.
    done = np.where(t < r, t * t / (2.0 * r), t - 0.5 * ramp[:, None])
    return own_velocity_m_s * times_s[None, :, None] + change[:, None, :] * done[:, :, None]
