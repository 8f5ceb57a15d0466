"""Where the mock's world is on the earth: its local NED frame and WGS-84 coordinates.

The mock's world is the flat plane tangent to the WGS-84 ellipsoid at home (north, east, down
from home, metres), as a vehicle simulator's world is. Its conversions to latitude, longitude
and altitude are pymap3d's exact ones (geodetic -> ECEF -> NED and back), not the companion's:
the companion maps NED with a small-offset approximation of its own, and a test compares the
two, so a sign, axis or scale mistake on either side shows up as a disagreement instead of
being shared. Over a few kilometres the two differ only by the earth's curvature (a few
decimetres at 3 km), which that test accounts for. Altitudes are heights above the ellipsoid,
which is the mock's sea level: it has no geoid.
"""

from __future__ import annotations

import numpy as np
import pymap3d
from numpy.typing import ArrayLike, NDArray

Home = tuple[float, float, float]
"""(latitude deg, longitude deg, altitude m above the WGS-84 ellipsoid) of the NED origin."""

WGS84 = pymap3d.Ellipsoid.from_name("wgs84")
"""Built once: pymap3d builds it again on every call that is not given one."""


def ned_to_geodetic(
    ned_m: ArrayLike, home: Home
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Points (..., 3) in the mock's NED frame (m) -> (latitude deg, longitude deg, altitude m)."""
    p = np.asarray(ned_m, dtype=float)
    lat, lon, alt = pymap3d.ned2geodetic(p[..., 0], p[..., 1], p[..., 2], *home, WGS84)
    return np.asarray(lat), np.asarray(lon), np.asarray(alt)


def geodetic_to_ned(
    lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike, home: Home
) -> NDArray[np.float64]:
    """Latitude (deg), longitude (deg), altitude (m) -> points (..., 3) in the mock's NED (m)."""
    n, e, d = pymap3d.geodetic2ned(
        np.asarray(lat_deg, dtype=float),
        np.asarray(lon_deg, dtype=float),
        np.asarray(alt_m, dtype=float),
        *home,
        WGS84,
    )
    return np.stack(np.broadcast_arrays(n, e, d), axis=-1)
