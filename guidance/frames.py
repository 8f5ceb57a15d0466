"""Angles and frames: wrapping, headings in the local NED frame, and the paper's convention."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

G_M_S2 = 9.80665
"""Standard gravity, m/s^2: the unit of the load factor."""


def wrap_pi(angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles (rad) into [-pi, pi)."""
    a = np.asarray(angle_rad, dtype=float)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def plane_angle(vec: ArrayLike) -> NDArray[np.float64]:
    """Angle (rad) of the last axis' first two components, atan2(y, x): a heading in NED."""
    v = np.asarray(vec, dtype=float)
    return np.arctan2(v[..., 1], v[..., 0])


def unit_vector(angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Unit vectors (..., 2) pointing at the given plane angles (rad)."""
    a = np.asarray(angle_rad, dtype=float)
    out = np.empty((*a.shape, 2))
    np.cos(a, out=out[..., 0])
    np.sin(a, out=out[..., 1])
    return out


def norm_last(vec: ArrayLike) -> NDArray[np.float64]:
    """Euclidean norm over the last axis. The same as ``np.linalg.norm(v, axis=-1)``, at a
    fraction of its cost on the few-element arrays the decision loop is made of."""
    v = np.asarray(vec, dtype=float)
    return np.sqrt((v * v).sum(axis=-1))


def heading_change_rad(from_velocity: ArrayLike, to_velocity: ArrayLike) -> float:
    """The heading shift from one velocity to another (NED m/s), rad in [-pi, pi): positive
    clockwise seen from above (a right turn), 0 when either has no horizontal motion. Every
    report of a heading shift (status text, summaries, replay, plots) uses this one."""
    a = np.asarray(from_velocity, dtype=float)
    b = np.asarray(to_velocity, dtype=float)
    if math.hypot(a[0], a[1]) < 1e-6 or math.hypot(b[0], b[1]) < 1e-6:
        return 0.0
    return float(wrap_pi(math.atan2(b[1], b[0]) - math.atan2(a[1], a[0])))


def paper_angle_from_heading(heading_rad: ArrayLike) -> NDArray[np.float64]:
    """Heading in NED (rad, clockwise from north) -> the paper's angle (rad, CCW from east)."""
    return wrap_pi(np.pi / 2.0 - np.asarray(heading_rad, dtype=float))


def heading_from_paper_angle(paper_rad: ArrayLike) -> NDArray[np.float64]:
    """The paper's angle (rad, CCW from east) -> heading in NED (rad, clockwise from north)."""
    return wrap_pi(np.pi / 2.0 - np.asarray(paper_rad, dtype=float))


def enu_to_ned(vec: ArrayLike) -> NDArray[np.float64]:
    """Vectors in the paper's frame (x east, y north, z up) -> NED (same units)."""
    v = np.asarray(vec, dtype=float)
    out = np.empty_like(v)
    out[..., 0] = v[..., 1]
    out[..., 1] = v[..., 0]
    if v.shape[-1] > 2:
        out[..., 2] = -v[..., 2]
    return out


WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3


def _radii_m(lat_rad: float) -> tuple[float, float]:
    """Meridian and prime-vertical radii of curvature (m) of WGS-84 at a latitude."""
    s2 = math.sin(lat_rad) ** 2
    w = math.sqrt(1.0 - WGS84_E2 * s2)
    return WGS84_A_M * (1.0 - WGS84_E2) / w**3, WGS84_A_M / w


def geodetic_to_ned(
    lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike, home: tuple[float, float, float]
) -> NDArray[np.float64]:
    """Latitude, longitude (deg) and altitude (m AMSL) -> local NED (m) around ``home``
    (lat deg, lon deg, alt m AMSL), on the tangent plane at home: good to centimetres over the
    few kilometres an encounter spans."""
    lat0, lon0, alt0 = home
    r_m, r_n = _radii_m(math.radians(lat0))
    if isinstance(lat_deg, float) and isinstance(lon_deg, float) and isinstance(alt_m, float):
        # One point (a traffic report): the same arithmetic in floats, without numpy's
        # per-call cost (about ten times faster, bit for bit the same result).
        dlon_deg = (lon_deg - lon0 + 180.0) % 360.0 - 180.0
        return np.array(
            [
                math.radians(lat_deg - lat0) * (r_m + alt0),
                math.radians(dlon_deg) * (r_n + alt0) * math.cos(math.radians(lat0)),
                alt0 - alt_m,
            ]
        )
    lat = np.asarray(lat_deg, dtype=float)
    lon = np.asarray(lon_deg, dtype=float)
    dlon = (lon - lon0 + 180.0) % 360.0 - 180.0
    north = np.radians(lat - lat0) * (r_m + alt0)
    east = np.radians(dlon) * (r_n + alt0) * math.cos(math.radians(lat0))
    down = alt0 - np.asarray(alt_m, dtype=float)
    return np.stack(np.broadcast_arrays(north, east, down), axis=-1)


def ned_to_geodetic(
    ned_m: ArrayLike, home: tuple[float, float, float]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Local NED (m) around ``home`` -> (lat deg, lon deg, alt m AMSL); inverse of
    :func:`geodetic_to_ned`."""
    lat0, lon0, alt0 = home
    r_m, r_n = _radii_m(math.radians(lat0))
    p = np.asarray(ned_m, dtype=float)
    lat = lat0 + np.degrees(p[..., 0] / (r_m + alt0))
    lon = lon0 + np.degrees(p[..., 1] / ((r_n + alt0) * math.cos(math.radians(lat0))))
    return lat, (lon + 180.0) % 360.0 - 180.0, alt0 - p[..., 2]
