"""The mock autopilot: vehicle, flight stack and traffic behind a real MAVLink 2 endpoint.

``MockAutopilot`` runs in the caller's asyncio loop. Its clock is the sim clock: each step
advances the vehicle ``step_s`` seconds, paced to ``speedup`` times the wall clock. Every
message carries the autopilot's boot clock (``time_boot_ms``), which is the sim clock until a
:meth:`MockAutopilot.reboot` starts it again from zero. Links come from URLs
(``udpin:HOST:PORT`` listens and answers whoever sends, ``udpout:HOST:PORT`` sends there; see
:mod:`sitl_mock.transport`); bytes are decoded with pymavlink's MAVLink 2 codec. Whatever
arrives, malformed or not, is counted and never raised.

Fault hooks for resilience tests: :meth:`MockAutopilot.reboot` (an autopilot reboot in flight),
:meth:`MockAutopilot.engine_failure` (a fixed-wing losing its thrust), and stopping one
MockAutopilot and starting another on the same ``udpin`` address (the mock process
restarting): :meth:`MockAutopilot.stop` closes every socket, and the address is free again at
once.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_mock.config import MockConfig
from sitl_mock.flightstack import FlightStack, MissionItem, Setpoint, int_param
from sitl_mock.geodesy import ned_to_geodetic
from sitl_mock.mission_protocol import MissionServer
from sitl_mock.modes import Frame, ModeTable
from sitl_mock.params import ParamStore, fixed_wing_values
from sitl_mock.proximity import ProximitySensor
from sitl_mock.telemetry import STREAM_IDS, STREAMS, Telemetry
from sitl_mock.tlog import TlogWriter
from sitl_mock.traffic import Intruder, Traffic
from sitl_mock.transport import Transport, open_transport
from sitl_mock.vehicle import AttitudeTarget, Vehicle

log = logging.getLogger("sitl_mock")

SYSTEM_ID = 1
COMPONENT_ID = mav.MAV_COMP_ID_AUTOPILOT1

# SET_POSITION_TARGET_* type_mask bits (POSITION_TARGET_TYPEMASK).
POS_IGNORE = 0b111
VEL_IGNORE = 0b111000
ACC_IGNORE = 0b111000000
YAW_IGNORE = 1024

BOOT_STATUS_S = 1.0
"""After a reboot the heartbeat says MAV_STATE_BOOT for this long (s of vehicle time)."""


class Link:
    """One MAVLink link: a transport for the bytes, our own parser for the frames."""

    def __init__(self, url: str, key: bytes | None = None, require_signed: bool = False) -> None:
        self.url = url
        self.key = key
        self.require_signed = require_signed
        self.rejected = 0
        self.conn: Transport = open_transport(url)
        self.datagrams = url.startswith("udp")
        self.parser = self.new_parser()

    def new_parser(self) -> mav.MAVLink:
        parser = mav.MAVLink(None, 0, 0)
        parser.robust_parsing = True
        if self.key is not None:
            parser.signing.secret_key = self.key
            parser.signing.allow_unsigned_callback = self._allow_unsigned
        return parser

    def _allow_unsigned(self, _mav, msg_id: int) -> bool:
        if self.require_signed and msg_id != mav.MAVLINK_MSG_ID_RADIO_STATUS:
            self.rejected += 1
            return False
        return True

    @property
    def address(self) -> tuple[str, int]:
        """The local (host, port) of a UDP link (for ``udpin:127.0.0.1:0``, the port chosen)."""
        return self.conn.port.getsockname()

    @property
    def has_peer(self) -> bool:
        """Whether what is written goes anywhere (a udpin link knows no peer until one sends)."""
        clients = getattr(self.conn, "clients", None)
        return not getattr(self.conn, "udp_server", False) or bool(clients)

    def close(self) -> None:
        self.conn.close()


class MockAutopilot:
    """An in-process mock autopilot; use as ``async with MockAutopilot(config) as ap:``."""

    def __init__(
        self,
        config: MockConfig,
        connect: Sequence[str] = ("udpin:127.0.0.1:0",),
        speedup: float = 1.0,
        record: str | Path | None = None,
    ) -> None:
        if not speedup > 0:
            raise ValueError(f"speedup = {speedup}: must be > 0")
        self.config = config
        self.urls = list(connect)
        self.speedup = float(speedup)
        self.record_path = Path(record) if record else None
        self.table = ModeTable(config.flavour, config.airframe.frame)
        sc = config.scenario
        params = ParamStore.defaults(config.flavour, config.airframe.frame)
        cruise = float(np.linalg.norm(sc.ownship.velocity_m_s[:2]))
        if cruise > 0.5:
            if config.flavour.value == "px4":
                params.values["MPC_XY_CRUISE"] = cruise
            else:
                params.values["WPNAV_SPEED"] = cruise * 100.0
        if config.airframe.frame is Frame.FIXED_WING:
            params.values.update(fixed_wing_values(config.flavour, config.airframe))
        for k, v in config.params.items():
            if k not in params.values:
                raise ValueError(f"mock.params: unknown parameter {k!r} for {config.flavour}")
            params.values[k] = float(v)
        if config.start_airborne:
            vehicle = Vehicle(
                config.airframe, sc.ownship.position_m, sc.ownship.velocity_m_s, False
            )
        else:
            vehicle = Vehicle(config.airframe, np.zeros(3), np.zeros(3), True)
        mode = config.start_mode or (
            self.table.mission_mode()
            if config.mission_m and config.start_airborne
            else self.table.hold_mode()
        )
        if mode not in self.table.names():
            raise ValueError(f"mock.mode: {mode!r} is not a {config.flavour} mode")
        self.stack = FlightStack(
            self.table, vehicle, params, config.home, mode, armed=config.start_airborne
        )
        if config.mission_m:
            self.stack.set_mission(self._mission_items(config.mission_m))
        self.codec = self._codec(SYSTEM_ID)
        self._other_codecs: dict[tuple[int, int], mav.MAVLink] = {}
        self.telemetry = Telemetry(self.stack, self.codec)
        self.missions = MissionServer(self.stack, self.codec, self._send)
        intruders = []
        for i, body in enumerate(sc.intruders):
            intruders.append(
                Intruder(
                    body=body,
                    icao=0xA00001 + i,
                    callsign=f"{body.id[:6].upper():<8}"[:8],
                    report=config.report.get(body.id, "adsb"),
                    system_id=100 + i,
                    position_m=body.position_m.astype(float).copy(),
                    velocity_m_s=body.velocity_m_s.astype(float).copy(),
                    absent=config.absent.get(body.id, ()),
                )
            )
        self.traffic = Traffic(intruders, config.traffic, config.home)
        self.proximity = (
            ProximitySensor(config.proximity, config.obstacles) if config.proximity else None
        )
        self.rates_hz = {name: config.rates_hz.get(name, 0.0) for name in STREAMS}
        self._next_due = dict.fromkeys(STREAMS, 0.0)
        self._next_own_adsb = 0.0
        self._next_other_heartbeat = 0.0
        self.t_s = 0.0
        """Sim time, s: continuous, whatever happens to the autopilot."""
        self.boot_t0_s = 0.0
        """Sim time of the last boot: the boot clock is ``t_s - boot_t0_s``."""
        self.reboots = 0
        self.links: list[Link] = []
        self.recorder: TlogWriter | None = None
        self.stats = {
            "received": 0,
            "sent": 0,
            "bad_frames": 0,
            "ignored_setpoints": 0,
            "handler_errors": 0,
            "unsupported_commands": 0,
        }
        self.received_names: dict[str, int] = {}
        self.commands_seen: list[tuple[int, int]] = []
        self._task: asyncio.Task | None = None
        self._waiters: list[tuple[Callable[[], bool], asyncio.Future]] = []
        self._wall0 = 0.0
        self._sim0 = 0.0
        self.on_step: Callable[[MockAutopilot], None] | None = None
        """Called after every sim step (for recording a flight's truth)."""
        self.reached: list[tuple[float, int]] = []

    def _codec(self, sysid: int, compid: int = COMPONENT_ID) -> mav.MAVLink:
        codec = mav.MAVLink(None, sysid, compid)
        if self.config.signing_key is not None:
            codec.signing.secret_key = self.config.signing_key
            codec.signing.sign_outgoing = True
            # As an autopilot signs: 10 µs ticks since 2015-01-01 UTC (pymavlink starts at 0,
            # which a peer refuses as a new stream far behind its own time).
            codec.signing.timestamp = int((time.time() - 1_420_070_400) * 100_000)
        return codec

    # ----- life cycle ---------------------------------------------------------------------
    async def __aenter__(self) -> MockAutopilot:
        await self.start()
        return self

    async def __aexit__(self, *exc) -> None:
        await self.stop()

    async def start(self) -> None:
        """Open the links (and the recording) and start flying."""
        loop = asyncio.get_running_loop()
        try:
            for url in self.urls:
                link = Link(url, self.config.signing_key, self.config.require_signed)
                self.links.append(link)
                loop.add_reader(link.conn.fd, self._on_readable, link)
            if self.record_path:
                self.recorder = TlogWriter(self.record_path)
        except BaseException:
            self._close()  # nothing half-open is left behind, a bound port least of all
            raise
        self._anchor()
        self._task = asyncio.create_task(self._run(), name="sitl_mock")

    async def stop(self) -> None:
        """Stop flying and close every link: a udpin address is free again on return."""
        if self._task:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        self._close()
        for _, fut in self._waiters:
            if not fut.done():
                fut.cancel()

    def _close(self) -> None:
        loop = asyncio.get_running_loop()
        for link in self.links:
            loop.remove_reader(link.conn.fd)
            link.close()
        self.links.clear()
        if self.recorder:
            self.recorder.close()

    # ----- fault hooks --------------------------------------------------------------------
    @property
    def boot_s(self) -> float:
        """The autopilot's boot clock, s: what ``time_boot_ms`` says."""
        return round(self.t_s - self.boot_t0_s, 9)

    def reboot(self) -> None:
        """The autopilot reboots in flight, as a SITL autopilot does while its physics go on.

        The boot clock starts again from 0; the heartbeat says MAV_STATE_BOOT for the first
        :data:`BOOT_STATUS_S` of vehicle time; offboard/guided control is lost (the setpoint
        is forgotten and the vehicle is in its hold mode, holding where it is); stream rates
        are the configured ones again; MAVLink sequence numbers restart. The vehicle keeps its
        position, velocity and armed state, and the parameters and mission are kept, as
        stored ones are.
        """
        self.reboots += 1
        self.boot_t0_s = self.t_s
        self.stack.reboot(self.t_s)
        self.rates_hz = {name: self.config.rates_hz.get(name, 0.0) for name in STREAMS}
        self._next_due = dict.fromkeys(STREAMS, self.t_s)
        self.telemetry.boot_status_s = BOOT_STATUS_S
        for codec in (self.codec, *self._other_codecs.values()):
            codec.seq = 0
        log.info("sitl_mock: rebooted at %.2f s of sim time", self.t_s)

    def engine_failure(self, thrust_fraction: float = 0.0) -> None:
        """A fixed-wing's engine loses thrust (all of it by default): flown by its forces in the
        companion's mode, it can then hold its airspeed only by giving up height."""
        self.vehicle.thrust_fraction = max(0.0, min(1.0, float(thrust_fraction)))
        log.info("sitl_mock: engine at %.0f %% thrust at %.2f s", 100 * thrust_fraction, self.t_s)

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) of the first link (UDP)."""
        return self.links[0].address

    def set_speedup(self, speedup: float) -> None:
        self.speedup = float(speedup)
        self._anchor()

    def _anchor(self) -> None:
        self._wall0 = time.monotonic()
        self._sim0 = self.t_s

    # ----- what tests and the CLI use ------------------------------------------------------
    @property
    def vehicle(self) -> Vehicle:
        return self.stack.vehicle

    @property
    def mode(self) -> str:
        return self.stack.mode

    @property
    def armed(self) -> bool:
        return self.stack.armed

    def pilot_takeover(self, mode: str | None = None) -> None:
        """An RC pilot flips the mode switch (to ``mode``, default the flavour's hold mode)."""
        self.stack.pilot_takeover(self.t_s, mode)
        self._send(self.telemetry.heartbeat(self.boot_s))

    async def wait_for(
        self, predicate: Callable[[], bool], timeout_s: float, what: str = ""
    ) -> None:
        """Wait until ``predicate()`` holds, checked every step; ``timeout_s`` in sim time."""
        deadline = self.t_s + timeout_s
        if predicate():
            return

        def check() -> bool:
            return predicate() or self.t_s >= deadline

        fut = asyncio.get_running_loop().create_future()
        self._waiters.append((check, fut))
        await fut
        if not predicate():
            raise TimeoutError(f"{what or 'condition'} not met within {timeout_s} s of sim time")

    async def run_for(self, seconds: float) -> None:
        """Wait ``seconds`` of sim time."""
        end = self.t_s + seconds
        await self.wait_for(lambda: self.t_s >= end, seconds + 1.0, "run_for")

    # ----- the sim loop -------------------------------------------------------------------
    async def _run(self) -> None:
        dt = self.config.step_s
        while True:
            try:
                self._step(dt)
            except Exception:  # the mock must keep flying whatever one step hit
                self.stats["handler_errors"] += 1
                log.exception("sitl_mock: step failed")
            target = self._wall0 + (self.t_s - self._sim0) / self.speedup
            delay = target - time.monotonic()
            if delay < -0.25:
                self._anchor()  # too far behind: run as fast as we can, do not burst
                delay = 0.0
            await asyncio.sleep(max(delay, 0.0))

    def _step(self, dt: float) -> None:
        self.stack.step(dt, self.t_s)
        self.traffic.step(dt, self.t_s)
        self.t_s = round(self.t_s + dt, 9)
        ev = self.stack.take_events()
        for seq in ev.reached:
            self.reached.append((self.t_s, seq))
            self._send(self.codec.mission_item_reached_encode(seq))
        for severity, text in ev.texts:
            self._send(self.codec.statustext_encode(severity, text.encode()[:50]))
        for name, rate in self.rates_hz.items():
            if rate <= 0 or self.t_s + 1e-9 < self._next_due[name]:
                continue
            self._send(STREAMS[name](self.telemetry, self.boot_s))
            nxt = self._next_due[name] + 1.0 / rate
            self._next_due[name] = nxt if nxt > self.t_s else self.t_s + 1.0 / rate
        for msg, sysid, compid in self.traffic.due_from(self.t_s, self.codec):
            self._send(msg, sysid, compid)
        if self.proximity is not None:
            v = self.vehicle
            scan = self.proximity.due(self.t_s, self.boot_s, v.pos, v.yaw, self.codec)
            if scan is not None:
                self._send(scan, SYSTEM_ID, self.proximity.config.component_id)
        self._own_transponder()
        self._other_heartbeats()
        self.missions.tick(time.monotonic())
        if self.on_step is not None:
            self.on_step(self)
        if self._waiters:
            still = []
            for check, fut in self._waiters:
                if fut.done():
                    continue
                if check():
                    fut.set_result(None)
                else:
                    still.append((check, fut))
            self._waiters = still

    def _own_transponder(self) -> None:
        icao = self.config.ownship_icao
        if icao is None or self.t_s + 1e-9 < self._next_own_adsb:
            return
        self._next_own_adsb = self.t_s + 1.0 / self.config.traffic.rate_hz
        v = self.vehicle
        lat, lon, alt = ned_to_geodetic(v.pos, self.config.home)
        ground = math.hypot(v.vel[0], v.vel[1])
        self._send(
            self.codec.adsb_vehicle_encode(
                icao,
                round(float(lat) * 1e7),
                round(float(lon) * 1e7),
                mav.ADSB_ALTITUDE_TYPE_GEOMETRIC,
                round(float(alt) * 1000),
                round(math.degrees(math.atan2(v.vel[1], v.vel[0])) % 360 * 100) % 36000,
                round(ground * 100),
                round(-v.vel[2] * 100),
                b"OWNSHIP",
                mav.ADSB_EMITTER_TYPE_UAV,
                0,
                mav.ADSB_FLAGS_VALID_COORDS
                | mav.ADSB_FLAGS_VALID_ALTITUDE
                | mav.ADSB_FLAGS_VALID_HEADING
                | mav.ADSB_FLAGS_VALID_VELOCITY
                | mav.ADSB_FLAGS_VALID_CALLSIGN,
                1200,
            )
        )

    def _other_heartbeats(self) -> None:
        others = [i for i in self.traffic.intruders if i.report == "system"]
        if not others or self.t_s + 1e-9 < self._next_other_heartbeat:
            return
        self._next_other_heartbeat = self.t_s + 1.0
        for it in others:
            hb = self.codec.heartbeat_encode(
                mav.MAV_TYPE_QUADROTOR,
                mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED,
                4,
                mav.MAV_STATE_ACTIVE,
                3,
            )
            self._send(hb, it.system_id)

    # ----- sending ------------------------------------------------------------------------
    def _send(self, msg, sysid: int = 0, compid: int = 0) -> None:
        """Send ``msg`` as system ``sysid``, component ``compid`` (0: the autopilot's)."""
        codec = self.codec
        key = (sysid or SYSTEM_ID, compid or COMPONENT_ID)
        if key != (SYSTEM_ID, COMPONENT_ID):
            if key not in self._other_codecs:
                self._other_codecs[key] = self._codec(*key)
            codec = self._other_codecs[key]
        buf = msg.pack(codec)
        delivered = False
        for link in self.links:
            link.conn.write(buf)
            delivered = delivered or link.has_peer
        self.stats["sent"] += 1
        if self.recorder and delivered:
            self.recorder.write(buf)  # a frame that went nowhere is not part of the flight

    def _ack(self, msg, command: int, result: int) -> None:
        self._send(
            self.codec.command_ack_encode(
                command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    # ----- receiving ----------------------------------------------------------------------
    def _on_readable(self, link: Link) -> None:
        for _ in range(64):  # drain what is there, but let the loop breathe
            try:
                data = link.conn.recv()
            except OSError:
                return
            if not data:
                return
            try:
                msgs = link.parser.parse_buffer(bytes(data)) or []
            except Exception:
                self.stats["bad_frames"] += 1
                link.parser = link.new_parser()
                continue
            if link.datagrams and link.parser.buf_len() > 0:
                # A UDP datagram carries whole frames: a partial one at its end is a broken
                # frame, not the start of the next datagram's.
                self.stats["bad_frames"] += 1
                link.parser = link.new_parser()
            for msg in msgs:
                self._receive(msg)

    def _receive(self, msg) -> None:
        name = msg.get_type()
        if name == "BAD_DATA" or name.startswith("UNKNOWN_"):
            self.stats["bad_frames"] += 1
            return
        self.stats["received"] += 1
        self.received_names[name] = self.received_names.get(name, 0) + 1
        if self.recorder:
            self.recorder.write(msg.get_msgbuf())
        try:
            self._dispatch(msg, name)
        except Exception:
            self.stats["handler_errors"] += 1
            log.exception("sitl_mock: handling %s failed", name)

    @staticmethod
    def _for_us(msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, SYSTEM_ID) and tc in (0, COMPONENT_ID)

    def _dispatch(self, msg, name: str) -> None:
        if name in ("HEARTBEAT", "RADIO_STATUS", "SYSTEM_TIME", "STATUSTEXT"):
            return
        if name == "TIMESYNC":
            if msg.tc1 == 0:
                self._send(self.codec.timesync_encode(int(self.boot_s * 1e9), msg.ts1))
            return
        if name == "PING":
            if msg.target_system == 0:  # a request: answer it to the sender
                self._send(
                    self.codec.ping_encode(
                        msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
                    )
                )
            return
        if not self._for_us(msg):
            return
        if name == "COMMAND_LONG":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            self._command(msg, msg.command, p)
        elif name == "COMMAND_INT":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
            self._command(msg, msg.command, p, msg.frame)
        elif name == "SET_MODE":
            mode = self.table.from_set_mode(msg.base_mode, msg.custom_mode)
            result = self.stack.request_mode(mode, self.t_s)
            if self.table.flavour.value == "ardupilot":
                self._ack(msg, mav.MAVLINK_MSG_ID_SET_MODE, result)
        elif name.startswith("PARAM_"):
            self._param(msg, name)
        elif name.startswith("MISSION_"):
            self.missions.handle(msg, time.monotonic())
        elif name == "SET_POSITION_TARGET_LOCAL_NED":
            self._setpoint_local(msg)
        elif name == "SET_POSITION_TARGET_GLOBAL_INT":
            self._setpoint_global(msg)
        elif name == "SET_ATTITUDE_TARGET":
            self._setpoint_attitude(msg)

    def _command(self, msg, command: int, p: tuple[float, ...], frame: int | None = None) -> None:
        self.commands_seen.append((msg.get_srcComponent(), command))
        if command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = STREAM_IDS.get(int_param(p[0]))
            if name is None:
                self._ack(msg, command, mav.MAV_RESULT_DENIED)
                return
            interval = p[1]
            if interval == -1:
                self.rates_hz[name] = 0.0
            elif interval == 0:
                self.rates_hz[name] = self.config.rates_hz.get(name, 0.0)
            elif interval > 0 and math.isfinite(interval):
                self.rates_hz[name] = 1e6 / interval
            else:
                self._ack(msg, command, mav.MAV_RESULT_DENIED)
                return
            self._next_due[name] = self.t_s
            self._ack(msg, command, mav.MAV_RESULT_ACCEPTED)
            return
        if command == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            name = STREAM_IDS.get(int_param(p[0]))
            if name is None:
                self._ack(msg, command, mav.MAV_RESULT_DENIED)
                return
            rate = self.rates_hz[name]
            self._ack(msg, command, mav.MAV_RESULT_ACCEPTED)
            self._send(
                self.codec.message_interval_encode(int_param(p[0]), int(1e6 / rate) if rate else -1)
            )
            return
        if command in (mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            wanted = int_param(p[0]) if command == mav.MAV_CMD_REQUEST_MESSAGE else 148
            if wanted == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                self._ack(msg, command, mav.MAV_RESULT_ACCEPTED)
                self._send(self.telemetry.autopilot_version())
            elif wanted in STREAM_IDS:
                self._ack(msg, command, mav.MAV_RESULT_ACCEPTED)
                self._send(STREAMS[STREAM_IDS[wanted]](self.telemetry, self.boot_s))
            else:
                self._ack(msg, command, mav.MAV_RESULT_UNSUPPORTED)
            return
        if command == mav.MAV_CMD_REQUEST_PROTOCOL_VERSION:
            self._ack(msg, command, mav.MAV_RESULT_UNSUPPORTED)
            return
        result = self.stack.command(command, p, self.t_s, frame)
        if result == mav.MAV_RESULT_UNSUPPORTED:
            self.stats["unsupported_commands"] += 1
        self._ack(msg, command, result)
        if command in (mav.MAV_CMD_DO_SET_MODE, mav.MAV_CMD_COMPONENT_ARM_DISARM):
            self._send(self.telemetry.heartbeat(self.boot_s))  # tell the new state at once

    def _param(self, msg, name: str) -> None:
        store = self.stack.params
        names = store.names()

        def value_msg(pname: str):
            value, ptype = store.encode(pname)
            return self.codec.param_value_encode(
                pname.encode(), value, ptype, len(names), names.index(pname)
            )

        if name == "PARAM_REQUEST_LIST":
            for pname in names:
                self._send(value_msg(pname))
        elif name == "PARAM_REQUEST_READ":
            pid = _param_id(msg.param_id)
            if msg.param_index >= 0 and msg.param_index < len(names):
                pid = names[msg.param_index]
            if pid in names:
                self._send(value_msg(pid))
        elif name == "PARAM_SET":
            pid = _param_id(msg.param_id)
            if pid in names:
                store.set_from_wire(pid, msg.param_value, msg.param_type)
                self._send(value_msg(pid))  # the current value, changed or not

    def _setpoint_local(self, msg) -> None:
        mask = msg.type_mask
        frame = msg.coordinate_frame
        v = self.vehicle
        pos = np.array([msg.x, msg.y, msg.z]) if not mask & POS_IGNORE else None
        vel = np.array([msg.vx, msg.vy, msg.vz]) if not mask & VEL_IGNORE else None
        acc = np.array([msg.afx, msg.afy, msg.afz]) if not mask & ACC_IGNORE else None
        yaw = None if mask & YAW_IGNORE else float(msg.yaw)
        used = [x for x in (pos, vel) if x is not None] + ([yaw] if yaw is not None else [])
        if not used or not all(np.all(np.isfinite(x)) for x in used):
            self.stats["ignored_setpoints"] += 1
            return
        c, s = math.cos(v.yaw), math.sin(v.yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        if frame == mav.MAV_FRAME_LOCAL_NED:
            pass
        elif frame == mav.MAV_FRAME_LOCAL_OFFSET_NED:
            pos = None if pos is None else v.pos + pos
        elif frame in (
            mav.MAV_FRAME_BODY_NED,
            mav.MAV_FRAME_BODY_OFFSET_NED,
            mav.MAV_FRAME_BODY_FRD,
        ):
            pos = None if pos is None else v.pos + rot @ pos
            vel = None if vel is None else rot @ vel
            acc = None if acc is None else rot @ acc
        else:
            self.stats["ignored_setpoints"] += 1
            return
        sp = Setpoint(
            self.t_s, velocity_m_s=vel, position_m=pos, yaw_rad=yaw, accel_m_s2=acc, frame=frame
        )
        if not self.stack.offer_setpoint(sp):
            self.stats["ignored_setpoints"] += 1

    def _setpoint_global(self, msg) -> None:
        mask = msg.type_mask
        pos = None
        if not mask & POS_IGNORE:
            frame = {
                mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            }.get(msg.coordinate_frame, msg.coordinate_frame)
            if not math.isfinite(msg.alt):
                self.stats["ignored_setpoints"] += 1
                return
            pos = self.stack.item_position(frame, msg.lat_int, msg.lon_int, msg.alt)
            if pos is None:
                self.stats["ignored_setpoints"] += 1
                return
        vel = np.array([msg.vx, msg.vy, msg.vz]) if not mask & VEL_IGNORE else None
        acc = np.array([msg.afx, msg.afy, msg.afz]) if not mask & ACC_IGNORE else None
        yaw = None if mask & YAW_IGNORE else float(msg.yaw)
        used = [x for x in (pos, vel) if x is not None] + ([yaw] if yaw is not None else [])
        if not used or not all(np.all(np.isfinite(x)) for x in used):
            self.stats["ignored_setpoints"] += 1
            return
        sp = Setpoint(self.t_s, vel, pos, yaw, accel_m_s2=acc, frame=msg.coordinate_frame)
        if not self.stack.offer_setpoint(sp):
            self.stats["ignored_setpoints"] += 1

    def _setpoint_attitude(self, msg) -> None:
        q = [float(x) for x in msg.q]
        # Only a fixed-wing's own reading looks further into a mask with ATTITUDE_IGNORE set
        # (ArduPlane takes axes from it; PX4 goes to its body-rate branch, not flown here).
        ignored = msg.type_mask & 128 and self.stack.fw is None
        if ignored or not all(map(math.isfinite, [*q, msg.thrust])):
            self.stats["ignored_setpoints"] += 1
            return
        n = math.sqrt(sum(x * x for x in q))
        if n < 1e-6:
            self.stats["ignored_setpoints"] += 1
            return
        w, x, y, z = (c / n for c in q)
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        thrust = max(0.0, min(1.0, float(msg.thrust)))
        att = AttitudeTarget(roll, pitch, yaw, thrust, msg.type_mask)
        if not self.stack.offer_setpoint(Setpoint(self.t_s, attitude=att)):
            self.stats["ignored_setpoints"] += 1

    # ----- helpers ------------------------------------------------------------------------
    def _mission_items(self, waypoints) -> list[MissionItem]:
        items = []
        home = self.config.home
        if self.table.flavour.value == "ardupilot":
            items.append(
                MissionItem(
                    0,
                    mav.MAV_FRAME_GLOBAL_INT,
                    mav.MAV_CMD_NAV_WAYPOINT,
                    (0, 0, 0, 0),
                    round(home[0] * 1e7),
                    round(home[1] * 1e7),
                    home[2],
                    1,
                    np.zeros(3),
                )
            )
        for wp in waypoints:
            lat, lon, alt = ned_to_geodetic(np.asarray(wp, dtype=float), home)
            x, y = round(float(lat) * 1e7), round(float(lon) * 1e7)
            z = float(alt) - home[2]
            frame = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            items.append(
                MissionItem(
                    len(items),
                    frame,
                    mav.MAV_CMD_NAV_WAYPOINT,
                    (0, 0, 0, 0),
                    x,
                    y,
                    z,
                    1,
                    self.stack.item_position(frame, x, y, z),
                )
            )
        return items


def _param_id(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]
