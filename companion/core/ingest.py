"""MAVLink message -> typed event in SI units, validated once, at the edge.

degE7 -> degrees, mm -> m, cm/s -> m/s, cdeg -> rad happen here and nowhere else. A value that
cannot be true is rejected: counted by (message, field), and logged at most once per
``LOG_EVERY_S`` per field with the field, the value and why. Nothing here raises on what arrives.

Ingest also decides who the autopilot is, once: the system named by ``target_system``, or else
the first (system, component) whose autopilot HEARTBEAT and GLOBAL_POSITION_INT stream agree.
From then on it is the autopilot; another system claiming to be one is reported once
(``ForeignAutopilot``) and ignored, and its positions are traffic like any other system's.
Times in the events are the autopilot's boot time (s); the pipeline maps them onto the
continuous vehicle clock.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.scene import TrackSource

log = logging.getLogger("angleshift.ingest")

LOG_EVERY_S = 10.0
MAX_CANDIDATES = 32
"""Systems remembered while looking for the autopilot (bounded: anyone can send a heartbeat)."""
ICAO_MAX = (1 << 24) - 1

NOT_AUTOPILOTS = {
    mav.MAV_TYPE_GCS,
    mav.MAV_TYPE_ONBOARD_CONTROLLER,
    mav.MAV_TYPE_ADSB,
    mav.MAV_TYPE_GIMBAL,
    mav.MAV_TYPE_CAMERA,
    mav.MAV_TYPE_ANTENNA_TRACKER,
}


@dataclass(frozen=True)
class OwnshipFix:
    """GLOBAL_POSITION_INT of the autopilot: vehicle time s, deg, m AMSL, NED m/s."""

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    velocity_m_s: NDArray[np.float64]
    heading_rad: float | None


@dataclass(frozen=True)
class AttitudeFix:
    t_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


@dataclass(frozen=True)
class PositionStamp:
    """A position of the autopilot with nothing usable in it: its time still counts."""

    t_s: float


@dataclass(frozen=True)
class Heartbeat:
    system_id: int
    component_id: int
    mav_type: int
    autopilot: int
    armed: bool
    mode: str
    flavour: str
    """px4 or ardupilot."""
    system_status: int = mav.MAV_STATE_ACTIVE

    @property
    def booting(self) -> bool:
        return self.system_status == mav.MAV_STATE_BOOT


@dataclass(frozen=True)
class AutopilotLocked:
    """The autopilot is known from now on: (system, component)."""

    system_id: int
    component_id: int


@dataclass(frozen=True)
class ForeignAutopilot:
    """Another system claims to be an autopilot (reported once per system, then ignored)."""

    system_id: int
    component_id: int
    mav_type: int


@dataclass(frozen=True)
class LandedState:
    landed: bool


@dataclass(frozen=True)
class HomePosition:
    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True)
class TrafficReport:
    """A track report: deg, m AMSL (None: unknown), NED m/s (None: unknown), age s."""

    id: str
    source: TrackSource
    lat_deg: float
    lon_deg: float
    alt_m: float | None
    velocity_m_s: NDArray[np.float64] | None
    age_s: float
    callsign: str = ""
    number: int = 0
    """The ICAO address or the system id the id spells."""


@dataclass
class IngestStats:
    messages: int = 0
    rejected: dict[tuple[str, str], int] = field(default_factory=dict)
    own_transponder: int = 0


@dataclass(frozen=True)
class IngestSettings:
    target_system: int = 0
    """The autopilot's system id; 0: the first whose heartbeat and position stream agree."""
    ownship_icao: int | None = None
    """The vehicle's own transponder (its ADSB_VEHICLE reports are dropped)."""
    max_track_speed_m_s: float = 350.0


class Ingest:
    """Turns decoded messages into events, and decides once who the autopilot is."""

    def __init__(self, settings: IngestSettings = IngestSettings()) -> None:
        self.settings = settings
        self.target_system = settings.target_system or None
        self.autopilot_system: int | None = None
        self.autopilot_component = mav.MAV_COMP_ID_AUTOPILOT1
        self.ownship_icao = settings.ownship_icao
        self.max_track_speed_m_s = settings.max_track_speed_m_s
        self.stats = IngestStats()
        self._last_log: dict[tuple[str, str], float] = {}
        self._heartbeats: dict[tuple[int, int], Heartbeat] = {}
        self._positions: set[tuple[int, int]] = set()
        self._foreign: set[int] = set()

    @property
    def locked(self) -> bool:
        """Whether the autopilot is known."""
        return self.autopilot_system is not None

    def reject(self, msg_type: str, fieldname: str, value, why: str, who: str = "") -> None:
        """Count a rejected value and log it, rate-limited per (message, field)."""
        key = (msg_type, fieldname)
        self.stats.rejected[key] = self.stats.rejected.get(key, 0) + 1
        now = time.monotonic()
        if now - self._last_log.get(key, -math.inf) >= LOG_EVERY_S:
            self._last_log[key] = now
            count = self.stats.rejected[key]
            log.warning(
                "event=rejected msg=%s %sfield=%s value=%r reason=%r count=%d",
                msg_type,
                f"from={who} " if who else "",
                fieldname,
                value,
                why,
                count,
            )

    def __call__(self, msg) -> list:
        """Events from one message (often none)."""
        self.stats.messages += 1
        try:
            return self._events(msg)
        except Exception as exc:  # a malformed message must never stop the service
            self.reject(msg.get_type(), "*", None, f"could not be read: {exc}")
            return []

    def from_autopilot(self, msg) -> bool:
        """Whether ``msg`` comes from the autopilot locked onto (system and component)."""
        return (
            self.autopilot_system is not None
            and msg.get_srcSystem() == self.autopilot_system
            and msg.get_srcComponent() == self.autopilot_component
        )

    def _lock(self, key: tuple[int, int]) -> list:
        self.autopilot_system, self.autopilot_component = key
        hb = self._heartbeats.get(key)
        self._heartbeats.clear()
        self._positions.clear()
        return [AutopilotLocked(*key), *([hb] if hb is not None else [])]

    def _events(self, msg) -> list:
        name = msg.get_type()
        if name == "HEARTBEAT":
            return self._heartbeat(msg)
        if name == "ADSB_VEHICLE":
            ev = self._adsb(msg)
            return [ev] if ev else []
        if name == "GLOBAL_POSITION_INT":
            key = (msg.get_srcSystem(), msg.get_srcComponent())
            if not self.locked:
                if key in self._heartbeats and self.target_system in (None, key[0]):
                    return [*self._lock(key), *self._ownship(msg)]
                if len(self._positions) < MAX_CANDIDATES:
                    self._positions.add(key)
                return []
            if self.from_autopilot(msg):
                return self._ownship(msg)
            if msg.get_srcSystem() != self.autopilot_system:
                ev = self._other_system(msg)
                return [ev] if ev else []
            return []
        if not self.from_autopilot(msg):
            return []
        if name == "ATTITUDE":
            vals = (msg.roll, msg.pitch, msg.yaw)
            if not all(math.isfinite(v) for v in vals):
                self.reject(name, "roll/pitch/yaw", vals, "not finite")
                return []
            return [AttitudeFix(msg.time_boot_ms / 1000.0, *vals)]
        if name == "EXTENDED_SYS_STATE":
            return [LandedState(msg.landed_state == mav.MAV_LANDED_STATE_ON_GROUND)]
        if name == "HOME_POSITION":
            lat, lon = msg.latitude / 1e7, msg.longitude / 1e7
            if not (-90 <= lat <= 90 and -180 <= lon <= 180) or (lat == 0 and lon == 0):
                self.reject(name, "latitude/longitude", (lat, lon), "no valid home position")
                return []
            return [HomePosition(lat, lon, msg.altitude / 1000.0)]
        return []

    def _heartbeat(self, msg) -> list:
        if msg.type in NOT_AUTOPILOTS or msg.autopilot == mav.MAV_AUTOPILOT_INVALID:
            return []
        if msg.get_srcComponent() != mav.MAV_COMP_ID_AUTOPILOT1:
            return []
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        flavour = "px4" if msg.autopilot == mav.MAV_AUTOPILOT_PX4 else "ardupilot"
        hb = Heartbeat(
            key[0],
            key[1],
            msg.type,
            msg.autopilot,
            bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED),
            mavutil.mode_string_v10(msg),
            flavour,
            msg.system_status,
        )
        if not self.locked:
            if self.target_system is not None:
                return self._lock(key) if key[0] == self.target_system else []
            if key in self._positions:
                self._heartbeats[key] = hb
                return self._lock(key)
            if key in self._heartbeats or len(self._heartbeats) < MAX_CANDIDATES:
                self._heartbeats[key] = hb
            return []
        if key == (self.autopilot_system, self.autopilot_component):
            return [hb]
        if key[0] not in self._foreign and len(self._foreign) < MAX_CANDIDATES:
            self._foreign.add(key[0])
            return [ForeignAutopilot(key[0], key[1], msg.type)]
        return []

    def _latlon(self, name: str, lat_e7: int, lon_e7: int, who: str) -> tuple[float, float] | None:
        lat, lon = lat_e7 / 1e7, lon_e7 / 1e7
        if not -90.0 <= lat <= 90.0:
            self.reject(name, "lat", lat, "latitude outside [-90, 90] deg", who)
            return None
        if not -180.0 <= lon <= 180.0:
            self.reject(name, "lon", lon, "longitude outside [-180, 180] deg", who)
            return None
        if lat == 0.0 and lon == 0.0:
            self.reject(name, "lat/lon", (0, 0), "no position fix (0, 0)", who)
            return None
        return lat, lon

    def _ownship(self, msg) -> list:
        t = msg.time_boot_ms / 1000.0
        ll = self._latlon("GLOBAL_POSITION_INT", msg.lat, msg.lon, "ownship")
        if ll is None:
            return [PositionStamp(t)]
        vel = np.array([msg.vx, msg.vy, msg.vz], dtype=float) / 100.0
        if float(np.linalg.norm(vel)) > 150.0:
            self.reject(
                "GLOBAL_POSITION_INT", "vx/vy/vz", vel.tolist(), "speed over 150 m/s", "ownship"
            )
            return [PositionStamp(t)]
        heading = None if msg.hdg == 65535 else math.radians(msg.hdg / 100.0)
        return [OwnshipFix(t, ll[0], ll[1], msg.alt / 1000.0, vel, heading)]

    def _other_system(self, msg):
        who = f"MAV{msg.get_srcSystem()}"
        ll = self._latlon("GLOBAL_POSITION_INT", msg.lat, msg.lon, who)
        if ll is None:
            return None
        vel = np.array([msg.vx, msg.vy, msg.vz], dtype=float) / 100.0
        if float(np.linalg.norm(vel)) > self.max_track_speed_m_s:
            self.reject(
                "GLOBAL_POSITION_INT",
                "vx/vy/vz",
                vel.tolist(),
                f"speed over {self.max_track_speed_m_s:g} m/s",
                who,
            )
            return None
        return TrafficReport(
            who,
            TrackSource.MAVLINK,
            ll[0],
            ll[1],
            msg.alt / 1000.0,
            vel,
            0.0,
            number=msg.get_srcSystem(),
        )

    def _adsb(self, msg):
        name = "ADSB_VEHICLE"
        icao = msg.ICAO_address
        if not 0 < icao <= ICAO_MAX:
            self.reject(name, "ICAO_address", icao, "not a 24-bit ICAO address (1..0xFFFFFF)")
            return None
        who = f"{icao:06X}"
        if self.ownship_icao is not None and icao == self.ownship_icao:
            self.stats.own_transponder += 1
            return None
        flags = msg.flags
        if not flags & mav.ADSB_FLAGS_VALID_COORDS:
            self.reject(name, "flags", flags, "coordinates not valid", who)
            return None
        ll = self._latlon(name, msg.lat, msg.lon, who)
        if ll is None:
            return None
        alt = None
        if flags & mav.ADSB_FLAGS_VALID_ALTITUDE:
            alt = msg.altitude / 1000.0
            if not -1000.0 <= alt <= 25_000.0:
                self.reject(name, "altitude", alt, "outside [-1000, 25000] m", who)
                return None
        vel = None
        if flags & mav.ADSB_FLAGS_VALID_VELOCITY and flags & mav.ADSB_FLAGS_VALID_HEADING:
            speed = msg.hor_velocity / 100.0
            if speed > self.max_track_speed_m_s:
                self.reject(
                    name, "hor_velocity", speed, f"over {self.max_track_speed_m_s:g} m/s", who
                )
                return None
            if msg.heading >= 36000:
                self.reject(name, "heading", msg.heading / 100.0, "not in [0, 360) deg", who)
                return None
            climb = msg.ver_velocity / 100.0
            if abs(climb) > 100.0:
                self.reject(name, "ver_velocity", climb, "climb rate over 100 m/s", who)
                return None
            hdg = math.radians(msg.heading / 100.0)
            vel = np.array([speed * math.cos(hdg), speed * math.sin(hdg), -climb])
        callsign = (
            msg.callsign
            if isinstance(msg.callsign, str)
            else msg.callsign.decode("ascii", "replace")
        )
        return TrafficReport(
            who,
            TrackSource.ADSB,
            ll[0],
            ll[1],
            alt,
            vel,
            float(msg.tslc),
            callsign.strip("\x00 "),
            number=icao,
        )
