"""The paper's two simulation cases, reproduced through the real command line."""

import json
import math

import pytest

from companion.cli import main

R0 = 10_000 * math.sqrt(2)
GAMMA = math.asin(4000 / R0)


def _run_json(capsys, *args):
    assert main(["simulate", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_paper_2d_reproduces_section_3_4(capsys):
    out = _run_json(capsys, "paper-2d")
    assert out["theta0_rad"] == pytest.approx(2.643, abs=5e-4)
    assert out["theta0_rad"] == pytest.approx(3 * math.pi / 4 + GAMMA, abs=1e-9)
    # Aim point reached at about 48 s (T_reach = r_Bu0 / v_rel = 13.56 km / 282.8 m/s).
    assert out["time_to_aim_point_s"] == pytest.approx(48.0, abs=0.5)
    # psi_rel converges to theta_Bu(t0).
    assert out["final_psi_rel_rad"] == pytest.approx(out["theta0_rad"], abs=2e-3)
    # Normal overload ~1.4 g. The total acceleration would be 1.92 g and gravity-included 1.69 g:
    # this tolerance tells the interpretations apart.
    assert out["max_normal_load_factor_g"] == pytest.approx(1.36, abs=0.05)
    # The path touches the 4 km combined circle and never goes below it.
    assert out["protected_radius_m"] == 4000.0
    assert 4000.0 - 0.01 <= out["min_separation_m"] < 4010.0
    assert out["parameters"]["N"] == 4.0 and out["b1"] == 0.15
    assert out["parameters"]["c"] == pytest.approx(-3 * out["theta0_rad"])
    assert out["parameters"]["b0"] == pytest.approx(-GAMMA)
    lo, hi = out["b1_bounds"]
    assert lo == pytest.approx(0.166, abs=1e-3) and hi == pytest.approx(0.6046, abs=1e-3)
    assert out["turn"] == "left"  # counter-clockwise in the paper's frame: a left turn
    assert out["success"] is True


def test_paper_3d_reproduces_section_4_2(capsys):
    out = _run_json(capsys, "paper-3d")
    sigma1 = math.pi / 4 - GAMMA
    assert out["theta0_rad"] == pytest.approx(sigma1, abs=1e-9)
    assert out["final_psi_rel_rad"] == pytest.approx(sigma1, abs=2e-3)
    assert out["max_normal_load_factor_g"] == pytest.approx(0.65, abs=0.02)
    # r0 / (v_rel0 cos phi_rel0) = 13.56 km / 163.3 m/s = 83.1 s, not the 85 s the paper prints.
    assert out["time_to_aim_point_s"] == pytest.approx(83.1, abs=0.5)
    assert out["parameters"]["b0"] == pytest.approx(GAMMA)  # m_1 = asin(2 R_P / R0)
    assert out["parameters"]["c"] == pytest.approx(-3 * sigma1)  # c_1
    assert out["b1"] == 0.09
    assert out["min_separation_m"] >= 4000.0
    assert out["success"] is True


def test_plot_writes_the_figures(tmp_path, capsys):
    target = tmp_path / "fig" / "paper-2d.png"
    assert main(["simulate", "paper-2d", "--plot", str(target)]) == 0
    assert "plot written to" in capsys.readouterr().out
    data = target.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 50_000
