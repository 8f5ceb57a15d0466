"""The daemon live against the mock autopilot over UDP loopback, faster than real time."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from companion.offline.live import fly_live
from companion.service.config import CompanionConfig, SafetyConfig
from sitl_mock import mock_config_from_dict

SPEEDUP = 20.0
LIMITS = {
    "max_load_factor_g": 0.5,
    "max_speed_m_s": 12,
    "max_climb_rate_m_s": 3,
    "max_descent_rate_m_s": 2,
    "max_tangential_accel_m_s2": 3,
}


def body(id_, pos, vel, radius=10, **kw):
    return {"id": id_, "position_m": pos, "velocity_m_s": vel, "radius_m": radius, **kw}


def mission_north(intruders, duration=70, flavour="px4", limits=LIMITS, mock=None, **kw):
    """A multirotor flying a mission north at 8 m/s at 30 m, and the given intruders."""
    data = {
        "name": kw.pop("name", "t"),
        "duration_s": duration,
        "velocity_time_constant_s": 0.3,
        "ownship": {"position_m": [0, 0, -30], "velocity_m_s": [8, 0, 0], "radius_m": 5},
        "intruders": intruders,
        "limits": limits,
        "avoidance": {"separation_margin_m": 10, "alert_horizon_s": 30},
        "mock": {
            "start": "airborne",
            "mission_m": [[430, 0, -30], [430, 300, -30]],
            **(mock or {}),
        },
    }
    return mock_config_from_dict(data, flavour)


ENCOUNTERS = {
    "head_on": [body("HEADON", [500, 1, -30], [-8, 0, 0])],
    "crossing_from_left": [body("LEFT", [200, -200, -30], [0, 8, 0])],
    "crossing_from_right": [body("RIGHT", [200, 200, -30], [0, -8, 0])],
    "overtaking_a_slow_one": [body("SLOWAHEAD", [150, 0.5, -30], [2, 0, 0])],
    "slow_crossing": [body("SLOW", [250, -62, -30], [0, 2, 0])],
    "fast_head_on": [body("FAST", [1200, -2, -30], [-30, 0, 0], radius=15)],
    "two_at_once": [body("A", [500, 1, -30], [-8, 0, 0]), body("B", [240, -240, -30], [0, 8, 0])],
    "three_at_once": [
        body("A", [500, 1, -30], [-8, 0, 0]),
        body("B", [240, -240, -30], [0, 8, 0]),
        body("C", [260, 230, -30], [0, -7, 0]),
    ],
    "intruder_turns_mid_avoidance": [
        body(
            "TURNER",
            [500, 30, -30],
            [-8, 0, 0],
            manoeuvres=[{"start_s": 14, "duration_s": 3, "turn_rate_rad_s": 0.15}],
        )
    ],
}


def check(result, expect_takeover=True):
    radius = result.protected_radius_m
    sep = result.separation_m.min(axis=0)
    assert np.all(sep >= radius), f"separation {sep} below {radius}"
    assert result.max_load_factor_g <= 0.5 + 1e-9
    if expect_takeover:
        assert result.took_over
        assert result.handed_back, [d.summary() for d in result.decisions if d.transition]
        assert result.mission_resumed()


LIVE = [(name, "px4") for name in sorted(ENCOUNTERS)] + [
    (name, "ardupilot") for name in ("head_on", "three_at_once", "intruder_turns_mid_avoidance")
]
"""Flown live: every encounter for PX4, three for ArduPilot (GUIDED taken and AUTO resumed
are the same in each). tests/test_core_encounters.py flies every straight one for both
flavours through the core, where the host's speed does not matter."""


@pytest.mark.parametrize(("encounter", "flavour"), LIVE)
async def test_encounter_keeps_separation_and_hands_back(encounter, flavour):
    config = mission_north(ENCOUNTERS[encounter], flavour=flavour)
    result = await fly_live(
        config,
        speedup=SPEEDUP,
        duration_s=90,
        until=lambda ap, d: (
            bool(ap.reached) and ap.reached[-1][1] >= 1 and d.state.state.value == "clear"
        ),
    )
    check(result)
    assert result.daemon.setpoints_sent > 0
    texts = " ".join(result.daemon.statustexts)
    assert "ALERT" in texts and "avoiding" in texts and "handed back" in texts
    mock = result.mock
    assert mock.received_names.get("STATUSTEXT", 0) >= 3
    assert mock.received_names.get("COLLISION", 0) >= 1  # the threat, while it lasts
    # The streams it needs, asked for with SET_MESSAGE_INTERVAL from its own component.
    assert (191, 511) in mock.commands_seen
    assert mock.received_names.get("HEARTBEAT", 0) >= 3


async def test_intruder_dropping_out_and_coming_back_is_predicted_through_the_gap():
    config = mission_north(
        [body("GAPPY", [500, 1, -30], [-8, 0, 0])], mock={"absent": {"GAPPY": [[14, 17]]}}
    )
    result = await fly_live(config, speedup=SPEEDUP, duration_s=90)
    check(result)
    assert set(result.daemon.world.seen_ids) == {"A00001"}


@pytest.mark.parametrize(
    ("geometry", "flavour"),
    # One flavour a geometry (tests/test_fixed_wing.py flies each geometry for both, at another
    # airframe's limits): this one is the slower aircraft at its 30-degree bank.
    [("head_on", "px4"), ("crossing", "ardupilot")],
)
async def test_fixed_wing_avoids_by_turning_within_its_bank_limit(geometry, flavour):
    intruder = (
        body("FW", [900, 3, -60], [-18, 0, 0], radius=15)
        if geometry == "head_on"
        else body("FW", [450, -450, -60], [0, 18, 0], radius=15)
    )
    data = {
        "duration_s": 90,
        "ownship": {"position_m": [0, 0, -60], "velocity_m_s": [18, 0, 0], "radius_m": 5},
        "intruders": [intruder],
        "limits": {
            "max_load_factor_g": 0.6,
            "min_speed_m_s": 14,
            "max_speed_m_s": 25,
            "max_climb_rate_m_s": 3,
            "max_descent_rate_m_s": 3,
            "max_tangential_accel_m_s2": 2,
        },
        "avoidance": {"separation_margin_m": 15, "alert_horizon_s": 35},
        "mock": {
            "start": "airborne",
            "frame": "fixed_wing",
            "max_bank_deg": 30,
            "mission_m": [[2500, 0, -60], [2500, 1000, -60]],
            "time_constant_s": 1.0,
        },
    }
    config = mock_config_from_dict(data, flavour)
    result = await fly_live(config, speedup=SPEEDUP, duration_s=80)
    radius = result.protected_radius_m
    assert np.all(result.separation_m.min(axis=0) >= radius)
    assert result.max_load_factor_g <= 0.6 + 1e-9
    assert result.took_over and result.handed_back
    speeds = np.linalg.norm(np.array(result.truth.own_vel_m_s), axis=1)
    assert speeds.min() >= 14 - 1e-6  # it never slowed to a hover
    # Turns, the autopilot keeping speed and height: ArduPlane's GUIDED commands, PX4's path.
    got = result.mock.received_names
    assert got.get("SET_ATTITUDE_TARGET", 0) == 0
    assert got.get("SET_POSITION_TARGET_LOCAL_NED", 0) == 0
    if flavour == "ardupilot":
        assert got.get("COMMAND_INT", 0) > 5
    else:
        assert got.get("SET_POSITION_TARGET_GLOBAL_INT", 0) > 20
    altitude = -np.array(result.truth.own_pos_m)[:, 2]
    assert np.abs(altitude - 60.0).max() < 2.0


async def test_no_threat_means_the_daemon_never_takes_the_vehicle():
    config = mission_north([body("FARAWAY", [300, 300, -30], [0, 8, 0])], duration=40)
    result = await fly_live(config, speedup=SPEEDUP)
    assert not result.took_over and result.daemon.setpoints_sent == 0
    assert set(result.truth.mode) == {"MISSION"}
    assert result.mock.received_names.get("HEARTBEAT", 0) > 0  # the companion's own
    assert result.daemon.ready.is_set()


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
async def test_pilot_takeover_while_avoiding_is_obeyed_and_not_fought(flavour):
    config = mission_north(ENCOUNTERS["head_on"], flavour=flavour)
    fired = []

    def pilot(ap, daemon):
        if (
            not fired
            and ap.mode in ("OFFBOARD", "GUIDED")
            and daemon.state.state.value == "avoiding"
            and ap.t_s > 12
        ):
            ap.pilot_takeover()
            fired.append(ap.t_s)

    result = await fly_live(config, speedup=SPEEDUP, duration_s=45, during=pilot)
    assert fired, "the companion never took the vehicle"
    after = [m for t, m in zip(result.truth.t_s, result.truth.mode, strict=True) if t > fired[0]]
    assert set(after) == {"POSCTL" if flavour == "px4" else "LOITER"}  # never retaken
    yielded = [d for d in result.decisions if d.event.value == "override"]
    assert yielded and yielded[0].t_s - fired[0] < 0.5
    assert any("chosen by a pilot or GCS" in t for t in result.daemon.statustexts)
    # No setpoint after the yield: the mock saw none once the vehicle was the pilot's.
    assert result.daemon.streaming is False


async def test_retake_after_pilot_override_when_configured():
    config = mission_north(ENCOUNTERS["head_on"])
    fired = []

    def pilot(ap, daemon):
        if not fired and ap.mode == "OFFBOARD" and ap.t_s > 12:
            ap.pilot_takeover("MISSION")
            fired.append(ap.t_s)

    base = CompanionConfig()
    cfg = replace(base, safety=replace(base.safety, retake_after_pilot_override=True))
    result = await fly_live(config, speedup=SPEEDUP, duration_s=45, during=pilot, config=cfg)
    takeovers = [d for d in result.decisions if d.action.value == "take_over"]
    assert fired and len(takeovers) >= 2
    assert np.all(result.separation_m.min(axis=0) >= result.protected_radius_m)


async def test_stale_ownship_state_stops_the_setpoints_at_once():
    config = mission_north(ENCOUNTERS["head_on"])
    cut = []

    def starve(ap, daemon):
        if not cut and ap.mode == "OFFBOARD" and ap.t_s > 12:
            ap.rates_hz["GLOBAL_POSITION_INT"] = 0.0  # the position stream stops
            cut.append(ap.t_s)

    result = await fly_live(config, speedup=SPEEDUP, duration_s=30, during=starve)
    assert cut
    stale = [d for d in result.decisions if d.event.value == "stale"]
    assert stale and stale[0].action.value == "stop"
    # state_timeout_s = 0.5 s, decided in vehicle time. Usually 0.50-0.62 s here; the upper
    # bound allows for the mock and the daemon sharing one event loop at 20x real time, where
    # 30 ms of the loop busy elsewhere is 0.6 s of vehicle time.
    assert 0.4 <= stale[0].t_s - cut[0] <= 1.2
    assert any(t.startswith("angleshift: stopped: position") for t in result.daemon.statustexts)
    assert result.daemon.streaming is False
    # The autopilot's own failsafe then applies: PX4 leaves OFFBOARD for Position.
    assert result.truth.mode[-1] == "POSCTL"


async def test_lost_heartbeat_stops_the_setpoints():
    config = mission_north(ENCOUNTERS["head_on"], flavour="ardupilot")
    cut = []

    def silence(ap, daemon):
        if not cut and ap.mode == "GUIDED" and ap.t_s > 12:
            ap.rates_hz["HEARTBEAT"] = 0.0
            cut.append(ap.t_s)

    result = await fly_live(config, speedup=SPEEDUP, duration_s=30, during=silence)
    stale = [d for d in result.decisions if d.event.value == "stale"]
    assert stale and "heartbeat lost" in stale[0].reason
    assert 2.5 <= stale[0].t_s - cut[0] <= 4.5  # heartbeat_timeout_s = 3
    assert result.daemon.streaming is False


@pytest.mark.parametrize(
    ("mock", "altitude_m", "why"),
    [({"start": "landed"}, 0, "disarmed"), ({"mode": "MANUAL"}, 30, "mode MANUAL")],
)
async def test_never_takes_over_when_disarmed_landed_or_in_an_excluded_mode(mock, altitude_m, why):
    # An intruder straight at the vehicle, wherever it is: a threat it may not act on.
    intruder = body("HEADON", [200, 1, -altitude_m], [-8, 0, 0])
    config = mission_north([intruder], duration=30, mock=mock)
    result = await fly_live(config, speedup=SPEEDUP)
    assert not result.took_over and result.daemon.setpoints_sent == 0
    assert any(why in d.reason for d in result.decisions if d.event.value == "ineligible")


async def test_own_transponder_is_not_a_threat():
    config = mission_north(
        [body("FARAWAY", [300, 300, -30], [0, 8, 0])], duration=20, mock={"ownship_icao": 0xC0FFEE}
    )
    base = CompanionConfig()
    cfg = replace(base, traffic=replace(base.traffic, ownship_icao=0xC0FFEE))
    result = await fly_live(config, speedup=SPEEDUP, config=cfg)
    assert not result.took_over
    assert result.daemon.ingest.stats.own_transponder > 5
    assert "C0FFEE" not in result.daemon.world.seen_ids


def test_safety_defaults_are_named_with_units():
    s = SafetyConfig()
    assert s.state_timeout_s == 0.5 and s.track_timeout_s == 5.0 and s.heartbeat_timeout_s == 3
    assert not s.retake_after_pilot_override


async def test_noisy_intruder_climb_rates_do_not_move_the_vehicle_vertically():
    # ADS-B as a SITL gives it: 2 Hz, 20 % dropouts, 5 m position and 0.5 m/s velocity noise.
    # The intruder flies level; only its reported vertical velocity is noisy. A horizontal
    # avoidance must keep the vehicle at its altitude (it used to climb 10 m, or dive).
    noisy = {
        "rate_hz": 2,
        "dropout_probability": 0.2,
        "position_noise_m": 5,
        "velocity_noise_m_s": 0.5,
        "seed": 3,
    }
    config = mission_north(ENCOUNTERS["head_on"], mock={"traffic": noisy})
    result = await fly_live(config, speedup=SPEEDUP, duration_s=60)
    assert result.took_over
    altitude = -np.array(result.truth.own_pos_m)[:, 2]
    assert np.abs(altitude - 30.0).max() < 1.0, (altitude.min(), altitude.max())
    assert np.all(result.separation_m.min(axis=0) >= result.protected_radius_m)
