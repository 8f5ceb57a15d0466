"""The mock reads the scenario file itself: its schema, its one-line errors, its file reader."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from companion.offline.live import daemon_config_for
from companion.schema.scenario import ScenarioError
from sitl_mock import MockConfigError, mock_config_from_dict
from sitl_mock.modes import Flavour, Frame
from sitl_mock.scenarios import load_mock_config
from sitl_mock.yamlfile import MAX_FILE_BYTES

BASE = {
    "duration_s": 60,
    "ownship": {"position_m": [0, 0, -30], "velocity_m_s": [8, 0, 0], "radius_m": 5},
    "intruders": [
        {"id": "A", "position_m": [500, 0, -30], "velocity_m_s": [-8, 0, 0], "radius_m": 10},
        {"position_m": [200, -200], "velocity_m_s": [0, 8]},
    ],
}


def with_(**changes):
    data = copy.deepcopy(BASE)
    for dotted, value in changes.items():
        *parents, last = dotted.split("__")
        node = data
        for p in parents:
            node = node[int(p)] if isinstance(node, list) else node.setdefault(p, {})
        node[last] = value
    return data


def error_of(data, flavour=None) -> str:
    with pytest.raises(MockConfigError) as info:
        mock_config_from_dict(data, flavour)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_a_plain_scenario_reads_with_the_shared_formats_defaults():
    c = mock_config_from_dict(BASE, "px4")
    sc = c.scenario
    assert sc.name == "scenario" and sc.duration_s == 60 and sc.step_s == 0.02
    assert [b.id for b in sc.intruders] == ["A", "intruder2"]
    np.testing.assert_array_equal(sc.intruders[1].position_m, [200, -200, 0])  # [n, e] is level
    assert sc.intruders[1].radius_m == 5.0 and sc.ownship.radius_m == 5
    lim = sc.limits
    assert (lim.max_load_factor_g, lim.max_speed_m_s, lim.min_speed_m_s) == (2.0, 15.0, 0.0)
    assert (lim.max_climb_rate_m_s, lim.max_descent_rate_m_s) == (3.0, 2.0)
    assert lim.max_tangential_accel_m_s2 == 5.0
    assert c.flavour is Flavour.PX4 and c.airframe.frame is Frame.MULTIROTOR
    assert c.airframe.time_constant_s == 0.3 and c.airframe.cruise_speed_m_s == 8.0
    assert c.start_airborne and c.companion_sections == {}


def test_the_mock_section_and_the_flavour_override():
    data = with_(
        mock={
            "flavour": "px4",
            "frame": "fixed_wing",
            "home": {"lat_deg": -33.9},
            "max_bank_deg": 30,
            "traffic": {"rate_hz": 4, "seed": 7},
            "report": {"A": "system"},
            "absent": {"A": [[10, 20]]},
            "params": {"GUID_TIMEOUT": 2},
            "rates_hz": {"ATTITUDE": 50},
            "signing": {"key_hex": "ab" * 32, "require": True},
            "ownship_icao": 0xC0FFEE,
        },
        limits={"min_speed_m_s": 14, "max_speed_m_s": 25},
    )
    c = mock_config_from_dict(data, "ardupilot")
    assert c.flavour is Flavour.ARDUPILOT and c.airframe.frame is Frame.FIXED_WING
    assert c.home == (-33.9, 8.545594, 488.0)
    assert c.airframe.max_bank_rad == pytest.approx(math.radians(30))
    assert c.traffic.rate_hz == 4 and c.traffic.seed == 7 and c.traffic.simulated_flag
    assert c.report == {"A": "system"} and c.absent == {"A": ((10, 20),)}
    assert c.params == {"GUID_TIMEOUT": 2} and c.rates_hz["ATTITUDE"] == 50
    assert c.rates_hz["HEARTBEAT"] == 1.0
    assert c.signing_key == bytes([0xAB] * 32) and c.require_signed
    assert c.ownship_icao == 0xC0FFEE


def test_the_companions_sections_are_carried_unread_and_read_by_the_companion():
    data = with_(avoidance={"separation_margin_m": 12, "alert_horizon_s": 40})
    c = mock_config_from_dict(data, "px4")
    assert c.companion_sections == {"avoidance": data["avoidance"]}
    cfg = daemon_config_for(c)
    assert cfg.avoidance.separation_margin_m == 12 and cfg.avoidance.alert_horizon_s == 40
    assert cfg.avoidance.intruder_radius_m == 10 and cfg.vehicle.radius_m == 5
    assert cfg.limits.max_load_factor_g == 2.0 and cfg.limits.max_speed_m_s == 15.0
    # Whatever the companion's section holds is its business: the mock flies it anyway...
    odd = mock_config_from_dict(with_(avoidance={"no_such_key": [1, {"x": None}]}), "px4")
    # ...and the companion refuses it, in its own words.
    with pytest.raises(ScenarioError, match="no_such_key"):
        daemon_config_for(odd)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (
            with_(mock={"traffic": {"rate_hz": 1000}}),
            "scenario: 'mock.traffic.rate_hz' = 1000: must be a number from 0.01 to 100 Hz",
        ),
        (
            with_(intruders__1__velocity_m_s=[1, "fast"]),
            "scenario: 'intruders[1].velocity_m_s[1]' = 'fast': "
            "must be a number from -600 to 600 m/s",
        ),
        (
            with_(intruders__1__velocity_m_s=[1, 2, 3, 4]),
            "scenario: 'intruders[1].velocity_m_s' = [1, 2, 3, 4]: must be [north, east(, down)]",
        ),
        (
            with_(duration_s=True),
            "scenario: 'duration_s' = True: must be a number above 0 and at most 86400 s",
        ),
        (
            with_(duration_s=math.inf),
            "scenario: 'duration_s' = inf: must be a number above 0 and at most 86400 s",
        ),
        (
            with_(limits={"max_speed_m_s": "12"}),
            "scenario: 'limits.max_speed_m_s' = '12': must be a number above 0 and at most 600 m/s",
        ),
        (
            with_(limits={"min_speed_m_s": 20}),
            "scenario: 'limits.min_speed_m_s' = 20.0: must be below limits.max_speed_m_s = 15",
        ),
        (
            with_(step_s=5, duration_s=1),
            "scenario: 'step_s' = 5.0: must not exceed duration_s = 1",
        ),
        (
            with_(mock={"frame": "helicopter"}),
            "scenario: 'mock.frame' = 'helicopter': must be one of multirotor, fixed_wing",
        ),
        (
            with_(mock={"frame": "fixed_wing"}),
            "scenario: 'limits.min_speed_m_s' = 0.0: a fixed_wing needs its minimum airspeed, "
            "above 0",
        ),
        (
            with_(mock={"ownship_icao": 1 << 30}),
            "scenario: 'mock.ownship_icao' = 1073741824: must be a whole number from 1 to 16777215",
        ),
        (
            with_(mock={"rates_hz": {"ATTITUDES": 5}}),
            "scenario: 'mock.rates_hz' has key 'ATTITUDES': keys must be one of HEARTBEAT, "
            "SYS_STATUS, ATTITUDE, GLOBAL_POSITION_INT, LOCAL_POSITION_NED, VFR_HUD, "
            "EXTENDED_SYS_STATE, HOME_POSITION, GPS_RAW_INT, BATTERY_STATUS, MISSION_CURRENT",
        ),
        (
            with_(mock={"report": {"Z": "adsb"}}),
            "scenario: 'mock.report' = 'Z': keys must be intruder ids (A, intruder2)",
        ),
        (
            with_(mock={"absent": {"A": [[30, 20]]}}),
            "scenario: 'mock.absent.A[0]' = [30.0, 20.0]: must end after it starts",
        ),
        (
            with_(mock={"signing": {"key_hex": "abc"}}),
            "scenario: 'mock.signing.key_hex' = 'abc': must be 64 hex digits (a 32-byte key)",
        ),
        (
            with_(mock={"home": {"lat_deg": 91}}),
            "scenario: 'mock.home.lat_deg' = 91: must be a number from -90 to 90 deg",
        ),
        (
            with_(ownship__manoeuvres=[{"start_s": 1}]),
            "scenario: missing key 'ownship.manoeuvres[0].duration_s' "
            "(a number above 0 and at most 86400 s)",
        ),
        (
            with_(intruders=[]),
            "scenario: 'intruders' = []: must be a list of 1 to 2000 items, each a mapping of id, "
            "manoeuvres, position_m, radius_m, velocity_m_s",
        ),
        (
            with_(limits=[1, 2]),
            "scenario: 'limits' = [1, 2]: must be a mapping of max_climb_rate_m_s, "
            "max_descent_rate_m_s, max_load_factor_g, max_speed_m_s, max_tangential_accel_m_s2, "
            "min_speed_m_s",
        ),
        (
            with_(simulate={"x": 1}),
            "scenario: unknown key 'simulate' (allowed: avoidance, duration_s, intruders, limits, "
            "mock, name, ownship, step_s, velocity_time_constant_s)",
        ),
        (
            with_(mock={"mode": "OFFBORD"}),
            "scenario: 'mock.mode' = 'OFFBORD': a px4 multirotor mode: ",
        ),
        (
            with_(mock={"params": {"NO_SUCH_PARAM": 1}}),
            "scenario: 'mock.params.NO_SUCH_PARAM' = 1.0: not a px4 parameter of the mock ",
        ),
    ],
)
def test_every_bad_value_is_one_line_naming_the_key_the_value_and_what_is_allowed(data, message):
    assert error_of(data, "px4").startswith(message)


def test_huge_deep_and_odd_values_are_one_short_line():
    deep: list = []
    node = deep
    for _ in range(10_000):
        node.append([])
        node = node[0]
    huge = 10**4000
    for data in (
        with_(ownship__position_m=deep),
        with_(duration_s=huge),
        with_(mock={"traffic": {"seed": huge}}),
        with_(name="x" * 100_000),
        with_(mock={"report": {1: "system"}}),
        with_(mock=deep),
    ):
        assert len(error_of(data)) < 300
    mock_config_from_dict(with_(avoidance=deep))  # the companion's section: not read here
    assert "must be a mapping of scenario keys" in error_of([1, 2])
    assert "flavour 'inav'" in error_of(BASE, "inav")


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"duration_s: 10\nname: \xff\xfe\n", "not UTF-8 text (byte 21)"),
        (b"duration_s: [1, 2\n", "not valid YAML at line 2, column 1"),
        (b"- 1\n- 2\n", "must be a YAML mapping of scenario keys"),
        (b"", "must be a YAML mapping of scenario keys"),
        (b"a: " + b"[" * 20_000 + b"]" * 20_000 + b"\n", "nested too deeply"),
        (b"duration_s: 1" + b"0" * 5000 + b"\n", "a value cannot be read"),
        (b"duration_s: 1" + b"0" * 400 + b".0\n", "'duration_s' = inf: must be a number above 0"),
        (b"# " + b"x" * MAX_FILE_BYTES + b"\n", f"larger than {MAX_FILE_BYTES} bytes"),
    ],
)
def test_a_bad_file_is_one_line(tmp_path, content, message):
    path = tmp_path / "bad.yaml"
    path.write_bytes(content)
    with pytest.raises(MockConfigError) as info:
        load_mock_config(path)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_a_path_that_is_no_file_is_one_line(tmp_path):
    for path, message in (
        (tmp_path / "missing.yaml", "no such file"),
        (tmp_path, "is a directory"),
        (str(tmp_path / "a\x00b.yaml"), "not a usable file name"),
    ):
        with pytest.raises(MockConfigError, match=message):
            load_mock_config(path)


def test_a_good_file_takes_its_name_from_the_file(tmp_path):
    path = tmp_path / "crossing.yaml"
    path.write_text(
        "duration_s: 30\nownship: {position_m: [0, 0, -20], velocity_m_s: [5, 0, 0]}\n"
        "intruders: [{id: 42, position_m: [300, 0, -20], velocity_m_s: [-5, 0, 0]}]\n"
        "avoidance: {separation_margin_m: 8}\nmock: {start: landed}\n",
        encoding="utf-8",
    )
    c = load_mock_config(path, "ardupilot")
    assert c.scenario.name == "crossing" and c.scenario.intruders[0].id == "42"
    assert not c.start_airborne and c.flavour is Flavour.ARDUPILOT
    assert daemon_config_for(c).avoidance.separation_margin_m == 8
