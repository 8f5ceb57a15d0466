"""The held tracks' estimates as arrays, row by row as their reports come.

The world's track table is a dict of entries (``companion.core.world``); a scene needs every
track's position, velocity, date and uncertainty as arrays, ten times a second or more. Built
from the entries each time, that was a Python pass over every track per scene (most of a
decision's cost with 200 tracks). Here each report writes its own track's row (O(1)), and a
scene reads the rows whole. The rows keep the dict's order (a new track last, a removed one
gone), so a scene is the same as one built from the entries.

Removal is lazy: a removed row is marked dead and the rows are compacted once, when next read,
however many went in between (a full table evicts on every new report).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from companion.core.scene import TrackSource
from guidance.track_filter import TrackFilter

_ROW_ARRAYS = (
    "position_m",
    "velocity_m_s",
    "t_s",
    "acceleration_m_s2",
    "turn_rate_rad_s",
    "exact",
    "variance",
    "floor_m",
)


class TrackRows:
    """Rows of (position NED m, velocity NED m/s, date s, acceleration m/s^2, turn rate rad/s,
    exact, variance, floor m, source, number), one per held track, in the order the tracks were
    first held."""

    def __init__(self, capacity: int = 64) -> None:
        self.n = 0
        """Rows in use, dead ones included until the next ``compact``."""
        self.ids: list[str] = []
        self.sources: list[TrackSource] = []
        self.numbers: list[int] = []
        self.index: dict[str, int] = {}
        """Track id -> its (live) row."""
        self._dead = 0
        self.position_m = np.zeros((capacity, 3))
        self.velocity_m_s = np.zeros((capacity, 3))
        self.t_s = np.zeros(capacity)
        self.acceleration_m_s2 = np.zeros(capacity)
        self.turn_rate_rad_s = np.zeros(capacity)
        self.exact = np.ones(capacity, dtype=bool)
        self.variance = np.zeros((capacity, 3, 3))
        """Filtered tracks' covariance rows (P_pp, P_pv, P_vv) per axis."""
        self.floor_m = np.zeros(capacity)
        self.alive = np.zeros(capacity, dtype=bool)

    def _grow(self) -> None:
        capacity = 2 * len(self.t_s)
        for name in (*_ROW_ARRAYS, "alive"):
            old = getattr(self, name)
            new = np.zeros((capacity, *old.shape[1:]), dtype=old.dtype)
            new[: self.n] = old[: self.n]
            setattr(self, name, new)

    def put(self, track_id: str, estimate: TrackFilter, source: TrackSource, number: int) -> None:
        """Write the track's row from its estimate (after each report); a new track is last."""
        i = self.index.get(track_id)
        if i is None:
            if self.n == len(self.t_s):
                self._grow()
            i = self.n
            self.n += 1
            self.index[track_id] = i
            self.ids.append(track_id)
            self.sources.append(source)
            self.numbers.append(number)
            self.alive[i] = True
        else:
            self.sources[i], self.numbers[i] = source, number
        self.position_m[i] = estimate.position_m
        self.velocity_m_s[i] = estimate.velocity_m_s
        self.t_s[i] = estimate.t_s
        self.acceleration_m_s2[i] = estimate.acceleration_m_s2
        self.turn_rate_rad_s[i] = estimate.turn_rate_rad_s
        self.exact[i] = estimate.exact
        if not estimate.exact:
            self.variance[i] = np.reshape(estimate.variance, (3, 3))
            self.floor_m[i] = estimate.floor_m

    def remove(self, track_id: str) -> None:
        """The track is no longer held (its row goes at the next ``compact``)."""
        i = self.index.pop(track_id, None)
        if i is not None:
            self.alive[i] = False
            self._dead += 1

    def compact(self) -> None:
        """Close the gaps the removed rows left, keeping the order."""
        if not self._dead:
            return
        keep = np.flatnonzero(self.alive[: self.n])
        m = len(keep)
        for name in _ROW_ARRAYS:
            arr = getattr(self, name)
            arr[:m] = arr[keep]
        self.alive[:m] = True
        self.alive[m : self.n] = False
        rows = keep.tolist()
        self.ids = [self.ids[i] for i in rows]
        self.sources = [self.sources[i] for i in rows]
        self.numbers = [self.numbers[i] for i in rows]
        self.index = dict(zip(self.ids, range(m), strict=True))
        self.n, self._dead = m, 0

    def older_than(self, t_s: float, age_s: float) -> list[str]:
        """The tracks whose estimate is more than ``age_s`` older than ``t_s``."""
        self.compact()
        return [self.ids[i] for i in np.flatnonzero(t_s - self.t_s[: self.n] > age_s)]

    def rows(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(position (K, 3), velocity (K, 3), date (K,)) of the held tracks, compacted."""
        self.compact()
        k = self.n
        return self.position_m[:k], self.velocity_m_s[:k], self.t_s[:k]
