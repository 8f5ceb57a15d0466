"""Encounter scenarios: value types, and their validation from a plain mapping (parsed YAML).

The format (documented in the README) describes an ownship and its intruders in a local NED
frame: metres, m/s, radians, seconds. Unknown keys and bad values raise :class:`ScenarioError`
naming the key, the value and what is allowed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from guidance.limits import VehicleLimits
from guidance.synthesis import SynthesisConfig


class ScenarioError(ValueError):
    """A scenario that cannot be flown, with the key at fault in its message."""


@dataclass(frozen=True)
class Manoeuvre:
    """A scripted change of an intruder's velocity over [start_s, start_s + duration_s)."""

    start_s: float
    duration_s: float
    turn_rate_rad_s: float = 0.0
    """Heading rate, positive clockwise seen from above (a right turn)."""
    climb_rate_m_s: float | None = None
    """Vertical speed while manoeuvring, positive up; None keeps it."""


@dataclass(frozen=True)
class Body:
    """A body's initial state (NED m, m/s) and protected radius (m)."""

    id: str
    position_m: NDArray[np.float64]
    velocity_m_s: NDArray[np.float64]
    radius_m: float
    manoeuvres: tuple[Manoeuvre, ...] = ()


@dataclass(frozen=True)
class AvoidanceSettings:
    """How the simulated ownship avoids: a file's ``avoidance:`` section (the same keys and
    defaults as the service's) and a scenario's ``law:`` section (the law flown as given)."""

    separation_margin_m: float = 10.0
    """Added to the protected radius for the circle whose tangent is flown."""
    alert_horizon_s: float = 30.0
    """Conflicts further ahead in time than this are not yet threats."""
    alert_confirm_s: float = 0.5
    """A threat must last this long before the vehicle is taken."""
    clear_hysteresis_s: float = 2.0
    """A threat must be gone this long before it is released."""
    replan_velocity_tolerance_m_s: float = 1.5
    """An intruder changing its velocity by more is planned for again."""
    allow_vertical: bool = False
    """Also consider the vertical-plane tangent and take it when it needs the smaller shift."""
    tie_side: int = 1
    """Side taken when both tangents need the same shift: +1 right (rules of the air), -1 left."""
    recover_load_fraction: float = 0.5
    """Turning back toward the course uses this share of the load-factor limit."""
    fixed_nav_gain: float | None = None
    """With fixed_b1_per_s: fly these parameters as given (the paper's cases) instead of
    synthesising them."""
    fixed_b1_per_s: float | None = None
    fixed_side: int | None = None
    """Force this side (the paper's cases), or None for the minimum shift."""
    resume: bool = True
    """Return to the cruise velocity once clear; the paper's cases end on the tangent."""
    synthesis: SynthesisConfig = field(default_factory=SynthesisConfig)


@dataclass(frozen=True)
class Scenario:
    """One encounter to fly."""

    name: str
    duration_s: float
    step_s: float
    ownship: Body
    intruders: tuple[Body, ...]
    limits: VehicleLimits
    avoidance: AvoidanceSettings
    velocity_time_constant_s: float = 0.0
    """The ownship's first-order velocity response (0: dead-beat, the paper's ideal tracking)."""

    @property
    def protected_radius_m(self) -> NDArray[np.float64]:
        """Combined protected radius of the ownship with each intruder, m."""
        return np.array([self.ownship.radius_m + b.radius_m for b in self.intruders])


_SIDES = {"right": 1, "left": -1}


def _check_keys(data: Mapping[str, Any], where: str, allowed: set[str], required: set[str]):
    if not isinstance(data, Mapping):
        raise ScenarioError(f"scenario: '{where}' must be a mapping, got {data!r}")
    for key in data:
        if key not in allowed:
            raise ScenarioError(
                f"scenario: unknown key '{where}.{key}' (allowed: {', '.join(sorted(allowed))})"
            )
    for key in required:
        if key not in data:
            raise ScenarioError(f"scenario: missing key '{where}.{key}'")


def _number(data: Mapping, where: str, key: str, default=None, *, low=None, strict=True):
    value = data.get(key, default)
    path = f"{where}.{key}" if where else key
    if value is None:
        raise ScenarioError(f"scenario: missing key '{path}'")
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ScenarioError(f"scenario: '{path}' = {value!r}: must be a finite number")
    if low is not None and (value <= low if strict else value < low):
        raise ScenarioError(
            f"scenario: '{path}' = {value!r}: must be {'>' if strict else '>='} {low}"
        )
    return float(value)


def _vector(data: Mapping, where: str, key: str) -> NDArray[np.float64]:
    value = data.get(key)
    path = f"{where}.{key}"
    if value is None:
        raise ScenarioError(f"scenario: missing key '{path}'")
    ok = isinstance(value, list | tuple) and len(value) in (2, 3)
    ok = ok and all(
        isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in value
    )
    if not ok:
        raise ScenarioError(
            f"scenario: '{path}' = {value!r}: must be [north, east] or [north, east, down] "
            "(finite numbers, NED)"
        )
    vec = [float(x) for x in value] + ([0.0] if len(value) == 2 else [])
    return np.array(vec)


def _body(data: Mapping, where: str, default_id: str) -> Body:
    _check_keys(
        data,
        where,
        {"id", "position_m", "velocity_m_s", "radius_m", "manoeuvres"},
        {"position_m", "velocity_m_s"},
    )
    manoeuvres = []
    for i, m in enumerate(data.get("manoeuvres") or []):
        mw = f"{where}.manoeuvres[{i}]"
        _check_keys(
            m,
            mw,
            {"start_s", "duration_s", "turn_rate_rad_s", "climb_rate_m_s"},
            {"start_s", "duration_s"},
        )
        climb = m.get("climb_rate_m_s")
        manoeuvres.append(
            Manoeuvre(
                start_s=_number(m, mw, "start_s", low=0.0, strict=False),
                duration_s=_number(m, mw, "duration_s", low=0.0),
                turn_rate_rad_s=_number(m, mw, "turn_rate_rad_s", 0.0),
                climb_rate_m_s=None if climb is None else _number(m, mw, "climb_rate_m_s"),
            )
        )
    return Body(
        id=str(data.get("id", default_id)),
        position_m=_vector(data, where, "position_m"),
        velocity_m_s=_vector(data, where, "velocity_m_s"),
        radius_m=_number(data, where, "radius_m", 5.0, low=0.0, strict=False),
        manoeuvres=tuple(manoeuvres),
    )


_LIMIT_KEYS = {
    "max_load_factor_g",
    "max_speed_m_s",
    "min_speed_m_s",
    "max_climb_rate_m_s",
    "max_descent_rate_m_s",
    "max_tangential_accel_m_s2",
}

_AVOID_KEYS = {
    "separation_margin_m",
    "alert_horizon_s",
    "allow_vertical",
    "tie_break",
    "alert_confirm_s",
    "nav_gain",
    "b1_per_s",
    "side",
}


def scenario_from_dict(
    data: Mapping[str, Any],
    default_name: str = "scenario",
    extra_sections: tuple[str, ...] = ("mock",),
) -> Scenario:
    """Validate a parsed scenario document and build the :class:`Scenario` it describes.

    ``extra_sections`` are top-level keys that belong to other readers of the same file (the
    mock autopilot's ``mock:``); they are accepted here and left to them.
    """
    _check_keys(
        data,
        "scenario",
        {
            "name",
            "duration_s",
            "step_s",
            "ownship",
            "intruders",
            "limits",
            "avoidance",
            "velocity_time_constant_s",
            *extra_sections,
        },
        {"ownship", "intruders", "duration_s"},
    )
    intruders = data["intruders"]
    if not isinstance(intruders, list) or not intruders:
        raise ScenarioError("scenario: 'intruders' must be a non-empty list of bodies")
    limits = limits_from_dict(data.get("limits") or {})
    avoidance = avoidance_from_dict(data.get("avoidance") or {})
    duration = _number(data, "", "duration_s", low=0.0)
    step = _number(data, "", "step_s", 0.02, low=0.0)
    if step > duration:
        raise ScenarioError(f"scenario: 'step_s' = {step}: must not exceed duration_s {duration}")
    return Scenario(
        name=str(data.get("name", default_name)),
        duration_s=duration,
        step_s=step,
        ownship=_body(data["ownship"], "ownship", "ownship"),
        intruders=tuple(
            _body(b, f"intruders[{i}]", f"intruder{i + 1}") for i, b in enumerate(intruders)
        ),
        limits=limits,
        avoidance=avoidance,
        velocity_time_constant_s=_number(
            data, "", "velocity_time_constant_s", 0.0, low=0.0, strict=False
        ),
    )


def limits_from_dict(limits_data: Mapping[str, Any]) -> VehicleLimits:
    """The ``limits:`` section (any key left out takes the default)."""
    _check_keys(limits_data, "limits", _LIMIT_KEYS, set())
    defaults = VehicleLimits()
    try:
        return VehicleLimits(
            **{
                key: _number(
                    limits_data,
                    "limits",
                    key,
                    getattr(defaults, key),
                    low=0.0,
                    strict=key != "min_speed_m_s",
                )
                for key in _LIMIT_KEYS
            }
        )
    except ValueError as exc:
        if isinstance(exc, ScenarioError):
            raise
        raise ScenarioError(f"scenario: limits: {exc}") from None


def avoidance_from_dict(av: Mapping[str, Any]) -> AvoidanceSettings:
    """The ``avoidance:`` section (any key left out takes the default)."""
    _check_keys(av, "avoidance", _AVOID_KEYS, set())
    tie = av.get("tie_break", "right")
    if tie not in _SIDES:
        raise ScenarioError(f"scenario: 'avoidance.tie_break' = {tie!r}: must be right or left")
    side = av.get("side")
    if side is not None and side not in _SIDES:
        raise ScenarioError(f"scenario: 'avoidance.side' = {side!r}: must be right or left")
    allow_vertical = av.get("allow_vertical", False)
    if not isinstance(allow_vertical, bool):
        raise ScenarioError(
            f"scenario: 'avoidance.allow_vertical' = {allow_vertical!r}: must be true or false"
        )
    fixed_n = av.get("nav_gain")
    fixed_b1 = av.get("b1_per_s")
    if (fixed_n is None) != (fixed_b1 is None):
        raise ScenarioError(
            "scenario: 'avoidance.nav_gain' and 'avoidance.b1_per_s' fix the law together: "
            "give both or neither"
        )
    if fixed_n is not None:
        fixed_n = _number(av, "avoidance", "nav_gain", low=2.0)
        fixed_b1 = _number(av, "avoidance", "b1_per_s", low=0.0)
    return AvoidanceSettings(
        separation_margin_m=_number(
            av, "avoidance", "separation_margin_m", 5.0, low=0.0, strict=False
        ),
        alert_horizon_s=_number(av, "avoidance", "alert_horizon_s", 30.0, low=0.0),
        alert_confirm_s=_number(av, "avoidance", "alert_confirm_s", 0.0, low=0.0, strict=False),
        allow_vertical=allow_vertical,
        tie_side=_SIDES[tie],
        fixed_nav_gain=fixed_n,
        fixed_b1_per_s=fixed_b1,
        fixed_side=None if side is None else _SIDES[side],
    )
