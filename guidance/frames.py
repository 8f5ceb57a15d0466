"""Angles and frames: wrapping, headings in the local NED frame, and the paper's convention."""

from __future__ import annotations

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
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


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


def ned_to_enu(vec: ArrayLike) -> NDArray[np.float64]:
    """Vectors in NED -> the paper's frame (x east, y north, z up); the map is its own inverse."""
    return enu_to_ned(vec)
