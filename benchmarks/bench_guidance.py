"""Speed of the guidance core: microseconds per decision against 1, 10, 100 and 1000 tracks.

A decision here is what a tick of the avoider costs in the core: the collision cone of every
track (eq 1) and its 3D closest approach, the threat mask, and eq 13 for the engagement under
way. Choosing an aim point and synthesising parameters happen once per engagement and are timed
separately. Figures are medians and 99th percentiles of repeated runs on this machine; the
ratios between them are what carries over to another.
"""

from __future__ import annotations

import time
from dataclasses import replace

import figures
import numpy as np

from companion.core.avoider import AvoiderConfig, AvoiderState, State, step
from companion.core.scene import Ownship, Scene, Track, VehicleStatus
from guidance.aim import choose_aim_point
from guidance.cone import closest_approach, collision_cone
from guidance.engagement import law_state
from guidance.law import paper_parameters
from guidance.limits import VehicleLimits
from guidance.synthesis import SynthesisConfig, synthesize

LIM = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=20.0)
TRACK_COUNTS = (1, 10, 100, 1000)


def _timeit(fn, repeat: int, setup=None) -> tuple[float, float]:
    """Median and 99th percentile of ``fn()``, us; ``setup()`` runs untimed before each."""
    if setup is not None:
        setup()
    fn()  # warm up
    samples = np.empty(repeat)
    for i in range(repeat):
        if setup is not None:
            setup()
        t0 = time.perf_counter()
        fn()
        samples[i] = time.perf_counter() - t0
    return float(np.median(samples) * 1e6), float(np.percentile(samples, 99) * 1e6)


def _tracks(k: int, rng: np.random.Generator):
    rel = rng.uniform(-2000, 2000, (k, 3)) * [1, 1, 0.05]
    vel = rng.uniform(-15, 15, (k, 3)) * [1, 1, 0.1]
    rel[0] = [300.0, 2.0, 0.0]  # one head-on threat
    vel[0] = [-8.0, 0.0, 0.0]
    return rel, vel


AVOIDER_COUNTS = (1, 50, 200, 1000)


def _harmless(k: int, rng: np.random.Generator, own_v: np.ndarray):
    """k tracks: the head-on threat first, then k - 1 opening away from the ownship (so that
    watching never alerts on a random one, and every tick sees all k)."""
    rel, vel = _tracks(k, rng)
    away = rel[1:] / np.linalg.norm(rel[1:], axis=1, keepdims=True)
    vel[1:] = own_v + 5.0 * away
    return rel, vel


def _fresh(scene: Scene) -> None:
    # Every tick of the service sees a new scene: forget what this one worked out, so that
    # each sample pays for the closest approach of every track.
    scene.__dict__.pop("_approach", None)
    scene.__dict__.pop("rel_position_m", None)


def avoider_ticks(rng: np.random.Generator) -> None:
    """The daemon's whole decision per tick, ``companion.core.avoider.step``: watching (no threat)
    and avoiding (an engagement under way, the law evaluated), against k tracks; and the
    take-over tick (aim point, synthesis), each on a scene it has not seen."""
    cfg = AvoiderConfig(limits=LIM, alert_confirm_s=0.0)
    vehicle = VehicleStatus(armed=True, mode="MISSION")
    print(
        f"{'tracks':>7} {'avoider tick us, watching (median / p99)':>42} "
        f"{'avoiding (median / p99)':>26} {'take-over ms (median / p99)':>28}"
    )
    own_v = np.array([10.0, 0.0, 0.0])
    for k in AVOIDER_COUNTS:
        rel, vel = _harmless(k, rng, own_v)

        def snap(t, rel=rel, vel=vel, with_threat=True):
            # Watching: the same k tracks, the threat moved where it never comes near (so that
            # the 1-track figure has a track in it).
            pos = rel.copy()
            if not with_threat:
                pos[0] = [-1500.0, 1500.0, 0.0]
            tracks = tuple(
                Track(f"t{i}", pos[i] + vel[i] * t, vel[i], 10.0) for i in range(len(rel))
            )
            o = Ownship(t, own_v * t, own_v)
            return Scene.of(t, o, vehicle, tracks, ownship_radius_m=5.0)

        quiet = snap(0.0, with_threat=False)
        _, watching = step(quiet, AvoiderState(), cfg)
        assert watching.state is State.CLEAR, watching.state
        watch = _timeit(
            lambda q=quiet, w=watching: step(q, w, cfg), 2000, lambda q=quiet: _fresh(q)
        )
        first = snap(0.0)
        take = _timeit(lambda f=first: step(f, AvoiderState(), cfg), 100, lambda f=first: _fresh(f))
        _, taken = step(first, AvoiderState(), cfg)
        assert taken.state is State.AVOIDING, taken.state
        # Half a second in: the plan is flown (a re-plan waits replan_min_interval_s).
        busy = replace(snap(0.5), vehicle=replace(vehicle, mode="OFFBOARD", companion_mode=True))
        avoid = _timeit(lambda b=busy, s=taken: step(b, s, cfg), 2000, lambda b=busy: _fresh(b))
        print(
            f"{k:>7} {watch[0]:>30.1f} / {watch[1]:>9.1f} {avoid[0]:>14.1f} / {avoid[1]:>9.1f} "
            f"{take[0] / 1000:>17.2f} / {take[1] / 1000:>8.2f}"
        )
        if k == 50:
            figures.record("watching tick, 50 tracks", watch[0])
        if k in (1, 200, 1000):
            figures.record(f"avoiding tick, {k} track{'s' if k > 1 else ''}", avoid[0])
        if k == 200:
            figures.record("take-over tick p99, 200 tracks", take[1] / 1000)


def main() -> None:
    rng = np.random.default_rng(1)
    own_v = np.array([10.0, 0.0, 0.0])
    print(__doc__.strip().splitlines()[0])
    print(
        f"{'tracks':>7} {'decision us (median / p99)':>28} {'per track us':>13} "
        f"{'aim choice us':>14} {'20 Hz budget used':>18}"
    )
    base = None
    for k in TRACK_COUNTS:
        rel, vel = _tracks(k, rng)
        radius = np.full(k, 15.0)
        threat = np.zeros(k, dtype=bool)
        threat[0] = True
        aim = choose_aim_point(own_v, rel, vel, radius, threat, LIM, margin_m=10.0).aim
        params = paper_parameters(aim.theta0_rad, aim.psi0_rad, 3.0, 0.3)

        def decision(rel=rel, vel=vel, radius=radius, aim=aim, params=params):
            rv = own_v[None, :] - vel
            collision_cone(rel[:, :2], rv[:, :2], radius)
            ca = closest_approach(rel, rv)
            _ = (ca.distance_m < radius) & (ca.time_s < 30.0)
            law_state(
                aim,
                params.nav_gain,
                params.b0_rad,
                params.b1_per_s,
                1.0,
                np.zeros(3),
                rel[0],
                vel[0],
            )

        med, p99 = _timeit(decision, 2000 if k < 1000 else 500)
        aim_med, _ = _timeit(
            lambda rel=rel, vel=vel, radius=radius, threat=threat: choose_aim_point(
                own_v, rel, vel, radius, threat, LIM, margin_m=10.0
            ),
            300,
        )
        base = base or med
        print(
            f"{k:>7} {med:>14.1f} / {p99:>9.1f} {med / k:>13.2f} {aim_med:>14.1f} "
            f"{med / 50_000:>17.2%}   ({med / base:.1f}x the 1-track decision)"
        )

    avoider_ticks(rng)

    rel, vel = _tracks(10, rng)
    radius = np.full(10, 15.0)
    threat = np.zeros(10, dtype=bool)
    threat[0] = True
    aim = choose_aim_point(own_v, rel, vel, radius, threat, LIM, margin_m=10.0).aim
    med, p99 = _timeit(lambda: synthesize(aim, np.zeros(3), own_v, rel, vel, radius, LIM), 30)
    cfg = SynthesisConfig()
    cands = len(cfg.nav_gains) * cfg.b1_count
    print(
        f"parameter synthesis ({cands} candidates x {cfg.steps} steps, 10 tracks): "
        f"{med / 1000:.1f} ms median, {p99 / 1000:.1f} ms p99 (once per engagement)"
    )


if __name__ == "__main__":
    main()
