"""The encounter the mock flies, as it reads it from the scenario file: value types only.

Positions and velocities are in the mock's local NED frame (m, m/s) around home, times in
seconds of vehicle time from the start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sitl_mock.airframe import MockLimits


@dataclass(frozen=True)
class Manoeuvre:
    """A scripted change of an intruder's velocity over [start_s, start_s + duration_s)."""

    start_s: float
    duration_s: float
    turn_rate_rad_s: float = 0.0
    """Heading rate, positive clockwise seen from above: a right turn."""
    climb_rate_m_s: float | None = None
    """Vertical speed while manoeuvring, positive up; None keeps the present one."""

    def active(self, t_s: float) -> bool:
        """Whether the manoeuvre is flown at vehicle time ``t_s``."""
        return self.start_s <= t_s < self.start_s + self.duration_s


@dataclass(frozen=True)
class Body:
    """An aircraft's initial state (NED m, m/s), protected radius (m) and script."""

    id: str
    position_m: NDArray[np.float64]
    velocity_m_s: NDArray[np.float64]
    radius_m: float
    manoeuvres: tuple[Manoeuvre, ...] = ()


@dataclass(frozen=True)
class Encounter:
    """The shared part of a scenario file, as the mock reads it."""

    name: str
    duration_s: float
    step_s: float
    ownship: Body
    intruders: tuple[Body, ...]
    limits: MockLimits
    velocity_time_constant_s: float = 0.0
    """The ownship's first-order velocity response in the companion's simulator."""
