"""How far a track may be from where it is reported: the protected radius is widened by it.

A track's position is uncertain by its report's own error (``track_position_sigma_m``, one
standard deviation per horizontal axis: ADS-B's NACp 10, for instance, is 4.1 m) and by what
its velocity error (``track_velocity_sigma_m_s``) adds while it is dead-reckoned from its
report. Every decision over the track (the alert, the aim point's circle, the synthesis'
clearance, the conflict checks) uses its protected radius widened by ``uncertainty_sigmas``
of that: the avoidance keeps clear of where the intruder may be, not only of where it is said
to be. With both sigmas 0 (the default) tracks are taken as exact.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def widening_m(
    age_s: ArrayLike,
    position_sigma_m: float,
    velocity_sigma_m_s: float,
    sigmas: float,
) -> NDArray[np.float64]:
    """What to add to each track's protected radius, m: ``sigmas`` times the standard
    deviation of its position, sqrt(sigma_p^2 + (sigma_v * age)^2), ``age_s`` (K,) being how
    long it has been dead-reckoned since its report (negative ages count as 0)."""
    age = np.maximum(np.asarray(age_s, dtype=float), 0.0)
    if position_sigma_m == 0.0 and velocity_sigma_m_s == 0.0:
        return np.zeros(age.shape)
    return sigmas * np.sqrt(position_sigma_m**2 + (velocity_sigma_m_s * age) ** 2)
