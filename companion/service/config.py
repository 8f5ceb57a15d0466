"""The service's configuration: one YAML file, every limit named with its unit.

Errors name the key, the value and what is allowed, in one line (``ConfigError``), so that
``angleshift check-config`` and a failing start under systemd say exactly what to fix.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from companion.core.clock import ClockSettings
from companion.core.ingest import IngestSettings
from companion.core.pipeline import CoreConfig, VehicleSettings
from companion.core.session import SessionSettings
from companion.core.settings import AvoiderConfig
from companion.core.world import WorldSettings
from companion.schema.yamlfile import read_yaml
from companion.service.signing import KeyFileError, load_signing_key
from guidance.limits import VehicleLimits


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names the key and the fix."""


@dataclass(frozen=True)
class ConnectionConfig:
    url: str = "udpin:127.0.0.1:14540"
    """pymavlink connection: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, /dev/ttyX,BAUD.
    Loopback by default: the mavlink-router endpoint on the same board, no other host."""
    system_id: int = 1
    """Our own MAVLink system id (a companion shares the vehicle's)."""
    component_id: int = 191
    """Our own component id (MAV_COMP_ID_ONBOARD_COMPUTER)."""
    target_system: int = 0
    """The autopilot's system id; 0: the first autopilot heard."""
    heartbeat_rate_hz: float = 1.0
    setpoint_rate_hz: float = 20.0
    """Setpoints per second of vehicle time while avoiding."""
    position_rate_hz: float = 10.0
    attitude_rate_hz: float = 20.0
    reconnect_max_s: float = 10.0


@dataclass(frozen=True)
class VehicleConfig:
    frame: str = "multirotor"
    """multirotor or fixed_wing."""
    flavour: str = "auto"
    """auto (from the heartbeat), px4 or ardupilot."""
    radius_m: float = 5.0
    velocity_time_constant_s: float = 0.3
    max_bank_deg: float = 35.0


_AVOIDER = AvoiderConfig()
"""The avoider's own defaults: the configuration's, so that they are set in one place."""


@dataclass(frozen=True)
class AvoidanceSection:
    intruder_radius_m: float = 10.0
    """Protected radius given to each track (ADS-B carries none)."""
    separation_margin_m: float = _AVOIDER.separation_margin_m
    alert_horizon_s: float = _AVOIDER.alert_horizon_s
    alert_confirm_s: float = _AVOIDER.alert_confirm_s
    clear_hysteresis_s: float = _AVOIDER.clear_hysteresis_s
    replan_velocity_tolerance_m_s: float = _AVOIDER.replan_velocity_tolerance_m_s
    allow_vertical: bool = _AVOIDER.allow_vertical
    tie_break: str = "right" if _AVOIDER.tie_side > 0 else "left"
    recover_load_fraction: float = _AVOIDER.recover_load_fraction


@dataclass(frozen=True)
class SafetyConfig:
    state_timeout_s: float = _AVOIDER.state_timeout_s
    heartbeat_timeout_s: float = 3.0
    track_timeout_s: float = 5.0
    max_tracks: int = 100
    max_track_range_m: float = 20_000.0
    max_track_speed_m_s: float = 350.0
    retake_after_pilot_override: bool = _AVOIDER.retake_after_pilot_override
    takeover_timeout_s: float = _AVOIDER.takeover_timeout_s
    excluded_modes: tuple[str, ...] = (
        "LAND",
        "TAKEOFF",
        "RTL",
        "QLAND",
        "AUTOLAND",
        "MANUAL",
        "STABILIZE",
        "ACRO",
    )


@dataclass(frozen=True)
class TrafficConfig:
    ownship_icao: int | None = None
    """The vehicle's own transponder (its ADSB_VEHICLE reports are dropped)."""


@dataclass(frozen=True)
class LoggingConfig:
    format: str = "kv"
    """kv (key=value) or json, one line per event, to stderr."""
    level: str = "info"
    status_text: bool = True
    """STATUSTEXT to the GCS on alerts, avoidance and hand-back."""
    collision_messages: bool = True
    """COLLISION messages for the threat while it lasts."""


@dataclass(frozen=True)
class RecordingConfig:
    record_tlog: bool = False
    """Write a rotating tlog of everything received and sent."""
    directory: str = ""
    """Where; empty: $LOGS_DIRECTORY (systemd's LogsDirectory=) or ./angleshift-logs."""
    max_file_bytes: int = 50_000_000
    max_files: int = 10


@dataclass(frozen=True)
class SigningConfig:
    key_file: str = ""
    """MAVLink 2 signing key: a file holding 64 hex digits (32 bytes) or a passphrase (its
    SHA-256 is the key, as MAVProxy's "signing setup" makes it). Empty: no signing."""
    require_signed_commands: bool = False
    """Refuse every unsigned or wrongly signed message on our inputs (RADIO_STATUS excepted)."""
    link_id: int = 0
    state_file: str = ""
    """Where the last signing timestamp is kept across restarts. Empty:
    $STATE_DIRECTORY/signing-timestamp (systemd's StateDirectory=), else not kept."""


@dataclass(frozen=True)
class CompanionConfig:
    connection: ConnectionConfig = field(default_factory=ConnectionConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    limits: VehicleLimits = field(
        default_factory=lambda: VehicleLimits(
            max_load_factor_g=0.5,
            max_speed_m_s=12.0,
            max_climb_rate_m_s=3.0,
            max_descent_rate_m_s=2.0,
            max_tangential_accel_m_s2=3.0,
        )
    )
    avoidance: AvoidanceSection = field(default_factory=AvoidanceSection)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    traffic: TrafficConfig = field(default_factory=TrafficConfig)
    logging: LoggingConfig = field(default_factory=LoggingConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    signing: SigningConfig = field(default_factory=SigningConfig)


def avoider_config(cfg: CompanionConfig) -> AvoiderConfig:
    """The avoider's view of a service configuration."""
    a, s = cfg.avoidance, cfg.safety
    return AvoiderConfig(
        limits=cfg.limits,
        separation_margin_m=a.separation_margin_m,
        alert_horizon_s=a.alert_horizon_s,
        alert_confirm_s=a.alert_confirm_s,
        clear_hysteresis_s=a.clear_hysteresis_s,
        replan_velocity_tolerance_m_s=a.replan_velocity_tolerance_m_s,
        allow_vertical=a.allow_vertical,
        tie_side=1 if a.tie_break == "right" else -1,
        velocity_time_constant_s=cfg.vehicle.velocity_time_constant_s,
        state_timeout_s=s.state_timeout_s,
        retake_after_pilot_override=s.retake_after_pilot_override,
        excluded_modes=tuple(s.excluded_modes),
        takeover_timeout_s=s.takeover_timeout_s,
        recover_load_fraction=a.recover_load_fraction,
    )


def core_config(cfg: CompanionConfig) -> CoreConfig:
    """The sans-I/O core's settings from a service configuration (the one mapping)."""
    c, v, s = cfg.connection, cfg.vehicle, cfg.safety
    return CoreConfig(
        avoider=avoider_config(cfg),
        world=WorldSettings(
            ownship_radius_m=v.radius_m,
            intruder_radius_m=cfg.avoidance.intruder_radius_m,
            track_timeout_s=s.track_timeout_s,
            heartbeat_timeout_s=s.heartbeat_timeout_s,
            max_tracks=s.max_tracks,
            max_track_range_m=s.max_track_range_m,
        ),
        ingest=IngestSettings(
            target_system=c.target_system,
            ownship_icao=cfg.traffic.ownship_icao,
            max_track_speed_m_s=s.max_track_speed_m_s,
        ),
        session=SessionSettings(
            setpoint_rate_hz=c.setpoint_rate_hz,
            status_text=cfg.logging.status_text,
            collision_messages=cfg.logging.collision_messages,
            position_rate_hz=c.position_rate_hz,
            attitude_rate_hz=c.attitude_rate_hz,
            limits=cfg.limits,
            max_bank_rad=math.radians(v.max_bank_deg),
            velocity_time_constant_s=v.velocity_time_constant_s,
        ),
        clock=ClockSettings(),
        vehicle=VehicleSettings(frame=v.frame, flavour=v.flavour),
    )


_SECTIONS = {
    "connection": ConnectionConfig,
    "vehicle": VehicleConfig,
    "limits": VehicleLimits,
    "avoidance": AvoidanceSection,
    "safety": SafetyConfig,
    "traffic": TrafficConfig,
    "logging": LoggingConfig,
    "recording": RecordingConfig,
    "signing": SigningConfig,
}

_CHOICES = {
    ("vehicle", "frame"): ("multirotor", "fixed_wing"),
    ("vehicle", "flavour"): ("auto", "px4", "ardupilot"),
    ("avoidance", "tie_break"): ("right", "left"),
    ("logging", "format"): ("kv", "json"),
    ("logging", "level"): ("debug", "info", "warning", "error"),
}

_NON_NEGATIVE = {
    "min_speed_m_s",
    "alert_confirm_s",
    "clear_hysteresis_s",
    "target_system",
    "link_id",
}
_MAY_BE_EMPTY = {"directory", "key_file", "state_file"}


_URL_SCHEMES = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")


def url_problem(url: str) -> str | None:
    """Why a connection URL cannot work, or None: SCHEME:HOST:PORT with a scheme pymavlink
    knows, or a device path with an optional ,BAUD."""
    if url.startswith("/"):
        _, sep, baud = url.partition(",")
        if sep and not (baud.isdigit() and int(baud) > 0):
            return f"baud rate {baud!r} after the comma must be a positive integer"
        return None
    scheme, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if scheme not in _URL_SCHEMES:
        return f"scheme {scheme!r}: use one of {', '.join(_URL_SCHEMES)}, or a /dev/ path"
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        return "expected SCHEME:HOST:PORT, e.g. udpin:127.0.0.1:14540"
    return None


def _coerce(section: str, key: str, value: Any, default: Any) -> Any:
    where = f"{section}.{key}"
    if (section, key) in _CHOICES:
        allowed = _CHOICES[(section, key)]
        if value not in allowed:
            raise ConfigError(f"config: '{where}' = {value!r}: must be one of {', '.join(allowed)}")
        return value
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"config: '{where}' = {value!r}: must be true or false")
        return value
    if key == "ownship_icao":
        if value is None:
            return None
        if isinstance(value, str):
            try:
                value = int(value, 16)
            except ValueError:
                raise ConfigError(
                    f"config: '{where}' = {value!r}: must be a 24-bit ICAO address, e.g. 0x4CA1E2"
                ) from None
        if isinstance(value, bool) or not isinstance(value, int) or not 0 < value < 1 << 24:
            raise ConfigError(f"config: '{where}' = {value!r}: must be a 24-bit ICAO address")
        return value
    if isinstance(default, tuple):
        if not isinstance(value, list | tuple) or not all(isinstance(x, str) for x in value):
            raise ConfigError(f"config: '{where}' = {value!r}: must be a list of mode names")
        return tuple(x.upper() for x in value)
    if isinstance(default, str):
        if key in _MAY_BE_EMPTY and (value is None or value == ""):
            return ""
        if not isinstance(value, str) or not value:
            raise ConfigError(f"config: '{where}' = {value!r}: must be a non-empty string")
        if key == "url" and (problem := url_problem(value)):
            raise ConfigError(f"config: '{where}' = {value!r}: {problem}")
        return value
    if isinstance(default, int) and not isinstance(default, bool):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"config: '{where}' = {value!r}: must be an integer")
        low = 0 if key in _NON_NEGATIVE else 1
        high = 255 if key in ("system_id", "component_id", "target_system", "link_id") else None
        if value < low or (high is not None and value > high):
            bound = f"{low}..{high}" if high else f">= {low}"
            raise ConfigError(f"config: '{where}' = {value!r}: must be {bound}")
        return value
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not ok:
        raise ConfigError(f"config: '{where}' = {value!r}: must be a finite number")
    if key in _NON_NEGATIVE or key == "min_speed_m_s":
        if value < 0:
            raise ConfigError(f"config: '{where}' = {value!r}: must be >= 0")
    elif value <= 0:
        raise ConfigError(f"config: '{where}' = {value!r}: must be > 0")
    if key == "recover_load_fraction" and value > 1:
        raise ConfigError(f"config: '{where}' = {value!r}: must be in (0, 1]")
    return float(value)


def config_from_dict(data: Mapping[str, Any] | None) -> CompanionConfig:
    """Validate a parsed configuration document."""
    data = data or {}
    if not isinstance(data, Mapping):
        raise ConfigError("config: the file must be a YAML mapping of sections")
    out = CompanionConfig()
    for section, body in data.items():
        if section not in _SECTIONS:
            raise ConfigError(
                f"config: unknown section '{section}' (allowed: {', '.join(_SECTIONS)})"
            )
        if body is None:
            continue
        if not isinstance(body, Mapping):
            raise ConfigError(f"config: '{section}' must be a mapping of keys")
        current = getattr(out, section)
        known = {f.name: getattr(current, f.name) for f in fields(current)}
        changes = {}
        for key, value in body.items():
            if key not in known:
                raise ConfigError(
                    f"config: unknown key '{section}.{key}' (allowed: {', '.join(known)})"
                )
            changes[key] = _coerce(section, key, value, known[key])
        try:
            out = replace(out, **{section: replace(current, **changes)})
        except ValueError as exc:
            raise ConfigError(f"config: {section}: {exc}") from None
    if out.signing.key_file:
        try:
            load_signing_key(out.signing.key_file)  # fail now, naming the key, not at first use
        except KeyFileError as exc:
            raise ConfigError(str(exc)) from None
    elif out.signing.require_signed_commands:
        raise ConfigError(
            "config: 'signing.require_signed_commands' = true needs 'signing.key_file'"
        )
    state_file = out.signing.state_file
    if state_file and not Path(state_file).parent.is_dir():
        raise ConfigError(
            f"config: 'signing.state_file' = {state_file!r}: its directory does not exist"
        )
    if out.vehicle.frame == "fixed_wing" and out.limits.min_speed_m_s <= 0:
        raise ConfigError(
            "config: 'limits.min_speed_m_s' = 0: a fixed_wing needs its minimum airspeed"
        )
    return out


def load_config(path: str | Path | None) -> CompanionConfig:
    """Read and validate a configuration file (None: the defaults)."""
    if path is None:
        return CompanionConfig()
    p = Path(path)
    data = read_yaml(p, ConfigError)
    try:
        return config_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None
