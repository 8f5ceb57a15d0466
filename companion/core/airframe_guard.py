"""The airframe guard: while the service commands a fixed-wing, what the vehicle shows is
checked against the airframe's limits, and a sustained violation is named.

A pure monitor: ``observe(state, sample, settings) -> (violation | None, state)``, fed one
``Sample`` per ownship state while the service has the vehicle. It watches

* the **airspeed** (VFR_HUD.airspeed): below ``min_airspeed_m_s`` (the stall margin's floor)
  or above ``max_airspeed_m_s``;
* the **altitude**: further than ``max_altitude_error_m`` from the altitude the service holds;
* the **bank** (ATTITUDE.roll): beyond ``max_bank_rad`` plus ``bank_tolerance_rad``;
* the **turn followed**: asked to turn at ``follow_min_rate_rad_s`` or more, the course turns
  less than ``follow_fraction`` of that rate, or the other way;

each for ``confirm_s`` (the turn for ``follow_timeout_s``, longer than the autopilot's roll-in)
before it counts, so that a gust or a roll-in is not a violation. The avoider's table decides
what a violation does (rule ``airframe_limit``: stop commanding, the autopilot's safe mode).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum


class Limit(StrEnum):
    AIRSPEED_LOW = "airspeed_low"
    AIRSPEED_HIGH = "airspeed_high"
    ALTITUDE = "altitude"
    BANK = "bank"
    NOT_FOLLOWING = "not_following"


@dataclass(frozen=True)
class Violation:
    """A limit the vehicle has broken for long enough: the value shown and the bound (SI: m/s,
    m, rad, rad/s), since when (vehicle s)."""

    limit: Limit
    value: float
    bound: float
    since_s: float

    def text(self) -> str:
        """The violation in a few words, for the GCS and the log."""
        if self.limit is Limit.AIRSPEED_LOW:
            return f"airspeed {self.value:.1f} m/s below {self.bound:.1f}"
        if self.limit is Limit.AIRSPEED_HIGH:
            return f"airspeed {self.value:.1f} m/s above {self.bound:.1f}"
        if self.limit is Limit.ALTITUDE:
            return f"altitude {self.value:+.0f} m off, band {self.bound:.0f} m"
        if self.limit is Limit.BANK:
            return f"bank {math.degrees(self.value):.0f} deg beyond {math.degrees(self.bound):.0f}"
        return (
            f"turn not followed: {math.degrees(self.value):.1f} of "
            f"{math.degrees(self.bound):.1f} deg/s"
        )


@dataclass(frozen=True)
class GuardSettings:
    """The guard's limits, SI units."""

    min_airspeed_m_s: float
    max_airspeed_m_s: float
    max_bank_rad: float
    max_altitude_error_m: float = 25.0
    bank_tolerance_rad: float = math.radians(10.0)
    confirm_s: float = 1.0
    follow_timeout_s: float = 4.0
    follow_min_rate_rad_s: float = math.radians(2.0)
    follow_fraction: float = 0.25


@dataclass(frozen=True)
class Sample:
    """What the vehicle shows at vehicle time ``t_s``, and what the service asks of it."""

    t_s: float
    airspeed_m_s: float
    altitude_m: float
    """Up, in the same reference as ``altitude_target_m``."""
    altitude_target_m: float
    course_rad: float | None
    """Course over ground; None when the vehicle hardly moves over the ground."""
    roll_rad: float | None = None
    wanted_turn_rate_rad_s: float | None = None
    """The course rate the service's last command asks for, right positive."""


@dataclass(frozen=True)
class GuardState:
    """Since when each limit has been broken (vehicle s), and the last course seen."""

    onsets: tuple[tuple[Limit, float], ...] = ()
    last_t_s: float | None = None
    last_course_rad: float | None = None


def _broken(sample: Sample, turn_rate: float | None, s: GuardSettings):
    """(limit, value, bound) of every limit this sample breaks."""
    out = []
    if sample.airspeed_m_s < s.min_airspeed_m_s:
        out.append((Limit.AIRSPEED_LOW, sample.airspeed_m_s, s.min_airspeed_m_s))
    if sample.airspeed_m_s > s.max_airspeed_m_s:
        out.append((Limit.AIRSPEED_HIGH, sample.airspeed_m_s, s.max_airspeed_m_s))
    off = sample.altitude_m - sample.altitude_target_m
    if abs(off) > s.max_altitude_error_m:
        out.append((Limit.ALTITUDE, off, s.max_altitude_error_m))
    bank_limit = s.max_bank_rad + s.bank_tolerance_rad
    if sample.roll_rad is not None and abs(sample.roll_rad) > bank_limit:
        out.append((Limit.BANK, abs(sample.roll_rad), bank_limit))
    wanted = sample.wanted_turn_rate_rad_s
    if wanted is not None and turn_rate is not None and abs(wanted) >= s.follow_min_rate_rad_s:
        toward = turn_rate * math.copysign(1.0, wanted)
        if toward < s.follow_fraction * abs(wanted):
            out.append((Limit.NOT_FOLLOWING, toward, abs(wanted)))
    return out


def observe(
    state: GuardState, sample: Sample, settings: GuardSettings
) -> tuple[Violation | None, GuardState]:
    """The first limit broken for long enough as of ``sample`` (None: none), and the state
    to give the next sample."""
    turn_rate = None
    if (
        sample.course_rad is not None
        and state.last_course_rad is not None
        and state.last_t_s is not None
        and sample.t_s - state.last_t_s > 1e-3
    ):
        change = (sample.course_rad - state.last_course_rad + math.pi) % (2 * math.pi) - math.pi
        turn_rate = change / (sample.t_s - state.last_t_s)
    was = dict(state.onsets)
    onsets: list[tuple[Limit, float]] = []
    found = None
    for limit, value, bound in _broken(sample, turn_rate, settings):
        since = was.get(limit, sample.t_s)
        onsets.append((limit, since))
        wait = settings.follow_timeout_s if limit is Limit.NOT_FOLLOWING else settings.confirm_s
        if found is None and sample.t_s - since >= wait - 1e-9:
            found = Violation(limit, value, bound, since)
    if sample.course_rad is None:
        # No course to difference: a turn-rate check already under way is neither confirmed
        # nor cleared by this sample.
        onsets += [(k, t) for k, t in state.onsets if k is Limit.NOT_FOLLOWING]
    new = GuardState(tuple(onsets), sample.t_s, sample.course_rad)
    return found, new
