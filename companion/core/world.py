"""The world as the avoider sees it: the ownship and a bounded track table in a local NED frame.

The frame's origin is the vehicle's home (HOME_POSITION) or, until that arrives, the first
ownship fix; it is fixed from then on. Tracks are predicted at constant velocity to the
decision time, dropped after ``track_timeout_s`` without a report, and the table holds at most
``max_tracks``: beyond that the farthest track is evicted (and counted).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from companion.core.avoider import Ownship, Snapshot, Track, VehicleStatus
from companion.core.ingest import (
    AttitudeFix,
    Heartbeat,
    HomePosition,
    LandedState,
    OwnshipFix,
    TrafficReport,
)
from guidance.frames import geodetic_to_ned


@dataclass
class TrackEntry:
    id: str
    source: str
    position_m: NDArray[np.float64]
    velocity_m_s: NDArray[np.float64]
    t_s: float
    altitude_known: bool
    reports: int = 1
    callsign: str = ""


class World:
    def __init__(
        self,
        intruder_radius_m: float = 10.0,
        track_timeout_s: float = 5.0,
        max_tracks: int = 100,
        max_track_range_m: float = 20_000.0,
        companion_mode_of=None,
    ) -> None:
        self.intruder_radius_m = intruder_radius_m
        self.track_timeout_s = track_timeout_s
        self.max_tracks = max_tracks
        self.max_track_range_m = max_track_range_m
        self.companion_mode_of = companion_mode_of or (lambda mode: mode in ("OFFBOARD", "GUIDED"))
        self.origin: tuple[float, float, float] | None = None
        self.ownship: Ownship | None = None
        self.yaw_rad: float | None = None
        self.heartbeat: Heartbeat | None = None
        self.heartbeat_t_s: float | None = None
        self.landed = False
        self.tracks: dict[str, TrackEntry] = {}
        self.seen_ids: set[str] = set()
        self.evicted = 0
        self.out_of_range = 0

    def update(self, event, t_s: float) -> None:
        """Apply one ingest event received at vehicle time ``t_s``."""
        if isinstance(event, OwnshipFix):
            if self.origin is None:
                self.origin = (event.lat_deg, event.lon_deg, event.alt_m)
            pos = geodetic_to_ned(event.lat_deg, event.lon_deg, event.alt_m, self.origin)
            self.ownship = Ownship(event.t_s, pos, event.velocity_m_s, self.yaw_rad)
        elif isinstance(event, AttitudeFix):
            self.yaw_rad = event.yaw_rad
        elif isinstance(event, Heartbeat):
            self.heartbeat = event
            self.heartbeat_t_s = t_s
        elif isinstance(event, LandedState):
            self.landed = event.landed
        elif isinstance(event, HomePosition):
            if self.origin is None:
                self.origin = (event.lat_deg, event.lon_deg, event.alt_m)
        elif isinstance(event, TrafficReport):
            self._traffic(event, t_s)

    def _traffic(self, ev: TrafficReport, t_s: float) -> None:
        if self.origin is None:
            return  # no frame yet: nothing to place it in
        own_alt = self.origin[2] - (self.ownship.position_m[2] if self.ownship else 0.0)
        alt = ev.alt_m if ev.alt_m is not None else own_alt  # unknown altitude: assume ours
        pos = geodetic_to_ned(ev.lat_deg, ev.lon_deg, alt, self.origin)
        if self.ownship is not None:
            rng = float(np.linalg.norm(pos - self.ownship.position_m))
            if rng > self.max_track_range_m:
                self.out_of_range += 1
                self.tracks.pop(ev.id, None)
                return
        t_report = t_s - ev.age_s
        old = self.tracks.get(ev.id)
        vel = ev.velocity_m_s
        if vel is None:
            # No velocity reported: estimate it from the last two positions, else stationary.
            if old is not None and t_report - old.t_s > 0.2:
                vel = (pos - old.position_m) / (t_report - old.t_s)
            else:
                vel = np.zeros(3) if old is None else old.velocity_m_s
        self.tracks[ev.id] = TrackEntry(
            ev.id,
            ev.source,
            pos,
            np.asarray(vel, dtype=float),
            t_report,
            ev.alt_m is not None,
            (old.reports + 1) if old else 1,
            ev.callsign,
        )
        self.seen_ids.add(ev.id)
        if len(self.tracks) > self.max_tracks:
            self._evict()

    def _evict(self) -> None:
        ref = self.ownship.position_m if self.ownship is not None else np.zeros(3)
        while len(self.tracks) > self.max_tracks:
            far = max(
                self.tracks.values(), key=lambda tr: float(np.linalg.norm(tr.position_m - ref))
            )
            del self.tracks[far.id]
            self.evicted += 1

    def snapshot(self, t_s: float, heartbeat_timeout_s: float) -> Snapshot:
        """The world predicted to vehicle time ``t_s``."""
        for tid in [k for k, tr in self.tracks.items() if t_s - tr.t_s > self.track_timeout_s]:
            del self.tracks[tid]
        tracks = tuple(
            Track(
                tr.id,
                tr.position_m + tr.velocity_m_s * max(t_s - tr.t_s, 0.0),
                tr.velocity_m_s,
                self.intruder_radius_m,
                tr.source,
            )
            for tr in self.tracks.values()
        )
        hb = self.heartbeat
        hb_ok = (
            hb is not None
            and self.heartbeat_t_s is not None
            and (t_s - self.heartbeat_t_s <= heartbeat_timeout_s)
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
        )
        return Snapshot(t_s, own, status, tracks)
