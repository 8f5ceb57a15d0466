"""The world's new tracks: proximity-sensor returns as static obstacles, Remote ID and UTM
reports as traffic (placement, frames, expiry, bounds, the vehicle's own broadcast)."""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.ingest import AttitudeFix, Heartbeat, OwnshipFix, TrafficReport
from companion.core.pipeline import CoreConfig, Pipeline
from companion.core.scene import TrackSource
from companion.core.sources import ObstacleFrame, ObstaclePoint, ObstacleScan
from companion.core.world import OwnTransponder, World, WorldSettings
from companion.schema.mapping import core_config
from companion.schema.service import parse_config
from guidance.frames import ned_to_geodetic

ORIGIN = (47.0, 8.0, 500.0)


def fix(t_s, north=0.0, east=0.0, vel=(0.0, 0.0, 0.0), alt=530.0) -> OwnshipFix:
    lat, lon, _ = ned_to_geodetic(np.array([north, east, 0.0]), ORIGIN)
    return OwnshipFix(t_s, float(lat), float(lon), alt, np.array(vel, dtype=float), None)


def world(**settings) -> World:
    w = World(WorldSettings(**settings))
    w.origin = ORIGIN
    return w


def sweep(ranges_m, frame=ObstacleFrame.BODY, offset_deg=0.0, inc_deg=5.0, sensor=158):
    """A scan of len(ranges_m) elements from ``offset_deg`` (nan unknown, inf clear)."""
    n = len(ranges_m)
    return ObstacleScan(
        sensor,
        None,
        frame,
        np.radians(offset_deg + inc_deg * np.arange(n)),
        np.array(ranges_m, dtype=float),
        0.2,
        40.0,
    )


def test_body_frame_returns_turn_with_the_vehicles_yaw_at_the_scan():
    w = world()
    w.update(fix(10.0, north=100.0, east=50.0), 10.0)
    w.update(AttitudeFix(0.0, 0.0, 0.0, math.radians(90.0)), 10.0)  # facing east
    w.update(sweep([20.0]), 10.0)  # 20 m straight ahead of the sensor
    (obs,) = w.obstacles.current(10.0)
    assert obs.id == "OBS-158-0"
    np.testing.assert_allclose(obs.position_m, [100.0, 70.0, -30.0], atol=1e-6)


def test_north_frame_returns_ignore_the_yaw_and_an_unset_frame_follows_the_autopilot():
    for frame, flavour, east in [
        (ObstacleFrame.NORTH, "ardupilot", 0.0),
        (ObstacleFrame.UNSET, "px4", 0.0),  # PX4: frame 0 is north-aligned
        (ObstacleFrame.UNSET, "ardupilot", 20.0),  # ArduPilot ignores it: the heading's
    ]:
        w = world()
        w.update(Heartbeat(1, 1, 2, 3, True, "AUTO", flavour), 10.0)
        w.update(fix(10.0), 10.0)
        w.update(AttitudeFix(0.0, 0.0, 0.0, math.radians(90.0)), 10.0)
        w.update(sweep([20.0], frame=frame), 10.0)
        (obs,) = w.obstacles.current(10.0)
        np.testing.assert_allclose(obs.position_m[:2], [20.0 - east, east], atol=1e-6)


def test_a_scan_is_placed_where_and_as_the_vehicle_was_when_it_was_taken():
    w = world()
    w.update(fix(10.0, vel=(10.0, 0.0, 0.0)), 10.0)
    w.update(AttitudeFix(0.0, 0.0, 0.0, 0.0), 10.0)
    w.update(AttitudeFix(0.0, 0.0, 0.0, math.radians(90.0)), 10.5)  # turned later
    w.update(sweep([20.0]), 10.2)  # taken at 10.2 s: 2 m further north, still facing north
    (obs,) = w.obstacles.current(10.5)
    np.testing.assert_allclose(obs.position_m, [22.0, 0.0, -30.0], atol=1e-6)


def test_each_sector_keeps_its_nearest_return_and_clears_when_seen_clear():
    w = world()
    w.update(fix(10.0), 10.0)
    w.update(AttitudeFix(0.0, 0.0, 0.0, 0.0), 10.0)
    # 1-degree elements: five fall in sector 0 (-2.5..2.5 deg), the nearest stands for it.
    w.update(sweep([30.0, 12.0, 25.0, math.nan, 18.0], offset_deg=-2.0, inc_deg=1.0), 10.0)
    (obs,) = w.obstacles.current(10.0)
    assert obs.id == "OBS-158-0"
    np.testing.assert_allclose(
        obs.position_m[:2],
        [12 * math.cos(math.radians(-1)), -12 * math.sin(math.radians(1))],
        atol=1e-6,
    )
    w.update(sweep([math.nan]), 10.1)  # unknown: says nothing, the point stays
    assert len(w.obstacles.current(10.1)) == 1
    w.update(sweep([math.inf]), 10.2)  # seen clear: the point goes
    assert w.obstacles.current(10.2) == []


def test_obstacles_expire_and_are_bounded_farthest_first():
    w = world(obstacle_timeout_s=2.0, max_obstacles=3)
    w.update(fix(10.0), 10.0)
    w.update(AttitudeFix(0.0, 0.0, 0.0, 0.0), 10.0)
    w.update(sweep([10.0, 30.0, 20.0, 5.0], inc_deg=90.0), 10.0)
    kept = sorted(round(float(np.linalg.norm(o.position_m[:2]))) for o in w.obstacles.current(10.0))
    assert kept == [5, 10, 20] and w.obstacles.evicted == 1
    w.update(sweep([8.0]), 11.5)
    assert len(w.obstacles.current(12.1)) == 1  # the three seen at 10.0 s are 2.1 s old
    assert w.obstacles.current(13.6) == []


def test_obstacles_are_static_tracks_with_their_own_radius_in_the_scene():
    w = world(ownship_radius_m=5.0, intruder_radius_m=10.0, obstacle_radius_m=2.0)
    w.update(fix(10.0), 10.0)
    w.update(AttitudeFix(0.0, 0.0, 0.0, 0.0), 10.0)
    lat, lon, _ = ned_to_geodetic(np.array([500.0, 0.0, 0.0]), ORIGIN)
    w.update(
        TrafficReport(
            "RID-AB",
            TrackSource.REMOTE_ID,
            float(lat),
            float(lon),
            530.0,
            np.array([-8.0, 0, 0]),
            0.0,
        ),
        10.0,
    )
    w.update(sweep([15.0]), 10.0)
    sc = w.scene(10.0)
    assert sc.ids == ("RID-AB", "OBS-158-0")
    assert sc.sources == (TrackSource.REMOTE_ID, TrackSource.OBSTACLE)
    np.testing.assert_allclose(sc.radius_m, [15.0, 7.0])
    np.testing.assert_allclose(sc.velocity_m_s[1], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(sc.position_m[1], [15.0, 0.0, -30.0], atol=1e-6)


def test_a_body_frame_scan_without_an_attitude_is_not_placed():
    w = world()
    w.update(sweep([15.0]), 10.0)  # nothing known yet
    w.update(fix(10.0), 10.0)
    w.update(sweep([15.0]), 10.0)  # a position, but no heading
    assert w.obstacles.current(10.0) == [] and w.unplaced_scans == 2
    w.update(sweep([15.0], frame=ObstacleFrame.NORTH), 10.0)
    assert len(w.obstacles.current(10.0)) == 1


def test_3d_points_turn_with_the_whole_attitude_and_keep_their_ids():
    w = world()
    w.update(fix(10.0), 10.0)
    w.update(AttitudeFix(0.0, 0.0, math.radians(30.0), math.radians(90.0)), 10.0)  # nose up
    p = ObstaclePoint(158, None, ObstacleFrame.BODY, np.array([10.0, 0.0, 0.0]), 7, 100)
    w.update(p, 10.0)
    (obs,) = w.obstacles.current(10.0)
    assert obs.id == "OBS-158-id7"
    c, s = math.cos(math.radians(30.0)), math.sin(math.radians(30.0))
    np.testing.assert_allclose(obs.position_m, [0.0, 10 * c, -30.0 - 10 * s], atol=1e-6)
    # Without an id: one point per cell and scan (the nearest), a newer scan replaces it.
    for x, scan_ms in [(12.0, 200), (9.0, 200), (11.0, 200), (14.0, 300)]:
        w.update(
            ObstaclePoint(158, None, ObstacleFrame.NORTH, np.array([x, 0.0, 0.0]), None, scan_ms),
            10.0,
        )
    cell = [o for o in w.obstacles.current(10.0) if o.id != "OBS-158-id7"]
    assert [o.id for o in cell] == ["OBS-158-a0e0"]
    np.testing.assert_allclose(cell[0].position_m, [14.0, 0.0, -30.0], atol=1e-6)


def _report(tid, source, north, vel, t_alt=530.0):
    lat, lon, _ = ned_to_geodetic(np.array([north, 0.0, 0.0]), ORIGIN)
    return TrafficReport(
        tid, source, float(lat), float(lon), t_alt, np.array(vel, dtype=float), 0.0
    )


def test_the_vehicles_own_remote_id_is_recognised_once_and_named_for_the_config():
    w = world()
    notices = []
    for k in range(40):
        t = 10.0 + 0.1 * k
        w.update(fix(t, north=8.0 * (t - 10.0), vel=(8.0, 0.0, 0.0)), t)
        n = w.update(
            _report("RID-OWN", TrackSource.REMOTE_ID, 8.0 * (t - 10.0) + 2.0, (8.0, 0, 0)), t
        )
        notices += [n] if n is not None else []
    assert notices == [OwnTransponder("RID-OWN", 0, TrackSource.REMOTE_ID)]
    assert "RID-OWN" not in w.tracks and "RID-OWN" in w.own_ids
    # UTM is not guessed at: the vehicle's own UTM report is dropped by ingest instead.
    w.update(_report("UTM-X", TrackSource.UTM, 8.0 * 3.9 + 2.0, (8.0, 0, 0)), 13.9)
    assert "UTM-X" in w.tracks


def test_the_pipeline_names_the_key_for_the_vehicles_own_remote_id():
    notice = Pipeline._own_notice(OwnTransponder("RID-024D4F434B01", 5, TrackSource.REMOTE_ID))
    assert notice.fields == {
        "track": "RID-024D4F434B01",
        "fix": "set traffic.ownship_remote_id: RID-024D4F434B01",
    }
    adsb = Pipeline._own_notice(OwnTransponder("C0FFEE", 0xC0FFEE))
    assert adsb.fields["fix"] == "set traffic.ownship_icao: 0xC0FFEE"


def test_a_new_obstacle_is_decided_on_at_once():
    pipe = Pipeline(CoreConfig())
    codec = mav.MAVLink(None, 1, 1)

    def feed(msg, component=1):
        codec.srcComponent = component
        return pipe.feed(mav.MAVLink(None, 0, 0).parse_buffer(msg.pack(codec))[0])

    feed(mav.MAVLink_heartbeat_message(2, 12, 129 | 8, 4, 4, 3))
    feed(
        mav.MAVLink_global_position_int_message(
            10_000, 470000000, 80000000, 530_000, 30_000, 800, 0, 0, 0
        )
    )
    feed(mav.MAVLink_attitude_message(10_000, 0.0, 0.0, 0.0, 0, 0, 0))
    ahead = [2000] + [0xFFFF] * 71
    out = feed(mav.MAVLink_obstacle_distance_message(0, 0, ahead, 5, 20, 4000, 0, 0, 12), 158)
    assert len(out.decisions) == 1
    assert pipe.world.scene(10.0).ids == ("OBS-158-0",)
    out = feed(mav.MAVLink_obstacle_distance_message(0, 0, ahead, 5, 20, 4000, 0, 0, 12), 158)
    assert out.decisions == []  # the same point again: the next position decides
    right = [0xFFFF] * 18 + [1500] + [0xFFFF] * 53
    out = feed(mav.MAVLink_obstacle_distance_message(0, 0, right, 5, 20, 4000, 0, 0, 12), 158)
    assert out.decisions == []  # new, but one decision per position at most
    assert pipe.world.scene(10.0).ids == ("OBS-158-0", "OBS-158-18")


def test_the_new_keys_reach_the_world_and_ingest():
    cfg = parse_config(
        {
            "avoidance": {"obstacle_radius_m": 3.5},
            "safety": {"obstacle_timeout_s": 2.0, "max_obstacles": 40},
            "traffic": {"ownship_remote_id": "RID-024D4F434B01"},
        }
    )
    core = core_config(cfg)
    assert (core.world.obstacle_radius_m, core.world.obstacle_timeout_s) == (3.5, 2.0)
    assert core.world.max_obstacles == 40
    assert core.ingest.ownship_remote_id == "RID-024D4F434B01"
    defaults = core_config(parse_config(None)).world
    assert (defaults.obstacle_radius_m, defaults.obstacle_timeout_s) == (2.0, 5.0)
