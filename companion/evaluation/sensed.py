"""Every logic of a campaign sees the traffic through the same sensor (``guidance.sensing``).

:class:`Sensed` stands between the simulator and a controller: the simulator knows the truth
(and measures the separation on it), the controller gets what the sensor reports, predicted to
the step's time, and only for the tracks it holds: filtered as the service's world filters them,
with what the campaign's ``avoidance:`` assumes of the reports. Each encounter's sensor is
seeded by the campaign seed and the encounter's index, apart from the encounter's own draw, so
that every logic of an encounter sees the same reports while the ownship flies differently.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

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

    def observe(
        self, t_s: float, position_m: NDArray[np.float64], velocity_m_s: NDArray[np.float64]
    ) -> Held:
        """The tracks held at ``t_s`` (``TrackSensor.observe``), made once for that time."""
        if self._held is None or self._truth is None or t_s != self._t:
            self._held = self.sensor.observe(t_s, position_m, velocity_m_s)
            self._t, self._truth = t_s, (position_m.copy(), velocity_m_s.copy())
        elif not (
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
        held = self.sensor.observe(t_s, obs_pos, obs_vel)
        return self.inner(  # type: ignore[operator]
            t_s,
            own_pos,
            own_vel,
            held.position_m,
            held.velocity_m_s,
            rows=held.rows,
            widening_m=held.widening_m,
        )
