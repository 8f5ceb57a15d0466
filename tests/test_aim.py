import math

import numpy as np
import pytest

from guidance.aim import Plane, choose_aim_point, horizontal_edge_velocity
from guidance.limits import VehicleLimits

LIM = VehicleLimits(max_load_factor_g=1.0, max_speed_m_s=20.0)
OWN_V = np.array([10.0, 0.0, 0.0])


def test_minimum_shift_takes_the_nearer_tangent():
    # Intruder 200 m ahead, 5 m to the right: the relative velocity points left of its centre,
    # so the left tangent needs the smaller turn.
    choice = choose_aim_point(OWN_V, [[200.0, 5.0, 0.0]], [[0.0, 0.0, 0.0]], 20.0, [True], LIM)
    aim = choice.aim
    assert aim is not None and aim.side == -1 and aim.basis.plane is Plane.HORIZONTAL
    los, gamma = math.atan2(5.0, 200.0), math.asin(20.0 / math.hypot(200.0, 5.0))
    assert math.isclose(aim.theta0_rad, los - gamma)
    assert math.isclose(aim.angle_shift_rad, gamma - los)
    # B is on the circle, fixed relative to the intruder, and the tangent length is r_Bu0.
    assert math.isclose(float(np.linalg.norm(aim.aim_offset_m)), 20.0)
    assert math.isclose(aim.range_to_aim_m, math.sqrt(200.0**2 + 25.0 - 400.0))


def test_exact_tie_goes_to_the_configured_side():
    for tie in (1, -1):
        choice = choose_aim_point(
            OWN_V, [[200.0, 0.0, 0.0]], [[-5.0, 0.0, 0.0]], 20.0, [True], LIM, tie_side=tie
        )
        assert choice.aim.side == tie


def test_margin_widens_the_circle_flown():
    choice = choose_aim_point(
        OWN_V, [[200.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]], 20.0, [True], LIM, margin_m=10.0
    )
    assert math.isclose(float(np.linalg.norm(choice.aim.aim_offset_m)), 30.0)


def test_a_tangent_into_another_cone_is_rejected_for_the_union_edge():
    # Threat ahead; a second track sits just left of the left tangent, so turning left would
    # fly into it: the right tangent is taken even though the left one needs the smaller turn.
    rel = np.array([[200.0, 5.0, 0.0], [150.0, -25.0, 0.0]])
    vel = np.zeros((2, 3))
    choice = choose_aim_point(OWN_V, rel, vel, 20.0, [True, False], LIM)
    rejected = [c for c in choice.candidates if not c.valid]
    assert any("enters the cone of track 1" in c.reason for c in rejected)
    assert choice.aim.side == 1 and choice.aim.track_index == 0


def test_vertical_tangent_wins_when_the_intruder_is_mostly_above_or_below():
    # Intruder ahead and 15 m below (NED +z): climbing over it needs less shift than turning.
    rel = [[200.0, 0.0, 15.0]]
    flat = choose_aim_point(OWN_V, rel, [[0.0, 0.0, 0.0]], 20.0, [True], LIM)
    both = choose_aim_point(OWN_V, rel, [[0.0, 0.0, 0.0]], 20.0, [True], LIM, allow_vertical=True)
    assert flat.aim.basis.plane is Plane.HORIZONTAL
    assert both.aim.basis.plane is Plane.VERTICAL and both.aim.side == -1  # up
    assert both.aim.angle_shift_rad < flat.aim.angle_shift_rad
    assert both.aim.own_velocity_after_m_s[2] < 0  # climbing


def test_a_vertical_tangent_beyond_the_altitude_band_is_refused_for_the_turn():
    # The same climb over an intruder 15 m below: it fits 40 m of band, not 5 m.
    def over(up_m: float, gain_per_s: float = math.inf):
        return choose_aim_point(
            OWN_V,
            [[200.0, 0.0, 15.0]],
            [[0.0, 0.0, 0.0]],
            20.0,
            [True],
            LIM,
            allow_vertical=True,
            vertical_room_m=(up_m, 40.0),
            altitude_guard_gain_per_s=gain_per_s,
        )

    climb = over(40.0).aim
    assert climb.basis.plane is Plane.VERTICAL and climb.own_velocity_after_m_s[2] < 0
    vz = -climb.own_velocity_after_m_s[2]
    needed = vz * climb.t_reach_s
    tight = over(needed - 0.5)
    assert tight.aim.basis.plane is Plane.HORIZONTAL
    refused = [c for c in tight.candidates if c.plane is Plane.VERTICAL and c.side == -1]
    assert refused and not refused[0].valid and "altitude band" in refused[0].reason
    # The guard slows a climb near the band's edge: the room needed grows by vz / gain.
    assert over(needed + 0.5 * vz / 0.5, gain_per_s=0.5).aim.basis.plane is Plane.HORIZONTAL


def test_a_tangent_the_kept_relative_speed_cannot_fly_is_flown_at_the_speed_limit():
    slow = VehicleLimits(max_load_factor_g=1.0, max_speed_m_s=10.5)
    # A fast intruder overtaking from straight behind: keeping the relative speed, each tangent
    # needs 12 m/s or more; at the ownship's 10.5 m/s the relative velocity still lies on it.
    choice = choose_aim_point(OWN_V, [[-100.0, 0.0, 0.0]], [[40.0, 0.0, 0.0]], 20.0, [True], slow)
    aim = choice.aim
    assert aim is not None
    assert np.linalg.norm(aim.own_velocity_after_m_s) == pytest.approx(10.5)
    rel = aim.own_velocity_after_m_s - np.array([40.0, 0.0, 0.0])
    assert np.linalg.norm(rel) == pytest.approx(aim.rel_speed_in_plane_m_s)
    heading = np.arctan2(rel[1], rel[0])  # on the tangent the aim point is on
    assert abs(((heading - aim.theta0_rad) + np.pi) % (2 * np.pi) - np.pi) < 1e-9


def test_no_candidate_within_the_speed_limit_says_why():
    crawl = VehicleLimits(max_load_factor_g=1.0, max_speed_m_s=0.5)
    # Too slow to put the relative velocity on either tangent at any speed it can fly.
    choice = choose_aim_point(OWN_V, [[-100.0, 0.0, 0.0]], [[40.0, 0.0, 0.0]], 20.0, [True], crawl)
    assert choice.aim is None
    assert "outside the limits" in choice.reason


def test_no_edge_in_the_union_flies_the_least_conflicting_tangent():
    # A threat dead ahead with two more tracks flanking it: both of its tangents run into a
    # flanking track's cone, the right one less deeply (that track is further out).
    rel = [[300.0, 0.0, 0.0], [300.0, -38.0, 0.0], [300.0, 42.0, 0.0]]
    vel = [[-8.0, 0.0, 0.0]] * 3
    choice = choose_aim_point(
        OWN_V, rel, vel, 15.0, [True, False, False], LIM, margin_m=10.0, horizon_s=30.0
    )
    assert all(not c.valid for c in choice.candidates if c.track_index == 0)
    assert choice.aim is not None and choice.aim.track_index == 0 and choice.aim.side == 1
    assert "no tangent clears every cone" in choice.reason and "least" in choice.reason


@pytest.mark.parametrize("seed", range(8))
def test_an_escape_among_many_tracks_is_the_one_every_track_would_choose(seed):
    # The escape leaves out the tracks that cannot be the nearest on any heading: the heading
    # chosen is the one the brute force over every track chooses.
    from guidance.aim import ESCAPE_HEADINGS, ESCAPE_LOOK_S, escape_velocity

    rng = np.random.default_rng(seed)
    k = 200
    p = rng.uniform(-800.0, 800.0, (k, 3)) * [1, 1, 0.02]
    p[0] = [6.0, 3.0, 0.0]  # inside the protected circle: the escape's reason
    p[1:4] = rng.uniform(-60.0, 60.0, (3, 3)) * [1, 1, 0.0]
    vo = rng.uniform(-12.0, 12.0, (k, 3)) * [1, 1, 0.0]
    radius = np.full(k, 15.0)
    lim = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=12.0)
    got = escape_velocity(p, vo, radius, 0, lim)
    speed = lim.max_speed_m_s
    angles = np.arange(ESCAPE_HEADINGS) * (2.0 * np.pi / ESCAPE_HEADINGS)
    cand = np.stack([np.cos(angles) * speed, np.sin(angles) * speed, 0.0 * angles], axis=-1)
    sep = p[None, None] - (cand[:, None, :] - vo)[:, None] * ESCAPE_LOOK_S[None, :, None, None]
    depth = np.maximum(radius - np.linalg.norm(p, axis=-1), 0.0)
    worst = (np.linalg.norm(sep, axis=-1) - radius + depth).min(axis=(1, 2))
    away = -np.array([p[0, 0], p[0, 1], 0.0]) / math.hypot(p[0, 0], p[0, 1])
    want = cand[int(np.argmax(np.round(worst, 2) + 1e-4 * (cand @ away) / speed))]
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_an_escape_course_is_judged_as_the_vehicle_flies_into_it():
    # Where the vehicle is while its velocity goes over to a course at a constant rate (the
    # escape's model of the shaped command), against a fine integration of the same.
    from guidance.kinematics import ramped_offsets_m

    own = np.array([12.0, 0.0, 0.5])
    courses = np.array([[-12.0, 0.0, 0.0], [0.0, 12.0, 0.0], [12.0, 0.0, 0.5]])
    times = np.array([0.5, 2.0, 4.0, 9.0])
    got = ramped_offsets_m(own, courses, times, 3.0)
    dt = 1e-3
    for j, course in enumerate(courses):
        v, x, t, want = own.copy(), np.zeros(3), 0.0, []
        for stop in times:
            while t < stop - 1e-9:
                step = course - v
                n = float(np.linalg.norm(step))
                dv = step if n <= 3.0 * dt else step / n * 3.0 * dt
                x += (v + 0.5 * dv) * dt
                v += dv
                t += dt
            want.append(x.copy())
        np.testing.assert_allclose(got[j], want, atol=2e-2)
    # Unbounded, the course is flown at once.
    np.testing.assert_allclose(
        ramped_offsets_m(own, courses, times, math.inf), courses[:, None] * times[None, :, None]
    )


def test_an_escape_at_full_speed_toward_a_track_turns_aside_rather_than_brake_through_it():
    # 40 m short of a track's 15 m circle at 12 m/s: turning round at once would be best, but
    # braking from 12 m/s at 3 m/s^2 takes 24 m. Judged as flown, a turn aside keeps more.
    from guidance.aim import ESCAPE_LOOK_S, escape_accel_m_s2, escape_velocity
    from guidance.kinematics import ramped_offsets_m

    lim = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=12.0, max_tangential_accel_m_s2=3.0)
    p, vo, radius = np.array([[40.0, 0.0, 0.0]]), np.zeros((1, 3)), np.array([15.0])
    own = np.array([12.0, 0.0, 0.0])
    at_once = escape_velocity(p, vo, radius, 0, lim)
    np.testing.assert_allclose(at_once, [-12.0, 0.0, 0.0], atol=1e-9)
    flown = escape_velocity(p, vo, radius, 0, lim, own)
    assert abs(math.degrees(math.atan2(flown[1], flown[0]))) < 150.0

    def kept(course):
        o = ramped_offsets_m(own, course[None], ESCAPE_LOOK_S, escape_accel_m_s2(lim))[0]
        return float((np.linalg.norm(p[0] - o, axis=-1) - radius[0]).min())

    assert kept(flown) > kept(at_once) + 0.5


def test_a_turning_track_is_predicted_on_its_arc_and_an_escape_keeps_clear_of_where_it_turns():
    from guidance.aim import ESCAPE_LOOK_S, escape_velocity
    from guidance.kinematics import turning_offsets_m

    # The arc against a fine integration of the heading turning for 3 s, then straight.
    v, w, t = np.array([[8.0, 6.0, -0.5]]), np.array([-0.3]), np.linspace(0.0, 8.0, 8001)
    got = turning_offsets_m(v, w, t, 3.0)[0]
    heading = math.atan2(6.0, 8.0) - 0.3 * np.minimum(t, 3.0)
    vel = np.stack([10 * np.cos(heading), 10 * np.sin(heading), np.full(t.size, -0.5)], axis=1)
    want = np.concatenate([np.zeros((1, 3)), np.cumsum((vel[1:] + vel[:-1]) / 2 * 1e-3, 0)])
    np.testing.assert_allclose(got, want, atol=1e-5)
    np.testing.assert_allclose(turning_offsets_m(v, [0.0], t, 3.0)[0], v * t[:, None])
    # A track 25 m north and 10 m west flying east at 10 m/s, turning right (toward the south)
    # at 20 deg/s. Seen straight it passes north and the escape runs south-east, into where it
    # turns to (2 m inside); seen on its arc, the escape runs south-south-west and keeps clear.
    lim = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=8.0, max_tangential_accel_m_s2=3.0)
    p, vo, radius = np.array([[25.0, -10.0, 0.0]]), np.array([[0.0, 10.0, 0.0]]), np.array([15.0])
    own, rate = np.zeros(3), np.array([math.radians(20.0)])
    straight = escape_velocity(p, vo, radius, 0, lim, own)
    turning = escape_velocity(p, vo, radius, 0, lim, own, rate, 5.0)
    assert not np.allclose(straight, turning)

    def kept(course):
        from guidance.aim import escape_accel_m_s2
        from guidance.kinematics import ramped_offsets_m

        mine = ramped_offsets_m(own, course[None], ESCAPE_LOOK_S, escape_accel_m_s2(lim))[0]
        track = p[0] + turning_offsets_m(vo, rate, ESCAPE_LOOK_S, 5.0)[0]
        return float((np.linalg.norm(track - mine, axis=-1) - radius[0]).min())

    assert kept(straight) < 0.0 < kept(turning)


def test_an_escape_from_one_track_does_not_fly_into_another():
    # Inside track 0's circle (widened, as an unheard track's is, to 80 m at 60 m): fleeing
    # straight away from it runs into track 1, converging from that side 6 s out. Track 0's
    # depth now is the same on every heading: the escape is judged by how much deeper a course
    # takes it, so the heading chosen clears track 1 and still leaves track 0's circle.
    from guidance.aim import ESCAPE_LOOK_S, escape_velocity

    lim = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=12.0)
    p = np.array([[0.0, 60.0, 0.0], [20.0, -70.0, 0.0]])
    vo = np.array([[0.0, 0.0, 0.0], [-3.0, 9.0, 0.0]])
    radius = np.array([80.0, 23.0])
    v = escape_velocity(p, vo, radius, 0, lim)
    sep = p[None] - (v - vo)[None] * ESCAPE_LOOK_S[:, None, None]
    dist = np.linalg.norm(sep, axis=-1)
    assert (dist[:, 1] > radius[1]).all()  # track 1 cleared over the look-ahead
    assert (np.diff(dist[:, 0]) > 0).all()  # and track 0 left behind
    # Straight away from track 0 (what a plain worst clearance picks) would enter track 1.
    away = np.array([0.0, -12.0, 0.0])
    sep_away = p[None] - (away - vo)[None] * ESCAPE_LOOK_S[:, None, None]
    assert np.linalg.norm(sep_away[:, 1], axis=-1).min() < radius[1]


def test_an_escape_keeps_another_track_a_margin_off_not_only_outside_its_circle():
    # Hovering inside track 0's circle: every heading's first look gains about the same on it
    # (the vehicle is only starting to move), so track 0's score is small on all of them.
    # Straight away passes track 1 1.5 m outside its circle; without a margin that is no
    # worse than track 0's score and the escape took it (small-uas-noisy seed 3's 62: a
    # widened circle's escape passed a second intruder's radius, and the truth 3 cm inside).
    # Kept the margin off, the escape turns a few degrees and passes track 1 clear of it.
    from guidance.aim import escape_accel_m_s2, escape_velocity
    from guidance.kinematics import ramped_offsets_m

    lim = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=12.0)
    p = np.array([[10.0, 0.0, 0.0], [-60.0, 16.5, 0.0]])
    vo = np.zeros((2, 3))
    radius = np.array([15.0, 15.0])
    own = np.zeros(3)
    times = np.linspace(0.1, 8.0, 80)

    def flown(v):
        at = ramped_offsets_m(own, v[None], times, escape_accel_m_s2(lim))[0]
        return np.linalg.norm(p[None] - at[:, None], axis=-1) - radius  # (T, 2) clearance

    bare = flown(escape_velocity(p, vo, radius, 0, lim, own))
    kept = flown(escape_velocity(p, vo, radius, 0, lim, own, outside_margin_m=2.5))
    assert bare[:, 1].min() < 2.5
    assert kept[:, 1].min() >= 2.5
    assert kept[-1, 0] > 70.0  # still out of track 0's circle, and far


def test_a_track_inside_the_margin_but_outside_the_protected_circle_still_has_a_tangent():
    # 18 m off (radius 15, margin 10): the tangent of 25 m does not exist; one of the circle
    # halfway to the track's range (16.5 m) does, and its closest approach clears that circle.
    rel = np.array([[18.0, 1.0, 0.0]])
    obs_v = np.array([[-2.0, 0.0, 0.0]])
    choice = choose_aim_point(OWN_V, rel, obs_v, [15.0], [True], LIM, margin_m=10.0)
    assert choice.aim is not None, choice.reason
    new_rel_v = choice.aim.own_velocity_after_m_s - obs_v[0]
    # The closest approach on the new course: the distance of rel from the line along new_rel_v.
    along = new_rel_v / np.linalg.norm(new_rel_v)
    miss = np.linalg.norm(rel[0] - (rel[0] @ along) * along)
    assert 15.0 < miss < 18.0
    assert miss == pytest.approx(15.0 + 0.5 * (math.hypot(18.0, 1.0) - 15.0))


def test_the_horizontal_edge_is_the_choice_of_one_track_on_one_side():
    # greedy_vo re-chooses its edge every tick through horizontal_edge_velocity: it must be the
    # very candidate choose_aim_point gives for that track and side, or none where it has none
    # (inside the circle, inside the margin's circle, outside the speed band, no motion).
    rng = np.random.default_rng(5)
    lim = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=15.0, min_speed_m_s=2.0)
    nones = 0
    for i in range(1500):
        own = np.append(rng.uniform(-12, 12, 2), rng.uniform(-1, 1))
        obs = np.append(rng.uniform(-15, 15, 2), rng.uniform(-1, 1))
        rel = np.append(rng.uniform(-150, 150, 2), rng.uniform(-10, 10))
        if i % 7 == 0:
            rel[:2] *= 0.15  # inside or near the circles
        if i % 11 == 0:
            obs = own.copy()  # no relative motion
        radius, side = float(rng.uniform(10, 30)), int(rng.choice([-1, 1]))
        got = horizontal_edge_velocity(own, rel, obs, radius, 10.0, side, lim)
        choice = choose_aim_point(
            own, rel[None], obs[None], [radius], [True], lim, margin_m=10.0, sides=(side,)
        )
        if choice.aim is None:
            assert got is None, i
            nones += 1
        else:
            assert got is not None, i
            np.testing.assert_allclose(got, choice.aim.own_velocity_after_m_s, atol=1e-9)
    assert 50 < nones < 1000


CONVERGING = (np.array([22.0, -93.4, 0.0]), np.array([8.8, 6.3, 0.0]))
"""An intruder ahead on the left converging on the ownship's course (10 m/s north)."""


def test_a_converging_intruder_is_let_past_by_slowing_on_course_when_that_changes_less():
    rel, vo = CONVERGING
    lim = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=15.0)
    args = (OWN_V, [rel], [vo], [15.0], [True], lim)
    turn = choose_aim_point(*args, margin_m=10.0).aim
    slow = choose_aim_point(*args, margin_m=10.0, speed_change=True).aim
    assert turn is not None and not turn.speed_change
    assert slow is not None and slow.speed_change and slow.side == turn.side
    after = slow.own_velocity_after_m_s
    assert after[1] == pytest.approx(0.0, abs=1e-9) and 0.0 < after[0] < OWN_V[0]  # slower, north
    # On the same tangent: the straight courses pass at the circle's radius, as the turn's do.
    for aim in (turn, slow):
        rel_v = aim.own_velocity_after_m_s - vo
        t = float(rel @ rel_v) / float(rel_v @ rel_v)
        assert float(np.linalg.norm(rel - rel_v * t)) == pytest.approx(25.0, abs=1e-6)
    assert np.linalg.norm(after - OWN_V) < np.linalg.norm(turn.own_velocity_after_m_s - OWN_V)
    assert slow.rel_speed_in_plane_m_s == pytest.approx(float(np.linalg.norm((after - vo)[:2])))


def test_a_speed_change_stays_in_the_speed_band_or_is_not_offered():
    rel, vo = CONVERGING
    # The slower speed this needs (8.6 m/s) is below a 9 m/s floor: the turn is flown.
    floor = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=15.0, min_speed_m_s=9.0)
    aim = choose_aim_point(
        OWN_V, [rel], [vo], [15.0], [True], floor, margin_m=10.0, speed_change=True
    ).aim
    assert aim is not None and not aim.speed_change
