"""The mock's configuration: the shared scenario format plus its own ``mock:`` section.

```yaml
mock:
  flavour: px4               # px4 | ardupilot (the command line may override it)
  frame: multirotor          # multirotor | fixed_wing
  home: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
  start: airborne            # airborne (armed, at the ownship's state) | landed (disarmed at home)
  mode: MISSION              # the starting mode (default: hold, or the mission mode if a mission)
  mission_m: [[200, 0, -50], [400, 0, -50]]   # NED waypoints flown in MISSION / AUTO
  time_constant_s: 0.3
  max_bank_deg: 35           # fixed-wing
  cruise_speed_m_s: 15       # fixed-wing
  ownship_icao: 0xC0FFEE     # also report the vehicle's own transponder as ADSB_VEHICLE
  traffic: {rate_hz: 2, dropout_probability: 0, position_noise_m: 0, velocity_noise_m_s: 0,
            latency_s: 0, seed: 1}   # or {sensor: nacp-10}: an ADS-B accuracy category's
                             # rate, errors, latency and drop-outs, as a campaign's sensor
                             # (also vertical_noise_m, error_correlation_s, latency_spread_s,
                             # dropout_burst_s)
  report: {X1: system}       # per intruder: adsb (default), system (GLOBAL_POSITION_INT of
                             # its own system id, as ArduPilot reports other vehicles),
                             # remote_id (OPEN_DRONE_ID_LOCATION from the vehicle's own Remote
                             # ID receiver) or utm (UTM_GLOBAL_POSITION from its own system id)
  absent: {X1: [[20, 30]]}   # per intruder: vehicle-time windows with no reports
  params: {COM_OF_LOSS_T: 0.5}
  rates_hz: {ATTITUDE: 20}   # telemetry rates, by message name
  signing: {key_hex: 0123...ef, require: true}   # MAVLink 2 signing (32-byte key, hex)
  obstacles: [{id: POLE, position_m: [200, 0], radius_m: 3}]   # static columns, north/east m
  proximity: {rate_hz: 10, sectors: 72, increment_deg: 5, angle_offset_deg: 0,
              min_distance_m: 0.2, max_distance_m: 40, component_id: 158, frame: body_frd}
                             # OBSTACLE_DISTANCE of the obstacles (frame: body_frd | local_ned)
```

The keys, defaults and ranges are declared in :mod:`sitl_mock.schema`; what one key cannot say
about another (a window that ends before it starts, a mode the flavour does not have) is
checked here, with the same one-line errors.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sitl_mock.aero import AeroModel
from sitl_mock.airframe import Airframe, MockLimits
from sitl_mock.encounter import Body, Encounter, Manoeuvre
from sitl_mock.modes import Flavour, Frame, ModeTable
from sitl_mock.params import ParamStore
from sitl_mock.proximity import Obstacle, ProximityConfig
from sitl_mock.schema import (
    COMPANION_SECTIONS,
    DEFAULT_HOME,
    DEFAULT_RATES_HZ,
    BodyIn,
    HomeIn,
    LimitsIn,
    MockConfigError,
    MockIn,
    ScenarioIn,
    SigningIn,
    TrafficIn,
    fail,
    parse_scenario,
)
from sitl_mock.traffic import TrafficConfig, traffic_config

__all__ = [
    "DEFAULT_HOME",
    "DEFAULT_RATES_HZ",
    "MockConfig",
    "MockConfigError",
    "mock_config_from_dict",
]


@dataclass(frozen=True)
class MockConfig:
    """Everything the mock autopilot needs to fly one scenario."""

    scenario: Encounter
    flavour: Flavour = Flavour.PX4
    airframe: Airframe = field(default_factory=Airframe)
    home: tuple[float, float, float] = DEFAULT_HOME
    start_airborne: bool = True
    start_mode: str | None = None
    mission_m: tuple[tuple[float, float, float], ...] = ()
    ownship_icao: int | None = None
    traffic: TrafficConfig = field(default_factory=TrafficConfig)
    report: Mapping[str, str] = field(default_factory=dict)
    absent: Mapping[str, tuple[tuple[float, float], ...]] = field(default_factory=dict)
    params: Mapping[str, float] = field(default_factory=dict)
    rates_hz: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_RATES_HZ))
    step_s: float = 0.02
    signing_key: bytes | None = None
    """MAVLink 2 signing: sign what is sent; with ``require_signed``, refuse unsigned input."""
    require_signed: bool = False
    companion_sections: Mapping[str, Any] = field(default_factory=dict)
    """The file's sections that the companion reads (``avoidance:``), as parsed, unread here."""
    obstacles: tuple[Obstacle, ...] = ()
    """Static columns only the proximity sensor sees."""
    proximity: ProximityConfig | None = None
    """The vehicle's proximity sensor (None: it has none)."""


def _vector3(values: list[float]) -> np.ndarray:
    return np.array([*map(float, values), *([0.0] * (3 - len(values)))])


def _body(b: BodyIn, default_id: str) -> Body:
    return Body(
        id=b.id if b.id is not None else default_id,
        position_m=_vector3(b.position_m),
        velocity_m_s=_vector3(b.velocity_m_s),
        radius_m=b.radius_m,
        manoeuvres=tuple(
            Manoeuvre(m.start_s, m.duration_s, m.turn_rate_rad_s, m.climb_rate_m_s)
            for m in b.manoeuvres or ()
        ),
    )


def _limits(lim: LimitsIn) -> MockLimits:
    if not lim.min_speed_m_s < lim.max_speed_m_s:
        raise fail(
            "limits.min_speed_m_s",
            lim.min_speed_m_s,
            f"must be below limits.max_speed_m_s = {lim.max_speed_m_s:g}",
        )
    return MockLimits(**lim.model_dump())


def _encounter(doc: ScenarioIn, default_name: str) -> Encounter:
    if doc.step_s > doc.duration_s:
        raise fail("step_s", doc.step_s, f"must not exceed duration_s = {doc.duration_s:g}")
    return Encounter(
        name=doc.name if doc.name is not None else default_name,
        duration_s=doc.duration_s,
        step_s=doc.step_s,
        ownship=_body(doc.ownship, "ownship"),
        intruders=tuple(_body(b, f"intruder{i + 1}") for i, b in enumerate(doc.intruders)),
        limits=_limits(doc.limits or LimitsIn()),
        velocity_time_constant_s=doc.velocity_time_constant_s,
    )


def _per_intruder_keys(m: MockIn, ids: list[str]) -> None:
    known = ", ".join(ids)
    for section in ("report", "absent"):
        for key in getattr(m, section) or {}:
            if key not in ids:
                raise fail(f"mock.{section}", key, f"keys must be intruder ids ({known})")
    for key, windows in (m.absent or {}).items():
        for i, (start, end) in enumerate(windows):
            if end < start:
                raise fail(f"mock.absent.{key}[{i}]", [start, end], "must end after it starts")


def _params(m: MockIn, flavour: Flavour, frame: Frame) -> dict[str, float]:
    known = ParamStore.defaults(flavour, frame).values
    for name in m.params or {}:
        if name not in known:
            raise fail(
                f"mock.params.{name}",
                m.params[name],
                f"not a {flavour} parameter of the mock (it has {', '.join(known)})",
            )
    return dict(m.params or {})


def _obstacles(m: MockIn) -> tuple[Obstacle, ...]:
    return tuple(
        Obstacle(o.id or f"obstacle{i + 1}", np.array(o.position_m, dtype=float), o.radius_m)
        for i, o in enumerate(m.obstacles or ())
    )


def _proximity(m: MockIn) -> ProximityConfig | None:
    p = m.proximity
    if p is None:
        return None
    if p.sectors * p.increment_deg > 360.0 + 1e-9:
        raise fail(
            "mock.proximity.sectors",
            p.sectors,
            f"times increment_deg = {p.increment_deg:g} must not exceed 360 deg",
        )
    if not p.min_distance_m < p.max_distance_m:
        raise fail(
            "mock.proximity.min_distance_m",
            p.min_distance_m,
            f"must be below max_distance_m = {p.max_distance_m:g}",
        )
    return ProximityConfig(**p.model_dump())


def _aero(m: MockIn, limits: MockLimits, cruise_m_s: float) -> AeroModel:
    """A fixed-wing's aerodynamics: its cruise, stall speed and level pitch (a stall speed is
    kept below the cruise: an airframe that cannot fly its own cruise is not one to mock)."""
    stall = m.stall_speed_m_s if m.stall_speed_m_s is not None else 0.8 * limits.min_speed_m_s
    return AeroModel(
        cruise_speed_m_s=max(cruise_m_s, 1.0),
        stall_speed_m_s=max(min(stall, 0.95 * cruise_m_s), 0.1),
        level_pitch_rad=math.radians(m.level_pitch_deg),
    )


def _signing(s: SigningIn) -> tuple[bytes | None, bool]:
    return (bytes.fromhex(s.key_hex) if s.key_hex is not None else None), s.require


def mock_config_from_dict(
    data: Mapping[str, Any], flavour: str | None = None, default_name: str = "scenario"
) -> MockConfig:
    """Build the mock's configuration from a parsed scenario document; ``flavour`` (px4 or
    ardupilot) overrides the file's ``mock.flavour``. A bad document raises
    :class:`MockConfigError` with one line naming the key."""
    doc = parse_scenario(data)
    scenario = _encounter(doc, default_name)
    m = doc.mock or MockIn()
    if flavour is not None and flavour not in {f.value for f in Flavour}:
        raise MockConfigError(f"flavour {flavour!r}: must be px4 or ardupilot")
    fl = Flavour(flavour or m.flavour)
    frame = Frame(m.frame)
    if frame is Frame.FIXED_WING and scenario.limits.min_speed_m_s <= 0.0:
        raise fail(
            "limits.min_speed_m_s",
            scenario.limits.min_speed_m_s,
            "a fixed_wing needs its minimum airspeed, above 0",
        )
    modes = ModeTable(fl, frame)
    if m.mode is not None and m.mode not in modes.names():
        raise fail("mock.mode", m.mode, f"a {fl} {frame} mode: {', '.join(modes.names())}")
    _per_intruder_keys(m, [b.id for b in scenario.intruders])
    home = m.home or HomeIn()
    cruise = float(np.linalg.norm(scenario.ownship.velocity_m_s)) or 15.0
    cruise = m.cruise_speed_m_s if m.cruise_speed_m_s is not None else cruise
    airframe = Airframe(
        frame=frame,
        limits=scenario.limits,
        time_constant_s=(
            m.time_constant_s
            if m.time_constant_s is not None
            else max(scenario.velocity_time_constant_s, 0.3)
        ),
        max_bank_rad=math.radians(m.max_bank_deg),
        cruise_speed_m_s=cruise,
        aero=_aero(m, scenario.limits, cruise),
    )
    key, require = _signing(m.signing or SigningIn())
    return MockConfig(
        scenario=scenario,
        flavour=fl,
        airframe=airframe,
        home=(home.lat_deg, home.lon_deg, home.alt_m),
        start_airborne=m.start == "airborne",
        start_mode=m.mode,
        mission_m=tuple((float(n), float(e), float(d)) for n, e, d in m.mission_m or ()),
        ownship_icao=m.ownship_icao,
        traffic=traffic_config((m.traffic or TrafficIn()).model_dump()),
        report=dict(m.report or {}),
        absent={k: tuple((a, b) for a, b in w) for k, w in (m.absent or {}).items()},
        params=_params(m, fl, frame),
        rates_hz={**DEFAULT_RATES_HZ, **(m.rates_hz or {})},
        step_s=min(scenario.step_s, 0.02),
        signing_key=key,
        require_signed=require,
        companion_sections={k: data[k] for k in COMPANION_SECTIONS if data.get(k) is not None},
        obstacles=_obstacles(m),
        proximity=_proximity(m),
    )
