"""Track sources beyond ADS-B, read once: Remote ID, UTM and the proximity sensors.

What OPEN_DRONE_ID_LOCATION, UTM_GLOBAL_POSITION, OBSTACLE_DISTANCE and OBSTACLE_DISTANCE_3D
mean, in SI: their special values, accuracy classes and frames (docs/autopilot-interfaces.md
part 3), the ids their tracks get, and what the autopilot says of its own time and altitude
datum that other sources' reports are read against. ``companion.core.ingest`` calls these and
counts what they refuse; nothing here raises on what arrives.

Accuracies are kept as 1-sigma standard deviations (a later track filter's input). UTM states
standard deviations; Remote ID states classes ("smaller than"), read as 95 % bounds: a
horizontal circular bound / 2.448, a vertical or speed bound / 1.96.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mav

Reject = Callable[..., None]
"""``Ingest.reject(msg_type, field, value, why, who)``: counts and logs a refused value."""

NM_M = 1852.0
HORIZONTAL_95_PER_SIGMA = 2.448
"""A circular 95 % bound over the standard deviation of one horizontal axis."""
AXIS_95_PER_SIGMA = 1.96

# ----- Remote ID: OPEN_DRONE_ID_LOCATION ---------------------------------------------------

ODID_HORIZONTAL_BOUND_M = {
    1: 10 * NM_M,
    2: 4 * NM_M,
    3: 2 * NM_M,
    4: 1 * NM_M,
    5: 0.5 * NM_M,
    6: 0.3 * NM_M,
    7: 0.1 * NM_M,
    8: 0.05 * NM_M,
    9: 30.0,
    10: 10.0,
    11: 3.0,
    12: 1.0,
}
"""MAV_ODID_HOR_ACC: the class's bound, m (0: unknown)."""
ODID_VERTICAL_BOUND_M = {1: 150.0, 2: 45.0, 3: 25.0, 4: 10.0, 5: 3.0, 6: 1.0}
"""MAV_ODID_VER_ACC (vertical_accuracy and barometer_accuracy), m (0: unknown)."""
ODID_SPEED_BOUND_M_S = {1: 10.0, 2: 3.0, 3: 1.0, 4: 0.3}
"""MAV_ODID_SPEED_ACC, m/s (0: unknown)."""
ODID_ACCURACY = {
    "horizontal_accuracy": (ODID_HORIZONTAL_BOUND_M, HORIZONTAL_95_PER_SIGMA),
    "vertical_accuracy": (ODID_VERTICAL_BOUND_M, AXIS_95_PER_SIGMA),
    "barometer_accuracy": (ODID_VERTICAL_BOUND_M, AXIS_95_PER_SIGMA),
    "speed_accuracy": (ODID_SPEED_BOUND_M_S, AXIS_95_PER_SIGMA),
}
"""Each accuracy field's classes and the bound-to-sigma divisor its kind of bound has."""
ODID_TIME_ACCURACY_S = {k: k / 10.0 for k in range(1, 16)}
"""MAV_ODID_TIME_ACC: 0.1 s to 1.5 s (0: unknown)."""

ODID_DIRECTION_UNKNOWN = 36100
"""direction, cdeg: 0..35999 is a course over ground, clockwise from true north."""
ODID_SPEED_UNKNOWN = 25500
ODID_SPEED_MAX = 25425
"""speed_horizontal, cm/s: a faster drone says 25425 (a lower bound)."""
ODID_CLIMB_UNKNOWN = 6300
ODID_CLIMB_MAX = 6200
"""speed_vertical, cm/s, up positive: saturated at +-6200."""
ODID_ALTITUDE_UNKNOWN_M = -1000.0
ODID_TIMESTAMP_UNKNOWN = 0xFFFF
"""timestamp: float seconds after the full UTC hour."""

ALTITUDE_RANGE_M = (-1000.0, 25_000.0)
"""A report's altitude outside this cannot be true (the ADS-B reading's bounds)."""


def odid_sigma(fieldname: str, code: int) -> float | None:
    """The 1-sigma accuracy (m, or m/s) of a Remote ID accuracy field's class; None when
    unknown (0). Raises KeyError for a class the enum does not have."""
    if code == 0:
        return None
    bounds, per_sigma = ODID_ACCURACY[fieldname]
    return bounds[code] / per_sigma


def odid_age_s(utc_s: float, timestamp_s: float) -> float:
    """Seconds between a Remote ID ``timestamp`` (s after the full UTC hour) and UTC time
    ``utc_s`` (s since the epoch): in (-1800, 1800], negative for a stamp ahead of ``utc_s``."""
    d = (utc_s % 3600.0 - timestamp_s) % 3600.0
    return d - 3600.0 if d > 1800.0 else d


def id_text(raw) -> str:
    """The id a byte field spells (``id_or_mac``, ``uas_id``): its text when it is printable
    ASCII without spaces (a serial number, a registration), else its bytes in hex (a MAC, a
    GUID); trailing NULs are padding. '' when it is all NUL."""
    data = (raw.encode("latin-1") if isinstance(raw, str) else bytes(raw)).rstrip(b"\x00")
    if not data:
        return ""
    if all(0x21 <= c <= 0x7E for c in data):
        return data.decode("ascii")
    return data.hex().upper()


def remote_id_track_id(msg) -> str:
    """The track id of an OPEN_DRONE_ID_LOCATION (``RID-`` and its id_or_mac), '' for one
    with an empty id_or_mac: the vehicle's own Remote ID, not another drone's."""
    key = id_text(msg.id_or_mac)
    return f"RID-{key}" if key else ""


def utm_track_id(msg) -> str:
    """The track id of a UTM_GLOBAL_POSITION (``UTM-`` and its uas_id), '' without one."""
    if not msg.flags & mav.UTM_DATA_AVAIL_FLAGS_UAS_ID_AVAILABLE:
        return ""
    key = id_text(msg.uas_id)
    return f"UTM-{key}" if key else ""


def id_number(track_id: str) -> int:
    """A 32-bit number for a track id that is not a number (COLLISION's id field)."""
    return zlib.crc32(track_id.encode()) & 0xFFFFFFFF


# ----- the vehicle's own time and altitude datum --------------------------------------------

UNIX_US_MIN = 10**15
"""A time in microseconds this large is since the UNIX epoch (2001 on), smaller since boot."""
MAX_GEOID_SEPARATION_M = 150.0
"""The geoid's largest separation from the WGS-84 ellipsoid is about 106 m."""


class VehicleReference:
    """What the autopilot says of its own clock and altitude datum, for other sources' times
    and altitudes: UTC from SYSTEM_TIME, the geoid separation from GPS_RAW_INT."""

    def __init__(self) -> None:
        self.utc_minus_boot_s: float | None = None
        """UTC (s since the epoch) minus the autopilot's boot time (s), None: unknown."""
        self.boot_s: float | None = None
        """The autopilot's latest boot time seen, s."""
        self.geoid_separation_m: float | None = None
        """WGS-84 ellipsoid height minus height above mean sea level, here, m."""

    def saw_boot_time(self, boot_s: float) -> None:
        """An autopilot message stamped ``boot_s`` (s since its boot)."""
        if self.boot_s is not None and boot_s < self.boot_s - 1.0:
            self.utc_minus_boot_s = None  # a reboot: the offset to UTC is another one now
        self.boot_s = boot_s

    def system_time(self, unix_us: int, boot_ms: int) -> bool:
        """SYSTEM_TIME of the autopilot; False when it holds no UTC (no GNSS time yet)."""
        self.saw_boot_time(boot_ms / 1000.0)
        if unix_us < UNIX_US_MIN:
            return False
        self.utc_minus_boot_s = unix_us / 1e6 - boot_ms / 1000.0
        return True

    def gnss(self, fix_type: int, alt_mm: int, alt_ellipsoid_mm: int) -> bool:
        """GPS_RAW_INT of the autopilot: the separation of its two altitudes; False when it
        cannot be true (the message still counts)."""
        if fix_type < mav.GPS_FIX_TYPE_3D_FIX or alt_ellipsoid_mm == 0:
            return True  # no 3D fix, or a sender without the extension: nothing learnt
        separation = (alt_ellipsoid_mm - alt_mm) / 1000.0
        if abs(separation) > MAX_GEOID_SEPARATION_M:
            return False
        self.geoid_separation_m = separation
        return True

    def utc_now_s(self) -> float | None:
        """UTC now (the latest autopilot time seen), s since the epoch; None: unknown."""
        if self.utc_minus_boot_s is None or self.boot_s is None:
            return None
        return self.boot_s + self.utc_minus_boot_s

    def boot_of_unix(self, unix_s: float) -> float | None:
        """The autopilot's boot time (s) of a UTC time, None when UTC is unknown."""
        if self.utc_minus_boot_s is None:
            return None
        return unix_s - self.utc_minus_boot_s

    def above_msl(self, wgs84_m: float) -> float:
        """A WGS-84 ellipsoid height as height above mean sea level (the ownship's altitude's
        datum), m; unchanged while the separation is unknown."""
        return wgs84_m - (self.geoid_separation_m or 0.0)


# ----- proximity sensors: OBSTACLE_DISTANCE, OBSTACLE_DISTANCE_3D --------------------------


class ObstacleFrame(StrEnum):
    """What a proximity sensor's bearings are measured from."""

    BODY = "body_frd"
    """MAV_FRAME_BODY_FRD: the vehicle's heading (x forward, y right, z down)."""
    NORTH = "north"
    """MAV_FRAME_LOCAL_NED (and, for OBSTACLE_DISTANCE_3D, LOCAL_OFFSET_NED): true north,
    around the vehicle."""
    UNSET = "unset"
    """OBSTACLE_DISTANCE's frame 0 (MAV_FRAME_GLOBAL, the field's default when a sender does
    not fill it): read as the autopilot reads it (PX4: north; ArduPilot, which ignores the
    field: the vehicle's heading)."""


SCAN_FRAMES = {
    mav.MAV_FRAME_GLOBAL: ObstacleFrame.UNSET,
    mav.MAV_FRAME_LOCAL_NED: ObstacleFrame.NORTH,
    mav.MAV_FRAME_BODY_FRD: ObstacleFrame.BODY,
}
POINT_FRAMES = {
    mav.MAV_FRAME_BODY_FRD: ObstacleFrame.BODY,
    mav.MAV_FRAME_LOCAL_NED: ObstacleFrame.NORTH,
    mav.MAV_FRAME_LOCAL_OFFSET_NED: ObstacleFrame.NORTH,
}
DISTANCE_UNKNOWN = 0xFFFF
SCAN_ELEMENTS = 72


@dataclass(frozen=True)
class ObstacleScan:
    """One OBSTACLE_DISTANCE: each element's centre bearing (rad, clockwise from the frame's
    reference) and range (m; inf: nothing within ``max_distance_m``; nan: unknown)."""

    sensor: int
    """The sender's component id (a sensor of the vehicle's own system)."""
    t_boot_s: float | None
    """When it was measured, in the autopilot's boot time (s); None: at its arrival."""
    frame: ObstacleFrame
    bearing_rad: NDArray[np.float64]
    distance_m: NDArray[np.float64]
    min_distance_m: float
    max_distance_m: float


@dataclass(frozen=True)
class ObstaclePoint:
    """One OBSTACLE_DISTANCE_3D: a point seen from the vehicle, m, in ``frame`` (BODY: x
    forward, y right, z down; NORTH: north, east, down)."""

    sensor: int
    t_boot_s: float | None
    frame: ObstacleFrame
    offset_m: NDArray[np.float64]
    obstacle_id: int | None
    """The sensor's id for the obstacle (None: unknown)."""
    scan_ms: int
    """The sender's time_boot_ms: points that share it are one scan."""


def obstacle_scan(msg, t_boot_s: float | None, reject: Reject, who: str) -> ObstacleScan | None:
    """OBSTACLE_DISTANCE -> ObstacleScan (distances cm -> m, degrees -> rad); None, counted,
    when it cannot be read."""
    name = "OBSTACLE_DISTANCE"
    frame = SCAN_FRAMES.get(msg.frame)
    if frame is None:
        reject(name, "frame", msg.frame, "not GLOBAL (0), LOCAL_NED (1) or BODY_FRD (12)", who)
        return None
    inc = float(msg.increment_f) if msg.increment_f != 0 else float(msg.increment)
    if not (math.isfinite(inc) and 0.0 < abs(inc) <= 360.0):
        reject(name, "increment_f", inc, "sector width must be nonzero, at most 360 deg", who)
        return None
    offset = float(msg.angle_offset)
    if not math.isfinite(offset):
        reject(name, "angle_offset", offset, "not finite", who)
        return None
    lo, hi = int(msg.min_distance), int(msg.max_distance)
    if hi == 0 or lo > hi:
        reject(name, "max_distance", (lo, hi), "no range: max_distance 0 or below min", who)
        return None
    # As ArduPilot: the elements of one turn at most (a 1-deg sensor fills 72 over 72 deg).
    count = min(SCAN_ELEMENTS, int(360.0 / abs(inc) + 0.5))
    raw = np.asarray(msg.distances[:count], dtype=np.int64)
    dist = raw / 100.0
    free = raw == hi + 1
    unknown = raw == DISTANCE_UNKNOWN
    bad = ~free & ~unknown & (raw > hi)
    if bad.any():
        # A value neither a range nor a special one: that element is unused, the rest stand.
        reject(name, "distances", int(raw[bad][0]), "over max_distance + 1: element unused", who)
    # 0 stays: the spec's "practically touching the sensor".
    dist = np.where(free, np.inf, dist)
    dist = np.where(unknown | bad, np.nan, dist)
    bearing = np.radians(offset + inc * np.arange(count))
    return ObstacleScan(msg.get_srcComponent(), t_boot_s, frame, bearing, dist, lo / 100, hi / 100)


def obstacle_point(msg, t_boot_s: float | None, reject: Reject, who: str) -> ObstaclePoint | None:
    """OBSTACLE_DISTANCE_3D -> ObstaclePoint (m); None, counted, when it cannot be read."""
    name = "OBSTACLE_DISTANCE_3D"
    frame = POINT_FRAMES.get(msg.frame)
    if frame is None:
        # ArduPilot, the one autopilot that reads it, takes BODY_FRD only.
        reject(name, "frame", msg.frame, "not BODY_FRD (12), LOCAL_NED (1), LOCAL_OFFSET_NED", who)
        return None
    xyz = np.array([msg.x, msg.y, msg.z], dtype=float)
    lo, hi = float(msg.min_distance), float(msg.max_distance)
    if not (np.isfinite(xyz).all() and math.isfinite(lo) and math.isfinite(hi)):
        reject(name, "x/y/z", xyz.tolist(), "not finite", who)
        return None
    rng = float(np.linalg.norm(xyz))
    if not (rng > 0.0 and lo <= rng <= hi):
        # As ArduPilot: a point outside the sensor's own range is not a measurement.
        reject(name, "x/y/z", round(rng, 3), f"range 0 or outside [{lo:g}, {hi:g}] m", who)
        return None
    oid = None if msg.obstacle_id == 0xFFFF else int(msg.obstacle_id)
    return ObstaclePoint(msg.get_srcComponent(), t_boot_s, frame, xyz, oid, int(msg.time_boot_ms))
