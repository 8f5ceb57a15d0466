"""The limits the autopilot itself applies, read from its parameters: the service plans within
the tighter of them and its configuration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.autopilot_limits import autopilot_caps, tighter
from companion.offline.live import fly_live
from guidance.frames import G_M_S2
from guidance.limits import VehicleLimits
from tests.test_daemon import ENCOUNTERS, mission_north

CONFIGURED = VehicleLimits(
    max_load_factor_g=0.5,
    max_speed_m_s=12.0,
    max_climb_rate_m_s=3.0,
    max_descent_rate_m_s=2.0,
    max_tangential_accel_m_s2=3.0,
)


def test_arducopter_parameters_cap_speed_rates_acceleration_and_lean():
    caps = autopilot_caps(
        "ardupilot",
        False,
        {
            "WPNAV_SPEED": 1000.0,
            "WPNAV_SPEED_UP": 250.0,
            "WPNAV_SPEED_DN": 150.0,
            "WPNAV_ACCEL": 250.0,
            "ANGLE_MAX": 3000.0,
        },
    )
    assert caps["max_speed_m_s"] == pytest.approx(10.0)
    assert caps["max_climb_rate_m_s"] == pytest.approx(2.5)
    assert caps["max_descent_rate_m_s"] == pytest.approx(1.5)
    assert caps["max_tangential_accel_m_s2"] == pytest.approx(2.5)
    # WPNAV_ACCEL (0.25 g) is tighter than the lean limit (tan 30 deg = 0.58 g).
    assert caps["max_load_factor_g"] == pytest.approx(2.5 / G_M_S2)
    limits = tighter(CONFIGURED, caps)
    assert limits.max_speed_m_s == pytest.approx(10.0)
    assert limits.max_load_factor_g == pytest.approx(2.5 / G_M_S2)
    assert limits.max_climb_rate_m_s == pytest.approx(2.5)


def test_px4_parameters_cap_and_never_raise_the_configured_limits():
    caps = autopilot_caps(
        "px4",
        False,
        {
            "MPC_XY_VEL_MAX": 20.0,
            "MPC_Z_VEL_MAX_UP": 3.0,
            "MPC_Z_VEL_MAX_DN": 1.0,
            "MPC_TILTMAX_AIR": 45.0,
        },
    )
    limits = tighter(CONFIGURED, caps)
    assert limits.max_speed_m_s == 12.0  # the configuration's, tighter than PX4's 20
    assert limits.max_descent_rate_m_s == 1.0
    assert limits.max_load_factor_g == 0.5  # tan 45 deg = 1 g is looser
    assert math.isclose(caps["max_load_factor_g"], 1.0)


def test_fixed_wing_and_unread_parameters_cap_nothing():
    assert autopilot_caps("ardupilot", True, {"WPNAV_SPEED": 100.0}) == {}
    assert tighter(CONFIGURED, autopilot_caps("px4", False, {})) is CONFIGURED


def test_the_pipeline_plans_with_the_autopilots_limits_once_read():
    from companion.core.pipeline import CoreConfig, Pipeline
    from companion.core.settings import AvoiderConfig

    pipe = Pipeline(CoreConfig(avoider=AvoiderConfig(limits=CONFIGURED)))
    codec = mav.MAVLink(None, 1, 1)

    def feed(msg):
        return pipe.feed(mav.MAVLink(None, 0, 0).parse_buffer(msg.pack(codec))[0])

    feed(
        codec.heartbeat_encode(
            mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 129, 4, 4, 3
        )
    )
    feed(codec.global_position_int_encode(1000, 470000000, 80000000, 530000, 30000, 0, 0, 0, 0))
    out = feed(codec.param_value_encode(b"WPNAV_SPEED", 800.0, mav.MAV_PARAM_TYPE_REAL32, 10, 1))
    assert pipe.config.avoider.limits.max_speed_m_s == pytest.approx(8.0)
    assert pipe.session.settings.limits.max_speed_m_s == pytest.approx(8.0)
    assert [n.name for n in out.notices] == ["autopilot_limits"]


async def test_an_arducopter_avoidance_never_asks_more_than_its_wpnav_speed():
    # The mock's ArduCopter cruises its mission at WPNAV_SPEED (8 m/s here); the configured
    # 12 m/s would have the avoidance ask it for more than it flies.
    config = mission_north(ENCOUNTERS["head_on"], flavour="ardupilot")
    sent: list[np.ndarray] = []

    def watch(ap, daemon):
        s = daemon.session.sent
        if s is not None:
            sent.append(np.array(s))

    result = await fly_live(config, speedup=20, duration_s=60, during=watch)
    assert result.took_over and sent
    assert max(float(np.linalg.norm(v)) for v in sent) <= 8.0 + 1e-6
    assert np.all(result.separation_m.min(axis=0) >= result.protected_radius_m)
