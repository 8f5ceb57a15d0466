"""Evaluation campaigns: the encounter generator, the compared logics, the metrics, and
``angleshift evaluate`` end to end (local and on a Dask LocalCluster)."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from companion.cli import main
from companion.evaluation.campaign import (
    LOGICS,
    CampaignError,
    campaign_from_dict,
    controller_for,
    load_campaign,
    run_chunk,
)
from companion.evaluation.encounters import EncounterModelError, draw_encounter
from companion.evaluation.evaluate import merge, rounded, run_dask, run_local, summarise
from companion.evaluation.metrics import NMAC_HORIZONTAL_M, resampled_sums
from guidance.sim import simulate, simulate_batch

CAMPAIGN_SIZE = 160
SEED = 11


@pytest.fixture(scope="module")
def small_uas():
    return load_campaign("small-uas")


@pytest.fixture(scope="module")
def campaign_run(small_uas):
    """160 small-UAS encounters, every logic, on every local core."""
    cols = run_local(small_uas, SEED, CAMPAIGN_SIZE)
    return cols, summarise(cols, small_uas, SEED, resamples=300)


# ----- the generator ---------------------------------------------------------------------


def test_draw_is_a_function_of_seed_and_index(small_uas):
    a = draw_encounter(small_uas.model, 5, 17)
    b = draw_encounter(small_uas.model, 5, 17)
    c = draw_encounter(small_uas.model, 5, 18)
    assert a.horizontal_miss_m == b.horizontal_miss_m and a.time_to_cpa_s == b.time_to_cpa_s
    for x, y in zip(a.scenario.intruders, b.scenario.intruders, strict=True):
        assert np.array_equal(x.position_m, y.position_m)
    assert c.horizontal_miss_m != a.horizontal_miss_m


def test_unequipped_flight_has_the_drawn_miss_distances(small_uas):
    """Flown straight, every intruder passes at the drawn HMD, VMD and TCPA, on the drawn side."""
    model = replace(small_uas.model, step_s=0.02)
    checked = 0
    for index in range(30):
        enc = draw_encounter(model, 3, index)
        res = simulate(enc.scenario, controller_for("unequipped", enc, small_uas))
        rel = res.obs_pos_m - res.own_pos_m[:, None, :]
        horiz = np.hypot(rel[..., 0], rel[..., 1])
        heading = enc.scenario.ownship.velocity_m_s[:2]
        right = np.array([-heading[1], heading[0]]) / np.linalg.norm(heading)
        for k in range(len(enc.scenario.intruders)):
            i = int(np.argmin(horiz[:, k]))
            assert horiz[i, k] == pytest.approx(abs(enc.horizontal_miss_m[k]), abs=0.2)
            assert res.t_s[i] == pytest.approx(enc.time_to_cpa_s[k], abs=0.03)
            assert -rel[i, k, 2] == pytest.approx(enc.vertical_miss_m[k], abs=0.1)
            if abs(enc.horizontal_miss_m[k]) > 1.0:
                side = float(rel[i, k, :2] @ right)
                assert math.copysign(1, side) == math.copysign(1, enc.horizontal_miss_m[k])
            checked += 1
    assert checked >= 30


def test_intruders_start_outside_the_alert_horizon(small_uas):
    """No encounter starts as a threat: the logics see it coming."""
    horizon = small_uas.model.avoidance.alert_horizon_s
    for index in range(50):
        enc = draw_encounter(small_uas.model, 1, index)
        assert min(enc.time_to_cpa_s) > horizon


@pytest.mark.parametrize(
    ("patch", "message"),
    [
        ({"encounter": {"horizontal_miss_m": [40, 0]}}, "'encounter.horizontal_miss_m'"),
        ({"encounter": {"intruders": 0}}, "'encounter.intruders' = 0"),
        ({"encounter": {"speed": 3}}, "unknown key 'encounter.speed'"),
        ({"limits": {"max_load_factor_g": -1}}, "'limits.max_load_factor_g' = -1"),
        ({"metrics": {"risk_ratio_volume": "big"}}, "'metrics.risk_ratio_volume' = 'big'"),
        ({"baselines": {"nav_gain": 1.5}}, "'baselines.nav_gain' = 1.5"),
        ({"step": 0.1}, "unknown key 'step'"),
    ],
)
def test_campaign_errors_name_the_key(patch, message):
    with pytest.raises(CampaignError, match="campaign: .*" + message.replace("[", r"\[")):
        campaign_from_dict(patch)


def test_impossible_model_says_what_to_widen():
    data = {
        "encounter": {
            "ownship_speed_m_s": 10,
            "intruder_speed_m_s": 10,
            "relative_heading_deg": 0,
        }
    }
    campaign = campaign_from_dict(data)
    with pytest.raises(EncounterModelError, match="widen intruder_speed_m_s"):
        draw_encounter(campaign.model, 1, 0)


def test_unknown_preset_lists_the_presets(capsys):
    assert main(["evaluate", "--campaign", "nonesuch", "--encounters", "1"]) == 2
    err = capsys.readouterr().err
    assert "no such file" in err and "small-uas" in err and "fast-aircraft" in err


# ----- the simulator batch ---------------------------------------------------------------


def test_a_batch_flies_each_encounter_as_alone(small_uas):
    encs = [draw_encounter(small_uas.model, 2, i) for i in range(4)]
    alone = [simulate(e.scenario, controller_for("angleshift", e, small_uas)) for e in encs]
    batch = simulate_batch(
        [e.scenario for e in encs], [controller_for("angleshift", e, small_uas) for e in encs]
    )
    for a, b in zip(alone, batch, strict=True):
        assert a.t_s.size == b.t_s.size
        np.testing.assert_allclose(a.own_pos_m, b.own_pos_m, rtol=0, atol=1e-9)
        assert a.phase == b.phase


# ----- the campaign ----------------------------------------------------------------------


def test_campaign_has_every_logic_and_the_required_figures(campaign_run):
    _, summary = campaign_run
    assert summary["encounters"] == CAMPAIGN_SIZE and summary["seed"] == SEED
    assert list(summary["logics"]) == list(LOGICS)
    for entry in summary["logics"].values():
        for key in (
            "nmac_rate",
            "los_rate",
            "risk_ratio",
            "over_limit_fraction",
            "median_heading_shift_rad",
            "handed_back_fraction",
        ):
            assert key in entry
        assert set(entry["max_load_factor_g"]) == {"median", "p95", "max"}


def test_angleshift_never_asks_more_than_the_load_factor_limit(campaign_run, small_uas):
    cols, summary = campaign_run
    limit = small_uas.model.limits.max_load_factor_g
    asked = cols.logics["angleshift"]["max_load_factor_g"]
    assert asked.max() <= limit * (1 + 1e-9)
    assert summary["logics"]["angleshift"]["over_limit_fraction"] == 0.0
    # The paper's own rules do ask for more (eq 19 ignores N theta_dot): the metric can see it.
    assert cols.logics["paper"]["max_load_factor_g"].max() > limit


def test_angleshift_loses_separation_no_more_often_than_any_baseline(campaign_run):
    _, summary = campaign_run
    ours = summary["logics"]["angleshift"]["los_rate"]
    for logic, entry in summary["logics"].items():
        assert ours <= entry["los_rate"], logic
    assert summary["logics"]["unequipped"]["los_rate"] > 0.3  # the campaign is a hard one


def test_unequipped_has_the_highest_nmac_rate(campaign_run):
    _, summary = campaign_run
    ref = summary["logics"]["unequipped"]
    for logic, entry in summary["logics"].items():
        assert entry["small_uas_nmac_rate"] <= ref["small_uas_nmac_rate"], logic
        assert entry["nmac_rate"] <= ref["nmac_rate"], logic
    assert ref["small_uas_nmac_rate"] > summary["logics"]["angleshift"]["small_uas_nmac_rate"]
    assert summary["logics"]["angleshift"]["risk_ratio"] < 0.2


def test_alerted_encounters_are_handed_back(campaign_run):
    cols, summary = campaign_run
    m = cols.logics["angleshift"]
    assert m["alerted"].sum() > CAMPAIGN_SIZE / 3
    assert summary["logics"]["angleshift"]["handed_back_fraction"] >= 0.95


def test_campaign_is_reproducible_from_its_seed(campaign_run, small_uas):
    """Any part of the campaign, flown again on its own, gives the same figures."""
    cols, _ = campaign_run
    again = merge([run_chunk(small_uas, SEED, [5, 6, 7]), run_chunk(small_uas, SEED, [100])])
    for logic in LOGICS:
        for field, values in again.logics[logic].items():
            assert np.array_equal(values, cols.logics[logic][field][[5, 6, 7, 100]]), field


def test_local_and_dask_runs_agree(small_uas):
    """A cluster reached by its scheduler's address (as a real one is) gives the same figures
    as one process, whatever the batch size."""
    from distributed import LocalCluster

    local = run_local(small_uas, SEED, 24, workers=1, batch=7)
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        dask = run_dask(small_uas, SEED, 24, cluster.scheduler_address, batch=5)
    a = json.dumps(rounded(summarise(local, small_uas, SEED, resamples=100)))
    b = json.dumps(rounded(summarise(dask, small_uas, SEED, resamples=100)))
    assert a == b


def test_evaluate_cli_on_a_local_dask_cluster(capsys):
    args = ["evaluate", "--encounters", "6", "--seed", "2", "--json", "--batch", "2"]
    assert main([*args, "--workers", "1"]) == 0
    here = capsys.readouterr().out
    assert main([*args, "--dask", "local", "--workers", "2"]) == 0
    captured = capsys.readouterr()
    assert captured.out == here
    assert "Dask LocalCluster" in captured.err


def test_unreachable_dask_scheduler_is_one_line(capsys, monkeypatch):
    # Nothing listens on port 9: the client retries until its timeout, cut here from 10 s.
    monkeypatch.setattr("companion.evaluation.evaluate.DASK_CONNECT_TIMEOUT_S", 1.0)
    args = ["evaluate", "--encounters", "2", "--dask", "tcp://127.0.0.1:9"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("angleshift evaluate: ") and "127.0.0.1:9" in err
    assert "no Dask scheduler answered" in err and "dask scheduler" in err
    assert main(["evaluate", "--encounters", "2", "--dask", "bogus"]) == 2
    assert "not a scheduler address" in capsys.readouterr().err


def test_fast_aircraft_preset_flies(tmp_path):
    campaign = load_campaign("fast-aircraft")
    assert campaign.model.protected_radius_m == pytest.approx(NMAC_HORIZONTAL_M)
    cols = run_local(campaign, 3, 6, workers=1)
    m = cols.logics["angleshift"]
    assert (m["max_load_factor_g"] <= campaign.model.limits.max_load_factor_g * (1 + 1e-9)).all()
    # A fixed-wing never slows below its stall margin.
    enc = draw_encounter(campaign.model, 3, 0)
    res = simulate(enc.scenario, controller_for("angleshift", enc, campaign))
    speed = np.linalg.norm(res.own_vel_m_s, axis=-1)
    assert speed.min() >= campaign.model.limits.min_speed_m_s - 1e-6


def test_evaluate_cli_json_and_plots(tmp_path, capsys):
    args = ["evaluate", "--encounters", "8", "--seed", "4", "--workers", "1", "--json"]
    assert main([*args, "--plot", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["encounters"] == 8 and out["seed"] == 4
    assert set(out["logics"]) == set(LOGICS)
    # small-uas: a perfect sensor, its tracks taken as exact.
    assert out["receiver_position_sigma_m"] == out["receiver_velocity_sigma_m_s"] == 0.0
    assert "encounters/s" in captured.err
    assert (tmp_path / "distributions.png").stat().st_size > 10_000
    assert (tmp_path / "miss_vs_geometry.png").stat().st_size > 10_000
    assert main(args) == 0
    assert capsys.readouterr().out == captured.out  # byte for byte


def test_evaluate_cli_table(capsys):
    assert (
        main(
            ["evaluate", "--encounters", "4", "--workers", "1", "--logics", "unequipped,angleshift"]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "loss of separation rate" in out and "angleshift" in out and "paper" not in out
    assert main(["evaluate", "--encounters", "4", "--logics", "magic"]) == 2
    assert "unknown logic 'magic'" in capsys.readouterr().err


@pytest.mark.parametrize("block_elements", [1, 7 * 13, 10**9])
def test_resampled_sums_are_the_sums_over_one_draw_whatever_the_blocks(block_elements):
    """The intervals' resamples are made a block at a time (so that 10^6 encounters do not hold
    10^9 indices): the blocks are the rows of one (resamples, n) draw, and each resample's sum
    counted from them is the sum over the encounters it drew."""
    n, resamples, seed = 13, 50, 4
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2**31,)))
    whole = rng.integers(0, n, size=(resamples, n))
    cols = (np.random.default_rng(1).random((3, n)) < 0.4).astype(float)
    seen: list[tuple[int, np.ndarray]] = []
    sums = resampled_sums(
        cols, resamples, seed, lambda i, d: seen.append((i, d.copy())), block_elements
    )
    assert [i for i, _ in seen] == list(range(resamples))
    assert np.array_equal(np.array([d for _, d in seen]), whole)
    assert np.array_equal(sums, cols[:, whole].sum(axis=2).T)
