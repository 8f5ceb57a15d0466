"""The compiled vehicle model, eq 13 and prediction against a plain reference; the warm-up and
the JIT cache."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from guidance import compiled
from guidance.aim import Plane, choose_aim_point
from guidance.engagement import aim_geometry, law_command_1, law_state, law_state_one
from guidance.kinematics import normal_acceleration_m_s2
from guidance.limits import (
    VehicleLimits,
    limit_acceleration,
    limit_velocity,
    model_limits,
    shape_command,
    track_velocity,
)
from guidance.synthesis import SynthesisConfig, predict
from guidance.vehicle_model import normal_acceleration_1
from tests import reference_model as ref
from tests.jit_cache import ROOT, run_exercise


def _limits(rng: np.random.Generator) -> VehicleLimits:
    return VehicleLimits(
        max_load_factor_g=float(rng.uniform(0.2, 2.0)),
        max_speed_m_s=float(rng.uniform(12.0, 25.0)),
        min_speed_m_s=float(rng.choice([0.0, rng.uniform(2.0, 6.0)])),
        max_climb_rate_m_s=float(rng.uniform(1.0, 4.0)),
        max_descent_rate_m_s=float(rng.uniform(1.0, 3.0)),
        max_tangential_accel_m_s2=float(rng.uniform(1.0, 6.0)),
    )


def _vectors(rng: np.random.Generator, count: int, scale: float) -> np.ndarray:
    v = rng.normal(0.0, scale, (count, 3))
    v[::7] = 0.0  # at rest: no direction to be normal to
    v[1::9] *= 1e-4  # just moving
    return v


@pytest.mark.parametrize("seed", range(4))
def test_vehicle_model_matches_the_reference(seed):
    rng = np.random.default_rng(seed)
    lim = _limits(rng)
    vel = _vectors(rng, 200, 12.0)
    cmd = _vectors(rng, 200, 15.0)
    acc = _vectors(rng, 200, 8.0)
    got_v = limit_velocity(cmd, lim)
    got_a = limit_acceleration(acc, vel, lim)
    tau = float(rng.choice([0.0, 0.3]))
    new_v, applied, wanted = track_velocity(vel, cmd, 0.05, lim, tau)
    for i in range(len(vel)):
        np.testing.assert_allclose(got_v[i], ref.limit_velocity(cmd[i], lim), rtol=0, atol=1e-12)
        np.testing.assert_allclose(
            got_a[i], ref.limit_acceleration(acc[i], vel[i], lim), rtol=0, atol=1e-12
        )
        want_nv, want_acc, want_want = ref.track_velocity(vel[i], cmd[i], 0.05, lim, tau)
        np.testing.assert_allclose(new_v[i], want_nv, rtol=0, atol=1e-12)
        np.testing.assert_allclose(applied[i], want_acc, rtol=0, atol=1e-9)
        np.testing.assert_allclose(wanted[i], want_want, rtol=0, atol=1e-9)
        # The compiled normal acceleration and the numpy one of guidance.kinematics agree.
        a, v = tuple(acc[i]), tuple(vel[i])
        assert normal_acceleration_1(a, v) == pytest.approx(
            ref.normal_accel(acc[i], vel[i]), abs=1e-12
        )
        assert float(normal_acceleration_m_s2(acc[i], vel[i])) == pytest.approx(
            normal_acceleration_1(a, v), abs=1e-12
        )


def test_array_functions_keep_their_shapes_and_broadcast():
    lim = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=12.0)
    v = np.array([10.0, 0.0, 0.0])
    many = np.tile([[3.0, 30.0, -9.0]], (4, 5, 1))
    assert limit_velocity([20, 0, 0], lim).shape == (3,)
    assert limit_velocity(many, lim).shape == (4, 5, 3)
    assert limit_acceleration(many, v, lim).shape == (4, 5, 3)
    np.testing.assert_array_equal(
        limit_acceleration(many, v, lim)[2, 3], limit_acceleration(many[0, 0], v, lim)
    )
    out = track_velocity(v, many, 0.05, lim, 0.3)
    assert [x.shape for x in out] == [(4, 5, 3)] * 3
    frozen = np.array([30.0, 0.0, 0.0])
    frozen.flags.writeable = False
    assert float(np.linalg.norm(limit_velocity(frozen, lim))) == pytest.approx(12.0)
    with pytest.raises(ValueError, match="not finite"):
        track_velocity(v, [math.inf, 0.0, 0.0], 0.05, lim)


def _random_engagement(rng: np.random.Generator, vertical: bool = False):
    """A random encounter with a few other tracks around, from an ownship not at the origin;
    the aim point in the vertical plane when ``vertical``."""
    for _ in range(500):
        lim = _limits(rng)
        if vertical:
            lim = replace(lim, max_climb_rate_m_s=6.0, max_descent_rate_m_s=6.0)
        own_p = rng.uniform(-500.0, 500.0, 3) * [1, 1, 0.1]
        speed = rng.uniform(max(lim.min_speed_m_s, 3.0) + 0.5, 0.8 * lim.max_speed_m_s)
        heading = rng.uniform(-math.pi, math.pi)
        own_v = speed * np.array([math.cos(heading), math.sin(heading), 0.0])
        iv = rng.uniform(0.0, 12.0) * np.array([*rng.normal(size=2), 0.1 * rng.normal()])
        rel_v = own_v - iv
        if np.linalg.norm(rel_v) < 2.0:
            continue
        u = rel_v / np.linalg.norm(rel_v)
        perp = np.cross(u, [0.0, 0.0, 1.0])
        first = rel_v * rng.uniform(8.0, 25.0) + perp * rng.uniform(-8.0, 8.0)
        first[2] += rng.uniform(-3.0, 3.0)
        others = rng.uniform(-300.0, 300.0, (5, 3)) * [1, 1, 0.1]
        rel = np.vstack([first, others])
        vel = np.vstack([iv, rng.uniform(-10.0, 10.0, (5, 3)) * [1, 1, 0.1]])
        radius = rng.uniform(8.0, 20.0, 6)
        threat = np.zeros(6, dtype=bool)
        threat[0] = True
        aim = choose_aim_point(
            own_v, rel, vel, radius, threat, lim, margin_m=5.0, allow_vertical=vertical
        ).aim
        if aim is not None and (aim.basis.plane is Plane.VERTICAL) == vertical:
            return aim, lim, own_p, own_v, own_p + rel, vel, radius
    raise AssertionError("no engagement drawn")


@pytest.mark.parametrize("seed", range(10))
def test_compiled_prediction_matches_the_plain_reference(seed):
    rng = np.random.default_rng(100 + seed)
    aim, lim, own_p, own_v, obs_p, obs_v, radius = _random_engagement(rng, seed % 3 == 0)
    cfg = SynthesisConfig(time_constant_s=float(rng.choice([0.0, 0.25, 0.6])), steps=60)
    # The engagement's own b0 (the law starts on the current relative velocity), or any.
    b0 = aim.psi0_rad - aim.theta0_rad if seed % 2 else float(rng.uniform(-1.0, 1.0))
    b0 = float((b0 + math.pi) % (2.0 * math.pi) - math.pi)
    gains = rng.uniform(2.2, 6.0, 5)
    b1s = rng.uniform(0.05, 3.0, 5)
    got = predict(aim, b0, gains, b1s, own_p, own_v, obs_p, obs_v, radius, lim, cfg)
    want = ref.predict(aim, b0, gains, b1s, own_p, own_v, obs_p, obs_v, radius, lim, cfg)
    np.testing.assert_array_equal(got.nav_gain, gains)
    np.testing.assert_array_equal(got.b1_per_s, b1s)
    for j, (peak, clear, reached_at, ok) in enumerate(want):
        assert got.peak_load_factor_g[j] == pytest.approx(peak, rel=1e-9, abs=1e-12)
        assert got.min_clearance_m[j] == pytest.approx(clear, rel=1e-9, abs=1e-9)
        assert got.time_to_aim_s[j] == pytest.approx(reached_at, nan_ok=True)
        assert bool(got.within_limits[j]) == ok


@pytest.mark.parametrize("seed", range(12))
def test_a_candidate_cut_short_is_infeasible_or_outranked_and_the_choice_is_the_same(seed):
    # The synthesis stops flying a candidate once it is known infeasible, or once a feasible
    # one flown before it is sure to rank above it. That leaves its choice unchanged only if
    # the candidates cut as infeasible are exactly the infeasible ones, every one flown whole
    # keeps its whole figures, and every one outranked ranks below the choice in its full
    # flight: checked against the full flight.
    rng = np.random.default_rng(300 + seed)
    aim, lim, own_p, own_v, obs_p, obs_v, radius = _random_engagement(rng, seed % 4 == 0)
    cfg = SynthesisConfig(time_constant_s=float(rng.choice([0.0, 0.3])))
    b0 = float((aim.psi0_rad - aim.theta0_rad + math.pi) % (2.0 * math.pi) - math.pi)
    gains = np.repeat([2.5, 3.0, 4.0, 5.0], 6)
    b1s = np.tile(np.geomspace(0.05, 3.0, 6), 4)
    cap = float(rng.uniform(0.2, 1.0)) * lim.max_load_factor_g
    args = (aim, b0, gains, b1s, own_p, own_v, obs_p, obs_v, radius, lim, cfg)
    full = predict(*args)
    cut = predict(*args, infeasible_above_g=cap)

    def feasible(p):
        return ~np.isnan(p.time_to_aim_s) & (p.peak_load_factor_g <= cap) & (p.min_clearance_m >= 0)

    assert not full.outranked.any()
    whole = ~cut.outranked
    np.testing.assert_array_equal(feasible(cut)[whole], feasible(full)[whole])
    ok = feasible(full) & whole
    for name in ("peak_load_factor_g", "min_clearance_m", "time_to_aim_s", "within_limits"):
        np.testing.assert_array_equal(getattr(cut, name)[ok], getattr(full, name)[ok])

    def key(p, j):  # synthesize's rank: within the limits first, then the lower peak
        return (not p.within_limits[j], p.peak_load_factor_g[j], j)

    choices = [
        min(np.flatnonzero(f), key=lambda j, p=p: key(p, j), default=None)
        for p, f in ((full, feasible(full)), (cut, feasible(cut) & whole))
    ]
    assert choices[0] == choices[1]
    for j in np.flatnonzero(cut.outranked):
        assert choices[0] is not None and key(full, j) > key(full, choices[0])


def test_law_state_matches_the_reference_and_keeps_numpy_shapes():
    rng = np.random.default_rng(7)
    aim, _, own_p, _, obs_p, obs_v, _ = _random_engagement(rng)
    st = law_state(aim, 3.0, 0.2, 0.4, 1.5, own_p, obs_p[0], obs_v[0])
    assert np.ndim(st.theta_rad) == 0 and np.ndim(st.reached) == 0
    assert st.own_velocity_cmd_m_s.shape == (3,)
    theta, psi, rng_m, reached, cmd, _ = ref.law(aim, 3.0, 0.2, 0.4, 1.5, own_p, obs_p[0], obs_v[0])
    assert float(st.theta_rad) == pytest.approx(theta, abs=1e-12)
    assert float(st.psi_cmd_rad) == pytest.approx(psi, abs=1e-12)
    assert float(st.range_to_aim_m) == pytest.approx(rng_m, rel=1e-12)
    assert bool(st.reached) == reached
    np.testing.assert_allclose(st.own_velocity_cmd_m_s, cmd, rtol=0, atol=1e-12)
    # A batch of candidates over a batch of ownship positions.
    gains = np.array([2.5, 3.0, 4.0])
    owns = own_p + rng.normal(0.0, 30.0, (4, 1, 3))
    batch = law_state(aim, gains, 0.2, 0.4, 1.5, owns, obs_p[0], obs_v[0])
    assert batch.psi_cmd_rad.shape == (4, 3) and batch.own_velocity_cmd_m_s.shape == (4, 3, 3)
    one = ref.law(aim, 4.0, 0.2, 0.4, 1.5, owns[2, 0], obs_p[0], obs_v[0])
    assert batch.psi_cmd_rad[2, 2] == pytest.approx(one[1], abs=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_the_fused_law_tick_is_the_calls_one_by_one(seed):
    # The avoider's law tick in one compiled call (companion.core.planning.avoidance_command):
    # eq 13, the altitude guard, the limits and the shaping, bit for bit as the calls make them.
    rng = np.random.default_rng(300 + seed)
    aim, lim, own_p, own_v, obs_p, obs_v, _ = _random_engagement(rng, seed % 3 == 0)
    for _ in range(40):
        t = float(rng.uniform(0.0, 20.0))
        gain, b0, b1 = float(rng.uniform(2, 5)), float(rng.uniform(-0.3, 0.3)), 0.5
        pos = own_p + rng.normal(0.0, 20.0, 3)
        height = float(rng.uniform(5.0, 120.0))
        low, high = float(rng.uniform(0.0, 40.0)), float(rng.uniform(60.0, 130.0))
        tau, guarded, shaped = float(rng.choice([0.0, 0.3])), bool(rng.random() < 0.8), True
        ls = law_state_one(aim, gain, b0, b1, t, pos, obs_p[0], obs_v[0])
        raw = ls.own_velocity_cmd_m_s
        if guarded:
            vz = min(max(float(raw[2]), -0.5 * (high - height)), 0.5 * (height - low))
            raw = raw if vz == raw[2] else np.array([raw[0], raw[1], vz])
        want_intended = limit_velocity(raw, lim)
        want_sent = shape_command(raw, own_v, lim, tau)
        theta, psi, rng_m, reached, intended, sent = law_command_1(
            aim_geometry(aim),
            gain,
            b0,
            b1,
            t,
            tuple(pos),
            tuple(obs_p[0]),
            tuple(obs_v[0]),
            tuple(own_v),
            guarded,
            height,
            low,
            high,
            0.5,
            model_limits(lim),
            shaped,
            tau,
        )
        assert (theta, psi, rng_m, reached) == (
            ls.theta_rad,
            ls.psi_cmd_rad,
            ls.range_to_aim_m,
            bool(ls.reached),
        )
        assert np.array_equal(np.array(intended), want_intended)
        assert np.array_equal(np.array(sent), want_sent)


def test_a_nan_track_never_passes_for_a_prediction():
    rng = np.random.default_rng(3)
    aim, lim, own_p, own_v, obs_p, obs_v, radius = _random_engagement(rng)
    obs_v = obs_v.copy()
    obs_v[0, 0] = math.nan
    with pytest.raises(ValueError, match="not finite"):
        predict(aim, 0.1, 3.0, 0.5, own_p, own_v, obs_p, obs_v, radius, lim)


def test_warm_up_compiles_every_kernel_the_service_calls():
    out = run_exercise(None)
    assert out["before"] == out["after"], "a kernel compiled again after the warm-up"
    assert all(n == 1 for n in out["before"])
    assert out["again"] == 0


@pytest.fixture
def cache_dir(cold_jit_cache) -> Path:
    """A JIT cache built by a cold process (its counts kept beside it for the test)."""
    return cold_jit_cache


PROBE = """
import json
# (numba's own index of a cache file, read through its private API: a numba upgrade may move it)
from guidance import compiled  # importing it flushes a cache stamped by other sources
print(json.dumps([len(k._cache._cache_file._load_index()) for k in compiled.KERNELS]))
"""


def _entries(cache: Path) -> list[int]:
    """Per kernel, how many compiled versions its cache in ``cache`` holds, read by a process
    that imports the kernels and compiles nothing."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    proc = subprocess.run(
        [sys.executable, "-c", PROBE], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_cold_cache_compiles_once_and_the_next_process_loads_it(cache_dir):
    cold = json.loads((cache_dir / "cold.json").read_text())
    kernels = len(cold["before"])
    assert cold["first"] == [0, kernels]  # nothing loaded, every kernel compiled (and cached)
    warm = run_exercise(cache_dir)
    assert warm["first"] == [kernels, 0]


def test_a_cache_built_from_other_sources_is_flushed_not_loaded(cache_dir, tmp_path):
    # (Flushed, a kernel's cache has no version left to load: the next call compiles it, as
    # the cold process above did; checked without paying for that compile again.)
    cache_dir = Path(shutil.copytree(cache_dir, tmp_path / "cache"))  # the shared one stays warm
    assert all(n >= 1 for n in _entries(cache_dir)), "the probe sees no cached kernel"
    stamps = list(cache_dir.rglob(compiled.STAMP_NAME))
    assert stamps, "no stamp written beside the cache"
    for stamp in stamps:
        stamp.write_text("sources of another version")  # as after an upgrade
    assert _entries(cache_dir) == [0] * len(compiled.KERNELS)  # flushed on import, none loaded
    assert all(s.read_text() == compiled.sources_stamp() for s in stamps)
