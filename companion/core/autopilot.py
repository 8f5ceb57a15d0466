"""Flavour adapters: how PX4 and ArduPilot are taken over, commanded and handed back.

* PX4: setpoints must stream before OFFBOARD is asked for (DO_SET_MODE with the custom main
  mode 6); hand-back restores the previous mode by its main/sub mode (MISSION: 4/4).
* ArduPilot: GUIDED (Copter 4, Plane 15) is asked for, then setpoints follow; hand-back
  restores the previous mode number (AUTO resumes the mission at its current item).
* Multirotors get velocity setpoints (SET_POSITION_TARGET_LOCAL_NED).
* Fixed-wings are given a turn and keep their autopilot's own speed and height control (TECS;
  docs/fixed-wing.md says why): ArduPlane GUIDED takes MAV_CMD_GUIDED_CHANGE_HEADING (a course
  over ground, with the lateral acceleration limit), _CHANGE_SPEED and _CHANGE_ALTITUDE as
  COMMAND_INT; PX4 OFFBOARD takes a path, SET_POSITION_TARGET_GLOBAL_INT with a position on
  it, its direction as the velocity, and the turn's acceleration normal to it.

Mode numbers come from pymavlink's tables. The adapters build message objects; the link packs
and signs them.

The autopilots differ in how they end a companion's control by themselves, which is how the
avoider tells their failsafe from a pilot (``failsafe_gap_s``): PX4 leaves OFFBOARD for its
COM_OBL_RC_ACT mode once no setpoint has arrived for COM_OF_LOSS_T (1 s by default; read from
the vehicle at connection); ArduPilot's GUIDED stops obeying a velocity or attitude target
after GUID_TIMEOUT but keeps the mode, so every change out of GUIDED is someone else's.
ArduPlane's CHANGE_HEADING has no timeout at all: the service ends it itself
(``release_heading``) when it stops commanding.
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

# Velocity only, yaw ignored, yaw rate ignored (POSITION_TARGET_TYPEMASK).
VELOCITY_TYPE_MASK = 0b0000_1101_1100_0111
# A fixed-wing path: position, velocity and acceleration used, yaw and yaw rate ignored ...
PATH_TYPE_MASK = 0b0000_1100_0000_0000
# ... or, flying straight, the acceleration ignored too (a zero one has no curvature).
LINE_TYPE_MASK = 0b0000_1101_1100_0000


PX4_OFFBOARD_LOSS_DEFAULT_S = 1.0
"""PX4's COM_OF_LOSS_T default, used until the vehicle's own value is read."""


KNOWN_MODES = frozenset(
    set(mavutil.px4_map)
    | set(mavutil.mode_mapping_acm.values())
    | set(mavutil.mode_mapping_apm.values())
)
"""Every mode name PX4, ArduCopter and ArduPlane report (as pymavlink names them)."""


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
        speed, the limits the autopilot applies to the companion's commands and, for
        ArduPlane, its GUIDED turn gain and airspeed and bank limits."""
        if self.fixed_wing:
            if self.flavour == "px4":
                return ("COM_OF_LOSS_T",)
            return ("GUIDED_P", "AIRSPEED_MIN", "AIRSPEED_MAX", "ROLL_LIMIT_DEG")
        limits = MULTIROTOR_PARAMS.get(self.flavour, ())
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
            return self.param("MPC_XY_CRUISE")
        cm_s = self.param("WPNAV_SPEED")
        return None if cm_s is None else cm_s / 100.0

    @property
    def commands_turns(self) -> bool:
        """Whether this autopilot is given turns as commands (ArduPlane's CHANGE_HEADING) that
        stand until replaced or ended, rather than a stream of setpoints."""
        return self.fixed_wing and self.flavour != "px4"

    def param(self, name: str) -> float | None:
        """A parameter read from the vehicle, or None."""
        value = self.params.get(name)
        return value if value is not None and math.isfinite(value) else None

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

    def setpoint(self, target_system: int, time_boot_ms: int, velocity_m_s: NDArray):
        """The multirotor's velocity setpoint (NED m/s)."""
        v = np.asarray(velocity_m_s, dtype=float)
        if not np.all(np.isfinite(v)):
            raise ValueError(f"setpoint {v.tolist()} is not finite")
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

    # ----- fixed-wings: ArduPlane GUIDED ---------------------------------------------------
    def _command_int(self, target_system: int, command: int, *p: float, frame: int = 0):
        p1, p2, p3, p4, z = (*p, 0.0, 0.0, 0.0, 0.0, 0.0)[:5]
        for value in (p1, p2, p3, p4, z):
            if not math.isfinite(value):
                raise ValueError(f"command {command} parameter {value} is not finite")
        return mav.MAVLink_command_int_message(
            target_system, mav.MAV_COMP_ID_AUTOPILOT1, frame, command, 0, 0, p1, p2, p3, p4, 0, 0, z
        )

    def change_heading(self, target_system: int, course_rad: float, lateral_limit_m_s2: float):
        """MAV_CMD_GUIDED_CHANGE_HEADING: hold a course over ground (rad), turning within a
        lateral acceleration (m/s^2)."""
        deg = math.degrees(course_rad) % 360.0
        return self._command_int(
            target_system,
            mav.MAV_CMD_GUIDED_CHANGE_HEADING,
            float(mav.HEADING_TYPE_COURSE_OVER_GROUND),
            0.0 if deg >= 360.0 else deg,
            lateral_limit_m_s2,
        )

    def release_heading(self, target_system: int):
        """MAV_CMD_GUIDED_CHANGE_HEADING with HEADING_TYPE_DEFAULT: the heading the service
        held ends, and GUIDED goes back to circling its target (which has no timeout
        otherwise)."""
        return self._command_int(
            target_system, mav.MAV_CMD_GUIDED_CHANGE_HEADING, float(mav.HEADING_TYPE_DEFAULT)
        )

    def change_speed(self, target_system: int, airspeed_m_s: float, accel_m_s2: float):
        """MAV_CMD_GUIDED_CHANGE_SPEED: TECS's airspeed (m/s), ramped at ``accel_m_s2``."""
        return self._command_int(
            target_system,
            mav.MAV_CMD_GUIDED_CHANGE_SPEED,
            float(mav.SPEED_TYPE_AIRSPEED),
            airspeed_m_s,
            accel_m_s2,
        )

    def change_altitude(self, target_system: int, altitude_amsl_m: float, rate_m_s: float):
        """MAV_CMD_GUIDED_CHANGE_ALTITUDE: TECS's altitude (m AMSL), moved at ``rate_m_s``."""
        return self._command_int(
            target_system,
            mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE,
            0.0,
            0.0,
            rate_m_s,
            0.0,
            altitude_amsl_m,
            frame=mav.MAV_FRAME_GLOBAL,
        )

    # ----- fixed-wings: PX4 OFFBOARD ----------------------------------------------------------
    def path_setpoint(
        self,
        target_system: int,
        time_boot_ms: int,
        lat_deg: float,
        lon_deg: float,
        altitude_amsl_m: float,
        velocity_ne_m_s: tuple[float, float],
        accel_ne_m_s2: tuple[float, float] | None,
    ):
        """SET_POSITION_TARGET_GLOBAL_INT for a fixed-wing path: the line through (lat, lon)
        along ``velocity_ne_m_s`` at the altitude (m AMSL), curving with the acceleration
        normal to it (PX4: radius = |v|^2 / a_n), straight when ``accel_ne_m_s2`` is None."""
        values = (lat_deg, lon_deg, altitude_amsl_m, *velocity_ne_m_s, *(accel_ne_m_s2 or ()))
        if not all(math.isfinite(x) for x in values):
            raise ValueError(f"path setpoint {values} is not finite")
        ax, ay = accel_ne_m_s2 if accel_ne_m_s2 is not None else (0.0, 0.0)
        return mav.MAVLink_set_position_target_global_int_message(
            time_boot_ms,
            target_system,
            mav.MAV_COMP_ID_AUTOPILOT1,
            mav.MAV_FRAME_GLOBAL_INT,
            PATH_TYPE_MASK if accel_ne_m_s2 is not None else LINE_TYPE_MASK,
            round(lat_deg * 1e7),
            round(lon_deg * 1e7),
            float(altitude_amsl_m),
            float(velocity_ne_m_s[0]),
            float(velocity_ne_m_s[1]),
            0.0,
            float(ax),
            float(ay),
            0.0,
            0.0,
            0.0,
        )
