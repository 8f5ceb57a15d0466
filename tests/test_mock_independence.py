"""The mock is a second, independent reading: it loads nothing of the companion's, and where
both read the same thing (geodesy) they are compared, so that a shared mistake cannot pass."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from guidance import frames as companion
from sitl_mock import geodesy as mock

IMPORT_EVERYTHING = """
import importlib, json, pkgutil, sys
import sitl_mock
names = ["sitl_mock"] + [m.name for m in pkgutil.walk_packages(sitl_mock.__path__, "sitl_mock.")]
for name in names:
    importlib.import_module(name)
loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("companion", "guidance"))
print(json.dumps({"imported": names, "foreign": loaded}))
"""


def test_importing_every_mock_module_loads_nothing_of_the_companion():
    out = subprocess.run(
        [sys.executable, "-c", IMPORT_EVERYTHING], capture_output=True, text=True, check=True
    ).stdout
    report = json.loads(out)
    assert {"sitl_mock.endpoint", "sitl_mock.__main__", "sitl_mock.geodesy"} <= set(
        report["imported"]
    )
    assert report["foreign"] == []


# WGS-84, for the curvature terms below (the test's own constants, not either side's).
A_M = 6378137.0
E2 = 6.69437999014e-3


def _curvature_m(ned: np.ndarray, lat0_deg: float) -> np.ndarray:
    """What a flat small-offset map (the companion's) differs from exact WGS-84 NED by, to
    second order in offset / earth radius, for points (..., 3) NED m around home:

    * down: the ground falls away below the tangent plane, n^2 / 2 R_M + e^2 / 2 R_N;
    * north: meridians converge, so a point east of home on the plane lies south of home's
      parallel by e^2 tan(lat) / 2 R_N; and the map's scale is home's, not the point's
      altitude: n d / R_M;
    * east: the parallel n metres north is shorter by n tan(lat) / R_M per metre, and the
      same altitude term: n e tan(lat) / R_M + e d / R_N.
    """
    phi = math.radians(lat0_deg)
    w = math.sqrt(1.0 - E2 * math.sin(phi) ** 2)
    r_m, r_n = A_M * (1.0 - E2) / w**3, A_M / w
    t = math.tan(phi)
    n, e, d = ned[..., 0], ned[..., 1], ned[..., 2]
    return np.stack(
        [
            n * d / r_m - e * e * t / (2 * r_n),
            n * e * t / r_m + e * d / r_n,
            -(n * n) / (2 * r_m) - (e * e) / (2 * r_n),
        ],
        axis=-1,
    )


LATITUDES = [-60.0, -35.0, 0.0, 30.0, 47.397742, 70.0]


def _points(seed: int, half_width_m: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(
        [-half_width_m, -half_width_m, -300.0], [half_width_m, half_width_m, 300.0], (400, 3)
    )


@pytest.mark.parametrize("lat0", LATITUDES)
def test_companion_geodesy_agrees_with_the_mocks_exact_wgs84_within_centimetres(lat0):
    home = (lat0, 8.545594, 488.0)
    ned = _points(int(lat0 * 10) % 997, 3000.0)
    # The mock places the points on the earth; the companion reads them back...
    lat, lon, alt = mock.ned_to_geodetic(ned, home)
    read = companion.geodetic_to_ned(lat, lon, alt, home)
    np.testing.assert_allclose(read - ned, _curvature_m(ned, lat0), atol=0.03)
    # ...and the other way: the companion places them, the mock reads them back.
    lat, lon, alt = companion.ned_to_geodetic(ned, home)
    back = mock.geodetic_to_ned(lat, lon, alt, home)
    np.testing.assert_allclose(ned - back, _curvature_m(back, lat0), atol=0.03)


@pytest.mark.parametrize("lat0", [-35.0, 0.0, 30.0, 47.397742])
def test_near_home_the_two_agree_without_any_correction(lat0):
    # Within 500 m (where encounters start), at the latitudes most flights are flown, the
    # curvature terms are centimetres themselves; toward the poles the meridians converge
    # faster (the tan(lat) terms), to 10 cm at 70 degrees.
    home = (lat0, -122.0, 10.0)
    ned = _points(7, 500.0) * [1.0, 1.0, 1.0 / 3.0]
    lat, lon, alt = mock.ned_to_geodetic(ned, home)
    np.testing.assert_allclose(companion.geodetic_to_ned(lat, lon, alt, home), ned, atol=0.05)


def test_the_mocks_own_conversions_are_each_others_inverse():
    home = (47.397742, 8.545594, 488.0)
    ned = _points(3, 5000.0)
    lat, lon, alt = mock.ned_to_geodetic(ned, home)
    np.testing.assert_allclose(mock.geodetic_to_ned(lat, lon, alt, home), ned, atol=1e-6)
    # Home itself, and one metre north is about 1 / 111 km of a degree of latitude.
    assert mock.geodetic_to_ned(*home, home) == pytest.approx([0, 0, 0], abs=1e-9)
    lat1, lon1, alt1 = mock.ned_to_geodetic([1.0, 0.0, 0.0], home)
    assert float(lat1 - home[0]) * 111_200 == pytest.approx(1.0, rel=0.01)
    assert float(lon1) == pytest.approx(home[1], abs=1e-12)
    assert float(alt1) == pytest.approx(home[2], abs=1e-6)
