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

from guidance.sensing import SensorModel, TrackSensor
from guidance.sim import ControlOutput
from guidance.track_filter import EXACT, TrackFilterSettings

SENSOR_STREAM = 1
"""The encounter's random stream for its sensor: (seed, (index, SENSOR_STREAM))."""


def sensor_rng(seed: int, index: int, viewer: int = 0) -> np.random.Generator:
    """The sensor's generator for encounter ``index`` of the campaign seeded ``seed``: the
    ownship's (``viewer`` 0), or equipped intruder ``viewer - 1``'s own."""
    key = (index, SENSOR_STREAM) if viewer == 0 else (index, SENSOR_STREAM, viewer)
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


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
    sensor: TrackSensor = field(init=False)

    def __post_init__(self) -> None:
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
            sigma_m=held.sigma_m,
        )
