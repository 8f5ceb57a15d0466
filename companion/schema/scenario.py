"""Scenario files: every key declared once with its unit, default and range, and the
``guidance.scenario.Scenario`` a valid file describes.

A scenario is an ownship and its intruders in a local NED frame (metres, m/s, radians,
seconds), with the shared ``limits:`` and ``avoidance:`` sections, the scenario-only ``law:``
(the law's parameters fixed as given, as the paper's cases fly it), and ``mock:``, which the
mock autopilot reads when the scenario is flown live (``angleshift demo``) and which is
carried unread here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import AfterValidator, BeforeValidator, Field, TypeAdapter, ValidationError

from companion.schema.errors import FileError, KeyProblem, one_line
from companion.schema.fields import SECTION, NameText, choice, flag, label, number
from companion.schema.mapping import avoidance_settings
from companion.schema.sections import NULL_IS_EMPTY, AvoidanceSection, Limits
from guidance.limits import VehicleLimits
from guidance.scenario import Body, Manoeuvre, Scenario

MAX_DURATION_S = 86_400.0
"""The longest scenario: a day."""
MAX_STEPS = 1_000_000
"""duration_s / step_s at most this: a simulation that ends."""
MAX_INTRUDERS = 2000
"""The most other aircraft a scenario flies (busy airspace at 1000 tracks, with room)."""
MAX_COORDINATE_M = 100_000.0
MAX_SPEED_M_S = 600.0


class ScenarioError(FileError):
    """A scenario that cannot be flown, with the key at fault in its message."""


Coordinate = Annotated[float, number(-MAX_COORDINATE_M, MAX_COORDINATE_M, "m", "NED position.")]
Speed = Annotated[float, number(-MAX_SPEED_M_S, MAX_SPEED_M_S, "m/s", "NED velocity.")]


def _vector(unit: str, bound: float) -> str:
    return (
        f"[north, east] or [north, east, down], each a number from {-bound:g} to {bound:g} ({unit})"
    )


Position = Annotated[
    list[Coordinate],
    Field(
        min_length=2,
        max_length=3,
        json_schema_extra={"allowed": _vector("m", MAX_COORDINATE_M), "unit": "m"},
    ),
]
Velocity = Annotated[
    list[Speed],
    Field(
        min_length=2,
        max_length=3,
        json_schema_extra={"allowed": _vector("m/s", MAX_SPEED_M_S), "unit": "m/s"},
    ),
]


@dataclass(frozen=True)
class ManoeuvreSection:
    """A scripted change of an intruder's velocity over [start_s, start_s + duration_s)."""

    __pydantic_config__ = SECTION

    start_s: Annotated[
        float, number(0.0, MAX_DURATION_S, "s", "When it starts, from the scenario's start.")
    ]
    duration_s: Annotated[float, number(0.0, MAX_DURATION_S, "s", "How long it lasts.", above=True)]
    turn_rate_rad_s: Annotated[
        float,
        number(-math.pi, math.pi, "rad/s", "Heading rate, positive clockwise seen from above."),
    ] = 0.0
    climb_rate_m_s: (
        Annotated[float, number(-100.0, 100.0, "m/s", "Vertical speed, positive up.")] | None
    ) = None


@dataclass(frozen=True)
class BodySection:
    """The ownship or an intruder: its initial state and protected radius."""

    __pydantic_config__ = SECTION

    position_m: Annotated[Position, Field(description="Initial position, NED.")]
    velocity_m_s: Annotated[
        Velocity, Field(description="Initial velocity, NED; the ownship's is its cruise.")
    ]
    id: (
        Annotated[NameText, label("A name for reports (default ownship, intruder1, ...).")] | None
    ) = None
    radius_m: Annotated[float, number(0.1, 10_000.0, "m", "Protected radius.")] = 5.0
    manoeuvres: (
        Annotated[
            list[ManoeuvreSection],
            Field(max_length=100, description="Scripted turns and climbs, in order."),
        ]
        | None
    ) = None


def _both_or_neither(law: LawSection) -> LawSection:
    if (law.nav_gain is None) != (law.b1_per_s is None):
        given = "nav_gain" if law.b1_per_s is None else "b1_per_s"
        missing = "b1_per_s" if given == "nav_gain" else "nav_gain"
        raise KeyProblem(
            given, getattr(law, given), f"fixes the law with law.{missing}: give both or neither"
        )
    return law


@dataclass(frozen=True)
class LawSection:
    """``law:``, the law flown as given instead of synthesised (the paper's cases)."""

    __pydantic_config__ = SECTION

    nav_gain: (
        Annotated[float, number(2.0, 100.0, "", "N of eq 13, above 2 (section 3.1).", above=True)]
        | None
    ) = None
    b1_per_s: (
        Annotated[float, number(0.0, 100.0, "1/s", "b1 of eq 13, with nav_gain.", above=True)]
        | None
    ) = None
    side: (
        Annotated[Literal["right", "left"], choice("Force this side; null: the minimum shift.")]
        | None
    ) = None
    resume: Annotated[
        bool, flag("Return to the cruise velocity once clear (false: end on the tangent).")
    ] = True


def _own_radii(value: Any) -> Any:
    if isinstance(value, Mapping) and "intruder_radius_m" in value:
        raise KeyProblem(
            "intruder_radius_m",
            value["intruder_radius_m"],
            "is for the service's tracks: in a scenario each intruder gives its own radius_m",
        )
    return value


ScenarioAvoidance = Annotated[AvoidanceSection, NULL_IS_EMPTY, BeforeValidator(_own_radii)]
"""A scenario's ``avoidance:``: the shared section, the intruders' radii given with them."""


@dataclass(frozen=True)
class ScenarioFile:
    """A scenario file."""

    __pydantic_config__ = SECTION

    duration_s: Annotated[float, number(0.0, MAX_DURATION_S, "s", "How long to fly.", above=True)]
    ownship: Annotated[BodySection, Field(description="The vehicle the companion flies.")]
    intruders: Annotated[
        list[BodySection],
        Field(
            min_length=1, max_length=MAX_INTRUDERS, description="The other aircraft, one or more."
        ),
    ]
    name: Annotated[NameText, label("The scenario's name (default: the file's).")] | None = None
    step_s: Annotated[float, number(0.0001, 10.0, "s", "The simulator's step.")] = 0.02
    velocity_time_constant_s: Annotated[
        float,
        number(0.0, 30.0, "s", "The ownship's first-order velocity response (0: dead-beat)."),
    ] = 0.0
    limits: Annotated[Limits, Field(description="What the airframe can fly.")] = field(
        default_factory=VehicleLimits
    )
    avoidance: Annotated[
        ScenarioAvoidance, Field(description="How the companion avoids (as the service).")
    ] = field(default_factory=AvoidanceSection)
    law: Annotated[LawSection, NULL_IS_EMPTY, AfterValidator(_both_or_neither)] = field(
        default_factory=LawSection
    )
    mock: Annotated[
        Any,
        Field(
            description="The mock autopilot's section, read by it when flown live (angleshift "
            "demo); not read by simulate.",
            json_schema_extra={"allowed": "anything: the mock autopilot reads it"},
        ),
    ] = None


def _steps(doc: ScenarioFile) -> ScenarioFile:
    if doc.step_s > doc.duration_s:
        raise KeyProblem(
            "step_s", doc.step_s, f"must not exceed duration_s = {doc.duration_s:g} (s)"
        )
    if doc.duration_s / doc.step_s > MAX_STEPS:
        raise KeyProblem(
            "step_s",
            doc.step_s,
            f"makes more than {MAX_STEPS} steps of duration_s = {doc.duration_s:g}: raise it",
        )
    return doc


@cache
def _adapter() -> TypeAdapter:
    return TypeAdapter(Annotated[ScenarioFile, AfterValidator(_steps)])


@cache
def scenario_schema() -> dict[str, Any]:
    """The JSON schema of a scenario file (what the errors and the docs read)."""
    return _adapter().json_schema()


def _body(b: BodySection, default_id: str) -> Body:
    def ned(v: list[float]) -> np.ndarray:
        return np.array([*v, 0.0] if len(v) == 2 else v, dtype=float)

    return Body(
        id=b.id if b.id is not None else default_id,
        position_m=ned(b.position_m),
        velocity_m_s=ned(b.velocity_m_s),
        radius_m=b.radius_m,
        manoeuvres=tuple(
            Manoeuvre(m.start_s, m.duration_s, m.turn_rate_rad_s, m.climb_rate_m_s)
            for m in b.manoeuvres or ()
        ),
    )


def parse_scenario(data: Any, where: str = "scenario", default_name: str = "scenario") -> Scenario:
    """The :class:`Scenario` a parsed scenario document (from file ``where``) describes; a bad
    one raises :class:`ScenarioError`, one line. ``default_name`` names a scenario without
    ``name:``."""
    try:
        doc: ScenarioFile = _adapter().validate_python(data)
    except ValidationError as exc:
        raise ScenarioError(one_line(exc, scenario_schema(), data, where)) from None
    law = doc.law
    return Scenario(
        name=doc.name if doc.name is not None else default_name,
        duration_s=doc.duration_s,
        step_s=doc.step_s,
        ownship=_body(doc.ownship, "ownship"),
        intruders=tuple(_body(b, f"intruder{i + 1}") for i, b in enumerate(doc.intruders)),
        limits=doc.limits,
        avoidance=avoidance_settings(
            doc.avoidance,
            nav_gain=law.nav_gain,
            b1_per_s=law.b1_per_s,
            side=law.side,
            resume=law.resume,
        ),
        velocity_time_constant_s=doc.velocity_time_constant_s,
    )


@dataclass(frozen=True)
class _AvoidanceOnly:
    __pydantic_config__ = SECTION

    avoidance: ScenarioAvoidance = field(default_factory=AvoidanceSection)


@cache
def _avoidance_adapter() -> TypeAdapter:
    return TypeAdapter(_AvoidanceOnly)


def parse_avoidance(data: Any, where: str = "scenario") -> AvoidanceSection:
    """A scenario's ``avoidance:`` section on its own (the companion's part of a file the mock
    autopilot flies); a bad one raises :class:`ScenarioError`, one line."""
    document = {"avoidance": data}
    adapter = _avoidance_adapter()
    try:
        return adapter.validate_python(document).avoidance
    except ValidationError as exc:
        raise ScenarioError(one_line(exc, adapter.json_schema(), document, where)) from None
