"""A track's position, velocity and uncertainty from its noisy, late reports: a Kalman filter.

Each axis (NED) is a constant-velocity filter of state (position, velocity) whose velocity is
disturbed by the intruder's unknown manoeuvres: a white acceleration of standard deviation
``acceleration_sigma_m_s2``, held over each interval between reports (the discrete white
noise acceleration model). A report measures the position (one standard deviation
``position_sigma_m`` per horizontal axis, twice that vertically) and, when it carries one, the
velocity (``velocity_sigma_m_s``, half that vertically). The report is dated by its stated age
(ADS-B's ``tslc``, whole seconds): that date is uncertain by ``time_sigma_s`` (a whole-second
age rounds away up to half a second: 0.29 s standard deviation), which along the track's
velocity is a position error too, added to the measurement's.

While a track goes unheard it is dead-reckoned from its estimate at its velocity, and its
protected radius is widened by ``sigmas`` standard deviations of the estimate's own error carried
ahead (``position_sigma_m``) plus the most an intruder can have strayed from that straight line
meanwhile: ``acceleration_max_m_s2`` held the whole time, 1/2 a t^2 (``widening_m``). That is a
bound, not a spread, and the two add: an error within its two sigma and a manoeuvre within
its bound are within their sum. Two sigma of one covariance with the filter's white
acceleration (3 m/s^2) held over the gap grows as an intruder turning at 6 m/s^2 throughout;
with half a g (a small multirotor's limit) no intruder within it can be further off. For
NACp 10 (4.1 m, 0.4 m/s) the widening is then 10.7 m 1 s into a gap (8.2 m before), 30.7 m
at 3 s (27.3), 58.8 m at 4.5 s (60.9) and 168 m at 8 s (192): more in the first seconds, less
in a long drop-out.

A report that states its own accuracy (Remote ID, UTM: ``ReportAccuracy``) is taken at its word;
the settings' sigmas are for those that do not (ADS-B's ADSB_VEHICLE carries none). A report
dated before the one the filter holds is out of date: it is not fused. A track is never held as
known better than its last report says: the errors of one transmitter are correlated from report
to report (a GNSS error drifts over tens of seconds), so averaging reports does not beat them.

Both sigmas 0 (``exact``) and no accuracy stated: no filtering. A report is taken as the truth
and the track is dead-reckoned from it at its velocity, with no uncertainty. Such a track's
manoeuvre is measured instead (its *gauge*): the horizontal acceleration between reports at
least ``MANOEUVRE_BASELINE_S`` apart, which the alert volume grows with
(``companion.core.threats.alert_extra_m``).

Frames: NED metres and m/s; times in seconds of the receiver's clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from guidance.cone import closest_of_states
from guidance.kernel_args import kernel_array
from guidance.kinematics import TURN_MIN_SPEED_M_S

VERTICAL_POSITION_FACTOR = 2.0
"""The vertical position error against the horizontal one (ADS-B: geometric altitude's
vertical bound is about twice the horizontal one at the same category)."""
VERTICAL_VELOCITY_FACTOR = 0.5
"""The vertical velocity error against the horizontal one."""
UNKNOWN_SPEED_SIGMA_M_S = 30.0
"""The velocity uncertainty of a track first seen without a velocity, per axis, m/s."""
WHOLE_SECOND_TIME_SIGMA_S = 0.29
"""The standard deviation of a date from a whole-second age, s: uniform over a second,
1 / sqrt(12)."""


@dataclass(frozen=True)
class TrackFilterSettings:
    """What the receiver assumes of its tracks (module docstring). Units in the names."""

    position_sigma_m: float = 0.0
    """One standard deviation of a report's horizontal position, per axis, m."""
    velocity_sigma_m_s: float = 0.0
    """One standard deviation of a report's horizontal velocity, per axis, m/s."""
    acceleration_sigma_m_s2: float = 3.0
    """The intruder's unknown manoeuvres: one standard deviation of its acceleration, m/s^2."""
    time_sigma_s: float = WHOLE_SECOND_TIME_SIGMA_S
    """One standard deviation of a report's date, s."""
    sigmas: float = 2.0
    """A track's protected radius is widened by this many standard deviations of its
    position (``widening_m``)."""
    acceleration_max_m_s2: float = 5.0
    """The most an intruder accelerates (about half a g): while it goes unheard its protected
    radius grows by 1/2 this times the time since its estimate, squared (``widening_m``)."""
    approach_horizon_s: float = 30.0
    """How far ahead a track's velocity error is carried to its closest approach (the alert
    horizon: ``approach_widening_m``), s."""

    @property
    def exact(self) -> bool:
        """Whether reports are taken as the truth (no filter, no widening)."""
        return self.position_sigma_m == 0.0 and self.velocity_sigma_m_s == 0.0


EXACT = TrackFilterSettings()


def _axes(horizontal: float, vertical: float) -> NDArray[np.float64]:
    return np.array([horizontal, horizontal, vertical])


MIN_VARIANCE = 1e-6
"""A floor on each report's variances (m^2, m^2/s^2): a stated zero error stays finite."""


class ReportAccuracy(NamedTuple):
    """What a report says of its own accuracy (Remote ID, UTM): one standard deviation, m or
    m/s; None where it says nothing (the receiver's settings apply)."""

    horizontal_m: float | None = None
    vertical_m: float | None = None
    velocity_m_s: float | None = None


class TrackFilter:
    """One track's estimate: ``position_m``, ``velocity_m_s`` (NED) at ``t_s``, and per axis
    the covariance of (position, velocity) as ``variance`` rows (P_pp, P_pv, P_vv).

    A track is ``exact`` while the settings are and no report has stated its accuracy; a
    report that states it (Remote ID, UTM) is taken at its word, and from then on the track is
    filtered. ``floor_m`` is the last report's horizontal standard deviation."""

    __slots__ = (
        "exact",
        "floor_m",
        "gauge",
        "position_m",
        "settings",
        "t_s",
        "variance",
        "velocity_m_s",
    )

    def __init__(
        self,
        settings: TrackFilterSettings,
        t_s: float,
        position_m: NDArray[np.float64],
        velocity_m_s: NDArray[np.float64] | None,
        accuracy: ReportAccuracy | None = None,
    ) -> None:
        self.settings = settings
        self.t_s = t_s
        self.position_m = np.array(position_m, dtype=float)
        self.velocity_m_s = np.zeros(3) if velocity_m_s is None else np.array(velocity_m_s, float)
        self.variance = np.zeros((3, 3))
        self.exact = settings.exact and accuracy is None
        self.floor_m = 0.0
        self.gauge = new_gauges(1)
        if not self.exact:
            self._start(velocity_m_s is None, accuracy)
        else:
            gauge_rows(self.gauge, ONE_ROW, t_s, self.velocity_m_s[None])

    @property
    def turn_rate_rad_s(self) -> float:
        """The turn rate last measured on an exact track, rad/s (> 0 clockwise seen from
        above; 0: flying straight, not yet measured, or a filtered track)."""
        return float(self.gauge[0, 5]) if self.exact else 0.0

    @property
    def acceleration_m_s2(self) -> float:
        """The horizontal acceleration last measured on an exact track, m/s^2 (0: flying
        straight or not yet measured); inf for a filtered one, whose uncertainty covers it."""
        return float(self.gauge[0, 3]) if self.exact else math.inf

    def _start(self, no_velocity: bool, accuracy: ReportAccuracy | None) -> None:
        """The covariance of a first report (or the first to state its accuracy)."""
        pos, vel, self.floor_m = self._noise(accuracy)
        self.variance = np.zeros((3, 3))
        self.variance[:, 0] = pos
        self.variance[:, 2] = np.full(3, UNKNOWN_SPEED_SIGMA_M_S**2) if no_velocity else vel

    def _noise(
        self, accuracy: ReportAccuracy | None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        """A report's position and velocity variances per axis (m^2, m^2/s^2), its position's
        with its date's error, and its horizontal standard deviation, m."""
        s, a = self.settings, accuracy or ReportAccuracy()
        h = s.position_sigma_m if a.horizontal_m is None else a.horizontal_m
        v = VERTICAL_POSITION_FACTOR * h if a.vertical_m is None else a.vertical_m
        sv = s.velocity_sigma_m_s if a.velocity_m_s is None else a.velocity_m_s
        pos = _axes(h, v) ** 2 + (self.velocity_m_s * s.time_sigma_s) ** 2
        vel = _axes(sv, VERTICAL_VELOCITY_FACTOR * sv) ** 2
        return np.maximum(pos, MIN_VARIANCE), np.maximum(vel, MIN_VARIANCE), h

    def update(
        self,
        t_s: float,
        position_m: NDArray[np.float64],
        velocity_m_s: NDArray[np.float64] | None,
        accuracy: ReportAccuracy | None = None,
    ) -> bool:
        """Fuse a report dated ``t_s`` (position NED m, velocity m/s or None, what it says of
        its accuracy); False (and nothing changes) when it is dated before the estimate."""
        if t_s < self.t_s:
            return False
        if self.exact and accuracy is not None:
            # The first report to state its accuracy: filtered from here, started from it.
            self.exact = False
            self.velocity_m_s = (
                self.velocity_m_s if velocity_m_s is None else np.array(velocity_m_s, float)
            )
            self.position_m, self.t_s = np.array(position_m, dtype=float), t_s
            self._start(False, accuracy)
            return True
        if self.exact:
            self.velocity_m_s = reported_velocity(self, t_s, position_m, velocity_m_s)
            self.position_m = np.array(position_m, dtype=float)
            self.t_s = t_s
            gauge_rows(self.gauge, ONE_ROW, t_s, self.velocity_m_s[None])
            return True
        self._predict(t_s - self.t_s)
        self.t_s = t_s
        p, v = self.position_m, self.velocity_m_s
        a, b, c = self.variance[:, 0], self.variance[:, 1], self.variance[:, 2]
        rp, rv, self.floor_m = self._noise(accuracy)
        yp = np.asarray(position_m, float) - p
        if velocity_m_s is None:
            # Position only: gains P_pp / S and P_pv / S on the position's innovation.
            s_pp = a + rp
            k0, k1 = a / s_pp, b / s_pp
            self.position_m = p + k0 * yp
            self.velocity_m_s = v + k1 * yp
            self.variance = np.stack([(1 - k0) * a, (1 - k0) * b, c - k1 * b], axis=1)
            return True
        yv = np.asarray(velocity_m_s, float) - v
        # Innovation covariance S = P + R (2x2 per axis) and the gain K = P S^-1.
        s00, s01, s11 = a + rp, b, c + rv
        det = s00 * s11 - s01 * s01
        k00 = (a * s11 - b * s01) / det
        k01 = (b * s00 - a * s01) / det
        k10 = (b * s11 - c * s01) / det
        k11 = (c * s00 - b * s01) / det
        self.position_m = p + k00 * yp + k01 * yv
        self.velocity_m_s = v + k10 * yp + k11 * yv
        # P' = (I - K) P.
        self.variance = np.stack(
            [(1 - k00) * a - k01 * b, (1 - k00) * b - k01 * c, (1 - k11) * c - k10 * b], axis=1
        )
        return True

    def _predict(self, dt_s: float) -> None:
        self.position_m = self.position_m + self.velocity_m_s * dt_s
        self.variance = predicted_variance(self.variance, dt_s, self.settings)


TWO_POSITIONS_MIN_S = 0.2
"""Two positions closer in time than this give no velocity (their noise would)."""


def reported_velocity(
    held: TrackFilter | None,
    t_s: float,
    position_m: NDArray[np.float64],
    velocity_m_s: NDArray[np.float64] | None,
) -> NDArray[np.float64]:
    """A report's velocity (NED m/s) as taken at face value: the one it carries, or, with none,
    one from the last two positions (the estimate ``held`` and this report at ``t_s``, at least
    ``TWO_POSITIONS_MIN_S`` apart), else the held one, else stationary."""
    if velocity_m_s is not None:
        return np.array(velocity_m_s, dtype=float)
    if held is None:
        return np.zeros(3)
    dt = t_s - held.t_s
    if dt > TWO_POSITIONS_MIN_S:
        return (np.asarray(position_m, dtype=float) - held.position_m) / dt
    return held.velocity_m_s


MANOEUVRE_BASELINE_S = 1.0
"""The shortest interval a track's acceleration is measured over, s: over it, a velocity
reported to 1 cm/s (ADSB_VEHICLE) reads as at most 0.014 m/s^2 of acceleration."""
STRAIGHT_BELOW_M_S2 = 0.05
"""A measured horizontal acceleration below this is a track flying straight, m/s^2: above the
quantization over the baseline, below a turn of 1 deg/s at 3 m/s."""
MANOEUVRE_MEMORY_S = 10.0
"""How long a measured manoeuvre is remembered, s: a track that has just turned may turn again,
so the largest acceleration measured within this is the one the alert margin grows with."""
NOISE_WINDOW = 5
"""How many of a track's last changes of acceleration its noise is judged from: their median
is the noise, which one manoeuvre's start or end (a single large change) does not move."""
TURN_NOISE_FACTOR = 1.5
"""A turn is measured only once the heading's change over a baseline is more than this times
the noise in the acceleration (``NOISE_WINDOW``'s median), over the speed. The noise is the
change of acceleration between two measurements, the earlier turned with the velocity
meanwhile: a steady turn's acceleration turns with the velocity and changes by nothing, at any
rate. With a velocity error of sigma per axis in every report and baselines of one length,
that change is about Rayleigh of scale sqrt(6) sigma over a baseline (its median 2.88 sigma)
and the heading's change has a standard deviation of sqrt(2) sigma over the speed: 1.5 times
the median is nominally 3 of those. The median of five correlated changes scatters, so a
straight track read a turn in 1-2 % of its measurements in the tests, not 0.3 %; and with
fewer than three changes yet, one manoeuvre's start can hold the first turn back for two
measurements."""
ONE_ROW = np.zeros(1, dtype=np.int64)
"""The row index of a single gauge."""
_NOISE = 9
"""The first column of a gauge's window of changes of acceleration."""
GAUGE_COLUMNS = _NOISE + NOISE_WINDOW


def new_gauges(k: int) -> NDArray[np.float64]:
    """K manoeuvre gauges, none yet read: rows of (reference time s, reference north and east
    velocity m/s, the acceleration held m/s^2, when it was measured s, the turn rate last
    measured rad/s, the last measured north and east acceleration m/s^2, how many changes of
    acceleration were measured, then the last ``NOISE_WINDOW`` of those, m/s^2)."""
    g = np.zeros((k, GAUGE_COLUMNS))
    g[:, 0] = np.nan
    g[:, 6:8] = np.nan
    return g


@njit(cache=True)
def gauge_rows(
    gauge: NDArray[np.float64], rows: NDArray[np.int64], t_s: float, velocity_m_s: NDArray
) -> None:
    """Read the velocities ``velocity_m_s`` ((M, 3) NED m/s, at time ``t_s`` s) into the
    gauges ``rows`` (M) of ``gauge`` (``new_gauges``), in place: once the velocity is
    ``MANOEUVRE_BASELINE_S`` or more from its reference, the horizontal acceleration between
    them is measured (0 below ``STRAIGHT_BELOW_M_S2``) and the velocity is the new reference.
    The gauge holds the largest acceleration measured within ``MANOEUVRE_MEMORY_S``, and the
    turn rate of the last measurement (the heading's change over it, > 0 clockwise seen from
    above). The turn rate is 0 flying straight, slower than ``TURN_MIN_SPEED_M_S``, before the
    track's second measurement, and while the heading's change is within the reports' own
    noise (``TURN_NOISE_FACTOR``): a report's velocity error would otherwise read as a turn,
    and a track would be flown on a phantom arc. A first reading, or one dated before the
    reference (a clock gone back), starts afresh."""
    for j in range(rows.shape[0]):
        g = gauge[rows[j]]
        vn, ve = velocity_m_s[j, 0], velocity_m_s[j, 1]
        dt = t_s - g[0]
        if not dt >= 0.0:  # first reading (NaN reference) or the clock went back
            g[0], g[1], g[2], g[3], g[4], g[5] = t_s, vn, ve, 0.0, t_s, 0.0
            g[6], g[7], g[8] = np.nan, np.nan, 0.0
        elif dt >= MANOEUVRE_BASELINE_S:
            an, ae = (vn - g[1]) / dt, (ve - g[2]) / dt
            a = math.sqrt(an * an + ae * ae)
            a = a if a >= STRAIGHT_BELOW_M_S2 else 0.0
            # The heading's change over the baseline, rad (> 0 clockwise seen from above).
            theta = math.atan2(g[1] * ve - g[2] * vn, g[1] * vn + g[2] * ve)
            noise = math.inf  # no change of acceleration measured yet: no turn either
            if g[6] == g[6]:  # a previous measurement: the change since is one of noise's
                # The last acceleration turned with the velocity: a steady turn's acceleration
                # turns with it and changes by nothing, noise changes it whichever way.
                c, sn = math.cos(theta), math.sin(theta)
                n = int(g[8])
                g[_NOISE + n % NOISE_WINDOW] = math.hypot(
                    an - (c * g[6] - sn * g[7]), ae - (sn * g[6] + c * g[7])
                )
                g[8] = n + 1
                noise = np.median(g[_NOISE : _NOISE + min(n + 1, NOISE_WINDOW)])
            g[6], g[7] = an, ae
            speed = min(math.hypot(vn, ve), math.hypot(g[1], g[2]))
            turned = theta / dt
            slow = speed < TURN_MIN_SPEED_M_S
            quiet = abs(turned) * speed <= TURN_NOISE_FACTOR * noise
            g[5] = 0.0 if a == 0.0 or slow or quiet else turned
            g[0], g[1], g[2] = t_s, vn, ve
            if a >= g[3] or t_s - g[4] > MANOEUVRE_MEMORY_S:
                g[3], g[4] = a, t_s


def predicted_variance(
    variance: NDArray[np.float64], dt_s: NDArray[np.float64] | float, s: TrackFilterSettings
) -> NDArray[np.float64]:
    """The (position, velocity) covariance rows (..., 3 axes, 3) predicted ``dt_s`` ahead
    (one per leading row, or one for all): constant velocity plus a white acceleration of
    ``acceleration_sigma_m_s2`` held over the interval."""
    dt = np.asarray(dt_s, dtype=float)[..., None] if np.ndim(dt_s) else float(dt_s)
    q = s.acceleration_sigma_m_s2**2
    a, b, c = variance[..., 0], variance[..., 1], variance[..., 2]
    # Powers as products: the compiled _horizontal_sigma_rows computes the same (with no
    # acceleration), bit for bit.
    dt2 = dt * dt
    return np.stack(
        [
            a + 2 * dt * b + dt2 * c + q * dt2 * dt2 / 4,
            b + dt * c + q * dt2 * dt / 2,
            c + q * dt2,
        ],
        axis=-1,
    )


@njit(cache=True)
def _horizontal_sigma_rows(
    variance: NDArray[np.float64],
    age_s: NDArray[np.float64],
    floor_m: NDArray[np.float64],
) -> NDArray[np.float64]:
    # predicted_variance's position term with no acceleration over the age, on the two
    # horizontal axes of each (3, 3) row, then position_sigma_m's larger of the two, floored:
    # one pass instead of a dozen array calls.
    k = variance.shape[0]
    out = np.empty(k)
    for i in range(k):
        dt = max(age_s[i], 0.0)
        dt2 = dt * dt
        h = 0.0
        for axis in range(2):
            a, b, c = variance[i, axis, 0], variance[i, axis, 1], variance[i, axis, 2]
            h = max(h, a + 2 * dt * b + dt2 * c)
        out[i] = math.sqrt(max(h, floor_m[i] * floor_m[i]))
    return out


@njit(cache=True)
def predicted_rows(
    position_m: NDArray[np.float64],
    velocity_m_s: NDArray[np.float64],
    t_s: NDArray[np.float64],
    now_s: float,
    filtered: NDArray[np.bool_],
    variance: NDArray[np.float64],
    floor_m: NDArray[np.float64],
    sigmas: float,
    acceleration_max_m_s2: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """K held estimates (NED m, m/s, dated ``t_s`` s) dead-reckoned to ``now_s``: their
    positions (K, 3) NED m and what each one's protected radius is widened by, m (K,):
    :func:`widening_rows_m` of the ``filtered`` rows (their ``variance`` rows and ``floor_m``,
    in order), 0 for the exact ones. One pass, the same arithmetic in the same order."""
    k = t_s.shape[0]
    ages = np.empty(k)
    for i in range(k):
        ages[i] = now_s - t_s[i]
    pos = np.empty((k, 3))
    for i in range(k):
        for j in range(3):
            pos[i, j] = position_m[i, j] + velocity_m_s[i, j] * ages[i]
    widening = np.zeros(k)
    sigma = _horizontal_sigma_rows(variance, ages[filtered], floor_m)
    n = 0
    for i in range(k):
        if filtered[i]:
            age = max(ages[i], 0.0)
            # widening_m's expression, left to right as numpy evaluates it.
            widening[i] = sigmas * sigma[n] + 0.5 * acceleration_max_m_s2 * age * age
            n += 1
    return pos, widening


def position_sigma_m(
    filters: Sequence[TrackFilter], age_s: NDArray[np.float64], s: TrackFilterSettings
) -> NDArray[np.float64]:
    """Each track's horizontal position standard deviation, m (K,): its estimate's error carried
    ``age_s`` (K,) s ahead at its velocity (its manoeuvre meanwhile is ``widening_m``'s bound),
    never below its last report's (``floor_m``, module docstring). Zero for exact tracks."""
    out = np.zeros(len(filters))
    rows = [i for i, f in enumerate(filters) if not f.exact]
    if not rows:
        return out
    variance = np.array([filters[i].variance for i in rows], dtype=np.float64).reshape(-1, 3, 3)
    floor = np.array([filters[i].floor_m for i in rows], dtype=np.float64)
    age = np.asarray(age_s, dtype=np.float64)[rows]
    out[rows] = position_sigma_rows_m(variance, floor, age)
    return out


def position_sigma_rows_m(
    variance: NDArray[np.float64],
    floor_m: NDArray[np.float64],
    age_s: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``position_sigma_m`` of filtered tracks given as arrays: their ``variance`` rows
    (K, 3, 3), ``floor_m`` (K,) and ages (K,) s."""
    return _horizontal_sigma_rows(
        kernel_array(variance, dtype=np.float64),
        kernel_array(age_s, dtype=np.float64),
        kernel_array(floor_m, dtype=np.float64),
    )


def widening_m(
    sigma_m: NDArray[np.float64], age_s: NDArray[np.float64], s: TrackFilterSettings
) -> NDArray[np.float64]:
    """What to add to each filtered track's protected radius, m (K,): ``sigmas`` of its
    position's standard deviation ``sigma_m`` (K,), plus 1/2 ``acceleration_max_m_s2`` times
    its age ``age_s`` (K,) s squared: the most it can have strayed from its dead reckoning.
    Filtered tracks only: an exact track is not widened at all, and its age would widen it
    here (callers pass the filtered rows)."""
    age = np.maximum(np.asarray(age_s, dtype=float), 0.0)
    return s.sigmas * np.asarray(sigma_m, dtype=float) + 0.5 * s.acceleration_max_m_s2 * age * age


def approach_widening_m(
    position_m: NDArray[np.float64],
    velocity_m_s: NDArray[np.float64],
    own_position_m: NDArray[np.float64],
    own_velocity_m_s: NDArray[np.float64],
    s: TrackFilterSettings,
) -> NDArray[np.float64]:
    """What each filtered track's protected radius also grows by for the error of its velocity
    until its closest approach: ``sigmas`` of a report's velocity error (``velocity_sigma_m_s``)
    times the time to that approach on the ownship's present velocity (at most
    ``approach_horizon_s``), m (K,). Tracks (K, 3) and ownship NED m, m/s. The errors of one
    transmitter drift together, so a filter's velocity, like its position (``floor_m``), is
    held no better than one report's: at 0.4 m/s, 8 m for an approach 10 s off. ``widening_m``
    is the position's error now; this is what its velocity's adds by then."""
    ca, _ = closest_of_states(
        position_m, velocity_m_s, own_position_m, own_velocity_m_s, s.approach_horizon_s
    )
    return s.sigmas * s.velocity_sigma_m_s * ca.time_s


def widening_rows_m(
    variance: NDArray[np.float64],
    floor_m: NDArray[np.float64],
    age_s: NDArray[np.float64],
    s: TrackFilterSettings,
) -> NDArray[np.float64]:
    """``widening_m`` of filtered tracks given as arrays (``position_sigma_rows_m``'s), m (K,):
    what the service's world and the campaign's sensor add to each one's protected radius."""
    return widening_m(position_sigma_rows_m(variance, floor_m, age_s), age_s, s)
