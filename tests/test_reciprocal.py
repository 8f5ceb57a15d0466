"""Reciprocal encounters: both aircraft run angleshift (an equipped intruder flown by its own
avoider in the simulator). Mirrored encounters must keep separation, turn by one convention
(head-on, both to the right, as the rules of the air say) and not oscillate; and a campaign
with equipped intruders is measured against the unequipped pair."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from companion.evaluation.campaign import load_campaign, run_chunk
from companion.evaluation.closed_loop import SimAutopilot, avoider_config
from companion.evaluation.metrics import course_rad, turn_reversals
from companion.evaluation.sensed import Sensed
from guidance.frames import heading_change_rad
from guidance.limits import VehicleLimits
from guidance.scenario import AvoidanceSettings, Body, Scenario
from guidance.sensing import PRESETS
from guidance.sim import simulate_batch
from guidance.track_filter import TrackFilterSettings

LIMITS = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=15.0, max_tangential_accel_m_s2=3.0)


def _mirrored(offset_m: float, speed_m_s: float = 10.0) -> Scenario:
    """Two vehicles head-on 600 m apart at the same speed, the other ``offset_m`` to the east."""
    return Scenario(
        name=f"mirrored-{offset_m:g}",
        duration_s=60.0,
        step_s=0.1,
        ownship=Body("A", np.array([0.0, 0.0, -80.0]), np.array([speed_m_s, 0.0, 0.0]), 5.0),
        intruders=(
            Body(
                "B",
                np.array([600.0, offset_m, -80.0]),
                np.array([-speed_m_s, 0.0, 0.0]),
                5.0,
                equipped=True,
            ),
        ),
        limits=LIMITS,
        avoidance=AvoidanceSettings(alert_horizon_s=20.0),
        velocity_time_constant_s=0.3,
    )


def _fly_both(sc: Scenario):
    seat = replace(sc, ownship=sc.intruders[0], intruders=(sc.ownship,))
    a = SimAutopilot(sc, avoider_config(sc))
    b = SimAutopilot(seat, avoider_config(seat))
    return simulate_batch([sc], [a], [{0: b}])[0], a, b


@pytest.mark.parametrize("offset_m", [0.0, 2.0, -2.0, 8.0])
def test_mirrored_head_on_encounters_keep_separation_without_oscillating(offset_m):
    res, a, b = _fly_both(_mirrored(offset_m))
    assert res.min_separation_m >= 10.0, res.min_separation_m  # the 10 m protected radius
    for pilot, vel in ((a, res.own_vel_m_s), (b, res.obs_vel_m_s[:, 0])):
        took = pilot.plans()
        assert took, "both must avoid"
        mask = np.array(pilot.commanding)  # an intruder's pilot is not asked at the last step
        reversals = turn_reversals(course_rad(vel[: len(mask)]), 0.1, mask)
        assert reversals <= 2, reversals
        assert res.load_factor_g.max() <= 0.5 + 1e-6
    if offset_m == 0.0:
        # Exactly head-on: both to the right (a positive heading shift is a right turn).
        assert a.plans()[0].plan.heading_shift_rad > 0.0
        assert b.plans()[0].plan.heading_shift_rad > 0.0
    # The two turns agree: they open the pass, they do not cancel.
    shift_a = heading_change_rad(res.own_vel_m_s[0], res.own_vel_m_s[250])
    shift_b = heading_change_rad(res.obs_vel_m_s[0, 0], res.obs_vel_m_s[250, 0])
    assert shift_a * shift_b > 0.0  # head-on, both right or both left in their own frames


def test_a_campaign_of_equipped_intruders_keeps_separation_against_the_unequipped_pair():
    campaign = load_campaign("small-uas-equipped")
    cols = run_chunk(campaign, 1, range(30), logics=("unequipped", "angleshift"))
    geometry = cols["geometry"]
    pair_lost = geometry["pair_min_clearance_m"] < 0.0
    assert pair_lost.sum() >= 10  # the reference: most of these would lose it unequipped
    ours = cols["logics"]["angleshift"]
    assert (ours["min_clearance_m"] >= 0.0).all()
    assert (ours["max_load_factor_g"] <= 0.5 + 1e-6).all()


def test_mirrored_encounters_seen_through_noise_follow_one_convention():
    """Each side sees the other through NACp 10 ADS-B: which side needs the smaller shift
    cannot be told within that uncertainty, so whoever avoids first turns right (the tie side)
    and separation is kept. (Under noise the two can still hand back and take over again in
    turn: that is not held here; the exact mirrored cases above hold the reversals.)"""
    receiver = TrackFilterSettings(position_sigma_m=4.1, velocity_sigma_m_s=0.4)
    for offset_m in (0.0, 2.0):
        for seed in range(4):
            sc = _mirrored(offset_m)
            sc = replace(sc, avoidance=replace(sc.avoidance, tracks=receiver))
            seat = replace(sc, ownship=sc.intruders[0], intruders=(sc.ownship,))
            a = SimAutopilot(sc, avoider_config(sc))
            b = SimAutopilot(seat, avoider_config(seat))
            sensor = PRESETS["nacp-10"]
            seen_a = Sensed(a, sensor, 1, np.random.default_rng(seed), receiver)
            seen_b = Sensed(b, sensor, 1, np.random.default_rng(100 + seed), receiver)
            res = simulate_batch([sc], [seen_a], [{0: seen_b}])[0]
            assert res.min_separation_m >= 10.0, (offset_m, seed, res.min_separation_m)
            # Whoever avoids turns right (one may see the other's turn open the pass first).
            assert a.plans() or b.plans(), (offset_m, seed)
            for pilot in (a, b):
                if pilot.plans():
                    assert pilot.plans()[0].plan.heading_shift_rad > 0.0, (offset_m, seed)


def test_an_intruder_that_turns_away_is_not_followed_round():
    # small-uas-equipped encounter 24: every intruder avoids too. Flying eq 13 on, the
    # ownship's command (v_rel + v_obs) took up each of the intruder's turns and the two turned
    # after each other until the ownship had turned round (180 degrees). Once the intruder's
    # turn leaves the course flown clear, that course is held instead.
    campaign = load_campaign("small-uas-equipped")
    cols = run_chunk(campaign, 1, range(24, 25), logics=("angleshift",))
    ours = cols["logics"]["angleshift"]
    assert ours["min_clearance_m"][0] >= 0.0
    assert np.degrees(ours["heading_shift_rad"][0]) < 30.0
    assert ours["turn_reversals"][0] <= 2
