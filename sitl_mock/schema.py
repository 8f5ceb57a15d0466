"""The scenario file as the mock reads it: one pydantic schema, and one-line errors from it.

Every key is declared once below with its default and its physical range, the unit in its
name. A bad document fails validation; :func:`one_line` turns pydantic's first error into one
line naming the key (a dotted path such as ``mock.traffic.rate_hz`` or
``intruders[1].velocity_m_s``), the value, and what the schema allows there, read off the
schema itself so that the message cannot drift from the declaration.

The file is shared: the companion reads it too. The sections that only the companion reads
(:data:`COMPANION_SECTIONS`) are accepted here unread, whatever they hold.
"""

from __future__ import annotations

import math
import reprlib
from collections.abc import Mapping
from functools import cache
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError

COMPANION_SECTIONS = ("avoidance",)
"""Top-level sections of the shared file that the companion owns; the mock carries them
unread (:attr:`sitl_mock.config.MockConfig.companion_sections`)."""

DEFAULT_RATES_HZ = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "ATTITUDE": 20.0,
    "GLOBAL_POSITION_INT": 10.0,
    "LOCAL_POSITION_NED": 10.0,
    "VFR_HUD": 4.0,
    "EXTENDED_SYS_STATE": 1.0,
    "HOME_POSITION": 0.5,
    "GPS_RAW_INT": 2.0,
    "BATTERY_STATUS": 1.0,
    "MISSION_CURRENT": 1.0,
}
"""Telemetry streams sent unasked, and their rates (Hz of vehicle time)."""

DEFAULT_HOME = (47.397742, 8.545594, 488.0)
"""Latitude deg, longitude deg, altitude m of home when the file gives none."""

MAX_DURATION_S = 86_400.0
"""The longest flight the mock is asked for: a day of vehicle time."""


class MockConfigError(ValueError):
    """A scenario the mock cannot fly; the message is one line naming the key at fault."""


def _number_as_text(value: Any) -> Any:
    # A YAML id or name written as a bare number (`id: 42`) is text to the reader.
    if isinstance(value, int | float) and not isinstance(value, bool):
        return str(value)
    return value


Text = Annotated[str, BeforeValidator(_number_as_text), Field(min_length=1, max_length=64)]
Coordinate = Annotated[float, Field(ge=-100_000.0, le=100_000.0)]
"""A position component, m from home."""
Speed = Annotated[float, Field(ge=-600.0, le=600.0)]
"""A velocity component, m/s: ADS-B reports up to 655 m/s."""
PositionNED = Annotated[
    list[Coordinate],
    Field(min_length=2, max_length=3, json_schema_extra={"allowed": "[north, east(, down)]"}),
]
VelocityNED = Annotated[
    list[Speed],
    Field(min_length=2, max_length=3, json_schema_extra={"allowed": "[north, east(, down)]"}),
]
Waypoint = Annotated[
    list[Coordinate],
    Field(min_length=3, max_length=3, json_schema_extra={"allowed": "[north, east, down]"}),
]
Window = Annotated[
    list[Annotated[float, Field(ge=0.0, le=MAX_DURATION_S)]],
    Field(min_length=2, max_length=2, json_schema_extra={"allowed": "[start_s, end_s]"}),
]
StreamName = Literal[tuple(DEFAULT_RATES_HZ)]  # type: ignore[valid-type]
ParamName = Annotated[str, Field(min_length=1, max_length=16)]
"""MAVLink parameter ids are at most 16 characters."""


class Strict(BaseModel):
    """No coercion (a string is not a number), no unknown key, no NaN or infinity."""

    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False, frozen=True)


class ManoeuvreIn(Strict):
    start_s: float = Field(ge=0.0, le=MAX_DURATION_S)
    duration_s: float = Field(gt=0.0, le=MAX_DURATION_S)
    turn_rate_rad_s: float = Field(0.0, ge=-math.pi, le=math.pi)
    """Positive clockwise seen from above: a right turn."""
    climb_rate_m_s: float | None = Field(None, ge=-100.0, le=100.0)
    """Positive up; none keeps the vertical speed."""


class BodyIn(Strict):
    id: Text | None = None
    position_m: PositionNED
    velocity_m_s: VelocityNED
    radius_m: float = Field(5.0, ge=0.0, le=1_000.0)
    manoeuvres: list[ManoeuvreIn] | None = Field(None, max_length=100)


class LimitsIn(Strict):
    max_load_factor_g: float = Field(2.0, gt=0.0, le=10.0)
    max_speed_m_s: float = Field(15.0, gt=0.0, le=600.0)
    min_speed_m_s: float = Field(0.0, ge=0.0, le=600.0)
    max_climb_rate_m_s: float = Field(3.0, gt=0.0, le=100.0)
    max_descent_rate_m_s: float = Field(2.0, gt=0.0, le=100.0)
    max_tangential_accel_m_s2: float = Field(5.0, gt=0.0, le=100.0)


class HomeIn(Strict):
    lat_deg: float = Field(DEFAULT_HOME[0], ge=-90.0, le=90.0)
    lon_deg: float = Field(DEFAULT_HOME[1], ge=-180.0, le=180.0)
    alt_m: float = Field(DEFAULT_HOME[2], ge=-500.0, le=10_000.0)


class TrafficIn(Strict):
    rate_hz: float | None = Field(None, ge=0.01, le=100.0)
    """Reports per second of vehicle time, per intruder (default 2, or the sensor's 1)."""
    sensor: Literal["nacp-11", "nacp-10", "nacp-9", "nacp-8"] | None = None
    """An ADS-B accuracy category: the defaults of every number below (a campaign's
    ``sensor.preset``)."""
    dropout_probability: float | None = Field(None, ge=0.0, le=1.0)
    """Chance that a report begins a drop-out."""
    dropout_burst_s: float | None = Field(None, ge=0.0, le=600.0)
    """Mean length of a drop-out after the report that begins it (0: that report alone)."""
    position_noise_m: float | None = Field(None, ge=0.0, le=10_000.0)
    """Standard deviation of each horizontal axis' position error."""
    vertical_noise_m: float | None = Field(None, ge=0.0, le=10_000.0)
    """Standard deviation of the vertical position error (default: position_noise_m)."""
    velocity_noise_m_s: float | None = Field(None, ge=0.0, le=100.0)
    """Standard deviation of each horizontal axis' velocity error (vertical: half)."""
    error_correlation_s: float | None = Field(None, ge=0.0, le=3_600.0)
    """Correlation time of the errors (0: fresh each report)."""
    latency_s: float | None = Field(None, ge=0.0, le=60.0)
    """Mean age of a report when it is sent."""
    latency_spread_s: float | None = Field(None, ge=0.0, le=60.0)
    """Half-width of the uniform spread of that age."""
    seed: int = Field(1, ge=0, le=2**32 - 1)
    simulated_flag: bool = True


class ObstacleIn(Strict):
    """A static vertical column that only the proximity sensor sees."""

    id: Text | None = None
    position_m: Annotated[
        list[Coordinate],
        Field(min_length=2, max_length=2, json_schema_extra={"allowed": "[north, east]"}),
    ]
    radius_m: float = Field(1.0, gt=0.0, le=1_000.0)


class ProximityIn(Strict):
    """The vehicle's proximity sensor: OBSTACLE_DISTANCE of the obstacles."""

    rate_hz: float = Field(10.0, ge=0.1, le=100.0)
    sectors: int = Field(72, ge=1, le=72)
    increment_deg: float = Field(5.0, gt=0.0, le=360.0)
    angle_offset_deg: float = Field(0.0, ge=-360.0, le=360.0)
    """Bearing of element 0, clockwise."""
    min_distance_m: float = Field(0.2, ge=0.0, le=600.0)
    max_distance_m: float = Field(40.0, gt=0.0, le=600.0)
    component_id: int = Field(158, ge=1, le=255)
    """158: MAV_COMP_ID_PERIPHERAL; a companion's depth camera is often 195 or 158."""
    frame: Literal["body_frd", "local_ned"] = "body_frd"


class SigningIn(Strict):
    key_hex: str | None = Field(
        None,
        pattern=r"^[0-9a-fA-F]{64}$",
        json_schema_extra={"allowed": "64 hex digits (a 32-byte key)"},
    )
    require: bool = False


class MockIn(Strict):
    flavour: Literal["px4", "ardupilot"] = "px4"
    frame: Literal["multirotor", "fixed_wing"] = "multirotor"
    home: HomeIn | None = None
    start: Literal["airborne", "landed"] = "airborne"
    mode: str | None = Field(None, min_length=1, max_length=32)
    mission_m: list[Waypoint] | None = Field(None, max_length=500)
    time_constant_s: float | None = Field(None, ge=0.01, le=30.0)
    max_bank_deg: float = Field(35.0, ge=1.0, le=80.0)
    cruise_speed_m_s: float | None = Field(None, ge=0.0, le=600.0)
    level_pitch_deg: float = Field(-3.4, ge=-20.0, le=20.0)
    """Fixed-wing: the body pitch that flies level at cruise speed."""
    stall_speed_m_s: float | None = Field(None, gt=0.0, le=600.0)
    """Fixed-wing: where the wing stops lifting 1 g; none: 0.8 x limits.min_speed_m_s."""
    ownship_icao: int | None = Field(None, ge=1, le=0xFFFFFF)
    traffic: TrafficIn | None = None
    report: dict[str, Literal["adsb", "system", "remote_id", "utm"]] | None = Field(
        None, max_length=256
    )
    absent: dict[str, Annotated[list[Window], Field(max_length=100)]] | None = Field(
        None, max_length=256
    )
    params: dict[ParamName, Annotated[float, Field(ge=-1e7, le=1e7)]] | None = Field(
        None, max_length=256
    )
    rates_hz: dict[StreamName, Annotated[float, Field(ge=0.0, le=500.0)]] | None = None
    signing: SigningIn | None = None
    obstacles: list[ObstacleIn] | None = Field(None, max_length=256)
    proximity: ProximityIn | None = None


MAX_INTRUDERS = 2000
"""The most bodies a scenario flies besides the ownship (1000 tracks of busy airspace, and room)."""


class ScenarioIn(Strict):
    """A scenario file: the shared keys, the mock's section, the companion's sections."""

    name: Text | None = None
    duration_s: float = Field(gt=0.0, le=MAX_DURATION_S)
    step_s: float = Field(0.02, gt=0.0, le=10.0)
    velocity_time_constant_s: float = Field(0.0, ge=0.0, le=30.0)
    ownship: BodyIn
    intruders: list[BodyIn] = Field(min_length=1, max_length=MAX_INTRUDERS)
    limits: LimitsIn | None = None
    mock: MockIn | None = None
    avoidance: Any = None
    """The companion's: carried unread."""


def parse_scenario(data: Any) -> ScenarioIn:
    """Validate a parsed scenario document; a bad one raises :class:`MockConfigError`."""
    try:
        return ScenarioIn.model_validate(data)
    except ValidationError as exc:
        raise MockConfigError(one_line(exc)) from None


def fail(path: str, value: Any, allowed: str) -> MockConfigError:
    """The one-line error for ``path`` holding ``value`` where ``allowed`` is what may be."""
    return MockConfigError(f"scenario: '{path}' = {show(value)}: {allowed}")


# ----- the one-line message -----------------------------------------------------------------

_REPR = reprlib.Repr()
_REPR.maxstring = 60
_REPR.maxother = 60
_REPR.maxlong = 30
_REPR.maxlist = _REPR.maxtuple = 5
_REPR.maxdict = 4
_REPR.maxlevel = 3

_UNITS = (
    ("_m_s2", "m/s^2"),
    ("_rad_s", "rad/s"),
    ("_m_s", "m/s"),
    ("_hz", "Hz"),
    ("_deg", "deg"),
    ("_g", "g"),
    ("_s", "s"),
    ("_m", "m"),
)


def show(value: Any) -> str:
    """A value as the message quotes it: short, whatever its size or depth."""
    return _REPR.repr(value)


@cache
def _schema() -> dict[str, Any]:
    return ScenarioIn.model_json_schema()


def one_line(exc: ValidationError) -> str:
    """The first error of a scenario's validation as one line: key, value, what is allowed."""
    err = exc.errors(include_url=False)[0]
    loc = list(err["loc"])
    value = err.get("input")
    schema = _schema()
    if "[key]" in loc:
        # A bad key of a mapping: pydantic's loc is (..., the key, "[key]").
        at = loc.index("[key]")
        parent = loc[: at - 1]
        names = _node(schema, parent).get("propertyNames", {})
        return (
            f"scenario: '{_path(parent)}' has key {show(loc[at - 1])}: "
            f"keys must be {_allowed(names, '') if names else 'text'}"
        )
    if not loc:
        return f"scenario: must be a mapping of scenario keys, not {show(value)}"
    node = _node(schema, loc)
    if err["type"] == "extra_forbidden":
        keys = sorted(_node(schema, loc[:-1]).get("properties", {}))
        return f"scenario: unknown key '{_path(loc)}' (allowed: {', '.join(keys)})"
    if err["type"] == "missing":
        return f"scenario: missing key '{_path(loc)}' ({_allowed(node, _unit(loc))})"
    return f"scenario: '{_path(loc)}' = {show(value)}: must be {_allowed(node, _unit(loc))}"


def _path(loc: list) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


def _unit(loc: list) -> str:
    """The unit of the value at ``loc``, from the nearest key that names one."""
    for part in reversed(loc):
        if isinstance(part, str):
            for suffix, unit in _UNITS:
                if part.endswith(suffix):
                    return unit
    return ""


def _resolve(node: Mapping[str, Any]) -> Mapping[str, Any]:
    """Follow a $ref, and look through an optional (``X | None``) to its X."""
    while True:
        if "$ref" in node:
            node = _schema()["$defs"][node["$ref"].rsplit("/", 1)[-1]]
        elif "anyOf" in node:
            options = [o for o in node["anyOf"] if o.get("type") != "null"]
            extra = {k: v for k, v in node.items() if k not in ("anyOf", "default")}
            node = {**options[0], **extra} if len(options) == 1 else node
            if len(options) != 1:
                return node
        else:
            return node


def _node(schema: Mapping[str, Any], loc: list) -> Mapping[str, Any]:
    """The schema of the value at ``loc``."""
    node = _resolve(schema)
    for part in loc:
        if isinstance(part, int) and "items" in node:
            node = node["items"]
        elif isinstance(part, str) and part in node.get("properties", {}):
            node = node["properties"][part]
        elif isinstance(node.get("additionalProperties"), Mapping):
            node = node["additionalProperties"]
        else:
            return {}
        node = _resolve(node)
    return node


def _num(x: float) -> str:
    return f"{x:.10g}"


def _allowed(node: Mapping[str, Any], unit: str) -> str:
    """What the schema ``node`` allows, in words."""
    node = _resolve(node)
    if "allowed" in node:
        return str(node["allowed"])
    kind = node.get("type")
    if "enum" in node or "const" in node:
        choices = node.get("enum", [node.get("const")])
        return "one of " + ", ".join(str(c) for c in choices)
    if kind in ("number", "integer"):
        what = "a whole number" if kind == "integer" else "a number"
        lo = node.get("minimum", node.get("exclusiveMinimum"))
        hi = node.get("maximum", node.get("exclusiveMaximum"))
        low = f"above {_num(lo)}" if "exclusiveMinimum" in node else f"from {_num(lo)}"
        if lo is not None and hi is not None:
            joint = " and at most " if "exclusiveMinimum" in node else " to "
            what += f" {low}{joint}{_num(hi)}"
        elif lo is not None:
            what += f" {low}" if "exclusiveMinimum" in node else f" of at least {_num(lo)}"
        return what + (f" {unit}" if unit else "")
    if kind == "boolean":
        return "true or false"
    if kind == "string":
        most = node.get("maxLength")
        return f"text of at most {most} characters" if most else "text"
    if kind == "array":
        lo, hi = node.get("minItems"), node.get("maxItems")
        count = f"{lo} to {hi} " if lo and hi and lo != hi else f"{lo} " if lo and lo == hi else ""
        count = count or (f"at most {hi} " if hi else "")
        return f"a list of {count}items, each {_allowed(node.get('items', {}), unit)}"
    if kind == "object" and "properties" in node:
        return "a mapping of " + ", ".join(sorted(node["properties"]))
    if kind == "object":
        values = node.get("additionalProperties")
        keys = _allowed(node.get("propertyNames", {}), "") or "name"
        if isinstance(values, Mapping):
            return f"a mapping of {keys}: {_allowed(values, unit)}"
        return "a mapping"
    return "something else"
