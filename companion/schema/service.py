"""The service's configuration file: every section and key declared once, with its unit, default
and range, in the frozen dataclasses the rest of the code reads (``cfg.connection.url``,
``dataclasses.replace(cfg, ...)``).

:func:`parse_config` validates a parsed document into a :class:`CompanionConfig` or raises
:class:`ConfigError` with one line naming the key, its value and what is allowed. It checks the
document only; what the file names on the machine (the key file, the directories) is checked
by ``companion.service.config``.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from functools import cache
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BeforeValidator, Field, TypeAdapter, ValidationError

from companion.core.autopilot import KNOWN_MODES
from companion.core.settings import AvoiderConfig
from companion.core.world import WorldSettings
from companion.schema.errors import FileError, KeyProblem, one_line
from companion.schema.fields import (
    SECTION,
    OptionalPath,
    choice,
    flag,
    number,
    text,
    whole,
)
from companion.schema.sections import (
    NULL_IS_EMPTY,
    AvoidanceSection,
    PositionSigma,
    VelocitySigma,
    limits_type,
)
from guidance.limits import VehicleLimits

_CORE = AvoiderConfig()
_WORLD = WorldSettings()


class ConfigError(FileError):
    """A configuration that cannot be used; the message names the key and the fix."""


# ----- connection: ---------------------------------------------------------------------------

_URL_SCHEMES = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")


def url_problem(url: str) -> str | None:
    """Why a connection URL cannot work, or None: SCHEME:HOST:PORT with a scheme pymavlink
    knows, or a device path with an optional ,BAUD."""
    if not url.isprintable():
        return "must not hold control characters (a NUL, a newline)"
    if url.startswith("/"):
        _, sep, baud = url.partition(",")
        if sep and not (baud.isdigit() and 0 < int(baud) <= 10_000_000):
            return f"baud rate {baud!r} after the comma must be a positive integer"
        return None
    scheme, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if scheme not in _URL_SCHEMES:
        return f"scheme {scheme!r}: use one of {', '.join(_URL_SCHEMES)}, or a /dev/ path"
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        return "expected SCHEME:HOST:PORT, e.g. udpin:127.0.0.1:14540"
    return None


def _url(value: str) -> str:
    if problem := url_problem(value):
        raise KeyProblem("", value, problem)
    return value


@dataclass(frozen=True)
class ConnectionConfig:
    __pydantic_config__ = SECTION

    url: Annotated[
        str,
        text(
            "pymavlink connection: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
            "/dev/ttyX,BAUD. Loopback by default: the mavlink-router endpoint on the same "
            "board, no other host.",
            512,
            allowed="SCHEME:HOST:PORT (udpin, udpout, udp, udpbcast, tcp, tcpin) or "
            "/dev/PATH[,BAUD]",
        ),
        AfterValidator(_url),
    ] = "udpin:127.0.0.1:14540"
    system_id: Annotated[
        int, whole(1, 255, "Our own MAVLink system id (a companion shares the vehicle's).")
    ] = 1
    component_id: Annotated[
        int, whole(1, 255, "Our own component id (191: MAV_COMP_ID_ONBOARD_COMPUTER).")
    ] = 191
    target_system: Annotated[
        int, whole(0, 255, "The autopilot's system id; 0: the first autopilot heard.")
    ] = 0
    heartbeat_rate_hz: Annotated[
        float, number(0.1, 10.0, "Hz", "Our HEARTBEATs per second (wall clock).")
    ] = 1.0
    setpoint_rate_hz: Annotated[
        float, number(1.0, 100.0, "Hz", "Setpoints per second of vehicle time while avoiding.")
    ] = 20.0
    position_rate_hz: Annotated[
        float,
        number(1.0, 50.0, "Hz", "GLOBAL_POSITION_INT asked of the autopilot (a decision each)."),
    ] = 10.0
    attitude_rate_hz: Annotated[
        float, number(1.0, 100.0, "Hz", "ATTITUDE asked of the autopilot.")
    ] = 20.0
    reconnect_max_s: Annotated[
        float, number(0.1, 600.0, "s", "Longest wait between attempts to reopen a failed link.")
    ] = 10.0


# ----- vehicle: ------------------------------------------------------------------------------


@dataclass(frozen=True)
class VehicleConfig:
    __pydantic_config__ = SECTION

    frame: Annotated[
        Literal["multirotor", "fixed_wing"],
        choice(
            "multirotor or fixed_wing (a fixed wing is given turns; its autopilot keeps its "
            "speed and height)."
        ),
    ] = "multirotor"
    flavour: Annotated[
        Literal["auto", "px4", "ardupilot"],
        choice("auto (from the autopilot's heartbeat), px4 or ardupilot."),
    ] = "auto"
    radius_m: Annotated[float, number(0.1, 10_000.0, "m", "The ownship's protected radius.")] = 5.0
    velocity_time_constant_s: Annotated[
        float,
        number(
            0.01,
            30.0,
            "s",
            "The autopilot's velocity response; setpoints never imply more than "
            "limits.max_load_factor_g through it.",
        ),
    ] = _CORE.velocity_time_constant_s
    max_bank_deg: Annotated[float, number(1.0, 80.0, "deg", "A fixed wing's bank limit.")] = 35.0
    min_airspeed_margin_m_s: Annotated[
        float,
        number(
            0.0,
            50.0,
            "m/s",
            "A fixed wing's airspeed is held at least this far above limits.min_speed_m_s "
            "(and the autopilot's own minimum).",
        ),
    ] = 2.0


# ----- limits: (the shared section, starting from a small multirotor) ------------------------

SERVICE_LIMITS = VehicleLimits(
    max_load_factor_g=0.5,
    max_speed_m_s=12.0,
    min_speed_m_s=0.0,
    max_climb_rate_m_s=3.0,
    max_descent_rate_m_s=2.0,
    max_tangential_accel_m_s2=3.0,
)
"""Where the service's ``limits:`` keys start: a small multirotor's."""

ServiceLimits = limits_type("ServiceLimits", SERVICE_LIMITS)


# ----- avoidance: (the shared section, and the service's own keys) -------------------------


ADSB_POSITION_SIGMA_M = 4.1
"""What the service assumes of an ADS-B report's horizontal position unless told: NACp 10 (95 %
within 10 m), one standard deviation per axis, m. ADSB_VEHICLE says nothing of its accuracy,
and reports taken as exact when they are not lost separation in 3.7 % of 1000
``small-uas-noisy`` encounters (none filtered: ``docs/evaluation.md``)."""
ADSB_VELOCITY_SIGMA_M_S = 0.4
"""... and of its velocity: NACv 3 (95 % within 1 m/s), m/s."""


@dataclass(frozen=True)
class ServiceAvoidance(AvoidanceSection):
    """``avoidance:`` of the service: the shared keys, and the radius of the obstacles its
    proximity sensors see (scenario and campaign files have no such sensor). Its tracks are
    real ADS-B, so unless told otherwise they are filtered as NACp 10 and NACv 3 say; a
    scenario's traffic is exact, and a campaign's receiver assumes its sensor's errors
    (``companion.evaluation.campaign``)."""

    track_position_sigma_m: PositionSigma = ADSB_POSITION_SIGMA_M
    track_velocity_sigma_m_s: VelocitySigma = ADSB_VELOCITY_SIGMA_M_S

    obstacle_radius_m: Annotated[
        float,
        number(
            0.1,
            1_000.0,
            "m",
            "Protected radius given to each proximity-sensor return (OBSTACLE_DISTANCE, "
            "OBSTACLE_DISTANCE_3D), a static point.",
        ),
    ] = _WORLD.obstacle_radius_m


# ----- safety: -------------------------------------------------------------------------------


def _upper(modes: tuple[str, ...]) -> tuple[str, ...]:
    """The mode names in capitals, each one an autopilot reports (a misspelt one would never
    match, and the vehicle would be taken from that mode after all)."""
    out = tuple(m.upper() for m in modes)
    for i, mode in enumerate(out):
        if mode not in KNOWN_MODES:
            near = difflib.get_close_matches(mode, sorted(KNOWN_MODES), n=1)
            hint = f"did you mean {near[0]}? " if near else ""
            raise KeyProblem(
                str(i), modes[i], f"not a PX4 or ArduPilot mode ({hint}e.g. LAND, RTL, MANUAL)"
            )
    return out


ModeName = Annotated[str, text("A flight mode's name, as the autopilot reports it.", 32)]


@dataclass(frozen=True)
class SafetyConfig:
    __pydantic_config__ = SECTION

    state_timeout_s: Annotated[
        float,
        number(0.05, 5.0, "s", "Ownship state older than this: stop commanding at once."),
    ] = _CORE.state_timeout_s
    heartbeat_timeout_s: Annotated[
        float,
        number(0.5, 60.0, "s", "No vehicle heartbeat for this long: stop commanding."),
    ] = 3.0
    track_timeout_s: Annotated[
        float, number(0.5, 600.0, "s", "A track without a report for this long is dropped.")
    ] = 5.0
    max_tracks: Annotated[
        int, whole(1, 10_000, "Beyond this many tracks the farthest is evicted.")
    ] = 100
    max_track_range_m: Annotated[
        float, number(10.0, 1_000_000.0, "m", "Tracks farther away are ignored.")
    ] = 20_000.0
    max_track_speed_m_s: Annotated[
        float, number(1.0, 1_000.0, "m/s", "A traffic report claiming more is rejected.")
    ] = 350.0
    obstacle_timeout_s: Annotated[
        float,
        number(0.1, 600.0, "s", "A proximity-sensor return not seen again for this long goes."),
    ] = _WORLD.obstacle_timeout_s
    max_obstacles: Annotated[
        int, whole(1, 10_000, "Beyond this many proximity-sensor returns the farthest goes.")
    ] = _WORLD.max_obstacles
    retake_after_pilot_override: Annotated[
        bool,
        flag(
            "After a pilot or GCS mode change, take the vehicle again for a later threat "
            "(false: keep off it)."
        ),
    ] = _CORE.retake_after_pilot_override
    takeover_timeout_s: Annotated[
        float,
        number(0.1, 60.0, "s", "The vehicle must show OFFBOARD/GUIDED within this."),
    ] = _CORE.takeover_timeout_s
    follow_tolerance_m_s: Annotated[
        float,
        number(
            0.1,
            50.0,
            "m/s",
            "While avoiding, a multirotor flying further than this from the command (beyond "
            "the lag of its response) ...",
        ),
    ] = _CORE.follow_tolerance_m_s
    follow_timeout_s: Annotated[
        float,
        number(0.1, 60.0, "s", "... for longer than this: plan again from the flown state."),
    ] = _CORE.follow_timeout_s
    max_altitude_error_m: Annotated[
        float,
        number(
            2.0,
            1000.0,
            "m",
            "A fixed wing further than this from the altitude the service holds: stop "
            "commanding and fall back.",
        ),
    ] = 25.0
    airframe_confirm_s: Annotated[
        float,
        number(
            0.1,
            30.0,
            "s",
            "A fixed wing's airspeed, altitude or bank outside its limits for this long: stop "
            "commanding and fall back.",
        ),
    ] = 1.0
    bank_tolerance_deg: Annotated[
        float,
        number(
            0.0, 45.0, "deg", "Bank beyond vehicle.max_bank_deg by more than this: a violation."
        ),
    ] = 10.0
    turn_follow_timeout_s: Annotated[
        float,
        number(
            0.5,
            60.0,
            "s",
            "A fixed wing asked to turn that turns less than a quarter as fast, or the other "
            "way, for this long: stop commanding and fall back.",
        ),
    ] = 4.0
    airframe_fallback: Annotated[
        Literal["restore", "loiter", "rtl"],
        choice(
            "The mode asked for when a fixed wing breaks an airframe limit: restore (the mode it "
            "was taken from), loiter or rtl."
        ),
    ] = "restore"
    excluded_modes: Annotated[
        tuple[ModeName, ...],
        Field(
            max_length=64,
            description="Modes the vehicle is never taken from (names, any case).",
        ),
        AfterValidator(_upper),
    ] = ("LAND", "TAKEOFF", "RTL", "QLAND", "AUTOLAND", "MANUAL", "STABILIZE", "ACRO")


# ----- traffic: ------------------------------------------------------------------------------

_ICAO_ALLOWED = "a 24-bit ICAO address (1 to 0xFFFFFF, e.g. 0x4CA1E2)"


def _icao_text(value: Any) -> Any:
    # Written unquoted, 0x4CA1E2 is already an integer; quoted, "4CA1E2" is hex text.
    if isinstance(value, str):
        try:
            return int(value, 16)
        except ValueError:
            raise KeyProblem("", value, f"must be {_ICAO_ALLOWED}") from None
    return value


@dataclass(frozen=True)
class TrafficConfig:
    __pydantic_config__ = SECTION

    ownship_icao: (
        Annotated[
            int,
            Field(
                strict=True,
                ge=1,
                le=0xFFFFFF,
                description="The vehicle's own transponder: its ADSB_VEHICLE reports are "
                "dropped. null: none.",
                json_schema_extra={"allowed": _ICAO_ALLOWED},
            ),
            BeforeValidator(_icao_text),
        ]
        | None
    ) = None
    ownship_remote_id: (
        Annotated[
            str,
            text(
                "The vehicle's own Remote ID as its receiver hears it (RID-... as the log names "
                "it): its OPEN_DRONE_ID_LOCATION reports are dropped. null: none.",
                44,
                allowed="the id_or_mac the log names: RID- and up to 40 characters",
            ),
        ]
        | None
    ) = None


# ----- logging:, recording:, signing: --------------------------------------------------------


@dataclass(frozen=True)
class LoggingConfig:
    __pydantic_config__ = SECTION

    format: Annotated[
        Literal["kv", "json"], choice("kv (key=value) or json, one line per event on stderr.")
    ] = "kv"
    level: Annotated[
        Literal["debug", "info", "warning", "error"], choice("The least severe event logged.")
    ] = "info"
    status_text: Annotated[
        bool, flag("STATUSTEXT to the GCS on alerts, avoidance and hand-back.")
    ] = True
    collision_messages: Annotated[
        bool, flag("COLLISION messages for the threat while it lasts.")
    ] = True


@dataclass(frozen=True)
class RecordingConfig:
    __pydantic_config__ = SECTION

    record_tlog: Annotated[bool, flag("Write a rotating tlog of everything received and sent.")] = (
        False
    )
    directory: Annotated[
        OptionalPath,
        Field(
            description="Where the tlogs go; empty: $LOGS_DIRECTORY (systemd's LogsDirectory=) "
            "or ./angleshift-logs."
        ),
    ] = ""
    max_file_bytes: Annotated[
        int, whole(10_000, 10_000_000_000, "Each tlog file at most this many bytes.", "bytes")
    ] = 50_000_000
    max_files: Annotated[int, whole(1, 10_000, "The oldest tlog is deleted beyond this many.")] = 10


@dataclass(frozen=True)
class SigningConfig:
    __pydantic_config__ = SECTION

    key_file: Annotated[
        OptionalPath,
        Field(
            description="MAVLink 2 signing key: a regular file, mode 600, holding 64 hex digits "
            "(32 bytes) or a passphrase (its SHA-256 is the key, as MAVProxy's \"signing "
            'setup" makes it). Empty: no signing.'
        ),
    ] = ""
    require_signed_commands: Annotated[
        bool,
        flag(
            "Refuse every unsigned or wrongly signed message on our inputs (RADIO_STATUS "
            "excepted). Needs signing.key_file."
        ),
    ] = False
    link_id: Annotated[int, whole(0, 255, "Our link id in the signatures we send.")] = 0
    state_file: Annotated[
        OptionalPath,
        Field(
            description="Where the last signing timestamp is kept across restarts. Empty: "
            "$STATE_DIRECTORY/signing-timestamp (systemd's StateDirectory=), else not kept."
        ),
    ] = ""


# ----- the file -------------------------------------------------------------------------------


@dataclass(frozen=True)
class CompanionConfig:
    """The service's configuration: one section per concern."""

    __pydantic_config__ = SECTION

    connection: Annotated[ConnectionConfig, NULL_IS_EMPTY] = field(default_factory=ConnectionConfig)
    vehicle: Annotated[VehicleConfig, NULL_IS_EMPTY] = field(default_factory=VehicleConfig)
    limits: ServiceLimits = field(default_factory=lambda: SERVICE_LIMITS)
    avoidance: Annotated[ServiceAvoidance, NULL_IS_EMPTY] = field(default_factory=ServiceAvoidance)
    safety: Annotated[SafetyConfig, NULL_IS_EMPTY] = field(default_factory=SafetyConfig)
    traffic: Annotated[TrafficConfig, NULL_IS_EMPTY] = field(default_factory=TrafficConfig)
    logging: Annotated[LoggingConfig, NULL_IS_EMPTY] = field(default_factory=LoggingConfig)
    recording: Annotated[RecordingConfig, NULL_IS_EMPTY] = field(default_factory=RecordingConfig)
    signing: Annotated[SigningConfig, NULL_IS_EMPTY] = field(default_factory=SigningConfig)


def _consistent(cfg: CompanionConfig) -> CompanionConfig:
    """The checks of one key against another."""
    if cfg.signing.require_signed_commands and not cfg.signing.key_file:
        raise KeyProblem(
            "signing.require_signed_commands", True, "needs 'signing.key_file' (the key to check)"
        )
    if cfg.vehicle.frame == "fixed_wing" and cfg.limits.min_speed_m_s <= 0:
        raise KeyProblem(
            "limits.min_speed_m_s",
            cfg.limits.min_speed_m_s,
            "a fixed_wing needs its minimum airspeed: above 0 (m/s)",
        )
    return cfg


@cache
def _adapter() -> TypeAdapter:
    return TypeAdapter(Annotated[CompanionConfig, AfterValidator(_consistent)])


@cache
def config_schema() -> dict[str, Any]:
    """The JSON schema of the configuration file (what the errors and the docs read)."""
    return _adapter().json_schema()


def parse_config(data: Any, where: str = "config") -> CompanionConfig:
    """Validate a parsed configuration document (None: an empty file, every default) from file
    ``where``; a bad one raises :class:`ConfigError`, one line."""
    if data is None:
        return CompanionConfig()
    try:
        return _adapter().validate_python(data)
    except ValidationError as exc:
        raise ConfigError(one_line(exc, config_schema(), data, where)) from None
