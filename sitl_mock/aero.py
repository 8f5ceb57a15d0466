"""A fixed-wing's flight as the forces make it: what the autopilot's loops act on.

The aircraft is a point mass with an airspeed V (no wind: airspeed is the speed over the
ground), a flight-path angle gamma (positive up), a course chi, and the attitude and controls
an autopilot moves: bank phi, body pitch theta, throttle and rudder. What it does with them:

* **Lift** follows the angle of attack alpha = theta - gamma: it is zero at ``zero_lift``
  below the level pitch and 1 g at the level pitch (``level_pitch_rad``) at cruise, scaled with
  the dynamic pressure (V / V_cruise)^2. The wing stalls past the angle that gives 1 g at the
  stall speed: the lift falls to ``stalled_lift_fraction`` of what it was and the nose drops,
  so height is lost. The level pitch is an airframe property: a body pitch of 0 on an airframe
  that flies level at -3.4 deg is a climb.
* **Thrust** is the throttle (0..1) times the static thrust; **drag** is a parasite part that
  grows with V^2 and an induced part that grows with the load factor squared over V^2,
  ``lift_to_drag`` at cruise. Airspeed follows throttle and pitch: V' = (T - D) / m - g sin gamma.
* **Rudder** (-1..1, right positive) skids the aircraft: the nose yaws off the path by up to
  ``rudder_sideslip_rad``, a side force turns the path its way, drag rises and lift falls, and
  the dihedral rolls the aircraft toward it by up to ``rudder_roll_rad`` beyond the bank asked
  for (ailerons saturate against it): full rudder one way overpowers a moderate bank the
  other.
* **Attitude response**: the bank and pitch follow their demands with a first-order lag and a
  rate limit (the autopilot's attitude loops), the throttle with a spool-up lag.

Course, gamma and V then move by the point-mass equations; positions are NED metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

G = 9.80665
"""Standard gravity, m/s^2."""


@dataclass(frozen=True)
class AeroModel:
    """The airframe's aerodynamics and the response of its attitude loops. SI units."""

    cruise_speed_m_s: float = 18.0
    stall_speed_m_s: float = 11.0
    """Below this in level flight the wing cannot lift the aircraft (1 g at the stall angle)."""
    level_pitch_rad: float = math.radians(-3.4)
    """Body pitch that flies level at cruise speed: the angle of attack that lifts 1 g there."""
    lift_span_rad: float = math.radians(3.0)
    """Angle of attack between zero lift and 1 g at cruise (the inverse of the lift slope)."""
    lift_to_drag: float = 10.0
    """Lift over drag in level flight at cruise."""
    parasite_share: float = 0.6
    """Share of the cruise drag that is parasite (the rest is induced)."""
    trim_throttle: float = 0.5
    """Throttle that holds cruise speed in level flight (sets the static thrust)."""
    stalled_lift_fraction: float = 0.6
    stall_nose_drop_rad_s: float = math.radians(12.0)
    """How fast a stalled wing pitches the nose down, whatever the pitch demand."""
    rudder_sideslip_rad: float = math.radians(12.0)
    rudder_side_accel_g: float = 0.25
    """Side force of full rudder at cruise, in g."""
    rudder_roll_rad: float = math.radians(45.0)
    rudder_drag_share: float = 0.5
    """Extra drag of full rudder, as a share of the cruise drag."""
    rudder_lift_loss: float = 0.15
    """Share of the lift lost at full rudder (the skid)."""
    roll_time_constant_s: float = 0.35
    max_roll_rate_rad_s: float = math.radians(70.0)
    pitch_time_constant_s: float = 0.25
    max_pitch_rate_rad_s: float = math.radians(30.0)
    throttle_time_constant_s: float = 0.3
    max_bank_rad: float = math.radians(75.0)
    """What the airframe can physically bank to, whatever is asked."""

    @property
    def zero_lift_rad(self) -> float:
        """Body pitch (angle of attack) of zero lift, rad."""
        return self.level_pitch_rad - self.lift_span_rad

    @property
    def stall_alpha_rad(self) -> float:
        """The angle of attack past which the wing stalls, rad."""
        ratio = (self.cruise_speed_m_s / self.stall_speed_m_s) ** 2
        return self.zero_lift_rad + ratio * self.lift_span_rad

    @property
    def thrust_to_weight(self) -> float:
        """Full-throttle thrust over weight."""
        return (1.0 / self.lift_to_drag) / self.trim_throttle


@dataclass(frozen=True)
class AeroControls:
    """What the autopilot asks of the airframe this step: rad, throttle 0..1, rudder -1..1."""

    bank_rad: float
    pitch_rad: float
    throttle: float
    rudder: float = 0.0


@dataclass(frozen=True)
class AeroState:
    """The fixed-wing's flight state: NED position m, airspeed m/s, angles rad, controls."""

    position_m: NDArray[np.float64]
    airspeed_m_s: float
    gamma_rad: float
    course_rad: float
    bank_rad: float
    pitch_rad: float
    throttle: float
    rudder: float = 0.0
    stalled: bool = False

    @property
    def velocity_m_s(self) -> NDArray[np.float64]:
        """NED velocity, m/s."""
        c = math.cos(self.gamma_rad)
        return self.airspeed_m_s * np.array(
            [
                c * math.cos(self.course_rad),
                c * math.sin(self.course_rad),
                -math.sin(self.gamma_rad),
            ]
        )

    @property
    def alpha_rad(self) -> float:
        return self.pitch_rad - self.gamma_rad

    def heading_rad(self, model: AeroModel) -> float:
        """Where the nose points: the course, skewed by the rudder's sideslip."""
        return self.course_rad + self.rudder * model.rudder_sideslip_rad


def lift_g(airspeed_m_s: float, alpha_rad: float, model: AeroModel) -> tuple[float, bool]:
    """(lift over weight, stalled) at an airspeed (m/s) and angle of attack (rad)."""
    q = (airspeed_m_s / model.cruise_speed_m_s) ** 2
    if alpha_rad > model.stall_alpha_rad:
        peak = (model.stall_alpha_rad - model.zero_lift_rad) / model.lift_span_rad
        return q * peak * model.stalled_lift_fraction, True
    return q * (alpha_rad - model.zero_lift_rad) / model.lift_span_rad, False


def trim_alpha_rad(airspeed_m_s: float, load_g: float, model: AeroModel) -> float:
    """The angle of attack (rad) that lifts ``load_g`` at an airspeed (m/s), unstalled."""
    q = max((airspeed_m_s / model.cruise_speed_m_s) ** 2, 1e-6)
    return model.zero_lift_rad + load_g / q * model.lift_span_rad


def drag_g(airspeed_m_s: float, load_g: float, rudder: float, model: AeroModel) -> float:
    """Drag over weight at an airspeed (m/s), a load factor (lift over weight) and a rudder."""
    ratio = max(airspeed_m_s / model.cruise_speed_m_s, 0.05)
    cruise = 1.0 / model.lift_to_drag
    parasite = cruise * model.parasite_share * ratio**2
    induced = cruise * (1.0 - model.parasite_share) * load_g**2 / ratio**2
    skid = cruise * model.rudder_drag_share * abs(rudder) * ratio**2
    return parasite + induced + skid


def trim_throttle(airspeed_m_s: float, gamma_rad: float, load_g: float, model: AeroModel) -> float:
    """The throttle (unbounded) that holds an airspeed (m/s) on a flight path (rad) at a load."""
    need = drag_g(airspeed_m_s, load_g, 0.0, model) + math.sin(gamma_rad)
    return need / model.thrust_to_weight


def trimmed(
    position_m: NDArray, velocity_m_s: NDArray, bank_rad: float, model: AeroModel
) -> AeroState:
    """The state of an aircraft flying ``velocity_m_s`` (NED m/s) steadily at a bank (rad):
    where an autopilot's own flight hands over to the forces."""
    v = np.asarray(velocity_m_s, dtype=float)
    speed = max(float(np.linalg.norm(v)), 1.0)
    gamma = math.asin(max(-1.0, min(1.0, -v[2] / speed)))
    course = math.atan2(v[1], v[0])
    bank = max(-model.max_bank_rad, min(model.max_bank_rad, bank_rad))
    load = math.cos(gamma) / max(math.cos(bank), 0.2)
    return AeroState(
        position_m=np.array(position_m, dtype=float),
        airspeed_m_s=speed,
        gamma_rad=gamma,
        course_rad=course,
        bank_rad=bank,
        pitch_rad=gamma + trim_alpha_rad(speed, load, model),
        throttle=max(0.0, min(1.0, trim_throttle(speed, gamma, load, model))),
    )


def _toward(value: float, target: float, tau_s: float, max_rate: float, dt: float) -> float:
    rate = (target - value) / max(tau_s, dt)
    return value + max(-max_rate, min(max_rate, rate)) * dt


def step(
    state: AeroState,
    controls: AeroControls,
    dt: float,
    model: AeroModel,
    thrust_fraction: float = 1.0,
) -> AeroState:
    """The state ``dt`` seconds on, under ``controls``, with ``thrust_fraction`` of the engine's
    thrust (0: the engine has failed)."""
    rudder = max(-1.0, min(1.0, controls.rudder))
    bank_demand = controls.bank_rad + rudder * model.rudder_roll_rad
    bank_demand = max(-model.max_bank_rad, min(model.max_bank_rad, bank_demand))
    bank = _toward(
        state.bank_rad, bank_demand, model.roll_time_constant_s, model.max_roll_rate_rad_s, dt
    )
    pitch = _toward(
        state.pitch_rad,
        controls.pitch_rad,
        model.pitch_time_constant_s,
        model.max_pitch_rate_rad_s,
        dt,
    )
    throttle = _toward(
        state.throttle,
        max(0.0, min(1.0, controls.throttle)),
        model.throttle_time_constant_s,
        1e9,
        dt,
    )
    v, gamma = state.airspeed_m_s, state.gamma_rad
    lift, stalled = lift_g(v, pitch - gamma, model)
    lift *= 1.0 - model.rudder_lift_loss * abs(rudder)
    if stalled:
        pitch -= model.stall_nose_drop_rad_s * dt
    q = (v / model.cruise_speed_m_s) ** 2
    thrust = throttle * thrust_fraction * model.thrust_to_weight
    along = G * (thrust - drag_g(v, lift, rudder, model) - math.sin(gamma))
    new_v = max(v + along * dt, 1.0)
    cos_g = max(math.cos(gamma), 0.1)
    gamma_rate = G / v * (lift * math.cos(bank) - math.cos(gamma))
    side = lift * math.sin(bank) + model.rudder_side_accel_g * rudder * q
    course_rate = G * side / (v * cos_g)
    new_gamma = max(-1.4, min(1.4, gamma + gamma_rate * dt))
    course = (state.course_rad + course_rate * dt + math.pi) % (2 * math.pi) - math.pi
    moved = replace(
        state,
        airspeed_m_s=new_v,
        gamma_rad=new_gamma,
        course_rad=course,
        bank_rad=bank,
        pitch_rad=pitch,
        throttle=throttle,
        rudder=rudder,
        stalled=stalled,
    )
    return replace(moved, position_m=state.position_m + moved.velocity_m_s * dt)
