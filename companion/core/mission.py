"""The autopilot's mission as the companion reads it, and the course the mission flies next.

Sans-I/O: ``MissionReader`` downloads the mission with the MAVLink mission protocol
(MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT -> MISSION_ITEM_INT ... ->
MISSION_ACK), asking for a missing reply again after ``retry_s`` of vehicle time and giving up
after ``max_retries``; it downloads again when MISSION_CURRENT says the mission's size changed
(a GCS uploaded another: pymavlink's dialect has no mission id to tell it otherwise), and never
while a download is going on (PX4 restarts a download a second client asks for, and its GCS then
shows errors). ``mission_velocity`` is the velocity the mission will fly from where the vehicle
is: toward the current navigation item at the mission's speed, which is what the hand-back check
and the recovery must aim at (after a waypoint turn the mission goes elsewhere than the course
the vehicle was taken from).

ArduPilot's item 0 is home; both autopilots resume the current item from where the vehicle is,
flying straight to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mav

from guidance.frames import geodetic_to_ned

NAV_COMMANDS = frozenset(
    {
        mav.MAV_CMD_NAV_WAYPOINT,
        mav.MAV_CMD_NAV_SPLINE_WAYPOINT,
        mav.MAV_CMD_NAV_LOITER_UNLIM,
        mav.MAV_CMD_NAV_LOITER_TURNS,
        mav.MAV_CMD_NAV_LOITER_TIME,
        mav.MAV_CMD_NAV_LOITER_TO_ALT,
        mav.MAV_CMD_NAV_LAND,
        mav.MAV_CMD_NAV_TAKEOFF,
    }
)
"""Items with a position the vehicle flies to."""

RELATIVE_FRAMES = frozenset(
    {
        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)
"""Altitude above home (terrain-relative taken as above home: no terrain model here)."""
ABSOLUTE_FRAMES = frozenset({mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT})
"""Altitude above mean sea level. ArduPilot sends MISSION_ITEM_INT with the non-_INT frame
numbers and the coordinates still in degE7: the two are the same frame here."""


@dataclass(frozen=True)
class MissionSettings:
    retry_s: float = 1.0
    """Vehicle seconds before a missing reply is asked for again."""
    max_retries: int = 5


@dataclass(frozen=True)
class Waypoint:
    """A mission item with a position: its sequence number, command, and where it is (deg, deg,
    m above home or AMSL as ``relative``)."""

    seq: int
    command: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    relative: bool


READS = frozenset({"MISSION_CURRENT", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM"})
"""The mission-protocol messages ``MissionReader.handle`` reads (any other is ignored)."""


class MissionReader:
    """Downloads and keeps the autopilot's mission; every method returns the messages to send."""

    def __init__(self, settings: MissionSettings = MissionSettings(), skip_home: bool = False):
        self.settings = settings
        self.skip_home = skip_home
        """ArduPilot: item 0 is home, not a place the mission flies to."""
        self.target = (1, mav.MAV_COMP_ID_AUTOPILOT1)
        self.items: dict[int, Waypoint] | None = None
        """The mission's navigation items by sequence number, once downloaded."""
        self.count = 0
        self.current = 0
        self.total_seen: int | None = None
        self.downloads = 0
        self.failures = 0
        self._pending: dict[int, Waypoint] = {}
        self._expect: int | None = None
        self._asked_s = -math.inf
        self._retries = 0
        self._busy = False

    @property
    def busy(self) -> bool:
        """A download is going on."""
        return self._busy

    def start(self, t_s: float, target: tuple[int, int] | None = None) -> list:
        """Download the mission (from ``target``, the autopilot's system and component)."""
        if target is not None:
            self.target = target
        self._busy = True
        self._expect = None
        self._pending = {}
        self._retries = 0
        self._asked_s = t_s
        return [mav.MAVLink_mission_request_list_message(*self.target, 0)]

    def handle(self, msg, t_s: float) -> list:
        """A mission-protocol message from the autopilot."""
        name = msg.get_type()
        if getattr(msg, "mission_type", 0) != mav.MAV_MISSION_TYPE_MISSION:
            return []
        if name == "MISSION_CURRENT":
            return self._current(msg, t_s)
        if not self._busy:
            return []
        if name == "MISSION_COUNT":
            self.count = int(msg.count)
            self._pending = {}
            if self.count == 0:
                return self._done(t_s)
            return self._ask(0, t_s)
        if name in ("MISSION_ITEM_INT", "MISSION_ITEM") and msg.seq == self._expect:
            item = _waypoint(msg)
            if item is not None:
                self._pending[int(msg.seq)] = item
            if msg.seq + 1 < self.count:
                return self._ask(int(msg.seq) + 1, t_s)
            return self._done(t_s)
        return []

    def _current(self, msg, t_s: float) -> list:
        self.current = int(msg.seq)
        total = int(getattr(msg, "total", 0) or 0)
        changed = self.total_seen is not None and total != self.total_seen
        self.total_seen = total
        if changed and not self._busy:
            return self.start(t_s)
        return []

    def _ask(self, seq: int, t_s: float) -> list:
        self._expect = seq
        self._asked_s = t_s
        self._retries = 0
        return [mav.MAVLink_mission_request_int_message(*self.target, seq, 0)]

    def _done(self, t_s: float) -> list:
        self.items = dict(self._pending)
        self._busy = False
        self._expect = None
        self.downloads += 1
        return [mav.MAVLink_mission_ack_message(*self.target, mav.MAV_MISSION_ACCEPTED, 0)]

    def tick(self, t_s: float) -> list:
        """Ask again for a reply that did not come; give up after ``max_retries``."""
        if not self._busy or t_s - self._asked_s < self.settings.retry_s:
            return []
        self._retries += 1
        if self._retries > self.settings.max_retries:
            self._busy = False
            self.failures += 1
            return []
        self._asked_s = t_s
        if self._expect is None:
            return [mav.MAVLink_mission_request_list_message(*self.target, 0)]
        return [mav.MAVLink_mission_request_int_message(*self.target, self._expect, 0)]

    # ----- what the mission flies ----------------------------------------------------------
    def next_waypoint(self) -> Waypoint | None:
        """The navigation item the mission flies to next: the current one, or the first
        navigation item after it."""
        if not self.items:
            return None
        first = max(self.current, 1 if self.skip_home else 0)
        later = [seq for seq in self.items if seq >= first]
        return self.items[min(later)] if later else None

    def next_leg(
        self,
        own_pos_m: NDArray[np.float64],
        origin: tuple[float, float, float],
        home_alt_m: float,
    ) -> tuple[NDArray[np.float64] | None, float | None]:
        """Where the mission flies from ``own_pos_m`` (NED m): the unit vector toward its next
        navigation item (None within a metre of it, or with no such item) and that item's
        height above home (m). ``origin`` is the local frame's (lat deg, lon deg, alt m AMSL),
        ``home_alt_m`` home's altitude AMSL."""
        wp = self.next_waypoint()
        if wp is None:
            return None, None
        alt = wp.alt_m + (home_alt_m if wp.relative else 0.0)
        target = geodetic_to_ned(wp.lat_deg, wp.lon_deg, alt, origin)
        delta = np.asarray(target, dtype=float) - np.asarray(own_pos_m, dtype=float)
        dist = float(np.linalg.norm(delta))
        course = delta / dist if dist >= 1.0 else None
        return course, alt - home_alt_m


def _waypoint(msg) -> Waypoint | None:
    """A downloaded item as a waypoint, if it has a position the vehicle flies to."""
    if msg.command not in NAV_COMMANDS:
        return None
    if msg.frame in RELATIVE_FRAMES:
        relative = True
    elif msg.frame in ABSOLUTE_FRAMES:
        relative = False
    else:
        return None
    scale = 1e7 if msg.get_type() == "MISSION_ITEM_INT" else 1.0
    lat, lon = msg.x / scale, msg.y / scale
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0) or (lat == 0.0 and lon == 0.0):
        return None  # 0/0: "here" on ArduCopter; no position to fly toward
    if not math.isfinite(msg.z):
        return None
    return Waypoint(int(msg.seq), int(msg.command), lat, lon, float(msg.z), relative)
