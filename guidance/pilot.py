"""A closed-loop pilot for the simulator: detect, plan, fly eq 13, hold the tangent, resume.

It flies one engagement at a time and is deliberately small; it is what ``guidance.sim`` flies
when no other controller is given. Phases:

* CRUISE: fly the cruise velocity; every tick, test every track (closest approach inside the
  alert radius within the horizon). A threat starts an engagement.
* AVOIDING: eq 13 toward the aim point B of minimum angle shift (``guidance.aim``), with
  parameters synthesised to fit the load-factor limit (``guidance.synthesis``) or fixed.
* HOLDING: B reached; the relative velocity is held on the tangent until resuming the cruise
  velocity would conflict with no track.
* RESUMING: fly the cruise velocity again (the vehicle's limits shape the turn back); threats
  are tested as in CRUISE.
* ESCAPING: a track is inside its protected circle already (no tangent exists): fly straight
  away from it until it is outside the alert radius, then test again as in CRUISE.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from guidance.aim import AimChoice, AimPoint, choose_aim_point, escape_velocity
from guidance.cone import closest_approach
from guidance.engagement import LawState, law_state
from guidance.law import LawParameters, b1_bounds, paper_parameters
from guidance.limits import VehicleLimits
from guidance.scenario import AvoidanceSettings
from guidance.synthesis import Synthesis, synthesize


class Phase(StrEnum):
    CRUISE = "cruise"
    AVOIDING = "avoiding"
    HOLDING = "holding"
    RESUMING = "resuming"
    ESCAPING = "escaping"


@dataclass
class EngagementRecord:
    """What one engagement was: for reports, plots and the JSON output."""

    start_s: float
    aim: AimPoint
    choice: AimChoice
    params: LawParameters
    b1_bounds: tuple[float, float]
    synthesis: Synthesis | None
    reached_s: float | None = None
    end_s: float | None = None


@dataclass(frozen=True)
class PilotOutput:
    velocity_cmd_m_s: NDArray[np.float64]
    phase: Phase
    law: LawState | None


def threats(
    own_pos_m: ArrayLike,
    own_vel_m_s: ArrayLike,
    obs_pos_m: ArrayLike,
    obs_vel_m_s: ArrayLike,
    alert_radius_m: ArrayLike,
    horizon_s: float,
) -> NDArray[np.bool_]:
    """Tracks (K,) whose closest approach on straight courses is inside the alert radius within
    the horizon (or which are inside it now)."""
    rel_pos = np.asarray(obs_pos_m, dtype=float) - np.asarray(own_pos_m, dtype=float)
    rel_vel = np.asarray(own_vel_m_s, dtype=float) - np.asarray(obs_vel_m_s, dtype=float)
    ca = closest_approach(rel_pos, rel_vel)
    return (ca.distance_m < alert_radius_m) & (ca.time_s <= horizon_s)


class LawPilot:
    """Flies the minimum-angle-shift avoidance for ``guidance.sim``."""

    def __init__(
        self,
        cruise_velocity_m_s: ArrayLike,
        protected_radius_m: ArrayLike,
        limits: VehicleLimits,
        settings: AvoidanceSettings,
        time_constant_s: float = 0.0,
    ) -> None:
        self.cruise = np.asarray(cruise_velocity_m_s, dtype=float)
        self.radius = np.asarray(protected_radius_m, dtype=float)
        self.limits = limits
        self.settings = settings
        self.synthesis_config = replace(settings.synthesis, time_constant_s=time_constant_s)
        self.phase = Phase.CRUISE
        self.engagements: list[EngagementRecord] = []
        self._last_cmd = self.cruise.copy()
        self._last_t: float | None = None
        # Alert at half the margin: once converged on the tangent of radius + margin the
        # closest approach sits a half-margin outside the alert radius, so it does not re-alert.
        self.alert_radius = self.radius + 0.5 * settings.separation_margin_m

    @property
    def current(self) -> EngagementRecord | None:
        return self.engagements[-1] if self.engagements else None

    def __call__(self, *state) -> PilotOutput:
        """The velocity command (NED m/s) at time t_s for the given states (NED m, m/s)."""
        out = self._step(*state)
        self._last_cmd = out.velocity_cmd_m_s
        self._last_t = state[0]
        return out

    def _resume_command(self, t_s: float) -> NDArray[np.float64]:
        # Back to cruise along a ramp at half the load-factor limit, not a step: the turn back
        # is as gentle as the avoidance.
        dt = 0.0 if self._last_t is None else max(t_s - self._last_t, 0.0)
        step = 0.5 * self.limits.max_normal_accel_m_s2 * dt
        gap = self.cruise - self._last_cmd
        norm = float(np.linalg.norm(gap))
        if norm <= step or norm == 0.0:
            return self.cruise.copy()
        return self._last_cmd + gap * (step / norm)

    def _step(
        self,
        t_s: float,
        own_pos_m: NDArray[np.float64],
        own_vel_m_s: NDArray[np.float64],
        obs_pos_m: NDArray[np.float64],
        obs_vel_m_s: NDArray[np.float64],
    ) -> PilotOutput:
        s = self.settings
        inside = np.linalg.norm(obs_pos_m - own_pos_m, axis=-1) < self.alert_radius
        if inside.any():
            self.phase = Phase.ESCAPING
            j = int(np.argmin(np.linalg.norm(obs_pos_m - own_pos_m, axis=-1) - self.radius))
            return PilotOutput(
                escape_velocity(obs_pos_m[j] - own_pos_m, self.limits), self.phase, None
            )
        if self.phase is Phase.ESCAPING:
            self.phase = Phase.RESUMING
        if self.phase in (Phase.CRUISE, Phase.RESUMING):
            threat = threats(
                own_pos_m,
                own_vel_m_s,
                obs_pos_m,
                obs_vel_m_s,
                self.alert_radius,
                s.alert_horizon_s,
            )
            if threat.any() and self._engage(
                t_s, own_pos_m, own_vel_m_s, obs_pos_m, obs_vel_m_s, threat
            ):
                self.phase = Phase.AVOIDING
            elif self.phase is Phase.RESUMING and np.linalg.norm(own_vel_m_s - self.cruise) < 0.05:
                self.phase = Phase.CRUISE
        if self.phase in (Phase.AVOIDING, Phase.HOLDING):
            rec = self.current
            k = rec.aim.track_index
            st = law_state(
                rec.aim,
                rec.params.nav_gain,
                rec.params.b0_rad,
                rec.params.b1_per_s,
                t_s - rec.start_s,
                own_pos_m,
                obs_pos_m[k],
                obs_vel_m_s[k],
            )
            if self.phase is Phase.AVOIDING and bool(st.reached):
                rec.reached_s = t_s
                self.phase = Phase.HOLDING
            if (
                self.phase is Phase.HOLDING
                and s.resume
                and self._clear_to_resume(own_pos_m, obs_pos_m, obs_vel_m_s)
            ):
                rec.end_s = t_s
                self.phase = Phase.RESUMING
            else:
                return PilotOutput(st.own_velocity_cmd_m_s, self.phase, st)
        if self.phase is Phase.RESUMING:
            return PilotOutput(self._resume_command(t_s), self.phase, None)
        return PilotOutput(self.cruise.copy(), self.phase, None)

    def _clear_to_resume(self, own_pos, obs_pos, obs_vel) -> bool:
        t = threats(
            own_pos, self.cruise, obs_pos, obs_vel, self.alert_radius, self.settings.alert_horizon_s
        )
        rel_pos = obs_pos - own_pos
        closing = np.einsum("ki,ki->k", rel_pos, self.cruise[None, :] - obs_vel) > 0.0
        return not bool((t & closing).any())

    def _engage(self, t_s, own_pos, own_vel, obs_pos, obs_vel, threat) -> bool:
        s = self.settings
        sides = (s.fixed_side,) if s.fixed_side is not None else (-1, 1)
        choice = choose_aim_point(
            own_vel,
            obs_pos - own_pos,
            obs_vel,
            self.radius,
            threat,
            self.limits,
            margin_m=s.separation_margin_m,
            horizon_s=s.alert_horizon_s,
            allow_vertical=s.allow_vertical,
            tie_side=s.tie_side,
            sides=sides,
        )
        if choice.aim is None:
            return False
        aim = choice.aim
        b0 = aim.psi0_rad - aim.theta0_rad
        bounds = b1_bounds(
            b0,
            aim.t_reach_s,
            aim.rel_speed_in_plane_m_s,
            self.limits.max_load_factor_g,
            self.synthesis_config.settle_epsilon_rad,
        )
        synth = None
        if s.fixed_nav_gain is not None and s.fixed_b1_per_s is not None:
            params = paper_parameters(
                aim.theta0_rad, aim.psi0_rad, s.fixed_nav_gain, s.fixed_b1_per_s
            )
        else:
            synth = synthesize(
                aim,
                own_pos,
                own_vel,
                obs_pos,
                obs_vel,
                self.radius,
                self.limits,
                self.synthesis_config,
            )
            params = synth.params
        self.engagements.append(EngagementRecord(t_s, aim, choice, params, bounds, synth))
        return True
