"""One engagement: eq 13 flown from t0 toward an aim point B fixed in the intruder's frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from guidance.aim import AimPoint
from guidance.frames import unit_vector, wrap_pi
from guidance.kinematics import ownship_velocity

REACHED_FRACTION = 1e-4
"""B counts as reached when the ownship is this fraction of r_Bu0 short of it (or past it):
closer in, the sight angle to B is ill-conditioned and the law has nothing left to do."""


@dataclass(frozen=True)
class LawState:
    """The law's quantities at one instant; arrays broadcast over any leading axes."""

    theta_rad: NDArray[np.float64]
    """In-plane sight angle from the ownship to B."""
    psi_cmd_rad: NDArray[np.float64]
    """Commanded in-plane relative-velocity angle (eq 13, or theta0 once B is reached)."""
    range_to_aim_m: NDArray[np.float64]
    reached: NDArray[np.bool_]
    own_velocity_cmd_m_s: NDArray[np.float64]
    """Ownship velocity command, NED m/s (eq 27-28: v_rel + v_obs)."""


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
    of candidate parameters, as :mod:`guidance.synthesis` uses). Once B is reached the
    relative velocity is held on the tangent (psi = theta0): that is where eq 13 converges.
    """
    own = np.asarray(own_pos_m, dtype=float)
    b_pos = np.asarray(obs_pos_m, dtype=float) + aim.aim_offset_m
    d2 = aim.basis.to_plane(b_pos - own)
    rng = np.hypot(d2[..., 0], d2[..., 1])
    theta = np.arctan2(d2[..., 1], d2[..., 0])
    along = d2 @ unit_vector(aim.theta0_rad)
    reached = along <= REACHED_FRACTION * aim.range_to_aim_m
    n = np.asarray(nav_gain, dtype=float)
    b1 = np.asarray(b1_per_s, dtype=float)
    delta = wrap_pi(theta - aim.theta0_rad)
    psi = aim.theta0_rad + n * delta + b0_rad * np.exp(-b1 * t_s)  # eq 13, c = -(N-1) theta0
    psi = np.where(reached, aim.theta0_rad, psi)
    rel = aim.basis.from_plane(unit_vector(psi) * aim.rel_speed_in_plane_m_s)
    rel = rel + aim.rel_vel_out_of_plane_m_s
    return LawState(
        theta_rad=theta,
        psi_cmd_rad=psi,
        range_to_aim_m=rng,
        reached=reached,
        own_velocity_cmd_m_s=ownship_velocity(rel, obs_vel_m_s),
    )
