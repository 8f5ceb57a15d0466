"""A fixed-wing avoiding against the mock, on each flavour: the service gives turns, the
autopilot keeps its speed and height, and every limit of the airframe holds from the take-over
to well after the hand-back (from the mock's truth). And the airframe guard: a limit broken
stops the commanding and hands the aircraft to the autopilot's own mode."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np
import pytest

from companion.offline.live import fly_live
from companion.service.config import CompanionConfig
from sitl_mock import mock_config_from_dict

SPEEDUP = 10.0
"""Half the other live tests' pace: at 20x a loaded machine's stall of 25 ms of wall time is a
stale ownship state (0.5 s of vehicle time), and these flights are about the airframe."""
MIN_SPEED, MAX_SPEED = 15.0, 28.0
MAX_BANK_DEG = 35.0
ALTITUDE_M = 100.0
BAND_M = CompanionConfig().safety.max_altitude_error_m
AFTER_HAND_BACK_S = 8.0
"""Each flight goes on this long after the hand-back: the autopilot's own turn back is in it."""

ENCOUNTERS = {
    # 22 m/s and a protected radius of 100 m, as the SITL flight that found the old setpoints'
    # faults: an intruder head-on at 25 m/s, one crossing from the right, a slow one overtaken.
    "head_on": {"position_m": [1700, 5, -100], "velocity_m_s": [-25, 0, 0]},
    "crossing": {"position_m": [900, 900, -100], "velocity_m_s": [0, -22, 0]},
    "overtaking": {"position_m": [450, 3, -100], "velocity_m_s": [10, 0, 0]},
}


def scenario(encounter: str, flavour: str):
    data = {
        "name": f"fixed-wing {encounter}",
        "duration_s": 120,
        "ownship": {"position_m": [0, 0, -ALTITUDE_M], "velocity_m_s": [22, 0, 0], "radius_m": 10},
        "intruders": [{"id": "FW", "radius_m": 90, **ENCOUNTERS[encounter]}],
        "limits": {
            "max_load_factor_g": 1.0,
            "min_speed_m_s": MIN_SPEED,
            "max_speed_m_s": MAX_SPEED,
            "max_climb_rate_m_s": 3,
            "max_descent_rate_m_s": 2,
            "max_tangential_accel_m_s2": 2,
        },
        "avoidance": {"separation_margin_m": 15, "alert_horizon_s": 40},
        "mock": {
            "start": "airborne",
            "frame": "fixed_wing",
            "max_bank_deg": MAX_BANK_DEG,
            "mission_m": [[4000, 0, -100], [4000, 1500, -100]],
            "time_constant_s": 1.0,
        },
    }
    return mock_config_from_dict(data, flavour)


@dataclass
class Truth:
    """The airframe as the mock flew it, every step: vehicle s, m/s, m, rad."""

    t: list[float] = field(default_factory=list)
    airspeed: list[float] = field(default_factory=list)
    altitude: list[float] = field(default_factory=list)
    roll: list[float] = field(default_factory=list)

    def record(self, ap, daemon) -> None:
        v = ap.vehicle
        self.t.append(ap.t_s)
        self.airspeed.append(v.airspeed_m_s)
        self.altitude.append(-float(v.pos[2]))
        self.roll.append(v.roll)

    def since(self, t0: float) -> dict[str, np.ndarray]:
        t = np.array(self.t)
        keep = t >= t0
        return {
            "airspeed": np.array(self.airspeed)[keep],
            "altitude": np.array(self.altitude)[keep],
            "roll": np.array(self.roll)[keep],
        }


def handed_back_long_ago(ap, daemon) -> bool:
    back = [d.t_s for d in daemon.decisions or () if d.event.value == "handed_back"]
    return bool(back) and daemon.state.state.value == "clear" and ap.t_s > back[-1] + 8.0


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
@pytest.mark.parametrize("encounter", sorted(ENCOUNTERS))
async def test_a_fixed_wing_keeps_separation_and_its_airframe_limits_through_the_hand_back(
    encounter, flavour
):
    truth = Truth()
    result = await fly_live(
        scenario(encounter, flavour),
        speedup=SPEEDUP,
        duration_s=100,
        during=truth.record,
        until=handed_back_long_ago,
    )
    assert result.took_over and result.handed_back
    sep = result.separation_m.min(axis=0)
    assert np.all(sep >= result.protected_radius_m), sep
    took = min(d.t_s for d in result.decisions if d.action.value == "take_over")
    back = max(d.t_s for d in result.decisions if d.event.value == "handed_back")
    assert result.mock.t_s >= back + AFTER_HAND_BACK_S - 0.5
    seen = truth.since(took)
    assert seen["airspeed"].min() >= MIN_SPEED and seen["airspeed"].max() <= MAX_SPEED
    assert np.abs(seen["altitude"] - ALTITUDE_M).max() <= BAND_M
    # The autopilot's own hand-back turn may touch the limit: the mock's velocity model
    # rounds its bank to within a tenth of a degree.
    assert np.degrees(np.abs(seen["roll"])).max() <= MAX_BANK_DEG + 0.1
    assert result.max_load_factor_g <= 1.0
    # The interface each autopilot reads as meant, and nothing it would misread.
    got = result.mock.received_names
    assert got.get("SET_ATTITUDE_TARGET", 0) == 0
    if flavour == "ardupilot":
        assert got.get("COMMAND_INT", 0) >= 10  # CHANGE_HEADING, _ALTITUDE, _SPEED
        assert got.get("SET_POSITION_TARGET_GLOBAL_INT", 0) == 0
    else:
        assert got.get("SET_POSITION_TARGET_GLOBAL_INT", 0) > 100  # the path, streamed
        assert got.get("COMMAND_INT", 0) == 0
    assert not any(d.event.value == "airframe_limit" for d in result.decisions)


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
async def test_an_engine_failure_while_avoiding_makes_the_service_hand_the_aircraft_back(
    flavour, caplog
):
    # Out of thrust, the autopilot holds its airspeed by giving up height: once the aircraft
    # has left the altitude band for airframe_confirm_s, the service stops and falls back.
    truth, failed = Truth(), []

    def fail_the_engine(ap, daemon) -> None:
        truth.record(ap, daemon)
        if not failed and ap.mode in ("GUIDED", "OFFBOARD") and ap.t_s > 6.0:
            ap.engine_failure()
            failed.append(ap.t_s)

    caplog.set_level(logging.WARNING, logger="angleshift")
    base = CompanionConfig()
    cfg = replace(base, safety=replace(base.safety, airframe_fallback="loiter"))
    result = await fly_live(
        scenario("head_on", flavour),
        speedup=SPEEDUP,
        duration_s=60,
        during=fail_the_engine,
        config=cfg,
        until=lambda ap, d: d.state.state.value == "yielded" and ap.mode == "LOITER",
    )
    assert failed
    fell = [d for d in result.decisions if d.event.value == "airframe_limit"]
    assert len(fell) == 1, [d.summary() for d in result.decisions if d.transition]
    d = fell[0]
    assert d.action.value == "fall_back" and d.restore_mode == "LOITER"
    assert d.violation is not None and d.violation.limit.value in ("altitude", "airspeed_low")
    # Within the band's worth of a glide (2 to 3 m/s down) and the confirmation time.
    assert 4.0 <= d.t_s - failed[0] <= 25.0
    assert result.mock.mode == "LOITER"
    texts = result.daemon.statustexts
    assert any(t.startswith("angleshift: stopped: ") and "LOITER" in t for t in texts), texts
    assert any("airframe_limit" in r.getMessage() for r in caplog.records)
    # Not a command more after the fall-back (ArduPlane's heading released, PX4's stream over).
    assert result.daemon.streaming is False
    if flavour == "ardupilot":
        assert any("heading released" in t for t in texts)
