import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from guidance.cone import (
    Geometry,
    alert_extra_rows,
    closest_approach,
    closest_of_states,
    collision_cone,
    course_threat_rows,
    entry_time_s,
    held_threat_rows,
    least_clearance_rows,
    tangent_miss_m,
    threat_rows,
)
from tests.reference_model import collision_cone_row as reference_cone

R = 10.0


def test_head_on_is_in_cone_with_symmetric_tangents():
    cone = collision_cone([[100.0, 0.0]], [[20.0, 0.0]], R)
    assert cone.geometry[0] == Geometry.IN_CONE and cone.in_cone[0]
    gamma = math.asin(R / 100.0)
    assert math.isclose(cone.half_angle_rad[0], gamma)
    np.testing.assert_allclose(cone.tangent_rad[0], [-gamma, gamma])
    np.testing.assert_allclose(cone.tangent_length_m[0], math.sqrt(100.0**2 - R**2))
    # The tangent point lies on the protected circle, at right angles to the centre.
    for side in range(2):
        tp = cone.tangent_point_m[0, side]
        assert math.isclose(np.linalg.norm(tp - [100.0, 0.0]), R)
        assert abs(np.dot(tp, tp - [100.0, 0.0])) < 1e-9
    assert math.isclose(cone.closest.time_s[0], 5.0)
    assert math.isclose(cone.closest.distance_m[0], 0.0, abs_tol=1e-12)
    np.testing.assert_allclose(cone.shift_to_tangent_rad()[0], [-gamma, gamma])


def test_passing_clear_and_diverging_are_not_threats():
    cone = collision_cone([[100.0, 30.0], [100.0, 0.0]], [[20.0, 0.0], [-5.0, 0.0]], R)
    assert cone.geometry[0] == Geometry.CLEAR and not cone.in_cone[0]
    assert cone.geometry[1] == Geometry.DIVERGING and not cone.in_cone[1]
    assert cone.range_rate_m_s[1] == 5.0
    assert math.isclose(cone.closest.distance_m[0], 30.0)
    assert cone.closest.time_s[1] == 0.0  # diverging: closest now


def test_inside_protected_circle_has_no_tangent_and_is_a_threat():
    cone = collision_cone([[5.0, 0.0]], [[-1.0, 0.0]], R)  # inside and opening
    assert cone.geometry[0] == Geometry.INSIDE_PROTECTED and cone.in_cone[0]
    assert cone.half_angle_rad[0] == np.pi / 2
    assert cone.tangent_length_m[0] == 0.0


def test_coincident_and_zero_relative_speed_stay_finite():
    cone = collision_cone([[0.0, 0.0], [50.0, 50.0]], [[3.0, 4.0], [0.0, 0.0]], R)
    assert cone.geometry[0] == Geometry.COINCIDENT and cone.in_cone[0]
    assert cone.geometry[1] == Geometry.ZERO_RELATIVE_SPEED and not cone.in_cone[1]
    for field in ("los_rad", "half_angle_rad", "rel_angle_rad", "tangent_rad", "range_rate_m_s"):
        assert np.all(np.isfinite(getattr(cone, field))), field
    assert cone.los_rad[0] == math.atan2(4.0, 3.0)  # along the relative velocity
    assert cone.closest.time_s[1] == 0.0
    assert math.isclose(cone.closest.distance_m[1], math.hypot(50.0, 50.0))


def test_vectorised_cone_matches_one_track_at_a_time():
    rng = np.random.default_rng(7)
    p = rng.uniform(-500, 500, (1000, 2))
    v = rng.uniform(-30, 30, (1000, 2))
    radius = rng.uniform(5, 50, 1000)
    all_at_once = collision_cone(p, v, radius)
    for i in range(0, 1000, 97):
        one = collision_cone(p[i : i + 1], v[i : i + 1], radius[i])
        assert one.geometry[0] == all_at_once.geometry[i]
        np.testing.assert_allclose(one.tangent_rad[0], all_at_once.tangent_rad[i])
        np.testing.assert_allclose(one.closest.distance_m[0], all_at_once.closest.distance_m[i])


def test_cone_matches_the_plain_reference_row_by_row():
    # The compiled pass against tests/reference_model.py's plain eq 1, on random rows with the
    # edge cases mixed in: coincident, inside, still, diverging.
    rng = np.random.default_rng(11)
    n = 3000
    p = rng.uniform(-300, 300, (n, 2))
    v = rng.uniform(-25, 25, (n, 2))
    radius = rng.uniform(5, 60, n)
    p[::50] = 0.0
    v[::37] = 0.0
    p[::41] *= 0.05
    cone = collision_cone(p, v, radius)
    for i in range(n):
        g, inside, rng_m, rate, los, half, speed, rel, tangents, length = reference_cone(
            p[i], v[i], radius[i]
        )
        assert cone.geometry[i] == g, i
        assert bool(cone.in_cone[i]) == inside, i
        got = (cone.range_m[i], cone.range_rate_m_s[i], cone.los_rad[i], cone.half_angle_rad[i])
        np.testing.assert_allclose(got, (rng_m, rate, los, half), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            (cone.rel_speed_m_s[i], cone.rel_angle_rad[i], cone.tangent_length_m[i]),
            (speed, rel, length),
            rtol=1e-12,
            atol=1e-12,
        )
        np.testing.assert_allclose(cone.tangent_rad[i], tangents, rtol=1e-12, atol=1e-12)
        points = np.array([[math.cos(t), math.sin(t)] for t in tangents]) * length
        np.testing.assert_allclose(cone.tangent_point_m[i], points, rtol=1e-12, atol=1e-9)


def test_closest_approach_in_3d():
    ca = closest_approach([[100.0, 10.0, -5.0]], [[10.0, 0.0, 0.0]])
    assert math.isclose(ca.time_s[0], 10.0)
    assert math.isclose(ca.distance_m[0], math.hypot(10.0, 5.0))


coords = st.floats(-1000, 1000, allow_nan=False)


@given(coords, coords, coords, coords, st.floats(1, 100))
def test_eq1_cone_agrees_with_closest_approach(px, py, vx, vy, radius):
    """Eq 1 holds exactly when, on straight courses, the ownship would pass within R ahead."""
    p, v = np.array([[px, py]]), np.array([[vx, vy]])
    rng, speed = math.hypot(px, py), math.hypot(vx, vy)
    if rng <= radius * 1.001 or speed < 1e-3:
        return
    cone = collision_cone(p, v, radius)
    miss = cone.closest.distance_m[0]
    if abs(miss - radius) < 1e-6 * rng:  # grazing: either answer is right
        return
    ahead = cone.closest.time_s[0] > 0
    assert bool(cone.geometry[0] == Geometry.IN_CONE) == bool(miss < radius and ahead)


@given(
    st.floats(-300, 300),
    st.floats(-300, 300),
    st.floats(-20, 20),
    st.floats(-20, 20),
    st.floats(5, 60),
)
def test_entry_time_is_when_the_straight_course_first_comes_inside(px, py, vx, vy, radius):
    """The alert horizon bounds when a track comes inside its radius: checked against the
    range sampled along the course (the first sample inside is at most a step after it)."""
    p, v = np.array([[px, py]]), np.array([[vx, vy]])
    ca = closest_approach(p, v)
    closing = float((p * v).sum())
    t_in = entry_time_s(float(ca.time_s[0]), float(ca.distance_m[0]), closing, radius)
    t = np.linspace(0.0, float(ca.time_s[0]), 2001)
    r = np.linalg.norm(p - v * t[:, None], axis=1)
    if ca.distance_m[0] >= radius or closing <= 0.0:
        assert t_in == ca.time_s[0]
        return
    first = t[np.argmax(r < radius)] if (r < radius).any() else ca.time_s[0]
    step = t[1] - t[0]
    assert first - step - 1e-6 <= t_in <= first + 1e-6


def test_a_slow_overtaker_is_a_threat_once_it_enters_within_the_horizon():
    # 20 m ahead, 5 m aside, closed on at 0.5 m/s: closest (5 m) in 40 s, beyond a 30 s
    # horizon, but inside its 15 m radius in 11.7 s.
    rel = np.array([[20.0, 5.0, 0.0]])
    rel_v = np.array([[0.5, 0.0, 0.0]])
    ca = closest_approach(rel, rel_v)
    closing = (rel * rel_v).sum(axis=1)
    radius, none = np.array([15.0]), np.zeros(1)
    assert ca.time_s[0] == 40.0
    assert threat_rows(ca.time_s, ca.distance_m, closing, radius, none, 30.0, False).tolist() == [0]
    assert entry_time_s(40.0, 5.0, float(closing[0]), 15.0) == 40.0 - math.sqrt(200.0) / 0.5
    # One that would only enter after the horizon is not one yet.
    assert not threat_rows(ca.time_s, ca.distance_m, closing, radius, none, 10.0, False).size


def test_least_clearance_per_course_is_the_broadcast_formula_nan_included():
    # An escape's score of each heading (guidance.aim.escape_velocity): the least, over every
    # time and track, of the separation less the radius plus the depth.
    rng = np.random.default_rng(7)
    for trial in range(200):
        j, t, k = (int(x) for x in rng.integers(1, 12, 3))
        pos = rng.uniform(-80, 80, (k, 3))
        track = rng.uniform(-40, 40, (k, t, 3))
        own = rng.uniform(-40, 40, (j, t, 3))
        radius, depth = rng.uniform(5, 30, k), np.maximum(rng.uniform(-10, 10, k), 0.0)
        if trial % 10 == 0:
            track[rng.integers(k), rng.integers(t), 0] = np.nan
        sep = pos[None, None, :, :] + track.transpose(1, 0, 2)[None] - own[:, :, None, :]
        want = (np.sqrt((sep * sep).sum(axis=-1)) - radius + depth).min(axis=(1, 2))
        np.testing.assert_array_equal(least_clearance_rows(pos, track, own, radius, depth), want)


def test_the_fused_threat_tests_are_the_separate_calls_bit_for_bit():
    # The avoiding tick's threats on a course, with hysteresis, and the way to B, each one
    # compiled call: the same rows and figures as the closest approach, the margins, the floor
    # and the test made one by one (a NaN margin included).
    rng = np.random.default_rng(11)
    for trial in range(300):
        k = int(rng.integers(1, 9))
        pos, vel = rng.uniform(-300, 300, (k, 3)), rng.uniform(-15, 15, (k, 3))
        own, own_v = rng.uniform(-20, 20, 3), rng.uniform(-15, 15, 3)
        radius = rng.uniform(5, 40, k)
        accel = np.where(rng.random(k) < 0.3, np.inf, rng.uniform(0, 2, k))
        if trial % 25 == 0:
            accel[0] = np.nan
        cap, floor, horizon = rng.uniform(0, 10), float(rng.choice([0.0, 2.0, 8.0])), 30.0
        ca, pv = closest_of_states(pos, vel, own, own_v)
        for measured in (False, True):
            extra = alert_extra_rows(ca.time_s, accel, cap) if measured else np.array([cap])
            if floor > 0.0:
                extra = np.maximum(extra, floor)
            for strictly in (False, True):
                want = threat_rows(ca.time_s, ca.distance_m, pv, radius, extra, horizon, strictly)
                rows, t, d = course_threat_rows(
                    pos,
                    vel,
                    own,
                    own_v,
                    radius,
                    np.array([cap]),
                    accel,
                    measured,
                    floor,
                    horizon,
                    strictly,
                )
                assert rows.tolist() == want.tolist()
                np.testing.assert_array_equal(t, ca.time_s)
                np.testing.assert_array_equal(d, ca.distance_m)
            held = rng.choice(k, int(rng.integers(0, k + 1)), replace=False).astype(np.int64)
            margin = alert_extra_rows(ca.time_s, accel, cap) if measured else np.full(k, cap)
            margin[held] = 12.0
            want = threat_rows(ca.time_s, ca.distance_m, pv, radius, margin, horizon, False)
            got = held_threat_rows(
                ca.time_s,
                ca.distance_m,
                pv,
                radius,
                accel,
                measured,
                cap,
                held,
                12.0,
                horizon,
                False,
            )
            assert got.tolist() == want.tolist()
        expected, velocity = rng.uniform(-200, 200, 3), rng.uniform(-15, 15, 3)
        aim, after = rng.uniform(-100, 100, 3), rng.uniform(-15, 15, 3)
        here, drift = own - expected, pos[0] - expected
        to_b = closest_approach((here - drift)[None], (here - aim)[None], 1.0)
        beyond = closest_approach((aim - drift)[None], -(after - velocity)[None])
        want_miss = min(float(to_b.distance_m[0]), float(beyond.distance_m[0]))
        assert tangent_miss_m(own, pos[0], expected, velocity, aim, after) == want_miss
