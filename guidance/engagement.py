"""One engagement: eq 13 flown from t0 toward an aim point B fixed in the intruder's frame.

The law for one ownship is :func:`law_state_1` (compiled): the avoider's every tick (through
:func:`law_state`) and the synthesis' prediction evaluate that same function.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from guidance.aim import AimPoint
from guidance.vehicle_model import (
    ModelLimits,
    Vec3,
    dot3,
    guard_vertical_1,
    limit_velocity_1,
    row,
    set_row,
    shape_command_1,
)

REACHED_FRACTION = 1e-4
"""B counts as reached when the ownship is this fraction of r_Bu0 short of it (or past it):
closer in, the sight angle to B is ill-conditioned and the law has nothing left to do."""


@dataclass(frozen=True)
class LawState:
    """The law's quantities at one instant; arrays broadcast over any leading axes (numpy
    scalars for one ownship and one (N, b1))."""

    theta_rad: NDArray[np.float64] | np.float64
    """In-plane sight angle from the ownship to B."""
    psi_cmd_rad: NDArray[np.float64] | np.float64
    """Commanded in-plane relative-velocity angle (eq 13, or theta0 once B is reached)."""
    range_to_aim_m: NDArray[np.float64] | np.float64
    reached: NDArray[np.bool_] | np.bool_
    own_velocity_cmd_m_s: NDArray[np.float64]
    """Ownship velocity command, NED m/s (eq 27-28: v_rel + v_obs)."""


class AimGeometry(NamedTuple):
    """What eq 13 needs of an :class:`~guidance.aim.AimPoint`, as the compiled code takes it:
    the plane's axes e1, e2, e3 (NED unit 3-vectors), B's offset from the binding intruder (NED
    m), the ownship's own velocity out of the plane, held through the engagement (NED m/s),
    theta0 (rad), r_Bu0 (m) and the in-plane relative speed (m/s)."""

    e1: Vec3
    e2: Vec3
    e3: Vec3
    aim_offset_m: Vec3
    own_vel_out_of_plane_m_s: Vec3
    theta0_rad: float
    range_to_aim_m: float
    rel_speed_m_s: float
    cos_theta0: float
    sin_theta0: float


def aim_geometry(aim: AimPoint) -> AimGeometry:
    """The aim point's geometry for the compiled law (:func:`law_state_1`), worked out once
    per aim point (it is immutable) and kept on it: the law is evaluated every tick."""
    cached = aim.__dict__.get("_geometry")
    if cached is None:
        cached = aim.__dict__["_geometry"] = _aim_geometry(aim)
    return cached


def _aim_geometry(aim: AimPoint) -> AimGeometry:

    def vec(x: ArrayLike) -> Vec3:
        a = np.asarray(x, dtype=float)
        return (float(a[0]), float(a[1]), float(a[2]))

    e3 = np.asarray(aim.basis.e3, dtype=float)
    after = np.asarray(aim.own_velocity_after_m_s, dtype=float)
    return AimGeometry(
        e1=vec(aim.basis.e1),
        e2=vec(aim.basis.e2),
        e3=vec(e3),
        aim_offset_m=vec(aim.aim_offset_m),
        own_vel_out_of_plane_m_s=vec(float(after @ e3) * e3),
        theta0_rad=float(aim.theta0_rad),
        range_to_aim_m=float(aim.range_to_aim_m),
        rel_speed_m_s=float(aim.rel_speed_in_plane_m_s),
        cos_theta0=math.cos(float(aim.theta0_rad)),
        sin_theta0=math.sin(float(aim.theta0_rad)),
    )


@njit(cache=True)
def sight_1(g: AimGeometry, own_pos_m: Vec3, obs_pos_m: Vec3) -> tuple[float, float]:
    """In-plane coordinates (m) of B seen from the ownship: the line of sight of eq 13."""
    b = (
        obs_pos_m[0] + g.aim_offset_m[0] - own_pos_m[0],
        obs_pos_m[1] + g.aim_offset_m[1] - own_pos_m[1],
        obs_pos_m[2] + g.aim_offset_m[2] - own_pos_m[2],
    )
    return dot3(b, g.e1), dot3(b, g.e2)


@njit(cache=True)
def law_state_1(
    g: AimGeometry,
    nav_gain: float,
    b0_rad: float,
    b1_per_s: float,
    t_s: float,
    own_pos_m: Vec3,
    obs_pos_m: Vec3,
    obs_vel_m_s: Vec3,
) -> tuple[float, float, float, bool, Vec3]:
    """Eq 13 for one ownship and one (N, b1): (theta rad, psi rad, range to B m, reached,
    ownship velocity command NED m/s); see :func:`law_state`."""
    theta, psi, rng, reached, cmd, _ = law_parts_1(
        g, nav_gain, b0_rad, b1_per_s, t_s, own_pos_m, obs_pos_m, obs_vel_m_s
    )
    return theta, psi, rng, reached, cmd


@njit(cache=True)
def law_parts_1(
    g: AimGeometry,
    nav_gain: float,
    b0_rad: float,
    b1_per_s: float,
    t_s: float,
    own_pos_m: Vec3,
    obs_pos_m: Vec3,
    obs_vel_m_s: Vec3,
) -> tuple[float, float, float, bool, Vec3, tuple[float, float, float, float, float]]:
    """:func:`law_state_1`, and what it worked out on the way that the synthesis' prediction
    uses again: (B's in-plane sight coordinates dx, dy m, sin psi, cos psi, exp(-b1 t))."""
    dx, dy = sight_1(g, own_pos_m, obs_pos_m)
    rng = math.hypot(dx, dy)
    theta = math.atan2(dy, dx)
    along = dx * g.cos_theta0 + dy * g.sin_theta0
    reached = along <= REACHED_FRACTION * g.range_to_aim_m
    decay = math.exp(-b1_per_s * t_s)
    if reached:
        psi = g.theta0_rad
    else:
        # eq 13 with c = -(N - 1) theta0, written about theta0 against the 2 pi ambiguity.
        delta = (theta - g.theta0_rad + math.pi) % (2.0 * math.pi) - math.pi
        psi = g.theta0_rad + nav_gain * delta + b0_rad * decay
    cos_psi = math.cos(psi)
    sin_psi = math.sin(psi)
    x = cos_psi * g.rel_speed_m_s
    y = sin_psi * g.rel_speed_m_s
    # eq 27-28 integrated in the avoidance plane: v_uav = v_rel + v_obs there. Out of the plane
    # the ownship keeps its own velocity: the law steers nothing there, so the intruder's
    # out-of-plane motion (in the horizontal plane, its climb rate: the noisiest thing ADS-B
    # reports) must not move the ownship. With a steady intruder this is the same command.
    o = dot3(obs_vel_m_s, g.e3)
    cmd = (
        x * g.e1[0] + y * g.e2[0] + obs_vel_m_s[0] - o * g.e3[0] + g.own_vel_out_of_plane_m_s[0],
        x * g.e1[1] + y * g.e2[1] + obs_vel_m_s[1] - o * g.e3[1] + g.own_vel_out_of_plane_m_s[1],
        x * g.e1[2] + y * g.e2[2] + obs_vel_m_s[2] - o * g.e3[2] + g.own_vel_out_of_plane_m_s[2],
    )
    return theta, psi, rng, reached, cmd, (dx, dy, sin_psi, cos_psi, decay)


@njit(cache=True)
def _law_state_rows(g, nav_gain, b0_rad, b1_per_s, t_s, own, obs_p, obs_v):
    # law_state_1 on each of M rows: gains and b1 (M,), positions and velocities (M, 3).
    m = nav_gain.shape[0]
    theta = np.empty(m)
    psi = np.empty(m)
    rng = np.empty(m)
    reached = np.empty(m, dtype=np.bool_)
    cmd = np.empty((m, 3))
    for i in range(m):
        theta[i], psi[i], rng[i], reached[i], c = law_state_1(
            g, nav_gain[i], b0_rad, b1_per_s[i], t_s, row(own, i), row(obs_p, i), row(obs_v, i)
        )
        set_row(cmd, i, c)
    return theta, psi, rng, reached, cmd


def law_state_one(
    aim: AimPoint,
    nav_gain: float,
    b0_rad: float,
    b1_per_s: float,
    t_s: float,
    own_pos_m: NDArray[np.float64],
    obs_pos_m: NDArray[np.float64],
    obs_vel_m_s: NDArray[np.float64],
) -> LawState:
    """:func:`law_state` of one ownship (NED m, a 3-vector) with one (N, b1): the avoider's
    every tick, without the array machinery."""
    theta, psi, rng, reached, cmd = law_state_1(
        aim_geometry(aim),
        float(nav_gain),
        float(b0_rad),
        float(b1_per_s),
        float(t_s),
        (float(own_pos_m[0]), float(own_pos_m[1]), float(own_pos_m[2])),
        (float(obs_pos_m[0]), float(obs_pos_m[1]), float(obs_pos_m[2])),
        (float(obs_vel_m_s[0]), float(obs_vel_m_s[1]), float(obs_vel_m_s[2])),
    )
    return LawState(
        theta_rad=np.float64(theta),
        psi_cmd_rad=np.float64(psi),
        range_to_aim_m=np.float64(rng),
        reached=np.bool_(reached),
        own_velocity_cmd_m_s=np.array(cmd),
    )


@njit(cache=True)
def law_command_1(
    g: AimGeometry,
    nav_gain: float,
    b0_rad: float,
    b1_per_s: float,
    t_s: float,
    own_pos_m: Vec3,
    obs_pos_m: Vec3,
    obs_vel_m_s: Vec3,
    own_vel_m_s: Vec3,
    guarded: bool,
    height_m: float,
    low_m: float,
    high_m: float,
    guard_gain_per_s: float,
    lim: ModelLimits,
    shaped: bool,
    time_constant_s: float,
) -> tuple[float, float, float, bool, Vec3, Vec3]:
    """One tick of the law as the avoider flies it: eq 13's command (:func:`law_state_1`), its
    vertical part held in the altitude band when ``guarded`` (:func:`guard_vertical_1`), then
    limited (``intended``, :func:`limit_velocity_1`) and, when ``shaped``, shaped about the
    vehicle's velocity ``own_vel_m_s`` (:func:`shape_command_1`). Returns theta (rad), psi
    (rad), the range to B (m), whether B is reached, the intended and the sent command (NED
    m/s). A non-finite command raises ValueError."""
    theta, psi, rng, reached, raw = law_state_1(
        g, nav_gain, b0_rad, b1_per_s, t_s, own_pos_m, obs_pos_m, obs_vel_m_s
    )
    if guarded:
        vz = guard_vertical_1(raw[2], height_m, low_m, high_m, guard_gain_per_s)
        # The command itself when the guard keeps its vertical part (a -0.0 stays).
        if vz != raw[2]:
            raw = (raw[0], raw[1], vz)
    intended = limit_velocity_1(raw, lim)
    sent = shape_command_1(raw, own_vel_m_s, lim, time_constant_s) if shaped else intended
    return theta, psi, rng, reached, intended, sent


def law_state(
    aim: AimPoint,
    nav_gain: ArrayLike,
    b0_rad: float,
    b1_per_s: ArrayLike,
    t_s: float,
    own_pos_m: ArrayLike,
    obs_pos_m: ArrayLike,
    obs_vel_m_s: ArrayLike,
) -> LawState:
    """Evaluate eq 13 for the ownship at ``own_pos_m`` (..., 3) against the binding intruder.

    ``t_s`` counts from the law's start. ``nav_gain`` and ``b1_per_s`` may be arrays (a batch
    of candidate parameters). Once B is reached the relative velocity is held on the tangent
    (psi = theta0): that is where eq 13 converges. :func:`law_state_1` on each element.
    """
    n = np.asarray(nav_gain, dtype=float)
    b1 = np.asarray(b1_per_s, dtype=float)
    own = np.asarray(own_pos_m, dtype=float)
    obs_p = np.asarray(obs_pos_m, dtype=float)
    obs_v = np.asarray(obs_vel_m_s, dtype=float)
    if n.ndim == 0 and b1.ndim == 0 and own.shape == obs_p.shape == obs_v.shape == (3,):
        return law_state_one(aim, float(n), b0_rad, float(b1), t_s, own, obs_p, obs_v)
    shape = np.broadcast_shapes(
        n.shape, b1.shape, own.shape[:-1], obs_p.shape[:-1], obs_v.shape[:-1]
    )

    def flat(x: NDArray, tail: tuple[int, ...] = ()) -> NDArray[np.float64]:
        # Fresh C-ordered float64 arrays: the one type the compiled loop is warmed up for.
        if x.shape != shape + tail:
            x = np.broadcast_to(x, shape + tail)
        return np.array(x, dtype=np.float64, order="C").reshape((-1, *tail))

    theta, psi, rng, reached, cmd = _law_state_rows(
        aim_geometry(aim),
        flat(n),
        float(b0_rad),
        flat(b1),
        float(t_s),
        flat(own, (3,)),
        flat(obs_p, (3,)),
        flat(obs_v, (3,)),
    )
    # [()] makes the 0-d results of scalar inputs numpy scalars, as numpy's own maths gives.
    return LawState(
        theta_rad=theta.reshape(shape)[()],
        psi_cmd_rad=psi.reshape(shape)[()],
        range_to_aim_m=rng.reshape(shape)[()],
        reached=reached.reshape(shape)[()],
        own_velocity_cmd_m_s=cmd.reshape((*shape, 3)),
    )
