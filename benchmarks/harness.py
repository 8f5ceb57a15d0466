"""The benchmarks' flight: the mock autopilot, the relay of the fault tests (tests/relay.py) and
the daemon in one event loop, the mock flying a long racetrack mission.

Through the relay an intruder is sent at the ownship every ``every`` vehicle seconds, on a
head-on or crossing course that meets the vehicle where it would be 35 s later, and reported
by ADS-B at 2 Hz; ``background`` far tracks sit on a ring 3-12 km out, each reported once a
vehicle second. The intruders' positions are known exactly (straight lines), the ownship's are
the mock's own: the separation of each encounter is measured on those.
"""

from __future__ import annotations

import asyncio
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the fault tests' relay

from companion.offline.live import daemon_config_for
from companion.service.daemon import Daemon
from sitl_mock import MockAutopilot, mock_config_from_dict
from sitl_mock.config import DEFAULT_HOME
from sitl_mock.geodesy import ned_to_geodetic
from tests.relay import Relay

PROTECTED_M = 15.0
"""The ownship's 5 m and an intruder's 10 m."""
MEET_AFTER_S = 35.0
SPEED_M_S = 8.0
ADSB_FLAGS = (
    mav.ADSB_FLAGS_VALID_COORDS
    | mav.ADSB_FLAGS_VALID_ALTITUDE
    | mav.ADSB_FLAGS_VALID_HEADING
    | mav.ADSB_FLAGS_VALID_VELOCITY
)


def racetrack(minutes: float) -> list[list[float]]:
    """Waypoints (NED m, 30 m up) of a 3 km by 400 m racetrack, flown round as many times as
    ``minutes`` at 8 m/s need."""
    loop = [[3000.0, 0.0, -30.0], [3000.0, 400.0, -30.0], [0.0, 400.0, -30.0], [0.0, 0.0, -30.0]]
    return loop * (math.ceil(minutes * 60 * SPEED_M_S / 6800) + 1)


def scenario(minutes: float, flavour: str):
    data = {
        "name": "soak",
        "duration_s": minutes * 60 + 120,
        "velocity_time_constant_s": 0.3,
        "ownship": {"position_m": [0, 0, -30], "velocity_m_s": [8, 0, 0], "radius_m": 5},
        # The scenario's own intruder is parked 30 km out (out of the daemon's range); the
        # encounters are the relay's.
        "intruders": [{"id": "PARKED", "position_m": [30000, 0, -30], "velocity_m_s": [0, 0, 0]}],
        "limits": {
            "max_load_factor_g": 0.5,
            "max_speed_m_s": 12,
            "max_climb_rate_m_s": 3,
            "max_descent_rate_m_s": 2,
            "max_tangential_accel_m_s2": 3,
        },
        "avoidance": {"separation_margin_m": 10, "alert_horizon_s": 30},
        "mock": {"start": "airborne", "mission_m": racetrack(minutes)},
    }
    return mock_config_from_dict(data, flavour)


def adsb(icao: int, pos_m: np.ndarray, vel_m_s: np.ndarray) -> mav.MAVLink_adsb_vehicle_message:
    lat, lon, alt = ned_to_geodetic(pos_m, DEFAULT_HOME)
    heading = math.degrees(math.atan2(vel_m_s[1], vel_m_s[0])) % 360.0
    return mav.MAVLink_adsb_vehicle_message(
        icao,
        round(float(lat) * 1e7),
        round(float(lon) * 1e7),
        mav.ADSB_ALTITUDE_TYPE_GEOMETRIC,
        round(float(alt) * 1000),
        round(heading * 100) % 36000,
        round(float(np.hypot(vel_m_s[0], vel_m_s[1])) * 100),
        0,
        b"SOAK",
        mav.ADSB_EMITTER_TYPE_LIGHT,
        0,
        ADSB_FLAGS,
        1200,
    )


def background_frames(n: int, seed: int = 7) -> list[bytes]:
    """``n`` far, still tracks as ADSB_VEHICLE frames."""
    rng = np.random.default_rng(seed)
    codec = mav.MAVLink(None, 1, mav.MAV_COMP_ID_ADSB)
    frames = []
    for i in range(n):
        r, a = rng.uniform(3000, 12000), rng.uniform(0, 2 * math.pi)
        pos = np.array([1500 + r * math.cos(a), r * math.sin(a), -30 - rng.uniform(0, 200)])
        frames.append(adsb(0x200000 + i, pos, np.zeros(3)).pack(codec))
    return frames


@dataclass
class Encounter:
    icao: int
    start_s: float
    p0: np.ndarray
    v: np.ndarray
    closest_m: float = math.inf

    def position(self, t_s: float) -> np.ndarray:
        return self.p0 + self.v * (t_s - self.start_s)

    @property
    def end_s(self) -> float:
        return self.start_s + 2 * MEET_AFTER_S


@dataclass
class Intruders:
    """The intruders sent so far, and the closest each came."""

    encounters: list[Encounter] = field(default_factory=list)
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(11))

    def spawn(self, t_s: float, own_pos: np.ndarray, own_vel: np.ndarray) -> Encounter:
        """An intruder that meets the ownship where it will be MEET_AFTER_S from now."""
        speed = float(np.hypot(own_vel[0], own_vel[1]))
        heading = math.atan2(own_vel[1], own_vel[0]) if speed > 1 else self.rng.uniform(0, 6.3)
        meet = own_pos + np.array([*own_vel[:2], 0.0]) * MEET_AFTER_S
        crossing = self.rng.choice([math.pi, math.pi * 0.75, -math.pi * 0.75, math.pi / 2])
        course = heading + crossing
        v = SPEED_M_S * np.array([math.cos(course), math.sin(course), 0.0])
        offset = self.rng.uniform(-3.0, 3.0) * np.array([-math.sin(course), math.cos(course), 0])
        enc = Encounter(0xA10000 + len(self.encounters), t_s, meet - v * MEET_AFTER_S + offset, v)
        self.encounters.append(enc)
        return enc

    def sample(self, t_s: float, own_pos: np.ndarray) -> None:
        for e in self.encounters[-2:]:
            if e.start_s <= t_s <= e.end_s:
                e.closest_m = min(e.closest_m, float(np.linalg.norm(e.position(t_s) - own_pos)))


class Harness:
    """``async with Harness(...) as h: await h.fly(until_s)``: the flight, its encounters."""

    def __init__(
        self,
        minutes: float,
        speedup: float = 10.0,
        flavour: str = "px4",
        background: int = 200,
        every_s: float = 90.0,
    ) -> None:
        self.config = scenario(minutes, flavour)
        self.speedup = speedup
        self.every_s = every_s
        self.far = background_frames(background)
        self.intruders = Intruders()
        self.relay = Relay()
        self.mock: MockAutopilot | None = None
        self.daemon: Daemon | None = None
        self._task: asyncio.Task | None = None
        self._stop = asyncio.Event()
        self._codec = mav.MAVLink(None, 1, mav.MAV_COMP_ID_ADSB)
        self.next_spawn_s = 20.0

    async def __aenter__(self) -> Harness:
        self.mock = MockAutopilot(self.config, speedup=self.speedup)
        await self.mock.start()
        host, port = await self.relay.start(self.mock.address, lambda: self.mock.t_s)
        cfg = daemon_config_for(self.config)
        cfg = replace(cfg, connection=replace(cfg.connection, url=f"udpout:{host}:{port}"))
        self.daemon = Daemon(cfg)  # no decisions kept: the service as it runs
        self.mock.on_step = lambda mock: self.intruders.sample(mock.t_s, mock.vehicle.pos)
        self._task = asyncio.create_task(self.daemon.run(self._stop))
        self.relay.every(1.0, self._send_background)
        self.relay.every(0.5, self._report)
        return self

    async def __aexit__(self, *exc) -> None:
        self._stop.set()
        try:
            await asyncio.wait_for(self._task, 10)
        finally:
            await self.relay.close()
            await self.mock.stop()

    def _send_background(self) -> None:
        for i in range(0, len(self.far), 20):
            self.relay.send_raw(b"".join(self.far[i : i + 20]))

    def _report(self) -> None:
        t = self.mock.t_s
        for e in self.intruders.encounters[-2:]:
            if e.start_s <= t <= e.end_s:
                self.relay.send_raw(adsb(e.icao, e.position(t), e.v).pack(self._codec))

    async def fly(
        self, until: Callable[[], bool], each_second: Callable[[], None] | None = None
    ) -> None:
        """Fly, sending an encounter every ``every_s``, until ``until()``; ``each_second`` is
        called every vehicle second. The daemon's death is raised."""
        mock = self.mock
        while not until():
            await mock.run_for(1.0)
            if self._task.done():
                self._task.result()
            if mock.t_s >= self.next_spawn_s:
                self.intruders.spawn(mock.t_s, mock.vehicle.pos.copy(), mock.vehicle.vel.copy())
                self.next_spawn_s = mock.t_s + self.every_s
            if each_second is not None:
                each_second()

    def finished(self) -> list[Encounter]:
        """The encounters that are over."""
        return [e for e in self.intruders.encounters if e.end_s <= self.mock.t_s]

    def kept(self) -> list[Encounter]:
        return [e for e in self.finished() if e.closest_m >= PROTECTED_M]
