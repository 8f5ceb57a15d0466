"""The world as the avoider sees it: the ownship and a bounded track table in a local NED frame.

The frame's origin is the vehicle's home (HOME_POSITION) or, until that arrives, the first
ownship fix; it is fixed from then on. Times are the continuous vehicle clock's. Tracks are
predicted at constant velocity to the decision time and dropped after ``track_timeout_s``
without a report. The table holds at most ``max_tracks``: beyond that the farthest track (at its
last report) goes, found in O(log n) through a heap, and is counted. A track that sits on the
ownship and moves with it for ``own_transponder_confirm_s`` is the vehicle's own transponder: it
is never given to the avoider, and the world says so once with its address.
"""

from __future__ import annotations

import heapq
import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from companion.core.ingest import (
    AttitudeFix,
    Heartbeat,
    HomePosition,
    LandedState,
    OwnshipFix,
    TrafficReport,
)
from companion.core.scene import Ownship, Scene, TrackSource, VehicleStatus
from guidance.frames import geodetic_to_ned


@dataclass(frozen=True)
class WorldSettings:
    ownship_radius_m: float = 5.0
    intruder_radius_m: float = 10.0
    """Protected radius given to each track (ADS-B carries none)."""
    track_timeout_s: float = 5.0
    heartbeat_timeout_s: float = 3.0
    max_tracks: int = 100
    max_track_range_m: float = 20_000.0
    detect_own_transponder: bool = True
    own_transponder_distance_m: float = 15.0
    """A report this close to the ownship (horizontally and vertically) may be its own."""
    own_transponder_speed_m_s: float = 1.0
    """... when it also moves with the ownship within this relative speed ..."""
    own_transponder_confirm_s: float = 3.0
    """... for this long."""
    seen_ids_max: int = 1000
    """How many distinct track ids are remembered (for the reports)."""


@dataclass
class TrackEntry:
    id: str
    source: TrackSource
    number: int
    position_m: NDArray[np.float64]
    velocity_m_s: NDArray[np.float64]
    t_s: float
    altitude_known: bool
    reports: int = 1
    callsign: str = ""
    version: int = 0


@dataclass(frozen=True)
class OwnTransponder:
    """A notice: track ``id`` is the vehicle's own transponder (``number`` its ICAO address)."""

    id: str
    number: int


class World:
    """The ownship, the vehicle's status and the track table."""

    def __init__(self, settings: WorldSettings = WorldSettings(), companion_mode_of=None) -> None:
        self.settings = settings
        self.companion_mode_of = companion_mode_of or (lambda mode: mode in ("OFFBOARD", "GUIDED"))
        self.origin: tuple[float, float, float] | None = None
        self.ownship: Ownship | None = None
        self.yaw_rad: float | None = None
        self.heartbeat: Heartbeat | None = None
        self.heartbeat_t_s: float | None = None
        self.companion_mode_t_s: float | None = None
        """When a heartbeat last showed the companion's own mode."""
        self.landed = False
        self.tracks: dict[str, TrackEntry] = {}
        self._far: list[tuple[float, int, str]] = []
        """Max-heap (by range at the last report) of (-range, version, id); stale entries are
        skipped when popped."""
        self._version = 0
        self.seen_ids: OrderedDict[str, None] = OrderedDict()
        self.seen_count = 0
        self.evicted = 0
        self.out_of_range = 0
        self.own_ids: set[str] = set()
        self._own_since: dict[str, float] = {}

    # ----- events --------------------------------------------------------------------------
    def update(self, event, t_s: float) -> OwnTransponder | None:
        """Apply one ingest event received at vehicle time ``t_s``; a notice if one is due."""
        if isinstance(event, OwnshipFix):
            if self.origin is None:
                self.origin = (event.lat_deg, event.lon_deg, event.alt_m)
            pos = geodetic_to_ned(event.lat_deg, event.lon_deg, event.alt_m, self.origin)
            self.ownship = Ownship(t_s, pos, event.velocity_m_s, self.yaw_rad)
        elif isinstance(event, AttitudeFix):
            self.yaw_rad = event.yaw_rad
        elif isinstance(event, Heartbeat):
            self.heartbeat = event
            self.heartbeat_t_s = t_s
            if self.companion_mode_of(event.mode):
                self.companion_mode_t_s = t_s
        elif isinstance(event, LandedState):
            self.landed = event.landed
        elif isinstance(event, HomePosition):
            if self.origin is None:
                self.origin = (event.lat_deg, event.lon_deg, event.alt_m)
        elif isinstance(event, TrafficReport):
            return self._traffic(event, t_s)
        return None

    def _traffic(self, ev: TrafficReport, t_s: float) -> OwnTransponder | None:
        if self.origin is None or ev.id in self.own_ids:
            return None  # no frame yet to place it in; or the vehicle's own transponder
        s = self.settings
        own = self.ownship
        own_alt = self.origin[2] - (own.position_m[2] if own else 0.0)
        alt = ev.alt_m if ev.alt_m is not None else own_alt  # unknown altitude: assume ours
        pos = geodetic_to_ned(ev.lat_deg, ev.lon_deg, alt, self.origin)
        t_report = t_s - ev.age_s
        old = self.tracks.get(ev.id)
        vel = ev.velocity_m_s
        if vel is None:
            # No velocity reported: estimate it from the last two positions, else stationary.
            if old is not None and t_report - old.t_s > 0.2:
                vel = (pos - old.position_m) / (t_report - old.t_s)
            else:
                vel = np.zeros(3) if old is None else old.velocity_m_s
        vel = np.asarray(vel, dtype=float)
        ref = own.position_m if own is not None else np.zeros(3)  # home until the first fix
        rel = pos - ref
        rng = float(math.sqrt(rel @ rel))
        if own is not None:
            if rng > s.max_track_range_m:
                self.out_of_range += 1
                self._drop(ev.id)
                return None
            notice = self._own_transponder(ev, rel, vel - own.velocity_m_s, t_s)
            if notice is not None or ev.id in self._own_since:
                return notice
        self._version += 1
        self.tracks[ev.id] = TrackEntry(
            ev.id,
            ev.source,
            ev.number,
            pos,
            vel,
            t_report,
            ev.alt_m is not None,
            (old.reports + 1) if old else 1,
            ev.callsign,
            self._version,
        )
        heapq.heappush(self._far, (-rng, self._version, ev.id))
        self._remember(ev.id)
        if len(self.tracks) > s.max_tracks:
            self._evict()
        elif len(self._far) > 4 * s.max_tracks + 64:
            self._rebuild_heap()
        return None

    def _own_transponder(
        self, ev: TrafficReport, rel: NDArray, rel_vel: NDArray, t_s: float
    ) -> OwnTransponder | None:
        """Hold back a report that coincides with the ownship and moves with it; after
        ``own_transponder_confirm_s`` of that it is the vehicle's own transponder."""
        s = self.settings
        if not s.detect_own_transponder or ev.source is not TrackSource.ADSB:
            return None
        near = (
            math.hypot(rel[0], rel[1]) < s.own_transponder_distance_m
            and abs(rel[2]) < s.own_transponder_distance_m
            and float(math.sqrt(rel_vel @ rel_vel)) < s.own_transponder_speed_m_s
        )
        if not near:
            self._own_since.pop(ev.id, None)
            return None
        since = self._own_since.setdefault(ev.id, t_s)
        self._drop(ev.id)
        if t_s - since < s.own_transponder_confirm_s:
            return None
        del self._own_since[ev.id]
        self.own_ids.add(ev.id)
        return OwnTransponder(ev.id, ev.number)

    def _remember(self, track_id: str) -> None:
        if track_id in self.seen_ids:
            return
        self.seen_count += 1
        self.seen_ids[track_id] = None
        if len(self.seen_ids) > self.settings.seen_ids_max:
            self.seen_ids.popitem(last=False)

    def _drop(self, track_id: str) -> None:
        self.tracks.pop(track_id, None)  # its heap entries go stale and are skipped

    def _evict(self) -> None:
        while len(self.tracks) > self.settings.max_tracks and self._far:
            _, version, tid = heapq.heappop(self._far)
            entry = self.tracks.get(tid)
            if entry is not None and entry.version == version:
                del self.tracks[tid]
                self.evicted += 1

    def _rebuild_heap(self) -> None:
        ref = self.ownship.position_m if self.ownship is not None else np.zeros(3)
        self._far = [
            (-float(np.linalg.norm(e.position_m - ref)), e.version, e.id)
            for e in self.tracks.values()
        ]
        heapq.heapify(self._far)

    # ----- the scene -----------------------------------------------------------------------
    def scene(
        self,
        t_s: float,
        setpoint_gap_s: float = math.inf,
        failsafe_gap_s: float | None = None,
        rebooted_s: float | None = None,
    ) -> Scene:
        """The world predicted to vehicle time ``t_s``; tracks too old are dropped first."""
        s = self.settings
        for tid in [k for k, tr in self.tracks.items() if t_s - tr.t_s > s.track_timeout_s]:
            del self.tracks[tid]
        entries = list(self.tracks.values())
        k = len(entries)
        pos = np.empty((k, 3))
        vel = np.empty((k, 3))
        for i, e in enumerate(entries):
            pos[i] = e.position_m + e.velocity_m_s * max(t_s - e.t_s, 0.0)
            vel[i] = e.velocity_m_s
        hb = self.heartbeat
        hb_ok = (
            hb is not None
            and self.heartbeat_t_s is not None
            and t_s - self.heartbeat_t_s <= s.heartbeat_timeout_s
        )
        own = self.ownship
        if own is not None and own.yaw_rad is None and self.yaw_rad is not None:
            own = Ownship(own.t_s, own.position_m, own.velocity_m_s, self.yaw_rad)
        status = VehicleStatus(
            armed=bool(hb and hb.armed),
            landed=self.landed,
            mode=hb.mode if hb else "",
            companion_mode=bool(hb and self.companion_mode_of(hb.mode)),
            heartbeat_ok=hb_ok,
            setpoint_gap_s=setpoint_gap_s,
            failsafe_gap_s=failsafe_gap_s,
            companion_mode_s=self.companion_mode_t_s,
            rebooted_s=rebooted_s,
        )
        return Scene(
            t_s=t_s,
            ownship=own,
            vehicle=status,
            ids=tuple(e.id for e in entries),
            position_m=pos,
            velocity_m_s=vel,
            radius_m=np.full(k, s.ownship_radius_m + s.intruder_radius_m),
            sources=tuple(e.source for e in entries),
            numbers=tuple(e.number for e in entries),
        )
