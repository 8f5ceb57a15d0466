"""The world as the avoider sees it: the ownship and a bounded track table in a local NED frame.

The frame's origin is the vehicle's home (HOME_POSITION) or, until that arrives, the first
ownship fix; it is fixed from then on. Times are the continuous vehicle clock's. Each track is
the estimate of its reports (``guidance.track_filter``: taken as exact, or a Kalman filter when
the receiver's accuracy is set), predicted at constant velocity to the decision time, its
protected radius widened by its uncertainty then; a report dated before the one a track holds is
not fused. A track is dropped after ``track_timeout_s`` without a report. The table holds at
most ``max_tracks``: beyond that the farthest track (at its last report) goes, found in O(log n)
through a heap, and is counted. A track that sits on the ownship and moves with it for
``own_transponder_confirm_s`` is the vehicle's own transponder: it is never given to the
avoider, and the world says so once with its address; the same holds for a Remote ID track (the
vehicle's own broadcast heard by its own receiver).

Remote ID and UTM reports are tracks like ADS-B's, in the same table. Proximity-sensor returns
are static obstacle points (``companion.core.obstacles``) placed from where the vehicle was and
which way it faced at the scan's time (the latest ATTITUDE at or before it), expiring after
``obstacle_timeout_s``, at most ``max_obstacles``; the scene gives them to the avoider as tracks
with zero velocity and their own protected radius ``obstacle_radius_m``.
"""

from __future__ import annotations

import heapq
import math
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from companion.core.ingest import (
    AirspeedFix,
    AttitudeFix,
    Heartbeat,
    HomePosition,
    LandedState,
    OwnshipFix,
    TrafficReport,
)
from companion.core.obstacles import ObstacleMap
from companion.core.scene import Ownship, Scene, TrackSource, VehicleStatus
from companion.core.sources import ObstacleFrame, ObstaclePoint, ObstacleScan
from companion.core.track_rows import TrackRows
from guidance.frames import geodetic_to_ned
from guidance.track_filter import (
    EXACT,
    ReportAccuracy,
    TrackFilter,
    TrackFilterSettings,
    approach_widening_m,
    reported_velocity,
    widening_rows_m,
)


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
    obstacle_radius_m: float = 2.0
    """Protected radius given to each proximity-sensor return (a static point)."""
    obstacle_timeout_s: float = 5.0
    """A return not seen again for this long is dropped."""
    max_obstacles: int = 100
    """Beyond this many returns the farthest goes."""
    tracks: TrackFilterSettings = EXACT
    """Each track is the Kalman filter of its reports, its protected radius widened by its
    position's uncertainty (``guidance.track_filter``; default: reports taken as exact); the
    obstacles' are not (a proximity sensor's return)."""
    airspeed_timeout_s: float = 2.0
    """An airspeed (VFR_HUD) older than this is not given to the scene."""


OWN_DETECTED = (TrackSource.ADSB, TrackSource.REMOTE_ID)
"""Sources whose reports may be the vehicle's own transmitter heard by its own receiver."""
HISTORY_S = 2.0
"""How far back the vehicle's positions and attitudes are kept, to place a scan where and as
the vehicle was when it was taken ..."""
HISTORY_MAX = 256
"""... and at most this many of each (whatever their rate)."""


@dataclass
class TrackEntry:
    """A held track: its identity and its estimate (``guidance.track_filter``)."""

    id: str
    source: TrackSource
    number: int
    estimate: TrackFilter
    altitude_known: bool
    reports: int = 1
    callsign: str = ""
    version: int = 0

    @property
    def position_m(self) -> NDArray[np.float64]:
        """Where the track was at ``t_s``, NED m."""
        return self.estimate.position_m

    @property
    def velocity_m_s(self) -> NDArray[np.float64]:
        """Its velocity, NED m/s."""
        return self.estimate.velocity_m_s

    @property
    def t_s(self) -> float:
        """The vehicle time of the estimate: its last report's date, s."""
        return self.estimate.t_s


@dataclass(frozen=True)
class OwnTransponder:
    """A notice: track ``id`` is the vehicle's own transponder (``number`` its ICAO address),
    or its own Remote ID broadcast (source REMOTE_ID)."""

    id: str
    number: int
    source: TrackSource = TrackSource.ADSB


class World:
    """The ownship, the vehicle's status and the track table."""

    def __init__(
        self,
        settings: WorldSettings = WorldSettings(),
        companion_mode_of=None,
        flavour_of: Callable[[], str | None] | None = None,
    ) -> None:
        self.settings = settings
        self.flavour_of = flavour_of or (lambda: self.heartbeat.flavour if self.heartbeat else None)
        """The autopilot's flavour (px4, ardupilot), which decides what an unset scan frame
        means."""
        self.companion_mode_of = companion_mode_of or (lambda mode: mode in ("OFFBOARD", "GUIDED"))
        self.origin: tuple[float, float, float] | None = None
        self.home_alt_m: float | None = None
        """Home's altitude AMSL, m: what the heights and relative mission items are above."""
        self.ownship: Ownship | None = None
        self.yaw_rad: float | None = None
        self.roll_rad: float | None = None
        self.airspeed_m_s: float | None = None
        self.airspeed_t_s = -math.inf
        self.heartbeat: Heartbeat | None = None
        self.heartbeat_t_s: float | None = None
        self.companion_mode_t_s: float | None = None
        """When a heartbeat last showed the companion's own mode."""
        self.other_mode_t_s: float | None = None
        """When a heartbeat last showed a mode other than the present one."""
        self.landed = False
        self.tracks: dict[str, TrackEntry] = {}
        self._rows = TrackRows()
        """The tracks' estimates as arrays, in the table's order (what a scene reads)."""
        self._far: list[tuple[float, int, str]] = []
        """Max-heap (by range at the last report) of (-range, version, id); stale entries are
        skipped when popped."""
        self._version = 0
        self.seen_ids: OrderedDict[str, None] = OrderedDict()
        self.seen_count = 0
        self.evicted = 0
        self.out_of_range = 0
        self.out_of_date = 0
        """Reports dated before the one their track holds (not fused)."""
        self.own_ids: set[str] = set()
        self._own_since: dict[str, float] = {}
        self.obstacles = ObstacleMap(settings.obstacle_timeout_s, settings.max_obstacles)
        self.unplaced_scans = 0
        """Scans that could not be placed (no position, or a body frame and no attitude)."""
        self._fixes: deque[tuple[float, NDArray, NDArray]] = deque(maxlen=HISTORY_MAX)
        self._attitudes: deque[tuple[float, float, float, float]] = deque(maxlen=HISTORY_MAX)

    # ----- events --------------------------------------------------------------------------
    def update(self, event, t_s: float) -> OwnTransponder | None:
        """Apply one ingest event received at vehicle time ``t_s``; a notice if one is due."""
        if isinstance(event, OwnshipFix):
            if self.origin is None:
                self.origin = (event.lat_deg, event.lon_deg, event.alt_m)
            pos = geodetic_to_ned(event.lat_deg, event.lon_deg, event.alt_m, self.origin)
            self.ownship = Ownship(t_s, pos, event.velocity_m_s, self.yaw_rad, event.height_m)
            if event.height_m is not None:
                self.home_alt_m = event.alt_m - event.height_m
            self._remember_state(self._fixes, (t_s, pos, event.velocity_m_s))
        elif isinstance(event, AttitudeFix):
            self.yaw_rad = event.yaw_rad
            att = (t_s, event.roll_rad, event.pitch_rad, event.yaw_rad)
            self._remember_state(self._attitudes, att)
            self.roll_rad = event.roll_rad
        elif isinstance(event, AirspeedFix):
            self.airspeed_m_s = event.airspeed_m_s
            self.airspeed_t_s = t_s
        elif isinstance(event, Heartbeat):
            if self.heartbeat is not None and event.mode != self.heartbeat.mode:
                self.other_mode_t_s = self.heartbeat_t_s
            self.heartbeat = event
            self.heartbeat_t_s = t_s
            if self.companion_mode_of(event.mode):
                self.companion_mode_t_s = t_s
        elif isinstance(event, LandedState):
            self.landed = event.landed
        elif isinstance(event, HomePosition):
            self.home_alt_m = event.alt_m
            if self.origin is None:
                self.origin = (event.lat_deg, event.lon_deg, event.alt_m)
        elif isinstance(event, TrafficReport):
            return self._traffic(event, t_s)
        elif isinstance(event, ObstacleScan | ObstaclePoint):
            self._obstacle(event, t_s)
        return None

    # ----- proximity sensors ---------------------------------------------------------------
    def _remember_state(self, history: deque, entry: tuple) -> None:
        if history and entry[0] < history[-1][0]:
            history.clear()  # time went back (a reboot re-anchored): the old ones are another's
        history.append(entry)
        while history and entry[0] - history[0][0] > HISTORY_S:
            history.popleft()

    @staticmethod
    def _at(history: deque, t_s: float) -> tuple | None:
        """The latest entry at or before ``t_s`` (else the oldest), None when empty."""
        for entry in reversed(history):
            if entry[0] <= t_s:
                return entry
        return history[0] if history else None

    def _obstacle(self, ev: ObstacleScan | ObstaclePoint, t_s: float) -> None:
        """Place a scan taken at vehicle time ``t_s``: from the vehicle's position then (its
        last fix moved on by its velocity) and the latest attitude at or before it."""
        fix = self._at(self._fixes, t_s)
        frame = ev.frame
        if frame is ObstacleFrame.UNSET:
            frame = ObstacleFrame.BODY if self.flavour_of() == "ardupilot" else ObstacleFrame.NORTH
        att = self._at(self._attitudes, t_s) if frame is ObstacleFrame.BODY else None
        if fix is None or (frame is ObstacleFrame.BODY and att is None):
            self.unplaced_scans += 1
            return
        t_fix, pos, vel = fix
        own = pos + vel * (t_s - t_fix)
        if isinstance(ev, ObstacleScan):
            # A scan is a horizontal slice: only the heading turns it.
            self.obstacles.add_scan(ev, t_s, own, att[3] if att is not None else 0.0)
        else:
            rot = _body_to_ned(*att[1:]) if att is not None else np.eye(3)
            self.obstacles.add_point(ev, t_s, own, rot)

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
        vel = reported_velocity(old.estimate if old else None, t_report, pos, ev.velocity_m_s)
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
        accuracy = _accuracy(ev)
        if old is not None and t_report >= old.t_s - s.track_timeout_s:
            if not old.estimate.update(t_report, pos, ev.velocity_m_s, accuracy):
                self.out_of_date += 1  # dated before the report the track holds
                return None
            estimate = old.estimate
        else:  # a new track (or one whose clock went back: a restarted transmitter)
            filtered = not s.tracks.exact or accuracy is not None
            estimate = TrackFilter(
                s.tracks, t_report, pos, ev.velocity_m_s if filtered else vel, accuracy
            )
        self._version += 1
        self.tracks[ev.id] = TrackEntry(
            ev.id,
            ev.source,
            ev.number,
            estimate,
            ev.alt_m is not None,
            (old.reports + 1) if old else 1,
            ev.callsign,
            self._version,
        )
        self._rows.put(ev.id, estimate, ev.source, ev.number)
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
        if not s.detect_own_transponder or ev.source not in OWN_DETECTED:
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
        return OwnTransponder(ev.id, ev.number, ev.source)

    def _remember(self, track_id: str) -> None:
        if track_id in self.seen_ids:
            return
        self.seen_count += 1
        self.seen_ids[track_id] = None
        if len(self.seen_ids) > self.settings.seen_ids_max:
            self.seen_ids.popitem(last=False)

    def _drop(self, track_id: str) -> None:
        if self.tracks.pop(track_id, None) is not None:  # its heap entries go stale
            self._rows.remove(track_id)

    def _evict(self) -> None:
        while len(self.tracks) > self.settings.max_tracks and self._far:
            _, version, tid = heapq.heappop(self._far)
            entry = self.tracks.get(tid)
            if entry is not None and entry.version == version:
                self._drop(tid)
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
        mission: dict | None = None,
        rebooted_s: float | None = None,
    ) -> Scene:
        """The world predicted to vehicle time ``t_s``; tracks too old are dropped first."""
        s = self.settings
        rows = self._rows
        for tid in rows.older_than(t_s, s.track_timeout_s):
            self._drop(tid)
        track_pos, track_vel, track_t = rows.rows()
        obstacles = self.obstacles.current(t_s)
        k = rows.n
        pos = np.empty((k + len(obstacles), 3))
        vel = np.zeros((k + len(obstacles), 3))
        widening = np.zeros(k)
        exact = rows.exact[:k]
        if k:
            # Each track predicted from its estimate to t_s, all rows at once.
            vel[:k] = track_vel
            age_s = t_s - track_t
            pos[:k] = track_pos + track_vel * np.maximum(age_s, 0.0)[:, None]
            filtered = ~exact
            if filtered.any():
                widening[filtered] = widening_rows_m(
                    rows.variance[:k][filtered],
                    rows.floor_m[:k][filtered],
                    age_s[filtered],
                    s.tracks,
                )
                if self.ownship is not None:
                    # And for its velocity's error until its closest approach.
                    widening[filtered] += approach_widening_m(
                        pos[:k][filtered],
                        track_vel[filtered],
                        self.ownship.position_m,
                        self.ownship.velocity_m_s,
                        s.tracks,
                    )
        if obstacles:
            pos[k:] = [o.position_m for o in obstacles]  # static: zero velocity
        hb = self.heartbeat
        hb_ok = (
            hb is not None
            and self.heartbeat_t_s is not None
            and t_s - self.heartbeat_t_s <= s.heartbeat_timeout_s
        )
        own = self.ownship
        if own is not None:
            fresh = t_s - self.airspeed_t_s <= s.airspeed_timeout_s
            own = Ownship(
                own.t_s,
                own.position_m,
                own.velocity_m_s,
                own.yaw_rad if own.yaw_rad is not None else self.yaw_rad,
                own.height_m,
                self.roll_rad,
                self.airspeed_m_s if fresh else None,
            )
        status = VehicleStatus(
            armed=bool(hb and hb.armed),
            landed=self.landed,
            mode=hb.mode if hb else "",
            companion_mode=bool(hb and self.companion_mode_of(hb.mode)),
            heartbeat_ok=hb_ok,
            setpoint_gap_s=setpoint_gap_s,
            failsafe_gap_s=failsafe_gap_s,
            **(mission or {}),
            companion_mode_s=self.companion_mode_t_s,
            other_mode_s=self.other_mode_t_s,
            rebooted_s=rebooted_s,
        )
        return Scene(
            t_s=t_s,
            ownship=own,
            vehicle=status,
            ids=tuple(rows.ids) + tuple(o.id for o in obstacles),
            position_m=pos,
            velocity_m_s=vel,
            radius_m=np.concatenate(
                [
                    s.ownship_radius_m + s.intruder_radius_m + widening,
                    np.full(len(obstacles), s.ownship_radius_m + s.obstacle_radius_m),
                ]
            ),
            uncertainty_m=(
                None if exact.all() else np.concatenate([widening, np.zeros(len(obstacles))])
            ),
            # An obstacle is a range sensor's reading, not a report: the whole alert margin.
            acceleration_m_s2=np.concatenate(
                [rows.acceleration_m_s2[:k], np.full(len(obstacles), math.inf)]
            ),
            turn_rate_rad_s=np.concatenate([rows.turn_rate_rad_s[:k], np.zeros(len(obstacles))]),
            sources=tuple(rows.sources) + (TrackSource.OBSTACLE,) * len(obstacles),
            numbers=tuple(rows.numbers) + tuple(o.number for o in obstacles),
            origin=self.origin,
        )


def _accuracy(ev: TrafficReport) -> ReportAccuracy | None:
    """What a report states of its own accuracy (Remote ID, UTM), None if nothing."""
    a = (ev.horizontal_accuracy_m, ev.vertical_accuracy_m, ev.speed_accuracy_m_s)
    return None if a == (None, None, None) else ReportAccuracy(*a)


def _body_to_ned(roll_rad: float, pitch_rad: float, yaw_rad: float) -> NDArray[np.float64]:
    """The rotation (3x3) of a body FRD vector into NED, for the vehicle's Euler angles (rad):
    yaw, then pitch, then roll (ATTITUDE's)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array(
        [
            [cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
            [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
            [-sp, sr * cp, cr * cp],
        ]
    )
