"""Fly an encounter live: the mock autopilot and the daemon in one event loop over UDP
loopback, faster than real time. Used by ``angleshift demo`` and the integration tests."""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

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
) -> LiveResult:
    """Fly ``mock_config``'s scenario with the daemon in the loop; return the truth and the
    decisions. ``until`` ends the flight early; ``during`` is called every sim step (a test's
    hook to interfere); ``progress`` about twice a wall-clock second."""
    truth = Truth()
    async with MockAutopilot(mock_config, speedup=speedup, record=record) as ap:
        host, port = ap.address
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
        stop = asyncio.Event()
        task = asyncio.create_task(daemon.run(stop))
        end = duration_s if duration_s is not None else mock_config.scenario.duration_s
        wall0 = time.monotonic()
        next_progress = wall0
        try:
            while ap.t_s < end:
                if until is not None and until(ap, daemon):
                    break
                if task.done():
                    task.result()  # the daemon died: raise its error
                if progress is not None and time.monotonic() >= next_progress:
                    progress(ap, daemon)
                    next_progress += 0.5
                await ap.run_for(0.2)
        finally:
            stop.set()
            await asyncio.wait_for(task, 10)
        return LiveResult(ap, daemon, truth, list(daemon.decisions or []), time.monotonic() - wall0)
