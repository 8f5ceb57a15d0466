"""The mock's parameters: a small real set per flavour, with each flavour's wire encoding.

PX4 sends integer parameters bytewise (the int's bits in the float field) and advertises
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE; ArduPilot casts them to float (C_CAST).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_mock.modes import Flavour, Frame

REAL = mav.MAV_PARAM_TYPE_REAL32
INT = mav.MAV_PARAM_TYPE_INT32

# name: (type, default, meaning). Units follow each autopilot's own convention.
PX4_PARAMS: dict[str, tuple[int, float]] = {
    "COM_OF_LOSS_T": (REAL, 1.0),  # s without offboard setpoints before the failsafe
    "COM_OBL_RC_ACT": (
        INT,
        0,
    ),  # failsafe mode: 0 Position, 1 Altitude, 2 Manual, 3 RTL, 4 Land, 5 Hold
    "COM_DISARM_LAND": (REAL, 2.0),  # s on the ground before auto-disarm
    "MIS_TAKEOFF_ALT": (REAL, 2.5),  # m above home
    "MPC_XY_CRUISE": (REAL, 5.0),  # m/s mission cruise speed
    "MPC_XY_VEL_MAX": (REAL, 12.0),
    "MPC_Z_VEL_MAX_UP": (REAL, 3.0),
    "MPC_Z_VEL_MAX_DN": (REAL, 1.5),
    "MPC_LAND_SPEED": (REAL, 0.7),
    "NAV_ACC_RAD": (REAL, 2.0),  # m waypoint acceptance radius
    "RTL_RETURN_ALT": (REAL, 30.0),  # m above home
    "MAV_SYS_ID": (INT, 1),
    "SYS_AUTOSTART": (INT, 4001),
}

ARDUPILOT_PARAMS: dict[str, tuple[int, float]] = {
    "GUID_TIMEOUT": (REAL, 3.0),  # s a guided velocity command is obeyed
    "WPNAV_SPEED": (REAL, 500.0),  # cm/s mission speed
    "WPNAV_SPEED_UP": (REAL, 250.0),
    "WPNAV_SPEED_DN": (REAL, 150.0),
    "WPNAV_RADIUS": (REAL, 200.0),  # cm waypoint radius
    "LAND_SPEED": (REAL, 50.0),  # cm/s
    "RTL_ALT": (REAL, 1500.0),  # cm above home
    "DISARM_DELAY": (INT, 10),  # s on the ground before auto-disarm
    "SYSID_THISMAV": (INT, 1),
    "FS_GCS_ENABLE": (INT, 0),
    "AVD_ENABLE": (INT, 0),
}


# A fixed-wing's own, on top of the flavour's (the airframe-dependent values are set from the
# scenario when the mock starts: speeds, bank and climb limits, cruise).
ARDUPLANE_PARAMS: dict[str, tuple[int, float]] = {
    "AIRSPEED_MIN": (REAL, 9.0),  # m/s: TECS's floor, stall prevention, CHANGE_SPEED's bounds
    "AIRSPEED_MAX": (REAL, 22.0),
    "AIRSPEED_CRUISE": (REAL, 12.0),  # m/s: GUIDED's TECS speed unless changed
    "ROLL_LIMIT_DEG": (REAL, 45.0),
    "PTCH_LIM_MAX_DEG": (REAL, 20.0),
    "PTCH_LIM_MIN_DEG": (REAL, -25.0),
    "PTCH_TRIM_DEG": (REAL, 0.0),  # added to every pitch demand, a forced one included
    "TECS_CLMB_MAX": (REAL, 5.0),
    "TECS_SINK_MAX": (REAL, 5.0),
    "TRIM_THROTTLE": (INT, 50),  # percent; a forced throttle is flown only above 1
    "WP_LOITER_RAD": (REAL, 60.0),
    "GUIDED_P": (REAL, 5000.0),  # centidegrees of bank per rad of heading error
    "STALL_PREVENTION": (INT, 1),
}

PX4_FW_PARAMS: dict[str, tuple[int, float]] = {
    "FW_AIRSPD_MIN": (REAL, 10.0),
    "FW_AIRSPD_TRIM": (REAL, 15.0),  # m/s: the offboard path's TECS speed
    "FW_AIRSPD_MAX": (REAL, 20.0),
    "FW_R_LIM": (REAL, 50.0),
    "FW_P_LIM_MAX": (REAL, 30.0),
    "FW_P_LIM_MIN": (REAL, -30.0),
    "FW_T_CLMB_MAX": (REAL, 5.0),
    "FW_T_SINK_MAX": (REAL, 5.0),
    "NAV_LOITER_RAD": (REAL, 80.0),
}


def fixed_wing_values(flavour: Flavour, airframe) -> dict[str, float]:
    """A fixed-wing's parameters as its airframe sets them (``sitl_mock.airframe.Airframe``):
    the speed band, the cruise, the bank limit and the climb and sink limits."""
    lim = airframe.limits
    bank = math.degrees(airframe.max_bank_rad)
    if flavour is Flavour.PX4:
        return {
            "FW_AIRSPD_MIN": lim.min_speed_m_s,
            "FW_AIRSPD_TRIM": airframe.cruise_speed_m_s,
            "FW_AIRSPD_MAX": lim.max_speed_m_s,
            "FW_R_LIM": bank,
            "FW_T_CLMB_MAX": lim.max_climb_rate_m_s,
            "FW_T_SINK_MAX": lim.max_descent_rate_m_s,
        }
    return {
        "AIRSPEED_MIN": lim.min_speed_m_s,
        "AIRSPEED_MAX": lim.max_speed_m_s,
        "AIRSPEED_CRUISE": airframe.cruise_speed_m_s,
        "ROLL_LIMIT_DEG": bank,
        "TECS_CLMB_MAX": lim.max_climb_rate_m_s,
        "TECS_SINK_MAX": lim.max_descent_rate_m_s,
    }


@dataclass
class ParamStore:
    """Parameter values in the order they are listed, with the flavour's encoding."""

    flavour: Flavour
    values: dict[str, float]
    types: dict[str, int]

    @classmethod
    def defaults(cls, flavour: Flavour, frame: Frame = Frame.MULTIROTOR) -> ParamStore:
        table = PX4_PARAMS if flavour is Flavour.PX4 else ARDUPILOT_PARAMS
        if frame is Frame.FIXED_WING:
            table = {**table, **(PX4_FW_PARAMS if flavour is Flavour.PX4 else ARDUPLANE_PARAMS)}
        return cls(
            flavour,
            {k: float(v) for k, (_, v) in table.items()},
            {k: t for k, (t, _) in table.items()},
        )

    def names(self) -> list[str]:
        return list(self.values)

    def get(self, name: str) -> float:
        return self.values[name]

    def encode(self, name: str) -> tuple[float, int]:
        """(param_value field, param_type) as this flavour puts them on the wire."""
        ptype = self.types[name]
        value = self.values[name]
        if ptype == INT and self.flavour is Flavour.PX4:
            return struct.unpack("<f", struct.pack("<i", int(value)))[0], ptype
        return float(value), ptype

    def set_from_wire(self, name: str, wire_value: float, wire_type: int) -> bool:
        """Apply a PARAM_SET; False (and no change) for an unknown name or a non-finite value."""
        if name not in self.values:
            return False
        ptype = self.types[name]
        if ptype == INT and self.flavour is Flavour.PX4 and wire_type != REAL:
            value = float(struct.unpack("<i", struct.pack("<f", wire_value))[0])
        else:
            value = float(wire_value)
            if ptype == INT:
                if not math.isfinite(value):
                    return False
                value = float(round(value))
        if not math.isfinite(value):
            return False
        self.values[name] = value
        return True
