"""The avoider flown in ``guidance.sim``: the same decision code as the daemon, with the
simulator standing in for the autopilot (it takes and gives back the vehicle at once)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from companion.core.avoider import Action, AvoiderState, Decision, State, quiet, step, watch
from companion.core.scene import Ownship, Scene, TrackSource, VehicleStatus
from companion.core.settings import AvoiderConfig
from companion.schema import mapping
from guidance.limits import shape_command
from guidance.scenario import Scenario
from guidance.sim import ControlOutput, SimResult, simulate
from guidance.track_filter import approach_widening_m, gauge_rows, new_gauges

MISSION_MODE = "MISSION"
COMPANION_MODE = "OFFBOARD"


def avoider_config(scenario: Scenario) -> AvoiderConfig:
    """The avoider's settings a scenario describes (``companion.schema.mapping``, as for the
    service)."""
    # The implied acceleration of a setpoint is judged through the vehicle's response; a
    # dead-beat vehicle responds within one step.
    tau = max(scenario.velocity_time_constant_s, scenario.step_s)
    return mapping.avoider_config(scenario.avoidance, scenario.limits, velocity_time_constant_s=tau)


class HeldTracks(NamedTuple):
    """The intruders one avoider's scene holds (``SimAutopilot.held``): the Scene's fields."""

    ids: tuple[str, ...]
    radius_m: NDArray[np.float64]
    uncertainty_m: NDArray[np.float64] | None
    acceleration_m_s2: NDArray[np.float64]
    turn_rate_rad_s: NDArray[np.float64] | None
    sources: tuple[TrackSource, ...]
    numbers: tuple[int, ...]


@dataclass
class SimAutopilot:
    """The avoider against the simulator: a vehicle flying its mission (the scenario's
    cruise velocity) that the companion can take and give back."""

    scenario: Scenario
    config: AvoiderConfig
    mode: str = MISSION_MODE
    state: AvoiderState = field(default_factory=AvoiderState)
    decisions: list[Decision] = field(default_factory=list)
    commanding: list[bool] = field(default_factory=list)
    """Per step: the companion's setpoint was flown (not the mission's)."""
    _last_cmd: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        sc = self.scenario
        self._ids = tuple(b.id for b in sc.intruders)
        self._radius = np.array([sc.ownship.radius_m + b.radius_m for b in sc.intruders])
        self._sources = (TrackSource.SIMULATED,) * len(self._ids)
        self._numbers = tuple(range(1, len(self._ids) + 1))
        self._all_rows = np.arange(len(self._ids), dtype=np.int64)
        # The mission as the service knows it (``companion.core.pipeline``): the course to the
        # next item, and the speed of the autopilot's mission parameter, which a fixed-wing's
        # autopilot does not give (it flies its airspeed).
        cruise = np.asarray(sc.ownship.velocity_m_s, dtype=float)
        speed = float(np.linalg.norm(cruise))
        self._mission_course = cruise / speed if speed > 0 else None
        self._mission_speed = None if sc.limits.min_speed_m_s > 0 else speed
        # Each intruder's manoeuvre as the receiver measures it from the velocities it is
        # given (guidance.track_filter.gauge_rows, as the service's world does per track).
        self.gauge = new_gauges(len(self._ids))

    def observe(
        self, t_s: float, obs_vel: NDArray[np.float64], rows: NDArray[np.int64] | None = None
    ) -> NDArray[np.float64]:
        """Read this step's intruder velocities (NED m/s; ``rows``: which intruders, None all)
        into the manoeuvre gauges; their measured accelerations, m/s^2. Reading the same step
        twice changes nothing."""
        idx = self._all_rows if rows is None else np.asarray(rows, dtype=np.int64)
        gauge_rows(self.gauge, idx, t_s, obs_vel)
        return self.gauge[idx, 3]

    def __call__(
        self, t_s, own_pos, own_vel, obs_pos, obs_vel, rows=None, widening_m=None
    ) -> ControlOutput:
        """One decision; ``rows`` are the intruders ``obs_pos``/``obs_vel`` hold (None: all),
        each one's protected radius widened by ``widening_m`` (m) for its uncertainty, as a
        receiver holds them (``companion.evaluation.sensed``)."""
        held = self.held(t_s, own_pos, own_vel, obs_pos, obs_vel, rows, widening_m)
        # The simulator replaces (never mutates) its arrays between steps: no copies needed.
        scene = Scene(
            t_s=t_s,
            # The simulated ground is z = 0: the height above home is -z.
            ownship=Ownship(t_s, own_pos, own_vel, height_m=-float(own_pos[2])),
            vehicle=VehicleStatus(
                armed=True,
                landed=False,
                mode=self.mode,
                companion_mode=self.mode == COMPANION_MODE,
                setpoint_gap_s=0.0,
                # The mission is known, as the service knows it from the autopilot: its course
                # is the scenario's cruise velocity (what the simulated autopilot flies in its
                # mission mode).
                mission_mode=MISSION_MODE,
                mission_course=self._mission_course,
                mission_speed_m_s=self._mission_speed,
            ),
            ids=held.ids,
            position_m=obs_pos,
            velocity_m_s=obs_vel,
            radius_m=held.radius_m,
            uncertainty_m=held.uncertainty_m,
            acceleration_m_s2=held.acceleration_m_s2,
            turn_rate_rad_s=held.turn_rate_rad_s,
            sources=held.sources,
            numbers=held.numbers,
        )
        decision, self.state = step(scene, self.state, self.config)
        return self._fly(decision)

    def held(
        self, t_s, own_pos, own_vel, obs_pos, obs_vel, rows=None, widening_m=None
    ) -> HeldTracks:
        """The intruders ``rows`` (None: all) as the avoider's scene holds them at ``t_s``:
        their protected radii, widened by ``widening_m`` (m) and by their velocity's error until
        the closest approach when the tracks are uncertain, else their manoeuvres measured (the
        gauges read: reading the same step twice changes nothing)."""
        cfg = self.config
        ids, radius, sources, numbers = self._ids, self._radius, self._sources, self._numbers
        if rows is not None and len(rows) != len(ids):
            ids = tuple(ids[i] for i in rows)
            radius = radius[rows]
            sources = (TrackSource.SIMULATED,) * len(ids)
            numbers = tuple(numbers[i] for i in rows)
        if widening_m is not None and not cfg.tracks.exact:
            # Widened by each track's uncertainty, as the service's world widens it (its
            # velocity's error until the closest approach too); that uncertainty stands for
            # the manoeuvre too (the whole alert margin: no gauge read).
            uncertainty = np.asarray(widening_m, dtype=float) + approach_widening_m(
                obs_pos, obs_vel, own_pos, own_vel, cfg.tracks
            )
            return HeldTracks(
                ids,
                radius + uncertainty,
                uncertainty,
                np.full(len(ids), np.inf),
                None,
                sources,
                numbers,
            )
        acceleration = self.observe(t_s, obs_vel, rows)
        turn_rate = self.gauge[self._all_rows if rows is None else rows, 5]
        return HeldTracks(ids, radius, None, acceleration, turn_rate, sources, numbers)

    @classmethod
    def batch(cls, controllers: Mapping[int, SimAutopilot], spans: Mapping[int, slice]) -> Watching:
        """The controllers of one simulated batch (by encounter) decided together
        (``guidance.sim.simulate_batch``): their watching ticks in one call."""
        return Watching(controllers, spans)

    def _fly(self, decision: Decision) -> ControlOutput:
        """What the simulated autopilot flies on ``decision`` (this step's, recorded)."""
        sc = self.scenario
        self.decisions.append(decision)
        # The simulated autopilot obeys at once.
        if decision.action is Action.TAKE_OVER:
            self.mode = COMPANION_MODE
        elif decision.action is Action.HAND_BACK and decision.restore_mode:
            self.mode = decision.restore_mode
        elif decision.action is Action.STOP:
            self.mode = "POSCTL"
        if self.mode == COMPANION_MODE and decision.velocity_cmd_m_s is not None:
            cmd = decision.velocity_cmd_m_s
            staged = self.config.shapes_commands  # the compared logics send theirs as given
            if staged and self._last_cmd is not None and self.commanding and self.commanding[-1]:
                # The setpoint stage the session applies: a step from the last setpoint
                # within the limits over one period (companion.core.session).
                cmd = shape_command(cmd, self._last_cmd, self.config.limits, sc.step_s)
        elif self.mode == COMPANION_MODE and self._last_cmd is not None:
            cmd = self._last_cmd
        elif self.mode == "POSCTL":
            cmd = np.zeros(3)
        else:
            cmd = sc.ownship.velocity_m_s  # the mission
        self._last_cmd = np.asarray(cmd, dtype=float)
        self.commanding.append(self.mode == COMPANION_MODE)
        return ControlOutput(
            self._last_cmd, decision.state.value, decision.sight_angle_rad, decision.psi_cmd_rad
        )

    @property
    def handed_back(self) -> bool:
        return (
            any(d.action is Action.HAND_BACK for d in self.decisions) and self.mode == MISSION_MODE
        )

    def plans(self) -> list[Decision]:
        """The decisions that took the vehicle or re-planned, in order."""
        return [d for d in self.decisions if d.action in (Action.TAKE_OVER, Action.REPLAN)]

    def final_plan(self, first: Decision):
        """The plan of ``first`` as it stood last (with the time B was reached)."""
        plan = first.plan
        for d in self.decisions:
            if d.plan is not None and d.plan.start_s == first.plan.start_s:
                plan = d.plan
        return plan

    def avoiding_s(self) -> float:
        """Time the companion had the vehicle (one decision per simulator step)."""
        steps = sum(d.state in (State.AVOIDING, State.RECOVERING) for d in self.decisions)
        return steps * self.scenario.step_s


class Watching:
    """Avoiders flown side by side in ``guidance.sim.simulate_batch``: the ticks that can only
    be quiet watches are decided for all of them in one call (``companion.core.avoider.watch``),
    the others one by one through ``step``, as each alone would be."""

    def __init__(self, controllers: Mapping[int, SimAutopilot], spans: Mapping[int, slice]):
        self.controllers = dict(controllers)
        self.spans = dict(spans)
        size = max((sl.stop for sl in self.spans.values()), default=0)
        n = max(self.controllers, default=-1) + 1
        self.radius_m = np.zeros(size)
        self.first = np.zeros(n, dtype=np.int64)
        self.stop = np.zeros(n, dtype=np.int64)
        for e, ctl in self.controllers.items():
            sl = self.spans[e]
            self.radius_m[sl] = ctl._radius
            self.first[e], self.stop[e] = sl.start, sl.stop
        # Every controller's gauges as rows of one array (each keeps a view of its own rows),
        # so that the batch reads all of a step's velocities in one call.
        self.gauge = new_gauges(size)
        self._rows = np.arange(size, dtype=np.int64)
        for e, ctl in self.controllers.items():
            sl = self.spans[e]
            self.gauge[sl] = ctl.gauge
            ctl.gauge = self.gauge[sl]

    def __call__(
        self,
        t_s: float,
        encounters: Sequence[int],
        own_pos: NDArray[np.float64],
        own_vel: NDArray[np.float64],
        obs_pos: NDArray[np.float64],
        obs_vel: NDArray[np.float64],
    ) -> list[ControlOutput]:
        """One step of ``encounters`` (the batch's indices) from the batch's arrays: ownships
        (N, 3) and every intruder (R, 3), NED m and m/s."""
        ctls = [self.controllers[e] for e in encounters]
        decided: list[Decision | None] = [None] * len(ctls)
        quiet_ones = [j for j, c in enumerate(ctls) if quiet(c.state)]
        if quiet_ones:
            rows = np.array([encounters[j] for j in quiet_ones], dtype=np.int64)
            # This step's velocities into every gauge of the batch at once (a controller that
            # steps reads its own again: reading a step twice changes nothing; one whose
            # encounter is over is never asked again).
            gauge_rows(self.gauge, self._rows, t_s, obs_vel)
            # The simulator's ownship state is always this step's: fresh by construction.
            found = watch(
                t_s,
                [ctls[j].state for j in quiet_ones],
                [ctls[j].config for j in quiet_ones],
                own_pos[rows],
                own_vel[rows],
                obs_pos,
                obs_vel,
                self.radius_m,
                self.gauge[:, 3],
                self.first[rows],
                self.stop[rows],
                [ctls[j].mode for j in quiet_ones],
            )
            for j, d in zip(quiet_ones, found, strict=True):
                decided[j] = d
        out = []
        for e, ctl, d in zip(encounters, ctls, decided, strict=True):
            if d is None:
                sl = self.spans[e]
                out.append(ctl(t_s, own_pos[e].copy(), own_vel[e].copy(), obs_pos[sl], obs_vel[sl]))
            else:
                out.append(ctl._fly(d))
        return out


def fly(scenario: Scenario) -> SimResult:
    """Fly a scenario with the avoider in the loop."""
    return simulate(scenario, SimAutopilot(scenario, avoider_config(scenario)))
