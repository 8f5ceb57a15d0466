"""The alert margin (companion.core.threats.alert_extra_m): a track known exactly and flying
straight alerts only on a predicted loss of separation; one that manoeuvres, or whose reports
are uncertain, has the whole half margin. Its manoeuvre is measured from the velocities it is
reported with (guidance.track_filter.gauge_rows), the same way in the world and the simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.avoider import AvoiderState, Event, State, step
from companion.core.scene import Ownship, Scene, TrackSource, VehicleStatus
from companion.core.settings import AvoiderConfig
from companion.core.threats import alert_extra_m, alert_threats, find_threats
from companion.evaluation.campaign import controller_for, load_campaign
from companion.evaluation.encounters import draw_encounter
from guidance.limits import VehicleLimits
from guidance.track_filter import (
    MANOEUVRE_BASELINE_S,
    MANOEUVRE_MEMORY_S,
    STRAIGHT_BELOW_M_S2,
    TrackFilter,
    TrackFilterSettings,
    gauge_rows,
    new_gauges,
)
from tests.campaign_encounter import fly
from tests.test_obstacles import fix, world
from tests.test_track_filter import NOISY, _report

CFG = AvoiderConfig(
    limits=VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=15.0),
    separation_margin_m=10.0,
    alert_horizon_s=30.0,
    alert_confirm_s=0.0,
)
RADIUS_M = 15.0


def _gauge(velocities, step_s=0.1):
    """One gauge read with ``velocities`` (north, east) every ``step_s``; its acceleration."""
    g = new_gauges(1)
    rows = np.zeros(1, dtype=np.int64)
    for i, (vn, ve) in enumerate(velocities):
        gauge_rows(g, rows, i * step_s, np.array([[vn, ve, 0.0]]))
    return float(g[0, 3])


def test_the_gauge_reads_a_turn_and_not_a_straight_line():
    assert _gauge([(10.0, 0.0)] * 40) == 0.0
    # 10 m/s turning at 10 deg/s: 1.75 m/s^2 of lateral acceleration.
    rate = math.radians(10.0)
    turn = [(10 * math.cos(rate * 0.1 * i), 10 * math.sin(rate * 0.1 * i)) for i in range(40)]
    assert _gauge(turn) == pytest.approx(10.0 * rate, rel=0.02)
    # A velocity reported to 1 cm/s, jittering by one count, is a straight line.
    jitter = [(10.0 + 0.01 * (i % 2), 0.0) for i in range(40)]
    assert _gauge(jitter) == 0.0
    assert 0.02 / MANOEUVRE_BASELINE_S < STRAIGHT_BELOW_M_S2
    # Speeding up at 1 m/s^2.
    assert _gauge([(5.0 + 0.1 * i, 0.0) for i in range(40)]) == pytest.approx(1.0)


def test_the_gauge_reads_a_turn_rate_with_its_sense_and_forgets_it_once_straight():
    # Heading increasing (north toward east: clockwise seen from above) is a positive rate.
    def rate_after(velocities):
        g = new_gauges(1)
        rows = np.zeros(1, dtype=np.int64)
        for i, (vn, ve) in enumerate(velocities):
            gauge_rows(g, rows, i * 0.1, np.array([[vn, ve, 0.0]]))
        return float(g[0, 5])

    w = math.radians(12.0)
    right = [(10 * math.cos(w * 0.1 * i), 10 * math.sin(w * 0.1 * i)) for i in range(40)]
    left = [(vn, -ve) for vn, ve in right]
    assert rate_after(right) == pytest.approx(w, rel=0.02)
    assert rate_after(left) == pytest.approx(-w, rel=0.02)
    # Straight again after the turn: the next measurement says so.
    assert rate_after(right + [right[-1]] * 25) == 0.0
    # Speeding up on a line is no turn.
    assert rate_after([(5.0 + 0.1 * i, 0.0) for i in range(40)]) == 0.0


def _turn_rates(velocities, step_s=1.0, sigma_m_s=0.0, seed=0):
    """The turn rate a gauge reads after each of ``velocities`` (north, east), every
    ``step_s``, each with a velocity error of ``sigma_m_s`` per axis."""
    rng = np.random.default_rng(seed)
    g = new_gauges(1)
    rows = np.zeros(1, dtype=np.int64)
    out = []
    for i, (vn, ve) in enumerate(velocities):
        error = rng.normal(0.0, sigma_m_s, 2) if sigma_m_s > 0 else np.zeros(2)
        gauge_rows(g, rows, i * step_s, np.array([[vn + error[0], ve + error[1], 0.0]]))
        out.append(float(g[0, 5]))
    return np.array(out)


def test_the_gauge_reads_no_turn_in_a_straight_tracks_velocity_noise():
    # A straight 10 m/s track reported at 1 Hz with NACv 3's velocity error (0.4 m/s per axis):
    # every heading change is noise, 3.2 deg/s of it; read as turns, nearly every reading was
    # one (the track would be flown on an arc of up to 12 deg/s).
    rates = _turn_rates([(10.0, 0.0)] * 600, sigma_m_s=0.4)
    assert np.mean(rates[5:] != 0.0) < 0.05
    # A 15 deg/s turn in the same noise is read, and with its sense.
    w = math.radians(15.0)
    turn = [(10.0, 0.0)] * 20 + [(10 * math.cos(w * i), 10 * math.sin(w * i)) for i in range(60)]
    read = np.concatenate([_turn_rates(turn, sigma_m_s=0.4, seed=s)[21:] for s in range(20)])
    assert np.mean(read > 0.0) > 0.5 and np.mean(read < 0.0) < 0.02
    assert np.median(read[read > 0.0]) == pytest.approx(w, rel=0.25)


def test_the_gauge_reads_an_exact_tracks_turn_at_once_but_not_before_its_second_measurement():
    w = math.radians(5.0)
    # Straight, then turning: read at the turn's first measurement, at its rate.
    turn = [(10.0, 0.0)] * 10 + [(10 * math.cos(w * i), 10 * math.sin(w * i)) for i in range(5)]
    rates = _turn_rates(turn)
    assert rates[10] == 0.0 and rates[11] == pytest.approx(w, rel=0.02)
    # A track first heard turning: its first measurement has no noise to judge it by.
    rates = _turn_rates(turn[10:])
    assert rates[1] == 0.0 and rates[2] == pytest.approx(w, rel=0.02)
    # A fast steady turn is no noise: its acceleration turns with it (judged as a change of
    # acceleration alone, 45 deg/s at 1 Hz and 20 deg/s at 0.5 Hz read as straight forever).
    for deg, every_s in ((45.0, 1.0), (90.0, 1.0), (20.0, 2.0)):
        w = math.radians(deg)
        fast = [(10.0, 0.0)] * 10 + [
            (10 * math.cos(w * i * every_s), 10 * math.sin(w * i * every_s)) for i in range(1, 10)
        ]
        assert _turn_rates(fast, step_s=every_s)[12:] == pytest.approx(w, rel=0.02), deg


def test_the_gauge_remembers_a_manoeuvre_for_a_while():
    turn = [(10.0, 0.0)] * 5 + [(10.0 - 1.0 * 0.1 * i, 0.0) for i in range(20)]
    held = _gauge(turn + [(8.0, 0.0)] * 50)  # slowing at 1 m/s^2, then 5 s straight
    assert held == pytest.approx(1.0, rel=0.05)
    steps = int((MANOEUVRE_MEMORY_S + 2.0) / 0.1)
    assert _gauge(turn + [(8.0, 0.0)] * steps) == 0.0


def test_the_gauge_starts_afresh_when_the_clock_goes_back():
    g = new_gauges(1)
    rows = np.zeros(1, dtype=np.int64)
    gauge_rows(g, rows, 10.0, np.array([[0.0, 0.0, 0.0]]))
    gauge_rows(g, rows, 11.0, np.array([[2.0, 0.0, 0.0]]))
    assert g[0, 3] == pytest.approx(2.0)
    gauge_rows(g, rows, 3.0, np.array([[2.0, 0.0, 0.0]]))  # a restarted transmitter
    assert g[0, 3] == 0.0 and g[0, 0] == 3.0


def _scene(acceleration, miss_m, north_m=250.0):
    """A track closing head-on at 20 m/s, passing ``miss_m`` east of the ownship."""
    return Scene(
        t_s=0.0,
        ownship=Ownship(0.0, np.zeros(3), np.array([10.0, 0.0, 0.0])),
        vehicle=VehicleStatus(mode="MISSION", setpoint_gap_s=0.05),
        ids=("A",),
        position_m=np.array([[north_m, miss_m, 0.0]]),
        velocity_m_s=np.array([[-10.0, 0.0, 0.0]]),
        radius_m=np.array([RADIUS_M]),
        acceleration_m_s2=None if acceleration is None else np.array([acceleration]),
        sources=(TrackSource.ADSB,),
        numbers=(1,),
    )


def test_a_straight_exact_track_alerts_only_on_a_predicted_loss():
    cap = CFG.alert_radius_extra_m
    assert alert_extra_m(_scene(0.0, 18.0), cap).tolist() == [0.0]
    assert not find_threats(_scene(0.0, 18.0), alert_extra_m(_scene(0.0, 18.0), cap), 30.0)
    assert find_threats(_scene(0.0, 14.0), 0.0, 30.0)
    # Manoeuvring, or not measured, or uncertain: the whole half margin.
    for a in (2.0, math.inf, None):
        sc = _scene(a, 18.0)
        assert np.all(np.asarray(alert_extra_m(sc, cap)) == cap)
        assert find_threats(sc, alert_extra_m(sc, cap), 30.0)
    # A gentle manoeuvre: as far as it could stray by the closest approach (12.5 s away).
    sc = _scene(0.05, 18.0)
    assert alert_extra_m(sc, cap)[0] == pytest.approx(min(cap, 0.5 * 0.05 * 12.5**2))


@pytest.mark.parametrize(("acceleration", "alerts"), [(0.0, False), (1.0, True), (None, True)])
def test_the_avoider_takes_the_vehicle_as_the_margin_says(acceleration, alerts):
    d, st = step(_scene(acceleration, 18.0), AvoiderState(), CFG)
    assert (st.state is not State.CLEAR) is alerts
    assert (d.event is not Event.NO_THREAT) is alerts


def test_the_world_measures_an_exact_tracks_manoeuvre_and_turn_and_not_a_filtered_ones():
    w = world(ownship_radius_m=5.0, intruder_radius_m=10.0)
    w.update(fix(0.0), 0.0)
    rate = math.radians(10.0)
    for i in range(31):
        t = 0.1 * i
        v = (-10 * math.cos(rate * t), -10 * math.sin(rate * t), 0.0)
        w.update(_report(500.0 - 10.0 * t, vel=v), t)
    sc = w.scene(3.0)
    assert sc.acceleration_m_s2 is not None
    assert sc.acceleration_m_s2[0] == pytest.approx(10 * rate, rel=0.05)
    assert sc.turn_rate_rad_s is not None  # its heading increasing: clockwise, > 0
    assert sc.turn_rate_rad_s[0] == pytest.approx(rate, rel=0.05)
    noisy = world(ownship_radius_m=5.0, intruder_radius_m=10.0, tracks=NOISY)
    noisy.update(fix(0.0), 0.0)
    noisy.update(_report(500.0, vel=(-10.0, 0.0, 0.0)), 0.0)
    assert noisy.scene(0.0).acceleration_m_s2.tolist() == [math.inf]
    assert noisy.scene(0.0).turn_rate_rad_s.tolist() == [0.0]
    straight = TrackFilter(TrackFilterSettings(), 0.0, np.zeros(3), np.array([5.0, 0.0, 0.0]))
    for i in range(1, 30):
        straight.update(0.1 * i, np.array([0.5 * i, 0.0, 0.0]), np.array([5.0, 0.0, 0.0]))
    assert straight.acceleration_m_s2 == 0.0


def test_the_world_does_not_fly_a_straight_noisy_track_on_a_phantom_arc():
    # ADS-B taken as exact (the defaults) from a straight intruder whose reported velocity
    # is 0.4 m/s off per axis: the scene carries no turn for it nearly always.
    w = world(ownship_radius_m=5.0, intruder_radius_m=10.0)
    rng = np.random.default_rng(4)
    turning = []
    for t in range(120):
        w.update(fix(float(t)), float(t))
        v = (-10.0 + rng.normal(0.0, 0.4), rng.normal(0.0, 0.4), 0.0)
        w.update(_report(2000.0 - 10.0 * t, vel=v), float(t))
        sc = w.scene(float(t))
        assert sc.turn_rate_rad_s is not None
        turning.append(sc.turn_rate_rad_s[0] != 0.0)
    assert np.mean(turning[5:]) < 0.05


def test_the_simulator_measures_it_the_same_way():
    campaign = load_campaign("small-uas-manoeuvring")
    enc = next(
        e
        for e in (draw_encounter(campaign.model, 1, i) for i in range(50))
        if any(b.manoeuvres for b in e.scenario.intruders)
    )
    ctl = controller_for("angleshift", enc, campaign)
    ref = new_gauges(len(enc.scenario.intruders))
    rows = np.arange(len(enc.scenario.intruders), dtype=np.int64)
    rng = np.random.default_rng(2)
    for i in range(30):
        vel = rng.normal(0.0, 3.0, (len(rows), 3))
        got = ctl.observe(0.1 * i, vel)
        gauge_rows(ref, rows, 0.1 * i, vel)
        assert got.tolist() == ref[:, 3].tolist()
    assert ctl.observe(2.9, vel).tolist() == ref[:, 3].tolist()  # a step read twice


def test_the_course_flown_is_checked_with_the_same_margin():
    # A straight exact track passing 18 m off on the course asked for is no threat there; one
    # that manoeuvres is.
    course = np.array([10.0, 0.0, 0.0])
    assert not alert_threats(_scene(0.0, 18.0), CFG.alert_radius_extra_m, 30.0, course)
    assert alert_threats(_scene(2.0, 18.0), CFG.alert_radius_extra_m, 30.0, course)


def test_a_second_straight_track_outside_the_protected_radius_sets_off_no_replans():
    # small-uas encounter 894: avoiding intruder3, the course passes intruder2 between its
    # protected radius and its radius plus half the margin. Checked with the whole half margin
    # while the alert gave it none, it asked for a re-plan every second, each one planning
    # the same turn, until the vehicle escaped and turned around (180 degrees).
    ctl, clearance = fly(894)
    assert not [d for d in ctl.decisions if d.event is Event.REPLAN]
    assert clearance.min() > 0.0


def test_a_track_a_plan_was_made_for_does_not_replan_it_every_second_for_the_quarter_margin():
    # small-uas encounter 11259 of 100,000: slowing on its course for intruder3, the vehicle's
    # held course passed intruder1 inside its protected radius plus a quarter of the margin
    # but outside its alert radius (an exact straight track's is the protected radius). The
    # plan made for it came out the same, every second for 20 s, and the vehicle ended 6.4 m
    # inside intruder1's radius.
    ctl, clearance = fly(11259)
    again = [
        d for d in ctl.decisions if d.event is Event.REPLAN and "new threat intruder1" in d.reason
    ]
    assert len(again) <= 2
    assert clearance.min() > 0.0


def test_the_quarter_margin_alone_does_not_trade_a_plan_for_an_escape():
    # small-uas encounter 40689 of 100,000: 4 s before the binding intruder's closest approach,
    # a second track inside the quarter margin of the course asked for a new plan; the new one
    # was an escape from the binding intruder (no turn fitted any more), and it flew the
    # vehicle 10.6 m inside that intruder's radius.
    ctl, clearance = fly(40689)
    assert clearance.min() > 0.0
    assert any(d.event is Event.NO_BETTER_PLAN and "new threat" in d.reason for d in ctl.decisions)


@pytest.mark.parametrize("index", [3724, 8233, 9731])
def test_late_threats_confirmed_after_a_share_of_the_time_left_keep_separation(index):
    # small-uas-manoeuvring, seed 1: an intruder's turn makes it a threat 1-3 s before its
    # closest approach; waiting the whole alert_confirm_s (0.5 s) took the time the escape
    # needed (3724: 1.1 m inside). Confirmed after a tenth of the time left, each keeps clear.
    _, clearance = fly(index, "small-uas-manoeuvring")
    assert clearance.min() >= 0.0
