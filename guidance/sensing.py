"""What a surveillance sensor reports of the traffic, for the simulator: rate, error, latency,
drop-outs.

A track is reported every ``1 / update_rate_hz`` s (each track at its own phase). A report
carries the true position and velocity at its time plus an error: per horizontal axis, and
vertically, a first-order Gauss-Markov error of standard deviation ``position_error_m`` /
``vertical_error_m`` (``velocity_error_m_s`` for the velocity) and correlation time
``error_correlation_s`` (0: a fresh error each report). It arrives ``latency_s`` later, give or
take ``latency_spread_s`` (uniform), and states its age rounded to a whole second, as ADS-B's
``tslc`` does; the receiver dates it by that age and holds its tracks as the service's world
does (``guidance.track_filter``: a Kalman filter over the reports, or, with the receiver's
sigmas 0, each report dead-reckoned at its velocity until the next). With probability
``dropout_probability`` a report begins a drop-out: it and every report for an exponentially
distributed ``dropout_burst_s`` (mean) after it are lost. A track whose last report is older
than ``track_timeout_s`` is no longer held.

The presets are the ADS-B navigation accuracy categories (NACp: the 95 % horizontal bound on
the position error, EPU; NACv: on the velocity error) at ADS-B's 1 Hz with 0.5-1.5 s of
latency. A 2D Gaussian error of standard deviation sigma per axis stays within 2.448 sigma
95 % of the time, so sigma = EPU / 2.448 (vertical: the geometric vertical bound VEPU / 1.96).

Frames: NED metres and m/s; times in seconds of simulated vehicle time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from guidance.track_filter import (
    EXACT,
    TrackFilter,
    TrackFilterSettings,
    predicted_rows,
)

EPU_TO_SIGMA = 2.448
"""A 2D Gaussian error's 95 % radius, in standard deviations per axis."""
VEPU_TO_SIGMA = 1.96
"""A 1D Gaussian error's 95 % bound, in standard deviations."""


@dataclass(frozen=True)
class SensorModel:
    """How the traffic is reported (module docstring). ``update_rate_hz = inf`` with zero
    errors, latency and drop-outs is a perfect sensor: the truth at every step."""

    name: str = "perfect"
    update_rate_hz: float = math.inf
    position_error_m: float = 0.0
    """Standard deviation of each horizontal axis' position error, m."""
    vertical_error_m: float = 0.0
    """Standard deviation of the vertical position error, m."""
    velocity_error_m_s: float = 0.0
    """Standard deviation of each horizontal axis' velocity error, m/s (vertical: half)."""
    error_correlation_s: float = 0.0
    """Correlation time of the errors, s (0: independent from report to report)."""
    latency_s: float = 0.0
    """Mean age of a report when it arrives, s."""
    latency_spread_s: float = 0.0
    """Half-width of the uniform spread of the age about ``latency_s``, s."""
    dropout_probability: float = 0.0
    """Chance that a report begins a drop-out."""
    dropout_burst_s: float = 0.0
    """Mean length of a drop-out after the report that begins it, s (0: that report alone)."""
    track_timeout_s: float = 5.0
    """A track not reported for this long is dropped (the service's ``track_timeout_s``)."""

    @property
    def perfect(self) -> bool:
        """Whether this sensor reports the truth at every step."""
        return self == replace(PERFECT, name=self.name, track_timeout_s=self.track_timeout_s)


PERFECT = SensorModel()


def _nacp(name: str, epu_m: float, vepu_m: float, nacv_m_s: float) -> SensorModel:
    return SensorModel(
        name=name,
        update_rate_hz=1.0,
        position_error_m=epu_m / EPU_TO_SIGMA,
        vertical_error_m=vepu_m / VEPU_TO_SIGMA,
        velocity_error_m_s=nacv_m_s / EPU_TO_SIGMA,
        error_correlation_s=10.0,
        latency_s=1.0,
        latency_spread_s=0.5,
        dropout_probability=0.05,
        dropout_burst_s=2.0,
    )


PRESETS: dict[str, SensorModel] = {
    "perfect": PERFECT,
    # NACp 11: EPU < 3 m, VEPU < 4 m; NACv 4: < 0.3 m/s.
    "nacp-11": _nacp("nacp-11", 3.0, 4.0, 0.3),
    # NACp 10: EPU < 10 m, VEPU < 15 m; NACv 3: < 1 m/s.
    "nacp-10": _nacp("nacp-10", 10.0, 15.0, 1.0),
    # NACp 9: EPU < 30 m, VEPU < 45 m; NACv 2: < 3 m/s.
    "nacp-9": _nacp("nacp-9", 30.0, 45.0, 3.0),
    # NACp 8: EPU < 0.05 NM (92.6 m); NACv 1: < 10 m/s.
    "nacp-8": _nacp("nacp-8", 92.6, 92.6, 10.0),
}
"""The sensors a campaign or the mock names (``sensor.preset``)."""


class Held(NamedTuple):
    """The tracks a receiver holds at one time: their rows among the K, their positions and
    velocities predicted to that time (NED m, m/s), and what the receiver adds to each one's
    protected radius then, m (``guidance.track_filter.widening_m``; 0 for an exact track)."""

    rows: NDArray[np.int64]
    position_m: NDArray[np.float64]
    velocity_m_s: NDArray[np.float64]
    widening_m: NDArray[np.float64]


@dataclass
class _Report:
    position_m: NDArray[np.float64]
    velocity_m_s: NDArray[np.float64]
    dated_s: float
    """The time the receiver dates it at: arrival less its stated (whole-second) age."""


class TrackSensor:
    """The sensor over the K tracks of one encounter, seeded: :meth:`observe` at each step.
    ``receiver`` is what the receiver assumes of the reports (its filter)."""

    def __init__(
        self,
        model: SensorModel,
        count: int,
        rng: np.random.Generator,
        receiver: TrackFilterSettings = EXACT,
    ) -> None:
        self.model = model
        self.receiver = receiver
        self.rng = rng
        self.count = count
        rate = model.update_rate_hz
        self._period = 0.0 if math.isinf(rate) else 1.0 / rate
        self._next = rng.uniform(0.0, self._period, count) if self._period else np.zeros(count)
        self._dropped_until = np.full(count, -math.inf)
        self._error = np.zeros((count, 6))
        self._error_t = np.full(count, -math.inf)
        self._pending: list[tuple[float, int, _Report]] = []
        self._held: list[TrackFilter | None] = [None] * count
        self._stacked: _Stacked | None = None
        """The held filters as arrays, remade only when a report is fused (1 Hz a track, where
        the holding is asked for at every step); never handed out itself."""
        self._perfect = model.perfect  # asked every step; the model is frozen
        self.reports = 0
        """Reports made (lost ones included)."""
        self.lost = 0
        """Reports lost to drop-outs."""

    def _errors(self, k: int, t_s: float) -> NDArray[np.float64]:
        m = self.model
        sigma = np.array(
            [m.position_error_m] * 2
            + [m.vertical_error_m]
            + [m.velocity_error_m_s] * 2
            + [0.5 * m.velocity_error_m_s]
        )
        fresh = self.rng.standard_normal(6) * sigma
        if m.error_correlation_s > 0.0 and math.isfinite(self._error_t[k]):
            a = math.exp(-(t_s - self._error_t[k]) / m.error_correlation_s)
            fresh = a * self._error[k] + math.sqrt(1.0 - a * a) * fresh
        self._error[k], self._error_t[k] = fresh, t_s
        return fresh

    def observe(
        self, t_s: float, position_m: NDArray[np.float64], velocity_m_s: NDArray[np.float64]
    ) -> Held:
        """The tracks held at ``t_s`` given the true states (K, 3) NED m, m/s."""
        if self._perfect:
            return Held(np.arange(self.count), position_m, velocity_m_s, np.zeros(self.count))
        self._report(t_s, position_m, velocity_m_s)
        return self._holding(t_s)

    def _report(
        self, t_s: float, position_m: NDArray[np.float64], velocity_m_s: NDArray[np.float64]
    ) -> None:
        """Make the reports due at ``t_s`` and fuse those that have arrived."""
        m = self.model
        for k in range(self.count):
            if t_s + 1e-9 < self._next[k]:
                continue
            self._next[k] = t_s + self._period
            self.reports += 1
            if t_s < self._dropped_until[k]:
                self.lost += 1
                continue
            if m.dropout_probability and self.rng.random() < m.dropout_probability:
                self.lost += 1
                burst = self.rng.exponential(m.dropout_burst_s) if m.dropout_burst_s else 0.0
                self._dropped_until[k] = t_s + burst
                continue
            e = self._errors(k, t_s)
            age = m.latency_s + (
                self.rng.uniform(-m.latency_spread_s, m.latency_spread_s)
                if m.latency_spread_s
                else 0.0
            )
            age = max(age, 0.0)
            arrives = t_s + age
            report = _Report(
                position_m[k] + e[:3], velocity_m_s[k] + e[3:], arrives - float(round(age))
            )
            self._pending.append((arrives, k, report))
        if self._pending:
            self._pending.sort(key=lambda item: item[0])
            while self._pending and self._pending[0][0] <= t_s + 1e-9:
                _, k, report = self._pending.pop(0)
                self._stacked = None
                held = self._held[k]
                if held is None or t_s - held.t_s > m.track_timeout_s:
                    self._held[k] = TrackFilter(
                        self.receiver, report.dated_s, report.position_m, report.velocity_m_s
                    )
                else:
                    held.update(report.dated_s, report.position_m, report.velocity_m_s)

    def _holding(self, t_s: float) -> Held:
        """The tracks held at ``t_s``, predicted to it."""
        st = self._stacked
        if st is None:
            st = self._stacked = _Stacked.of(self._held)
        # The oldest estimate decides whether any is dropped (t_s - t is monotone in t).
        if t_s - st.oldest_s > self.model.track_timeout_s:
            st = st.only(t_s - st.t_s <= self.model.track_timeout_s)
        r = self.receiver
        pos, widening = predicted_rows(
            st.position_m,
            st.velocity_m_s,
            st.t_s,
            float(t_s),
            st.filtered,
            st.filtered_variance,
            st.filtered_floor_m,
            float(r.sigmas),
            float(r.acceleration_max_m_s2),
        )
        # Copies: the stack is kept until the next report, and a kernel given a read-only
        # array compiles again for it (guidance.kernel_args).
        return Held(st.rows.copy(), pos, st.velocity_m_s.copy(), widening)


class _Stacked(NamedTuple):
    """The filters a sensor holds, as arrays: their rows among the K, estimate times (s),
    positions and velocities (NED m, m/s), covariance rows, floors (m) and exactness; and,
    worked out once a stack rather than at every step, the oldest time (s), the filtered rows'
    mask, covariance rows and floors."""

    rows: NDArray[np.int64]
    t_s: NDArray[np.float64]
    position_m: NDArray[np.float64]
    velocity_m_s: NDArray[np.float64]
    variance: NDArray[np.float64]
    floor_m: NDArray[np.float64]
    exact: NDArray[np.bool_]
    oldest_s: float
    filtered: NDArray[np.bool_]
    filtered_variance: NDArray[np.float64]
    filtered_floor_m: NDArray[np.float64]

    @classmethod
    def stack(
        cls,
        rows: NDArray[np.int64],
        t_s: NDArray[np.float64],
        position_m: NDArray[np.float64],
        velocity_m_s: NDArray[np.float64],
        variance: NDArray[np.float64],
        floor_m: NDArray[np.float64],
        exact: NDArray[np.bool_],
    ) -> _Stacked:
        """The stack of these arrays, with what it derives from them."""
        filtered = ~exact
        return cls(
            rows,
            t_s,
            position_m,
            velocity_m_s,
            variance,
            floor_m,
            exact,
            float(t_s.min()) if t_s.size else math.inf,
            filtered,
            variance[filtered],
            floor_m[filtered],
        )

    @classmethod
    def of(cls, held: list[TrackFilter | None]) -> _Stacked:
        """The filters of ``held`` that exist (None: no report yet)."""
        pairs = [(k, f) for k, f in enumerate(held) if f is not None]
        fs = [f for _, f in pairs]
        return cls.stack(
            np.array([k for k, _ in pairs], dtype=np.int64),
            np.array([f.t_s for f in fs], dtype=float),
            np.array([f.position_m for f in fs], dtype=float).reshape(-1, 3),
            np.array([f.velocity_m_s for f in fs], dtype=float).reshape(-1, 3),
            np.array([f.variance for f in fs], dtype=float).reshape(-1, 3, 3),
            np.array([f.floor_m for f in fs], dtype=float),
            np.array([f.exact for f in fs], dtype=bool),
        )

    def only(self, keep: NDArray[np.bool_]) -> _Stacked:
        """The rows ``keep`` (K,) selects."""
        return _Stacked.stack(
            self.rows[keep],
            self.t_s[keep],
            self.position_m[keep],
            self.velocity_m_s[keep],
            self.variance[keep],
            self.floor_m[keep],
            self.exact[keep],
        )
