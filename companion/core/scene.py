"""The world at one vehicle time, as every decision sees it: one immutable ``Scene`` per tick.

The scene holds the ownship, the vehicle's status and the tracks as arrays (a leading track
axis K), with each pair's combined protected radius and the closest approach on the current
velocity computed once, so that the avoider and the guidance maths it calls never rebuild them.
Positions are local NED metres, velocities NED m/s, times the companion's continuous vehicle
time in seconds (``companion.core.clock``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from companion.core.airframe_guard import Violation
from guidance.cone import ClosestApproach, closest_of_states


class TrackSource(StrEnum):
    """Where a track comes from (the COLLISION message reports it)."""

    ADSB = "adsb"
    """ADSB_VEHICLE: the id is the 24-bit ICAO address in hex."""
    MAVLINK = "mavlink"
    """Another MAVLink system's GLOBAL_POSITION_INT: the id is ``MAV<system id>``."""
    SIMULATED = "simulated"
    """A body of a simulated encounter."""
    REMOTE_ID = "remote_id"
    """OPEN_DRONE_ID_LOCATION of another drone: the id is ``RID-`` and its UAS id or MAC."""
    UTM = "utm"
    """UTM_GLOBAL_POSITION: the id is ``UTM-`` and its UAS id."""
    OBSTACLE = "obstacle"
    """A return of a proximity sensor (OBSTACLE_DISTANCE, OBSTACLE_DISTANCE_3D), static: the id
    is ``OBS-<sensor component>-<sector>``."""


_ORIGIN = np.zeros(3)
"""A scene without an ownship is seen from the frame's origin, at rest."""


@dataclass(frozen=True)
class Ownship:
    """Ownship state at vehicle time ``t_s``: NED m, m/s, yaw rad (None: unknown), and the
    height above home the autopilot reports, m (None: unknown)."""

    t_s: float
    position_m: NDArray[np.float64]
    velocity_m_s: NDArray[np.float64]
    yaw_rad: float | None = None
    height_m: float | None = None
    """Height above home, m (None: not reported)."""
    roll_rad: float | None = None
    airspeed_m_s: float | None = None
    """The autopilot's airspeed (VFR_HUD), m/s; None: not reported (recently)."""


@dataclass(frozen=True)
class Track:
    """One track predicted to the scene's time: NED m, m/s, its own protected radius m."""

    id: str
    position_m: NDArray[np.float64]
    velocity_m_s: NDArray[np.float64]
    radius_m: float
    source: TrackSource = TrackSource.ADSB
    number: int = 0
    """The number the id encodes (ICAO address, system id), for the COLLISION message."""


@dataclass(frozen=True)
class VehicleStatus:
    """What the autopilot says of itself, and how the companion's own stream stands."""

    armed: bool = True
    landed: bool = False
    mode: str = ""
    companion_mode: bool = False
    """The vehicle shows the companion's own mode (PX4 OFFBOARD, ArduPilot GUIDED)."""
    airframe: Violation | None = None
    """A limit the airframe guard saw the vehicle break while commanded (fixed-wings)."""
    heartbeat_ok: bool = True
    setpoint_gap_s: float = math.inf
    """The longest stretch, reaching past the last time the vehicle showed the companion's mode,
    in which it may have had no setpoint from the companion (none sent, or the link silent;
    ``companion.core.coverage``), vehicle s (inf: none sent)."""
    failsafe_gap_s: float | None = None
    """The setpoint gap after which this autopilot leaves the companion's mode by itself (PX4:
    COM_OF_LOSS_T); None when it never does (ArduPilot: a GUIDED timeout keeps the mode)."""
    mission_mode: str = ""
    """The flavour's mission mode (PX4 MISSION, ArduPilot AUTO)."""
    mission_course: NDArray[np.float64] | None = None
    """Unit vector (NED) toward the mission's next navigation item, if the mission is known."""
    mission_speed_m_s: float | None = None
    """The speed the mission flies its legs at, if the autopilot said (WPNAV_SPEED, ...)."""
    mission_height_m: float | None = None
    """The next navigation item's height above home, m, if the mission is known."""
    companion_mode_s: float | None = None
    """When a heartbeat last showed the companion's mode (None: never)."""
    other_mode_s: float | None = None
    """When a heartbeat last showed a mode other than the present one (None: never)."""
    rebooted_s: float | None = None
    """When the autopilot was last seen to restart (its boot clock went back), None: never."""


@dataclass(frozen=True)
class Scene:
    """The world at vehicle time ``t_s``. Track arrays share the leading axis K."""

    t_s: float
    ownship: Ownship | None
    vehicle: VehicleStatus
    ids: tuple[str, ...] = ()
    position_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    velocity_m_s: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    radius_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    """Combined protected radius of the ownship with each track, m."""
    uncertainty_m: NDArray[np.float64] | None = None
    """(K,) how far each track may be from where it is given, m: what its radius was widened
    by (``guidance.track_filter``). None: the tracks are exact."""
    acceleration_m_s2: NDArray[np.float64] | None = None
    """(K,) each track's horizontal acceleration as last measured, m/s^2 (0: flying straight;
    inf: not measured, its uncertainty stands for it): its alert margin grows with it
    (``companion.core.threats.alert_extra_m``). None: nothing measured, every track has the
    whole alert margin."""
    turn_rate_rad_s: NDArray[np.float64] | None = None
    """(K,) each track's turn rate as last measured, rad/s (> 0 clockwise seen from above; 0:
    flying straight or not measured, as a filtered track's is not): an escape and a change of
    speed are judged against the track turning on (``guidance.aim.escape_velocity``,
    ``companion.core.planning.speed_change_enters``). None: every track straight."""
    sources: tuple[TrackSource, ...] = ()
    numbers: tuple[int, ...] = ()
    origin: tuple[float, float, float] | None = None
    """The NED frame's origin: latitude deg, longitude deg, altitude m AMSL (None: no fix)."""

    @property
    def count(self) -> int:
        """How many tracks (K)."""
        return len(self.ids)

    @property
    def own(self) -> Ownship:
        """The ownship, for what needs one (planning, commands): a scene without one is a
        caller's error (the avoider stops on it before planning)."""
        if self.ownship is None:
            raise ValueError("the scene has no ownship state")
        return self.ownship

    def index(self, track_id: str) -> int | None:
        """The row of track ``track_id``, or None."""
        try:
            return self.ids.index(track_id)
        except ValueError:
            return None

    @cached_property
    def rel_position_m(self) -> NDArray[np.float64]:
        """(K, 3) each track seen from the ownship (track - ownship), NED m."""
        if self.ownship is None:
            return np.zeros((self.count, 3))
        return self.position_m - self.ownship.position_m

    def rel_velocity_m_s(self, own_velocity_m_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """(K, 3) the paper's relative velocity v_own - v_track for an ownship velocity, m/s."""
        return np.asarray(own_velocity_m_s, dtype=float) - self.velocity_m_s

    @cached_property
    def _approach(self) -> tuple[ClosestApproach, NDArray[np.float64]]:
        own = self.ownship
        if own is None:
            return closest_of_states(self.position_m, self.velocity_m_s, _ORIGIN, _ORIGIN)
        return closest_of_states(
            self.position_m, self.velocity_m_s, own.position_m, own.velocity_m_s
        )

    @property
    def closest(self) -> ClosestApproach:
        """Closest approach of each track on the ownship's current velocity."""
        return self._approach[0]

    @property
    def closing_product(self) -> NDArray[np.float64]:
        """(K,) rel_pos . rel_vel on the current velocity: > 0 closing, < 0 opening, m^2/s."""
        return self._approach[1]

    def with_rows(
        self,
        ids: Sequence[str],
        position_m: NDArray[np.float64],
        velocity_m_s: NDArray[np.float64],
        radius_m: NDArray[np.float64],
        uncertainty_m: NDArray[np.float64],
        sources: Sequence[TrackSource],
        numbers: Sequence[int],
    ) -> Scene:
        """This scene with more tracks after its own: ``ids`` at ``position_m`` (NED m, (J, 3))
        flying ``velocity_m_s`` (NED m/s), combined protected radius ``radius_m`` (m, (J,)),
        widened by ``uncertainty_m`` (m; the scene's own tracks, if they carry none, exact),
        their accelerations not measured (the whole alert margin), flying straight."""
        accel = self.acceleration_m_s2
        turn = self.turn_rate_rad_s
        # A scene of exact tracks (or of none) carries no uncertainty; tracks put back with
        # one (a filtered track lost while nothing else was heard) must keep theirs.
        own_uncertainty = self.uncertainty_m
        if own_uncertainty is None and np.any(np.asarray(uncertainty_m) > 0.0):
            own_uncertainty = np.zeros(self.count)
        return replace(
            self,
            ids=self.ids + tuple(ids),
            position_m=np.concatenate((self.position_m, position_m)),
            velocity_m_s=np.concatenate((self.velocity_m_s, velocity_m_s)),
            radius_m=np.concatenate((self.radius_m, radius_m)),
            uncertainty_m=(
                None
                if own_uncertainty is None
                else np.concatenate((own_uncertainty, uncertainty_m))
            ),
            acceleration_m_s2=(
                None if accel is None else np.concatenate((accel, np.full(len(ids), np.inf)))
            ),
            turn_rate_rad_s=None if turn is None else np.concatenate((turn, np.zeros(len(ids)))),
            sources=self.sources + tuple(sources),
            numbers=self.numbers + tuple(numbers),
        )

    @classmethod
    def of(
        cls,
        t_s: float,
        ownship: Ownship | None,
        vehicle: VehicleStatus,
        tracks: Sequence[Track] = (),
        ownship_radius_m: float = 0.0,
    ) -> Scene:
        """A scene from a list of tracks (tests, benchmarks, the simulator)."""
        k = len(tracks)
        return cls(
            t_s=t_s,
            ownship=ownship,
            vehicle=vehicle,
            ids=tuple(t.id for t in tracks),
            position_m=np.array([t.position_m for t in tracks], dtype=float).reshape(k, 3),
            velocity_m_s=np.array([t.velocity_m_s for t in tracks], dtype=float).reshape(k, 3),
            radius_m=np.array([ownship_radius_m + t.radius_m for t in tracks], dtype=float),
            sources=tuple(t.source for t in tracks),
            numbers=tuple(t.number for t in tracks),
        )
