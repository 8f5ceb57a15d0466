"""The mock's vehicle: a point mass in the local NED frame, within its airframe's limits.

A multirotor tracks a velocity target with a first-order response, clamped by the load factor,
tangential acceleration, speed and climb/descent limits (``guidance.limits``), and can hover. A
fixed-wing cannot: its speed stays at or above its minimum airspeed, and it turns only by
banking, the turn acceleration g tan(bank) held within both the bank limit and the load factor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from guidance.frames import G_M_S2
from guidance.limits import VehicleLimits, limit_acceleration, limit_velocity, track_velocity
from sitl_mock.modes import Frame


@dataclass(frozen=True)
class Airframe:
    """The mock airframe's parameters."""

    frame: Frame = Frame.MULTIROTOR
    limits: VehicleLimits = field(default_factory=VehicleLimits)
    time_constant_s: float = 0.3
    """First-order velocity response."""
    max_bank_rad: float = math.radians(35.0)
    """Fixed-wing bank limit."""
    cruise_speed_m_s: float = 15.0
    """Fixed-wing cruise airspeed (no wind: airspeed = ground speed)."""
    battery_capacity_s: float = 1800.0
    """Endurance at hover/cruise, s: sets the reported battery state."""

    def effective_limits(self) -> VehicleLimits:
        """The limits the physics applies: for a fixed-wing the bank limit caps the load factor."""
        if self.frame is Frame.MULTIROTOR:
            return self.limits
        bank_g = math.tan(self.max_bank_rad)
        return replace(self.limits, max_load_factor_g=min(self.limits.max_load_factor_g, bank_g))


@dataclass(frozen=True)
class AttitudeTarget:
    """A SET_ATTITUDE_TARGET in SI: roll/pitch/yaw (rad, NED), thrust 0..1."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust: float


class Vehicle:
    """Point-mass state and its integration. NED m, m/s, m/s^2."""

    def __init__(self, airframe: Airframe, position_m, velocity_m_s, on_ground: bool) -> None:
        self.airframe = airframe
        self.limits = airframe.effective_limits()
        self.pos = np.asarray(position_m, dtype=float).copy()
        self.vel = np.asarray(velocity_m_s, dtype=float).copy()
        self.accel = np.zeros(3)
        self.on_ground = on_ground
        speed_h = math.hypot(self.vel[0], self.vel[1])
        self.yaw = math.atan2(self.vel[1], self.vel[0]) if speed_h > 0.1 else 0.0
        self.roll = 0.0
        self.pitch = 0.0
        self.rates = np.zeros(3)
        self.max_load_factor_seen_g = 0.0
        self.load_factor_g = 0.0
        self.energy_used_s = 0.0

    @property
    def speed_m_s(self) -> float:
        return float(np.linalg.norm(self.vel))

    def step_velocity(self, dt: float, target_m_s: NDArray, yaw_rad: float | None = None) -> None:
        """Track a velocity target for one step; ``yaw_rad`` a multirotor yaw target."""
        target = np.asarray(target_m_s, dtype=float)
        if self.on_ground:
            if target[2] >= -0.05:  # nothing lifts it off: it stays put
                self.vel[:] = 0.0
                self.accel[:] = 0.0
                self._attitude(dt, yaw_rad)
                return
            self.on_ground = False
        if self.airframe.frame is Frame.FIXED_WING:
            target = self._fixed_wing_target(target)
        new_v, accel, _ = track_velocity(
            self.vel, target, dt, self.limits, self.airframe.time_constant_s
        )
        self._advance(dt, new_v, accel, yaw_rad)

    def step_attitude(self, dt: float, att: AttitudeTarget) -> None:
        """Fly an attitude target for one step (the accelerations it implies, within limits)."""
        if self.airframe.frame is Frame.FIXED_WING:
            course = math.atan2(self.vel[1], self.vel[0])
            bank = max(-self.airframe.max_bank_rad, min(self.airframe.max_bank_rad, att.roll_rad))
            # Coordinated turn: g tan(bank) toward the lower wing (positive roll: right turn).
            lateral = G_M_S2 * math.tan(bank) * np.array([-math.sin(course), math.cos(course), 0])
            lo, hi = self.airframe.limits.min_speed_m_s, self.airframe.limits.max_speed_m_s
            speed_cmd = lo + max(0.0, min(1.0, att.thrust)) * (hi - lo)
            climb = speed_cmd * math.sin(att.pitch_rad)
            tau = self.airframe.time_constant_s
            along = (speed_cmd - self.speed_m_s) / tau
            vz_acc = (-climb - self.vel[2]) / tau
            horiz = np.array([math.cos(course), math.sin(course), 0.0])
            want = lateral + along * horiz + np.array([0.0, 0.0, vz_acc])
        else:
            # A multirotor's tilt points its thrust: hover thrust 0.5 holds altitude.
            c, s = math.cos(att.yaw_rad), math.sin(att.yaw_rad)
            fwd = -G_M_S2 * math.tan(att.pitch_rad)
            right = G_M_S2 * math.tan(att.roll_rad)
            want = np.array(
                [c * fwd - s * right, s * fwd + c * right, -(att.thrust - 0.5) * 2.0 * G_M_S2]
            )
            if self.on_ground and want[2] >= 0.0:
                self._attitude(dt, att.yaw_rad)
                return
            self.on_ground = False
        accel = limit_acceleration(want, self.vel, self.limits)
        new_v = limit_velocity(self.vel + accel * dt, self.limits)
        self._advance(dt, new_v, (new_v - self.vel) / dt, att.yaw_rad)

    def _fixed_wing_target(self, target: NDArray) -> NDArray:
        # A fixed-wing flies its course at an airspeed inside its band: a target slower than the
        # minimum (a hover) becomes a straight line at the minimum speed.
        out = target.copy()
        h = math.hypot(out[0], out[1])
        lo = self.airframe.limits.min_speed_m_s
        if h < 1e-3:
            course = math.atan2(self.vel[1], self.vel[0])
            out[0], out[1] = math.cos(course), math.sin(course)
            h = 1.0
        speed = max(lo, min(float(np.linalg.norm(out)), self.airframe.limits.max_speed_m_s))
        if float(np.linalg.norm(out)) < speed:
            scale = math.sqrt(max(speed**2 - out[2] ** 2, 0.0)) / h
            out[0] *= scale
            out[1] *= scale
        return out

    def _advance(self, dt: float, new_v: NDArray, accel: NDArray, yaw_rad: float | None) -> None:
        speed = float(np.linalg.norm(self.vel))
        if speed > 1e-3:
            vhat = self.vel / speed
            normal = accel - float(accel @ vhat) * vhat
            n_g = float(np.linalg.norm(normal)) / G_M_S2
        else:
            n_g = float(np.linalg.norm(accel)) / G_M_S2
        self.load_factor_g = n_g
        self.max_load_factor_seen_g = max(self.max_load_factor_seen_g, n_g)
        self.accel = accel
        self.vel = new_v
        self.pos = self.pos + new_v * dt
        if self.pos[2] >= 0.0 and new_v[2] >= 0.0 and self.airframe.frame is Frame.MULTIROTOR:
            self.pos[2] = 0.0  # the ground (home altitude) stops it
            self.vel[:] = 0.0
            self.on_ground = True
        self.energy_used_s += dt
        self._attitude(dt, yaw_rad)

    def _attitude(self, dt: float, yaw_rad: float | None) -> None:
        old = np.array([self.roll, self.pitch, self.yaw])
        speed_h = math.hypot(self.vel[0], self.vel[1])
        if self.airframe.frame is Frame.FIXED_WING or yaw_rad is None:
            if speed_h > 0.5:
                self.yaw = math.atan2(self.vel[1], self.vel[0])
        else:
            self.yaw = yaw_rad
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        a_fwd = c * self.accel[0] + s * self.accel[1]
        a_right = -s * self.accel[0] + c * self.accel[1]
        self.roll = math.atan2(a_right, G_M_S2)
        if self.airframe.frame is Frame.FIXED_WING:
            self.pitch = math.atan2(-self.vel[2], max(speed_h, 1e-3))
        else:
            self.pitch = -math.atan2(a_fwd, G_M_S2)
        d = np.array([self.roll, self.pitch, self.yaw]) - old
        d[2] = (d[2] + math.pi) % (2 * math.pi) - math.pi
        self.rates = d / dt if dt > 0 else np.zeros(3)
