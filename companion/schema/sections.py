"""The sections several file kinds share, each key declared once with its unit, default and
range: ``limits:`` (what the airframe can fly) and ``avoidance:`` (how the companion avoids).

``avoidance:`` means the same, with the same defaults, in the service configuration, a scenario
and a campaign; its defaults are the core's own (``companion.core.settings.AvoiderConfig``,
``companion.core.world.WorldSettings``). ``limits:`` is declared once too, but where its keys
start from depends on the file: a scenario or a campaign starts from ``guidance``'s generic
limits (as the mock autopilot's own reading of a scenario does), the service from a small
multirotor's (:func:`limits_type` gives each its type).
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from pydantic import BeforeValidator
from pydantic_core import core_schema

from companion.core.settings import AvoiderConfig
from companion.core.world import WorldSettings
from companion.schema.errors import KeyProblem
from companion.schema.fields import SECTION, choice, flag, number
from guidance.limits import VehicleLimits

_GENERIC = VehicleLimits()
_CORE = AvoiderConfig()


def _null_as_empty(value: Any) -> Any:
    # `limits:` with nothing under it is YAML's null: the section with every default.
    return {} if value is None else value


NULL_IS_EMPTY = BeforeValidator(_null_as_empty)
"""Put beside a section's type: a section written with nothing under it takes its defaults."""


# ----- limits: -------------------------------------------------------------------------------


@dataclass(frozen=True)
class LimitsSection:
    """``limits:``, what the airframe can fly. NED: a climb is a negative z velocity."""

    __pydantic_config__ = SECTION

    max_load_factor_g: Annotated[
        float,
        number(0.05, 10.0, "g", "Acceleration normal to the velocity, gravity excluded."),
    ] = _GENERIC.max_load_factor_g
    max_speed_m_s: Annotated[
        float, number(0.1, 600.0, "m/s", "The fastest the vehicle is commanded to fly.")
    ] = _GENERIC.max_speed_m_s
    min_speed_m_s: Annotated[
        float,
        number(0.0, 600.0, "m/s", "A fixed-wing's minimum airspeed; 0 for a vehicle that hovers."),
    ] = _GENERIC.min_speed_m_s
    max_climb_rate_m_s: Annotated[
        float, number(0.1, 100.0, "m/s", "The fastest climb commanded.")
    ] = _GENERIC.max_climb_rate_m_s
    max_descent_rate_m_s: Annotated[
        float, number(0.1, 100.0, "m/s", "The fastest descent commanded.")
    ] = _GENERIC.max_descent_rate_m_s
    max_tangential_accel_m_s2: Annotated[
        float,
        number(0.1, 100.0, "m/s^2", "Acceleration along the velocity (speeding up, slowing down)."),
    ] = _GENERIC.max_tangential_accel_m_s2


def vehicle_limits(section: Any) -> VehicleLimits:
    """The ``guidance`` limits a validated ``limits:`` section describes."""
    if not section.min_speed_m_s < section.max_speed_m_s:
        raise KeyProblem(
            "min_speed_m_s",
            section.min_speed_m_s,
            f"must be below max_speed_m_s = {section.max_speed_m_s:g} (m/s)",
        )
    return VehicleLimits(**dataclasses.asdict(section))


class _IntoVehicleLimits:
    """pydantic: validate as the ``section`` class, give the ``VehicleLimits`` it describes."""

    def __init__(self, section: type) -> None:
        self.section = section

    def __get_pydantic_core_schema__(self, source: Any, handler: Any) -> core_schema.CoreSchema:
        inner = handler.generate_schema(self.section)
        return core_schema.no_info_before_validator_function(
            _null_as_empty, core_schema.no_info_after_validator_function(vehicle_limits, inner)
        )


def limits_type(name: str, defaults: VehicleLimits) -> Any:
    """The type of a ``limits:`` section whose keys start from ``defaults``: the declarations
    of :class:`LimitsSection` (units, ranges, meanings) with these defaults, validated into a
    ``VehicleLimits``. ``name`` names the section's schema (``ServiceLimits``)."""
    if defaults == _GENERIC:
        section: type = LimitsSection
    else:
        hints = typing.get_type_hints(LimitsSection, include_extras=True)
        section = dataclasses.make_dataclass(
            name,
            [
                (f.name, hints[f.name], dataclasses.field(default=getattr(defaults, f.name)))
                for f in dataclasses.fields(LimitsSection)
            ],
            frozen=True,
            namespace={"__pydantic_config__": SECTION, "__doc__": LimitsSection.__doc__},
        )
    return Annotated[VehicleLimits, _IntoVehicleLimits(section)]


Limits = limits_type("LimitsSection", _GENERIC)
"""A ``limits:`` section of a scenario or campaign, as a ``VehicleLimits``."""


# ----- avoidance: ----------------------------------------------------------------------------

TIE_SIDES = {"right": 1, "left": -1}
"""``tie_break`` as the avoider's ``tie_side``."""


POSITION_SIGMA_MAX_M = 1_000.0
"""The largest ``track_position_sigma_m``, m."""
VELOCITY_SIGMA_MAX_M_S = 100.0
"""The largest ``track_velocity_sigma_m_s``, m/s."""
PositionSigma = Annotated[
    float,
    number(
        0.0,
        POSITION_SIGMA_MAX_M,
        "m",
        "One standard deviation of a track's reported horizontal position (ADS-B NACp 10: "
        "4.1, NACp 9: 12.3): each track is then the Kalman filter of its reports; 0 with "
        "the velocity's: reports taken as exact. The service assumes NACp 10's unless told, "
        "a scenario 0, a campaign its sensor's errors.",
    ),
]
VelocitySigma = Annotated[
    float,
    number(
        0.0,
        VELOCITY_SIGMA_MAX_M_S,
        "m/s",
        "One standard deviation of a track's reported velocity (NACv 3: 0.4).",
    ),
]


@dataclass(frozen=True)
class AvoidanceSection:
    """``avoidance:``, how the companion avoids: the same keys and defaults in every file."""

    __pydantic_config__ = SECTION

    intruder_radius_m: Annotated[
        float,
        number(
            0.1,
            10_000.0,
            "m",
            "Protected radius given to each track (ADS-B carries none). A scenario or campaign "
            "gives each intruder its own radius instead.",
        ),
    ] = WorldSettings().intruder_radius_m
    separation_margin_m: Annotated[
        float,
        number(
            0.0,
            1_000.0,
            "m",
            "Added to the protected radius for the circle whose tangent is flown.",
        ),
    ] = _CORE.separation_margin_m
    alert_horizon_s: Annotated[
        float,
        number(
            1.0,
            600.0,
            "s",
            "A track that would come inside its alert radius later than this is not yet a threat.",
        ),
    ] = _CORE.alert_horizon_s
    alert_confirm_s: Annotated[
        float,
        number(0.0, 60.0, "s", "A threat must last this long before the vehicle is taken."),
    ] = _CORE.alert_confirm_s
    alert_confirm_cpa_fraction: Annotated[
        float,
        number(
            0.0,
            1.0,
            "",
            "... or this fraction of its time to closest approach, if that is shorter (a "
            "threat 2 s away is confirmed after 0.2 s at 0.1).",
        ),
    ] = _CORE.alert_confirm_cpa_fraction
    clear_hysteresis_s: Annotated[
        float,
        number(0.0, 60.0, "s", "A threat must be gone this long before it is released."),
    ] = _CORE.clear_hysteresis_s
    replan_velocity_tolerance_m_s: Annotated[
        float,
        number(0.1, 100.0, "m/s", "An intruder changing velocity by more is planned for again."),
    ] = _CORE.replan_velocity_tolerance_m_s
    turn_continues_s: Annotated[
        float,
        number(
            0.0,
            60.0,
            "s",
            "A plan is kept through an intruder's turn only if it also clears the intruder "
            "turning on this long at the rate it has turned (0: its straight path only).",
        ),
    ] = _CORE.turn_continues_s
    urgent_replan_s: Annotated[
        float,
        number(
            0.0,
            30.0,
            "s",
            "A threat on the velocity flown first heard since the plan in force was made, "
            "nearer its closest approach than this, may be planned for before the one-second "
            "re-plan interval is out, once an interval (0: it waits the interval).",
        ),
    ] = _CORE.urgent_replan_s
    lost_track_growth_m_s: Annotated[
        float,
        number(
            0.0,
            50.0,
            "m/s",
            "A track whose reports stop in an encounter is avoided on, flown on from where "
            "it was last seen, its protected radius growing this fast while unheard.",
        ),
    ] = _CORE.lost_track_growth_m_s
    track_position_sigma_m: PositionSigma = _CORE.tracks.position_sigma_m
    track_velocity_sigma_m_s: VelocitySigma = _CORE.tracks.velocity_sigma_m_s
    track_acceleration_sigma_m_s2: Annotated[
        float,
        number(
            0.01,
            50.0,
            "m/s^2",
            "The filter's allowance for an intruder's manoeuvres: one standard deviation of its "
            "unknown acceleration (larger follows a turn sooner, smooths the reports less).",
        ),
    ] = _CORE.tracks.acceleration_sigma_m_s2
    track_acceleration_max_m_s2: Annotated[
        float,
        number(
            0.0,
            50.0,
            "m/s^2",
            "The most an intruder accelerates (5: about half a g, a small multirotor's limit): "
            "while a filtered track goes unheard, its protected radius grows by half this "
            "times the time since its estimate, squared.",
        ),
    ] = _CORE.tracks.acceleration_max_m_s2
    track_time_sigma_s: Annotated[
        float,
        number(
            0.0,
            10.0,
            "s",
            "One standard deviation of a report's date (ADS-B's whole-second age: 0.29).",
        ),
    ] = _CORE.tracks.time_sigma_s
    uncertainty_sigmas: Annotated[
        float,
        number(
            0.0,
            6.0,
            "",
            "Each track's protected radius is widened by this many standard deviations of its "
            "position.",
        ),
    ] = _CORE.tracks.sigmas
    allow_vertical: Annotated[
        bool, flag("Also consider climbing or descending over or under a threat.")
    ] = _CORE.allow_vertical
    allow_speed_change: Annotated[
        bool,
        flag(
            "Also slow down (or speed up) on the course flown where that changes the velocity "
            "less than the turn onto the same tangent (multirotors; a fixed-wing never does)."
        ),
    ] = _CORE.allow_speed_change
    tie_break: Annotated[
        Literal["right", "left"],
        choice("Side taken when both tangents need the same shift (rules of the air: right)."),
    ] = "right" if _CORE.tie_side > 0 else "left"
    recover_load_fraction: Annotated[
        float,
        number(
            0.0,
            1.0,
            "",
            "Turning back toward the course uses this share of the load-factor limit.",
            above=True,
        ),
    ] = _CORE.recover_load_fraction
    min_altitude_agl_m: Annotated[
        float,
        number(
            0.0,
            1000.0,
            "m",
            "No command takes the vehicle below this height above home while the companion has it.",
        ),
    ] = _CORE.min_altitude_agl_m
    altitude_band_m: Annotated[
        float,
        number(
            1.0,
            1000.0,
            "m",
            "Nor further than this from the height it was taken at and the mission's next item's.",
        ),
    ] = _CORE.altitude_band_m
    early_hand_back: Annotated[
        bool,
        flag(
            "Hand back before the tangent point once no track has threatened for "
            "clear_hysteresis_s and the course back is clear.",
        ),
    ] = _CORE.early_hand_back
