"""Proximity-sensor returns as static obstacle points in the local NED frame, bounded.

A scan (OBSTACLE_DISTANCE) is read into the sectors of its sensor: ``SECTOR_DEG``-wide sectors
of the sensor's own frame (sector 0 centred on the vehicle's heading for a body-mounted
sensor, on north for a north-aligned one), each holding the nearest return the latest scan
saw in it. A point is placed horizontally from where the vehicle was at the scan's time, at
the vehicle's altitude: position = vehicle + range along the element's north bearing. A sector
the latest scan saw clear (every element in it beyond the sensor's range) is emptied; one it
said nothing of (unknown elements) keeps its point until it expires. A 3D point
(OBSTACLE_DISTANCE_3D) is kept by the sensor's obstacle id, or without one by its azimuth and
elevation sector, and replaced by a newer scan's.

Points are static (zero velocity), expire ``timeout_s`` after they were seen, and there are at
most ``max_points``: beyond that the farthest from the vehicle goes, counted. Ids:
``OBS-<sensor component>-<sector>`` (``-id<n>`` for a 3D point with an id, ``-a<az>e<el>``
for one without).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from companion.core.sources import ObstaclePoint, ObstacleScan

SECTOR_DEG = 5.0
"""Width of the sectors a scan is kept in: 72 around, as PX4's and the message's own bins."""
SECTORS = round(360.0 / SECTOR_DEG)


def sector_of(bearing_rad: float) -> int:
    """The sector (0..SECTORS-1, sector 0 centred on the frame's reference) of a bearing."""
    deg = math.degrees(bearing_rad) % 360.0
    return int((deg + SECTOR_DEG / 2.0) // SECTOR_DEG) % SECTORS


@dataclass
class ObstacleEntry:
    """One static point: NED m, seen at vehicle time ``t_s``."""

    id: str
    position_m: NDArray[np.float64]
    t_s: float
    number: int
    scan_ms: int = -1
    """For a 3D point without an id: the sender's scan it came from ..."""
    range_m: float = math.inf
    """... and its range from the sensor then, m."""


class ObstacleMap:
    """The static points the proximity sensors saw, bounded and expiring."""

    def __init__(self, timeout_s: float, max_points: int) -> None:
        self.timeout_s = timeout_s
        self.max_points = max_points
        self.points: dict[tuple, ObstacleEntry] = {}
        self.created = 0
        """Points placed where there was none (a new id): the pipeline decides at once."""
        self.evicted = 0

    def __len__(self) -> int:
        return len(self.points)

    def add_scan(
        self, scan: ObstacleScan, t_s: float, own_m: NDArray, reference_rad: float
    ) -> None:
        """Place scan ``scan`` taken at vehicle time ``t_s`` from NED position ``own_m`` (m),
        its bearings measured from ``reference_rad`` (rad from north: the vehicle's yaw at
        that time for a body-mounted sensor, 0 for a north-aligned one)."""
        nearest: dict[int, tuple[float, float]] = {}
        seen_clear: set[int] = set()
        said: set[int] = set()
        for bearing, dist in zip(scan.bearing_rad, scan.distance_m, strict=True):
            if math.isnan(dist):
                continue  # unknown: says nothing of its sector
            sector = sector_of(float(bearing))
            said.add(sector)
            if math.isinf(dist):
                seen_clear.add(sector)
            elif sector not in nearest or dist < nearest[sector][0]:
                nearest[sector] = (float(dist), float(bearing))
        for sector in said:
            key = (scan.sensor, "sector", sector)
            if sector in nearest:
                dist, bearing = nearest[sector]
                north = reference_rad + bearing
                pos = own_m + dist * np.array([math.cos(north), math.sin(north), 0.0])
                self._put(key, f"OBS-{scan.sensor}-{sector}", pos, t_s, sector)
            elif sector in seen_clear:
                self.points.pop(key, None)
        self._bound(own_m)

    def add_point(
        self, point: ObstaclePoint, t_s: float, own_m: NDArray, rotation: NDArray
    ) -> None:
        """Place 3D point ``point`` seen at vehicle time ``t_s`` from NED position ``own_m``;
        ``rotation`` (3x3) turns its frame into NED (the attitude at that time, or identity)."""
        offset = rotation @ point.offset_m
        pos = own_m + offset
        sensor = point.sensor
        if point.obstacle_id is not None:
            key: tuple = (sensor, "id", point.obstacle_id)
            self._put(key, f"OBS-{sensor}-id{point.obstacle_id}", pos, t_s, point.obstacle_id)
        else:
            x, y, z = (float(v) for v in point.offset_m)
            az = sector_of(math.atan2(y, x))
            el = sector_of(math.atan2(-z, math.hypot(x, y)))
            key = (sensor, "cell", az, el)
            old = self.points.get(key)
            rng = float(np.linalg.norm(offset))
            if old is not None and old.scan_ms == point.scan_ms and old.range_m <= rng:
                return  # one scan, one point per cell: the nearest
            pid = f"OBS-{sensor}-a{az}e{el}"
            self._put(key, pid, pos, t_s, az * SECTORS + el, point.scan_ms, rng)
        self._bound(own_m)

    def _put(self, key: tuple, pid: str, pos: NDArray, t_s: float, number: int, *extra) -> None:
        if key not in self.points:
            self.created += 1
        self.points[key] = ObstacleEntry(pid, pos, t_s, number, *extra)

    def _bound(self, own_m: NDArray) -> None:
        excess = len(self.points) - self.max_points
        if excess <= 0:
            return
        far = sorted(
            self.points, key=lambda k: -float(np.linalg.norm(self.points[k].position_m - own_m))
        )
        for key in far[:excess]:
            del self.points[key]
        self.evicted += excess

    def current(self, t_s: float) -> list[ObstacleEntry]:
        """The points at vehicle time ``t_s``; those seen longer than ``timeout_s`` ago go."""
        for key in [k for k, p in self.points.items() if t_s - p.t_s > self.timeout_s]:
            del self.points[key]
        return list(self.points.values())
