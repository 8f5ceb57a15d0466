"""Scenario files and the simulate command as a user meets them."""

import json
import subprocess
import sys
import textwrap

import pytest

from companion.cli import main
from companion.offline.scenario_file import builtin_scenarios, load_scenario
from companion.schema.scenario import ScenarioError

GOOD = """
name: crossing
duration_s: 50
ownship: {position_m: [0, 0, -50], velocity_m_s: [10, 0, 0], radius_m: 5}
intruders:
  - {id: X1, position_m: [200, -200, -50], velocity_m_s: [0, 10, 0], radius_m: 10}
limits: {max_load_factor_g: 0.5, max_speed_m_s: 15}
avoidance: {separation_margin_m: 8, alert_horizon_s: 30}
"""


def write(tmp_path, text):
    path = tmp_path / "s.yaml"
    path.write_text(textwrap.dedent(text))
    return path


def test_scenario_file_flies_and_reports_json(tmp_path, capsys):
    path = write(tmp_path, GOOD)
    assert main(["simulate", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scenario"] == "crossing" and out["frame"] == "NED heading"
    assert out["min_separation_m"] >= out["protected_radius_m"] == 15.0
    assert out["max_normal_load_factor_g"] <= 0.5 + 1e-9
    assert out["synthesis"]["feasible"] is True
    assert out["handed_back"] is True and out["success"] is True


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            ("max_speed_m_s: 15", "max_sped_m_s: 15"),
            "unknown key 'limits.max_sped_m_s' (did you mean 'limits.max_speed_m_s'? allowed: "
            "max_load_factor_g, max_speed_m_s, min_speed_m_s, max_climb_rate_m_s, "
            "max_descent_rate_m_s, max_tangential_accel_m_s2)",
        ),
        (
            ("max_load_factor_g: 0.5", "max_load_factor_g: -1"),
            "'limits.max_load_factor_g' = -1: must be a number from 0.05 to 10 (g)",
        ),
        (
            ("[10, 0, 0], radius_m: 5", "[10, 0], radius_m: five"),
            "'ownship.radius_m' = 'five': must be a number from 0.1 to 10000 (m)",
        ),
        (
            ("[200, -200, -50]", "[200, -200, -50, 1]"),
            "'intruders[0].position_m' = [200, -200, -50, 1]: must be [north, east] or "
            "[north, east, down], each a number from -100000 to 100000 (m)",
        ),
        (
            ("[0, 10, 0], radius_m: 10", "[0, 1e3, 0], radius_m: 10"),
            "'intruders[0].velocity_m_s' = [0, '1e3', 0]: must be [north, east] or "
            "[north, east, down], each a number from -600 to 600 (m/s)",
        ),
        (
            ("duration_s: 50", "duration_s: 0"),
            "'duration_s' = 0: must be a number above 0 and at most 86400 (s)",
        ),
        (
            ("alert_horizon_s: 30", "alert_horizon_s: 30, tie_break: up"),
            "'avoidance.tie_break' = 'up': must be one of right, left",
        ),
        (
            ("alert_horizon_s: 30", "alert_horizon_s: 1.0e+300"),
            "'avoidance.alert_horizon_s' = 1e+300: must be a number from 1 to 600 (s)",
        ),
        (
            ("alert_horizon_s: 30}", "alert_horizon_s: 30, intruder_radius_m: 4}"),
            "'avoidance.intruder_radius_m' = 4: is for the service's tracks: in a scenario each "
            "intruder gives its own radius_m",
        ),
        (
            ("name: crossing", "name: crossing\nlaw: {nav_gain: 4}"),
            "'law.nav_gain' = 4: fixes the law with law.b1_per_s: give both or neither",
        ),
        (
            ("duration_s: 50", "duration_s: 5\nstep_s: 8"),
            "'step_s' = 8: must not exceed duration_s = 5 (s)",
        ),
    ],
)
def test_bad_scenarios_name_the_key_the_value_and_the_fix(tmp_path, edit, message):
    path = write(tmp_path, GOOD.replace(*edit))
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    assert str(info.value) == f"{path}: {message}"


def test_the_law_section_fixes_the_paper_parameters(tmp_path):
    path = write(
        tmp_path,
        GOOD + "law: {nav_gain: 4, b1_per_s: 0.15, side: left, resume: false}\n",
    )
    sc = load_scenario(str(path))
    a = sc.avoidance
    assert (a.fixed_nav_gain, a.fixed_b1_per_s, a.fixed_side, a.resume) == (4.0, 0.15, -1, False)
    assert (a.separation_margin_m, a.alert_horizon_s, a.alert_confirm_s) == (8.0, 30.0, 0.5)


def test_cli_reports_bad_input_in_one_line_with_status_2(tmp_path):
    bad_yaml = write(tmp_path, "ownship: [unclosed\n")
    for target, expected in (
        (str(bad_yaml), "not valid YAML at line 2"),
        (str(tmp_path / "missing.yaml"), "no such file (or use a built-in one: paper-2d"),
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "companion.cli", "simulate", target],
            capture_output=True,
            text=True,
            check=False,
        )
        assert proc.returncode == 2
        assert expected in proc.stderr
        assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_builtin_scenarios_all_succeed(capsys):
    names = builtin_scenarios()
    assert {"head-on", "two-intruders"} <= set(names)
    for name in names:
        assert main(["simulate", name, "--json"]) == 0, name
        out = json.loads(capsys.readouterr().out)
        assert out["success"] is True, (name, out["reason"])
