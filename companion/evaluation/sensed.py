"""Every logic of a campaign sees the traffic through the same sensor (``guidance.sensing``).

:class:`Sensed` stands between the simulator and a controller: the simulator knows the truth
(and measures the separation on it), the controller gets what the sensor reports, predicted to
the step's time, and only for the tracks it holds: filtered as the service's world filters them,
with what the campaign's ``avoidance:`` assumes of the reports. Each encounter's sensor is
seeded by the campaign seed and the encounter's index, apart from the encounter's own draw, so
that every logic of an encounter sees the same reports while the ownship flies differently.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from companion.core.avoider import quiet, watch
from companion.evaluation.closed_loop import HeldTracks, SimAutopilot
from guidance.sensing import Held, SensorModel, TrackSensor
from guidance.sim import ControlOutput
from guidance.track_filter import EXACT, TrackFilterSettings

SENSOR_STREAM = 1
"""The encounter's random stream for its sensor: (seed, (index, SENSOR_STREAM))."""


def sensor_rng(seed: int, index: int, viewer: int = 0) -> np.random.Generator:
    """The sensor's generator for encounter ``index`` of the campaign seeded ``seed``: the
    ownship's (``viewer`` 0), or equipped intruder ``viewer - 1``'s own."""
    key = (index, SENSOR_STREAM) if viewer == 0 else (index, SENSOR_STREAM, viewer)
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


class SharedSensor:
    """One encounter's sensor read by every logic flown on it: what it reports depends on the
    intruders' true paths alone (never on the ownship), and those are the same in every
    logic's run when no intruder is equipped. Each step's reports are made once, at the first
    ask for that time; a later ask at the same time must bring the same truth."""

    def __init__(self, sensor: TrackSensor) -> None:
        self.sensor = sensor
        self._t: float | None = None
        self._truth: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        self._held: Held | None = None
        self._bytes: tuple[bytes, bytes] = (b"", b"")

    def observe(
        self, t_s: float, position_m: NDArray[np.float64], velocity_m_s: NDArray[np.float64]
    ) -> Held:
        """The tracks held at ``t_s`` (``TrackSensor.observe``), made once for that time."""
        if self._held is None or self._truth is None or t_s != self._t:
            self._held = self.sensor.observe(t_s, position_m, velocity_m_s)
            self._t, self._truth = t_s, (position_m.copy(), velocity_m_s.copy())
            self._bytes = (self._truth[0].tobytes(), self._truth[1].tobytes())
        elif (position_m.tobytes(), velocity_m_s.tobytes()) != self._bytes and not (
            # The same bytes are the same truth (every logic's run computes the intruders'
            # paths alike); anything else is judged by value, as numpy compares.
            np.array_equal(position_m, self._truth[0])
            and np.array_equal(velocity_m_s, self._truth[1])
        ):
            raise ValueError(
                f"a shared sensor was asked at t = {t_s:g} s about intruders that differ "
                "from the first ask's: share it only when no intruder is equipped"
            )
        return self._held


@dataclass
class Sensed:
    """A controller (``controller(t, own_pos, own_vel, obs_pos, obs_vel, rows=...)``) fed by a
    sensor over the encounter's K intruders."""

    inner: object
    model: SensorModel
    count: int
    rng: np.random.Generator
    receiver: TrackFilterSettings = EXACT
    """What the receiver assumes of the reports (the avoider's ``tracks``)."""
    shared: SharedSensor | None = None
    """The encounter's sensor, read by every logic (``rng`` then unused); None: its own."""
    sensor: TrackSensor | SharedSensor = field(init=False)

    def __post_init__(self) -> None:
        if self.shared is not None:
            self.sensor = self.shared
        else:
            self.sensor = TrackSensor(self.model, self.count, self.rng, self.receiver)

    def __call__(
        self,
        t_s: float,
        own_pos: NDArray[np.float64],
        own_vel: NDArray[np.float64],
        obs_pos: NDArray[np.float64],
        obs_vel: NDArray[np.float64],
    ) -> ControlOutput:
        return self.fly(t_s, own_pos, own_vel, self.sensor.observe(t_s, obs_pos, obs_vel))

    def fly(
        self, t_s: float, own_pos: NDArray[np.float64], own_vel: NDArray[np.float64], held: Held
    ) -> ControlOutput:
        """The controller's step on the tracks ``held`` at ``t_s`` (this step's sensing)."""
        return self.inner(  # type: ignore[operator]
            t_s,
            own_pos,
            own_vel,
            held.position_m,
            held.velocity_m_s,
            rows=held.rows,
            widening_m=held.widening_m,
        )

    @classmethod
    def batch(cls, controllers: Mapping[int, Sensed], spans: Mapping[int, slice]) -> SensedWatching:
        """The sensed controllers of one simulated batch (by encounter) decided together
        (``guidance.sim.simulate_batch``): their avoiders' watching ticks in one call."""
        return SensedWatching(controllers, spans)


class SensedWatching:
    """Sensed controllers flown side by side in ``guidance.sim.simulate_batch``: each reads its
    sensor at every step, as alone; the avoiders among them whose tick can only be a quiet
    watch are decided for all of them in one call (``companion.core.avoider.watch``, on the
    tracks each one holds), the others one by one, as each alone would be."""

    def __init__(self, controllers: Mapping[int, Sensed], spans: Mapping[int, slice]) -> None:
        self.controllers = dict(controllers)
        self.spans = dict(spans)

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
        out: list[ControlOutput | None] = [None] * len(encounters)
        waiting: list[tuple[int, int, Held, SimAutopilot, HeldTracks]] = []
        for j, e in enumerate(encounters):
            ctl, sl = self.controllers[e], self.spans[e]
            held = ctl.sensor.observe(t_s, obs_pos[sl], obs_vel[sl])
            inner = ctl.inner
            if isinstance(inner, SimAutopilot) and quiet(inner.state):
                tracks = inner.held(
                    t_s,
                    own_pos[e],
                    own_vel[e],
                    held.position_m,
                    held.velocity_m_s,
                    held.rows,
                    held.widening_m,
                )
                waiting.append((j, e, held, inner, tracks))
            else:
                out[j] = ctl.fly(t_s, own_pos[e].copy(), own_vel[e].copy(), held)
        if waiting:
            sizes = [len(h.rows) for _, _, h, _, _ in waiting]
            stop = np.cumsum(sizes, dtype=np.int64)
            rows = np.array([e for _, e, _, _, _ in waiting], dtype=np.int64)
            # The simulator's ownship state is always this step's: fresh by construction.
            found = watch(
                t_s,
                [inner.state for _, _, _, inner, _ in waiting],
                [inner.config for _, _, _, inner, _ in waiting],
                own_pos[rows],
                own_vel[rows],
                np.concatenate([h.position_m.reshape(-1, 3) for _, _, h, _, _ in waiting]),
                np.concatenate([h.velocity_m_s.reshape(-1, 3) for _, _, h, _, _ in waiting]),
                np.concatenate([t.radius_m for _, _, _, _, t in waiting]),
                np.concatenate([t.acceleration_m_s2 for _, _, _, _, t in waiting]),
                stop - np.asarray(sizes, dtype=np.int64),
                stop,
                [inner.mode for _, _, _, inner, _ in waiting],
            )
            for (j, e, held, inner, _), d in zip(waiting, found, strict=True):
                if d is None:
                    ctl = self.controllers[e]
                    out[j] = ctl.fly(t_s, own_pos[e].copy(), own_vel[e].copy(), held)
                else:
                    out[j] = inner._fly(d)
        done = [o for o in out if o is not None]
        assert len(done) == len(out)  # every encounter decided, in order
        return done
