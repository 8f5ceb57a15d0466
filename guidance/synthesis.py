"""Parameter synthesis for eq 13 that guarantees the load-factor limit.

Eq 19 bounds b1 by the deviation term's own turn rate and ignores the N * theta_dot part, so a
b1 inside eq 20 can still ask for more than the airframe gives. Here every candidate (N, b1) is
flown forward through the same vehicle model the simulator uses (``guidance.vehicle_model``)
and the same eq 13 the avoider flies (``guidance.engagement.law_parts_1``, inside
``law_state_1``), against every nearby track on its straight course, in one compiled loop
(numba). A candidate is feasible when

* the law never asks for more than ``load_factor_headroom * max_load_factor_g`` (so the vehicle
  flies the law's turn exactly, unsaturated),
* the ownship reaches B within the prediction window,
* no track's protected radius is entered,
* b1 is above the eq 15 lower bound (the deviation has settled below epsilon at B).

A velocity command outside the speed or climb limits is flown clamped, as the prediction flies
it through the vehicle model (a vehicle cruising at its top speed cannot go faster during the
turn): such a candidate is feasible when the above hold, but one whose commands all stay inside
the limits is preferred. Among those the lowest predicted peak load factor wins: the smoothest
manoeuvre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from guidance.aim import AimPoint
from guidance.engagement import AimGeometry, aim_geometry, law_parts_1
from guidance.frames import G_M_S2, wrap_pi
from guidance.law import DEFAULT_SETTLE_EPSILON_RAD, LawParameters, b1_bounds, paper_parameters
from guidance.limits import VehicleLimits, model_limits
from guidance.vehicle_model import (
    ModelLimits,
    Vec3,
    dot3,
    limit_velocity_1,
    normal_acceleration_1,
    track_velocity_1,
)


@dataclass(frozen=True)
class SynthesisConfig:
    """How the parameter search runs."""

    nav_gains: tuple[float, ...] = (2.5, 3.0, 4.0, 5.0)
    b1_count: int = 8
    """b1 values per N, log-spaced from the eq 15 lower bound upward."""
    b1_span: float = 12.0
    """The largest b1 tried is this multiple of the lowest."""
    settle_epsilon_rad: float = DEFAULT_SETTLE_EPSILON_RAD
    load_factor_headroom: float = 0.95
    """The law may ask for at most this fraction of the limit (room for disturbances)."""
    time_constant_s: float = 0.0
    """The vehicle's velocity response, as in the simulator (0: dead-beat)."""
    window_factor: float = 1.3
    """Prediction runs for this multiple of T_reach (after B the tangent is held)."""
    steps: int = 250


@dataclass(frozen=True)
class Prediction:
    """What a forward run of eq 13 predicts for each candidate (arrays over candidates)."""

    nav_gain: NDArray[np.float64]
    b1_per_s: NDArray[np.float64]
    peak_load_factor_g: NDArray[np.float64]
    """Largest normal acceleration the law asks for, g."""
    min_clearance_m: NDArray[np.float64]
    """Smallest distance to any track minus its protected radius, m."""
    time_to_aim_s: NDArray[np.float64]
    """When B is reached, s from the law's start (NaN if not within the window)."""
    within_limits: NDArray[np.bool_]
    """No velocity command outside the speed and climb limits."""
    outranked: NDArray[np.bool_]
    """Flown only until a feasible candidate before it was sure to rank above it (see
    ``predict``'s ``infeasible_above_g``): its figures are of the flight so far."""


@dataclass(frozen=True)
class Synthesis:
    """The parameters chosen for one engagement, or why none are feasible."""

    feasible: bool
    params: LawParameters
    """Chosen parameters; when infeasible, the least-bad candidate (for reports)."""
    b1_bounds: tuple[float, float]
    """The eq 20 band (eq 15 lower, eq 19 upper), 1/s."""
    predicted_peak_load_factor_g: float
    predicted_min_clearance_m: float
    predicted_time_to_aim_s: float
    candidates: int
    feasible_candidates: int
    """Candidates flown whole and found feasible: when some are, one flown after the best so
    far stops once it is sure to rank below it (it is not counted, feasible or not)."""
    reason: str
    flyable: bool = False
    """The chosen candidate reaches B within the load-factor cap. When infeasible only for
    clearance it is the one of those with the most clearance: flown and planned again soon
    rather than escaped."""


def near_tracks(
    aim: AimPoint,
    own_pos_m: ArrayLike,
    obs_pos_m: ArrayLike,
    obs_vel_m_s: ArrayLike,
    radius_m: ArrayLike,
    limits: VehicleLimits,
    config: SynthesisConfig = SynthesisConfig(),
) -> NDArray[np.bool_]:
    """Which of the K tracks (positions NED m, velocities NED m/s, radii m) the prediction must
    fly against: those that could be met within its window; the binding track always.

    Tracks too far to be met within the window at any speed cannot lower a clearance: leaving
    them out makes the cost follow the traffic nearby, not all the traffic known.
    """
    obs_p = np.asarray(obs_pos_m, dtype=float).reshape(-1, 3)
    obs_v = np.asarray(obs_vel_m_s, dtype=float).reshape(-1, 3)
    radius = np.broadcast_to(np.asarray(radius_m, dtype=float), obs_p.shape[:1])
    window = config.window_factor * aim.t_reach_s
    start = np.asarray(own_pos_m, dtype=float)
    reach = (limits.max_speed_m_s + np.linalg.norm(obs_v, axis=-1)) * window
    near = np.linalg.norm(obs_p - start, axis=-1) - reach <= radius
    near[aim.track_index] = True
    return near


def predict(
    aim: AimPoint,
    b0_rad: float,
    nav_gain: ArrayLike,
    b1_per_s: ArrayLike,
    own_pos_m: ArrayLike,
    own_vel_m_s: ArrayLike,
    obs_pos_m: ArrayLike,
    obs_vel_m_s: ArrayLike,
    radius_m: ArrayLike,
    limits: VehicleLimits,
    config: SynthesisConfig = SynthesisConfig(),
    *,
    infeasible_above_g: float | None = None,
) -> Prediction:
    """Fly eq 13 forward for a batch of (N, b1) against K straight-flying tracks.

    Positions NED m (absolute), velocities NED m/s; ``radius_m`` (K,) combined protected radii.
    The binding track is ``aim.track_index`` of these arrays. The flight itself is
    :func:`_fly_candidates` (compiled).

    With ``infeasible_above_g``, a candidate is no longer flown once it is known infeasible
    (its peak above that load factor, or its clearance below zero), nor once a feasible
    candidate flown before it is sure to rank above it (``outranked``: it asks more than that
    one's peak, or leaves the velocity limits that one keeps); its figures are then those of
    the flight so far, enough to exclude it, not to rank it.
    """
    n, b1 = np.broadcast_arrays(
        np.atleast_1d(np.asarray(nav_gain, dtype=float)),
        np.atleast_1d(np.asarray(b1_per_s, dtype=float)),
    )
    obs_p = np.asarray(obs_pos_m, dtype=float).reshape(-1, 3)
    obs_v = np.asarray(obs_vel_m_s, dtype=float).reshape(-1, 3)
    radius = np.broadcast_to(np.asarray(radius_m, dtype=float), obs_p.shape[:1])
    window = config.window_factor * aim.t_reach_s
    near = near_tracks(aim, own_pos_m, obs_p, obs_v, radius, limits, config)
    k = int(np.count_nonzero(near[: aim.track_index]))
    steps = config.steps
    if config.time_constant_s > 0.0:
        steps = int(min(max(steps, np.ceil(2.0 * window / config.time_constant_s)), 4000))
    own = np.asarray(own_pos_m, dtype=float).reshape(3)
    vel = np.asarray(own_vel_m_s, dtype=float).reshape(3)

    def c_array(x: ArrayLike) -> NDArray[np.float64]:
        # Fresh C-ordered float64 arrays (boolean indexing copies): the one type the kernel is
        # compiled and warmed up for.
        return np.array(x, dtype=np.float64, order="C")

    peak, clearance, reach_t, ok_limits, outranked = _fly_candidates(
        aim_geometry(aim),
        float(b0_rad),
        c_array(n),
        c_array(b1),
        (float(own[0]), float(own[1]), float(own[2])),
        (float(vel[0]), float(vel[1]), float(vel[2])),
        c_array(obs_p[near].T),
        c_array(obs_v[near].T),
        c_array(radius[near]),
        k,
        model_limits(limits),
        float(config.time_constant_s),
        steps,
        float(window / steps),
        np.inf if infeasible_above_g is None else float(infeasible_above_g),
    )
    return Prediction(n.copy(), b1.copy(), peak, clearance, reach_t, ok_limits, outranked)


@njit(cache=True)
def _nan_max(a: float, b: float) -> float:
    # np.maximum's rule: a NaN wins, so that a NaN load never passes for a feasible one.
    return b if (b > a or b != b) else a


@njit(cache=True)
def _nan_min(a: float, b: float) -> float:
    return b if (b < a or b != b) else a


@njit(cache=True)
def _clearance(
    own_pos_m: Vec3,
    t_s: float,
    obs_pos_m: NDArray[np.float64],
    obs_vel_m_s: NDArray[np.float64],
    radius_m: NDArray[np.float64],
    dist: NDArray[np.float64],
) -> float:
    """Smallest distance (m) from the ownship to any track at ``t_s``, less its protected
    radius; tracks (3, K) flying straight. ``dist`` (K,) is scratch space."""
    # The distances first, in a loop without a carried dependency (so that it vectorises over
    # the tracks), then their minimum in four independent chains: the same value, a NaN
    # included, as one pass would give.
    n = radius_m.shape[0]
    for m in range(n):
        dx = own_pos_m[0] - (obs_pos_m[0, m] + obs_vel_m_s[0, m] * t_s)
        dy = own_pos_m[1] - (obs_pos_m[1, m] + obs_vel_m_s[1, m] * t_s)
        dz = own_pos_m[2] - (obs_pos_m[2, m] + obs_vel_m_s[2, m] * t_s)
        dist[m] = math.sqrt(dx * dx + dy * dy + dz * dz) - radius_m[m]
    c0 = c1 = c2 = c3 = np.inf
    m = 0
    while m + 4 <= n:
        c0 = _nan_min(c0, dist[m])
        c1 = _nan_min(c1, dist[m + 1])
        c2 = _nan_min(c2, dist[m + 2])
        c3 = _nan_min(c3, dist[m + 3])
        m += 4
    while m < n:
        c0 = _nan_min(c0, dist[m])
        m += 1
    return _nan_min(_nan_min(c0, c1), _nan_min(c2, c3))


@njit(cache=True)
def _fly_candidates(
    g: AimGeometry,
    b0_rad: float,
    nav_gain: NDArray[np.float64],
    b1_per_s: NDArray[np.float64],
    own_pos_m: Vec3,
    own_vel_m_s: Vec3,
    obs_pos_m: NDArray[np.float64],
    obs_vel_m_s: NDArray[np.float64],
    radius_m: NDArray[np.float64],
    k: int,
    lim: ModelLimits,
    time_constant_s: float,
    steps: int,
    dt_s: float,
    infeasible_above_g: float,
) -> tuple[
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.bool_],
    NDArray[np.bool_],
]:
    """The prediction of :func:`predict` for C candidates against the K near tracks
    (positions and velocities (3, K), column k binding): per candidate (peak load factor g, min
    clearance m, time B is reached s or NaN, no velocity command outside the limits,
    outranked).

    Each candidate is flown alone for ``steps`` steps of ``dt_s``: eq 13 (law_state_1), the
    vehicle model (track_velocity_1) and, at every step, the law's own turn and the clearance
    to every track. A finite ``infeasible_above_g`` ends a candidate's flight once its peak is
    above it (or NaN) or its clearance below zero, or once it is outranked: a feasible
    candidate before it ranks first among those so far (within the velocity limits before
    outside them, then the lower peak; the earlier on a tie, as ``synthesize`` ranks), and
    this one's peak is already above that one's, or it has left the limits that one kept.
    Both only get worse, so it could never be chosen.
    """
    prune = infeasible_above_g < np.inf
    c = nav_gain.shape[0]
    peak = np.zeros(c)
    clearance = np.full(c, np.inf)
    reach_t = np.full(c, np.nan)
    ok_limits = np.ones(c, dtype=np.bool_)
    outranked = np.zeros(c, dtype=np.bool_)
    best_found = False
    best_out = False  # the best so far left the velocity limits
    best_peak = np.inf
    ovk = (obs_vel_m_s[0, k], obs_vel_m_s[1, k], obs_vel_m_s[2, k])
    dist = np.empty(radius_m.shape[0])
    for j in range(c):
        n = nav_gain[j]
        b1 = b1_per_s[j]
        own = own_pos_m
        vel = own_vel_m_s
        pk = 0.0
        clear = np.inf
        for i in range(steps):
            t = i * dt_s
            obk = (
                obs_pos_m[0, k] + ovk[0] * t,
                obs_pos_m[1, k] + ovk[1] * t,
                obs_pos_m[2, k] + ovk[2] * t,
            )
            _, _, _, reached, cmd, parts = law_parts_1(g, n, b0_rad, b1, t, own, obk, ovk)
            dx, dy, sin_psi, cos_psi, decay = parts
            if reached and math.isnan(reach_t[j]):
                reach_t[j] = t
            held = limit_velocity_1(cmd, lim)
            if (
                abs(held[0] - cmd[0]) >= 1e-6
                or abs(held[1] - cmd[1]) >= 1e-6
                or abs(held[2] - cmd[2]) >= 1e-6
            ):
                ok_limits[j] = False
            vel_next, _, want = track_velocity_1(vel, cmd, dt_s, lim, time_constant_s)
            pk = _nan_max(pk, normal_acceleration_1(want, vel) / G_M_S2)
            # And the law's own turn at this instant, exactly (eq 5 for theta_dot, eq 13's
            # derivative, eq 16-17, times v_rel: eq 26): the peak is often at t0, and a finite
            # difference over a prediction step would smooth it away.
            rel = (vel[0] - ovk[0], vel[1] - ovk[1], vel[2] - ovk[2])
            vx = dot3(rel, g.e1)
            vy = dot3(rel, g.e2)
            r2 = max(dx * dx + dy * dy, 1e-9)
            theta_rate = (dy * vx - dx * vy) / r2
            psi_rate = 0.0 if reached else n * theta_rate - b0_rad * b1 * decay
            s = g.rel_speed_m_s * psi_rate
            ax = -sin_psi * s
            ay = cos_psi * s
            a_law = (
                ax * g.e1[0] + ay * g.e2[0],
                ax * g.e1[1] + ay * g.e2[1],
                ax * g.e1[2] + ay * g.e2[2],
            )
            pk = _nan_max(pk, normal_acceleration_1(a_law, vel) / G_M_S2)
            vel = vel_next
            own = (own[0] + vel[0] * dt_s, own[1] + vel[1] * dt_s, own[2] + vel[2] * dt_s)
            t_next = t + dt_s
            clear = _nan_min(clear, _clearance(own, t_next, obs_pos_m, obs_vel_m_s, radius_m, dist))
            # The peak only grows and the clearance only shrinks: once over, always over.
            if prune and not (pk <= infeasible_above_g and clear >= 0.0):
                break
            # Likewise once it ranks below the best so far (a NaN peak is infeasible above).
            out = not ok_limits[j]
            if best_found and ((out and not best_out) or (out == best_out and pk > best_peak)):
                outranked[j] = True
                break
        peak[j] = pk
        clearance[j] = clear
        if prune and not outranked[j]:
            feasible = not math.isnan(reach_t[j]) and pk <= infeasible_above_g and clear >= 0.0
            out = not ok_limits[j]
            if feasible and (
                not best_found or (best_out and not out) or (out == best_out and pk < best_peak)
            ):
                best_found, best_out, best_peak = True, out, pk
    return peak, clearance, reach_t, ok_limits, outranked


def _any_feasible(pred: Prediction, load_cap_g: float) -> bool:
    return bool(
        (
            ~np.isnan(pred.time_to_aim_s)
            & (pred.peak_load_factor_g <= load_cap_g)
            & (pred.min_clearance_m >= 0.0)
            & ~pred.outranked
        ).any()
    )


def synthesize(
    aim: AimPoint,
    own_pos_m: ArrayLike,
    own_vel_m_s: ArrayLike,
    obs_pos_m: ArrayLike,
    obs_vel_m_s: ArrayLike,
    radius_m: ArrayLike,
    limits: VehicleLimits,
    config: SynthesisConfig = SynthesisConfig(),
) -> Synthesis:
    """Choose N and b1 for the engagement toward ``aim`` so that the limit holds (see module).

    c and b0 follow from the aim point (c = -(N-1) theta0, b0 = psi0 - theta0).
    """
    b0 = float(wrap_pi(aim.psi0_rad - aim.theta0_rad))
    bounds = b1_bounds(
        b0,
        aim.t_reach_s,
        aim.rel_speed_in_plane_m_s,
        limits.max_load_factor_g,
        config.settle_epsilon_rad,
    )
    low = max(bounds[0], 1.0 / aim.t_reach_s) * 1.0001
    b1_grid = np.geomspace(low, low * config.b1_span, config.b1_count)
    gains = np.asarray(config.nav_gains, dtype=float)
    n_all = np.repeat(gains, b1_grid.size)
    b1_all = np.tile(b1_grid, gains.size)
    args = (aim, b0, n_all, b1_all, own_pos_m, own_vel_m_s, obs_pos_m, obs_vel_m_s, radius_m)
    load_cap = config.load_factor_headroom * limits.max_load_factor_g
    # A candidate known infeasible, or sure to rank below a feasible one flown before it, is
    # not flown on (the choice is among the feasible ones, and the best's figures are whole):
    # the same choice, in a fraction of the time.
    pred = predict(*args, limits, config, infeasible_above_g=load_cap)
    if not _any_feasible(pred, load_cap):
        # Nothing feasible: the least-bad choice below ranks every candidate's whole flight.
        pred = predict(*args, limits, config)
    reached = ~np.isnan(pred.time_to_aim_s)
    fits_load = pred.peak_load_factor_g <= load_cap
    clear = pred.min_clearance_m >= 0.0
    # A command outside the speed or climb limits is flown clamped, as the prediction flies
    # it (the vehicle model clamps it): still feasible, but one flown exactly is preferred.
    # An outranked candidate was not flown whole: it may be feasible, never the choice.
    feasible = reached & fits_load & clear & ~pred.outranked
    count = int(feasible.sum())
    if count:
        rows = np.flatnonzero(feasible)
        order = np.lexsort((pred.peak_load_factor_g[rows], ~pred.within_limits[rows]))
        idx = int(rows[order[0]])
        reason = (
            f"N={n_all[idx]:g} b1={b1_all[idx]:.4g}/s: lowest predicted peak "
            f"{pred.peak_load_factor_g[idx]:.2f} g (limit {limits.max_load_factor_g:g} g) of "
            f"{n_all.size} candidates ({count} flown whole and feasible, the rest infeasible "
            f"or outranked); clearance "
            f"{pred.min_clearance_m[idx]:.1f} m; B reached at {pred.time_to_aim_s[idx]:.1f} s"
        )
    else:
        # Least-bad candidate: the one whose worst violation is smallest, for the report.
        over = np.maximum(pred.peak_load_factor_g / load_cap - 1.0, 0.0)
        short = np.maximum(-pred.min_clearance_m, 0.0) / max(aim.aim_radius_m, 1e-9)
        badness = over + short + np.where(reached, 0.0, 1.0) + np.where(pred.within_limits, 0, 1)
        idx = int(np.argmin(badness))
        flyable = reached & fits_load
        if flyable.any():
            margin = np.nan_to_num(pred.min_clearance_m[flyable], nan=-np.inf)
            idx = int(np.flatnonzero(flyable)[np.argmax(margin)])
        why = []
        if not reached.any():
            why.append("B not reached in the window")
        if not fits_load.any():
            why.append(
                f"every candidate asks >= {pred.peak_load_factor_g.min():.2f} g "
                f"(cap {load_cap:.2f} g)"
            )
        if not clear.any():
            why.append(f"best clearance {pred.min_clearance_m.max():.1f} m < 0")
        if not pred.within_limits.any():
            why.append("every candidate needs a velocity outside the limits")
        if not why:
            why.append("no candidate meets all constraints at once")
        reason = "infeasible: " + "; ".join(why)
    params = paper_parameters(aim.theta0_rad, aim.psi0_rad, float(n_all[idx]), float(b1_all[idx]))
    return Synthesis(
        feasible=bool(count),
        params=params,
        b1_bounds=bounds,
        predicted_peak_load_factor_g=float(pred.peak_load_factor_g[idx]),
        predicted_min_clearance_m=float(pred.min_clearance_m[idx]),
        predicted_time_to_aim_s=float(pred.time_to_aim_s[idx]),
        candidates=int(n_all.size),
        feasible_candidates=count,
        reason=reason,
        flyable=bool(count) or bool((reached & fits_load).any()),
    )
