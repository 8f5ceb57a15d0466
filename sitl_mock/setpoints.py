"""What a companion asks of the mock in its offboard/guided mode, in NED SI units."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sitl_mock.vehicle import AttitudeTarget


@dataclass(frozen=True)
class Setpoint:
    """An offboard/guided target, in NED SI, stamped with the sim time it arrived."""

    time_s: float
    velocity_m_s: NDArray[np.float64] | None = None
    position_m: NDArray[np.float64] | None = None
    yaw_rad: float | None = None
    attitude: AttitudeTarget | None = None
    accel_m_s2: NDArray[np.float64] | None = None
    frame: int | None = None
    """The MAV_FRAME it was sent in (None: an attitude target)."""
