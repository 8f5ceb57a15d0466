"""The sensor model campaigns fly every logic through (guidance.sensing), the intruders'
manoeuvres, and the campaign keys that set them."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from companion.evaluation.campaign import campaign_from_dict, controller_for, load_campaign
from companion.evaluation.encounters import draw_encounter
from companion.evaluation.evaluate import rounded, run_local, summarise
from companion.evaluation.sensed import Sensed, SharedSensor
from companion.schema.campaign import CampaignError
from guidance.sensing import EPU_TO_SIGMA, PERFECT, PRESETS, SensorModel, TrackSensor
from guidance.sim import simulate, simulate_batch
from guidance.track_filter import TrackFilterSettings, position_sigma_m, widening_m


def _fly_sensor(model: SensorModel, seconds: float, dt: float = 0.1, seed: int = 3):
    """One track at rest at the origin, observed for ``seconds``: (held rows, positions)."""
    sensor = TrackSensor(model, 1, np.random.default_rng(seed))
    truth_p, truth_v = np.zeros((1, 3)), np.zeros((1, 3))
    out = []
    for i in range(round(seconds / dt)):
        rows, pos, _, _ = sensor.observe(i * dt, truth_p, truth_v)
        out.append((i * dt, rows, pos))
    return sensor, out


def test_the_perfect_sensor_hands_over_the_truth_itself():
    p, v = np.ones((2, 3)), np.zeros((2, 3))
    rows, pos, vel, _ = TrackSensor(PERFECT, 2, np.random.default_rng(0)).observe(0.0, p, v)
    assert rows.tolist() == [0, 1] and pos is p and vel is v
    assert PERFECT.perfect and not PRESETS["nacp-10"].perfect


def test_a_nacp_10_sensor_errs_as_its_category_says_and_reports_at_1_hz():
    model = replace(PRESETS["nacp-10"], error_correlation_s=0.0, dropout_probability=0.0)
    sensor, out = _fly_sensor(model, 2000.0, dt=0.5)
    assert sensor.reports == pytest.approx(2000, rel=0.01)
    # Held positions of a track at rest are its reported ones: the error itself.
    err = np.array([p[0] for _, r, p in out if len(r)])
    sigma = 10.0 / EPU_TO_SIGMA
    assert err[:, 0].std() == pytest.approx(sigma, rel=0.1)
    assert err[:, 1].std() == pytest.approx(sigma, rel=0.1)
    # 95 % of the horizontal errors within the category's bound (EPU 10 m).
    assert np.mean(np.hypot(err[:, 0], err[:, 1]) < 10.0) == pytest.approx(0.95, abs=0.02)


def test_a_drop_out_loses_a_burst_of_reports_and_a_long_one_drops_the_track():
    model = SensorModel(
        name="lossy",
        update_rate_hz=1.0,
        dropout_probability=0.1,
        dropout_burst_s=8.0,
        track_timeout_s=5.0,
    )
    sensor, out = _fly_sensor(model, 3000.0, dt=0.5)
    # A burst of 8 s mean after one report in ten: most reports are lost in bursts.
    assert 0.3 < sensor.lost / sensor.reports < 0.6
    held = np.array([len(r) for _, r, _ in out])
    assert 0.0 < held.mean() < 1.0  # the track is dropped during the long drop-outs
    assert set(held.tolist()) == {0, 1}


def test_a_late_report_is_dated_by_its_stated_age_and_dead_reckoned():
    model = SensorModel(name="late", update_rate_hz=1.0, latency_s=2.0)
    sensor = TrackSensor(model, 1, np.random.default_rng(1))
    vel = np.array([[10.0, 0.0, 0.0]])
    for i in range(60):
        t = i * 0.1
        rows, pos, _, _ = sensor.observe(t, vel * t, vel)
        if len(rows):
            # Reported 2 s ago at the position of then, dated 2 s ago: predicted to now.
            assert pos[0, 0] == pytest.approx(10.0 * t, abs=1e-9)
    assert sensor.reports >= 5


def test_the_same_seed_gives_the_same_reports():
    model = PRESETS["nacp-9"]
    a = _fly_sensor(model, 60.0, seed=9)[1]
    b = _fly_sensor(model, 60.0, seed=9)[1]
    assert all(
        ra.tolist() == rb.tolist() and np.array_equal(pa, pb)
        for (_, ra, pa), (_, rb, pb) in zip(a, b, strict=True)
    )


# ----- campaigns -------------------------------------------------------------------------

NOISY = {
    "name": "noisy",
    "encounter": {"intruders": [1, 2], "time_to_cpa_s": [25, 30]},
    "limits": {"max_load_factor_g": 0.5, "max_speed_m_s": 15},
    "sensor": {"preset": "nacp-10"},
    "intruder_manoeuvres": {"share": 1.0, "toward_ownship_share": 0.5},
}


def test_every_logic_of_an_encounter_sees_the_same_reports():
    campaign = campaign_from_dict(NOISY)
    enc = draw_encounter(campaign.model, 1, 4)
    seen = {}
    for logic in ("unequipped", "angleshift"):
        ctrl = controller_for(logic, enc, campaign)
        assert isinstance(ctrl, Sensed)
        log = []
        observe = ctrl.sensor.observe

        def spy(t, p, v, observe=observe, log=log):
            held = observe(t, p, v)
            log.append((t, held.rows.tolist(), held.position_m.round(9).tolist()))
            return held

        ctrl.sensor.observe = spy  # type: ignore[method-assign]
        simulate(enc.scenario, ctrl)
        seen[logic] = log
    # The ownship flies differently; what the sensor reports of the intruders does not.
    assert seen["unequipped"] == seen["angleshift"]


def test_manoeuvres_change_the_intruders_and_leave_the_geometry_as_drawn():
    straight = campaign_from_dict({**NOISY, "intruder_manoeuvres": {"share": 0.0}})
    turning = campaign_from_dict(NOISY)
    for i in range(5):
        a = draw_encounter(straight.model, 1, i)
        b = draw_encounter(turning.model, 1, i)
        assert a.horizontal_miss_m == b.horizontal_miss_m
        assert all(not x.manoeuvres for x in a.scenario.intruders)
        assert all(
            np.array_equal(x.position_m, y.position_m)
            for x, y in zip(a.scenario.intruders, b.scenario.intruders, strict=True)
        )
    moves = [
        m
        for i in range(20)
        for b in draw_encounter(turning.model, 1, i).scenario.intruders
        for m in b.manoeuvres
    ]
    assert moves and all(5.0 <= math.degrees(abs(m.turn_rate_rad_s)) <= 15.0 for m in moves)


def test_a_speed_change_stops_at_the_speed_band():
    campaign = campaign_from_dict(
        {
            **NOISY,
            "intruder_manoeuvres": {
                "share": 1.0,
                "per_minute": 30,
                "duration_s": 20,
                "turn_rate_deg_s": 0,
                "speed_change_m_s2": 2.0,
            },
        }
    )
    enc = draw_encounter(campaign.model, 1, 2)
    res = simulate(enc.scenario, controller_for("unequipped", enc, campaign))
    speed = np.hypot(res.obs_vel_m_s[..., 0], res.obs_vel_m_s[..., 1])
    lo, hi = campaign.model.intruder_speed_m_s.low, campaign.model.intruder_speed_m_s.high
    assert speed.max() <= hi + 1e-9 and speed.min() >= min(lo, speed[0].min()) - 1e-9
    assert speed.max() > speed[0].max() + 1.0  # it did speed up


def test_a_noisy_campaign_is_the_same_on_one_core_and_on_two():
    campaign = campaign_from_dict(NOISY)
    one = summarise(run_local(campaign, 5, 12, workers=1), campaign, 5, resamples=20)
    two = summarise(run_local(campaign, 5, 12, workers=2), campaign, 5, resamples=20)
    assert json.dumps(rounded(one), sort_keys=True) == json.dumps(rounded(two), sort_keys=True)


def test_the_shipped_presets_fly_their_sensors():
    assert load_campaign("small-uas").model.sensor.perfect
    noisy = load_campaign("small-uas-noisy").model
    assert noisy.sensor.name.startswith("nacp-10")
    assert load_campaign("small-uas-manoeuvring").model.manoeuvres.share > 0.0
    both = load_campaign("small-uas-all").model
    assert not both.sensor.perfect and both.manoeuvres.share > 0.0


def test_a_campaigns_receiver_assumes_its_sensors_errors_unless_its_file_says_otherwise():
    def tracks(doc):
        return campaign_from_dict(doc).model.avoidance.tracks

    assert tracks({}).exact and tracks({"sensor": {"preset": "perfect"}}).exact
    nacp9 = tracks({"sensor": {"preset": "nacp-9"}})
    assert nacp9.position_sigma_m == pytest.approx(30.0 / EPU_TO_SIGMA)
    assert nacp9.velocity_sigma_m_s == pytest.approx(3.0 / EPU_TO_SIGMA)
    set_apart = tracks({"sensor": {"preset": "nacp-10", "velocity_error_m_s": 2.0}})
    assert set_apart.velocity_sigma_m_s == 2.0
    # A receiver set otherwise is the file's to say: both keys 0, taken as exact; one key
    # given, the other is the sensor's.
    exact = {"track_position_sigma_m": 0, "track_velocity_sigma_m_s": 0}
    assert tracks({"sensor": {"preset": "nacp-10"}, "avoidance": exact}).exact
    one = tracks({"sensor": {"preset": "nacp-10"}, "avoidance": {"track_velocity_sigma_m_s": 0}})
    assert one.velocity_sigma_m_s == 0.0
    assert one.position_sigma_m == pytest.approx(10.0 / EPU_TO_SIGMA)
    assert tracks({"sensor": {"preset": "nacp-8", "position_error_m": 5000}}).position_sigma_m == (
        1000.0
    )


@pytest.mark.parametrize(
    ("section", "message"),
    [
        ({"sensor": {"preset": "nacp-7"}}, "'sensor.preset' = 'nacp-7': must be one of perfect"),
        ({"sensor": {"latency_s": -1}}, "'sensor.latency_s' = -1: must be a number from 0 to 60"),
        (
            {"intruder_manoeuvres": {"share": 2}},
            "'intruder_manoeuvres.share' = 2: must be a number from 0 to 1",
        ),
    ],
)
def test_a_bad_sensor_or_manoeuvre_key_is_one_line_naming_it(section, message):
    with pytest.raises(CampaignError) as err:
        campaign_from_dict({**section}, where="c.yaml")
    assert message in str(err.value) and "\n" not in str(err.value)


def test_the_logics_of_an_encounter_share_one_sensor_and_fly_as_with_their_own():
    campaign = campaign_from_dict(NOISY)
    enc = draw_encounter(campaign.model, 1, 4)
    logics = ("unequipped", "perpendicular", "angleshift")
    shared: dict = {}
    together = [controller_for(lg, enc, campaign, shared) for lg in logics]
    assert len(shared) == 1 and all(c.sensor is shared[enc.index] for c in together)
    apart = [controller_for(lg, enc, campaign) for lg in logics]
    a = simulate_batch([enc.scenario] * 3, together)
    b = simulate_batch([enc.scenario] * 3, apart)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.own_pos_m, y.own_pos_m) and x.phase == y.phase


def test_a_shared_sensor_refuses_a_different_truth_at_the_same_time():
    campaign = campaign_from_dict(NOISY)
    enc = draw_encounter(campaign.model, 1, 4)
    shared: dict = {}
    ctrl = controller_for("unequipped", enc, campaign, shared)
    k = len(enc.scenario.intruders)
    pos, vel = np.zeros((k, 3)), np.ones((k, 3))
    ctrl.sensor.observe(1.0, pos, vel)
    with pytest.raises(ValueError, match="no intruder is equipped"):
        ctrl.sensor.observe(1.0, pos + 1.0, vel)


def test_the_tracks_held_are_those_of_the_filters_at_every_step():
    # The held tracks are stacked once a report (guidance.sensing._Stacked); at every step
    # they must be what the filters themselves give: across fused reports, drop-outs long
    # enough to drop a track, a track started again, and tracks with and without a filter.
    model = replace(PRESETS["nacp-10"], dropout_probability=0.3, dropout_burst_s=4.0)
    receiver = TrackFilterSettings(position_sigma_m=4.1, velocity_sigma_m_s=0.4)
    sensor = TrackSensor(model, 3, np.random.default_rng(11), receiver)
    p0 = np.array([[0.0, 0.0, 0.0], [300.0, 50.0, -5.0], [-200.0, 400.0, 10.0]])
    v = np.array([[10.0, 0.0, 0.0], [-8.0, 2.0, 0.0], [0.0, -12.0, 0.5]])
    dropped = restarted = 0
    was_held = [False] * 3
    for i in range(1200):
        t = i * 0.1
        held = sensor.observe(t, p0 + v * t, v)
        kept = [
            (k, f)
            for k, f in enumerate(sensor._held)
            if f is not None and t - f.t_s <= model.track_timeout_s
        ]
        assert held.rows.tolist() == [k for k, _ in kept]
        if kept:
            ages = np.array([t - f.t_s for _, f in kept])
            filters = [f for _, f in kept]
            vel = np.array([f.velocity_m_s for f in filters])
            pos = np.array([f.position_m for f in filters]) + vel * ages[:, None]
            want = widening_m(position_sigma_m(filters, ages, receiver), ages, receiver)
            assert np.array_equal(held.position_m, pos)
            assert np.array_equal(held.velocity_m_s, vel)
            assert np.array_equal(held.widening_m, want)
        now = [k in held.rows for k in range(3)]
        dropped += sum(w and not n for w, n in zip(was_held, now, strict=True))
        restarted += sum(n and not w for w, n in zip(was_held, now, strict=True)) if i else 0
        was_held = now
    assert dropped >= 2 and restarted >= 2  # the case the stack must follow happened
    # What is handed out is the caller's: writing to it changes nothing held.
    held.velocity_m_s[:] = 0.0
    again = sensor.observe(t, p0 + v * t, v)
    assert not np.array_equal(again.velocity_m_s, held.velocity_m_s)


def test_a_shared_sensor_reports_once_a_step_and_refuses_another_truth():
    # Every logic of an encounter reads one sensor: the first ask of a step makes the reports,
    # a later one with the same truth gets them (-0.0 is 0.0), and one with another truth is
    # a caller's error (an equipped intruder flies differently in each logic's run).
    sensor = SharedSensor(TrackSensor(PRESETS["nacp-10"], 2, np.random.default_rng(1)))
    p = np.array([[100.0, 0.0, -50.0], [0.0, 200.0, -50.0]])
    v = np.array([[-5.0, 0.0, 0.0], [0.0, -5.0, 0.0]])
    first = sensor.observe(0.0, p, v)
    assert sensor.observe(0.0, p.copy(), v.copy()) is first
    signed = p.copy()
    signed[0, 1] = -0.0
    assert sensor.observe(0.0, signed, v) is first
    with pytest.raises(ValueError, match="differ from the first ask"):
        sensor.observe(0.0, p + 1.0, v)
    assert sensor.observe(0.1, p + 0.1 * v, v) is not first
