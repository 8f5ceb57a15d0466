"""Flight modes of the mock, encoded as PX4 and ArduPilot encode them on the wire.

The encodings come from pymavlink's own tables (``px4_map``, ``mode_mapping_acm``,
``mode_mapping_apm``), not from the companion's code: the mock is a second, independent reading
of the protocol, so that an encoding mistake in the companion shows up as a test failure.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav


class Flavour(StrEnum):
    PX4 = "px4"
    ARDUPILOT = "ardupilot"


class Frame(StrEnum):
    MULTIROTOR = "multirotor"
    FIXED_WING = "fixed_wing"


class Behaviour(StrEnum):
    """What the flight stack does in a mode."""

    HOLD = "hold"  # hold position (multirotor) or orbit the hold point (fixed-wing)
    CRUISE = "cruise"  # fixed-wing manual-like modes: hold course and altitude
    MISSION = "mission"
    OFFBOARD = "offboard"  # PX4 OFFBOARD, ArduPilot GUIDED
    RTL = "rtl"
    LAND = "land"
    TAKEOFF = "takeoff"


_PX4_BEHAVIOUR = {
    "MISSION": Behaviour.MISSION,
    "OFFBOARD": Behaviour.OFFBOARD,
    "RTL": Behaviour.RTL,
    "LAND": Behaviour.LAND,
    "TAKEOFF": Behaviour.TAKEOFF,
}
_AP_COPTER_BEHAVIOUR = {
    "AUTO": Behaviour.MISSION,
    "GUIDED": Behaviour.OFFBOARD,
    "RTL": Behaviour.RTL,
    "SMART_RTL": Behaviour.RTL,
    "AUTO_RTL": Behaviour.RTL,
    "LAND": Behaviour.LAND,
}
_AP_PLANE_BEHAVIOUR = {
    "AUTO": Behaviour.MISSION,
    "GUIDED": Behaviour.OFFBOARD,
    "RTL": Behaviour.RTL,
    "LOITER": Behaviour.HOLD,
    "CIRCLE": Behaviour.HOLD,
    "TAKEOFF": Behaviour.TAKEOFF,
    "AUTOLAND": Behaviour.LAND,
    "QLAND": Behaviour.LAND,
}


@dataclass(frozen=True)
class ModeTable:
    """The modes of one flavour and frame, with their wire encoding."""

    flavour: Flavour
    frame: Frame

    @property
    def autopilot(self) -> int:
        return (
            mav.MAV_AUTOPILOT_PX4
            if self.flavour is Flavour.PX4
            else mav.MAV_AUTOPILOT_ARDUPILOTMEGA
        )

    @property
    def mav_type(self) -> int:
        return mav.MAV_TYPE_QUADROTOR if self.frame is Frame.MULTIROTOR else mav.MAV_TYPE_FIXED_WING

    def names(self) -> list[str]:
        if self.flavour is Flavour.PX4:
            return list(mavutil.px4_map)
        return list(self._ap_table().values())

    def _ap_table(self) -> dict[int, str]:
        return (
            mavutil.mode_mapping_acm if self.frame is Frame.MULTIROTOR else mavutil.mode_mapping_apm
        )

    def behaviour(self, name: str) -> Behaviour:
        """What the stack does in mode ``name``."""
        if self.flavour is Flavour.PX4:
            table = _PX4_BEHAVIOUR
        else:
            table = _AP_COPTER_BEHAVIOUR if self.frame is Frame.MULTIROTOR else _AP_PLANE_BEHAVIOUR
        default = Behaviour.HOLD
        if self.frame is Frame.FIXED_WING and name not in ("LOITER", "POSCTL", "ALTCTL"):
            default = Behaviour.CRUISE
        return table.get(name, default)

    def custom_mode(self, name: str) -> int:
        """HEARTBEAT.custom_mode of a mode: PX4 main << 16 | sub << 24, ArduPilot its number."""
        if self.flavour is Flavour.PX4:
            _, main, sub = mavutil.px4_map[name]
            return (main << 16) | (sub << 24)
        return next(num for num, n in self._ap_table().items() if n == name)

    def base_mode(self, name: str, armed: bool) -> int:
        """HEARTBEAT.base_mode: the custom-mode flag, the mode's own flags, and armed."""
        if self.flavour is Flavour.PX4:
            flags = mavutil.px4_map[name][0]
        else:
            flags = (
                mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
                | mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            )
            if self.behaviour(name) in (Behaviour.MISSION, Behaviour.OFFBOARD, Behaviour.RTL):
                flags |= mav.MAV_MODE_FLAG_GUIDED_ENABLED | mav.MAV_MODE_FLAG_AUTO_ENABLED
        return flags | (mav.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)

    def from_do_set_mode(self, param1: float, param2: float, param3: float) -> str | None:
        """The mode a MAV_CMD_DO_SET_MODE asks for, or None if it names no mode of ours."""
        if not int(param1) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        if self.flavour is Flavour.PX4:
            return self._px4_by_main_sub(int(param2), int(param3))
        return self._ap_table().get(int(param2))

    def from_set_mode(self, base_mode: int, custom_mode: int) -> str | None:
        """The mode a SET_MODE message asks for, or None."""
        if not base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        if self.flavour is Flavour.PX4:
            return self._px4_by_main_sub((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)
        return self._ap_table().get(custom_mode)

    @staticmethod
    def _px4_by_main_sub(main: int, sub: int) -> str | None:
        for name, (_, m, s) in mavutil.px4_map.items():
            if m == main and s == sub:
                return name
        if main == mavutil.PX4_CUSTOM_MAIN_MODE_AUTO and sub == 0:
            return "MISSION"
        return None

    def hold_mode(self) -> str:
        """The mode a pilot's take-over or a lost offboard stream falls back to by default."""
        if self.flavour is Flavour.PX4:
            return "POSCTL"
        return "LOITER"

    def offboard_mode(self) -> str:
        return "OFFBOARD" if self.flavour is Flavour.PX4 else "GUIDED"

    def mission_mode(self) -> str:
        return "MISSION" if self.flavour is Flavour.PX4 else "AUTO"
