"""Fast closed-loop encounter simulator: fixed step, ownship point mass, scripted intruders.

The ownship tracks the velocity command of its controller within its limits
(``guidance.limits.track_velocity``: load factor, tangential acceleration, speed band and
vertical rates, first-order or dead-beat response). Intruders fly straight, or turn and climb
as their scripted manoeuvres say. The applied acceleration is recorded, so the load factor
reported is the one the vehicle actually pulled.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from guidance.frames import G_M_S2
from guidance.kinematics import normal_acceleration_m_s2
from guidance.limits import track_velocity
from guidance.scenario import Body, Scenario


@dataclass(frozen=True)
class ControlOutput:
    """What a controller returns each step."""

    velocity_cmd_m_s: NDArray[np.float64]
    """Velocity command, NED m/s."""
    phase: str
    """A label for the step (recorded in the result)."""
    sight_angle_rad: float | None = None
    """The guidance law's sight angle to its aim point, if one is being flown."""
    psi_cmd_rad: float | None = None


Controller = Callable[[float, NDArray, NDArray, NDArray, NDArray], ControlOutput]
"""(t_s, own_pos_m, own_vel_m_s, obs_pos_m (K,3), obs_vel_m_s (K,3)) -> ControlOutput."""


@dataclass(frozen=True)
class SimResult:
    """Time histories of one run; time along the first axis, tracks along the second."""

    scenario: Scenario
    t_s: NDArray[np.float64]
    own_pos_m: NDArray[np.float64]
    own_vel_m_s: NDArray[np.float64]
    own_accel_m_s2: NDArray[np.float64]
    cmd_vel_m_s: NDArray[np.float64]
    obs_pos_m: NDArray[np.float64]
    obs_vel_m_s: NDArray[np.float64]
    load_factor_g: NDArray[np.float64]
    """Normal load factor actually applied (acceleration normal to velocity, g)."""
    separation_m: NDArray[np.float64]
    phase: tuple[str, ...]
    theta_rad: NDArray[np.float64]
    """Sight angle to the aim point while an engagement is active (NaN otherwise)."""
    psi_cmd_rad: NDArray[np.float64]
    controller: object

    @property
    def min_separation_m(self) -> float:
        return float(self.separation_m.min())

    @property
    def max_load_factor_g(self) -> float:
        return float(self.load_factor_g.max())


def intruder_velocity(body: Body, velocity_m_s: NDArray, t_s: float, dt_s: float) -> NDArray:
    """The intruder's velocity after a step from t_s, per its scripted manoeuvres."""
    v = velocity_m_s
    for m in body.manoeuvres:
        if m.start_s <= t_s < m.start_s + m.duration_s:
            a = m.turn_rate_rad_s * dt_s
            c, s = np.cos(a), np.sin(a)
            v = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])
            if m.climb_rate_m_s is not None:
                v[2] = -m.climb_rate_m_s
    return v


def simulate(scenario: Scenario, controller: Controller) -> SimResult:
    """Fly the scenario closed-loop with ``controller``; returns the time histories."""
    ctrl = controller
    dt = scenario.step_s
    steps = round(scenario.duration_s / dt)
    k = len(scenario.intruders)
    own_p = scenario.ownship.position_m.astype(float).copy()
    own_v = scenario.ownship.velocity_m_s.astype(float).copy()
    obs_p = np.array([b.position_m for b in scenario.intruders], dtype=float)
    obs_v = np.array([b.velocity_m_s for b in scenario.intruders], dtype=float)

    t_hist = np.arange(steps + 1) * dt
    pos_h = np.empty((steps + 1, 3))
    vel_h = np.empty((steps + 1, 3))
    acc_h = np.zeros((steps + 1, 3))
    cmd_h = np.empty((steps + 1, 3))
    obs_ph = np.empty((steps + 1, k, 3))
    obs_vh = np.empty((steps + 1, k, 3))
    load_h = np.zeros(steps + 1)
    theta_h = np.full(steps + 1, np.nan)
    psi_h = np.full(steps + 1, np.nan)
    phases: list[str] = []
    manoeuvring = [b for b in scenario.intruders if b.manoeuvres]

    for i in range(steps + 1):
        t = i * dt
        out = ctrl(t, own_p, own_v, obs_p, obs_v)
        pos_h[i], vel_h[i], cmd_h[i] = own_p, own_v, out.velocity_cmd_m_s
        obs_ph[i], obs_vh[i] = obs_p, obs_v
        phases.append(out.phase)
        if out.sight_angle_rad is not None:
            theta_h[i] = out.sight_angle_rad
            psi_h[i] = out.psi_cmd_rad if out.psi_cmd_rad is not None else np.nan
        if i == steps:
            break
        new_v, accel, _ = track_velocity(
            own_v, out.velocity_cmd_m_s, dt, scenario.limits, scenario.velocity_time_constant_s
        )
        acc_h[i] = accel
        load_h[i] = float(normal_acceleration_m_s2(accel, own_v)) / G_M_S2
        own_v = new_v
        own_p = own_p + own_v * dt
        if manoeuvring:
            obs_v = np.array(
                [intruder_velocity(b, obs_v[j], t, dt) for j, b in enumerate(scenario.intruders)]
            )
        obs_p = obs_p + obs_v * dt

    sep = np.linalg.norm(obs_ph - pos_h[:, None, :], axis=-1)
    return SimResult(
        scenario=scenario,
        t_s=t_hist,
        own_pos_m=pos_h,
        own_vel_m_s=vel_h,
        own_accel_m_s2=acc_h,
        cmd_vel_m_s=cmd_h,
        obs_pos_m=obs_ph,
        obs_vel_m_s=obs_vh,
        load_factor_g=load_h,
        separation_m=sep,
        phase=tuple(phases),
        theta_rad=theta_h,
        psi_cmd_rad=psi_h,
        controller=ctrl,
    )
