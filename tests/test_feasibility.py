"""Whether an encounter could have been kept clear at all (companion.evaluation.feasibility),
and the campaign figures counted on it."""

from __future__ import annotations

import math

import numpy as np

from companion.evaluation.campaign import campaign_from_dict
from companion.evaluation.evaluate import run_local, summarise
from companion.evaluation.feasibility import feasibility, first_alert
from guidance.limits import VehicleLimits
from guidance.scenario import AvoidanceSettings, Body, Scenario

LIM = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=15.0)


def _scenario(intruder_p, intruder_v, seconds: float = 40.0) -> Scenario:
    return Scenario(
        name="t",
        duration_s=seconds,
        step_s=0.1,
        ownship=Body("own", np.array([0.0, 0.0, -50.0]), np.array([10.0, 0.0, 0.0]), 5.0),
        intruders=(Body("i1", np.array(intruder_p, float), np.array(intruder_v, float), 10.0),),
        limits=LIM,
        avoidance=AvoidanceSettings(alert_horizon_s=20.0, alert_confirm_s=0.5),
        velocity_time_constant_s=0.3,
    )


def _paths(sc: Scenario):
    t = np.arange(round(sc.duration_s / sc.step_s) + 1) * sc.step_s
    b = sc.intruders[0]
    pos = (b.position_m + b.velocity_m_s * t[:, None])[:, None, :]
    vel = np.broadcast_to(b.velocity_m_s, pos.shape).copy()
    return pos, vel


def test_a_head_on_seen_at_the_horizon_can_be_kept_clear():
    sc = _scenario([400.0, 2.0, -50.0], [-8.0, 0.0, 0.0])
    verdict = feasibility(sc, *_paths(sc))
    # Closing at 18 m/s from 400 m: alerted at the 20 s horizon, 2 s in, and turned clear.
    assert verdict.feasible and verdict.best_clearance_m >= 0.0
    assert verdict.start_s == first_alert(sc, *_paths(sc))[0] + 0.5
    assert 1.5 < verdict.start_s < 3.5


def test_an_intruder_that_appears_too_close_to_turn_from_is_not():
    # 40 m ahead closing at 25 m/s: the confirmed alert leaves about a second.
    sc = _scenario([40.0, 0.0, -50.0], [-15.0, 0.0, 0.0], seconds=10.0)
    verdict = feasibility(sc, *_paths(sc))
    assert not verdict.feasible and verdict.best_clearance_m < 0.0


def test_a_pair_that_never_conflicts_is_feasible_without_an_alert():
    sc = _scenario([0.0, 500.0, -50.0], [10.0, 0.0, 0.0])
    verdict = feasibility(sc, *_paths(sc))
    assert verdict.feasible and math.isinf(verdict.start_s)


def test_the_campaign_counts_losses_among_the_feasible_and_the_induced_ones():
    campaign = campaign_from_dict(
        {
            "encounter": {"intruders": 1, "time_to_cpa_s": [25, 30]},
            "limits": {"max_load_factor_g": 0.5, "max_speed_m_s": 15},
        }
    )
    cols = run_local(campaign, 3, 20, workers=1, logics=("unequipped", "angleshift"))
    summary = summarise(cols, campaign, 3, resamples=20)
    feasible = cols.geometry["feasible"]
    assert summary["feasible_fraction"] == feasible.mean() > 0.5
    los = cols.logics["angleshift"]["min_clearance_m"] < 0.0
    ref = cols.logics["unequipped"]["min_clearance_m"] < 0.0
    entry = summary["logics"]["angleshift"]
    assert entry["los_rate_feasible"] == (los & feasible).sum() / feasible.sum()
    assert entry["induced_los_rate"] == (los & ~ref).mean()
    assert summary["logics"]["unequipped"]["induced_los_rate"] == 0.0
