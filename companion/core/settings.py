"""What the sans-I/O core decides with: plain values, SI units in every name.

The files that set them (the service configuration, scenarios, campaigns) are read and bounded
by ``companion.schema``, which maps each file onto these in one place; the defaults here are
the ones every file kind starts from.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from guidance.aim import ALERT_MARGIN_FRACTION, COURSE_MARGIN_FRACTION, RELEASE_MARGIN_FRACTION
from guidance.limits import VehicleLimits
from guidance.synthesis import SynthesisConfig
from guidance.track_filter import EXACT, TrackFilterSettings


class Logic(StrEnum):
    """The guidance flown once the vehicle is taken. Only ``angleshift`` is for flight; the
    others fly the same sequencing (alert, take-over, hand-back) with the logics it is compared
    against in ``angleshift evaluate``."""

    ANGLESHIFT = "angleshift"
    """Eq 13 with synthesised parameters (or fixed ones), every threat's cone, shaped commands."""
    PAPER = "paper"
    """Eq 13 with the paper's rules (N = 4, b1 from the eq 20 band), the most urgent threat
    only, commands sent as the law gives them (the paper's "offered wholly")."""
    PLAIN_PN = "plain_pn"
    """Proportional navigation toward the same B without eq 13's decaying term."""
    GREEDY_VO = "greedy_vo"
    """Turn at the load-factor limit onto the nearest edge of the most urgent threat's cone,
    recomputed every tick."""


@dataclass(frozen=True)
class AvoiderConfig:
    """Everything the avoider decides with. Units in the names."""

    limits: VehicleLimits = field(default_factory=VehicleLimits)
    separation_margin_m: float = 10.0
    alert_horizon_s: float = 30.0
    alert_confirm_s: float = 0.5
    alert_confirm_cpa_fraction: float = 0.1
    """A threat is confirmed after ``alert_confirm_s``, or after this fraction of its time to
    closest approach if that is shorter (``companion.core.threats.confirm_after_s``)."""
    clear_hysteresis_s: float = 2.0
    replan_velocity_tolerance_m_s: float = 1.5
    turn_continues_s: float = 5.0
    """A plan is kept, or the course flown held, through the binding track's manoeuvre only if
    it also clears the track turning on at the rate it has turned since the plan took its
    velocity, for this long (``companion.core.planning.turn_continued_enters``); 0: the
    track's straight path only."""
    tracks: TrackFilterSettings = EXACT
    """What the receiver assumes of the tracks' reports (``guidance.track_filter``): the
    simulator's receiver filters with it, and widens each protected radius by it."""
    allow_vertical: bool = False
    allow_speed_change: bool = True
    """Also resolve by a change of speed on the course flown (the heading kept) where that
    needs a smaller change of the ownship's velocity than the turn onto the same tangent
    (a multirotor; never a fixed-wing, whose autopilot keeps its airspeed)."""
    tie_side: int = 1
    velocity_time_constant_s: float = 0.3
    """The autopilot's velocity response: a setpoint never implies more than the load factor
    through it."""
    state_timeout_s: float = 0.5
    takeover_timeout_s: float = 3.0
    takeover_retry_s: float = 1.0
    """After a refused take-over, wait this long before trying again (the threat permitting)."""
    error_retry_s: float = 1.0
    """After an internal error stopped the commanding, wait this long before planning again."""
    recover_load_fraction: float = 0.5
    """Turning back toward the course is flown at this fraction of the load-factor limit."""
    min_altitude_agl_m: float = 5.0
    """No command takes the vehicle below this height above home while the companion has it."""
    altitude_band_m: float = 10.0
    """Nor further than this above or below the altitudes of the avoidance: the height it was
    taken at and, when the mission is known, its next item's."""
    replan_min_interval_s: float = 1.0
    urgent_replan_s: float = 3.0
    """A threat on the velocity flown from a track first heard since the plan in force was made
    (or last tried again), its closest approach nearer than this, may be planned for before
    ``replan_min_interval_s`` is out, once an interval (``avoider._urgent``): a track first
    reported 2.5 s before its closest approach was passed 1.6 m inside while its re-plan
    waited 0.4 s for the interval. 0: every re-plan waits the interval."""
    lost_track_growth_m_s: float = 1.0
    """A track lost from the scene (its reports stopped) while the companion has the vehicle
    (or is stopped in the encounter) is still avoided, flown on from where it was last seen
    for ``alert_horizon_s``, its protected radius grown by this much for every second
    unheard, m/s."""
    follow_tolerance_m_s: float = 2.0
    """While avoiding, the vehicle's velocity further than this from the command, beyond the
    lag its response explains (``max_normal_accel`` times ``velocity_time_constant_s``) ...
    (infinite: not watched; a fixed wing's turns are watched by the airframe guard)"""
    follow_timeout_s: float = 2.0
    """... for longer than this: the plan is made again from the flown state."""
    retake_after_pilot_override: bool = False
    excluded_modes: tuple[str, ...] = ("LAND", "TAKEOFF", "RTL", "QLAND", "AUTOLAND")
    resume: bool = True
    early_hand_back: bool = True
    """Hand back before the aim point once every threat has been gone ``clear_hysteresis_s`` and
    the course back is clear (a far aim point otherwise keeps the vehicle long after the
    encounter is over)."""
    fixed_nav_gain: float | None = None
    fixed_b1_per_s: float | None = None
    fixed_side: int | None = None
    synthesis: SynthesisConfig = field(default_factory=SynthesisConfig)
    logic: Logic = Logic.ANGLESHIFT
    airframe_fallback_mode: str = ""
    """The mode asked for when the airframe guard stops the commanding; "": the mode the
    vehicle was taken from."""

    @property
    def shapes_commands(self) -> bool:
        """Whether setpoints are shaped to the load-factor limit through the vehicle's
        response (the paper and plain PN send the law's velocity as it is)."""
        return self.logic in (Logic.ANGLESHIFT, Logic.GREEDY_VO)

    @property
    def alert_radius_extra_m(self) -> float:
        """Added to a pair's protected radius to give its alert radius, m."""
        return ALERT_MARGIN_FRACTION * self.separation_margin_m

    @property
    def course_radius_extra_m(self) -> float:
        """Added to the protected radius of a track other than a plan's binding one that the
        plan's course must keep it outside of, at least, m."""
        return COURSE_MARGIN_FRACTION * self.separation_margin_m

    @property
    def release_radius_extra_m(self) -> float:
        """Added to a pair's protected radius to give its release radius, m."""
        return RELEASE_MARGIN_FRACTION * self.separation_margin_m
