"""Flavour adapters: how PX4 and ArduPilot are taken over, commanded and handed back.

* PX4: setpoints must stream before OFFBOARD is asked for (DO_SET_MODE with the custom main
  mode 6); hand-back restores the previous mode by its main/sub mode (MISSION: 4/4).
* ArduPilot: GUIDED (Copter 4, Plane 15) is asked for, then setpoints follow; hand-back
  restores the previous mode number (AUTO resumes the mission at its current item).
* Multirotors get velocity setpoints (SET_POSITION_TARGET_LOCAL_NED); fixed-wings get attitude
  setpoints (SET_ATTITUDE_TARGET): a bank angle for the turn the velocity command needs, held
  within the bank and load-factor limits, pitch for the climb, thrust for the speed.

Mode numbers come from pymavlink's tables. The adapters build message objects; the link packs
and signs them.

The autopilots differ in how they end a companion's control by themselves, which is how the
avoider tells their failsafe from a pilot (``failsafe_gap_s``): PX4 leaves OFFBOARD for its
COM_OBL_RC_ACT mode once no setpoint has arrived for COM_OF_LOSS_T (1 s by default; read from
the vehicle at connection); ArduPilot's GUIDED stops obeying a velocity or attitude target
after GUID_TIMEOUT but keeps the mode, so every change out of GUIDED is someone else's.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.autopilot_limits import MULTIROTOR_PARAMS
from guidance.frames import G_M_S2
from guidance.limits import VehicleLimits

# Velocity only, yaw ignored, yaw rate ignored (POSITION_TARGET_TYPEMASK).
VELOCITY_TYPE_MASK = 0b0000_1101_1100_0111
# Body rates ignored: attitude and thrust used.
ATTITUDE_TYPE_MASK = 0b0000_0111


PX4_OFFBOARD_LOSS_DEFAULT_S = 1.0
"""PX4's COM_OF_LOSS_T default, used until the vehicle's own value is read."""


@dataclass
class Adapter:
    flavour: str
    """px4 or ardupilot."""
    fixed_wing: bool
    params: dict[str, float] = field(default_factory=dict)
    """Parameters read from the vehicle (PARAM_VALUE), by name."""

    @property
    def failsafe_gap_s(self) -> float | None:
        """Seconds without setpoints after which the autopilot leaves the companion's mode by
        itself; None if it never does."""
        if self.flavour != "px4":
            return None
        return self.params.get("COM_OF_LOSS_T", PX4_OFFBOARD_LOSS_DEFAULT_S)

    @property
    def params_wanted(self) -> tuple[str, ...]:
        """The parameters the companion reads at connection: the failsafe's, the mission's
        speed, and the limits the autopilot applies to the companion's commands."""
        limits = () if self.fixed_wing else MULTIROTOR_PARAMS.get(self.flavour, ())
        if self.flavour == "px4":
            return ("COM_OF_LOSS_T", "MPC_XY_CRUISE", *limits)
        return ("GUID_TIMEOUT", *dict.fromkeys(("WPNAV_SPEED", *limits)))

    def decode_param(self, value: float, param_type: int) -> float:
        """A PARAM_VALUE's value as a number: PX4 sends integer parameters bytewise (the int's
        bits in the float field), ArduPilot casts them."""
        ints = (
            mav.MAV_PARAM_TYPE_INT8,
            mav.MAV_PARAM_TYPE_INT16,
            mav.MAV_PARAM_TYPE_INT32,
            mav.MAV_PARAM_TYPE_UINT8,
            mav.MAV_PARAM_TYPE_UINT16,
            mav.MAV_PARAM_TYPE_UINT32,
        )
        if self.flavour == "px4" and param_type in ints:
            return float(struct.unpack("<i", struct.pack("<f", value))[0])
        return float(value)

    @property
    def mission_mode(self) -> str:
        """The mode that flies the mission."""
        return "MISSION" if self.flavour == "px4" else "AUTO"

    @property
    def mission_speed_m_s(self) -> float | None:
        """The speed the mission flies its legs at, as the vehicle said (None: not known)."""
        if self.fixed_wing:
            return None  # an airspeed (set by the fixed-wing interface), not a ground speed
        if self.flavour == "px4":
            return self.params.get("MPC_XY_CRUISE")
        cm_s = self.params.get("WPNAV_SPEED")
        return None if cm_s is None else cm_s / 100.0

    @property
    def companion_mode(self) -> str:
        return "OFFBOARD" if self.flavour == "px4" else "GUIDED"

    @property
    def prestream_s(self) -> float:
        """Vehicle seconds of setpoints before the mode is asked for (PX4 needs a stream)."""
        return 0.3 if self.flavour == "px4" else 0.0

    def is_companion_mode(self, mode: str) -> bool:
        return mode == self.companion_mode

    def mode_params(self, mode: str) -> tuple[float, float, float] | None:
        """DO_SET_MODE parameters 1-3 for a mode name, or None if the flavour has no such mode."""
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.flavour == "px4":
            entry = mavutil.px4_map.get(mode)
            if entry is None:
                return None
            return float(base), float(entry[1]), float(entry[2])
        table = mavutil.mode_mapping_apm if self.fixed_wing else mavutil.mode_mapping_acm
        number = next((n for n, name in table.items() if name == mode), None)
        return None if number is None else (float(base), float(number), 0.0)

    def set_mode(self, target_system: int, mode: str):
        """COMMAND_LONG DO_SET_MODE for ``mode`` (None if unknown)."""
        p = self.mode_params(mode)
        if p is None:
            return None
        return mav.MAVLink_command_long_message(
            target_system, mav.MAV_COMP_ID_AUTOPILOT1, mav.MAV_CMD_DO_SET_MODE, 0, *p, 0, 0, 0, 0
        )

    def setpoint(
        self,
        target_system: int,
        time_boot_ms: int,
        velocity_m_s: NDArray,
        own_velocity_m_s: NDArray,
        limits: VehicleLimits,
        max_bank_rad: float,
        time_constant_s: float,
    ):
        """The setpoint message realising a velocity command (NED m/s)."""
        v = np.asarray(velocity_m_s, dtype=float)
        if not np.all(np.isfinite(v)):
            raise ValueError(f"setpoint {v.tolist()} is not finite")
        if self.fixed_wing:
            roll, pitch, yaw, thrust = velocity_to_attitude(
                v, own_velocity_m_s, limits, max_bank_rad, time_constant_s
            )
            return mav.MAVLink_set_attitude_target_message(
                time_boot_ms,
                target_system,
                mav.MAV_COMP_ID_AUTOPILOT1,
                ATTITUDE_TYPE_MASK,
                euler_to_quaternion(roll, pitch, yaw),
                0.0,
                0.0,
                0.0,
                thrust,
            )
        return mav.MAVLink_set_position_target_local_ned_message(
            time_boot_ms,
            target_system,
            mav.MAV_COMP_ID_AUTOPILOT1,
            mav.MAV_FRAME_LOCAL_NED,
            VELOCITY_TYPE_MASK,
            0.0,
            0.0,
            0.0,
            float(v[0]),
            float(v[1]),
            float(v[2]),
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        )


def velocity_to_attitude(
    cmd_m_s: NDArray,
    vel_m_s: NDArray,
    limits: VehicleLimits,
    max_bank_rad: float,
    time_constant_s: float,
) -> tuple[float, float, float, float]:
    """Attitude (roll, pitch, yaw rad; thrust 0..1) for a fixed-wing to fly a velocity command.

    The turn needed is the command's horizontal change normal to the current track, over the
    response time; its acceleration is held to the bank limit and the load factor, and the bank
    is that of a coordinated turn, atan(a / g). Pitch is the commanded flight-path angle; thrust
    maps the commanded speed onto the speed band.
    """
    v = np.asarray(vel_m_s, dtype=float)
    c = np.asarray(cmd_m_s, dtype=float)
    course = math.atan2(v[1], v[0])
    normal = np.array([-math.sin(course), math.cos(course)])
    a_lat = float((c[:2] - v[:2]) @ normal) / max(time_constant_s, 1e-3)
    a_cap = min(G_M_S2 * math.tan(max_bank_rad), limits.max_normal_accel_m_s2)
    a_lat = max(-a_cap, min(a_cap, a_lat))
    roll = math.atan2(a_lat, G_M_S2)
    speed = float(np.linalg.norm(c))
    horiz = math.hypot(c[0], c[1])
    pitch = math.atan2(-c[2], max(horiz, 1e-3))
    lo, hi = limits.min_speed_m_s, limits.max_speed_m_s
    thrust = 0.5 if not math.isfinite(hi) else (speed - lo) / max(hi - lo, 1e-6)
    return roll, pitch, course, max(0.0, min(1.0, thrust))


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
    """[w, x, y, z] of a ZYX (yaw, pitch, roll) rotation."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
