"""Per-run safety and manoeuvre metrics of a simulated encounter, and bootstrap intervals.

Everything is computed from a :class:`guidance.sim.SimResult` and a per-step mask of when the
logic under test had the vehicle (``in_control``): the load factor, jerk and turn reversals of
the mission flown before and after are not the logic's.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from guidance.frames import wrap_pi
from guidance.sim import SimResult

NMAC_HORIZONTAL_M = 152.4
"""500 ft: the near mid-air collision volume's horizontal radius."""
NMAC_VERTICAL_M = 30.48
"""100 ft: its half height."""
TURN_RATE_FLOOR_RAD_S = np.radians(1.0)
"""A turn counts for reversals only above this rate (below it the course wanders)."""


@dataclass(frozen=True)
class Volume:
    """A cylinder around the ownship: horizontal radius and half height, m."""

    horizontal_m: float
    vertical_m: float


STANDARD_NMAC = Volume(NMAC_HORIZONTAL_M, NMAC_VERTICAL_M)


@dataclass(frozen=True)
class RunMetrics:
    """What one logic did in one encounter. Units in the names."""

    min_separation_m: float
    """Least 3D distance to any intruder."""
    min_clearance_m: float
    """Least 3D distance minus the pair's protected radius (negative: separation lost)."""
    nmac: bool
    small_nmac: bool
    max_load_factor_g: float
    """Largest normal load factor the logic's commands asked for while it had the vehicle."""
    max_applied_load_factor_g: float
    """Largest the vehicle actually pulled while the logic had it (its limits applied)."""
    heading_shift_rad: float
    """Largest departure of the course (horizontal) from the initial one."""
    altitude_change_m: float
    """Largest departure of the height from the initial vertical course (climb or descent), m."""
    path_length_increase_m: float
    """Distance flown minus the distance the unchanged initial velocity would have flown."""
    max_jerk_m_s3: float
    """Largest change of the applied acceleration per second while the logic had the vehicle."""
    turn_reversals: int
    """Sign changes of the turn rate (above TURN_RATE_FLOOR_RAD_S) while it had the vehicle."""
    avoiding_s: float
    """Time the logic had the vehicle."""
    alerted: bool
    """The logic took the vehicle at some point."""
    handed_back: bool
    """It took the vehicle and the mission had it back by the end."""


def in_volume(result: SimResult, volume: Volume) -> bool:
    """Whether any intruder was ever inside ``volume`` around the ownship."""
    return paths_in_volume(result.own_pos_m, result.obs_pos_m, volume)


def paths_in_volume(own_pos_m: NDArray, obs_pos_m: NDArray, volume: Volume) -> bool:
    """Whether any intruder (steps, K, 3) was ever inside ``volume`` around the ownship
    (steps, 3), NED m."""
    rel = obs_pos_m - own_pos_m[:, None, :]
    horizontal = np.hypot(rel[..., 0], rel[..., 1])
    return bool(
        ((horizontal < volume.horizontal_m) & (np.abs(rel[..., 2]) < volume.vertical_m)).any()
    )


def course_rad(velocity_m_s: NDArray) -> NDArray[np.float64]:
    """Horizontal course (rad, from north toward east) of NED velocities (..., 3)."""
    return np.arctan2(velocity_m_s[..., 1], velocity_m_s[..., 0])


def turn_reversals(course: NDArray, dt_s: float, mask: NDArray) -> int:
    """Sign changes of the turn rate over the masked steps, ignoring rates below the floor."""
    rate = wrap_pi(np.diff(course)) / dt_s
    keep = mask[1:] & (np.abs(rate) > TURN_RATE_FLOOR_RAD_S)
    signs = np.sign(rate[keep])
    return int(np.count_nonzero(signs[1:] != signs[:-1])) if signs.size > 1 else 0


def run_metrics(
    result: SimResult,
    in_control: ArrayLike,
    handed_back: bool,
    small_nmac: Volume,
    nmac: Volume = STANDARD_NMAC,
) -> RunMetrics:
    """The metrics of one run; ``in_control`` (steps,) marks the steps the logic commanded."""
    ctl = np.asarray(in_control, dtype=bool)
    dt = result.scenario.step_s
    radius = result.scenario.protected_radius_m
    clearance = float((result.separation_m - radius[None, :]).min())
    course = course_rad(result.own_vel_m_s)
    shift = float(np.abs(wrap_pi(course - course[0])).max())
    elapsed = result.t_s - result.t_s[0]
    straight_z = result.own_pos_m[0, 2] + result.own_vel_m_s[0, 2] * elapsed
    altitude_change = float(np.abs(result.own_pos_m[:, 2] - straight_z).max())
    flown = float(np.linalg.norm(np.diff(result.own_pos_m, axis=0), axis=-1).sum())
    nominal = float(np.linalg.norm(result.own_vel_m_s[0])) * (result.t_s[-1] - result.t_s[0])
    alerted = bool(ctl.any())
    if alerted:
        demand = float(result.demand_load_factor_g[ctl].max())
        applied = float(result.load_factor_g[ctl].max())
        jerk = np.linalg.norm(np.diff(result.own_accel_m_s2, axis=0), axis=-1) / dt
        # The last step's acceleration is not flown (it reads 0): leave its change out.
        jerk_mask = ctl[:-1].copy()
        jerk_mask[-1] = False
        max_jerk = float(jerk[jerk_mask].max()) if jerk_mask.any() else 0.0
    else:
        demand = applied = max_jerk = 0.0
    return RunMetrics(
        min_separation_m=float(result.separation_m.min()),
        min_clearance_m=clearance,
        nmac=in_volume(result, nmac),
        small_nmac=in_volume(result, small_nmac),
        max_load_factor_g=demand,
        max_applied_load_factor_g=applied,
        heading_shift_rad=shift,
        altitude_change_m=altitude_change,
        path_length_increase_m=flown - nominal,
        max_jerk_m_s3=max_jerk,
        turn_reversals=turn_reversals(course, dt, ctl),
        avoiding_s=float(np.count_nonzero(ctl)) * dt,
        alerted=alerted,
        handed_back=bool(alerted and handed_back),
    )


BOOTSTRAP_BLOCK_ELEMENTS = 4_000_000
"""Resampled indices held at once (32 MB): the draws are made and used a block of resamples at a
time, so that a campaign of 10^6 encounters does not hold 10^9 indices."""


def bootstrap_blocks(
    n: int, resamples: int, seed: int, block_elements: int = BOOTSTRAP_BLOCK_ELEMENTS
) -> Iterator[NDArray[np.int64]]:
    """The (resamples, n) encounter indices drawn with replacement, as consecutive blocks of
    whole resamples (rows). The same draws serve every logic, so that intervals of a ratio
    between logics are paired; one generator makes the blocks in turn, so they are the rows of a
    single (resamples, n) draw whatever the block size."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2**31,)))
    rows = max(1, block_elements // max(n, 1))
    for start in range(0, resamples, rows):
        yield rng.integers(0, n, size=(min(rows, resamples - start), n))


def resampled_sums(
    columns: NDArray[np.float64],
    resamples: int,
    seed: int,
    visit: Callable[[int, NDArray[np.int64]], None] | None = None,
    block_elements: int = BOOTSTRAP_BLOCK_ELEMENTS,
) -> NDArray[np.float64]:
    """Each column's sum over each resample (:func:`bootstrap_blocks` of n encounters):
    (resamples, m) for ``columns`` (m, n). ``visit`` is called with every resample's number
    and indices, in order (for a statistic that is no sum, such as a median). A resample is
    counted as how often it drew each encounter, so all the sums of a block are one matrix
    product; on 0/1 columns they are exact."""
    m, n = columns.shape
    out = np.empty((resamples, m))
    done = 0
    for block in bootstrap_blocks(n, resamples, seed, block_elements):
        b = block.shape[0]
        counts = np.bincount((block + (np.arange(b) * n)[:, None]).ravel(), minlength=b * n)
        out[done : done + b] = counts.reshape(b, n).astype(np.float64) @ columns.T
        if visit is not None:
            for i, row in enumerate(block):
                visit(done + i, row)
        done += b
    return out


def interval95(samples: NDArray) -> tuple[float, float]:
    """The 2.5 % and 97.5 % percentiles of bootstrap samples, ignoring NaN."""
    finite = samples[np.isfinite(samples)]
    if finite.size == 0:
        return (float("nan"), float("nan"))
    lo, hi = np.percentile(finite, [2.5, 97.5])
    return float(lo), float(hi)
