"""Encounter scenarios: the values a simulation is flown with.

An ownship and its intruders in a local NED frame: metres, m/s, radians, seconds. The files
that describe them (scenario and campaign files) are read and bounded by ``companion.schema``;
the paper's cases are built in ``guidance.paper``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from guidance.limits import VehicleLimits
from guidance.synthesis import SynthesisConfig
from guidance.track_filter import EXACT, TrackFilterSettings


@dataclass(frozen=True)
class Manoeuvre:
    """A scripted change of an intruder's velocity over [start_s, start_s + duration_s)."""

    start_s: float
    duration_s: float
    turn_rate_rad_s: float = 0.0
    """Heading rate, positive clockwise seen from above (a right turn)."""
    climb_rate_m_s: float | None = None
    """Vertical speed while manoeuvring, positive up; None keeps it."""
    accel_m_s2: float = 0.0
    """Along-track acceleration while manoeuvring (the horizontal speed changes), m/s^2."""
    speed_band_m_s: tuple[float, float] = (0.0, math.inf)
    """The horizontal speed an acceleration stops at, m/s."""


@dataclass(frozen=True)
class Body:
    """A body's initial state (NED m, m/s) and protected radius (m)."""

    id: str
    position_m: NDArray[np.float64]
    velocity_m_s: NDArray[np.float64]
    radius_m: float
    manoeuvres: tuple[Manoeuvre, ...] = ()
    equipped: bool = False
    """An intruder that runs the avoidance itself (a campaign's ``equipped_share``): the
    simulator flies it by its own controller, not by a script."""


@dataclass(frozen=True)
class AvoidanceSettings:
    """How the simulated ownship avoids: a file's ``avoidance:`` section (the same keys and
    defaults as the service's) and a scenario's ``law:`` section (the law flown as given)."""

    separation_margin_m: float = 10.0
    """Added to the protected radius for the circle whose tangent is flown."""
    alert_horizon_s: float = 30.0
    """Conflicts further ahead in time than this are not yet threats."""
    alert_confirm_s: float = 0.5
    """A threat must last this long before the vehicle is taken."""
    alert_confirm_cpa_fraction: float = 0.1
    """... or this fraction of its time to closest approach, if that is shorter."""
    clear_hysteresis_s: float = 2.0
    """A threat must be gone this long before it is released."""
    replan_velocity_tolerance_m_s: float = 1.5
    """An intruder changing its velocity by more is planned for again."""
    turn_continues_s: float = 5.0
    """A plan is kept through a turning intruder's manoeuvre only if it clears it turning on
    this long, s."""
    urgent_replan_s: float = 3.0
    """A threat first heard since the plan was made, nearer its closest approach than this,
    may be planned for before the re-plan interval is out, s (0: never)."""
    lost_track_growth_m_s: float = 1.0
    """A track lost while avoided is avoided on, its protected radius growing this fast, m/s."""
    tracks: TrackFilterSettings = EXACT
    """What the receiver assumes of the tracks' reports: their filter and the widening of
    their protected radii (``guidance.track_filter``; default: exact)."""
    allow_vertical: bool = False
    """Also consider the vertical-plane tangent and take it when it needs the smaller shift."""
    allow_speed_change: bool = True
    """Also offer a change of speed on the course flown (a multirotor; never a fixed-wing)."""
    tie_side: int = 1
    """Side taken when both tangents need the same shift: +1 right (rules of the air), -1 left."""
    recover_load_fraction: float = 0.5
    """Turning back toward the course uses this share of the load-factor limit."""
    min_altitude_agl_m: float = 5.0
    """No command takes the vehicle below this height above the ground (z = 0), m."""
    altitude_band_m: float = 10.0
    """Nor further than this from the altitudes of the avoidance, m."""
    fixed_nav_gain: float | None = None
    """With fixed_b1_per_s: fly these parameters as given (the paper's cases) instead of
    synthesising them."""
    fixed_b1_per_s: float | None = None
    fixed_side: int | None = None
    """Force this side (the paper's cases), or None for the minimum shift."""
    resume: bool = True
    """Return to the cruise velocity once clear; the paper's cases end on the tangent."""
    early_hand_back: bool = True
    """Return before the aim point once no track threatens and the course back is clear."""
    synthesis: SynthesisConfig = field(default_factory=SynthesisConfig)


@dataclass(frozen=True)
class Scenario:
    """One encounter to fly."""

    name: str
    duration_s: float
    step_s: float
    ownship: Body
    intruders: tuple[Body, ...]
    limits: VehicleLimits
    avoidance: AvoidanceSettings
    velocity_time_constant_s: float = 0.0
    """The ownship's first-order velocity response (0: dead-beat, the paper's ideal tracking)."""

    @property
    def protected_radius_m(self) -> NDArray[np.float64]:
        """Combined protected radius of the ownship with each intruder, m."""
        return np.array([self.ownship.radius_m + b.radius_m for b in self.intruders])
