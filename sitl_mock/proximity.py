"""A proximity sensor on the mock vehicle: OBSTACLE_DISTANCE of the scenario's static obstacles.

The obstacles are vertical columns (a pole, a tree, a mast): a circle of ``radius_m`` around
``position_m`` (north, east from home), at every height. The sensor scans horizontally around
the vehicle in ``sectors`` elements of ``increment_deg``, element i centred on
``angle_offset_deg + i * increment_deg`` (clockwise; from the vehicle's heading in
MAV_FRAME_BODY_FRD, from north in MAV_FRAME_LOCAL_NED), as ArduPilot and PX4 read the
message. Each element holds
the nearest surface inside its wedge, in cm; ``max_distance + 1`` when there is none within
range; UINT16_MAX for the elements past ``sectors`` (not used), as the message says.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mav

UNUSED = 0xFFFF
ELEMENTS = 72

FRAMES = {"body_frd": mav.MAV_FRAME_BODY_FRD, "local_ned": mav.MAV_FRAME_LOCAL_NED}


@dataclass(frozen=True)
class Obstacle:
    """A static vertical column: centre north, east from home (m) and radius (m)."""

    id: str
    position_m: NDArray[np.float64]
    radius_m: float


@dataclass(frozen=True)
class ProximityConfig:
    rate_hz: float = 10.0
    """Scans per second of vehicle time."""
    sectors: int = 72
    increment_deg: float = 5.0
    angle_offset_deg: float = 0.0
    min_distance_m: float = 0.2
    max_distance_m: float = 40.0
    component_id: int = mav.MAV_COMP_ID_PERIPHERAL
    """The sensor's own component on the vehicle's system (a companion's depth camera)."""
    frame: str = "body_frd"
    """body_frd (bearings from the heading) or local_ned (from north)."""


def wedge_range_m(
    centre_m: NDArray, radius_m: float, from_rad: float, to_rad: float
) -> float | None:
    """The nearest point of a circle (centre relative to the sensor, north-east m) inside the
    wedge of bearings [from_rad, to_rad] (clockwise from north), m; None if none is."""
    d = math.hypot(centre_m[0], centre_m[1])
    if d <= radius_m:
        return 0.0  # the sensor is inside it
    toward = math.atan2(centre_m[1], centre_m[0])
    half = (to_rad - from_rad) / 2.0
    mid = from_rad + half
    off = abs((toward - mid + math.pi) % (2 * math.pi) - math.pi)
    if off <= half:
        return d - radius_m  # the nearest point of all lies in the wedge
    # Otherwise the nearest visible point lies on the wedge's edge nearer the centre.
    delta = off - half
    across = d * math.sin(delta)
    if delta >= math.pi / 2 or across > radius_m:
        return None
    return d * math.cos(delta) - math.sqrt(radius_m**2 - across**2)


class ProximitySensor:
    """Scans the obstacles from the vehicle and encodes what it sees."""

    def __init__(self, config: ProximityConfig, obstacles: tuple[Obstacle, ...]) -> None:
        self.config = config
        self.obstacles = obstacles
        self.next_scan_s = 0.0
        self.scans = 0

    def distances_cm(self, position_m: NDArray, yaw_rad: float) -> list[int]:
        """The 72 elements of a scan from NED ``position_m`` facing ``yaw_rad``, cm."""
        c = self.config
        ref = yaw_rad if c.frame == "body_frd" else 0.0
        max_cm = round(c.max_distance_m * 100)
        inc = math.radians(c.increment_deg)
        out = [UNUSED] * ELEMENTS
        for i in range(c.sectors):
            centre = ref + math.radians(c.angle_offset_deg) + i * inc
            nearest = math.inf
            for ob in self.obstacles:
                rel = ob.position_m - position_m[:2]
                r = wedge_range_m(rel, ob.radius_m, centre - inc / 2, centre + inc / 2)
                if r is not None:
                    nearest = min(nearest, r)
            out[i] = round(nearest * 100) if nearest <= c.max_distance_m else max_cm + 1
        return out

    def due(self, t_s: float, boot_s: float, position_m: NDArray, yaw_rad: float, codec):
        """The OBSTACLE_DISTANCE to send at vehicle time ``t_s``, or None before it is due."""
        c = self.config
        if t_s + 1e-9 < self.next_scan_s:
            return None
        self.next_scan_s = t_s + 1.0 / c.rate_hz
        self.scans += 1
        whole = float(c.increment_deg).is_integer() and c.increment_deg <= 255
        return codec.obstacle_distance_encode(
            int(boot_s * 1e6),
            mav.MAV_DISTANCE_SENSOR_LASER,
            self.distances_cm(position_m, yaw_rad),
            int(c.increment_deg) if whole else 0,
            round(c.min_distance_m * 100),
            round(c.max_distance_m * 100),
            float(c.increment_deg),
            float(c.angle_offset_deg),
            FRAMES[c.frame],
        )
