"""Each new track source flown end to end against the mock over UDP: a Remote ID intruder
head-on, a UTM intruder head-on, and a static obstacle on the mission path that only the
proximity sensor sees. Each is taken over for, passed with the separation kept (the mock's
truth), and handed back to the mission. Bounds are in vehicle time, never the wall clock."""

from __future__ import annotations

import numpy as np
import pytest
from test_daemon import SPEEDUP, body, mission_north

from companion.core.scene import TrackSource
from companion.offline.live import LiveResult, fly_live
from companion.service.config import CompanionConfig, SafetyConfig

POLE = {"id": "POLE", "position_m": [150, 1], "radius_m": 3}
LIDAR_M = 80
"""The sensor's range: 10 s ahead at 8 m/s, time for a plan within 0.5 g."""
PATIENT = CompanionConfig(safety=SafetyConfig(state_timeout_s=2.0, heartbeat_timeout_s=6.0))
"""Wider stale-data limits than the defaults: at 20x a 25 ms stall of a loaded machine is
0.5 s of vehicle time, a stale stop. These flights are about the sources; the stops have
their own tests."""


def handed_back(_ap, daemon) -> bool:
    return any(d.event.value == "handed_back" for d in daemon.decisions or ())


def episode(result: LiveResult) -> tuple[float, float]:
    """(first take-over, hand-back) vehicle times of the avoidance (a stop on stale data, as
    a loaded machine may cause, splits it in parts: the first and the last count)."""
    eps = result.episodes()
    assert eps and handed_back(None, result.daemon), [d.summary() for d in result.decisions]
    return eps[0][0], eps[-1][1]


def threat_sources(result: LiveResult) -> set[TrackSource]:
    return {d.threat_source for d in result.decisions if d.threat_source is not None}


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
@pytest.mark.parametrize(
    ("report", "source", "track"),
    [
        ("remote_id", TrackSource.REMOTE_ID, "RID-024D4F434B01"),
        ("utm", TrackSource.UTM, "UTM-A55AA00001"),
    ],
)
async def test_an_intruder_head_on_is_avoided_from_its_report(report, source, track, flavour):
    config = mission_north(
        [body("X1", [500, 1, -30], [-8, 0, 0])],
        duration=60,
        flavour=flavour,
        mock={"report": {"X1": report}},
    )
    result = await fly_live(
        config, speedup=SPEEDUP, config=PATIENT, duration_s=60, until=handed_back
    )
    start, end = episode(result)
    assert start < 10.0 and end < 50.0  # vehicle time
    assert threat_sources(result) == {source}
    assert set(result.daemon.world.seen_ids) == {track}
    sep = float(result.separation_m.min())
    assert sep >= result.protected_radius_m[0], f"separation {sep:.1f} m"
    assert result.max_load_factor_g <= 0.5 + 1e-9
    assert result.daemon.ingest.stats.rejected == {}
    assert result.mock.received_names.get("COLLISION", 0) >= 1
    assert result.mock.mode == result.mock.table.mission_mode()  # handed back to its mission


@pytest.mark.parametrize(("flavour", "frame"), [("px4", "body_frd"), ("ardupilot", "local_ned")])
async def test_an_obstacle_seen_only_by_the_proximity_sensor_is_avoided(flavour, frame):
    # The one intruder the scenario format asks for is never reported.
    config = mission_north(
        [body("FAR", [-3000, 0, -30], [0, 0, 0])],
        duration=60,
        flavour=flavour,
        mock={
            "absent": {"FAR": [[0, 60]]},
            "obstacles": [POLE],
            "proximity": {"rate_hz": 10, "max_distance_m": LIDAR_M, "frame": frame},
        },
    )
    result = await fly_live(
        config, speedup=SPEEDUP, config=PATIENT, duration_s=60, until=handed_back
    )
    start, end = episode(result)
    # Seen at 80 m from 8 m/s: not before 8 s of flight; passed and handed back by 35 s.
    assert 7.0 < start < 14.0 and end < 35.0
    assert threat_sources(result) == {TrackSource.OBSTACLE}
    assert all(d.threat_id.startswith("OBS-158-") for d in result.decisions if d.threat)
    assert result.daemon.world.tracks == {}
    own = np.array(result.truth.own_pos_m)
    to_surface = np.hypot(own[:, 0] - 150, own[:, 1] - 1).min() - POLE["radius_m"]
    # The companion protects ownship radius + obstacle radius around each return.
    cfg = result.daemon.config
    assert to_surface >= cfg.vehicle.radius_m + cfg.avoidance.obstacle_radius_m, to_surface
    assert result.max_load_factor_g <= 0.5 + 1e-9
    assert result.mock.mode == result.mock.table.mission_mode()  # handed back to its mission
    assert result.daemon.ingest.stats.rejected == {}
