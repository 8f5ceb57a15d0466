"""Speed of the parameter synthesis: milliseconds per take-over against 1, 10, 50 and 200 tracks.

A take-over (or a re-plan) chooses an aim point and then synthesises eq 13's N and b1 by flying
every candidate forward through the vehicle model against every nearby track
(``guidance.synthesis``). Timed here: ``synthesize`` alone, and the avoider's whole take-over
tick (``companion.core.avoider.step`` from CLEAR to AVOIDING, aim choice and synthesis
included), on the head-on encounter of ``bench_guidance.py`` with the other tracks spread over
4 km x 4 km ("spread"), or packed into 1.2 km x 1.2 km ("dense": nearly all of them near).
The kernels are warmed up first (``guidance.compiled.warm_up``, as the service does at start);
then medians and 99th percentiles of repeated runs, the first call timed apart. ``--profile K``
prints the cProfile top of ``synthesize`` at K tracks instead.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import numpy as np

from companion.core.avoider import AvoiderConfig, AvoiderState, State, step
from companion.core.scene import Ownship, Scene, Track, VehicleStatus
from guidance.aim import choose_aim_point
from guidance.compiled import warm_up
from guidance.limits import VehicleLimits
from guidance.synthesis import SynthesisConfig, near_tracks, synthesize

LIM = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=20.0)
TRACK_COUNTS = (1, 10, 50, 200)
LAYOUTS = {"spread": 2000.0, "dense": 600.0}
"""Half-widths (m) of the square the other tracks are drawn in: over 4 km (as in
``bench_guidance.py``) few are near enough to matter; over 1.2 km nearly all are."""
OWN_V = np.array([10.0, 0.0, 0.0])

BEFORE_MS = {
    ("spread", 1): (42.5, 65.7),
    ("spread", 10): (43.1, 59.1),
    ("spread", 50): (44.0, 80.7),
    ("spread", 200): (44.8, 68.1),
    ("dense", 1): (39.4, 42.8),
    ("dense", 10): (42.0, 48.4),
    ("dense", 50): (52.6, 93.6),
    ("dense", 200): (80.0, 118.2),
}
"""``synthesize`` median / p99 ms with the numpy loop over steps (commit b1c4105), measured with
this script on the development machine: kept for the ratio."""


def _tracks(k: int, half_width_m: float = 2000.0, seed: int = 1):
    rng = np.random.default_rng(seed)
    rel = rng.uniform(-half_width_m, half_width_m, (k, 3)) * [1, 1, 0.05]
    vel = rng.uniform(-15, 15, (k, 3)) * [1, 1, 0.1]
    rel[0] = [300.0, 2.0, 0.0]  # one head-on threat
    vel[0] = [-8.0, 0.0, 0.0]
    return rel, vel, np.full(k, 15.0)


def _engagement(k: int, half_width_m: float = 2000.0):
    rel, vel, radius = _tracks(k, half_width_m)
    threat = np.zeros(k, dtype=bool)
    threat[0] = True
    aim = choose_aim_point(OWN_V, rel, vel, radius, threat, LIM, margin_m=10.0).aim
    return aim, rel, vel, radius


def _times_ms(fn, repeat: int) -> tuple[float, float, float]:
    """(first call, median, p99) in ms."""
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    samples = np.empty(repeat)
    for i in range(repeat):
        t0 = time.perf_counter()
        fn()
        samples[i] = time.perf_counter() - t0
    return first * 1e3, float(np.median(samples) * 1e3), float(np.percentile(samples, 99) * 1e3)


def _takeover(k: int, half_width_m: float = 2000.0):
    """A callable running the avoider's take-over tick against k tracks."""
    rel, vel, _ = _tracks(k, half_width_m)
    cfg = AvoiderConfig(limits=LIM, alert_confirm_s=0.0)
    tracks = tuple(Track(f"t{i}", rel[i], vel[i], 10.0) for i in range(k))
    vehicle = VehicleStatus(armed=True, mode="MISSION")
    snap = Scene.of(0.0, Ownship(0.0, np.zeros(3), OWN_V), vehicle, tracks, ownship_radius_m=5.0)

    def tick():
        _, state = step(snap, AvoiderState(), cfg)
        assert state.state is State.AVOIDING, state.state

    return tick


def profile(k: int, half_width_m: float = 2000.0, repeat: int = 20) -> None:
    aim, rel, vel, radius = _engagement(k, half_width_m)

    def run():
        return synthesize(aim, np.zeros(3), OWN_V, rel, vel, radius, LIM)

    run()  # compile or load outside the profile
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(repeat):
        run()
    prof.disable()
    print(f"cProfile of {repeat} x synthesize, {k} tracks over +-{half_width_m:g} m")
    pstats.Stats(prof).strip_dirs().sort_stats("tottime").print_stats(12)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--profile", type=int, metavar="K", help="cProfile at K tracks")
    parser.add_argument("--dense", action="store_true", help="profile the dense layout")
    parser.add_argument("--repeat", type=int, default=60)
    args = parser.parse_args()
    if args.profile:
        profile(args.profile, LAYOUTS["dense" if args.dense else "spread"])
        return
    cfg = SynthesisConfig()
    print(__doc__.strip().splitlines()[0])
    print(f"warm-up: {warm_up()}")
    print(
        f"({len(cfg.nav_gains) * cfg.b1_count} candidates x {cfg.steps} steps; before: the "
        "numpy loop over steps, figures kept from commit b1c4105)"
    )
    print(
        f"{'layout':>7} {'tracks':>7} {'near':>5} {'synthesize ms: first':>21} "
        f"{'median / p99':>16} {'before median / p99':>20} {'speed-up':>9} "
        f"{'take-over tick ms median / p99':>32}"
    )
    for layout, half_width in LAYOUTS.items():
        for k in TRACK_COUNTS:
            aim, rel, vel, radius = _engagement(k, half_width)
            near = int(near_tracks(aim, np.zeros(3), rel, vel, radius, LIM, cfg).sum())

            def run(aim=aim, rel=rel, vel=vel, radius=radius):
                return synthesize(aim, np.zeros(3), OWN_V, rel, vel, radius, LIM)

            first, med, p99 = _times_ms(run, args.repeat)
            _, tick_med, tick_p99 = _times_ms(_takeover(k, half_width), args.repeat)
            b_med, b_p99 = BEFORE_MS[layout, k]
            print(
                f"{layout:>7} {k:>7} {near:>5} {first:>21.2f} {med:>7.2f} / {p99:>6.2f} "
                f"{b_med:>9.1f} / {b_p99:>6.1f} {b_med / med:>8.0f}x "
                f"{tick_med:>21.2f} / {tick_p99:>6.2f}"
            )


if __name__ == "__main__":
    main()
