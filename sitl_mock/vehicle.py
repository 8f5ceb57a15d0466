"""The mock's vehicle: a point mass in the local NED frame, flown within its airframe's limits.

A multirotor chases a velocity target through its autopilot's first-order response and can
hover. A fixed-wing cannot: in its autopilot's own modes it flies at or above its minimum
airspeed, turning only by banking, the turn pulling g tan(bank) across its path within both its
bank limit and its load factor. What the airframe grants of each demand is
:mod:`sitl_mock.airframe`'s business. In the companion's mode a fixed-wing is flown by its
forces instead (:meth:`Vehicle.step_aero`, :mod:`sitl_mock.aero`): attitude, throttle and
rudder demands, and what lift, thrust and drag make of them. This module keeps the state, the
ground, and the attitude that the telemetry reports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sitl_mock import aero
from sitl_mock.airframe import (
    STANDARD_GRAVITY_M_S2,
    Airframe,
    accelerate,
    load_factor_g,
    track,
)
from sitl_mock.modes import Frame

G = STANDARD_GRAVITY_M_S2


@dataclass(frozen=True)
class AttitudeTarget:
    """A SET_ATTITUDE_TARGET in SI: roll/pitch/yaw (rad, NED), thrust 0..1."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust: float
    type_mask: int = 0b111
    """The message's type_mask, as sent (each flavour reads it its own way)."""


class Vehicle:
    """Point-mass state and its integration. NED m, m/s, m/s^2."""

    def __init__(
        self, airframe: Airframe, position_m: ArrayLike, velocity_m_s: ArrayLike, on_ground: bool
    ) -> None:
        self.airframe = airframe
        self.limits = airframe.flown_limits()
        self.pos = np.array(position_m, dtype=float)
        self.vel = np.array(velocity_m_s, dtype=float)
        self.accel = np.zeros(3)
        self.on_ground = on_ground
        self.yaw = math.atan2(self.vel[1], self.vel[0]) if self._ground_speed() > 0.1 else 0.0
        self.roll = 0.0
        self.pitch = 0.0
        self.rates = np.zeros(3)
        """Body rates (roll, pitch, yaw) rad/s, as the last step changed the attitude."""
        self.load_factor_g = 0.0
        self.max_load_factor_seen_g = 0.0
        self.energy_used_s = 0.0
        self.aero: aero.AeroState | None = None
        """A fixed-wing flown by its forces (in the companion's mode), else None."""
        self.aero_accel_m_s2 = 0.0
        """Acceleration along the flight path over the last step flown by its forces."""
        self.thrust_fraction = 1.0
        """Of the engine's thrust, what is left (a fault hook: 0 is an engine failure)."""

    @property
    def speed_m_s(self) -> float:
        return float(np.linalg.norm(self.vel))

    def _ground_speed(self) -> float:
        return math.hypot(self.vel[0], self.vel[1])

    def step_velocity(self, dt: float, target_m_s: ArrayLike, yaw_rad: float | None = None) -> None:
        """Chase a velocity target (NED m/s) for one step of ``dt`` s; ``yaw_rad`` is a
        multirotor's heading target (a fixed-wing points where it flies)."""
        self.aero = None
        target = np.asarray(target_m_s, dtype=float)
        if self.on_ground:
            if target[2] >= -0.05:  # nothing asks it up: it stays where it sits
                self._sit(dt, yaw_rad)
                return
            self.on_ground = False
        if self.airframe.frame is Frame.FIXED_WING:
            target = self._as_fixed_wing_flies(target)
        new_v, accel = track(self.vel, target, dt, self.airframe.time_constant_s, self.limits)
        self._move(dt, new_v, accel, yaw_rad)

    def step_attitude(self, dt: float, att: AttitudeTarget) -> None:
        """Fly a multirotor's attitude target for one step of ``dt`` s: the acceleration that
        attitude and thrust give, as far as the airframe allows. (A fixed-wing's attitude is
        its autopilot's business: :meth:`step_aero`.)"""
        self.aero = None
        demand = self._multirotor_attitude_demand(att)
        if self.on_ground and demand[2] >= 0.0:  # not enough thrust to lift off
            self._sit(dt, att.yaw_rad)
            return
        self.on_ground = False
        new_v, accel = accelerate(self.vel, demand, dt, self.limits)
        self._move(dt, new_v, accel, att.yaw_rad)

    @property
    def airspeed_m_s(self) -> float:
        """Airspeed, m/s (no wind: the speed through the air is the speed over the ground)."""
        return self.aero.airspeed_m_s if self.aero is not None else self.speed_m_s

    def aero_state(self) -> aero.AeroState:
        """The fixed-wing's state as its forces see it: trimmed from the present flight the
        first time the forces take over from the autopilot's own velocity loop."""
        if self.aero is None:
            self.aero = aero.trimmed(self.pos, self.vel, self.roll, self.airframe.aero)
            self.aero_accel_m_s2 = 0.0
        return self.aero

    def step_aero(self, dt: float, controls: aero.AeroControls) -> None:
        """Fly one step of ``dt`` s of a fixed-wing under attitude, throttle and rudder demands:
        the forces decide what it does (:mod:`sitl_mock.aero`)."""
        before = self.aero_state()
        after = aero.step(before, controls, dt, self.airframe.aero, self.thrust_fraction)
        self.aero = after
        self.aero_accel_m_s2 = (after.airspeed_m_s - before.airspeed_m_s) / dt
        new_v = after.velocity_m_s
        accel = (new_v - self.vel) / dt
        self.load_factor_g = load_factor_g(accel, self.vel)
        self.max_load_factor_seen_g = max(self.max_load_factor_seen_g, self.load_factor_g)
        self.accel = accel
        self.vel = new_v
        self.pos = after.position_m.copy()
        self.energy_used_s += dt
        rates = np.array([after.bank_rad - self.roll, after.pitch_rad - self.pitch, 0.0])
        heading = after.heading_rad(self.airframe.aero)
        rates[2] = (heading - self.yaw + math.pi) % (2 * math.pi) - math.pi
        self.roll, self.pitch = after.bank_rad, after.pitch_rad
        self.yaw = (heading + math.pi) % (2 * math.pi) - math.pi
        self.rates = rates / dt

    def _multirotor_attitude_demand(self, att: AttitudeTarget) -> NDArray[np.float64]:
        # Tilting points the thrust: pitching nose-down accelerates forward, rolling right
        # accelerates right, and thrust above the hover value (0.5) climbs.
        forward = -G * math.tan(att.pitch_rad)
        right = G * math.tan(att.roll_rad)
        c, s = math.cos(att.yaw_rad), math.sin(att.yaw_rad)
        return np.array(
            [forward * c - right * s, forward * s + right * c, -2.0 * G * (att.thrust - 0.5)]
        )

    def _as_fixed_wing_flies(self, target: NDArray) -> NDArray[np.float64]:
        # A fixed-wing holds a course at an airspeed within its band: a target slower than its
        # minimum speed (a hover, say) becomes flight along that course, or along the present
        # one when the target has none, at the minimum speed, keeping the target's climb.
        lim = self.airframe.limits
        out = target.copy()
        horizontal = math.hypot(out[0], out[1])
        if horizontal < 1e-3:
            course = math.atan2(self.vel[1], self.vel[0])
            out[0], out[1] = math.cos(course), math.sin(course)
            horizontal = 1.0
        speed = float(np.linalg.norm(out))
        if speed < lim.min_speed_m_s:
            wanted_h = math.sqrt(max(lim.min_speed_m_s**2 - out[2] ** 2, 0.0))
            out[:2] *= wanted_h / horizontal
        return out

    def _sit(self, dt: float, yaw_rad: float | None) -> None:
        self.vel[:] = 0.0
        self.accel[:] = 0.0
        self.load_factor_g = 0.0
        self._orient(dt, yaw_rad)

    def _move(self, dt: float, new_v: NDArray, accel: NDArray, yaw_rad: float | None) -> None:
        self.load_factor_g = load_factor_g(accel, self.vel)
        self.max_load_factor_seen_g = max(self.max_load_factor_seen_g, self.load_factor_g)
        self.accel = accel
        self.vel = new_v
        self.pos = self.pos + new_v * dt
        if self.airframe.frame is Frame.MULTIROTOR and self.pos[2] >= 0.0 and new_v[2] >= 0.0:
            # Home altitude is the ground: a multirotor coming down onto it lands.
            self.pos[2] = 0.0
            self.vel[:] = 0.0
            self.on_ground = True
        self.energy_used_s += dt
        self._orient(dt, yaw_rad)

    def _orient(self, dt: float, yaw_rad: float | None) -> None:
        # The attitude that flies the present acceleration: a multirotor leans into it, a
        # fixed-wing banks into its turn and pitches to its flight path.
        before = np.array([self.roll, self.pitch, self.yaw])
        if self.airframe.frame is Frame.FIXED_WING or yaw_rad is None:
            if self._ground_speed() > 0.5:
                self.yaw = math.atan2(self.vel[1], self.vel[0])
        else:
            self.yaw = yaw_rad
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        a_forward = c * self.accel[0] + s * self.accel[1]
        a_right = -s * self.accel[0] + c * self.accel[1]
        self.roll = math.atan2(a_right, G)
        if self.airframe.frame is Frame.FIXED_WING:
            self.pitch = math.atan2(-self.vel[2], max(self._ground_speed(), 1e-3))
        else:
            self.pitch = -math.atan2(a_forward, G)
        change = np.array([self.roll, self.pitch, self.yaw]) - before
        change[2] = (change[2] + math.pi) % (2 * math.pi) - math.pi
        self.rates = change / dt if dt > 0 else np.zeros(3)
