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

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from companion.core.avoider import Logic
from companion.evaluation.baselines import PerpendicularEscape, Unequipped
from companion.evaluation.closed_loop import SimAutopilot, avoider_config
from companion.evaluation.encounters import (
    Encounter,
    EncounterModel,
    EncounterModelError,
    draw_encounter,
    encounter_model_from_dict,
)
from companion.evaluation.metrics import RunMetrics, Volume, run_metrics
from companion.schema.yamlfile import read_yaml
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
RISK_VOLUMES = ("standard", "small_uas")


class CampaignError(ValueError):
    """A campaign file that cannot be run, with the key at fault in its message."""


@dataclass(frozen=True)
class BaselineSettings:
    """How the compared logics are set up. Units in the names."""

    separation_margin_m: float = 0.0
    """Margin of paper, plain_pn and greedy_vo: 0, the protected circle itself, as the paper
    flies it (the margin is part of what angleshift adds)."""
    nav_gain: float = 4.0
    """N of paper and plain_pn (the paper's cases use 4)."""
    fail_distance_xy_m: float | None = None
    """perpendicular's horizontal fail distance; default the protected radius plus
    angleshift's margin."""
    fail_distance_z_m: float | None = None
    """perpendicular's vertical fail distance; default as the horizontal one."""
    fail_time_s: float | None = None
    """perpendicular's look-ahead; default angleshift's alert horizon."""
    recovery_s: float = 2.0
    """perpendicular resumes the mission after this long without a threat."""


@dataclass(frozen=True)
class Campaign:
    """Everything a campaign is run with."""

    model: EncounterModel
    small_uas_nmac: Volume = field(default_factory=lambda: Volume(10.0, 5.0))
    risk_volume: str = "standard"
    """Which NMAC volume the risk ratio counts: the standard 500 ft / 100 ft or the small-UAS
    one."""
    baselines: BaselineSettings = field(default_factory=BaselineSettings)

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


def _positive(section: Mapping, where: str, key: str, default, allow_zero=False):
    value = section.get(key, default)
    if value is None:
        return None
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < 0 or (value == 0 and not allow_zero):
        must = ">= 0" if allow_zero else "> 0"
        raise CampaignError(f"campaign: '{where}.{key}' = {value!r}: must be a number {must}")
    return float(value)


def _section(data: Mapping, key: str, allowed: set[str]) -> Mapping:
    section = data.get(key) or {}
    if not isinstance(section, Mapping):
        raise CampaignError(f"campaign: '{key}' = {section!r}: must be a mapping")
    for k in section:
        if k not in allowed:
            raise CampaignError(
                f"campaign: unknown key '{key}.{k}' (allowed: {', '.join(sorted(allowed))})"
            )
    return section


def campaign_from_dict(data: Mapping[str, Any], default_name: str = "campaign") -> Campaign:
    """Validate a parsed campaign document; raises CampaignError naming the key and the fix."""
    if not isinstance(data, Mapping):
        raise CampaignError(f"campaign: must be a mapping, got {data!r}")
    metrics = _section(
        data,
        "metrics",
        {"small_uas_nmac_horizontal_m", "small_uas_nmac_vertical_m", "risk_ratio_volume"},
    )
    base_keys = {f.name for f in fields(BaselineSettings)}
    baselines = _section(data, "baselines", base_keys)
    rest = {k: v for k, v in data.items() if k not in ("metrics", "baselines")}
    try:
        model = encounter_model_from_dict(rest, default_name)
    except EncounterModelError as exc:
        raise CampaignError(str(exc).replace("encounter model:", "campaign:", 1)) from None
    volume = metrics.get("risk_ratio_volume", "standard")
    if volume not in RISK_VOLUMES:
        raise CampaignError(
            f"campaign: 'metrics.risk_ratio_volume' = {volume!r}: must be one of "
            f"{', '.join(RISK_VOLUMES)}"
        )
    small = Volume(
        _positive(metrics, "metrics", "small_uas_nmac_horizontal_m", 10.0),
        _positive(metrics, "metrics", "small_uas_nmac_vertical_m", 5.0),
    )
    defaults = BaselineSettings()
    settings = BaselineSettings(
        separation_margin_m=_positive(
            baselines, "baselines", "separation_margin_m", defaults.separation_margin_m, True
        ),
        nav_gain=_positive(baselines, "baselines", "nav_gain", defaults.nav_gain),
        fail_distance_xy_m=_positive(baselines, "baselines", "fail_distance_xy_m", None),
        fail_distance_z_m=_positive(baselines, "baselines", "fail_distance_z_m", None),
        fail_time_s=_positive(baselines, "baselines", "fail_time_s", None),
        recovery_s=_positive(baselines, "baselines", "recovery_s", defaults.recovery_s, True),
    )
    if settings.nav_gain <= 2.0:
        raise CampaignError(
            f"campaign: 'baselines.nav_gain' = {settings.nav_gain}: must be > 2 (section 3.1)"
        )
    return Campaign(model=model, small_uas_nmac=small, risk_volume=volume, baselines=settings)


def load_campaign(target: str) -> Campaign:
    """A preset name (``small-uas``, ``fast-aircraft``) or a campaign YAML path."""
    path = Path(target)
    if not path.exists() and target in presets():
        path = presets()[target]
    hint = f" (or use a preset: {', '.join(presets())})"
    data = read_yaml(path, CampaignError, hint)
    try:
        return campaign_from_dict(data, default_name=path.stem)
    except CampaignError as exc:
        raise CampaignError(f"{path}: {exc}") from None


# ----- flying ----------------------------------------------------------------------------


def controller_for(logic: str, encounter: Encounter, campaign: Campaign):
    """A fresh controller of ``logic`` for one encounter."""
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
        raise CampaignError(f"unknown logic {logic!r} (known: {', '.join(LOGICS)})")
    kind = AVOIDER_LOGICS[logic]
    if kind is not Logic.ANGLESHIFT:
        cfg = replace(
            cfg,
            logic=kind,
            separation_margin_m=campaign.baselines.separation_margin_m,
            fixed_nav_gain=campaign.baselines.nav_gain,
        )
    return SimAutopilot(sc, cfg)


def _control(logic: str, result) -> tuple[np.ndarray, bool]:
    """Per-step mask of when the logic had the vehicle, and whether it gave it back."""
    ctrl = result.controller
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
)


def run_chunk(
    campaign: Campaign, seed: int, indices: Sequence[int], logics: Sequence[str] = LOGICS
) -> dict[str, Any]:
    """Fly encounters ``indices`` of the campaign seeded ``seed`` with each logic.

    Returns columns: ``index``, the first intruder's drawn geometry (``geometry``), and per
    logic one array per :class:`RunMetrics` field, in the order of ``indices``.
    """
    encounters = [draw_encounter(campaign.model, seed, int(i)) for i in indices]
    runs = [(lg, enc) for enc in encounters for lg in logics]
    results = simulate_batch(
        [enc.scenario for _, enc in runs],
        [controller_for(lg, enc, campaign) for lg, enc in runs],
    )
    per_logic: dict[str, list[RunMetrics]] = {lg: [] for lg in logics}
    for (lg, _), res in zip(runs, results, strict=True):
        mask, back = _control(lg, res)
        per_logic[lg].append(run_metrics(res, mask, back, campaign.small_uas_nmac))
    geometry = {
        "intruders": np.array([len(e.scenario.intruders) for e in encounters]),
        "horizontal_miss_m": np.array([e.horizontal_miss_m[0] for e in encounters]),
        "vertical_miss_m": np.array([e.vertical_miss_m[0] for e in encounters]),
        "time_to_cpa_s": np.array([e.time_to_cpa_s[0] for e in encounters]),
        "relative_heading_rad": np.array([e.relative_heading_rad[0] for e in encounters]),
        "ownship_speed_m_s": np.array([e.ownship_speed_m_s for e in encounters]),
        "intruder_speed_m_s": np.array([e.intruder_speed_m_s[0] for e in encounters]),
    }
    return {
        "index": np.asarray(indices, dtype=np.int64),
        "geometry": geometry,
        "logics": {
            lg: {f: np.array([getattr(m, f) for m in ms]) for f in METRIC_FIELDS}
            for lg, ms in per_logic.items()
        },
    }
