"""The compiled kernels, and warming them up before the first decision needs them.

numba compiles a kernel on its first call (seconds) or, with ``cache=True``, loads it from its
cache (milliseconds): either way not something to do inside the decision loop. The service
calls :func:`warm_up` at start, before it reports READY. The cache is written next to the
modules when that is writable, or where ``NUMBA_CACHE_DIR`` says (the systemd unit points it
at its CacheDirectory, since the installed package is read-only there).

numba keys a cached kernel on its own source file only: a kernel that inlines a function from
another module (the synthesis inlines eq 13 and the vehicle model) would load stale machine
code after that other module changed, an upgrade included. So the kernels' caches carry a
stamp of every compiled module's source, checked when this module is imported (the guidance
package imports it first), and flushed when it differs.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from guidance import cone, engagement, synthesis, track_filter, vehicle_model
from guidance.aim import choose_aim_point
from guidance.engagement import law_state
from guidance.limits import (
    VehicleLimits,
    limit_acceleration,
    limit_velocity,
    model_limits,
    shape_command,
    track_velocity,
)
from guidance.synthesis import SynthesisConfig, synthesize

KERNELS = (
    vehicle_model.limit_velocity_rows,
    vehicle_model.limit_velocity_1,
    vehicle_model.limit_acceleration_rows,
    vehicle_model.track_velocity_rows,
    vehicle_model.shape_command_1,
    cone._closest_rows,
    cone._cone_rows,
    cone.entry_time_rows,
    cone._closest_states,
    cone.threatened_rows,
    cone.alert_extra_rows,
    cone._closest_apart,
    cone.least_clearance_rows,
    cone.course_threat_rows,
    cone.held_threat_rows,
    cone.tangent_miss_m,
    engagement.law_state_1,
    engagement.law_command_1,
    vehicle_model.guard_vertical_1,
    engagement._law_state_rows,
    synthesis._fly_candidates,
    track_filter._horizontal_sigma_rows,
    track_filter.gauge_rows,
    track_filter.predicted_rows,
)
"""Every compiled function called from Python (the scalar ones are compiled into these)."""

COMPILED_MODULES = (vehicle_model, engagement, synthesis, cone, track_filter)
"""The modules whose compiled functions the kernels inline: their sources stamp the cache."""

STAMP_NAME = "angleshift-kernels.stamp"


def sources_stamp() -> str:
    """A digest of the compiled modules' sources and of numba's version."""
    import numba

    h = hashlib.sha256(numba.__version__.encode())
    for module in COMPILED_MODULES:
        h.update(Path(module.__file__ or "").read_bytes())
    return h.hexdigest()


def flush_stale_caches() -> int:
    """Flush the kernels' caches wherever their stamp is not this source's; returns how many
    cache directories were flushed. Never raises: a cache it cannot write is left to numba."""
    stamp = sources_stamp()
    dirs: dict[Path, list] = {}
    for kernel in KERNELS:
        path = getattr(getattr(kernel, "_cache", None), "_cache_path", None)
        if path:
            dirs.setdefault(Path(path), []).append(kernel)
    flushed = 0
    for path, kernels in dirs.items():
        stamp_file = path / STAMP_NAME
        try:
            if stamp_file.exists() and stamp_file.read_text() == stamp:
                continue
            for kernel in kernels:
                kernel._cache.flush()
            path.mkdir(parents=True, exist_ok=True)
            stamp_file.write_text(stamp)
            flushed += 1
        except OSError:
            continue
    return flushed


@dataclass(frozen=True)
class WarmUp:
    """What :func:`warm_up` did."""

    seconds: float
    """Wall time of the whole warm-up, s."""
    kernels: int
    loaded: int
    """Kernels loaded from the cache."""
    compiled: int
    """Kernels compiled (a cold cache; they are cached for the next process)."""

    def __str__(self) -> str:
        return (
            f"{self.kernels} compiled kernels ready in {self.seconds:.2f} s "
            f"({self.loaded} from the cache, {self.compiled} compiled)"
        )


def _counts() -> tuple[int, int]:
    hits = sum(sum(k.stats.cache_hits.values()) for k in KERNELS)
    misses = sum(sum(k.stats.cache_misses.values()) for k in KERNELS)
    return hits, misses


def warm_up() -> WarmUp:
    """Compile, or load from the cache, every kernel for the argument types the service uses,
    by running each public entry point once on a small head-on encounter. Idempotent: a second
    call costs a few milliseconds (the synthesis it runs)."""
    t0 = time.perf_counter()
    hits0, misses0 = _counts()
    lim = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=15.0)
    own_v = np.array([10.0, 0.0, 0.0])
    rel = np.array([[200.0, 2.0, 0.0]])
    obs_v = np.array([[-8.0, 0.0, 0.0]])
    radius = np.array([15.0])
    aim = choose_aim_point(own_v, rel, obs_v, radius, [True], lim, margin_m=5.0).aim
    if aim is None:  # pragma: no cover - the encounter above always has an aim point
        raise RuntimeError("warm-up encounter has no aim point")
    for tau in (0.0, 0.3):
        synthesize(
            aim, np.zeros(3), own_v, rel, obs_v, radius, lim, SynthesisConfig(time_constant_s=tau)
        )
    law_state(aim, 3.0, 0.1, 0.5, 1.0, np.zeros(3), rel[0], obs_v[0])
    law_state(aim, np.array([3.0]), 0.1, 0.5, 1.0, np.zeros(3), rel[0], obs_v[0])
    # The avoider's law tick, fused (companion.core.planning.avoidance_command), and the guard.
    engagement.law_command_1(
        engagement.aim_geometry(aim),
        3.0,
        0.1,
        0.5,
        1.0,
        (0.0, 0.0, 0.0),
        (200.0, 2.0, 0.0),
        (-8.0, 0.0, 0.0),
        (10.0, 0.0, 0.0),
        True,
        50.0,
        20.0,
        80.0,
        0.5,
        model_limits(lim),
        True,
        0.3,
    )
    vehicle_model.guard_vertical_1(1.0, 50.0, 20.0, 80.0, 0.5)
    limit_velocity(own_v, lim)
    limit_velocity(own_v[None, :], lim)
    limit_acceleration(np.array([0.0, 1.0, 0.0]), own_v, lim)
    track_velocity(own_v[None, :], own_v[None, :], 0.05, lim, 0.3)
    shape_command(own_v, own_v, lim, 0.3)
    ca, closing = cone.closest_of_states(rel, obs_v, np.zeros(3), own_v)
    cone.closest_approach(rel, obs_v)  # a newcomer's test (companion.core.pipeline)
    cone.entry_time_rows(ca.time_s, ca.distance_m, closing, radius)
    # The quiet watch (companion.core.threats.threatened) and the baselines' split approach.
    one = np.zeros(1, dtype=np.int64)
    own = np.zeros((1, 3))
    cone.threatened_rows(
        rel, obs_v, one, one + 1, own, own_v[None, :], radius, radius, radius, radius, False
    )
    cone.alert_extra_rows(radius, radius, 5.0)
    cone.closest_apart(rel, obs_v, np.zeros(3), own_v, 30.0)
    # The avoiding tick's threats on a course, with hysteresis, and the way to B; an escape.
    cone.course_threat_rows(
        rel, obs_v, np.zeros(3), own_v, radius, radius, radius, True, 1.0, 30.0, False
    )
    cone.held_threat_rows(
        ca.time_s, ca.distance_m, closing, radius, radius, True, 5.0, one, 10.0, 30.0, False
    )
    cone.tangent_miss_m(np.zeros(3), rel[0], rel[0], obs_v[0], rel[0], own_v)
    cone.least_clearance_rows(rel, np.zeros((1, 2, 3)), np.zeros((3, 2, 3)), radius, radius)
    noisy = track_filter.TrackFilterSettings(position_sigma_m=5.0, velocity_sigma_m_s=1.0)
    held = track_filter.TrackFilter(noisy, 0.0, rel[0], obs_v[0])
    # An exact track's manoeuvre gauge (the service's world reads one per report).
    track_filter.TrackFilter(track_filter.TrackFilterSettings(), 0.0, rel[0], obs_v[0])
    track_filter.position_sigma_m([held], np.ones(1), noisy)
    # The campaign's sensor: its held estimates predicted to a step.
    track_filter.predicted_rows(
        rel, obs_v, np.zeros(1), 1.0, np.ones(1, dtype=bool), np.eye(3)[None], np.ones(1), 2.0, 1.0
    )
    hits, misses = _counts()
    return WarmUp(
        seconds=time.perf_counter() - t0,
        kernels=len(KERNELS),
        loaded=hits - hits0,
        compiled=misses - misses0,
    )


flush_stale_caches()
