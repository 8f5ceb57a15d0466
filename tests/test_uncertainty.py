"""A track's protected radius widened by how uncertain its position is
(guidance.track_filter): in the world the service decides on, in the avoider's threat test,
and in a campaign flown through a noisy sensor."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from companion.core.avoider import AvoiderConfig, AvoiderState, step
from companion.core.ingest import TrafficReport
from companion.core.scene import Ownship, Scene, Track, TrackSource, VehicleStatus
from companion.core.threats import conflicts, course_widening_m
from companion.evaluation.campaign import load_campaign, run_chunk
from guidance.frames import ned_to_geodetic
from guidance.limits import VehicleLimits
from guidance.track_filter import EXACT, TrackFilterSettings, approach_widening_m, widening_m
from tests.campaign_encounter import fly
from tests.test_obstacles import fix, world

TRACKS = TrackFilterSettings(
    position_sigma_m=4.0,
    velocity_sigma_m_s=1.0,
    acceleration_sigma_m_s2=0.5,
    acceleration_max_m_s2=0.5,
    time_sigma_s=0.0,
)


def test_the_world_widens_each_track_by_its_reports_age_and_not_the_obstacles():
    w = world(ownship_radius_m=5.0, intruder_radius_m=10.0, tracks=TRACKS)
    w.update(fix(10.0), 10.0)
    lat, lon, _ = ned_to_geodetic(np.array([500.0, 0.0, 0.0]), (47.0, 8.0, 500.0))
    # Reported with a tslc of 3 s at t = 10 s: dead-reckoned 3 s by the time of the scene.
    w.update(
        TrafficReport("A1", TrackSource.ADSB, float(lat), float(lon), 530.0, np.zeros(3), 3.0),
        10.0,
    )
    sc = w.scene(10.0)
    # 2 sigma of the report's 4 m and its velocity's 1 m/s for 3 s, and the most a 0.5 m/s^2
    # manoeuvre strays in 3 s.
    sigma = math.sqrt(16.0 + 9.0)
    assert sc.radius_m[0] == pytest.approx(15.0 + 2.0 * sigma + 0.5 * 0.5 * 3.0**2)


def test_a_filtered_track_grows_by_its_velocitys_error_until_its_closest_approach():
    # 2 sigma of a report's 1 m/s for the time until each closest approach on the ownship's
    # velocity: head-on 300 m off at 20 m/s closing, 15 s; far off, the horizon's 30 s; one
    # opening, none.
    own_p, own_v = np.zeros(3), np.array([10.0, 0.0, 0.0])
    pos = np.array([[300.0, 0.0, 0.0], [3000.0, 5.0, 0.0], [-50.0, 0.0, 0.0]])
    vel = np.array([[-10.0, 0.0, 0.0], [-10.0, 0.0, 0.0], [-5.0, 0.0, 0.0]])
    grown = approach_widening_m(pos, vel, own_p, own_v, TRACKS)
    np.testing.assert_allclose(grown, [2.0 * 1.0 * 15.0, 2.0 * 1.0 * 30.0, 0.0])


@pytest.mark.parametrize("index", [69571, 89398])
def test_a_velocity_error_that_drifts_with_the_position_is_covered_until_the_approach(index):
    # small-uas-noisy seed 1: the estimate 15-16 m off for ten seconds and its velocity 1 m/s
    # off (the sensor's errors drift together), the course held cleared it by 30-40 m while it
    # passed 10.7 m from the truth; widened by the position's error alone, the re-plan came
    # 1 s before the closest approach (69571: 2.1 m inside; 89398: 3.0 m).
    _, clearance = fly(index, "small-uas-noisy")
    assert clearance.min() > 0.0


def _scene(radius_m: float) -> Scene:
    own = Ownship(0.0, np.zeros(3), np.array([10.0, 0.0, 0.0]))
    # Passing 20 m to the side: outside the protected radius (15) of an exact track.
    track = Track("A1", np.array([300.0, 20.0, 0.0]), np.array([-8.0, 0.0, 0.0]), 10.0)
    return Scene.of(0.0, own, VehicleStatus(armed=True, mode="MISSION"), (track,), 5.0)


def test_a_track_that_may_be_closer_than_reported_is_a_threat():
    lim = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=15.0)
    cfg = AvoiderConfig(limits=lim, alert_confirm_s=0.0)
    exact = _scene(15.0)
    decision, _ = step(exact, AvoiderState(), cfg)
    assert decision.threat is None
    # The same track known to 4 m: its radius widened by 8 m, the pass at 20 m is a threat.
    wide = replace(_scene(15.0), radius_m=exact.radius_m + widening_m([4.0], [0.0], TRACKS))
    decision, _ = step(wide, AvoiderState(), cfg)
    assert decision.threat is not None and decision.threat.id == "A1"


WIDENING_KEEPS = [22, 55, 95, 101]
"""The encounters of seed 1's first 120 of ``small-uas-noisy`` that angleshift loses when it
takes the same noisy reports as exact (2.1, 0.9, 1.8 and 5.0 m inside): every one of the 120
is kept with the tracks filtered and widened."""


def test_widening_by_the_sensors_uncertainty_keeps_more_encounters_clear():
    noisy = load_campaign("small-uas-noisy")
    assert not noisy.model.avoidance.tracks.exact
    exact_avoidance = replace(noisy.model.avoidance, tracks=EXACT)
    exact = replace(noisy, model=replace(noisy.model, avoidance=exact_avoidance))
    clearance = {}
    for name, campaign in (("exact", exact), ("widened", noisy)):
        cols = run_chunk(campaign, 1, WIDENING_KEEPS, ("angleshift",))
        clearance[name] = cols["logics"]["angleshift"]["min_clearance_m"]
    assert np.all(clearance["exact"] < 0.0), clearance  # the same reports, taken as exact
    assert np.all(clearance["widened"] > 0.0), clearance


def test_a_track_lost_in_a_drop_out_is_still_avoided_when_the_plan_is_made_again():
    # small-uas-all seed 5, encounter 889: escaping intruder1 (no turn fitted), its reports
    # stopped for longer than the track timeout. Planned again without it (the world had
    # dropped it), the escape from intruder2 flew toward where intruder1 had flown on to, and
    # when its reports came back it was 2 s off: 6 m inside its protected radius.
    ctl, clearance = fly(889, "small-uas-all", seed=5)
    assert not any("intruder1 no longer heard" in d.reason for d in ctl.decisions)
    assert clearance.min() > 0.0


def test_a_track_first_heard_near_its_closest_approach_is_planned_for_at_once():
    # small-uas-noisy seed 1, encounter 9088: the third intruder's reports were lost for 11.8 s
    # from its first, and it was first held 2.5 s before its closest approach, while the plan
    # against the second was 0.6 s old. Waiting out replan_min_interval_s for it, the escape
    # passed 1.6 m inside its protected radius.
    ctl, clearance = fly(9088, "small-uas-noisy")
    plans = [d for d in ctl.decisions if d.action.value in ("take_over", "replan")]
    late = next(i for i, d in enumerate(plans) if "new threat intruder3" in d.reason)
    assert late > 0  # a plan before it, against the other intruders
    waited_s = plans[late].t_s - plans[late - 1].t_s
    assert waited_s < AvoiderConfig().replan_min_interval_s - 0.05  # a tick is 0.1 s
    assert clearance.min() > 0.0


def test_a_course_handed_back_to_is_judged_with_the_widening_it_carries():
    # Flying north away from a slow intruder ahead on the mission's leg east: on the present
    # course the two are opening, so the scene widens the intruder for no time to its closest
    # approach. Back on the leg it is overtaken 25 s from now, 35 m abeam, and its velocity's
    # error carried that far (2 sigma of 0.4 m/s: 20 m) puts the pass inside its radius and
    # the margin; judged with the present course's widening, the leg was clear.
    tracks = TrackFilterSettings(position_sigma_m=4.1, velocity_sigma_m_s=0.4)
    w = world(ownship_radius_m=5.0, intruder_radius_m=10.0, tracks=tracks)
    w.update(fix(10.0, vel=(8.0, 0.0, 0.0)), 10.0)
    lat, lon, _ = ned_to_geodetic(np.array([35.0, 150.0, 0.0]), (47.0, 8.0, 500.0))
    w.update(
        TrafficReport(
            "A1", TrackSource.ADSB, float(lat), float(lon), 530.0, np.array([0.0, 2.0, 0.0]), 0.0
        ),
        10.0,
    )
    sc = w.scene(10.0)
    leg = np.array([0.0, 8.0, 0.0])
    assert sc.uncertainty_m is not None and sc.uncertainty_m[0] < 10.0  # no approach widening
    assert course_widening_m(sc, leg, tracks) == pytest.approx([2.0 * 0.4 * 25.0], abs=0.5)
    assert not conflicts(sc, leg, 10.0, 30.0)
    assert conflicts(sc, leg, 10.0, 30.0, tracks)
    # An exact receiver widens nothing, on any course.
    assert course_widening_m(sc, leg, EXACT) == 0.0


def test_a_filtered_track_put_back_into_a_scene_of_no_other_keeps_its_uncertainty():
    # A filtered track lost while nothing else is heard: the scene it is put back into
    # (avoider._held) has no uncertainty of its own, and the track must keep its own.
    w = world(ownship_radius_m=5.0, intruder_radius_m=10.0, tracks=TRACKS)
    w.update(fix(10.0, vel=(8.0, 0.0, 0.0)), 10.0)
    empty = w.scene(10.0)
    assert empty.count == 0 and empty.uncertainty_m is None
    held = empty.with_rows(
        ["A1"],
        np.zeros((1, 3)),
        np.zeros((1, 3)),
        np.array([24.0]),
        np.array([9.0]),
        [TrackSource.ADSB],
        [1],
    )
    assert held.uncertainty_m is not None and held.uncertainty_m.tolist() == [9.0]
    # Exact tracks put back into it stay exact.
    exact = empty.with_rows(
        ["A1"],
        np.zeros((1, 3)),
        np.zeros((1, 3)),
        np.array([15.0]),
        np.zeros(1),
        [TrackSource.ADSB],
        [1],
    )
    assert exact.uncertainty_m is None
