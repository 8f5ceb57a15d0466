"""Collision cone (eq 1), closest approach and tangent points, for K tracks at once.

All functions take arrays with a leading track axis K. ``rel_pos_m`` is where the intruder is
seen from the ownship (intruder - ownship), ``rel_vel_m_s`` the paper's relative velocity
(v_ownship - v_intruder): the ownship moves along ``rel_vel`` in a frame in which the intruder
stands still (eq 4-5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from guidance.frames import norm_last, wrap_pi
from guidance.kernel_args import kernel_array

COINCIDENT_RANGE_M = 1e-6
"""Below this range the line of sight has no direction."""

ZERO_SPEED_M_S = 1e-9
"""Below this relative speed the relative velocity has no direction."""


class Geometry(IntEnum):
    """The named cases of one ownship-track geometry."""

    CLEAR = 0
    """Relative velocity outside the cone and range closing: the track passes clear."""
    DIVERGING = 1
    """Range opening: no threat whatever the geometry ahead."""
    IN_CONE = 2
    """Eq 1 holds: on this course the ownship enters the protected circle."""
    INSIDE_PROTECTED = 3
    """Already inside the protected circle: no tangent exists, escape along the line of sight."""
    ZERO_RELATIVE_SPEED = 4
    """Both move together: range constant, no cone to speak of."""
    COINCIDENT = 5
    """Same position: no line of sight; treated as inside the protected circle."""


@dataclass(frozen=True)
class ClosestApproach:
    """Time (s, >= 0, from now) and distance (m) of closest approach on straight courses."""

    time_s: NDArray[np.float64]
    distance_m: NDArray[np.float64]


@njit(cache=True)
def _closest_rows(
    p: NDArray[np.float64], v: NDArray[np.float64], horizon_s: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    # closest_approach on (K, D) rows, in one pass: (t*, distance, rel_pos . rel_vel).
    k, dim = p.shape
    t_out = np.empty(k)
    d_out = np.empty(k)
    pv_out = np.empty(k)
    floor = ZERO_SPEED_M_S**2
    for i in range(k):
        v2 = 0.0
        pv = 0.0
        for j in range(dim):
            v2 += v[i, j] * v[i, j]
            pv += p[i, j] * v[i, j]
        t = pv / max(v2, floor) if v2 > floor else 0.0
        t = min(max(t, 0.0), horizon_s)
        s = 0.0
        for j in range(dim):
            e = p[i, j] - v[i, j] * t
            s += e * e
        t_out[i] = t
        d_out[i] = math.sqrt(s)
        pv_out[i] = pv
    return t_out, d_out, pv_out


@njit(cache=True)
def _closest_states(
    pos: NDArray[np.float64],
    vel: NDArray[np.float64],
    own_pos: NDArray[np.float64],
    own_vel: NDArray[np.float64],
    horizon_s: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    # The relative state of every track (eq 4-5) and its closest approach, in one call.
    return _closest_rows(pos - own_pos, own_vel - vel, horizon_s)


def closest_of_states(
    position_m: NDArray[np.float64],
    velocity_m_s: NDArray[np.float64],
    own_position_m: NDArray[np.float64],
    own_velocity_m_s: NDArray[np.float64],
    horizon_s: float = np.inf,
) -> tuple[ClosestApproach, NDArray[np.float64]]:
    """:func:`closest_approach` of K tracks (NED m (K, 3), m/s (K, 3)) seen from an ownship
    at ``own_position_m`` flying ``own_velocity_m_s`` (NED m, m/s), and each one's
    ``rel_pos . rel_vel`` (> 0: closing), m^2/s: one compiled pass from the absolute arrays."""
    t, d, pv = _closest_states(
        kernel_array(position_m, dtype=np.float64),
        kernel_array(velocity_m_s, dtype=np.float64),
        kernel_array(own_position_m, dtype=np.float64),
        kernel_array(own_velocity_m_s, dtype=np.float64),
        float(horizon_s),
    )
    return ClosestApproach(time_s=t, distance_m=d), pv


@njit(cache=True)
def least_clearance_rows(
    position_m: NDArray[np.float64],
    track_offsets_m: NDArray[np.float64],
    own_offsets_m: NDArray[np.float64],
    radius_m: NDArray[np.float64],
    depth_m: NDArray[np.float64],
) -> NDArray[np.float64]:
    """For each of J courses, the least over T times and K tracks of the separation less the
    track's radius plus its depth: ``|position_m[k] + track_offsets_m[k, t] -
    own_offsets_m[j, t]| - radius_m[k] + depth_m[k]`` (m). Tracks seen from the ownship (K, 3)
    NED m, where they go (K, T, 3) and where the vehicle goes on each course (J, T, 3), NED m
    from now; (J,) m, NaN if any term is. One pass, no (J, T, K, 3) temporary."""
    courses, times, k = own_offsets_m.shape[0], own_offsets_m.shape[1], position_m.shape[0]
    out = np.empty(courses)
    for j in range(courses):
        least = np.inf
        for t in range(times):
            for m in range(k):
                dx = (position_m[m, 0] + track_offsets_m[m, t, 0]) - own_offsets_m[j, t, 0]
                dy = (position_m[m, 1] + track_offsets_m[m, t, 1]) - own_offsets_m[j, t, 1]
                dz = (position_m[m, 2] + track_offsets_m[m, t, 2]) - own_offsets_m[j, t, 2]
                c = math.sqrt(dx * dx + dy * dy + dz * dz) - radius_m[m] + depth_m[m]
                if c < least or c != c:  # a NaN stays, as numpy's min keeps it
                    least = c
        out[j] = least
    return out


@njit(cache=True)
def entry_time_s(t_s: float, distance_m: float, closing: float, radius_m: float) -> float:
    """When a straight course first comes inside ``radius_m`` (m), s (0: inside now), from its
    closest approach (``distance_m`` m in ``t_s`` s, ``closing`` = rel_pos . rel_vel m^2/s);
    ``t_s`` when it never does, or is closest now."""
    if distance_m >= radius_m or t_s <= 0.0 or closing <= 0.0:
        return t_s
    # t* = closing / |rel_vel|^2, so the half chord's time, sqrt(R^2 - d^2) / |rel_vel|, is
    # the square root of (R^2 - d^2) t* / closing.
    return max(0.0, t_s - np.sqrt((radius_m * radius_m - distance_m * distance_m) * t_s / closing))


@njit(cache=True)
def entry_time_rows(
    t_s: NDArray[np.float64],
    distance_m: NDArray[np.float64],
    closing: NDArray[np.float64],
    radius_m: NDArray[np.float64],
) -> NDArray[np.float64]:
    """:func:`entry_time_s` of K closest approaches (s, m, m^2/s, m; K each), s."""
    k = t_s.shape[0]
    out = np.empty(k)
    for i in range(k):
        out[i] = entry_time_s(t_s[i], distance_m[i], closing[i], radius_m[i])
    return out


@njit(cache=True)
def threat_rows(
    t_s: NDArray[np.float64],
    distance_m: NDArray[np.float64],
    closing: NDArray[np.float64],
    radius_m: NDArray[np.float64],
    extra_m: NDArray[np.float64],
    horizon_s: float,
    strictly_closing: bool,
) -> NDArray[np.int64]:
    """The rows whose closest approach (``t_s``, ``distance_m``, K each) falls inside
    ``radius_m + extra_m`` (m, K each; ``extra_m`` may be of length 1, for all), entered within
    ``horizon_s`` (:func:`entry_time_s`), while ``closing`` (rel_pos . rel_vel, m^2/s) says the
    range closes, in order. With ``strictly_closing`` a constant range is not closing."""
    # One pass instead of six array operations and a flatnonzero: this runs on every tick.
    k = t_s.shape[0]
    out = np.empty(k, dtype=np.int64)
    n = 0
    one = extra_m.shape[0] == 1
    for i in range(k):
        reach = radius_m[i] + (extra_m[0] if one else extra_m[i])
        c = closing[i]
        # The horizon bounds when the radius is entered, not when the range is least: a slow
        # overtaker is inside long before its closest approach.
        closes = c > 0.0 or (c == 0.0 and not strictly_closing)
        inside = distance_m[i] < reach
        if closes and inside and entry_time_s(t_s[i], distance_m[i], c, reach) <= horizon_s:
            out[n] = i
            n += 1
    return out[:n]


@njit(cache=True)
def alert_extra_rows(
    t_s: NDArray[np.float64], acceleration_m_s2: NDArray[np.float64], cap_m: float
) -> NDArray[np.float64]:
    """Each track's alert margin (m, K): how far it may stray by its closest approach, in
    ``t_s`` (s, K), at its measured acceleration (m/s^2, K), half a t^2, at most ``cap_m``;
    the whole ``cap_m`` for an acceleration of inf (a track whose uncertainty covers it)."""
    k = t_s.shape[0]
    out = np.empty(k)
    for i in range(k):
        a = acceleration_m_s2[i]
        if a == np.inf:
            out[i] = cap_m
        else:
            t = max(t_s[i], 0.0)
            out[i] = min(cap_m, 0.5 * a * t * t)
    return out


@njit(cache=True)
def threatened_rows(
    pos: NDArray[np.float64],
    vel: NDArray[np.float64],
    first: NDArray[np.int64],
    stop: NDArray[np.int64],
    own_pos: NDArray[np.float64],
    own_vel: NDArray[np.float64],
    radius_m: NDArray[np.float64],
    acceleration_m_s2: NDArray[np.float64],
    extra_m: NDArray[np.float64],
    horizon_s: NDArray[np.float64],
    strictly_closing: bool,
) -> NDArray[np.bool_]:
    """For each of E ownships (``own_pos``, ``own_vel``: NED m, m/s, (E, 3)), whether any of
    its tracks (rows ``first[e]:stop[e]`` of ``pos``, ``vel``, ``radius_m``,
    ``acceleration_m_s2``) is a threat as :func:`threat_rows` finds one on the closest approach
    of the current velocities: inside ``radius_m`` plus its :func:`alert_extra_rows` margin (at
    most ``extra_m[e]``) within ``horizon_s[e]`` with the range closing (or constant, unless
    ``strictly_closing``)."""
    # The watching ticks of many ownships in one call; each is the very computation a single
    # scene makes (its approach, no horizon, then threat_rows), so the answers agree bit for bit.
    e_count = own_pos.shape[0]
    out = np.zeros(e_count, dtype=np.bool_)
    for e in range(e_count):
        a, b = first[e], stop[e]
        if b <= a:
            continue
        # _closest_states' own expression, on this ownship's rows.
        t, d, pv = _closest_rows(pos[a:b] - own_pos[e], own_vel[e] - vel[a:b], np.inf)
        extra = alert_extra_rows(t, acceleration_m_s2[a:b], extra_m[e])
        hits = threat_rows(t, d, pv, radius_m[a:b], extra, horizon_s[e], strictly_closing)
        out[e] = hits.shape[0] > 0
    return out


@njit(cache=True)
def course_threat_rows(
    pos: NDArray[np.float64],
    vel: NDArray[np.float64],
    own_pos: NDArray[np.float64],
    own_vel: NDArray[np.float64],
    radius_m: NDArray[np.float64],
    extra_m: NDArray[np.float64],
    acceleration_m_s2: NDArray[np.float64],
    measured: bool,
    floor_m: float,
    horizon_s: float,
    strictly_closing: bool,
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """The threats of K tracks (NED m, m/s, (K, 3)) on an ownship at ``own_pos`` flying
    ``own_vel`` (NED m, m/s) in one pass: their rows (:func:`threat_rows`) and every track's
    closest approach time (s) and distance (m). Each track's margin is ``extra_m`` (m, K or 1
    for all) or, when ``measured``, its :func:`alert_extra_rows` margin at
    ``acceleration_m_s2`` (m/s^2, K) at most ``extra_m[0]``; at least ``floor_m`` (m) when that
    is positive."""
    # _closest_states' own expression, then the margins and the test as the separate calls
    # make them: the same answers bit for bit, with one call from Python.
    t, d, pv = _closest_rows(pos - own_pos, own_vel - vel, np.inf)
    extra = alert_extra_rows(t, acceleration_m_s2, extra_m[0]) if measured else extra_m
    if floor_m > 0.0:
        extra = extra.copy()
        for i in range(extra.shape[0]):
            # np.maximum's rule: a NaN margin stays NaN.
            if not extra[i] >= floor_m and extra[i] == extra[i]:
                extra[i] = floor_m
    return threat_rows(t, d, pv, radius_m, extra, horizon_s, strictly_closing), t, d


@njit(cache=True)
def held_threat_rows(
    t_s: NDArray[np.float64],
    distance_m: NDArray[np.float64],
    closing: NDArray[np.float64],
    radius_m: NDArray[np.float64],
    acceleration_m_s2: NDArray[np.float64],
    measured: bool,
    cap_m: float,
    held_rows: NDArray[np.int64],
    release_extra_m: float,
    horizon_s: float,
    strictly_closing: bool,
) -> NDArray[np.int64]:
    """The threats among K closest approaches (s, m, m^2/s, K each) with hysteresis: each
    track's margin is its :func:`alert_extra_rows` margin at ``acceleration_m_s2`` (m/s^2, K)
    when ``measured``, else ``cap_m`` (m); the tracks ``held_rows`` (already threats) have
    ``release_extra_m`` (m) instead. Rows in order (:func:`threat_rows`)."""
    k = t_s.shape[0]
    extra = alert_extra_rows(t_s, acceleration_m_s2, cap_m) if measured else np.full(k, cap_m)
    for r in held_rows:
        extra[r] = release_extra_m
    return threat_rows(t_s, distance_m, closing, radius_m, extra, horizon_s, strictly_closing)


@njit(cache=True)
def tangent_miss_m(
    own_pos: NDArray[np.float64],
    track_pos: NDArray[np.float64],
    expected: NDArray[np.float64],
    velocity: NDArray[np.float64],
    aim_offset: NDArray[np.float64],
    after: NDArray[np.float64],
) -> float:
    """How close a track now at ``track_pos`` comes to the way a plan flies, m, in the frame of
    the track as planned (at ``expected`` flying ``velocity``; NED m, m/s): from the ownship
    at ``own_pos`` to B (``aim_offset`` from the planned track) over unit time, then along the
    tangent at the relative velocity ``after`` - ``velocity`` (eq 4-5). Each piece is a
    straight course's closest approach to the track (:func:`closest_approach`)."""
    here = own_pos - expected
    drift = track_pos - expected
    u = after - velocity
    _, to_b, _ = _closest_rows((here - drift).reshape(1, 3), (here - aim_offset).reshape(1, 3), 1.0)
    _, beyond, _ = _closest_rows((aim_offset - drift).reshape(1, 3), (-u).reshape(1, 3), np.inf)
    # min()'s rule: the first unless the second is less.
    return beyond[0] if beyond[0] < to_b[0] else to_b[0]


@njit(cache=True)
def _closest_apart(
    pos: NDArray[np.float64],
    vel: NDArray[np.float64],
    own_pos: NDArray[np.float64],
    own_vel: NDArray[np.float64],
    horizon_s: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    rel_p = pos - own_pos
    rel_v = own_vel - vel
    _, xy, _ = _closest_rows(
        np.ascontiguousarray(rel_p[:, :2]), np.ascontiguousarray(rel_v[:, :2]), horizon_s
    )
    _, z, _ = _closest_rows(
        np.ascontiguousarray(rel_p[:, 2:]), np.ascontiguousarray(rel_v[:, 2:]), horizon_s
    )
    return xy, z, rel_p


def closest_apart(
    position_m: NDArray[np.float64],
    velocity_m_s: NDArray[np.float64],
    own_position_m: NDArray[np.float64],
    own_velocity_m_s: NDArray[np.float64],
    horizon_s: float = np.inf,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The horizontal and the vertical closest approach apart (m, (K,) each: each plane's own
    :func:`closest_approach` within ``horizon_s``) of K tracks (NED m, m/s, (K, 3)) seen from
    an ownship (NED m, m/s), and each track's position relative to it (NED m, (K, 3)): one
    compiled pass."""
    f64 = np.float64
    return _closest_apart(
        kernel_array(position_m, dtype=f64),
        kernel_array(velocity_m_s, dtype=f64),
        kernel_array(own_position_m, dtype=f64),
        kernel_array(own_velocity_m_s, dtype=f64),
        float(horizon_s),
    )


def closest_approach(
    rel_pos_m: ArrayLike, rel_vel_m_s: ArrayLike, horizon_s: float = np.inf
) -> ClosestApproach:
    """Closest approach for straight courses, any dimension (K, D), within ``horizon_s``.

    Separation over time is ``rel_pos - rel_vel * t``; its minimum over t >= 0 is at
    ``t* = rel_pos . rel_vel / |rel_vel|^2`` (or at the horizon, if that comes first).
    Diverging tracks (t* < 0) are closest now, and so are tracks with zero relative speed.
    Rows of the same shape (K, D) go through one compiled pass (``_closest_rows``).
    """
    p = np.asarray(rel_pos_m, dtype=float)
    v = np.asarray(rel_vel_m_s, dtype=float)
    if p.ndim == 2 and p.shape == v.shape:
        t, d, _ = _closest_rows(kernel_array(p), kernel_array(v), float(horizon_s))
        return ClosestApproach(time_s=t, distance_m=d)
    v2 = (v * v).sum(axis=-1)
    pv = (p * v).sum(axis=-1)
    # Below the zero speed t* is 0 (closest now); max() keeps the division finite there.
    t = np.where(v2 > ZERO_SPEED_M_S**2, pv / np.maximum(v2, ZERO_SPEED_M_S**2), 0.0)
    t = np.minimum(np.maximum(t, 0.0), horizon_s)
    return ClosestApproach(time_s=t, distance_m=norm_last(p - v * t[..., None]))


@dataclass(frozen=True)
class CollisionCone:
    """The collision cone of each track in one plane; every field has the track axis K first.

    ``tangent_rad[:, 0]`` is side -1 (``los - gamma``), ``tangent_rad[:, 1]`` side +1.
    """

    range_m: NDArray[np.float64]
    range_rate_m_s: NDArray[np.float64]
    los_rad: NDArray[np.float64]
    half_angle_rad: NDArray[np.float64]
    rel_speed_m_s: NDArray[np.float64]
    rel_angle_rad: NDArray[np.float64]
    geometry: NDArray[np.int64]
    in_cone: NDArray[np.bool_]
    tangent_rad: NDArray[np.float64]
    tangent_length_m: NDArray[np.float64]
    tangent_point_m: NDArray[np.float64]
    closest: ClosestApproach

    def shift_to_tangent_rad(self) -> NDArray[np.float64]:
        """Signed turn (rad) of the relative velocity onto each tangent, shape (K, 2)."""
        return wrap_pi(self.tangent_rad - self.rel_angle_rad[:, None])


@njit(cache=True)
def _cone_rows(
    p: NDArray[np.float64], v: NDArray[np.float64], radius: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    # collision_cone on (K, 2) rows in one pass. Per row, ``out`` holds range, range rate, los,
    # half-angle, relative speed, relative angle, tangent length, the two tangent angles, the
    # two tangent points and the closest approach's time and distance; ``geometry`` the case;
    # ``in_cone`` 1.0 or 0.0.
    k = p.shape[0]
    out = np.empty((k, 15))
    out[:, 13], out[:, 14], _ = _closest_rows(p, v, np.inf)
    geometry = np.empty(k, dtype=np.int64)
    in_cone = np.empty(k)
    two_pi = 2.0 * math.pi
    for i in range(k):
        px, py, vx, vy, r = p[i, 0], p[i, 1], v[i, 0], v[i, 1], radius[i]
        rng = math.hypot(px, py)
        speed = math.hypot(vx, vy)
        coincident = rng < COINCIDENT_RANGE_M
        still = speed < ZERO_SPEED_M_S
        inside = rng <= r and not coincident
        rel_angle = math.atan2(vy, vx)
        los = math.atan2(py, px)
        # Coincident: no line of sight. Take it along the relative velocity, so that "escape
        # along the line of sight" (away from the intruder) means reversing the relative
        # velocity.
        if coincident:
            los = 0.0 if still else rel_angle
        # Zero relative speed: no direction of motion. Report it along the line of sight so
        # that the angle shifts measure from there, and flag the case.
        if still:
            rel_angle = los
        # eq 4: r_dot = -v_rel cos(theta - psi)
        range_rate = -speed if coincident else -(px * vx + py * vy) / rng
        outside = not (inside or coincident)
        if outside:
            half = math.asin(min(max(r / rng, 0.0), 1.0))
            length = math.sqrt(max(rng * rng - r * r, 0.0))
        else:
            # Inside (or on) the circle every closing direction is a collision; the limiting
            # directions are perpendicular to the line of sight, where the range stops closing.
            half = math.pi / 2.0
            length = 0.0
        t_minus = (los - half + math.pi) % two_pi - math.pi
        t_plus = (los + half + math.pi) % two_pi - math.pi
        off_axis = abs((rel_angle - los + math.pi) % two_pi - math.pi)
        g = 0  # Geometry.CLEAR
        if outside and not still:
            if range_rate >= 0.0:
                g = 1  # DIVERGING
            elif off_axis < half:
                g = 2  # IN_CONE
        if outside and still:
            g = 4  # ZERO_RELATIVE_SPEED
        if inside:
            g = 3  # INSIDE_PROTECTED
        if coincident:
            g = 5  # COINCIDENT
        geometry[i] = g
        eq1 = outside and not still and off_axis < half
        in_cone[i] = 1.0 if (eq1 or inside or coincident) else 0.0
        out[i, 0] = rng
        out[i, 1] = range_rate
        out[i, 2] = los
        out[i, 3] = half
        out[i, 4] = speed
        out[i, 5] = rel_angle
        out[i, 6] = length
        out[i, 7] = t_minus
        out[i, 8] = t_plus
        out[i, 9] = math.cos(t_minus) * length
        out[i, 10] = math.sin(t_minus) * length
        out[i, 11] = math.cos(t_plus) * length
        out[i, 12] = math.sin(t_plus) * length
    return out, geometry, in_cone


def collision_cone(
    rel_pos_m: ArrayLike, rel_vel_m_s: ArrayLike, radius_m: ArrayLike
) -> CollisionCone:
    """Collision cone of K tracks in a plane (eq 1).

    Args:
        rel_pos_m: (K, 2) intruder position seen from the ownship, m.
        rel_vel_m_s: (K, 2) relative velocity v_own - v_intruder, m/s.
        radius_m: (K,) or scalar combined protected radius, m.

    The cone's axis is the line of sight ``los``; its half-angle is ``gamma = asin(R / r)``.
    The relative velocity angle ``psi`` is inside when ``los - gamma < psi < los + gamma``,
    which is the paper's ``theta_Ru - 2 gamma < psi_rel < theta_Ru`` with
    ``theta_Ru = los + gamma``. Tangent points lie at ``sqrt(r^2 - R^2)`` along each tangent.
    The rows go through one compiled pass (``_cone_rows``).
    """
    p = kernel_array(np.atleast_2d(np.asarray(rel_pos_m, dtype=float)))
    v = kernel_array(np.atleast_2d(np.asarray(rel_vel_m_s, dtype=float)))
    radius = kernel_array(
        np.broadcast_to(np.asarray(radius_m, dtype=float), p.shape[:1]), dtype=float
    )
    out, geometry, in_cone = _cone_rows(p, v, radius)
    return CollisionCone(
        range_m=out[:, 0],
        range_rate_m_s=out[:, 1],
        los_rad=out[:, 2],
        half_angle_rad=out[:, 3],
        rel_speed_m_s=out[:, 4],
        rel_angle_rad=out[:, 5],
        geometry=geometry,
        in_cone=in_cone.astype(bool),
        tangent_rad=out[:, 7:9],
        tangent_length_m=out[:, 6],
        tangent_point_m=out[:, 9:13].reshape(-1, 2, 2),
        closest=ClosestApproach(time_s=out[:, 13], distance_m=out[:, 14]),
    )
