"""Campaign files: every key declared once with its unit, default and range.

A campaign is an encounter model (``encounter:``: the ranges speeds, headings, climb rates and
the unequipped miss distances are drawn from; the simulator's ``step_s``, ``tail_s`` and the
vehicle's response), the shared ``limits:`` and ``avoidance:`` sections, ``metrics:`` (the
small-UAS collision volume, and which volume the risk ratio counts) and ``baselines:`` (the
settings of the logics compared against). :func:`parse_campaign` gives the validated
:class:`CampaignFile`; ``companion.evaluation`` builds its encounter model and campaign from it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BeforeValidator, Field, TypeAdapter, ValidationError

from companion.schema.errors import FileError, KeyProblem, one_line
from companion.schema.fields import SECTION, NameText, choice, label, number, whole
from companion.schema.scenario import MAX_STEPS
from companion.schema.sections import NULL_IS_EMPTY, AvoidanceSection, Limits
from guidance.limits import VehicleLimits


class CampaignError(FileError):
    """A campaign file that cannot be run, with the key at fault in its message."""


def _pair(value: Any) -> Any:
    # A constant is written as one number: the range [x, x].
    if isinstance(value, int | float) and not isinstance(value, bool):
        return [value, value]
    return value


def _ordered(pair: tuple[float, float]) -> tuple[float, float]:
    if pair[0] > pair[1]:
        raise KeyProblem("", pair, "must be [low, high]: low must not exceed high")
    return pair


def _range(low: float, high: float, unit: str, doc: str) -> Any:
    """A range drawn uniformly: [low, high], or one number for a constant, within bounds."""
    item = Annotated[float, number(low, high, unit, doc)]
    return Annotated[
        tuple[item, item],
        Field(
            description=doc,
            json_schema_extra={
                "allowed": f"a number or [low, high], each from {low:g} to {high:g} ({unit})",
                "unit": unit,
            },
        ),
        BeforeValidator(_pair),
        AfterValidator(_ordered),
    ]


IntruderCount = Annotated[
    tuple[
        Annotated[int, whole(1, 32, "Intruders in one encounter.")],
        Annotated[int, whole(1, 32, "Intruders in one encounter.")],
    ],
    Field(
        description="How many intruders an encounter has: a count, or [min, max] (drawn).",
        json_schema_extra={"allowed": "a count or [min, max], each a whole number from 1 to 32"},
    ),
    BeforeValidator(_pair),
    AfterValidator(_ordered),
]

Speeds = _range(0.0, 600.0, "m/s", "Speed.")
ClimbRates = _range(-100.0, 100.0, "m/s", "Climb rate, positive up.")
Headings = _range(-360.0, 360.0, "deg", "Heading, clockwise from north.")


@dataclass(frozen=True)
class EncounterSection:
    """``encounter:``, the ranges every encounter is drawn from."""

    __pydantic_config__ = SECTION

    intruders: IntruderCount = (1, 1)
    ownship_speed_m_s: Annotated[Speeds, Field(description="Ownship speed.")] = (5.0, 15.0)
    ownship_climb_rate_m_s: Annotated[ClimbRates, Field(description="Ownship climb rate.")] = (
        0.0,
        0.0,
    )
    ownship_heading_deg: Annotated[Headings, Field(description="Ownship heading.")] = (
        0.0,
        360.0,
    )
    intruder_speed_m_s: Annotated[Speeds, Field(description="Intruder speed.")] = (3.0, 20.0)
    intruder_climb_rate_m_s: Annotated[ClimbRates, Field(description="Intruder climb rate.")] = (
        -2.0,
        2.0,
    )
    relative_heading_deg: Annotated[
        Headings, Field(description="Intruder heading minus ownship heading.")
    ] = (-180.0, 180.0)
    horizontal_miss_m: _range(
        0.0, 100_000.0, "m", "Unequipped horizontal miss distance, unsigned (the side is drawn)."
    ) = (0.0, 40.0)
    vertical_miss_m: _range(
        -10_000.0,
        10_000.0,
        "m",
        "Unequipped intruder height above the ownship at horizontal closest approach.",
    ) = (-10.0, 10.0)
    time_to_cpa_s: _range(
        0.0, 3_600.0, "s", "Unequipped time to closest approach (start beyond the alert horizon)."
    ) = (30.0, 40.0)
    ownship_radius_m: Annotated[
        float, number(0.1, 10_000.0, "m", "The ownship's protected radius.")
    ] = 5.0
    intruder_radius_m: Annotated[
        float, number(0.1, 10_000.0, "m", "Each intruder's protected radius.")
    ] = 10.0
    altitude_m: Annotated[float, number(0.1, 20_000.0, "m", "The ownship's starting altitude.")] = (
        100.0
    )
    min_start_range_m: (
        Annotated[
            float,
            number(
                0.1,
                1_000_000.0,
                "m",
                "An intruder is drawn again if it would start closer; null: twice the "
                "protected radius.",
            ),
        ]
        | None
    ) = None
    equipped_share: Annotated[
        float,
        number(
            0.0,
            1.0,
            "",
            "The share of intruders that run the same avoidance (angleshift, with the "
            "campaign's avoidance and limits, seeing the others through the same sensor); "
            "they fly no random manoeuvres.",
        ),
    ] = 0.0


@dataclass(frozen=True)
class MetricsSection:
    """``metrics:``, the volumes the collision rates count."""

    __pydantic_config__ = SECTION

    small_uas_nmac_horizontal_m: Annotated[
        float, number(0.1, 10_000.0, "m", "The small-UAS collision volume's horizontal radius.")
    ] = 10.0
    small_uas_nmac_vertical_m: Annotated[
        float, number(0.1, 10_000.0, "m", "The small-UAS collision volume's half height.")
    ] = 5.0
    risk_ratio_volume: Annotated[
        Literal["standard", "small_uas"],
        choice("The NMAC volume the risk ratio counts: standard (500 ft / 100 ft) or small_uas."),
    ] = "standard"


@dataclass(frozen=True)
class BaselinesSection:
    """``baselines:``, how the logics compared against are set up."""

    __pydantic_config__ = SECTION

    separation_margin_m: Annotated[
        float,
        number(
            0.0,
            1_000.0,
            "m",
            "Margin of paper, plain_pn and greedy_vo (0: the protected circle itself, as the "
            "paper flies it).",
        ),
    ] = 0.0
    nav_gain: Annotated[
        float,
        number(2.0, 100.0, "", "N of paper and plain_pn, above 2 (section 3.1).", above=True),
    ] = 4.0
    fail_distance_xy_m: (
        Annotated[
            float,
            number(
                0.1,
                100_000.0,
                "m",
                "perpendicular's horizontal fail distance; null: the protected radius plus "
                "the avoidance margin.",
            ),
        ]
        | None
    ) = None
    fail_distance_z_m: (
        Annotated[
            float,
            number(
                0.1, 100_000.0, "m", "perpendicular's vertical fail distance; null: as horizontal."
            ),
        ]
        | None
    ) = None
    fail_time_s: (
        Annotated[
            float,
            number(0.1, 3_600.0, "s", "perpendicular's look-ahead; null: the alert horizon."),
        ]
        | None
    ) = None
    recovery_s: Annotated[
        float,
        number(0.0, 600.0, "s", "perpendicular resumes the mission after this long clear."),
    ] = 2.0


def _optional(low: float, high: float, unit: str, doc: str) -> Any:
    """A number in [low, high], or null (or absent): the preset's value."""
    return Annotated[float, number(low, high, unit, doc + " Null: the preset's.")] | None


@dataclass(frozen=True)
class SensorSection:
    """``sensor:``, how every logic sees the traffic (``guidance.sensing``): a preset, and any
    of its numbers set apart."""

    __pydantic_config__ = SECTION

    preset: Annotated[
        Literal["perfect", "nacp-11", "nacp-10", "nacp-9", "nacp-8"],
        choice(
            "perfect (the truth every step), or an ADS-B accuracy category at 1 Hz: nacp-11 "
            "(95 % within 3 m), nacp-10 (10 m), nacp-9 (30 m), nacp-8 (92.6 m)."
        ),
    ] = "perfect"
    update_rate_hz: _optional(0.01, 100.0, "Hz", "Reports a second of each track.") = None
    position_error_m: _optional(
        0.0, 10_000.0, "m", "Standard deviation of each horizontal axis' position error."
    ) = None
    vertical_error_m: _optional(
        0.0, 10_000.0, "m", "Standard deviation of the vertical position error."
    ) = None
    velocity_error_m_s: _optional(
        0.0, 100.0, "m/s", "Standard deviation of each horizontal axis' velocity error."
    ) = None
    error_correlation_s: _optional(
        0.0, 3_600.0, "s", "Correlation time of the errors (0: fresh each report)."
    ) = None
    latency_s: _optional(0.0, 60.0, "s", "Mean age of a report when it arrives.") = None
    latency_spread_s: _optional(0.0, 60.0, "s", "Half-width of the uniform spread of that age.") = (
        None
    )
    dropout_probability: _optional(0.0, 1.0, "", "Chance that a report begins a drop-out.") = None
    dropout_burst_s: _optional(
        0.0, 600.0, "s", "Mean length of a drop-out after the report that begins it."
    ) = None
    track_timeout_s: _optional(
        0.1, 600.0, "s", "A track not reported for this long is dropped."
    ) = None


@dataclass(frozen=True)
class ManoeuvresSection:
    """``intruder_manoeuvres:``, the turns, climbs and speed changes intruders fly during an
    encounter (none by default: straight lines)."""

    __pydantic_config__ = SECTION

    share: Annotated[
        float, number(0.0, 1.0, "", "The share of intruders that manoeuvre at all.")
    ] = 0.0
    per_minute: Annotated[
        float,
        number(0.0, 60.0, "1/min", "Mean manoeuvres a minute of a manoeuvring intruder."),
    ] = 2.0
    duration_s: _range(0.1, 600.0, "s", "How long one manoeuvre lasts.") = (3.0, 10.0)
    turn_rate_deg_s: _range(
        0.0, 90.0, "deg/s", "Turn rate of a manoeuvre, unsigned (the side is drawn)."
    ) = (5.0, 15.0)
    climb_rate_m_s: _range(
        -100.0, 100.0, "m/s", "Vertical speed while manoeuvring, positive up."
    ) = (0.0, 0.0)
    speed_change_m_s2: _range(
        -20.0, 20.0, "m/s^2", "Along-track acceleration while manoeuvring."
    ) = (0.0, 0.0)
    toward_ownship_share: Annotated[
        float,
        number(
            0.0,
            1.0,
            "",
            "The share of manoeuvres that turn toward the ownship (adversarial); the others "
            "turn either way.",
        ),
    ] = 0.0


def _own_radii(value: Any) -> Any:
    if isinstance(value, Mapping) and "intruder_radius_m" in value:
        raise KeyProblem(
            "intruder_radius_m",
            value["intruder_radius_m"],
            "is for the service's tracks: in a campaign it is encounter.intruder_radius_m",
        )
    return value


@dataclass(frozen=True)
class CampaignFile:
    """A campaign file."""

    __pydantic_config__ = SECTION

    name: Annotated[NameText, label("The campaign's name (default: the file's).")] | None = None
    step_s: Annotated[float, number(0.001, 10.0, "s", "The simulator's step.")] = 0.1
    tail_s: Annotated[
        float,
        number(
            0.0,
            600.0,
            "s",
            "Flown after the last closest approach, so that the hand-back is seen.",
            above=True,
        ),
    ] = 15.0
    velocity_time_constant_s: Annotated[
        float, number(0.0, 30.0, "s", "The ownship's first-order velocity response.")
    ] = 0.3
    encounter: Annotated[EncounterSection, NULL_IS_EMPTY] = field(default_factory=EncounterSection)
    limits: Annotated[Limits, Field(description="What the airframe can fly.")] = field(
        default_factory=VehicleLimits
    )
    avoidance: Annotated[
        AvoidanceSection,
        NULL_IS_EMPTY,
        BeforeValidator(_own_radii),
        Field(description="How the companion avoids (as the service)."),
    ] = field(default_factory=AvoidanceSection)
    metrics: Annotated[MetricsSection, NULL_IS_EMPTY] = field(default_factory=MetricsSection)
    baselines: Annotated[BaselinesSection, NULL_IS_EMPTY] = field(default_factory=BaselinesSection)
    sensor: Annotated[SensorSection, NULL_IS_EMPTY] = field(default_factory=SensorSection)
    intruder_manoeuvres: Annotated[ManoeuvresSection, NULL_IS_EMPTY] = field(
        default_factory=ManoeuvresSection
    )


def _steps(doc: CampaignFile) -> CampaignFile:
    longest_s = doc.encounter.time_to_cpa_s[1] + doc.tail_s
    if longest_s / doc.step_s > MAX_STEPS:
        raise KeyProblem(
            "step_s",
            doc.step_s,
            f"makes more than {MAX_STEPS} steps of the longest encounter ({longest_s:g} s): "
            "raise it",
        )
    return doc


@cache
def _adapter() -> TypeAdapter:
    return TypeAdapter(Annotated[CampaignFile, AfterValidator(_steps)])


@cache
def campaign_schema() -> dict[str, Any]:
    """The JSON schema of a campaign file (what the errors and the docs read)."""
    return _adapter().json_schema()


def parse_campaign(data: Any, where: str = "campaign") -> CampaignFile:
    """Validate a parsed campaign document (from file ``where``); a bad one raises
    :class:`CampaignError`, one line."""
    try:
        return _adapter().validate_python(data)
    except ValidationError as exc:
        raise CampaignError(one_line(exc, campaign_schema(), data, where)) from None
