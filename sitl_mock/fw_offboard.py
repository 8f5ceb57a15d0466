"""A fixed-wing in the companion's mode, read the autopilot's way, per flavour.

ArduPlane GUIDED (``ArduPlaneGuided``; the reading of ArduPlane 4.5/4.6 in docs/fixed-wing.md):

* Entering GUIDED sets the target to where the aircraft is (position and altitude) and clears
  everything below; with nothing else, it circles the target at WP_LOITER_RAD, TECS holding
  the target altitude at AIRSPEED_CRUISE.
* SET_ATTITUDE_TARGET: the inverted-mask rule (``attitude_axes``), each axis forced for 3 s
  from its last message and then back to the autopilot: roll is the bank (ROLL_LIMIT_DEG, then
  stall prevention), pitch is a **body pitch** flown as pitch + PTCH_TRIM_DEG within the pitch
  limits, yaw is a **rudder** deflection (yaw deg / 45, saturating at full), thrust is the
  throttle (only if TRIM_THROTTLE > 1).
* MAV_CMD_GUIDED_CHANGE_HEADING / _SPEED / _ALTITUDE (COMMAND_INT only): a course or heading
  held by bank = GUIDED_P x the wrapped error within atan(p3 / g) and ROLL_LIMIT_DEG; a TECS
  airspeed ramped at p3 within AIRSPEED_MIN..MAX; a TECS altitude moved at p3 m/s. No
  timeout: they last until HEADING_TYPE_DEFAULT, DO_REPOSITION or a mode change.
* SET_POSITION_TARGET_GLOBAL_INT moves the target altitude only; LOCAL_NED only in
  LOCAL_OFFSET_NED, only z. Everything else in them is ignored.

PX4 fixed-wing OFFBOARD (``Px4FixedWingOffboard``):

* SET_ATTITUDE_TARGET (the spec's mask): roll and pitch are body angles (roll within FW_R_LIM),
  thrust the throttle; yaw is not flown in the air (turns are coordinated); no speed or height
  hold.
* Position + velocity (all of vx, vy, vz finite): the line through the position along the
  velocity's direction, flown by a path follower within FW_R_LIM, with the curvature of the
  acceleration's part normal to the velocity (radius = |v|^2 / a_n, as PX4 computes it); TECS
  holds the position's altitude at FW_AIRSPD_TRIM. Position only: fly to it and circle it at
  NAV_LOITER_RAD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_mock.aero import AeroControls, AeroModel, AeroState, G
from sitl_mock.fw_loops import (
    Tecs,
    TecsLimits,
    bank_for_accel,
    course_to_bank,
    orbit_course,
    path_course,
    stall_prevention_bank_rad,
    wrap,
)
from sitl_mock.params import ParamStore
from sitl_mock.setpoints import Setpoint

FORCED_TIMEOUT_S = 3.0
"""ArduPlane 4.5/4.6: a forced attitude axis lasts this long after its last message."""
RUDDER_FULL_DEG = 45.0
"""ArduPlane: a forced yaw of 4500 centidegrees is full rudder."""
COURSE_GAIN = 1.2
"""Bank (rad) per rad of course error when circling or converging on a path."""
PATH_LOOKAHEAD_S = 5.0
"""PX4's path follower converges on its line over about this many seconds of flight."""
MASK_ROLL_RATE, MASK_PITCH_RATE, MASK_YAW_RATE = 1, 2, 4
MASK_THROTTLE, MASK_ATTITUDE = 64, 128


def attitude_axes(type_mask: int) -> tuple[bool, bool, bool, bool]:
    """(roll, pitch, yaw, throttle) that ArduPlane takes from a SET_ATTITUDE_TARGET mask: it
    inverts the mask and takes an axis when the attitude bit or that axis' rate bit is then
    set, so a mask with ATTITUDE_IGNORE clear takes all three, yaw included."""
    inverted = (type_mask ^ 0xFF) & (MASK_ATTITUDE | 0b111)
    axes = tuple(bool(inverted & (MASK_ATTITUDE | bit)) for bit in (1, 2, 4))
    return (*axes, not type_mask & MASK_THROTTLE)


@dataclass
class _Forced:
    value: float
    t_s: float


@dataclass
class FixedWingOffboard:
    """What both flavours share: the airframe, the parameters, the TECS and the words."""

    params: ParamStore
    model: AeroModel
    home_alt_m: float
    tecs: Tecs = field(default_factory=Tecs)
    texts: list[tuple[int, str]] = field(default_factory=list)

    def _say(self, severity: int, text: str) -> None:
        self.texts.append((severity, text))

    def _tecs_limits(self, climb: str, sink: str, pmin: str, pmax: str, vmin: str) -> TecsLimits:
        p = self.params
        return TecsLimits(
            climb_max_m_s=p.get(climb),
            sink_max_m_s=p.get(sink),
            pitch_min_rad=math.radians(p.get(pmin)),
            pitch_max_rad=math.radians(p.get(pmax)),
            min_airspeed_m_s=p.get(vmin),
        )


@dataclass
class ArduPlaneGuided(FixedWingOffboard):
    """ArduPlane's GUIDED for a fixed-wing (see the module docstring)."""

    target_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    altitude_m: float = 0.0
    """TECS's altitude target now (m above home), moving toward ``altitude_goal_m``."""
    altitude_goal_m: float = 0.0
    altitude_rate_m_s: float = 0.0
    airspeed_m_s: float = 0.0
    airspeed_goal_m_s: float = 0.0
    airspeed_ramp_m_s2: float = 0.0
    heading: tuple[float, float] | None = None
    """(target course rad, lateral acceleration limit m/s^2) of a CHANGE_HEADING."""
    forced: dict[str, _Forced] = field(default_factory=dict)

    def enter(self, position_m: NDArray) -> None:
        """GUIDED entered (or left): target here, every forced axis and slew cleared."""
        self.target_m = np.array(position_m, dtype=float)
        self.altitude_m = self.altitude_goal_m = -float(position_m[2])
        self.altitude_rate_m_s = 0.0
        self.airspeed_m_s = self.airspeed_goal_m_s = self.params.get("AIRSPEED_CRUISE")
        self.airspeed_ramp_m_s2 = 0.0
        self.heading = None
        self.forced.clear()
        self.tecs.reset()

    def offer(self, sp: Setpoint, position_m: NDArray) -> bool:
        """A setpoint in GUIDED; False when ArduPlane would ignore all of it."""
        if sp.attitude is not None:
            a = sp.attitude
            roll, pitch, yaw, throttle = attitude_axes(a.type_mask)
            for axis, used, value in (
                ("roll", roll, a.roll_rad),
                ("pitch", pitch, a.pitch_rad),
                ("yaw", yaw, a.yaw_rad),
                ("throttle", throttle, a.thrust),
            ):
                if used:
                    self.forced[axis] = _Forced(float(value), sp.time_s)
            return roll or pitch or yaw or throttle
        if sp.position_m is None:
            return False
        if sp.frame in (
            mav.MAV_FRAME_GLOBAL,
            mav.MAV_FRAME_GLOBAL_INT,
            mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        ):
            self._altitude_goal(-float(sp.position_m[2]), 0.0)
            return True
        if sp.frame == mav.MAV_FRAME_LOCAL_OFFSET_NED:
            offset = float(sp.position_m[2] - position_m[2])
            self._altitude_goal(self.altitude_goal_m - offset, 0.0)
            return True
        return False

    def _altitude_goal(self, altitude_m: float, rate_m_s: float) -> None:
        self.altitude_goal_m = altitude_m
        self.altitude_rate_m_s = rate_m_s
        if rate_m_s <= 0.0:
            self.altitude_m = altitude_m

    def command(self, command: int, p: tuple[float, ...], frame: int | None) -> int | None:
        """CHANGE_HEADING / _SPEED / _ALTITUDE in GUIDED: the MAV_RESULT, or None if the
        command is not one of these. COMMAND_LONG (``frame`` None) is not taken."""
        if command not in (
            mav.MAV_CMD_GUIDED_CHANGE_HEADING,
            mav.MAV_CMD_GUIDED_CHANGE_SPEED,
            mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE,
        ):
            return None
        if frame is None:
            return mav.MAV_RESULT_UNSUPPORTED
        if command == mav.MAV_CMD_GUIDED_CHANGE_HEADING:
            kind = int(p[0]) if math.isfinite(p[0]) else -1
            if kind == mav.HEADING_TYPE_DEFAULT:
                self.heading = None
                return mav.MAV_RESULT_ACCEPTED
            if kind not in (mav.HEADING_TYPE_COURSE_OVER_GROUND, mav.HEADING_TYPE_HEADING):
                return mav.MAV_RESULT_DENIED
            if not (math.isfinite(p[1]) and 0.0 <= p[1] < 360.0):
                return mav.MAV_RESULT_DENIED
            limit = max(p[2], 0.05) if math.isfinite(p[2]) else 0.05
            self.heading = (math.radians(p[1]), limit)
            return mav.MAV_RESULT_ACCEPTED
        if command == mav.MAV_CMD_GUIDED_CHANGE_SPEED:
            if int(p[0]) != mav.SPEED_TYPE_AIRSPEED:
                return mav.MAV_RESULT_DENIED
            lo, hi = self.params.get("AIRSPEED_MIN"), self.params.get("AIRSPEED_MAX")
            if not (math.isfinite(p[1]) and lo <= p[1] <= hi):
                return mav.MAV_RESULT_FAILED
            self.airspeed_goal_m_s = float(p[1])
            self.airspeed_ramp_m_s2 = max(float(p[2]), 0.0) if math.isfinite(p[2]) else 0.0
            if self.airspeed_ramp_m_s2 == 0.0:
                self.airspeed_m_s = self.airspeed_goal_m_s
            return mav.MAV_RESULT_ACCEPTED
        z = p[6]
        if not math.isfinite(z) or z in (0.0, -1.0):
            return mav.MAV_RESULT_DENIED
        if frame in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT):
            altitude = z - self.home_alt_m
        elif frame in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            altitude = z
        else:
            return mav.MAV_RESULT_DENIED
        rate = float(p[2]) if math.isfinite(p[2]) and p[2] > 0 else 0.0
        self._altitude_goal(altitude, rate)
        return mav.MAV_RESULT_ACCEPTED

    def reposition(self, target_m: NDArray) -> None:
        """DO_REPOSITION in GUIDED: a new target to circle; it ends a CHANGE_HEADING."""
        self.target_m = np.array(target_m, dtype=float)
        self.heading = None
        self._altitude_goal(-float(target_m[2]), 0.0)

    def _fresh(self, axis: str, t_s: float) -> float | None:
        f = self.forced.get(axis)
        return f.value if f is not None and t_s - f.t_s < FORCED_TIMEOUT_S else None

    def controls(
        self, s: AeroState, climb_m_s: float, accel_m_s2: float, t_s: float, dt: float
    ) -> AeroControls:
        """The demands of one step of ``dt`` s at vehicle time ``t_s``."""
        p = self.params
        self._slew(dt)
        roll_limit = math.radians(p.get("ROLL_LIMIT_DEG"))
        forced_roll = self._fresh("roll", t_s)
        if forced_roll is not None:
            bank = max(-roll_limit, min(roll_limit, forced_roll))
        elif self.heading is not None:
            course, accel_limit = self.heading
            limit = min(math.atan(accel_limit / G), roll_limit)
            gain = math.radians(p.get("GUIDED_P") / 100.0)  # centideg per rad -> rad per rad
            bank = course_to_bank(course - s.course_rad, gain, limit)
        else:
            wanted = orbit_course(s.position_m, self.target_m, p.get("WP_LOITER_RAD"))
            bank = course_to_bank(wanted - s.course_rad, COURSE_GAIN, roll_limit)
        if p.get("STALL_PREVENTION") >= 1:
            cap = stall_prevention_bank_rad(s.airspeed_m_s, p.get("AIRSPEED_MIN"))
            bank = max(-cap, min(cap, bank))
        limits = self._tecs_limits(
            "TECS_CLMB_MAX", "TECS_SINK_MAX", "PTCH_LIM_MIN_DEG", "PTCH_LIM_MAX_DEG", "AIRSPEED_MIN"
        )
        pitch_tecs, throttle_tecs = self.tecs.step(
            s, climb_m_s, accel_m_s2, self.altitude_m, self.airspeed_m_s, limits, self.model, dt
        )
        pitch, throttle = pitch_tecs, throttle_tecs
        forced_pitch = self._fresh("pitch", t_s)
        if forced_pitch is not None:
            pitch = forced_pitch + math.radians(p.get("PTCH_TRIM_DEG"))
            pitch = max(limits.pitch_min_rad, min(limits.pitch_max_rad, pitch))
        forced_throttle = self._fresh("throttle", t_s)
        if forced_throttle is not None and p.get("TRIM_THROTTLE") > 1:
            throttle = forced_throttle
        rudder = 0.0
        forced_yaw = self._fresh("yaw", t_s)
        if forced_yaw is not None:
            rudder = max(-1.0, min(1.0, math.degrees(wrap(forced_yaw)) / RUDDER_FULL_DEG))
        return AeroControls(bank, pitch, throttle, rudder)

    def _slew(self, dt: float) -> None:
        if self.altitude_rate_m_s > 0.0:
            step = self.altitude_rate_m_s * dt
            gap = self.altitude_goal_m - self.altitude_m
            self.altitude_m += max(-step, min(step, gap))
        if self.airspeed_ramp_m_s2 > 0.0:
            step = self.airspeed_ramp_m_s2 * dt
            gap = self.airspeed_goal_m_s - self.airspeed_m_s
            self.airspeed_m_s += max(-step, min(step, gap))


@dataclass
class Px4FixedWingOffboard(FixedWingOffboard):
    """PX4's fixed-wing OFFBOARD (see the module docstring)."""

    setpoint: Setpoint | None = None

    def enter(self, position_m: NDArray) -> None:
        """OFFBOARD entered (or left): the controllers start afresh on the next setpoint."""
        self.tecs.reset()

    def offer(self, sp: Setpoint, position_m: NDArray) -> bool:
        """A setpoint; False when PX4 would fly nothing of it."""
        if sp.attitude is not None and sp.attitude.type_mask & MASK_ATTITUDE:
            return False  # the body-rate branch: not flown here
        if sp.attitude is None and sp.position_m is None:
            return False
        self.setpoint = sp
        return True

    def controls(
        self, s: AeroState, climb_m_s: float, accel_m_s2: float, t_s: float, dt: float
    ) -> AeroControls:
        """The demands of one step of ``dt`` s."""
        p = self.params
        roll_limit = math.radians(p.get("FW_R_LIM"))
        sp = self.setpoint
        if sp is not None and sp.attitude is not None:
            a = sp.attitude
            bank = max(-roll_limit, min(roll_limit, a.roll_rad))
            return AeroControls(bank, a.pitch_rad, a.thrust, 0.0)
        limits = self._tecs_limits(
            "FW_T_CLMB_MAX", "FW_T_SINK_MAX", "FW_P_LIM_MIN", "FW_P_LIM_MAX", "FW_AIRSPD_MIN"
        )
        if sp is None or sp.position_m is None:
            height, bank = -float(s.position_m[2]), 0.0
        else:
            height, bank = -float(sp.position_m[2]), self._lateral(s, sp, roll_limit)
        pitch, throttle = self.tecs.step(
            s, climb_m_s, accel_m_s2, height, p.get("FW_AIRSPD_TRIM"), limits, self.model, dt
        )
        return AeroControls(bank, pitch, throttle, 0.0)

    def _lateral(self, s: AeroState, sp: Setpoint, roll_limit: float) -> float:
        v = s.airspeed_m_s * math.cos(s.gamma_rad)
        vel = sp.velocity_m_s
        path = vel is not None and bool(np.all(np.isfinite(vel))) and math.hypot(*vel[:2]) > 1e-3
        if not path:
            wanted = orbit_course(s.position_m, sp.position_m, self.params.get("NAV_LOITER_RAD"))
            return course_to_bank(wanted - s.course_rad, COURSE_GAIN, roll_limit)
        bearing = math.atan2(vel[1], vel[0])
        wanted = path_course(s.position_m, sp.position_m, bearing, v * PATH_LOOKAHEAD_S)
        accel = COURSE_GAIN * G * wrap(wanted - s.course_rad)
        acc = sp.accel_m_s2
        if acc is not None and np.all(np.isfinite(acc)):
            unit = np.array([math.cos(bearing), math.sin(bearing)])
            normal = acc[:2] - float(acc[:2] @ unit) * unit
            if float(np.hypot(*normal)) > 1e-6:
                right = np.array([-unit[1], unit[0]])
                side = 1.0 if float(normal @ right) > 0 else -1.0
                radius = float(vel[0] ** 2 + vel[1] ** 2) / float(np.hypot(*normal))
                accel += side * v * v / radius  # the path's own curvature, flown ahead
        return max(-roll_limit, min(roll_limit, bank_for_accel(accel)))
