"""The quiet watch: a watching tick decided without the rules (alone, or for many avoiders in one
call) is exactly the tick the rules decide, and the simulator's batch flies as each alone."""

from __future__ import annotations

import math
from dataclasses import fields, is_dataclass, replace

import numpy as np
import pytest

from companion.core.avoider import (
    AvoiderState,
    Event,
    State,
    _accelerations,
    _step_rules,
    quiet,
    step,
    watch,
)
from companion.core.scene import Ownship, Scene, TrackSource, VehicleStatus
from companion.evaluation.campaign import controller_for, load_campaign, pilots_for
from companion.evaluation.encounters import draw_encounter
from guidance.sim import simulate_batch
from guidance.track_filter import EXACT
from tests.test_avoider import CFG

QUIET = AvoiderState(quiet_since_s=0.0)


def same(a: object, b: object) -> bool:
    """Equal field by field, arrays bit for bit (dataclasses' == cannot compare arrays)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and np.array_equal(a, b)
    if is_dataclass(a) and not isinstance(a, type):
        return type(a) is type(b) and all(
            same(getattr(a, f.name), getattr(b, f.name)) for f in fields(a)
        )
    if isinstance(a, (tuple, list)):
        return (
            type(a) is type(b)
            and len(a) == len(b)
            and all(same(x, y) for x, y in zip(a, b, strict=True))
        )
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a):
        return math.isnan(b)  # a flown least-bad plan's B may never be reached: NaN
    return a == b


def random_scene(rng: np.random.Generator, t: float = 10.0) -> Scene:
    """An ownship at a random place and velocity among 0-6 tracks within 400 m, some of them
    converging, some at the alert radius' edge, one sometimes flying the ownship's velocity."""
    k = int(rng.integers(0, 7))
    own_p = rng.uniform(-50, 50, 3)
    own_v = rng.uniform(-10, 10, 3) * (1, 1, 0.2)
    pos = own_p + rng.uniform(-400, 400, (k, 3)) * (1, 1, 0.1)
    # Some aimed at the ownship, some not: both sides of the alert volume's boundary.
    aim = (own_p - pos) / 30.0 + own_v + rng.normal(0, 0.7, (k, 3))
    vel = np.where(rng.random((k, 1)) < 0.5, aim, rng.uniform(-12, 12, (k, 3)))
    if k and rng.random() < 0.2:
        vel[0] = own_v  # constant range
    # Half the scenes measure their tracks' manoeuvres: straight, turning, or not measured.
    accel = None
    if rng.random() < 0.5:
        accel = rng.choice([0.0, 0.05, 0.3, 2.0, np.inf], k)
    return Scene(
        t_s=t,
        ownship=Ownship(t - rng.uniform(0, 0.2), own_p, own_v),
        vehicle=VehicleStatus(mode="MISSION", setpoint_gap_s=0.05),
        ids=tuple(f"T{i}" for i in range(k)),
        position_m=pos,
        velocity_m_s=vel,
        radius_m=rng.uniform(5, 30, k),
        acceleration_m_s2=accel,
        sources=(TrackSource.ADSB,) * k,
        numbers=tuple(range(1, k + 1)),
    )


def test_a_quiet_tick_is_the_tick_the_rules_decide():
    rng = np.random.default_rng(7)
    quiet_ones = threats = 0
    for _ in range(3000):
        sc = random_scene(rng)
        fast, fast_state = step(sc, QUIET, CFG)
        slow, slow_state = _step_rules(sc, QUIET, CFG)
        assert same(fast, slow)
        assert same(fast_state, slow_state)
        if fast.event is Event.NO_THREAT:
            quiet_ones += 1
            assert fast_state is QUIET  # nothing changes on a quiet tick
        else:
            threats += 1
    assert quiet_ones > 300 and threats > 300  # both sides of the boundary were tried


def test_many_watching_ticks_in_one_call_are_each_one_alone():
    rng = np.random.default_rng(11)
    scenes = [random_scene(rng) for _ in range(200)]
    counts = [s.count for s in scenes]
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    found = watch(
        10.0,
        [QUIET] * len(scenes),
        [CFG] * len(scenes),
        np.array([s.own.position_m for s in scenes]),
        np.array([s.own.velocity_m_s for s in scenes]),
        np.concatenate([s.position_m for s in scenes]),
        np.concatenate([s.velocity_m_s for s in scenes]),
        np.concatenate([s.radius_m for s in scenes]),
        np.concatenate([_accelerations(s) for s in scenes]),
        first,
        first + counts,
        ["MISSION"] * len(scenes),
    )
    for sc, got in zip(scenes, found, strict=True):
        alone, _ = _step_rules(sc, QUIET, CFG)
        if alone.event is Event.NO_THREAT:
            assert same(got, alone)
        else:
            assert got is None


@pytest.mark.parametrize(
    "state",
    [
        AvoiderState(),  # the first tick: the quiet timer starts
        AvoiderState(quiet_since_s=0.0, threat_ids=("T0",)),
        AvoiderState(quiet_since_s=0.0, threat_since_s=1.0),
        AvoiderState(state=State.ALERT, quiet_since_s=0.0),
        AvoiderState(state=State.SUSPENDED, quiet_since_s=0.0),
    ],
)
def test_a_state_with_anything_pending_is_left_to_the_rules(state):
    assert not quiet(state)
    rng = np.random.default_rng(3)
    for _ in range(200):
        sc = random_scene(rng)
        assert same(step(sc, state, CFG), _step_rules(sc, state, CFG))


def test_stale_data_is_never_a_quiet_tick():
    rng = np.random.default_rng(5)
    sc = random_scene(rng)
    old = Scene(**{**sc.__dict__, "ownship": Ownship(0.0, sc.own.position_m, sc.own.velocity_m_s)})
    lost = Scene(**{**sc.__dict__, "vehicle": VehicleStatus(mode="MISSION", heartbeat_ok=False)})
    for stale in (old, lost):
        decision, _ = step(stale, QUIET, CFG)
        assert decision.event is Event.STALE


def test_the_simulators_batch_flies_every_avoider_as_alone():
    campaign = load_campaign("small-uas")
    encounters = [draw_encounter(campaign.model, 3, i) for i in range(6)]
    runs = [(lg, e) for e in encounters for lg in ("paper", "angleshift")]
    batched = [controller_for(lg, e, campaign) for lg, e in runs]
    alone = [controller_for(lg, e, campaign) for lg, e in runs]
    scenarios = [e.scenario for _, e in runs]
    together = simulate_batch(scenarios, batched)
    # Each wrapped in a plain function: the simulator cannot group them.
    apart = simulate_batch(scenarios, [lambda *a, c=c: c(*a) for c in alone])
    quiet_ticks = 0
    for a, b, ca, cb in zip(together, apart, batched, alone, strict=True):
        assert np.array_equal(a.own_pos_m, b.own_pos_m)
        assert np.array_equal(a.cmd_vel_m_s, b.cmd_vel_m_s)
        assert a.phase == b.phase
        assert same(ca.decisions, cb.decisions)
        assert ca.commanding == cb.commanding
        quiet_ticks += sum(
            d.event is Event.NO_THREAT and d.state is State.CLEAR for d in ca.decisions
        )
    assert quiet_ticks > 1000


def _plain(ctl):
    """``ctl`` behind a plain function: the simulator cannot group it into a batch."""
    return lambda *a: ctl(*a)


@pytest.mark.parametrize("exact", [False, True])
def test_the_sensed_batch_and_the_equipped_intruders_fly_as_alone(exact):
    # Noisy tracks, manoeuvres and equipped intruders: each sensed avoider's quiet watches are
    # decided in one call a step (Sensed.batch), and so are the equipped intruders' own, from
    # a traffic array gathered for them all; flown alone, every run is the same bit for bit.
    # A receiver that takes the reports as exact reads its manoeuvre gauges in both paths.
    campaign = load_campaign("small-uas-all")
    encounters = [draw_encounter(campaign.model, 1, i) for i in range(5)]
    if exact:
        encounters = [
            replace(
                e,
                scenario=replace(e.scenario, avoidance=replace(e.scenario.avoidance, tracks=EXACT)),
            )
            for e in encounters
        ]
    runs = [(lg, e) for e in encounters for lg in ("paper", "angleshift")]
    scenarios = [e.scenario for _, e in runs]

    def fly(grouped: bool):
        shared: dict = {}
        ctls = [controller_for(lg, e, campaign, shared) for lg, e in runs]
        pilots = [pilots_for(e, campaign) for _, e in runs]
        if not grouped:
            return (
                simulate_batch(
                    scenarios,
                    [_plain(c) for c in ctls],
                    [{k: _plain(c) for k, c in p.items()} for p in pilots],
                ),
                ctls,
                pilots,
            )
        return simulate_batch(scenarios, ctls, pilots), ctls, pilots

    together, batched, batched_pilots = fly(True)
    apart, alone, alone_pilots = fly(False)
    quiet_ticks = 0
    for a, b, ca, cb in zip(together, apart, batched, alone, strict=True):
        assert np.array_equal(a.own_pos_m, b.own_pos_m)
        assert np.array_equal(a.obs_pos_m, b.obs_pos_m)  # the equipped intruders' paths too
        assert np.array_equal(a.cmd_vel_m_s, b.cmd_vel_m_s)
        assert same(ca.inner.decisions, cb.inner.decisions)
        quiet_ticks += sum(
            d.event is Event.NO_THREAT and d.state is State.CLEAR for d in ca.inner.decisions
        )
    pilot_ticks = 0
    for pa, pb in zip(batched_pilots, alone_pilots, strict=True):
        for k in pa:
            assert same(pa[k].inner.decisions, pb[k].inner.decisions)
            pilot_ticks += len(pa[k].inner.decisions)
    assert quiet_ticks > 1000 and pilot_ticks > 500
