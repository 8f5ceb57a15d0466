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
from dataclasses import dataclass, replace

import numpy as np

from companion.schema.campaign import CampaignFile
from companion.schema.mapping import avoidance_settings
from guidance.limits import VehicleLimits
from guidance.scenario import AvoidanceSettings, Body, Manoeuvre, Scenario
from guidance.sensing import PERFECT, PRESETS, SensorModel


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
class ManoeuvreModel:
    """How intruders manoeuvre during an encounter (a campaign's ``intruder_manoeuvres:``):
    a ``share`` of them do, each starting manoeuvres at ``per_minute`` a minute (Poisson) over
    the encounter, each manoeuvre a turn (sign drawn, or toward the ownship for a
    ``toward_ownship_share`` of them), a climb rate and an along-track acceleration held for
    its duration. Units in the names; rates in radians."""

    share: float = 0.0
    per_minute: float = 2.0
    duration_s: Interval = Interval(3.0, 10.0)
    turn_rate_rad_s: Interval = Interval(5.0 * math.pi / 180.0, 15.0 * math.pi / 180.0)
    climb_rate_m_s: Interval = Interval(0.0, 0.0)
    speed_change_m_s2: Interval = Interval(0.0, 0.0)
    toward_ownship_share: float = 0.0


MANOEUVRE_STREAM = 2
"""An encounter's random stream for its intruders' manoeuvres: (seed, (index, 2)), apart from
the geometry's, so that adding manoeuvres leaves every encounter's geometry as drawn."""
EQUIPPED_STREAM = 3
"""... and for which intruders are equipped: (seed, (index, 3))."""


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
    sensor: SensorModel = PERFECT
    """How every logic sees the traffic (``guidance.sensing``)."""
    manoeuvres: ManoeuvreModel = ManoeuvreModel()
    equipped_share: float = 0.0
    """The share of intruders that run the avoidance themselves (``Body.equipped``)."""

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
    seed: int = 0
    """The campaign seed it was drawn with (its sensor's stream is seeded by it)."""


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
    duration = max(tcpa) + model.tail_s
    if model.manoeuvres.share > 0.0:
        bodies = _manoeuvring(model, seed, index, bodies, own_p, own_v, duration)
    if model.equipped_share > 0.0:
        rng = np.random.default_rng(
            np.random.SeedSequence(seed, spawn_key=(index, EQUIPPED_STREAM))
        )
        # An equipped intruder flies its mission straight, and avoids like the ownship.
        bodies = [
            replace(b, manoeuvres=(), equipped=True) if rng.random() < model.equipped_share else b
            for b in bodies
        ]
    scenario = Scenario(
        name=f"{model.name}-{seed}-{index}",
        duration_s=duration,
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
        seed=seed,
    )


def _manoeuvring(
    model: EncounterModel,
    seed: int,
    index: int,
    bodies: list[Body],
    own_p: np.ndarray,
    own_v: np.ndarray,
    duration_s: float,
) -> list[Body]:
    """The bodies with the manoeuvres ``model.manoeuvres`` draws for them."""
    mm = model.manoeuvres
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, MANOEUVRE_STREAM)))
    band = (model.intruder_speed_m_s.low, model.intruder_speed_m_s.high)
    out = []
    for body in bodies:
        if rng.random() >= mm.share:
            out.append(body)
            continue
        count = int(rng.poisson(mm.per_minute * duration_s / 60.0))
        starts = np.sort(rng.uniform(0.0, duration_s, count))
        moves = []
        for start in starts:
            rate = mm.turn_rate_rad_s.draw(rng)
            if rng.random() < mm.toward_ownship_share:
                # Toward where the ownship will be on its course (the intruder's own course
                # as drawn): the side of its velocity that point is on.
                to_own = (own_p + own_v * start) - (body.position_m + body.velocity_m_s * start)
                v = body.velocity_m_s
                side = 1.0 if v[0] * to_own[1] - v[1] * to_own[0] >= 0.0 else -1.0
            else:
                side = 1.0 if rng.random() < 0.5 else -1.0
            climb = mm.climb_rate_m_s.draw(rng)
            moves.append(
                Manoeuvre(
                    start_s=float(start),
                    duration_s=mm.duration_s.draw(rng),
                    turn_rate_rad_s=side * rate,
                    climb_rate_m_s=climb if mm.climb_rate_m_s != Interval(0.0, 0.0) else None,
                    accel_m_s2=mm.speed_change_m_s2.draw(rng),
                    speed_band_m_s=band,
                )
            )
        out.append(replace(body, manoeuvres=tuple(moves)))
    return out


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
        sensor=sensor_model(doc),
        manoeuvres=manoeuvre_model(doc),
        equipped_share=e.equipped_share,
    )


def sensor_model(doc: CampaignFile) -> SensorModel:
    """The sensor a campaign's ``sensor:`` names: its preset, with any number set apart."""
    s = doc.sensor
    base = PRESETS[s.preset]
    changes = {
        f: getattr(s, f)
        for f in (
            "update_rate_hz",
            "position_error_m",
            "vertical_error_m",
            "velocity_error_m_s",
            "error_correlation_s",
            "latency_s",
            "latency_spread_s",
            "dropout_probability",
            "dropout_burst_s",
            "track_timeout_s",
        )
        if getattr(s, f) is not None
    }
    if not changes:
        return base
    name = base.name + " (" + ", ".join(f"{k} {v:g}" for k, v in changes.items()) + ")"
    imperfect = set(changes) - {"update_rate_hz", "track_timeout_s"}
    if base.perfect and imperfect and "update_rate_hz" not in changes:
        # "perfect" with an error set: reported at every step of the simulator.
        changes["update_rate_hz"] = 1.0 / doc.step_s
    return replace(base, name=name, **changes)


def manoeuvre_model(doc: CampaignFile) -> ManoeuvreModel:
    """The intruders' manoeuvres a campaign's ``intruder_manoeuvres:`` describes."""
    m = doc.intruder_manoeuvres
    return ManoeuvreModel(
        share=m.share,
        per_minute=m.per_minute,
        duration_s=_interval(m.duration_s),
        turn_rate_rad_s=_interval(m.turn_rate_deg_s, _DEG),
        climb_rate_m_s=_interval(m.climb_rate_m_s),
        speed_change_m_s2=_interval(m.speed_change_m_s2),
        toward_ownship_share=m.toward_ownship_share,
    )
