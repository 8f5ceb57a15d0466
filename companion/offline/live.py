"""Fly an encounter live: the mock autopilot and the daemon in one event loop over UDP
loopback, faster than real time. Used by ``angleshift demo`` and the integration tests."""

from __future__ import annotations

import asyncio
import contextlib
import math
import threading
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol

import numpy as np

from companion.core.avoider import Action, Decision
from companion.schema.scenario import parse_avoidance
from companion.service.config import CompanionConfig, ConnectionConfig
from companion.service.daemon import Daemon
from guidance.frames import heading_change_rad
from guidance.limits import VehicleLimits
from sitl_mock import MockAutopilot
from sitl_mock.config import MockConfig


@dataclass
class Truth:
    """The flight as the mock flew it, sampled every sim step."""

    t_s: list[float] = field(default_factory=list)
    own_pos_m: list[np.ndarray] = field(default_factory=list)
    own_vel_m_s: list[np.ndarray] = field(default_factory=list)
    obs_pos_m: list[np.ndarray] = field(default_factory=list)
    load_factor_g: list[float] = field(default_factory=list)
    mode: list[str] = field(default_factory=list)

    def arrays(self):
        return (
            np.array(self.t_s),
            np.array(self.own_pos_m),
            np.array(self.own_vel_m_s),
            np.array(self.obs_pos_m),
            np.array(self.load_factor_g),
        )


@dataclass
class LiveResult:
    mock: MockAutopilot
    daemon: Daemon
    truth: Truth
    decisions: list[Decision]
    wall_s: float

    @property
    def separation_m(self) -> np.ndarray:
        _, own, _, obs, _ = self.truth.arrays()
        return np.linalg.norm(obs - own[:, None, :], axis=-1)

    @property
    def protected_radius_m(self) -> np.ndarray:
        sc = self.mock.config.scenario
        return np.array([sc.ownship.radius_m + b.radius_m for b in sc.intruders])

    @property
    def min_separation_m(self) -> float:
        return float(self.separation_m.min())

    @property
    def max_load_factor_g(self) -> float:
        """Largest normal load factor while the vehicle flew the companion's setpoints (in
        OFFBOARD / GUIDED); the autopilot's own turns before and after are not ours."""
        ours = {"OFFBOARD", "GUIDED"}
        load = [
            g for g, m in zip(self.truth.load_factor_g, self.truth.mode, strict=True) if m in ours
        ]
        return float(max(load, default=0.0))

    @property
    def max_load_factor_overall_g(self) -> float:
        """Largest normal load factor of the whole flight (the autopilot's own turns too)."""
        return float(max(self.truth.load_factor_g, default=0.0))

    def episodes(self) -> list[tuple[float, float | None]]:
        """(take-over, hand-back) vehicle times of each avoidance."""
        out: list[tuple[float, float | None]] = []
        for d in self.decisions:
            if d.action is Action.TAKE_OVER and (not out or out[-1][1] is not None):
                out.append((d.t_s, None))
            elif d.action in (Action.RELEASE, Action.STOP) and out and out[-1][1] is None:
                out[-1] = (out[-1][0], d.t_s)
        return out

    @property
    def took_over(self) -> bool:
        return any(d.action is Action.TAKE_OVER for d in self.decisions)

    @property
    def handed_back(self) -> bool:
        return any(d.event.value == "handed_back" for d in self.decisions)

    def mission_resumed(self) -> bool:
        """Handed back to the mission, and a waypoint reached after that."""
        back = [d.t_s for d in self.decisions if d.event.value == "handed_back"]
        if not back:
            return False
        return any(t > back[-1] for t, _ in self.mock.reached) or (
            self.mock.stack.mission_current >= len(self.mock.stack.mission)
        )

    def avoiding_s(self) -> float:
        total = 0.0
        for start, end in self.episodes():
            total += (end if end is not None else self.mock.t_s) - start
        return total

    def heading_shift_rad(self) -> float:
        """Largest heading deviation flown from the heading at take-over, during the avoidance
        (rad, unsigned): ``guidance.frames.heading_change_rad`` of each sample."""
        t, _, vel, _, _ = self.truth.arrays()
        worst = 0.0
        for start, end in self.episodes():
            sel = np.flatnonzero((t >= start) & (t <= (end if end is not None else t[-1])))
            if not sel.size:
                continue
            v0 = vel[sel[0]]
            worst = max(worst, max(abs(heading_change_rad(v0, vel[i])) for i in sel))
        return worst

    def planned_shifts(self) -> list[tuple[str, float]]:
        """(turn word, planned heading shift rad) of each take-over: what the GCS was told."""
        return [
            (d.plan.turn_word, d.plan.heading_shift_rad)
            for d in self.decisions
            if d.action is Action.TAKE_OVER and d.plan is not None
        ]

    def track_ids(self) -> list[str]:
        """Each intruder's id as the service knows it (its ICAO address in hex, or MAV<id>
        for one reported as another MAVLink system), in the scenario's order."""
        return [
            f"MAV{i.system_id}" if i.report == "system" else f"{i.icao:06X}"
            for i in self.mock.traffic.intruders
        ]


def daemon_config_for(mock: MockConfig, base: CompanionConfig | None = None) -> CompanionConfig:
    """A daemon configuration matching the scenario's vehicle (limits, radii) and its
    ``avoidance:`` section: the keys the file gives replace ``base``'s, the rest stay.

    The mock reads the vehicle and the traffic; the scenario's ``avoidance:`` section is the
    companion's, carried unread by the mock, and is validated here by the companion's reader.
    The tracks get the largest intruder's radius (ADS-B carries none). Raises ScenarioError
    (one line) for a bad ``avoidance:`` section."""
    sc = mock.scenario
    base = base or CompanionConfig()
    radius = max((b.radius_m for b in sc.intruders), default=base.avoidance.intruder_radius_m)
    given = mock.companion_sections.get("avoidance") or {}
    av = parse_avoidance(given)
    lim = sc.limits
    limits = VehicleLimits(
        max_load_factor_g=lim.max_load_factor_g,
        max_speed_m_s=lim.max_speed_m_s,
        min_speed_m_s=lim.min_speed_m_s,
        max_climb_rate_m_s=lim.max_climb_rate_m_s,
        max_descent_rate_m_s=lim.max_descent_rate_m_s,
        max_tangential_accel_m_s2=lim.max_tangential_accel_m_s2,
    )
    return replace(
        base,
        vehicle=replace(
            base.vehicle,
            frame=mock.airframe.frame.value,
            radius_m=sc.ownship.radius_m,
            velocity_time_constant_s=mock.airframe.time_constant_s,
            max_bank_deg=math.degrees(mock.airframe.max_bank_rad),
        ),
        limits=limits,
        avoidance=replace(
            base.avoidance,
            intruder_radius_m=radius,
            **{key: getattr(av, key) for key in given},
        ),
    )


class Route(Protocol):
    """Something between the mock and the daemon (a relay in the tests): told where the mock
    listens and how to read the vehicle's time, it gives the address the daemon sends to."""

    async def start(
        self, upstream: tuple[str, int], vehicle_time: Callable[[], float]
    ) -> tuple[str, int]: ...

    async def close(self) -> None: ...


@dataclass
class Flight:
    """A live flight in progress, as a test's script sees it: the mock flying now (a new one
    after ``restart_mock``), the daemon, the truth so far."""

    mock: MockAutopilot
    daemon: Daemon
    truth: Truth
    on_step: Callable[[MockAutopilot], None]
    restarts: int = 0
    threaded: bool = False

    async def wait_until(self, predicate: Callable[[], bool], timeout_s: float = 60.0) -> None:
        """Wait until ``predicate()`` holds (checked every couple of wall milliseconds), or
        raise TimeoutError after ``timeout_s`` of sim time."""
        deadline = self.mock.t_s + timeout_s
        while not predicate():
            if self.mock.t_s > deadline:
                raise TimeoutError(f"not met within {timeout_s} s of sim time")
            await asyncio.sleep(0.002)

    async def restart_mock(self) -> MockAutopilot:
        """The mock process restarts mid-flight: this mock stops and a new one starts on its
        address. The new autopilot boots (boot clock from zero, its starting mode and stream
        rates, no setpoint, no peer until the daemon speaks), while the vehicle and the traffic
        fly on from where they were and sim time goes on."""
        if self.threaded:
            raise NotImplementedError("restart_mock: not with the mock in a thread of its own")
        old = self.mock
        host, port = old.address
        new = MockAutopilot(old.config, connect=[f"udpin:{host}:{port}"], speedup=old.speedup)
        # The physics are not the process: the same vehicle and traffic fly on.
        new.stack.vehicle = old.stack.vehicle
        new.stack.hold_point = old.vehicle.pos.copy()
        new.traffic = old.traffic
        new.t_s = new.boot_t0_s = old.t_s
        new.reached = old.reached
        new.on_step = self.on_step
        # The flight waits on the new mock from now on: a wait begun on the old one while it
        # stops would never end.
        self.mock = new
        await old.stop()
        await new.start()
        self.restarts += 1
        return new


class MockThread:
    """A MockAutopilot flying in a thread with its own event loop (``async with`` gives it): the
    vehicle and its autopilot go on while the daemon's loop is stalled, as they would in a
    process of their own."""

    def __init__(self, config: MockConfig, speedup: float, record: str | Path | None) -> None:
        self.args = (config, speedup, record)
        self.mock: MockAutopilot | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread = threading.Thread(target=self._run, name="sitl_mock", daemon=True)

    async def __aenter__(self) -> MockAutopilot:
        self._thread.start()
        await asyncio.to_thread(self._ready.wait)
        if self._error is not None:
            raise self._error
        return self.mock

    async def __aexit__(self, *exc) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        await asyncio.to_thread(self._thread.join, 10.0)

    def _run(self) -> None:
        config, speedup, record = self.args

        async def fly() -> None:
            self._loop, self._stop = asyncio.get_running_loop(), asyncio.Event()
            try:
                self.mock = MockAutopilot(config, speedup=speedup, record=record)
                await self.mock.start()
            except BaseException as exc:  # told to the caller's thread, raised there
                self._error = exc
                return
            finally:
                self._ready.set()
            try:
                await self._stop.wait()
            finally:
                await self.mock.stop()

        asyncio.run(fly())


async def fly_live(
    mock_config: MockConfig,
    speedup: float = 10.0,
    config: CompanionConfig | None = None,
    record: str | Path | None = None,
    duration_s: float | None = None,
    until: Callable[[MockAutopilot, Daemon], bool] | None = None,
    during: Callable[[MockAutopilot, Daemon], None] | None = None,
    progress: Callable[[MockAutopilot, Daemon], None] | None = None,
    notifier=None,
    via: Route | None = None,
    script: Callable[[Flight], Awaitable[None]] | None = None,
    mock_thread: bool = False,
) -> LiveResult:
    """Fly ``mock_config``'s scenario with the daemon in the loop; return the truth and the
    decisions. ``until`` ends the flight early; ``during`` is called every sim step (a test's
    hook to interfere; in the mock's thread with ``mock_thread``); ``progress`` about twice a
    wall-clock second. ``via`` puts a route (a relay) between the mock and the daemon;
    ``script`` runs beside the flight with its ``Flight`` (to wait for a moment and interfere
    then, restart the mock among others). ``mock_thread`` flies the mock in a thread of its
    own instead of the daemon's event loop, so that a stall of that loop stalls only the
    daemon (and a route)."""
    truth = Truth()
    async with contextlib.AsyncExitStack() as stack:
        ap = await stack.enter_async_context(
            MockThread(mock_config, speedup, record)
            if mock_thread
            else MockAutopilot(mock_config, speedup=speedup, record=record)
        )
        host, port = ap.address
        flight: Flight | None = None
        if via is not None:
            host, port = await via.start((host, port), lambda: flight.mock.t_s)
            stack.push_async_callback(via.close)
        cfg = daemon_config_for(mock_config, config)
        cfg = replace(
            cfg,
            connection=replace(
                cfg.connection if config else ConnectionConfig(), url=f"udpout:{host}:{port}"
            ),
        )
        daemon = Daemon(cfg, record_decisions=True, notifier=notifier)

        def sample(mock: MockAutopilot) -> None:
            v = mock.vehicle
            truth.t_s.append(mock.t_s)
            truth.own_pos_m.append(v.pos.copy())
            truth.own_vel_m_s.append(v.vel.copy())
            truth.obs_pos_m.append(np.array([i.position_m for i in mock.traffic.intruders]))
            truth.load_factor_g.append(v.load_factor_g)
            truth.mode.append(mock.mode)
            if during is not None:
                during(mock, daemon)

        ap.on_step = sample
        flight = Flight(ap, daemon, truth, sample, threaded=mock_thread)
        if not mock_thread:
            # A restarted mock is stopped by the flight, not by the context that started it.
            stack.push_async_callback(lambda: flight.mock.stop())
        stop = asyncio.Event()
        task = asyncio.create_task(daemon.run(stop))
        side = asyncio.create_task(script(flight)) if script is not None else None
        end = duration_s if duration_s is not None else mock_config.scenario.duration_s
        wall0 = time.monotonic()
        next_progress = wall0
        try:
            while flight.mock.t_s < end:
                mock = flight.mock
                if until is not None and until(mock, daemon):
                    break
                for t in (task, side):
                    if t is not None and t.done():
                        t.result()  # the daemon or the script died: raise its error
                if progress is not None and time.monotonic() >= next_progress:
                    progress(mock, daemon)
                    next_progress += 0.5
                if mock_thread:
                    await asyncio.sleep(0.2 / speedup)
                    continue
                # A task, so that a mock stopped by a restart ends the wait, not the flight.
                waiting = asyncio.ensure_future(mock.run_for(0.2))
                try:
                    await asyncio.wait({waiting})
                finally:
                    waiting.cancel()
        finally:
            if side is not None:
                side.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await side
            stop.set()
            await asyncio.wait_for(task, 10)
        return LiveResult(
            flight.mock, daemon, truth, list(daemon.decisions or []), time.monotonic() - wall0
        )
