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
from companion.core.sources import (
    ALTITUDE_RANGE_M,
    ODID_ALTITUDE_UNKNOWN_M,
    ODID_CLIMB_MAX,
    ODID_CLIMB_UNKNOWN,
    ODID_DIRECTION_UNKNOWN,
    ODID_SPEED_MAX,
    ODID_SPEED_UNKNOWN,
    ODID_TIME_ACCURACY_S,
    ODID_TIMESTAMP_UNKNOWN,
    UNIX_US_MIN,
    ObstaclePoint,
    ObstacleScan,
    VehicleReference,
    id_number,
    obstacle_point,
    obstacle_scan,
    odid_age_s,
    odid_sigma,
    remote_id_track_id,
    utm_track_id,
)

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
    """GLOBAL_POSITION_INT of the autopilot: vehicle time s, deg, m AMSL, NED m/s, and the
    height above home (m) the autopilot reports (relative_alt)."""

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    velocity_m_s: NDArray[np.float64]
    heading_rad: float | None
    height_m: float | None = None


@dataclass(frozen=True)
class AttitudeFix:
    t_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


@dataclass(frozen=True)
class AirspeedFix:
    """VFR_HUD of the autopilot: its airspeed, m/s (VFR_HUD carries no time of its own)."""

    airspeed_m_s: float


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
    """The ICAO address or the system id the id spells (Remote ID, UTM: a digest of the id)."""
    horizontal_accuracy_m: float | None = None
    """1-sigma horizontal position error, m (None: unknown)."""
    vertical_accuracy_m: float | None = None
    """1-sigma error of ``alt_m``, m (None: unknown)."""
    speed_accuracy_m_s: float | None = None
    """1-sigma velocity error, m/s (None: unknown)."""
    alt_source: str = ""
    """Which of the report's altitudes ``alt_m`` is: geodetic (WGS-84, brought to the ownship's
    mean sea level when the autopilot gives the geoid separation), barometric (standard
    pressure), or '' (the message's one altitude)."""


@dataclass
class IngestStats:
    messages: int = 0
    rejected: dict[tuple[str, str], int] = field(default_factory=dict)
    own_transponder: int = 0
    own_remote_id: int = 0
    """The vehicle's own Remote ID data (empty id_or_mac, or traffic.ownship_remote_id)."""
    own_utm: int = 0
    """The vehicle's own UTM_GLOBAL_POSITION (from the autopilot, or with its uas_id)."""
    foreign_obstacles: int = 0
    """Proximity scans of other systems (meant for their own autopilots), ignored."""


@dataclass(frozen=True)
class IngestSettings:
    target_system: int = 0
    """The autopilot's system id; 0: the first whose heartbeat and position stream agree."""
    ownship_icao: int | None = None
    """The vehicle's own transponder (its ADSB_VEHICLE reports are dropped)."""
    max_track_speed_m_s: float = 350.0
    ownship_remote_id: str | None = None
    """The vehicle's own Remote ID as another receiver hears it (``RID-...`` as the log names
    it): its OPEN_DRONE_ID_LOCATION reports are dropped."""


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
        self.reference = VehicleReference()
        own_rid = settings.ownship_remote_id
        self.ownship_remote_id = (
            None if not own_rid else own_rid if own_rid.startswith("RID-") else f"RID-{own_rid}"
        )
        self._own_utm: set[str] = set()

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
        if name in SOURCE_MESSAGES:
            ev = SOURCE_MESSAGES[name](self, msg)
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
            self.reference.saw_boot_time(msg.time_boot_ms / 1000.0)
            return [AttitudeFix(msg.time_boot_ms / 1000.0, *vals)]
        if name == "SYSTEM_TIME":
            self.reference.system_time(msg.time_unix_usec, msg.time_boot_ms)
            return []
        if name == "GPS_RAW_INT":
            if not self.reference.gnss(msg.fix_type, msg.alt, msg.alt_ellipsoid):
                sep = (msg.alt_ellipsoid - msg.alt) / 1000.0
                self.reject(name, "alt_ellipsoid", sep, "geoid separation over 150 m", "ownship")
            return []
        if name == "VFR_HUD":
            if not (math.isfinite(msg.airspeed) and 0.0 <= msg.airspeed <= 150.0):
                self.reject(name, "airspeed", msg.airspeed, "not within [0, 150] m/s")
                return []
            return [AirspeedFix(float(msg.airspeed))]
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

    def _latlon(
        self, name: str, lat_e7: int, lon_e7: int, who: str, fields: tuple = ("lat", "lon")
    ) -> tuple[float, float] | None:
        lat, lon = lat_e7 / 1e7, lon_e7 / 1e7
        if not -90.0 <= lat <= 90.0:
            self.reject(name, fields[0], lat, "latitude outside [-90, 90] deg", who)
            return None
        if not -180.0 <= lon <= 180.0:
            self.reject(name, fields[1], lon, "longitude outside [-180, 180] deg", who)
            return None
        if lat == 0.0 and lon == 0.0:
            self.reject(name, "/".join(fields), (0, 0), "no position fix (0, 0)", who)
            return None
        return lat, lon

    def _ownship(self, msg) -> list:
        t = msg.time_boot_ms / 1000.0
        self.reference.saw_boot_time(t)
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
        height = msg.relative_alt / 1000.0
        if not -1000.0 <= height <= 20_000.0:
            self.reject("GLOBAL_POSITION_INT", "relative_alt", height, "not a height", "ownship")
            height = None
        return [OwnshipFix(t, ll[0], ll[1], msg.alt / 1000.0, vel, heading, height)]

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

    # ----- Remote ID, UTM, proximity sensors (companion.core.sources) ----------------------
    def _accuracy(self, msg, fieldname: str, who: str) -> float | None:
        """A Remote ID accuracy field as a 1-sigma value; a class the enum does not have is
        counted and read as unknown (the report stands)."""
        code = getattr(msg, fieldname)
        try:
            return odid_sigma(fieldname, code)
        except KeyError:
            self.reject(msg.get_type(), fieldname, code, "not a MAV_ODID class: unknown", who)
            return None

    def _remote_id(self, msg) -> TrafficReport | None:
        """OPEN_DRONE_ID_LOCATION of another drone (any system: a receiver republishes what it
        hears under its own) -> TrafficReport. Every status is kept: a drone on the ground is
        still where it says (its altitude decides), one in an emergency is the one to keep
        clear of most, and one whose Remote ID failed still says where it is (its accuracy
        fields say how well)."""
        name = "OPEN_DRONE_ID_LOCATION"
        tid = remote_id_track_id(msg)
        if not tid or tid == self.ownship_remote_id:
            # An empty id_or_mac is the vehicle's own Remote ID talking to its transmitter.
            self.stats.own_remote_id += 1
            return None
        ll = self._latlon(name, msg.latitude, msg.longitude, tid, ("latitude", "longitude"))
        if ll is None:
            return None
        geodetic, baro = float(msg.altitude_geodetic), float(msg.altitude_barometric)
        for value, fieldname in ((geodetic, "altitude_geodetic"), (baro, "altitude_barometric")):
            low, high = ALTITUDE_RANGE_M
            if value != ODID_ALTITUDE_UNKNOWN_M and not low < value <= high:
                self.reject(name, fieldname, value, f"outside ({low:g}, {high:g}] m", tid)
                return None
        # The best altitude it gives: geodetic, else barometric. The height field is not used:
        # its reference (the drone's take-off point, or the ground under it) is not known here.
        alt, alt_source, vertical = None, "", None
        if geodetic != ODID_ALTITUDE_UNKNOWN_M:
            alt, alt_source = self.reference.above_msl(geodetic), "geodetic"
            vertical = self._accuracy(msg, "vertical_accuracy", tid)
        elif baro != ODID_ALTITUDE_UNKNOWN_M:
            alt, alt_source = baro, "barometric"
            vertical = self._accuracy(msg, "barometer_accuracy", tid)
        vel = self._remote_id_velocity(name, msg, tid)
        if vel is False:
            return None
        age = self._remote_id_age(name, msg, tid)
        if age is None:
            return None
        return TrafficReport(
            tid,
            TrackSource.REMOTE_ID,
            ll[0],
            ll[1],
            alt,
            vel,
            age,
            number=id_number(tid),
            horizontal_accuracy_m=self._accuracy(msg, "horizontal_accuracy", tid),
            vertical_accuracy_m=vertical,
            speed_accuracy_m_s=self._accuracy(msg, "speed_accuracy", tid),
            alt_source=alt_source,
        )

    def _remote_id_velocity(self, name: str, msg, tid: str):
        """NED m/s from direction (cdeg), speed_horizontal and speed_vertical (cm/s, up); None
        when unknown, False (counted) when a value cannot be true."""
        direction, ground, climb = msg.direction, msg.speed_horizontal, msg.speed_vertical
        if direction != ODID_DIRECTION_UNKNOWN and not 0 <= direction < 36000:
            self.reject(name, "direction", direction / 100.0, "not in [0, 360) deg", tid)
            return False
        if ground != ODID_SPEED_UNKNOWN and ground > ODID_SPEED_MAX:
            self.reject(name, "speed_horizontal", ground / 100.0, "over 254.25 m/s", tid)
            return False
        if climb != ODID_CLIMB_UNKNOWN and abs(climb) > ODID_CLIMB_MAX:
            self.reject(name, "speed_vertical", climb / 100.0, "beyond +-62 m/s", tid)
            return False
        if ground == ODID_SPEED_UNKNOWN:
            return None
        speed = ground / 100.0  # 254.25 stands for "at least that"
        if speed > self.max_track_speed_m_s:
            self.reject(
                name, "speed_horizontal", speed, f"over {self.max_track_speed_m_s:g} m/s", tid
            )
            return False
        down = 0.0 if climb == ODID_CLIMB_UNKNOWN else -climb / 100.0  # unknown: level
        if speed == 0.0:
            return np.array([0.0, 0.0, down])  # hovering: its direction does not matter
        if direction == ODID_DIRECTION_UNKNOWN:
            return None
        course = math.radians(direction / 100.0)
        return np.array([speed * math.cos(course), speed * math.sin(course), down])

    def _remote_id_age(self, name: str, msg, tid: str) -> float | None:
        """Seconds since the report's timestamp (s after the UTC hour) by the autopilot's UTC;
        0 when either is unknown; None (counted) for a timestamp that cannot be one."""
        ts = float(msg.timestamp)
        if ts == ODID_TIMESTAMP_UNKNOWN:
            return 0.0
        if not (math.isfinite(ts) and 0.0 <= ts < 3600.0):
            self.reject(name, "timestamp", ts, "not in [0, 3600) s after the hour", tid)
            return None
        now = self.reference.utc_now_s()
        if now is None:
            return 0.0
        age = odid_age_s(now, ts)
        slack = ODID_TIME_ACCURACY_S.get(msg.timestamp_accuracy, 1.0)
        if age < -slack:
            # Ahead of the vehicle's own UTC by more than its stated accuracy: one clock is
            # wrong, so its age is not known.
            self.reject(name, "timestamp", ts, f"{-age:.1f} s ahead of the vehicle's UTC", tid)
        return max(age, 0.0)

    def _utm(self, msg) -> TrafficReport | None:
        """UTM_GLOBAL_POSITION (any system) -> TrafficReport, each field used only with its
        UTM_DATA_AVAIL_FLAGS bit; the vehicle's own report (the autopilot's, as PX4 streams
        it, or any with its uas_id) is dropped."""
        name = "UTM_GLOBAL_POSITION"
        flags = msg.flags
        tid = utm_track_id(msg)
        if self.from_autopilot(msg):
            if tid and len(self._own_utm) < MAX_CANDIDATES:
                self._own_utm.add(tid)
            self.stats.own_utm += 1
            return None
        who = tid or f"MAV{msg.get_srcSystem()}"
        if not tid:
            self.reject(name, "uas_id", flags, "no UAS id: its reports cannot be told apart", who)
            return None
        if tid in self._own_utm:
            self.stats.own_utm += 1
            return None
        if not flags & mav.UTM_DATA_AVAIL_FLAGS_POSITION_AVAILABLE:
            self.reject(name, "flags", flags, "position not available", who)
            return None
        ll = self._latlon(name, msg.lat, msg.lon, who)
        if ll is None:
            return None
        alt = vertical = None
        if flags & mav.UTM_DATA_AVAIL_FLAGS_ALTITUDE_AVAILABLE:
            wgs84 = msg.alt / 1000.0
            low, high = ALTITUDE_RANGE_M
            if not low <= wgs84 <= high:
                self.reject(name, "alt", wgs84, f"outside [{low:g}, {high:g}] m", who)
                return None
            alt = self.reference.above_msl(wgs84)
            vertical = msg.v_acc / 1000.0 or None  # a zero sigma is unspecified, not exact
        vel = None
        if flags & mav.UTM_DATA_AVAIL_FLAGS_HORIZONTAL_VELO_AVAILABLE:
            down = msg.vz if flags & mav.UTM_DATA_AVAIL_FLAGS_VERTICAL_VELO_AVAILABLE else 0
            vel = np.array([msg.vx, msg.vy, down], dtype=float) / 100.0
            if float(np.linalg.norm(vel)) > self.max_track_speed_m_s:
                limit = f"speed over {self.max_track_speed_m_s:g} m/s"
                self.reject(name, "vx/vy/vz", vel.tolist(), limit, who)
                return None
        return TrafficReport(
            tid,
            TrackSource.UTM,
            ll[0],
            ll[1],
            alt,
            vel,
            self._utm_age(name, msg, who),
            number=id_number(tid),
            horizontal_accuracy_m=msg.h_acc / 1000.0 or None,
            vertical_accuracy_m=vertical,
            speed_accuracy_m_s=msg.vel_acc / 100.0 or None,
            alt_source="geodetic" if alt is not None else "",
        )

    def _utm_age(self, name: str, msg, who: str) -> float:
        """Seconds since the report's time (us since the epoch) by the autopilot's UTC; 0 when
        either is unknown (a time ahead of the vehicle's by over 1 s is counted)."""
        if not msg.flags & mav.UTM_DATA_AVAIL_FLAGS_TIME_VALID:
            return 0.0
        if msg.time < UNIX_US_MIN:
            self.reject(name, "time", msg.time, "not a UNIX time in us", who)
            return 0.0
        now = self.reference.utc_now_s()
        if now is None:
            return 0.0
        age = now - msg.time / 1e6
        if age < -1.0:
            self.reject(name, "time", msg.time, f"{-age:.1f} s ahead of the vehicle's UTC", who)
        return max(age, 0.0)

    def _sensor(self, msg) -> str | None:
        """The name a proximity sensor of the vehicle's own system goes by, or None (counted)
        for another system's: scans are read only from the vehicle's own system, any
        component (an autopilot's own sensors, a companion's depth camera)."""
        if self.autopilot_system is None:
            return None  # whose own system is not known yet
        if msg.get_srcSystem() != self.autopilot_system:
            self.stats.foreign_obstacles += 1
            return None
        return f"MAV{msg.get_srcSystem()}/{msg.get_srcComponent()}"

    def _sensor_time(self, msg, time_us: int) -> float | None:
        """A sensor's stamp in the autopilot's boot time (s): a UNIX time through the
        autopilot's UTC, a boot time only when the autopilot itself stamped it (a companion's
        boot clock is its own); None: unknown (the scan is taken as of its arrival)."""
        if time_us >= UNIX_US_MIN:
            return self.reference.boot_of_unix(time_us / 1e6)
        if time_us > 0 and msg.get_srcComponent() == self.autopilot_component:
            return time_us / 1e6
        return None

    def _obstacle_distance(self, msg) -> ObstacleScan | None:
        who = self._sensor(msg)
        if who is None:
            return None
        return obstacle_scan(msg, self._sensor_time(msg, msg.time_usec), self.reject, who)

    def _obstacle_distance_3d(self, msg) -> ObstaclePoint | None:
        who = self._sensor(msg)
        if who is None:
            return None
        t_boot = self._sensor_time(msg, msg.time_boot_ms * 1000)
        return obstacle_point(msg, t_boot, self.reject, who)


SOURCE_MESSAGES = {
    "OPEN_DRONE_ID_LOCATION": Ingest._remote_id,
    "UTM_GLOBAL_POSITION": Ingest._utm,
    "OBSTACLE_DISTANCE": Ingest._obstacle_distance,
    "OBSTACLE_DISTANCE_3D": Ingest._obstacle_distance_3d,
}
"""The track sources beyond ADS-B and other systems' positions, each message's reader."""

READS = frozenset(
    {
        "HEARTBEAT",
        "ADSB_VEHICLE",
        "GLOBAL_POSITION_INT",
        "ATTITUDE",
        "SYSTEM_TIME",
        "GPS_RAW_INT",
        "VFR_HUD",
        "EXTENDED_SYS_STATE",
        "HOME_POSITION",
        *SOURCE_MESSAGES,
    }
)
"""The message types ``Ingest._events`` reads: a message of any other type gives no event (a
reader of a recorded log may leave such frames undecoded)."""
