"""The mock's configuration: the shared scenario format plus its ``mock:`` section.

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
            latency_s: 0, seed: 1}
  report: {X1: system}       # per intruder: adsb (default) or system (GLOBAL_POSITION_INT of
                             # its own system id, as ArduPilot reports other vehicles)
  absent: {X1: [[20, 30]]}   # per intruder: vehicle-time windows with no reports
  params: {COM_OF_LOSS_T: 0.5}
  rates_hz: {ATTITUDE: 20}   # telemetry rates, by message name
  signing: {key_hex: 0123...ef, require: true}   # MAVLink 2 signing (32-byte key, hex)
```
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from guidance.scenario import Scenario, ScenarioError, scenario_from_dict
from sitl_mock.modes import Flavour, Frame
from sitl_mock.traffic import TrafficConfig
from sitl_mock.vehicle import Airframe

DEFAULT_HOME = (47.397742, 8.545594, 488.0)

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

_MOCK_KEYS = {
    "flavour",
    "signing",
    "frame",
    "home",
    "start",
    "mode",
    "mission_m",
    "time_constant_s",
    "max_bank_deg",
    "cruise_speed_m_s",
    "ownship_icao",
    "traffic",
    "report",
    "absent",
    "params",
    "rates_hz",
}


@dataclass(frozen=True)
class MockConfig:
    scenario: Scenario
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


def _fail(key: str, value: Any, allowed: str) -> ScenarioError:
    return ScenarioError(f"scenario: 'mock.{key}' = {value!r}: {allowed}")


def _num(section: Mapping, key: str, default: float, *, low: float | None = None) -> float:
    value = section.get(key, default)
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or (low is not None and value < low):
        bound = f" >= {low}" if low is not None else ""
        raise _fail(key, value, f"must be a finite number{bound}")
    return float(value)


def mock_config_from_dict(
    data: Mapping[str, Any], flavour: str | None = None, default_name: str = "scenario"
) -> MockConfig:
    """Build the mock's configuration from a parsed scenario document."""
    scenario = scenario_from_dict(data, default_name=default_name, extra_sections=("mock",))
    m = data.get("mock") or {}
    if not isinstance(m, Mapping):
        raise ScenarioError("scenario: 'mock' must be a mapping")
    for key in m:
        if key not in _MOCK_KEYS:
            raise ScenarioError(
                f"scenario: unknown key 'mock.{key}' (allowed: {', '.join(sorted(_MOCK_KEYS))})"
            )
    fl = flavour or m.get("flavour", "px4")
    if fl not in {f.value for f in Flavour}:
        raise _fail("flavour", fl, "must be px4 or ardupilot")
    fr = m.get("frame", "multirotor")
    if fr not in {f.value for f in Frame}:
        raise _fail("frame", fr, "must be multirotor or fixed_wing")
    home_d = m.get("home") or {}
    if not isinstance(home_d, Mapping) or set(home_d) - {"lat_deg", "lon_deg", "alt_m"}:
        raise _fail("home", home_d, "must be {lat_deg, lon_deg, alt_m}")
    home = (
        _num(home_d, "lat_deg", DEFAULT_HOME[0]),
        _num(home_d, "lon_deg", DEFAULT_HOME[1]),
        _num(home_d, "alt_m", DEFAULT_HOME[2]),
    )
    if not (-90 <= home[0] <= 90 and -180 <= home[1] <= 180):
        raise _fail("home", home_d, "latitude within +-90, longitude within +-180 degrees")
    start = m.get("start", "airborne")
    if start not in ("airborne", "landed"):
        raise _fail("start", start, "must be airborne or landed")
    mission = m.get("mission_m") or []
    try:
        mission_t = tuple(tuple(float(c) for c in wp) for wp in mission)
    except (TypeError, ValueError):
        raise _fail("mission_m", mission, "must be a list of [north, east, down] in m") from None
    if any(len(wp) != 3 or not all(map(math.isfinite, wp)) for wp in mission_t):
        raise _fail("mission_m", mission, "must be a list of [north, east, down] in m")
    tr = m.get("traffic") or {}
    known_tr = set(TrafficConfig.__dataclass_fields__)
    if not isinstance(tr, Mapping) or set(tr) - known_tr:
        raise _fail("traffic", tr, f"allowed keys: {', '.join(sorted(known_tr))}")
    traffic = TrafficConfig(
        rate_hz=_num(tr, "rate_hz", 2.0, low=0.01),
        dropout_probability=_num(tr, "dropout_probability", 0.0, low=0.0),
        position_noise_m=_num(tr, "position_noise_m", 0.0, low=0.0),
        velocity_noise_m_s=_num(tr, "velocity_noise_m_s", 0.0, low=0.0),
        latency_s=_num(tr, "latency_s", 0.0, low=0.0),
        seed=int(tr.get("seed", 1)),
        simulated_flag=bool(tr.get("simulated_flag", True)),
    )
    ids = {b.id for b in scenario.intruders}
    report = dict(m.get("report") or {})
    for k, v in report.items():
        if k not in ids or v not in ("adsb", "system"):
            raise _fail("report", report, f"intruder ids ({', '.join(sorted(ids))}) -> adsb|system")
    absent_d = m.get("absent") or {}
    absent: dict[str, tuple[tuple[float, float], ...]] = {}
    for k, windows in absent_d.items():
        if k not in ids:
            raise _fail("absent", absent_d, f"keys must be intruder ids ({', '.join(sorted(ids))})")
        try:
            absent[k] = tuple((float(a), float(b)) for a, b in windows)
        except (TypeError, ValueError):
            raise _fail("absent", absent_d, "each value a list of [start_s, end_s]") from None
    frame = Frame(fr)
    airframe = Airframe(
        frame=frame,
        limits=scenario.limits,
        time_constant_s=_num(
            m, "time_constant_s", max(scenario.velocity_time_constant_s, 0.3), low=0.01
        ),
        max_bank_rad=math.radians(_num(m, "max_bank_deg", 35.0, low=1.0)),
        cruise_speed_m_s=_num(
            m,
            "cruise_speed_m_s",
            float(np.linalg.norm(scenario.ownship.velocity_m_s)) or 15.0,
            low=0.0,
        ),
    )
    if frame is Frame.FIXED_WING and scenario.limits.min_speed_m_s <= 0.0:
        raise ScenarioError(
            "scenario: 'limits.min_speed_m_s' = 0: a fixed_wing needs its minimum airspeed"
        )
    rates = dict(DEFAULT_RATES_HZ)
    for k in m.get("rates_hz") or {}:
        if k not in DEFAULT_RATES_HZ:
            raise _fail("rates_hz", k, f"streams: {', '.join(DEFAULT_RATES_HZ)}")
        rates[k] = _num(m["rates_hz"], k, 1.0, low=0.0)
    sg = m.get("signing") or {}
    if not isinstance(sg, Mapping) or set(sg) - {"key_hex", "require"}:
        raise _fail("signing", sg, "must be {key_hex: 64 hex digits, require: true|false}")
    key = None
    if "key_hex" in sg:
        try:
            key = bytes.fromhex(str(sg["key_hex"]))
        except ValueError:
            key = b""
        if len(key) != 32:
            raise _fail("signing", sg, "key_hex must be 64 hex digits (32 bytes)")
    icao = m.get("ownship_icao")
    if icao is not None and not (isinstance(icao, int) and 0 < icao < 1 << 24):
        raise _fail("ownship_icao", icao, "must be a 24-bit ICAO address")
    return MockConfig(
        scenario=scenario,
        flavour=Flavour(fl),
        airframe=airframe,
        home=home,
        start_airborne=start == "airborne",
        start_mode=m.get("mode"),
        mission_m=mission_t,
        ownship_icao=icao,
        traffic=traffic,
        report=report,
        absent=absent,
        params=dict(m.get("params") or {}),
        rates_hz=rates,
        step_s=min(scenario.step_s, 0.02),
        signing_key=key,
        require_signed=bool(sg.get("require", False)),
    )
