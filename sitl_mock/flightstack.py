"""The mock's flight stack: modes, arming, commands, offboard/guided rules, missions, failsafes.

It is sans-I/O: the endpoint feeds it decoded requests and the time, and sends what it returns.
Rules kept from the real autopilots (see the README's mock section):

* PX4: OFFBOARD is entered only while setpoints are streaming (one received within
  COM_OF_LOSS_T) and the vehicle is armed; when they stop for longer than COM_OF_LOSS_T the
  vehicle leaves OFFBOARD for the COM_OBL_RC_ACT mode (Position by default).
* ArduPilot: GUIDED velocity (and attitude) targets are obeyed for GUID_TIMEOUT seconds, then
  the vehicle stops and holds; GUIDED position targets persist.
* Disarming in the air is refused unless forced; a landed vehicle disarms itself after the
  flavour's delay; RTL climbs to the return altitude, flies home and lands.
* A fixed-wing cannot hover: "hold" is an orbit of the hold point, and it ignores velocity
  setpoints (neither PX4 nor ArduPlane fly them). In the companion's mode its setpoints and
  commands are read the flavour's way (:mod:`sitl_mock.fw_offboard`: ArduPlane's GUIDED,
  PX4's fixed-wing OFFBOARD) and flown by its forces (:mod:`sitl_mock.aero`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_mock.fw_offboard import ArduPlaneGuided, FixedWingOffboard, Px4FixedWingOffboard
from sitl_mock.geodesy import geodetic_to_ned
from sitl_mock.modes import Behaviour, Flavour, Frame, ModeTable
from sitl_mock.params import ParamStore
from sitl_mock.setpoints import Setpoint
from sitl_mock.vehicle import Vehicle

FORCE_DISARM_MAGIC = 21196


def int_param(value: float) -> int:
    """A command parameter as an integer; NaN ("unused", as MAVSDK sends it) is 0."""
    return int(value) if math.isfinite(value) else 0


GUIDED_SLEW_COMMANDS = (
    mav.MAV_CMD_GUIDED_CHANGE_SPEED,
    mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE,
    mav.MAV_CMD_GUIDED_CHANGE_HEADING,
)
"""ArduPlane's GUIDED adjustments: COMMAND_INT only, in GUIDED only, no timeout."""

HOLD_GAIN_PER_S = 0.8
"""Position-hold and position-target loop gain: velocity m/s per metre of error."""
LOITER_RADIUS_M = 60.0
"""Fixed-wing orbit radius."""


@dataclass(frozen=True)
class MissionItem:
    """A mission item as uploaded (MISSION_ITEM_INT fields) and its position in NED."""

    seq: int
    frame: int
    command: int
    params: tuple[float, float, float, float]
    x: int
    y: int
    z: float
    autocontinue: int
    position_m: NDArray[np.float64] | None


@dataclass
class StackEvents:
    """What happened in a step, for the endpoint to report."""

    texts: list[tuple[int, str]] = field(default_factory=list)
    reached: list[int] = field(default_factory=list)


class FlightStack:
    """Modes, arming and guidance of the mock vehicle."""

    def __init__(
        self,
        table: ModeTable,
        vehicle: Vehicle,
        params: ParamStore,
        home: tuple[float, float, float],
        mode: str,
        armed: bool,
    ) -> None:
        self.table = table
        self.vehicle = vehicle
        self.params = params
        self.home = home
        self.mode = mode
        self.armed = armed
        self.mode_source = "start"
        self.mission: list[MissionItem] = []
        self.mission_current = 0
        self.setpoint: Setpoint | None = None
        self.hold_point = vehicle.pos.copy()
        self.takeoff_alt_m: float | None = None
        self.landed_since_s: float | None = 0.0 if vehicle.on_ground else None
        self.rtl_phase = "climb"
        self.events = StackEvents()
        self.fixed_wing_velocity_warned = False
        self.mode_changes: list[tuple[float, str, str]] = []
        self.fw: FixedWingOffboard | None = None
        """A fixed-wing's reading of the companion's setpoints, the flavour's way."""
        if vehicle.airframe.frame is Frame.FIXED_WING:
            kind = ArduPlaneGuided if table.flavour is Flavour.ARDUPILOT else Px4FixedWingOffboard
            self.fw = kind(params, vehicle.airframe.aero, home[2])
            self.fw.enter(vehicle.pos)

    # ----- what the endpoint reports -----------------------------------------------------
    @property
    def behaviour(self) -> Behaviour:
        return self.table.behaviour(self.mode)

    @property
    def landed_state(self) -> int:
        if self.vehicle.on_ground:
            return mav.MAV_LANDED_STATE_ON_GROUND
        if self.behaviour is Behaviour.LAND or (
            self.behaviour is Behaviour.RTL and self.rtl_phase == "land"
        ):
            return mav.MAV_LANDED_STATE_LANDING
        if self.takeoff_alt_m is not None:
            return mav.MAV_LANDED_STATE_TAKEOFF
        return mav.MAV_LANDED_STATE_IN_AIR

    def take_events(self) -> StackEvents:
        ev, self.events = self.events, StackEvents()
        return ev

    def _say(self, severity: int, text: str) -> None:
        self.events.texts.append((severity, text))

    # ----- modes --------------------------------------------------------------------------
    def request_mode(self, name: str | None, t_s: float, source: str = "gcs") -> int:
        """A mode change asked over MAVLink; returns the MAV_RESULT."""
        if name is None or name not in self.table.names():
            return mav.MAV_RESULT_DENIED
        b = self.table.behaviour(name)
        if b is Behaviour.OFFBOARD and self.table.flavour is Flavour.PX4:
            if not self.armed:
                self._say(mav.MAV_SEVERITY_CRITICAL, "Offboard denied: not armed")
                return mav.MAV_RESULT_DENIED
            if not self._setpoint_fresh(t_s):
                self._say(
                    mav.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not available"
                )
                return mav.MAV_RESULT_TEMPORARILY_REJECTED
        if b is Behaviour.MISSION and not self._flyable_mission():
            self._say(mav.MAV_SEVERITY_CRITICAL, "Mission rejected: no valid mission")
            return mav.MAV_RESULT_DENIED
        self._enter(name, t_s, source)
        return mav.MAV_RESULT_ACCEPTED

    def reboot(self, t_s: float) -> None:
        """The autopilot restarted in flight: whatever offboard/guided target it had is gone,
        and it comes up in its hold mode, holding where the vehicle is."""
        self.setpoint = None
        self._enter(self.table.hold_mode(), t_s, "reboot")
        self.hold_point = self.vehicle.pos.copy()

    def pilot_takeover(self, t_s: float, name: str | None = None) -> None:
        """Switch mode as an RC pilot's mode switch would (no command, no ACK)."""
        self._enter(name or self.table.hold_mode(), t_s, "pilot")

    def _enter(self, name: str, t_s: float, source: str) -> None:
        if name == self.mode:
            return
        self.mode_changes.append((t_s, self.mode, name))
        self.mode = name
        self.mode_source = source
        b = self.table.behaviour(name)
        self.hold_point = self.vehicle.pos.copy()
        if self.fw is not None:
            self.fw.enter(self.vehicle.pos)  # every mode change clears the companion's targets
        if b is Behaviour.RTL:
            self.rtl_phase = "climb"
        if b is Behaviour.OFFBOARD and self.table.flavour is Flavour.ARDUPILOT:
            self.setpoint = None  # GUIDED starts by holding where it is
        if b is Behaviour.TAKEOFF:
            self.takeoff_alt_m = self._takeoff_alt()

    def _takeoff_alt(self) -> float:
        if self.table.flavour is Flavour.PX4:
            return self.params.get("MIS_TAKEOFF_ALT")
        return 10.0

    def _flyable_mission(self) -> bool:
        return any(self._nav_item(i) for i in self.mission)

    # ----- commands -----------------------------------------------------------------------
    def command(
        self, command: int, p: tuple[float, ...], t_s: float, frame: int | None = None
    ) -> int:
        """A COMMAND_LONG (``frame`` None) or COMMAND_INT (its frame) that the stack handles;
        returns the MAV_RESULT."""
        if isinstance(self.fw, ArduPlaneGuided):
            result = self._plane_guided_command(command, p, t_s, frame)
            if result is not None:
                return result
        if command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_disarm(p[0] > 0.5, int_param(p[1]) == FORCE_DISARM_MAGIC, t_s)
        if command == mav.MAV_CMD_DO_SET_MODE:
            mode = self.table.from_do_set_mode(int_param(p[0]), int_param(p[1]), int_param(p[2]))
            return self.request_mode(mode, t_s)
        if command == mav.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(p[6], t_s)
        if command == mav.MAV_CMD_NAV_LAND:
            return self.request_mode("LAND" if "LAND" in self.table.names() else None, t_s)
        if command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self.request_mode("RTL", t_s)
        if command == mav.MAV_CMD_MISSION_START:
            if not self.armed:
                return mav.MAV_RESULT_DENIED
            if self.mission:
                first = int_param(p[0])
                if 0 <= first < len(self.mission):
                    self.mission_current = first
            return self.request_mode(self.table.mission_mode(), t_s)
        if command == mav.MAV_CMD_DO_CHANGE_SPEED:
            return mav.MAV_RESULT_ACCEPTED
        return mav.MAV_RESULT_UNSUPPORTED

    def _plane_guided_command(
        self, command: int, p: tuple[float, ...], t_s: float, frame: int | None
    ) -> int | None:
        """ArduPlane's GUIDED commands (CHANGE_HEADING / _SPEED / _ALTITUDE, DO_REPOSITION):
        COMMAND_INT only, FAILED outside GUIDED; None for any other command."""
        assert isinstance(self.fw, ArduPlaneGuided)
        guided = self.behaviour is Behaviour.OFFBOARD
        if command == mav.MAV_CMD_DO_REPOSITION:
            if frame is None:
                return mav.MAV_RESULT_UNSUPPORTED
            target = self.item_position(frame, int_param(p[4]), int_param(p[5]), p[6])
            change = int_param(p[1]) & mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
            if target is None or not math.isfinite(p[6]):
                return mav.MAV_RESULT_DENIED
            if not guided and not change:
                return mav.MAV_RESULT_FAILED
            self._enter(self.table.offboard_mode(), t_s, "gcs")
            self.fw.reposition(target)
            return mav.MAV_RESULT_ACCEPTED
        if command not in GUIDED_SLEW_COMMANDS:
            return None
        if frame is None:
            return mav.MAV_RESULT_UNSUPPORTED
        if not guided:
            return mav.MAV_RESULT_FAILED
        return self.fw.command(command, p, frame)

    def _arm_disarm(self, arm: bool, force: bool, t_s: float) -> int:
        if arm:
            if self.armed:
                return mav.MAV_RESULT_ACCEPTED
            if self.behaviour in (Behaviour.RTL, Behaviour.LAND) or (
                self.table.flavour is Flavour.ARDUPILOT and self.behaviour is Behaviour.MISSION
            ):
                self._say(mav.MAV_SEVERITY_CRITICAL, f"Arm: mode {self.mode} not armable")
                return mav.MAV_RESULT_DENIED
            self.armed = True
            self.landed_since_s = t_s if self.vehicle.on_ground else None
            self._say(mav.MAV_SEVERITY_INFO, "Armed")
            return mav.MAV_RESULT_ACCEPTED
        if not self.armed:
            return mav.MAV_RESULT_ACCEPTED
        if not self.vehicle.on_ground and not force:
            self._say(mav.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return mav.MAV_RESULT_DENIED
        self.armed = False
        self._say(mav.MAV_SEVERITY_INFO, "Disarmed")
        return mav.MAV_RESULT_ACCEPTED

    def _takeoff(self, alt_param: float, t_s: float) -> int:
        if not self.armed:
            self._say(mav.MAV_SEVERITY_CRITICAL, "Takeoff denied: disarmed")
            return mav.MAV_RESULT_DENIED
        if self.table.flavour is Flavour.PX4:
            if math.isfinite(alt_param) and alt_param > 0:
                # PX4 takes param7 as an AMSL altitude.
                self.params.values["MIS_TAKEOFF_ALT"] = max(alt_param - self.home[2], 1.0)
            self._enter("TAKEOFF", t_s, "gcs")
            self.takeoff_alt_m = self._takeoff_alt()
            return mav.MAV_RESULT_ACCEPTED
        if self.behaviour is not Behaviour.OFFBOARD:
            self._say(mav.MAV_SEVERITY_CRITICAL, "Takeoff: switch to GUIDED first")
            return mav.MAV_RESULT_FAILED
        if not (math.isfinite(alt_param) and alt_param > 0):
            return mav.MAV_RESULT_DENIED
        self.takeoff_alt_m = alt_param  # ArduPilot: param7 relative to home
        self.setpoint = Setpoint(t_s, position_m=np.array([*self.vehicle.pos[:2], -alt_param]))
        return mav.MAV_RESULT_ACCEPTED

    # ----- offboard / guided ----------------------------------------------------------------
    def offer_setpoint(self, sp: Setpoint) -> bool:
        """A SET_POSITION_TARGET_* / SET_ATTITUDE_TARGET; False when it is ignored."""
        velocity_only = (
            sp.velocity_m_s is not None and sp.position_m is None and sp.attitude is None
        )
        if self.vehicle.airframe.frame is Frame.FIXED_WING and velocity_only:
            if not self.fixed_wing_velocity_warned:
                self._say(mav.MAV_SEVERITY_WARNING, "Velocity setpoints unsupported on fixed-wing")
                self.fixed_wing_velocity_warned = True
            return False
        if self.table.flavour is Flavour.ARDUPILOT and self.behaviour is not Behaviour.OFFBOARD:
            return False  # ArduPilot only takes guided targets in GUIDED
        if self.fw is not None and not self.fw.offer(sp, self.vehicle.pos):
            return False
        self.setpoint = sp
        return True

    def _setpoint_fresh(self, t_s: float) -> bool:
        return self.setpoint is not None and t_s - self.setpoint.time_s <= self.params.get(
            "COM_OF_LOSS_T"
        )

    # ----- the step -----------------------------------------------------------------------
    def step(self, dt: float, t_s: float) -> None:
        """Advance the stack and the vehicle one step."""
        v = self.vehicle
        if not self.armed:
            v.step_velocity(dt, np.zeros(3) if v.on_ground else np.array([0.0, 0.0, 1.0]))
            return
        b = self.behaviour
        if b is Behaviour.OFFBOARD:
            self._fly_offboard(dt, t_s)
        elif b is Behaviour.MISSION:
            self._fly_mission(dt, t_s)
        elif b is Behaviour.RTL:
            self._fly_rtl(dt)
        elif b is Behaviour.LAND:
            self._fly_land(dt)
        elif b is Behaviour.TAKEOFF:
            self._fly_takeoff(dt, t_s)
        elif b is Behaviour.CRUISE:
            v.step_velocity(dt, np.array([v.vel[0], v.vel[1], 0.0]))
        else:
            self._fly_hold(dt, self.hold_point)
        self._landing_and_disarm(t_s)

    def _landing_and_disarm(self, t_s: float) -> None:
        if not self.vehicle.on_ground:
            self.landed_since_s = None
            return
        if self.landed_since_s is None:
            self.landed_since_s = t_s
            if self.behaviour in (Behaviour.LAND, Behaviour.RTL):
                self._say(mav.MAV_SEVERITY_INFO, "Landing detected")
        delay = (
            self.params.get("COM_DISARM_LAND")
            if self.table.flavour is Flavour.PX4
            else self.params.get("DISARM_DELAY")
        )
        if self.armed and delay > 0 and t_s - self.landed_since_s >= delay:
            self.armed = False
            self._say(mav.MAV_SEVERITY_INFO, "Disarmed by landing")

    def _hold_velocity(self, target_m: NDArray, max_speed: float) -> NDArray:
        err = target_m - self.vehicle.pos
        cmd = HOLD_GAIN_PER_S * err
        h = math.hypot(cmd[0], cmd[1])
        if h > max_speed:
            cmd[:2] *= max_speed / h
        return cmd

    def _fly_hold(self, dt: float, point: NDArray) -> None:
        v = self.vehicle
        if v.airframe.frame is Frame.FIXED_WING:
            v.step_velocity(dt, self._orbit_velocity(point))
            return
        v.step_velocity(dt, self._hold_velocity(point, v.airframe.limits.max_speed_m_s))

    def _orbit_velocity(self, centre: NDArray) -> NDArray:
        """Fixed-wing: a vector field that converges on a circle around ``centre``."""
        v = self.vehicle
        rel = v.pos[:2] - centre[:2]
        d = float(np.hypot(*rel))
        speed = v.airframe.cruise_speed_m_s
        if d < 1e-3:
            rel, d = np.array([1.0, 0.0]), 1.0
        radial = rel / d
        tangent = np.array([-radial[1], radial[0]])  # clockwise seen from above
        k = (d - LOITER_RADIUS_M) / LOITER_RADIUS_M
        direction = tangent - np.clip(k, -1.0, 1.0) * radial
        direction /= np.linalg.norm(direction)
        vz = float(np.clip(HOLD_GAIN_PER_S * (centre[2] - v.pos[2]), -2.0, 2.0))
        return np.array([*(direction * speed), vz])

    def _fly_offboard(self, dt: float, t_s: float) -> None:
        v = self.vehicle
        sp = self.setpoint
        px4 = self.table.flavour is Flavour.PX4
        if px4 and not self._setpoint_fresh(t_s):
            self._offboard_lost(t_s)
            self._fly_hold(dt, self.hold_point)
            return
        if self.fw is not None:
            self._fly_fixed_wing(dt, t_s)
            return
        if sp is None:
            self._fly_hold(dt, self.hold_point)
            return
        timeout = self.params.get("GUID_TIMEOUT") if not px4 else math.inf
        expired = t_s - sp.time_s > timeout
        if sp.attitude is not None:
            if expired:
                self._guided_expired(t_s)
                self._fly_hold(dt, self.hold_point)
            else:
                v.step_attitude(dt, sp.attitude)
            return
        if sp.velocity_m_s is not None and sp.position_m is None:
            if expired:
                self._guided_expired(t_s)
                self._fly_hold(dt, self.hold_point)
            else:
                v.step_velocity(dt, sp.velocity_m_s, sp.yaw_rad)
            return
        if sp.position_m is not None:
            cmd = self._hold_velocity(sp.position_m, v.airframe.limits.max_speed_m_s)
            if sp.velocity_m_s is not None:
                cmd = cmd + sp.velocity_m_s
            v.step_velocity(dt, cmd, sp.yaw_rad)
            if self.takeoff_alt_m is not None and abs(v.pos[2] + self.takeoff_alt_m) < 0.3:
                self.takeoff_alt_m = None

    def _fly_fixed_wing(self, dt: float, t_s: float) -> None:
        # The forces fly the aircraft; the flavour's loops read the companion's setpoints.
        v = self.vehicle
        s = v.aero_state()
        climb = s.airspeed_m_s * math.sin(s.gamma_rad)
        v.step_aero(dt, self.fw.controls(s, climb, v.aero_accel_m_s2, t_s, dt))
        self.events.texts += self.fw.texts
        self.fw.texts.clear()

    def _guided_expired(self, t_s: float) -> None:
        # ArduPilot: the guided target timed out; stop and hold where we are.
        self.setpoint = None
        self.hold_point = self.vehicle.pos.copy()
        self._say(mav.MAV_SEVERITY_WARNING, "Guided target timed out: stopping")

    def _offboard_lost(self, t_s: float) -> None:
        action = int(self.params.get("COM_OBL_RC_ACT"))
        target = {0: "POSCTL", 1: "ALTCTL", 2: "MANUAL", 3: "RTL", 4: "LAND", 5: "LOITER"}.get(
            action, "POSCTL"
        )
        self._say(mav.MAV_SEVERITY_CRITICAL, "Failsafe: offboard control lost")
        self._enter(target, t_s, "failsafe")

    def _fly_takeoff(self, dt: float, t_s: float) -> None:
        v = self.vehicle
        target = np.array([self.hold_point[0], self.hold_point[1], -(self.takeoff_alt_m or 2.5)])
        if v.airframe.frame is Frame.FIXED_WING:
            fwd = np.array([math.cos(v.yaw), math.sin(v.yaw), 0.0])
            cmd = fwd * v.airframe.cruise_speed_m_s
            cmd[2] = -v.airframe.limits.max_climb_rate_m_s
            v.step_velocity(dt, cmd)
        else:
            cmd = self._hold_velocity(target, 2.0)
            cmd[2] = max(cmd[2], -v.airframe.limits.max_climb_rate_m_s)
            v.step_velocity(dt, cmd)
        if abs(v.pos[2] - target[2]) < 0.2:
            self.takeoff_alt_m = None
            self._say(mav.MAV_SEVERITY_INFO, "Takeoff complete")
            self._enter("LOITER", t_s, "auto")

    def _fly_land(self, dt: float) -> None:
        v = self.vehicle
        if self.table.flavour is Flavour.PX4:
            speed = self.params.get("MPC_LAND_SPEED")
        else:
            speed = self.params.get("LAND_SPEED") / 100.0
        cmd = self._hold_velocity(self.hold_point, 3.0)
        cmd[2] = speed
        if v.airframe.frame is Frame.FIXED_WING:
            cmd[:2] = v.vel[:2]
        v.step_velocity(dt, cmd)

    def _fly_rtl(self, dt: float) -> None:
        v = self.vehicle
        if self.table.flavour is Flavour.PX4:
            alt = self.params.get("RTL_RETURN_ALT")
            speed = self.params.get("MPC_XY_CRUISE")
        else:
            alt = self.params.get("RTL_ALT") / 100.0
            speed = self.params.get("WPNAV_SPEED") / 100.0
        home = np.zeros(3)
        if v.airframe.frame is Frame.FIXED_WING:
            v.step_velocity(dt, self._orbit_velocity(np.array([0.0, 0.0, -alt])))
            return
        if self.rtl_phase == "climb":
            if -v.pos[2] >= alt - 0.5:
                self.rtl_phase = "return"
            else:
                v.step_velocity(dt, np.array([0.0, 0.0, -v.airframe.limits.max_climb_rate_m_s]))
                return
        if self.rtl_phase == "return":
            target = np.array([home[0], home[1], v.pos[2]])
            if np.hypot(*(v.pos[:2] - home[:2])) < 1.0:
                self.rtl_phase = "land"
                self.hold_point = target
            else:
                v.step_velocity(dt, self._cruise_to(target, speed))
                return
        self._fly_land(dt)

    def _cruise_to(self, target: NDArray, speed: float) -> NDArray:
        err = target - self.vehicle.pos
        d = float(np.linalg.norm(err))
        if d < 1e-6:
            return np.zeros(3)
        return err / d * min(speed, HOLD_GAIN_PER_S * d)

    # ----- missions -----------------------------------------------------------------------
    def set_mission(self, items: list[MissionItem]) -> None:
        self.mission = items
        self.mission_current = 1 if self.table.flavour is Flavour.ARDUPILOT and items else 0

    def _nav_item(self, item: MissionItem) -> bool:
        if self.table.flavour is Flavour.ARDUPILOT and item.seq == 0:
            return False  # ArduPilot's item 0 is home
        return item.command in (
            mav.MAV_CMD_NAV_WAYPOINT,
            mav.MAV_CMD_NAV_TAKEOFF,
            mav.MAV_CMD_NAV_LAND,
            mav.MAV_CMD_NAV_RETURN_TO_LAUNCH,
            mav.MAV_CMD_NAV_LOITER_UNLIM,
        )

    def item_position(self, frame: int, x: int, y: int, z: float) -> NDArray[np.float64] | None:
        """NED position of a mission/target coordinate, or None if the frame is not global."""
        lat, lon = x / 1e7, y / 1e7
        if frame in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT):
            alt = self.home[2] + z
        elif frame in (mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL):
            alt = z
        else:
            return None
        return geodetic_to_ned(lat, lon, alt, self.home)

    def _fly_mission(self, dt: float, t_s: float) -> None:
        v = self.vehicle
        while self.mission_current < len(self.mission) and not self._nav_item(
            self.mission[self.mission_current]
        ):
            self.mission_current += 1
        if self.mission_current >= len(self.mission):
            if self.table.flavour is Flavour.PX4:
                self._say(mav.MAV_SEVERITY_INFO, "Mission finished, loitering")
                self._enter("LOITER", t_s, "auto")
            self._fly_hold(dt, self.hold_point)
            return
        item = self.mission[self.mission_current]
        if item.command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._enter("RTL", t_s, "auto")
            return
        if item.command == mav.MAV_CMD_NAV_LAND:
            self.hold_point = v.pos.copy() if item.position_m is None else item.position_m.copy()
            self._enter("LAND", t_s, "auto")
            return
        if item.command == mav.MAV_CMD_NAV_LOITER_UNLIM or item.position_m is None:
            self._fly_hold(dt, v.pos if item.position_m is None else item.position_m)
            return
        target = item.position_m
        if item.command == mav.MAV_CMD_NAV_TAKEOFF:
            target = np.array([v.pos[0], v.pos[1], target[2]])
        if self.table.flavour is Flavour.PX4:
            speed, radius = self.params.get("MPC_XY_CRUISE"), self.params.get("NAV_ACC_RAD")
        else:
            speed = self.params.get("WPNAV_SPEED") / 100.0
            radius = self.params.get("WPNAV_RADIUS") / 100.0
        if v.airframe.frame is Frame.FIXED_WING:
            speed, radius = v.airframe.cruise_speed_m_s, max(radius, 30.0)
            err = target - v.pos
            d = float(np.linalg.norm(err[:2]))
            cmd = np.array([*(err[:2] / max(d, 1e-6) * speed), np.clip(err[2] * 0.5, -2, 2)])
            v.step_velocity(dt, cmd)
        else:
            v.step_velocity(dt, self._cruise_to(target, speed))
        if float(np.linalg.norm(target - v.pos)) < radius:
            self.events.reached.append(item.seq)
            self.mission_current += 1
            self.hold_point = v.pos.copy()
