"""The track filter (guidance.track_filter): exact reports as before, noisy ones smoothed with an
honest uncertainty; and the same filter in the service's world and the campaign's receiver."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from companion.core.ingest import TrafficReport
from companion.core.scene import TrackSource
from guidance.frames import ned_to_geodetic
from guidance.sensing import PRESETS, TrackSensor
from guidance.track_filter import (
    EXACT,
    TrackFilter,
    TrackFilterSettings,
    position_sigma_m,
    predicted_rows,
    predicted_variance,
    widening_m,
    widening_rows_m,
)
from tests.test_obstacles import ORIGIN, fix, world

NOISY = TrackFilterSettings(position_sigma_m=4.0, velocity_sigma_m_s=0.5, time_sigma_s=0.0)


def test_an_exact_report_is_the_truth_and_an_older_one_is_not_fused():
    f = TrackFilter(EXACT, 10.0, np.array([100.0, 0.0, 0.0]), np.array([-5.0, 0.0, 0.0]))
    assert f.update(11.0, np.array([95.0, 1.0, 0.0]), np.array([-5.0, 1.0, 0.0]))
    assert f.position_m.tolist() == [95.0, 1.0, 0.0] and f.velocity_m_s.tolist() == [-5, 1, 0]
    assert not f.update(10.5, np.array([0.0, 0.0, 0.0]), np.zeros(3))  # dated before: kept
    assert f.t_s == 11.0 and f.position_m.tolist() == [95.0, 1.0, 0.0]
    # No velocity reported: the last two positions give it.
    assert f.update(12.0, np.array([90.0, 2.0, 0.0]), None)
    np.testing.assert_allclose(f.velocity_m_s, [-5.0, 1.0, 0.0])
    assert position_sigma_m([f], np.array([3.0]), EXACT).tolist() == [0.0]


def _straight_reports(settings, steps=60, seed=3):
    """A track flying north at 10 m/s reported at 1 Hz with white errors of 4 m and 0.5 m/s."""
    rng = np.random.default_rng(seed)
    truth_v = np.array([10.0, 0.0, 0.0])
    f = None
    raw, filtered, inside = [], [], 0
    for i in range(steps):
        t = float(i)
        truth = truth_v * t
        z = truth + rng.normal(0.0, 4.0, 3) * [1, 1, 2]
        zv = truth_v + rng.normal(0.0, 0.5, 3) * [1, 1, 0.5]
        if f is None:
            f = TrackFilter(settings, t, z, zv)
        else:
            f.update(t, z, zv)
        if i >= 10:  # converged
            raw.append(np.hypot(*(z - truth)[:2]))
            err = f.position_m - truth
            filtered.append(np.hypot(*err[:2]))
            sigma = float(position_sigma_m([f], np.zeros(1), settings)[0])
            inside += abs(err[0]) < 2 * sigma and abs(err[1]) < 2 * sigma
    return np.array(raw), np.array(filtered), inside / (steps - 10)


def test_white_errors_are_smoothed_and_the_stated_uncertainty_covers_the_error():
    raw, filtered, covered = _straight_reports(NOISY)
    assert np.sqrt(np.mean(filtered**2)) < 0.7 * np.sqrt(np.mean(raw**2))
    # Never stated better than one report: the 2-sigma box holds the error nearly always.
    assert covered >= 0.9


def test_the_uncertainty_grows_while_a_track_is_not_reported():
    f = TrackFilter(NOISY, 0.0, np.zeros(3), np.array([10.0, 0.0, 0.0]))
    sigma = position_sigma_m([f] * 3, np.array([0.0, 2.0, 5.0]), NOISY)
    assert sigma[0] == pytest.approx(4.0)  # one report's accuracy
    assert sigma[0] < sigma[1] < sigma[2]
    # Its velocity's error (0.5 m/s) carried over 5 s.
    assert sigma[2] == pytest.approx(math.sqrt(16 + 25 * 0.25), rel=1e-9)
    # Widened by 2 sigma and by the most an intruder at 5 m/s^2 strays in that time.
    age = np.array([0.0, 2.0, 5.0])
    want = 2 * sigma + 0.5 * 5.0 * age**2
    assert widening_m(sigma, age, NOISY).tolist() == pytest.approx(want.tolist())


def test_an_unheard_track_is_widened_by_a_bound_not_by_white_noise_held_the_whole_gap():
    # 4.5 s unheard: two sigma with the white acceleration (3 m/s^2) held over the gap would
    # be 61 m; the estimate's own two sigma plus the 51 m an intruder at half a g can stray
    # from its dead reckoning are 60 m.
    f = TrackFilter(NOISY, 0.0, np.zeros(3), np.array([10.0, 0.0, 0.0]))
    age = np.array([4.5])
    widening = float(widening_m(position_sigma_m([f], age, NOISY), age, NOISY)[0])
    carried = 2 * math.sqrt(16 + 4.5**2 * 0.25)
    assert widening == pytest.approx(carried + 0.5 * 5.0 * 4.5**2)
    assert 55.0 < widening < 2 * math.sqrt(16 + 4.5**2 * 0.25 + 9 * 4.5**4 / 4)
    # The bound is a setting: an intruder that cannot manoeuvre widens by the error alone.
    still = replace(NOISY, acceleration_max_m_s2=0.0)
    assert float(widening_m(np.array([4.0]), age, still)[0]) == pytest.approx(8.0)


def test_a_turning_track_is_followed():
    s = TrackFilterSettings(position_sigma_m=4.0, velocity_sigma_m_s=0.5, time_sigma_s=0.0)
    rng = np.random.default_rng(5)
    f = None
    speed, rate = 10.0, math.radians(6.0)  # 6 deg/s: 1 m/s^2 of turn
    errors = []
    for i in range(40):
        t = float(i)
        heading = rate * max(t - 10.0, 0.0)
        vel = speed * np.array([math.cos(heading), math.sin(heading), 0.0])
        if t <= 10.0:
            pos = np.array([speed * t, 0.0, 0.0])
        else:
            r = speed / rate
            pos = np.array([100.0 + r * math.sin(heading), r * (1 - math.cos(heading)), 0.0])
        z, zv = pos + rng.normal(0, 4.0, 3), vel + rng.normal(0, 0.5, 3)
        if f is None:
            f = TrackFilter(s, t, z, zv)
        else:
            f.update(t, z, zv)
        if t > 15.0:
            errors.append(float(np.hypot(*(f.velocity_m_s - vel)[:2])))
    assert max(errors) < 1.5  # m/s: it follows the turn, not the straight line it had


def test_a_position_only_report_still_gives_a_velocity():
    f = TrackFilter(NOISY, 0.0, np.zeros(3), None)
    for i in range(1, 15):
        f.update(float(i), np.array([8.0 * i, 0.0, 0.0]), None)
    assert f.velocity_m_s[0] == pytest.approx(8.0, abs=0.5)


def _report(north_m, age_s=0.0, vel=(0.0, 0.0, 0.0)):
    lat, lon, _ = ned_to_geodetic(np.array([north_m, 0.0, 0.0]), ORIGIN)
    return TrafficReport(
        "A1", TrackSource.ADSB, float(lat), float(lon), 530.0, np.array(vel, float), age_s
    )


def test_the_world_filters_its_tracks_and_says_how_uncertain_each_is():
    w = world(ownship_radius_m=5.0, intruder_radius_m=10.0, tracks=NOISY)
    w.update(fix(10.0), 10.0)
    w.update(_report(500.0, vel=(-10.0, 0.0, 0.0)), 10.0)
    w.update(_report(496.0, vel=(-10.0, 0.0, 0.0)), 11.0)  # 6 m off where it should be
    sc = w.scene(11.0)
    assert 490.0 < sc.position_m[0, 0] < 496.0  # between the prediction and the report
    assert sc.uncertainty_m is not None and sc.uncertainty_m[0] >= 8.0
    assert sc.radius_m[0] == pytest.approx(15.0 + sc.uncertainty_m[0])
    # A report dated before the one held is not fused.
    w.update(_report(0.0, age_s=2.0, vel=(-10.0, 0.0, 0.0)), 11.5)
    assert w.out_of_date == 1 and w.scene(11.5).position_m[0, 0] > 480.0
    # Exact tracks (the default): the report itself, no uncertainty.
    exact = world()
    exact.update(fix(10.0), 10.0)
    exact.update(_report(500.0), 10.0)
    assert exact.scene(10.0).uncertainty_m is None


def test_the_campaigns_receiver_filters_with_the_same_code():
    truth_p = np.array([[0.0, 0.0, 0.0]])
    truth_v = np.array([[10.0, 0.0, 0.0]])
    model = PRESETS["nacp-10"]
    receiver = TrackFilterSettings(position_sigma_m=4.1, velocity_sigma_m_s=0.4)
    raw = TrackSensor(model, 1, np.random.default_rng(2))
    filtered = TrackSensor(model, 1, np.random.default_rng(2), receiver)
    jumps = {"raw": [], "filtered": []}
    last = {}
    for i in range(600):
        t = i * 0.1
        for name, sensor in (("raw", raw), ("filtered", filtered)):
            held = sensor.observe(t, truth_p + truth_v * t, truth_v)
            if len(held.rows):
                if name in last:
                    jumps[name].append(float(np.linalg.norm(held.position_m[0] - last[name])))
                last[name] = held.position_m[0]
                if name == "filtered":
                    assert held.widening_m[0] >= 2 * 4.1  # two sigma of one report
                else:
                    assert held.widening_m[0] == 0.0
    # What the avoider sees moves more steadily: smaller jumps from report to report.
    assert np.percentile(jumps["filtered"], 99) < 0.8 * np.percentile(jumps["raw"], 99)


def test_a_report_that_states_its_accuracy_is_taken_at_its_word():
    # Exact settings (the default), but a Remote ID report says 6 m and 1 m/s (1 sigma).
    w = world(ownship_radius_m=5.0, intruder_radius_m=10.0)
    w.update(fix(10.0), 10.0)
    lat, lon, _ = ned_to_geodetic(np.array([500.0, 0.0, 0.0]), ORIGIN)
    said = TrafficReport(
        "RID1",
        TrackSource.REMOTE_ID,
        float(lat),
        float(lon),
        530.0,
        np.array([-10.0, 0.0, 0.0]),
        0.0,
        horizontal_accuracy_m=6.0,
        speed_accuracy_m_s=1.0,
    )
    w.update(said, 10.0)
    w.update(_report(400.0), 10.0)  # an ADS-B track beside it, exact as configured
    sc = w.scene(10.0)
    rid, adsb = sc.ids.index("RID1"), sc.ids.index("A1")
    assert sc.uncertainty_m is not None
    # 2 sigma of its 6 m and of its date's 0.29 s at 10 m/s.
    assert sc.uncertainty_m[rid] == pytest.approx(2.0 * math.hypot(6.0, 10.0 * 0.29))
    assert sc.uncertainty_m[adsb] == 0.0 and sc.radius_m[adsb] == 15.0
    # It grows while the track goes unreported, by its stated velocity error among the rest.
    later = w.scene(13.0)
    assert later.uncertainty_m[later.ids.index("RID1")] > sc.uncertainty_m[rid] + 2 * 1.0


def test_the_compiled_sigma_is_the_predicted_covariance_bit_for_bit():
    # position_sigma_m's kernel against predicted_variance, the filter's own prediction.
    rng = np.random.default_rng(4)
    settings = TrackFilterSettings(position_sigma_m=8.0, velocity_sigma_m_s=1.5)
    filters = []
    for _ in range(200):
        f = TrackFilter(settings, 0.0, rng.uniform(-500, 500, 3), rng.uniform(-15, 15, 3))
        for t in np.cumsum(rng.uniform(0.2, 2.0, int(rng.integers(0, 6)))):
            f.update(float(t), rng.uniform(-500, 500, 3), rng.uniform(-15, 15, 3))
        filters.append(f)
    age = rng.uniform(-0.5, 8.0, len(filters))
    got = position_sigma_m(filters, age, settings)
    variance = np.array([f.variance for f in filters])
    # No acceleration over the age: the manoeuvre meanwhile is widening_m's bound.
    still = replace(settings, acceleration_sigma_m_s2=0.0)
    ahead = predicted_variance(variance, np.maximum(age, 0.0), still)
    floor = np.array([f.floor_m for f in filters])
    want = np.sqrt(np.maximum(np.maximum(ahead[:, 0, 0], ahead[:, 1, 0]), floor**2))
    assert np.array_equal(got, want)


def test_held_estimates_are_predicted_and_widened_in_one_pass_as_the_array_calls_do():
    # The campaign's sensor predicts every held estimate to each step (guidance.sensing): one
    # compiled pass, the same figures bit for bit as the numpy expression and widening_rows_m.
    rng = np.random.default_rng(5)
    for _ in range(200):
        k = int(rng.integers(0, 7))
        pos, vel = rng.uniform(-500, 500, (k, 3)), rng.uniform(-20, 20, (k, 3))
        dated = rng.uniform(0.0, 10.0, k)
        now = float(rng.uniform(0.0, 12.0))
        filtered = rng.random(k) < 0.7
        m = int(filtered.sum())
        root = rng.normal(0.0, 3.0, (m, 3, 3))
        variance = np.abs(root) + 1.0
        floor = rng.uniform(0.5, 5.0, m)
        got_pos, got_widening = predicted_rows(
            pos, vel, dated, now, filtered, variance, floor, 2.0, 1.5
        )
        ages = now - dated
        np.testing.assert_array_equal(got_pos, pos + vel * ages[:, None])
        want = np.zeros(k)
        if m:
            s = TrackFilterSettings(
                position_sigma_m=4.0, velocity_sigma_m_s=0.5, sigmas=2.0, acceleration_max_m_s2=1.5
            )
            want[filtered] = widening_rows_m(variance, floor, ages[filtered], s)
        np.testing.assert_array_equal(got_widening, want)
