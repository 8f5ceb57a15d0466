"""Fast closed-loop encounter simulator: fixed step, ownship point mass, scripted intruders.

The ownship tracks the velocity command of its controller within its limits
(``guidance.vehicle_model.track_velocity_1``: load factor, tangential acceleration, speed band
and vertical rates, first-order or dead-beat response). Intruders fly straight, or turn and
climb as their scripted manoeuvres say, or, equipped, by a controller of their own (a pilot)
that sees the ownship and the other intruders as its traffic, with the same vehicle model. The
applied acceleration is recorded, so the load factor reported is the one the vehicle actually
pulled.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from guidance.limits import model_limits
from guidance.scenario import Body, Scenario
from guidance.vehicle_model import ModelLimits, track_velocity_rows


@dataclass(frozen=True)
class ControlOutput:
    """What a controller returns each step."""

    velocity_cmd_m_s: NDArray[np.float64]
    """Velocity command, NED m/s."""
    phase: str
    """A label for the step (recorded in the result)."""
    sight_angle_rad: float | None = None
    """The guidance law's sight angle to its aim point, if one is being flown."""
    psi_cmd_rad: float | None = None


Controller = Callable[[float, NDArray, NDArray, NDArray, NDArray], ControlOutput]
"""(t_s, own_pos_m, own_vel_m_s, obs_pos_m (K,3), obs_vel_m_s (K,3)) -> ControlOutput."""


BatchDecide = Callable[
    [float, Sequence[int], NDArray, NDArray, NDArray, NDArray], Sequence[ControlOutput]
]
"""(t_s, encounters, own_pos_m (N,3), own_vel_m_s (N,3), obs_pos_m (R,3), obs_vel_m_s (R,3))
-> one ControlOutput per encounter: a group of controllers stepped together, from the batch's
whole arrays (encounter e's intruders are its rows of obs_*). A controller class offers one
through ``batch(controllers: {e: controller}, spans: {e: slice}) -> BatchDecide``; each of its
outputs must be what the controller alone would have returned."""


@dataclass(frozen=True)
class SimResult:
    """Time histories of one run; time along the first axis, tracks along the second."""

    scenario: Scenario
    t_s: NDArray[np.float64]
    own_pos_m: NDArray[np.float64]
    own_vel_m_s: NDArray[np.float64]
    own_accel_m_s2: NDArray[np.float64]
    cmd_vel_m_s: NDArray[np.float64]
    obs_pos_m: NDArray[np.float64]
    obs_vel_m_s: NDArray[np.float64]
    load_factor_g: NDArray[np.float64]
    """Normal load factor actually applied (acceleration normal to velocity, g)."""
    demand_load_factor_g: NDArray[np.float64]
    """Normal load factor the command asked of the vehicle (through its response), before the
    vehicle's own limits: what a controller demands, where ``load_factor_g`` is what it got."""
    separation_m: NDArray[np.float64]
    phase: tuple[str, ...]
    theta_rad: NDArray[np.float64]
    """Sight angle to the aim point while an engagement is active (NaN otherwise)."""
    psi_cmd_rad: NDArray[np.float64]
    controller: object

    @property
    def min_separation_m(self) -> float:
        return float(self.separation_m.min())

    @property
    def max_load_factor_g(self) -> float:
        return float(self.load_factor_g.max())


def intruder_velocity(body: Body, velocity_m_s: NDArray, t_s: float, dt_s: float) -> NDArray:
    """The intruder's velocity after a step from t_s, per its scripted manoeuvres."""
    v = velocity_m_s
    for m in body.manoeuvres:
        if m.start_s <= t_s < m.start_s + m.duration_s:
            a = m.turn_rate_rad_s * dt_s
            c, s = np.cos(a), np.sin(a)
            v = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])
            if m.climb_rate_m_s is not None:
                v[2] = -m.climb_rate_m_s
            if m.accel_m_s2:
                speed = float(np.hypot(v[0], v[1]))
                lo, hi = m.speed_band_m_s
                new = min(max(speed + m.accel_m_s2 * dt_s, lo), hi)
                if speed > 1e-9:
                    v = np.array([v[0] * new / speed, v[1] * new / speed, v[2]])
    return v


def simulate(scenario: Scenario, controller: Controller) -> SimResult:
    """Fly the scenario closed-loop with ``controller``; returns the time histories."""
    return simulate_batch([scenario], [controller])[0]


def _batch_check(scenarios: Sequence[Scenario]) -> None:
    first = scenarios[0]
    for sc in scenarios[1:]:
        for name in ("step_s", "limits", "velocity_time_constant_s"):
            if getattr(sc, name) != getattr(first, name):
                raise ValueError(
                    f"simulate_batch: scenario '{sc.name}' has {name} = {getattr(sc, name)!r}, "
                    f"'{first.name}' has {getattr(first, name)!r}: a batch shares its vehicle "
                    "model; fly them in separate batches"
                )


def simulate_batch(
    scenarios: Sequence[Scenario],
    controllers: Sequence[Controller],
    pilots: Sequence[Mapping[int, Controller]] | None = None,
) -> list[SimResult]:
    """Fly several scenarios side by side, each with its own controller.

    The ownships' vehicle step is one vectorised call for the whole batch (the per-call cost
    of the vehicle model dominates a single small run); each controller still sees only its
    own encounter. The scenarios must share the step, the limits and the velocity response.
    Results are the same as flying each one alone with :func:`simulate`.

    ``pilots[e]`` maps an intruder of encounter ``e`` (its index) to the controller that flies
    it: it is called as a controller is, from that intruder, with the ownship then the other
    intruders (in order) as its traffic, and its command is flown with the same vehicle model.
    """
    if len(scenarios) != len(controllers):
        raise ValueError(
            f"simulate_batch: {len(scenarios)} scenarios but {len(controllers)} controllers"
        )
    if not scenarios:
        return []
    _batch_check(scenarios)
    first = scenarios[0]
    dt = first.step_s
    n = len(scenarios)
    steps = [round(sc.duration_s / dt) for sc in scenarios]
    last = max(steps)
    # Every intruder of the batch in one array; encounter e owns rows span[e].
    counts = [len(sc.intruders) for sc in scenarios]
    edges = np.concatenate([[0], np.cumsum(counts)]).astype(int)
    span = [slice(int(edges[e]), int(edges[e + 1])) for e in range(n)]
    bodies = [b for sc in scenarios for b in sc.intruders]
    own_p = np.array([sc.ownship.position_m for sc in scenarios], dtype=float)
    own_v = np.array([sc.ownship.velocity_m_s for sc in scenarios], dtype=float)
    obs_p = np.array([b.position_m for b in bodies], dtype=float).reshape(-1, 3)
    obs_v = np.array([b.velocity_m_s for b in bodies], dtype=float).reshape(-1, 3)
    manoeuvring = [j for j, b in enumerate(bodies) if b.manoeuvres]
    # Intruders flown by their own controllers: (encounter, row in the batch, controller).
    piloted = [
        (e, int(edges[e]) + k, ctl)
        for e, by_index in enumerate(pilots or [{}] * n)
        for k, ctl in sorted(by_index.items())
    ]
    piloting = _Pilots(piloted, span, n) if piloted else None

    pos_h = np.empty((last + 1, n, 3))
    vel_h = np.empty((last + 1, n, 3))
    acc_h = np.zeros((last + 1, n, 3))
    cmd_h = np.empty((last + 1, n, 3))
    obs_ph = np.empty((last + 1, len(bodies), 3))
    obs_vh = np.empty((last + 1, len(bodies), 3))
    load_h = np.zeros((last + 1, n))
    demand_h = np.zeros((last + 1, n))
    theta_h = np.full((last + 1, n), np.nan)
    psi_h = np.full((last + 1, n), np.nan)
    phases: list[list[str]] = [[] for _ in range(n)]
    cmd = np.empty((n, 3))
    lim = model_limits(first.limits)
    tau = float(first.velocity_time_constant_s)
    dt = float(dt)

    groups = _batched(controllers, span)
    grouped = {e for members, _ in groups for e in members}
    alone = [e for e in range(n) if e not in grouped]

    for i in range(last + 1):
        t = i * dt
        outputs: list[tuple[int, ControlOutput]] = []
        for members, decide in groups:
            live = [e for e in members if i <= steps[e]]
            if live:
                outputs.extend(zip(live, decide(t, live, own_p, own_v, obs_p, obs_v), strict=True))
        for e in alone:
            if i <= steps[e]:
                sl = span[e]
                out = controllers[e](t, own_p[e].copy(), own_v[e].copy(), obs_p[sl], obs_v[sl])
                outputs.append((e, out))
        for e in range(n):
            if i > steps[e]:
                cmd[e] = own_v[e]  # finished: coast (trimmed from its result)
        for e, out in outputs:
            cmd[e] = out.velocity_cmd_m_s
            phases[e].append(out.phase)
            if out.sight_angle_rad is not None:
                theta_h[i, e] = out.sight_angle_rad
                psi_h[i, e] = out.psi_cmd_rad if out.psi_cmd_rad is not None else np.nan
        pos_h[i], vel_h[i], cmd_h[i] = own_p, own_v, cmd
        obs_ph[i], obs_vh[i] = obs_p, obs_v
        if i == last:
            break
        if not np.all(np.isfinite(cmd)):
            bad = int(np.flatnonzero(~np.isfinite(cmd).all(axis=1))[0])
            raise ValueError(
                f"scenario '{scenarios[bad].name}': velocity command {cmd[bad].tolist()} at "
                f"t = {t:g} s is not finite"
            )
        # The whole batch's vehicle step in one compiled call: the same functions the
        # synthesis' prediction flies (guidance.vehicle_model).
        own_v, acc_h[i], _, load = track_velocity_rows(own_v, cmd, dt, lim, tau)
        load_h[i], demand_h[i] = load[:, 0], load[:, 1]
        own_p = own_p + own_v * dt
        if manoeuvring:
            obs_v = obs_v.copy()
            for j in manoeuvring:
                obs_v[j] = intruder_velocity(bodies[j], obs_v[j], t, dt)
        if piloting is not None:
            obs_v = obs_v.copy()
            obs_v[piloting.rows] = piloting.velocities(
                i, steps, t, pos_h[i], vel_h[i], obs_ph[i], obs_vh[i], dt, lim, tau
            )
        obs_p = obs_p + obs_v * dt

    results = []
    for e, sc in enumerate(scenarios):
        m = steps[e] + 1
        sl = span[e]
        o_p, o_v = obs_ph[:m, sl], obs_vh[:m, sl]
        sep = np.linalg.norm(o_p - pos_h[:m, e, None, :], axis=-1)
        results.append(
            SimResult(
                scenario=sc,
                t_s=np.arange(m, dtype=np.float64) * dt,
                own_pos_m=pos_h[:m, e].copy(),
                own_vel_m_s=vel_h[:m, e].copy(),
                own_accel_m_s2=_last_zero(acc_h[:m, e]),
                cmd_vel_m_s=cmd_h[:m, e].copy(),
                obs_pos_m=o_p.copy(),
                obs_vel_m_s=o_v.copy(),
                load_factor_g=_last_zero(load_h[:m, e]),
                demand_load_factor_g=_last_zero(demand_h[:m, e]),
                separation_m=sep,
                phase=tuple(phases[e]),
                theta_rad=theta_h[:m, e].copy(),
                psi_cmd_rad=psi_h[:m, e].copy(),
                controller=controllers[e],
            )
        )
    return results


def _batched(
    controllers: Sequence[Controller], span: Sequence[slice]
) -> list[tuple[list[int], BatchDecide]]:
    """The controllers whose class decides a batch together (a ``batch`` classmethod), by
    class: each group's encounters and its decide function."""
    by_class: dict[type, list[int]] = {}
    for e, ctl in enumerate(controllers):
        if callable(getattr(type(ctl), "batch", None)):
            by_class.setdefault(type(ctl), []).append(e)
    groups = []
    for cls, members in by_class.items():
        make = cls.batch  # type: ignore[attr-defined]  # the classmethod found above
        groups.append(
            (members, make({e: controllers[e] for e in members}, {e: span[e] for e in members}))
        )
    return groups


class _Pilots:
    """The piloted intruders of a batch: each one's controller asked at every step from where
    it is, with its encounter's ownship then the other intruders (in order) as its traffic;
    the controllers whose class decides a batch together (``_batched``) asked together."""

    def __init__(
        self, piloted: list[tuple[int, int, Controller]], span: list[slice], ownships: int
    ) -> None:
        self.piloted = piloted
        self.rows = np.array([row for _, row, _ in piloted], dtype=np.int64)
        # Each pilot's traffic as rows of one array gathered from the ownships' (first) and the
        # intruders' states: pilot n's rows are spans[n], its encounter's ownship first.
        gather: list[int] = []
        spans: list[slice] = []
        for e, row, _ in piloted:
            start = len(gather)
            gather.append(e)
            gather.extend(ownships + r for r in range(span[e].start, span[e].stop) if r != row)
            spans.append(slice(start, len(gather)))
        self.gather = np.array(gather, dtype=np.int64)
        self.spans = spans
        controllers = [ctl for _, _, ctl in piloted]
        self.controllers = controllers
        self.groups = _batched(controllers, spans)
        grouped = {n for members, _ in self.groups for n in members}
        self.alone = [n for n in range(len(piloted)) if n not in grouped]

    def velocities(
        self,
        i: int,
        steps: list[int],
        t_s: float,
        own_p: NDArray,
        own_v: NDArray,
        obs_p: NDArray,
        obs_v: NDArray,
        dt_s: float,
        lim: ModelLimits,
        tau_s: float,
    ) -> NDArray[np.float64]:
        """The piloted intruders' velocities after step ``i`` (at ``t_s``) of the batch's
        ownships (N, 3) and intruders (R, 3), NED m and m/s; a pilot whose encounter is over
        coasts."""
        cmds = obs_v[self.rows].copy()
        live = {n for n, (e, _, _) in enumerate(self.piloted) if i <= steps[e]}
        if live:
            traffic_p = np.concatenate([own_p, obs_p])[self.gather]
            traffic_v = np.concatenate([own_v, obs_v])[self.gather]
            pilot_p, pilot_v = obs_p[self.rows], obs_v[self.rows]
            for members, decide in self.groups:
                asked = [n for n in members if n in live]
                if asked:
                    outs = decide(t_s, asked, pilot_p, pilot_v, traffic_p, traffic_v)
                    for n, out in zip(asked, outs, strict=True):
                        cmds[n] = out.velocity_cmd_m_s
            for n in self.alone:
                if n in live:
                    sl = self.spans[n]
                    out = self.controllers[n](
                        t_s, pilot_p[n].copy(), pilot_v[n].copy(), traffic_p[sl], traffic_v[sl]
                    )
                    cmds[n] = out.velocity_cmd_m_s
        velocity, _, _, _ = track_velocity_rows(obs_v[self.rows], cmds, dt_s, lim, tau_s)
        return velocity


def _last_zero(values: NDArray) -> NDArray[np.float64]:
    """A per-step history whose last sample (no step taken from it) reads 0, as when flown
    alone."""
    out = values.copy()
    out[-1] = 0.0
    return out
