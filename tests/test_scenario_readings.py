"""The mock autopilot reads scenario files with its own schema, on purpose (a second reading):
on every shipped scenario and on the tests' own the two readings agree on the world."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from companion.offline.scenario_file import builtin_scenarios, load_scenario
from sitl_mock.config import mock_config_from_dict
from sitl_mock.scenarios import load_mock_config
from tests.test_daemon import ENCOUNTERS, mission_north

LIMIT_KEYS = (
    "max_load_factor_g",
    "max_speed_m_s",
    "min_speed_m_s",
    "max_climb_rate_m_s",
    "max_descent_rate_m_s",
    "max_tangential_accel_m_s2",
)


def _agree(ours, theirs) -> None:
    assert (ours.duration_s, ours.step_s) == (theirs.duration_s, theirs.step_s)
    assert ours.velocity_time_constant_s == theirs.velocity_time_constant_s
    for key in LIMIT_KEYS:
        assert getattr(ours.limits, key) == getattr(theirs.limits, key), key
    bodies = [(ours.ownship, theirs.ownship), *zip(ours.intruders, theirs.intruders, strict=True)]
    for a, b in bodies:
        assert a.id == b.id
        np.testing.assert_array_equal(a.position_m, b.position_m)
        np.testing.assert_array_equal(a.velocity_m_s, b.velocity_m_s)
        assert a.radius_m == b.radius_m
        assert len(a.manoeuvres) == len(b.manoeuvres)
        for m, n in zip(a.manoeuvres, b.manoeuvres, strict=True):
            assert (m.start_s, m.duration_s) == (n.start_s, n.duration_s)
            assert math.isclose(m.turn_rate_rad_s, n.turn_rate_rad_s)
            assert m.climb_rate_m_s == n.climb_rate_m_s


@pytest.mark.parametrize("path", sorted(builtin_scenarios().values()), ids=lambda p: p.stem)
def test_the_shipped_scenarios_read_the_same_by_the_service_and_the_mock(path: Path):
    _agree(load_scenario(str(path)), load_mock_config(path).scenario)


@pytest.mark.parametrize("name", sorted(ENCOUNTERS))
def test_the_integration_encounters_read_the_same(name):
    import yaml

    from companion.schema.scenario import parse_scenario

    mock = mission_north(ENCOUNTERS[name])
    doc = {
        "duration_s": mock.scenario.duration_s,
        "velocity_time_constant_s": 0.3,
        "ownship": {"position_m": [0, 0, -30], "velocity_m_s": [8, 0, 0], "radius_m": 5},
        "intruders": [
            {
                "id": b.id,
                "position_m": b.position_m.tolist(),
                "velocity_m_s": b.velocity_m_s.tolist(),
                "radius_m": b.radius_m,
                **(
                    {
                        "manoeuvres": [
                            {
                                "start_s": m.start_s,
                                "duration_s": m.duration_s,
                                "turn_rate_rad_s": m.turn_rate_rad_s,
                            }
                            for m in b.manoeuvres
                        ]
                    }
                    if b.manoeuvres
                    else {}
                ),
            }
            for b in mock.scenario.intruders
        ],
        "limits": {k: getattr(mock.scenario.limits, k) for k in LIMIT_KEYS},
    }
    text = yaml.safe_dump(doc)
    _agree(parse_scenario(yaml.safe_load(text)), mock_config_from_dict(doc).scenario)
