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
from dataclasses import dataclass

import numpy as np

from companion.schema.campaign import CampaignFile
from companion.schema.mapping import avoidance_settings
from guidance.limits import VehicleLimits
from guidance.scenario import AvoidanceSettings, Body, Scenario


class EncounterModelError(ValueError):
    """An encounter model that cannot be drawn from: the message says which range to widen."""


@dataclass(frozen=True)
class Interval:
    """A closed range [low, high] drawn uniformly (low == high: a constant)."""

    low: float
    high: float

    def draw(self, rng: np.random.Generator) -> float:
        return float(self.low if self.low == self.high else rng.uniform(self.low, self.high))


@dataclass(frozen=True)
class EncounterModel:
    """Ranges every encounter is drawn from (a campaign file's ``encounter:`` section and its
    simulator settings; the keys' defaults and bounds are in ``companion.schema.campaign``).
    Units in the names."""

    name: str
    step_s: float
    tail_s: float
    """Flown after the last closest approach, so that the hand-back is seen."""
    velocity_time_constant_s: float
    intruder_count: tuple[int, int]
    ownship_speed_m_s: Interval
    ownship_climb_rate_m_s: Interval
    ownship_heading_rad: Interval
    intruder_speed_m_s: Interval
    intruder_climb_rate_m_s: Interval
    relative_heading_rad: Interval
    """Intruder heading minus ownship heading."""
    horizontal_miss_m: Interval
    """Unequipped horizontal miss distance, unsigned (the side is drawn)."""
    vertical_miss_m: Interval
    """Unequipped intruder height above the ownship at horizontal closest approach, m."""
    time_to_cpa_s: Interval
    ownship_radius_m: float
    intruder_radius_m: float
    altitude_m: float
    min_start_range_m: float | None
    """An intruder is redrawn if it would start closer than this (a slow overtaker can take
    TCPA to close from inside the protected radius); None: twice the protected radius."""
    limits: VehicleLimits
    avoidance: AvoidanceSettings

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


# ----- from a campaign file ----------------------------------------------------------------

_DEG = math.pi / 180.0


def _interval(pair: tuple[float, float], scale: float = 1.0) -> Interval:
    return Interval(pair[0] * scale, pair[1] * scale)


def encounter_model(doc: CampaignFile, name: str) -> EncounterModel:
    """The encounter model a validated campaign file describes (degrees become radians);
    ``name`` is the campaign's."""
    e = doc.encounter
    return EncounterModel(
        name=name,
        step_s=doc.step_s,
        tail_s=doc.tail_s,
        velocity_time_constant_s=doc.velocity_time_constant_s,
        intruder_count=e.intruders,
        ownship_speed_m_s=_interval(e.ownship_speed_m_s),
        ownship_climb_rate_m_s=_interval(e.ownship_climb_rate_m_s),
        ownship_heading_rad=_interval(e.ownship_heading_deg, _DEG),
        intruder_speed_m_s=_interval(e.intruder_speed_m_s),
        intruder_climb_rate_m_s=_interval(e.intruder_climb_rate_m_s),
        relative_heading_rad=_interval(e.relative_heading_deg, _DEG),
        horizontal_miss_m=_interval(e.horizontal_miss_m),
        vertical_miss_m=_interval(e.vertical_miss_m),
        time_to_cpa_s=_interval(e.time_to_cpa_s),
        ownship_radius_m=e.ownship_radius_m,
        intruder_radius_m=e.intruder_radius_m,
        altitude_m=e.altitude_m,
        min_start_range_m=e.min_start_range_m,
        limits=doc.limits,
        avoidance=avoidance_settings(doc.avoidance),
    )
