"""Evaluation campaigns: the campaign file, and flying encounters with every compared logic.

A campaign file is an encounter model (``companion.evaluation.encounters``: ``encounter:``,
``limits:``, ``avoidance:``, ``step_s``, ...) plus ``metrics:`` (the small-UAS collision
volume, which volume the risk ratio counts) and ``baselines:`` (the settings of the logics
compared against). Two presets are shipped: ``small-uas`` and ``fast-aircraft``.

The avoider logics (``paper``, ``plain_pn``, ``greedy_vo``, ``angleshift``) are the daemon's
own decision code (``companion.core.avoider.step``) in
``companion.evaluation.closed_loop.SimAutopilot``; the others are in
``companion.evaluation.baselines``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from companion.core.avoider import Logic
from companion.evaluation.baselines import PerpendicularEscape, Unequipped
from companion.evaluation.closed_loop import SimAutopilot, avoider_config
from companion.evaluation.encounters import (
    Encounter,
    EncounterModel,
    draw_encounter,
    encounter_model,
    sensor_model,
)
from companion.evaluation.feasibility import Feasibility, feasibility
from companion.evaluation.metrics import (
    STANDARD_NMAC,
    RunMetrics,
    Volume,
    paths_in_volume,
    run_metrics,
)
from companion.evaluation.sensed import Sensed, SharedSensor, sensor_rng
from companion.schema.campaign import CampaignError, CampaignFile, parse_campaign
from companion.schema.sections import POSITION_SIGMA_MAX_M, VELOCITY_SIGMA_MAX_M_S
from companion.schema.yamlfile import file_label, read_yaml
from guidance.sensing import TrackSensor
from guidance.sim import simulate_batch

LOGICS = ("unequipped", "perpendicular", "plain_pn", "greedy_vo", "paper", "angleshift")
"""Every logic a campaign compares, in the order reports list them."""
AVOIDER_LOGICS = {
    "plain_pn": Logic.PLAIN_PN,
    "greedy_vo": Logic.GREEDY_VO,
    "paper": Logic.PAPER,
    "angleshift": Logic.ANGLESHIFT,
}
PRESET_DIR = Path(__file__).with_name("campaigns")


@dataclass(frozen=True)
class BaselineSettings:
    """How the compared logics are set up (a campaign file's ``baselines:``; the keys' defaults
    and bounds are in ``companion.schema.campaign``). Units in the names."""

    separation_margin_m: float
    """Margin of paper, plain_pn and greedy_vo: 0, the protected circle itself, as the paper
    flies it (the margin is part of what angleshift adds)."""
    nav_gain: float
    """N of paper and plain_pn (the paper's cases use 4)."""
    fail_distance_xy_m: float | None
    """perpendicular's horizontal fail distance; None: the protected radius plus
    angleshift's margin."""
    fail_distance_z_m: float | None
    """perpendicular's vertical fail distance; None: as the horizontal one."""
    fail_time_s: float | None
    """perpendicular's look-ahead; None: angleshift's alert horizon."""
    recovery_s: float
    """perpendicular resumes the mission after this long without a threat."""


@dataclass(frozen=True)
class Campaign:
    """Everything a campaign is run with."""

    model: EncounterModel
    small_uas_nmac: Volume
    risk_volume: str
    """Which NMAC volume the risk ratio counts: ``standard`` (500 ft / 100 ft) or
    ``small_uas``."""
    baselines: BaselineSettings

    @property
    def name(self) -> str:
        return self.model.name

    def fail_distances_m(self) -> tuple[float, float, float]:
        """perpendicular's (horizontal, vertical) fail distances and fail time."""
        b, m = self.baselines, self.model
        xy = b.fail_distance_xy_m
        if xy is None:
            xy = m.protected_radius_m + m.avoidance.separation_margin_m
        z = b.fail_distance_z_m if b.fail_distance_z_m is not None else xy
        t = b.fail_time_s if b.fail_time_s is not None else m.avoidance.alert_horizon_s
        return xy, z, t


def presets() -> dict[str, Path]:
    """Campaign files shipped with the package, by name."""
    return {p.stem: p for p in sorted(PRESET_DIR.glob("*.yaml"))}


def campaign_from_dict(
    data: Any, default_name: str = "campaign", where: str = "campaign"
) -> Campaign:
    """The campaign a parsed campaign document (from file ``where``) describes; a bad one
    raises CampaignError, one line naming the key, its value and what is allowed."""
    doc = _receiver_knows_its_sensor(parse_campaign(data, where), data)
    m, b = doc.metrics, doc.baselines
    return Campaign(
        model=encounter_model(doc, doc.name if doc.name is not None else default_name),
        small_uas_nmac=Volume(m.small_uas_nmac_horizontal_m, m.small_uas_nmac_vertical_m),
        risk_volume=m.risk_ratio_volume,
        baselines=BaselineSettings(
            separation_margin_m=b.separation_margin_m,
            nav_gain=b.nav_gain,
            fail_distance_xy_m=b.fail_distance_xy_m,
            fail_distance_z_m=b.fail_distance_z_m,
            fail_time_s=b.fail_time_s,
            recovery_s=b.recovery_s,
        ),
    )


def _receiver_knows_its_sensor(doc: CampaignFile, data: Any) -> CampaignFile:
    """``doc`` with its receiver assuming its sensor's errors (one standard deviation per
    horizontal axis, m and m/s) for each track sigma its ``avoidance:`` does not give: a
    receiver set to its traffic's accuracy, as the service's configuration asks. A campaign
    that measures a receiver set otherwise gives the keys in its file; a perfect sensor's
    tracks stay exact."""
    given = data.get("avoidance") if isinstance(data, dict) else None
    given = given if isinstance(given, dict) else {}
    s = sensor_model(doc)
    # The keys' own upper bounds: a sensor may be set worse.
    assumed = {
        "track_position_sigma_m": min(s.position_error_m, POSITION_SIGMA_MAX_M),
        "track_velocity_sigma_m_s": min(s.velocity_error_m_s, VELOCITY_SIGMA_MAX_M_S),
    }
    missing = {k: v for k, v in assumed.items() if k not in given}
    if not any(missing.values()):
        return doc
    return replace(doc, avoidance=replace(doc.avoidance, **missing))


def load_campaign(target: str) -> Campaign:
    """A preset name (``small-uas``, ``fast-aircraft``) or a campaign YAML path."""
    path = Path(target)
    if target in presets() and not path.exists():
        path = presets()[target]
    hint = f" (or use a preset: {', '.join(presets())})"
    data = read_yaml(path, CampaignError, hint)
    return campaign_from_dict(data, default_name=path.stem, where=file_label(path))


# ----- flying ----------------------------------------------------------------------------


def controller_for(
    logic: str,
    encounter: Encounter,
    campaign: Campaign,
    shared: dict[int, SharedSensor] | None = None,
):
    """A fresh controller of ``logic`` for one encounter, seeing the traffic through the
    campaign's sensor (``companion.evaluation.sensed``) unless that sensor is perfect. With
    ``shared`` (by encounter index), the logics of an encounter with no equipped intruder read
    one sensor: the same reports, made once a step instead of once a logic."""
    inner = _controller(logic, encounter, campaign)
    sensor = campaign.model.sensor
    if sensor.perfect:
        return inner
    count = len(encounter.scenario.intruders)
    # Every logic's receiver holds the tracks alike: as the campaign's avoidance assumes.
    receiver = encounter.scenario.avoidance.tracks
    rng = sensor_rng(encounter.seed, encounter.index)
    one = None
    if shared is not None and not any(b.equipped for b in encounter.scenario.intruders):
        one = shared.get(encounter.index)
        if one is None:
            one = shared[encounter.index] = SharedSensor(TrackSensor(sensor, count, rng, receiver))
    return Sensed(inner, sensor, count, rng, receiver, one)


def pilots_for(encounter: Encounter, campaign: Campaign) -> dict[int, Any]:
    """The controllers of the encounter's equipped intruders, by index: each runs angleshift
    with the campaign's avoidance and limits, from its own seat (the ownship and the other
    intruders its traffic), seeing them through its own seeded copy of the campaign's
    sensor. Fresh for each run: a pilot's state is its run's."""
    sc = encounter.scenario
    sensor = campaign.model.sensor
    pilots: dict[int, Any] = {}
    for k, body in enumerate(sc.intruders):
        if not body.equipped:
            continue
        others = (sc.ownship, *(b for j, b in enumerate(sc.intruders) if j != k))
        seat = replace(sc, name=f"{sc.name}-{body.id}", ownship=body, intruders=others)
        pilot: Any = SimAutopilot(seat, avoider_config(seat))
        if not sensor.perfect:
            rng = sensor_rng(encounter.seed, encounter.index, viewer=k + 1)
            pilot = Sensed(pilot, sensor, len(others), rng, sc.avoidance.tracks)
        pilots[k] = pilot
    return pilots


def _controller(logic: str, encounter: Encounter, campaign: Campaign):
    sc = encounter.scenario
    mission = sc.ownship.velocity_m_s.copy()
    cfg = avoider_config(sc)
    if logic == "unequipped":
        return Unequipped(mission)
    if logic == "perpendicular":
        xy, z, t = campaign.fail_distances_m()
        return PerpendicularEscape(
            mission_velocity_m_s=mission,
            limits=sc.limits,
            fail_distance_xy_m=xy,
            fail_distance_z_m=z,
            fail_time_s=t,
            recovery_s=campaign.baselines.recovery_s,
            velocity_time_constant_s=cfg.velocity_time_constant_s,
        )
    if logic not in AVOIDER_LOGICS:
        raise ValueError(f"unknown logic {logic!r} (known: {', '.join(LOGICS)})")
    kind = AVOIDER_LOGICS[logic]
    if kind is not Logic.ANGLESHIFT:
        cfg = replace(
            cfg,
            logic=kind,
            separation_margin_m=campaign.baselines.separation_margin_m,
            fixed_nav_gain=campaign.baselines.nav_gain,
        )
    return SimAutopilot(sc, cfg)


def scripted_paths(
    scenario, t_s: np.ndarray, obs_pos_m: np.ndarray, obs_vel_m_s: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The intruders' paths (steps, K, 3) as scripted: a run's, with each equipped intruder's
    replaced by its straight course as drawn."""
    equipped = [k for k, b in enumerate(scenario.intruders) if b.equipped]
    if not equipped:
        return obs_pos_m, obs_vel_m_s
    p, v = obs_pos_m.copy(), obs_vel_m_s.copy()
    for k in equipped:
        body = scenario.intruders[k]
        p[:, k] = body.position_m + t_s[:, None] * body.velocity_m_s
        v[:, k] = body.velocity_m_s
    return p, v


def _unequipped_pair(
    scenario, t_s: np.ndarray, paths_p: np.ndarray, campaign: Campaign
) -> tuple[float, bool, bool]:
    """The unequipped pair's least clearance (m), NMAC and small-UAS NMAC: the ownship on its
    initial velocity against the intruders' scripted paths (steps, K, 3)."""
    own = scenario.ownship.position_m + t_s[:, None] * scenario.ownship.velocity_m_s
    sep = np.linalg.norm(paths_p - own[:, None, :], axis=-1)
    clearance = float((sep - scenario.protected_radius_m[None, :]).min())
    nmac = paths_in_volume(own, paths_p, STANDARD_NMAC)
    return clearance, nmac, paths_in_volume(own, paths_p, campaign.small_uas_nmac)


def _control(logic: str, result) -> tuple[np.ndarray, bool]:
    """Per-step mask of when the logic had the vehicle, and whether it gave it back."""
    ctrl = result.controller
    if isinstance(ctrl, Sensed):
        ctrl = ctrl.inner
    if isinstance(ctrl, SimAutopilot):
        return np.array(ctrl.commanding, dtype=bool), ctrl.handed_back
    if isinstance(ctrl, PerpendicularEscape):
        return np.array([p == "avoiding" for p in result.phase]), not ctrl.avoiding
    return np.zeros(len(result.phase), dtype=bool), False


METRIC_FIELDS = tuple(f.name for f in fields(RunMetrics))
GEOMETRY_FIELDS = (
    "intruders",
    "horizontal_miss_m",
    "vertical_miss_m",
    "time_to_cpa_s",
    "relative_heading_rad",
    "ownship_speed_m_s",
    "intruder_speed_m_s",
    "feasible",
    "alert_s",
    "pair_min_clearance_m",
    "pair_nmac",
    "pair_small_nmac",
)
"""Per encounter: its drawn geometry, whether it was feasible, and how the unequipped pair
(the ownship on its course, every intruder as scripted, equipped ones straight) fared: the
reference of the risk ratios, the induced losses and the unnecessary alerts."""


def run_chunk(
    campaign: Campaign, seed: int, indices: Sequence[int], logics: Sequence[str] = LOGICS
) -> dict[str, Any]:
    """Fly encounters ``indices`` of the campaign seeded ``seed`` with each logic.

    Returns columns: ``index``, the first intruder's drawn geometry (``geometry``), and per
    logic one array per :class:`RunMetrics` field, in the order of ``indices``.
    """
    encounters = [draw_encounter(campaign.model, seed, int(i)) for i in indices]
    runs = [(lg, enc) for enc in encounters for lg in logics]
    shared: dict[int, SharedSensor] = {}
    results = simulate_batch(
        [enc.scenario for _, enc in runs],
        [controller_for(lg, enc, campaign, shared) for lg, enc in runs],
        [pilots_for(enc, campaign) for _, enc in runs],
    )
    per_logic: dict[str, list[RunMetrics]] = {lg: [] for lg in logics}
    verdicts: dict[int, Feasibility] = {}
    pairs: dict[int, tuple[float, bool, bool]] = {}
    for (lg, enc), res in zip(runs, results, strict=True):
        mask, back = _control(lg, res)
        per_logic[lg].append(run_metrics(res, mask, back, campaign.small_uas_nmac))
        if enc.index not in verdicts:
            # Scripted intruders fly the same whatever the ownship does: any run's paths will
            # do; an equipped one is judged on its course as drawn (had it not avoided).
            paths_p, paths_v = scripted_paths(enc.scenario, res.t_s, res.obs_pos_m, res.obs_vel_m_s)
            verdicts[enc.index] = feasibility(enc.scenario, paths_p, paths_v)
            pairs[enc.index] = _unequipped_pair(enc.scenario, res.t_s, paths_p, campaign)
    geometry = {
        "intruders": np.array([len(e.scenario.intruders) for e in encounters]),
        "horizontal_miss_m": np.array([e.horizontal_miss_m[0] for e in encounters]),
        "vertical_miss_m": np.array([e.vertical_miss_m[0] for e in encounters]),
        "time_to_cpa_s": np.array([e.time_to_cpa_s[0] for e in encounters]),
        "relative_heading_rad": np.array([e.relative_heading_rad[0] for e in encounters]),
        "ownship_speed_m_s": np.array([e.ownship_speed_m_s for e in encounters]),
        "intruder_speed_m_s": np.array([e.intruder_speed_m_s[0] for e in encounters]),
        "feasible": np.array([verdicts[e.index].feasible for e in encounters], dtype=bool),
        "alert_s": np.array([verdicts[e.index].start_s for e in encounters]),
        "pair_min_clearance_m": np.array([pairs[e.index][0] for e in encounters]),
        "pair_nmac": np.array([pairs[e.index][1] for e in encounters], dtype=bool),
        "pair_small_nmac": np.array([pairs[e.index][2] for e in encounters], dtype=bool),
    }
    return {
        "index": np.asarray(indices, dtype=np.int64),
        "geometry": geometry,
        "logics": {
            lg: {f: np.array([getattr(m, f) for m in ms]) for f in METRIC_FIELDS}
            for lg, ms in per_logic.items()
        },
    }
