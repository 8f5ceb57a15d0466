"""A scripted autopilot for the sans-I/O core: hand-built MAVLink messages (pymavlink objects
with their source system and component, as the link hands them over) fed to a ``Pipeline`` on
a simulated clock, with no sockets. The script says what the autopilot does and when (its mode,
a reboot, a silent link); the vehicle only moves: at the companion's setpoint in the
companion's mode, north at 8 m/s on its mission, not at all in a hold mode."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.pipeline import CoreConfig, Notice, Pipeline
from companion.service.config import CompanionConfig, core_config
from guidance.frames import ned_to_geodetic

HOME = (47.397742, 8.545594, 488.0)
COMPANION_MODE = {"px4": "OFFBOARD", "ardupilot": "GUIDED"}
MISSION_MODE = {"px4": "MISSION", "ardupilot": "AUTO"}
HOLD_MODE = {"px4": "POSCTL", "ardupilot": "LOITER"}
VALID_ADSB = (
    mav.ADSB_FLAGS_VALID_COORDS
    | mav.ADSB_FLAGS_VALID_ALTITUDE
    | mav.ADSB_FLAGS_VALID_HEADING
    | mav.ADSB_FLAGS_VALID_VELOCITY
)


def parsed(msg, system: int, component: int):
    """``msg`` as the link would hand it over: packed from (system, component), parsed."""
    codec = mav.MAVLink(None, system, component)
    return mav.MAVLink(None, 0, 0).parse_buffer(msg.pack(codec))[0]


def heartbeat_of(flavour: str, mode: str, status: int = mav.MAV_STATE_ACTIVE):
    """The HEARTBEAT an armed ``flavour`` multirotor sends in ``mode``."""
    base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED
    if flavour == "px4":
        _, main, sub = mavutil.px4_map[mode]
        return mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, base, main << 16 | sub << 24, status, 3
        )
    number = {name: n for n, name in mavutil.mode_mapping_acm.items()}[mode]
    return mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, number, status, 3
    )


def adsb(icao: int, pos_m, vel_m_s):
    """ADSB_VEHICLE of a track at NED ``pos_m`` (around HOME) flying ``vel_m_s``."""
    lat, lon, alt = ned_to_geodetic(np.asarray(pos_m, dtype=float), HOME)
    heading = float(np.degrees(np.arctan2(vel_m_s[1], vel_m_s[0]))) % 360.0
    return mav.MAVLink_adsb_vehicle_message(
        icao,
        round(float(lat) * 1e7),
        round(float(lon) * 1e7),
        mav.ADSB_ALTITUDE_TYPE_GEOMETRIC,
        round(float(alt) * 1000),
        round(heading * 100) % 36000,
        round(float(np.hypot(vel_m_s[0], vel_m_s[1])) * 100),
        round(-float(vel_m_s[2]) * 100),
        b"TRAFFIC",
        mav.ADSB_EMITTER_TYPE_LIGHT,
        0,
        VALID_ADSB,
        1200,
    )


def is_set_mode(msg) -> bool:
    return msg.get_type() == "COMMAND_LONG" and msg.command == mav.MAV_CMD_DO_SET_MODE


def is_setpoint(msg) -> bool:
    return msg.get_type() in ("SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET")


@dataclass
class Sim:
    """The core and a scripted autopilot on one simulated clock (vehicle time = wall time)."""

    flavour: str = "px4"
    intruders: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    """ICAO -> (NED position m, velocity m/s), reported by ADS-B at 2 Hz."""
    config: CoreConfig | None = None
    obey_mode_requests: bool = True
    """Enter the mode a DO_SET_MODE asks for (PX4: OFFBOARD only while setpoints flow)."""

    def __post_init__(self) -> None:
        self.pipe = Pipeline(self.config or core_config(CompanionConfig()))
        self.t = 0.0
        self.boot0 = 0.0
        """Sim time of the autopilot's last boot: its time_boot_ms counts from there."""
        self.status = mav.MAV_STATE_ACTIVE
        self.mode = MISSION_MODE[self.flavour]
        self.pos = np.array([0.0, 0.0, -30.0])
        self.vel = np.array([8.0, 0.0, 0.0])
        self.link = True
        """Whether the autopilot's messages reach the core (and the core's reach it)."""
        self.unheard: set[int] = set()
        """Intruders whose ADS-B reports stop (a drop-out): they fly on all the same."""
        self.quiet: set[str] = set()
        """Streams whose messages stop reaching the core (the rest still do)."""
        self.min_range_m = math.inf
        """The closest any intruder has come to the ownship, m."""
        self.stalled = False
        """The companion's loop is stalled: what arrives waits, nothing is ticked or sent."""
        self._waiting: list = []
        self.sent: list[tuple[float, object]] = []
        self.notices: list[Notice] = []
        self.decisions: list = []
        self.setpoint_t: float | None = None
        self.setpoint_v: np.ndarray | None = None
        self.rates_hz = {"attitude": 20.0, "position": 10.0, "adsb": 2.0, "heartbeat": 1.0}
        self._due = dict.fromkeys(self.rates_hz, 0.0)

    # ----- the autopilot's messages ----------------------------------------------------------
    @property
    def boot_ms(self) -> int:
        return round((self.t - self.boot0) * 1000)

    def send(self, msg, system: int = 1, component: int = mav.MAV_COMP_ID_AUTOPILOT1) -> None:
        """``msg`` arrives at the core now (if the link is up; it waits while stalled)."""
        if not self.link:
            return
        if self.stalled:
            self._waiting.append(parsed(msg, system, component))
            return
        self._take(self.pipe.feed(parsed(msg, system, component), self.t))

    def unstall(self, per_read: int | None = None) -> None:
        """The companion's loop runs again: what waited is read at once, ``per_read``
        messages at a time with a tick after each read (all in one read if None)."""
        self.stalled = False
        waiting, self._waiting = self._waiting, []
        step = per_read or max(len(waiting), 1)
        for i in range(0, len(waiting), step):
            for msg in waiting[i : i + step]:
                self._take(self.pipe.feed(msg, self.t))
            self._take(self.pipe.tick(self.pipe.clock.now(self.t)))
        if not waiting:
            self._take(self.pipe.tick(self.pipe.clock.now(self.t)))

    def heartbeat(self, mode: str | None = None, system: int = 1, flavour: str | None = None):
        self.send(heartbeat_of(flavour or self.flavour, mode or self.mode, self.status), system)

    def position(self, boot_ms: int | None = None) -> None:
        lat, lon, alt = ned_to_geodetic(self.pos, HOME)
        ms = self.boot_ms if boot_ms is None else boot_ms
        self.send(
            mav.MAVLink_global_position_int_message(
                ms & 0xFFFFFFFF,
                round(float(lat) * 1e7),
                round(float(lon) * 1e7),
                round(float(alt) * 1000),
                round(-self.pos[2] * 1000),
                *(round(float(x) * 100) for x in self.vel),
                65535,
            )
        )

    def attitude(self, boot_ms: int | None = None) -> None:
        ms = self.boot_ms if boot_ms is None else boot_ms
        self.send(mav.MAVLink_attitude_message(ms & 0xFFFFFFFF, 0, 0, 0, 0, 0, 0))

    def reboot(self, announce: bool = True) -> None:
        """The autopilot restarts: boot clock from zero, its hold mode (or its mission mode, as
        a new process does), a BOOT heartbeat if ``announce``."""
        self.boot0 = self.t - 0.001
        self.setpoint_t = None
        if announce:
            self.mode = HOLD_MODE[self.flavour]
            self.status = mav.MAV_STATE_BOOT
            self.heartbeat()
        else:
            self.mode = MISSION_MODE[self.flavour]

    # ----- what the core sends -------------------------------------------------------------
    def _take(self, out) -> None:
        self.notices += out.notices
        self.decisions += out.decisions
        for m in out.messages:
            if not self.link:
                continue
            self.sent.append((self.t, m))
            if is_setpoint(m):
                self.setpoint_t = self.t
                if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                    self.setpoint_v = np.array([m.vx, m.vy, m.vz])
            elif is_set_mode(m) and self.obey_mode_requests:
                self._set_mode(m)

    def _set_mode(self, m) -> None:
        if self.flavour == "px4":
            mode = next(
                n for n, (_, a, b) in mavutil.px4_map.items() if (a, b) == (m.param2, m.param3)
            )
            fresh = self.setpoint_t is not None and self.t - self.setpoint_t <= 1.0
            if mode == "OFFBOARD" and not fresh:
                return
        else:
            mode = mavutil.mode_mapping_acm[int(m.param2)]
        self.mode = mode
        self.heartbeat()

    # ----- time ----------------------------------------------------------------------------
    def run(self, seconds: float, dt: float = 0.05) -> None:
        """Let ``seconds`` pass: the vehicle and the traffic move, the autopilot streams
        (positions 10 Hz, attitude 20 Hz, heartbeat 1 Hz, ADS-B 2 Hz), the core ticks."""
        for _ in range(round(seconds / dt)):
            self.t = round(self.t + dt, 6)
            self._move(dt)
            if self.status == mav.MAV_STATE_BOOT and self.t - self.boot0 > 1.0:
                self.status = mav.MAV_STATE_ACTIVE
            for stream in ("heartbeat", "position", "attitude", "adsb"):
                if self.t + 1e-9 >= self._due[stream]:
                    self._due[stream] = self.t + 1.0 / self.rates_hz[stream]
                    self._stream(stream)
            if not self.stalled:
                self._take(self.pipe.tick(self.pipe.clock.now(self.t)))

    def _stream(self, stream: str) -> None:
        if stream in self.quiet:
            return
        if stream == "heartbeat":
            self.heartbeat()
        elif stream == "position":
            self.position()
        elif stream == "attitude":
            self.attitude()
        else:
            for icao, (pos, vel) in self.intruders.items():
                if icao not in self.unheard:
                    self.send(adsb(icao, pos, vel), component=mav.MAV_COMP_ID_ADSB)

    def _move(self, dt: float) -> None:
        companion = self.mode == COMPANION_MODE[self.flavour]
        if companion and self.setpoint_v is not None:
            self.vel = self.setpoint_v.copy()
        elif self.mode == MISSION_MODE[self.flavour]:
            self.vel = np.array([8.0, 0.0, 0.0])
        elif not companion:
            self.vel = np.zeros(3)
        self.pos = self.pos + self.vel * dt
        for icao, (pos, vel) in self.intruders.items():
            self.intruders[icao] = (pos + vel * dt, vel)
            self.min_range_m = min(self.min_range_m, float(np.linalg.norm(pos - self.pos)))

    # ----- reading the outcome ---------------------------------------------------------------
    def events(self) -> list[str]:
        """The events of the decisions that changed something, in order."""
        return [d.event.value for d in self.decisions if d.transition]

    def notice_names(self) -> list[str]:
        return [n.name for n in self.notices]

    def texts(self) -> list[str]:
        return list(self.pipe.session.texts)

    def sent_of(self, predicate) -> list[tuple[float, object]]:
        return [(t, m) for t, m in self.sent if predicate(m)]

    @property
    def state(self) -> str:
        return self.pipe.state.state.value


def head_on(flavour: str = "px4", **kw) -> Sim:
    """The ownship on its mission north at 8 m/s, an intruder 300 m ahead coming at 8 m/s."""
    return Sim(
        flavour,
        {0xA00001: (np.array([300.0, 1.0, -30.0]), np.array([-8.0, 0.0, 0.0]))},
        **kw,
    )


def avoiding(flavour: str = "px4", **kw) -> Sim:
    """A head-on encounter flown until the companion has the vehicle in its mode."""
    sim = head_on(flavour, **kw)
    sim.run(3.0)
    assert sim.state == "avoiding" and sim.mode == COMPANION_MODE[flavour], sim.events()
    return sim
