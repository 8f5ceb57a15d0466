"""Random encounters in the manner of the uncorrelated encounter models used for DAA studies.

An encounter is drawn by its geometry at closest approach, not by its start: speeds, headings
and climb rates of the ownship and each intruder, then the horizontal miss distance (HMD, on a
random side), the vertical miss distance (VMD) and the time to closest approach (TCPA) of the
unequipped, straight-flying pair. The intruder's start is that closest-approach point flown
back by TCPA. Every encounter is drawn from its own generator, seeded by (seed, index), so a
campaign is the same whichever subset of it, in whichever order, on whichever machine runs it.

Frames: local NED metres with the ownship starting at (0, 0, -altitude); angles in radians
internally, degrees in the YAML (``*_deg`` keys).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from guidance.limits import VehicleLimits
from guidance.scenario import (
    AvoidanceSettings,
    Body,
    Scenario,
    ScenarioError,
    avoidance_from_dict,
    limits_from_dict,
)


class EncounterModelError(ValueError):
    """An encounter model that cannot be drawn from, with the key at fault in its message."""


@dataclass(frozen=True)
class Interval:
    """A closed range [low, high] drawn uniformly (low == high: a constant)."""

    low: float
    high: float

    def draw(self, rng: np.random.Generator) -> float:
        return float(self.low if self.low == self.high else rng.uniform(self.low, self.high))


@dataclass(frozen=True)
class EncounterModel:
    """Ranges every encounter is drawn from. Units in the names."""

    name: str = "encounters"
    step_s: float = 0.1
    tail_s: float = 15.0
    """Flown after the last closest approach, so that the hand-back is seen."""
    velocity_time_constant_s: float = 0.3
    intruder_count: tuple[int, int] = (1, 1)
    ownship_speed_m_s: Interval = Interval(5.0, 15.0)
    ownship_climb_rate_m_s: Interval = Interval(0.0, 0.0)
    ownship_heading_rad: Interval = Interval(0.0, 2 * math.pi)
    intruder_speed_m_s: Interval = Interval(3.0, 20.0)
    intruder_climb_rate_m_s: Interval = Interval(-2.0, 2.0)
    relative_heading_rad: Interval = Interval(-math.pi, math.pi)
    """Intruder heading minus ownship heading."""
    horizontal_miss_m: Interval = Interval(0.0, 40.0)
    """Unequipped horizontal miss distance, unsigned (the side is drawn)."""
    vertical_miss_m: Interval = Interval(-10.0, 10.0)
    """Unequipped intruder height above the ownship at horizontal closest approach, m."""
    time_to_cpa_s: Interval = Interval(30.0, 40.0)
    ownship_radius_m: float = 5.0
    intruder_radius_m: float = 10.0
    altitude_m: float = 100.0
    min_start_range_m: float | None = None
    """An intruder is redrawn if it would start closer than this (a slow overtaker can take
    TCPA to close from inside the protected radius); default twice the protected radius."""
    limits: VehicleLimits = field(default_factory=VehicleLimits)
    avoidance: AvoidanceSettings = field(default_factory=AvoidanceSettings)

    @property
    def protected_radius_m(self) -> float:
        """Combined protected radius of the ownship with one intruder, m."""
        return self.ownship_radius_m + self.intruder_radius_m

    @property
    def start_range_m(self) -> float:
        """The least distance an intruder starts at, m."""
        if self.min_start_range_m is not None:
            return self.min_start_range_m
        return 2.0 * self.protected_radius_m


@dataclass(frozen=True)
class Encounter:
    """One drawn encounter: the scenario to fly and the geometry it was drawn with (per
    intruder, in the order of ``scenario.intruders``)."""

    index: int
    scenario: Scenario
    horizontal_miss_m: tuple[float, ...]
    """Signed: positive when the intruder passes to the ownship's right."""
    vertical_miss_m: tuple[float, ...]
    time_to_cpa_s: tuple[float, ...]
    relative_heading_rad: tuple[float, ...]
    intruder_speed_m_s: tuple[float, ...]
    ownship_speed_m_s: float


_RELATIVE_SPEED_MIN_M_S = 0.5
"""Below this horizontal closing speed the miss distance is undefined: the draw is redone."""


def _heading(speed: float, heading: float, climb: float) -> np.ndarray:
    return np.array([speed * math.cos(heading), speed * math.sin(heading), -climb])


def draw_encounter(model: EncounterModel, seed: int, index: int) -> Encounter:
    """Encounter ``index`` of the campaign seeded ``seed`` (the same on every call)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))
    lo, hi = model.intruder_count
    count = int(rng.integers(lo, hi + 1))
    own_speed = model.ownship_speed_m_s.draw(rng)
    own_heading = model.ownship_heading_rad.draw(rng)
    own_v = _heading(own_speed, own_heading, model.ownship_climb_rate_m_s.draw(rng))
    own_p = np.array([0.0, 0.0, -model.altitude_m])
    bodies, hmd, vmd, tcpa, rel_h, speeds = [], [], [], [], [], []
    for k in range(count):
        for _ in range(100):
            speed = model.intruder_speed_m_s.draw(rng)
            rel_heading = model.relative_heading_rad.draw(rng)
            obs_v = _heading(
                speed, own_heading + rel_heading, model.intruder_climb_rate_m_s.draw(rng)
            )
            rel_v = obs_v - own_v  # intruder seen from the ownship
            miss = model.horizontal_miss_m.draw(rng) * (1.0 if rng.random() < 0.5 else -1.0)
            dz = model.vertical_miss_m.draw(rng)
            t_cpa = model.time_to_cpa_s.draw(rng)
            closing = math.hypot(rel_v[0], rel_v[1])
            if closing < _RELATIVE_SPEED_MIN_M_S:
                continue
            # At horizontal closest approach the relative position is normal to the relative
            # velocity; "right" is to the right of the ownship's own heading.
            h = rel_v[:2] / closing
            normal = np.array([-h[1], h[0]])
            right = np.array([-math.sin(own_heading), math.cos(own_heading)])
            if normal @ right < 0.0:
                normal = -normal
            rel_at_cpa = np.array([*(miss * normal), -dz])
            rel_start = rel_at_cpa - rel_v * t_cpa
            if float(np.linalg.norm(rel_start)) >= model.start_range_m:
                break
        else:
            raise EncounterModelError(
                f"encounter model '{model.name}': 100 draws in a row gave a horizontal closing "
                f"speed under {_RELATIVE_SPEED_MIN_M_S} m/s or a start closer than "
                f"{model.start_range_m:g} m; widen intruder_speed_m_s or relative_heading_deg"
            )
        bodies.append(
            Body(
                id=f"intruder{k + 1}",
                position_m=own_p + rel_start,
                velocity_m_s=obs_v,
                radius_m=model.intruder_radius_m,
            )
        )
        hmd.append(miss)
        vmd.append(dz)
        tcpa.append(t_cpa)
        rel_h.append(rel_heading)
        speeds.append(speed)
    scenario = Scenario(
        name=f"{model.name}-{seed}-{index}",
        duration_s=max(tcpa) + model.tail_s,
        step_s=model.step_s,
        ownship=Body("ownship", own_p, own_v, model.ownship_radius_m),
        intruders=tuple(bodies),
        limits=model.limits,
        avoidance=model.avoidance,
        velocity_time_constant_s=model.velocity_time_constant_s,
    )
    return Encounter(
        index=index,
        scenario=scenario,
        horizontal_miss_m=tuple(hmd),
        vertical_miss_m=tuple(vmd),
        time_to_cpa_s=tuple(tcpa),
        relative_heading_rad=tuple(rel_h),
        intruder_speed_m_s=tuple(speeds),
        ownship_speed_m_s=own_speed,
    )


# ----- the YAML ---------------------------------------------------------------------------

_RANGE_KEYS = {
    "ownship_speed_m_s": ("ownship_speed_m_s", 1.0, 0.0),
    "ownship_climb_rate_m_s": ("ownship_climb_rate_m_s", 1.0, None),
    "ownship_heading_deg": ("ownship_heading_rad", math.pi / 180.0, None),
    "intruder_speed_m_s": ("intruder_speed_m_s", 1.0, 0.0),
    "intruder_climb_rate_m_s": ("intruder_climb_rate_m_s", 1.0, None),
    "relative_heading_deg": ("relative_heading_rad", math.pi / 180.0, None),
    "horizontal_miss_m": ("horizontal_miss_m", 1.0, 0.0),
    "vertical_miss_m": ("vertical_miss_m", 1.0, None),
    "time_to_cpa_s": ("time_to_cpa_s", 1.0, 0.0),
}
_SCALAR_KEYS = {"ownship_radius_m", "intruder_radius_m", "altitude_m", "min_start_range_m"}
_TOP_KEYS = {
    "name",
    "step_s",
    "tail_s",
    "velocity_time_constant_s",
    "encounter",
    "limits",
    "avoidance",
}


def _fail(where: str, value: Any, must: str) -> EncounterModelError:
    return EncounterModelError(f"encounter model: '{where}' = {value!r}: {must}")


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _positive(data: Mapping, key: str, default: float, where: str) -> float:
    value = data.get(key, default)
    if not _finite(value) or value <= 0:
        raise _fail(f"{where}{key}", value, "must be a number > 0")
    return float(value)


def _interval(value: Any, where: str, scale: float, low: float | None) -> Interval:
    if _finite(value):
        value = [value, value]
    if not (isinstance(value, list | tuple) and len(value) == 2 and all(map(_finite, value))):
        raise _fail(where, value, "must be a number or [low, high]")
    a, b = float(value[0]), float(value[1])
    if a > b:
        raise _fail(where, value, "low must not exceed high")
    if low is not None and a < low:
        raise _fail(where, value, f"must be >= {low}")
    return Interval(a * scale, b * scale)


def encounter_model_from_dict(
    data: Mapping[str, Any], default_name: str = "encounters"
) -> EncounterModel:
    """Validate a parsed encounter-model document (the keys a campaign file shares with it);
    raises :class:`EncounterModelError` naming the key, the value and what is allowed."""
    if not isinstance(data, Mapping):
        raise EncounterModelError(f"encounter model: must be a mapping, got {data!r}")
    for key in data:
        if key not in _TOP_KEYS:
            raise EncounterModelError(
                f"encounter model: unknown key '{key}' (allowed: {', '.join(sorted(_TOP_KEYS))})"
            )
    enc = data.get("encounter") or {}
    if not isinstance(enc, Mapping):
        raise _fail("encounter", enc, "must be a mapping")
    allowed = set(_RANGE_KEYS) | _SCALAR_KEYS | {"intruders"}
    for key in enc:
        if key not in allowed:
            raise EncounterModelError(
                f"encounter model: unknown key 'encounter.{key}' "
                f"(allowed: {', '.join(sorted(allowed))})"
            )
    base = EncounterModel()
    kwargs: dict[str, Any] = {}
    for key, (attr, scale, low) in _RANGE_KEYS.items():
        if key in enc:
            kwargs[attr] = _interval(enc[key], f"encounter.{key}", scale, low)
    for key in _SCALAR_KEYS:
        if key in enc:
            kwargs[key] = _positive(enc, key, getattr(base, key), "encounter.")
    given = enc.get("intruders", list(base.intruder_count))
    count = given
    if isinstance(count, int) and not isinstance(count, bool):
        count = [count, count]
    ok = isinstance(count, list | tuple) and len(count) == 2
    ok = ok and all(isinstance(c, int) and not isinstance(c, bool) for c in count)
    if not ok or not 1 <= count[0] <= count[1]:
        raise _fail("encounter.intruders", given, "must be a count >= 1 or [min, max] counts")
    kwargs["intruder_count"] = (int(count[0]), int(count[1]))
    try:
        limits = limits_from_dict(data.get("limits") or {})
        avoidance = avoidance_from_dict(data.get("avoidance") or {})
    except ScenarioError as exc:
        raise EncounterModelError(str(exc).replace("scenario:", "encounter model:", 1)) from None
    tau = data.get("velocity_time_constant_s", base.velocity_time_constant_s)
    if not _finite(tau) or tau < 0:
        raise _fail("velocity_time_constant_s", tau, "must be a number >= 0")
    return EncounterModel(
        name=str(data.get("name", default_name)),
        step_s=_positive(data, "step_s", base.step_s, ""),
        tail_s=_positive(data, "tail_s", base.tail_s, ""),
        velocity_time_constant_s=float(tau),
        limits=limits,
        avoidance=avoidance,
        **kwargs,
    )
