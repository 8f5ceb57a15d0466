"""Scenario files and the simulate command as a user meets them."""

import json
import subprocess
import sys
import textwrap

import pytest

from companion.cli import main
from companion.offline.scenario_file import builtin_scenarios, load_scenario
from guidance.scenario import ScenarioError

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
        (("max_speed_m_s: 15", "max_sped_m_s: 15"), "unknown key 'limits.max_sped_m_s'"),
        (
            ("max_load_factor_g: 0.5", "max_load_factor_g: -1"),
            "'limits.max_load_factor_g' = -1: must be > 0",
        ),
        (
            ("[10, 0, 0], radius_m: 5", "[10, 0], radius_m: five"),
            "'ownship.radius_m' = 'five': must be a finite number",
        ),
        (
            ("[200, -200, -50]", "[200, -200, -50, 1]"),
            "'intruders[0].position_m' = [200, -200, -50, 1]: must be [north, east]",
        ),
        (("duration_s: 50", "duration_s: 0"), "'duration_s' = 0: must be > 0"),
        (
            ("alert_horizon_s: 30", "alert_horizon_s: 30, tie_break: up"),
            "'avoidance.tie_break' = 'up': must be right or left",
        ),
    ],
)
def test_bad_scenarios_name_the_key_the_value_and_the_fix(tmp_path, edit, message):
    path = write(tmp_path, GOOD.replace(*edit))
    with pytest.raises(ScenarioError, match=message.replace("[", r"\[").replace("]", r"\]")):
        load_scenario(str(path))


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
