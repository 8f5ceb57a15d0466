"""Which tracks threaten the ownship: closest approach against the alert volume, over a Scene.

A threat is a track whose closest approach on a straight course falls inside its alert radius,
entered within the alert horizon (a slow overtaker is inside long before it is closest), while
the range is still closing: a track already opening is past its closest approach, however
near. The alert radius is the protected radius plus the track's alert
margin (:func:`alert_extra_m`): as much as the track may stray from its straight line by then,
at most half the separation margin. A track known exactly and flying straight has none, so it
alerts only on a predicted loss of separation; one that manoeuvres, or whose reports are
uncertain, has the whole half margin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.core.scene import Scene
from guidance.cone import (
    ClosestApproach,
    alert_extra_rows,
    closest_of_states,
    course_threat_rows,
    held_threat_rows,
    threatened_rows,
)
from guidance.kernel_args import kernel_array
from guidance.track_filter import TrackFilterSettings, approach_widening_m


@dataclass(frozen=True)
class Threat:
    """One threatening track: its id and row, closest approach distance m and time s."""

    id: str
    index: int
    cpa_distance_m: float
    cpa_time_s: float


def _approach(
    scene: Scene, own_velocity_m_s: ArrayLike | None
) -> tuple[ClosestApproach, NDArray[np.float64]]:
    """Closest approach and the range-closing product rel_pos . rel_vel (> 0: closing)."""
    if own_velocity_m_s is None:
        return scene.closest, scene.closing_product
    return closest_of_states(
        scene.position_m, scene.velocity_m_s, scene.own.position_m, np.asarray(own_velocity_m_s)
    )


def alert_extra_m(
    scene: Scene, cap_m: float, own_velocity_m_s: ArrayLike | None = None
) -> float | NDArray[np.float64]:
    """Each track's alert margin, m (scalar or (K,)): for a track whose manoeuvre is measured
    (``Scene.acceleration_m_s2``), half its acceleration times the square of the time to its
    closest approach on ``own_velocity_m_s`` (default: the current velocity), at most
    ``cap_m``; otherwise ``cap_m``."""
    if scene.acceleration_m_s2 is None or scene.count == 0 or scene.ownship is None:
        return cap_m
    ca, _ = _approach(scene, own_velocity_m_s)
    return _extra_rows(scene, ca, cap_m)


def _extra_rows(scene: Scene, ca: ClosestApproach, cap_m: float) -> NDArray[np.float64]:
    assert scene.acceleration_m_s2 is not None
    return alert_extra_rows(ca.time_s, scene.acceleration_m_s2, float(cap_m))


def alert_threats(
    scene: Scene,
    cap_m: float,
    horizon_s: float,
    own_velocity_m_s: ArrayLike | None = None,
    floor_m: float = 0.0,
) -> list[Threat]:
    """The threats on ``own_velocity_m_s`` (default: the current velocity) inside each
    track's alert radius: its protected radius plus :func:`alert_extra_m` (at most ``cap_m``,
    at least ``floor_m``, m), within ``horizon_s`` (s)."""
    if scene.count == 0 or scene.ownship is None:
        return []
    measured = scene.acceleration_m_s2 is not None
    velocity = scene.own.velocity_m_s if own_velocity_m_s is None else own_velocity_m_s
    return _course_threats(scene, velocity, cap_m, measured, floor_m, horizon_s, False)


def find_threats(
    scene: Scene,
    extra_m: ArrayLike,
    horizon_s: float,
    own_velocity_m_s: ArrayLike | None = None,
    *,
    strictly_closing: bool = False,
) -> list[Threat]:
    """The threats on ``own_velocity_m_s`` (default: the current velocity), in track order.

    ``extra_m`` (scalar or (K,)) is added to each pair's protected radius: the alert radius, or
    per track the wider release radius of a track already a threat. A track already opening is
    never one; with ``strictly_closing`` neither is one at constant range.
    """
    if scene.count == 0 or scene.ownship is None:
        return []
    velocity = scene.own.velocity_m_s if own_velocity_m_s is None else own_velocity_m_s
    return _course_threats(scene, velocity, extra_m, False, 0.0, horizon_s, strictly_closing)


def held_threats(
    scene: Scene, cap_m: float, held_ids: tuple[str, ...], release_extra_m: float, horizon_s: float
) -> list[Threat]:
    """The threats on the current velocity with hysteresis, in track order: each track inside
    its alert radius (:func:`alert_extra_m`, at most ``cap_m``) within ``horizon_s`` (s),
    except the tracks ``held_ids`` (already threats), which are released only outside their
    protected radius plus ``release_extra_m`` (m). One compiled call."""
    if scene.count == 0 or scene.ownship is None:
        return []
    ca, product = scene.closest, scene.closing_product
    rows = [scene.index(i) for i in held_ids]
    held = np.array([r for r in rows if r is not None], dtype=np.int64)
    accel = scene.acceleration_m_s2
    radius = kernel_array(scene.radius_m)
    found = held_threat_rows(
        ca.time_s,
        ca.distance_m,
        product,
        radius,
        radius if accel is None else kernel_array(accel),
        accel is not None,
        float(cap_m),
        held,
        float(release_extra_m),
        float(horizon_s),
        False,
    )
    ids = scene.ids
    return [Threat(ids[i], int(i), float(ca.distance_m[i]), float(ca.time_s[i])) for i in found]


def _course_threats(
    scene: Scene,
    own_velocity_m_s: ArrayLike,
    extra_m: ArrayLike,
    measured: bool,
    floor_m: float,
    horizon_s: float,
    strictly_closing: bool,
) -> list[Threat]:
    """The threats on ``own_velocity_m_s`` in one compiled call (``course_threat_rows``):
    margin ``extra_m`` (scalar or (K,)) or, ``measured``, the alert margin at most ``extra_m``;
    at least ``floor_m``."""
    f64 = np.float64
    radius = kernel_array(scene.radius_m, dtype=f64)
    accel = scene.acceleration_m_s2
    rows, t, d = course_threat_rows(
        kernel_array(scene.position_m, dtype=f64),
        kernel_array(scene.velocity_m_s, dtype=f64),
        kernel_array(scene.own.position_m, dtype=f64),
        kernel_array(own_velocity_m_s, dtype=f64),
        radius,
        kernel_array(extra_m, dtype=f64).reshape(-1),
        radius if accel is None or not measured else kernel_array(accel, dtype=f64),
        measured,
        float(floor_m),
        float(horizon_s),
        strictly_closing,
    )
    ids = scene.ids
    return [Threat(ids[i], int(i), float(d[i]), float(t[i])) for i in rows]


def threatened(
    own_position_m: ArrayLike,
    own_velocity_m_s: ArrayLike,
    position_m: ArrayLike,
    velocity_m_s: ArrayLike,
    radius_m: ArrayLike,
    acceleration_m_s2: ArrayLike,
    first: ArrayLike,
    stop: ArrayLike,
    extra_m: ArrayLike,
    horizon_s: ArrayLike,
) -> NDArray[np.bool_]:
    """For E ownships at once (NED m and m/s, (E, 3)), whether :func:`find_threats` on the
    current velocity, with the margins :func:`alert_extra_m` gives, would find any threat among
    each one's tracks: rows ``first[e]:stop[e]`` of ``position_m``, ``velocity_m_s`` (NED,
    (R, 3)), ``radius_m`` (m, (R,)) and ``acceleration_m_s2`` (m/s^2, (R,); inf: the whole
    margin), margin at most ``extra_m[e]`` (m), horizon ``horizon_s[e]`` (s). One compiled
    call."""
    f64 = np.float64
    return threatened_rows(
        kernel_array(position_m, dtype=f64).reshape(-1, 3),
        kernel_array(velocity_m_s, dtype=f64).reshape(-1, 3),
        kernel_array(first, dtype=np.int64),
        kernel_array(stop, dtype=np.int64),
        kernel_array(own_position_m, dtype=f64).reshape(-1, 3),
        kernel_array(own_velocity_m_s, dtype=f64).reshape(-1, 3),
        kernel_array(radius_m, dtype=f64),
        kernel_array(acceleration_m_s2, dtype=f64),
        kernel_array(extra_m, dtype=f64),
        kernel_array(horizon_s, dtype=f64),
        False,
    )


def confirm_after_s(confirm_s: float, cpa_fraction: float, cpa_time_s: float) -> float:
    """How long a threat whose closest approach is ``cpa_time_s`` (s) away must last before
    it is confirmed, s: ``confirm_s``, or ``cpa_fraction`` of the time left if that is
    shorter. The wait guards against a threat that flickers; alerted 1.1 s before its closest
    approach, half a second was half the time an escape had (``small-uas-manoeuvring`` seed
    1's 3724: 1.1 m inside; confirmed after a tenth of the time left, it keeps clear)."""
    return min(confirm_s, cpa_fraction * max(cpa_time_s, 0.0))


def most_urgent(threats: list[Threat]) -> Threat | None:
    """The threat whose closest approach comes first."""
    return min(threats, key=lambda t: t.cpa_time_s) if threats else None


def conflicts(
    scene: Scene,
    own_velocity_m_s: ArrayLike,
    extra_m: float,
    horizon_s: float,
    tracks: TrackFilterSettings | None = None,
) -> bool:
    """Whether flying ``own_velocity_m_s`` brings any closing track inside its protected
    radius plus ``extra_m`` within the horizon; given the receiver's ``tracks`` settings, each
    filtered track's radius as widened on that course (:func:`course_widening_m`)."""
    extra = (
        extra_m if tracks is None else extra_m + course_widening_m(scene, own_velocity_m_s, tracks)
    )
    return bool(find_threats(scene, extra, horizon_s, own_velocity_m_s, strictly_closing=True))


def course_widening_m(
    scene: Scene, own_velocity_m_s: ArrayLike, tracks: TrackFilterSettings
) -> float | NDArray[np.float64]:
    """What each filtered track's protected radius grows by, m (0 or (K,)), when the vehicle
    flies ``own_velocity_m_s`` (NED m/s) instead of its present velocity: the scene widens a
    filtered track for its velocity's error until its closest approach on the present
    velocity (``guidance.track_filter.approach_widening_m``), and a course with a later closest
    approach carries that error further. Never less than on the present velocity: a course
    handed back to is judged at least as widely as the alert now judges the track. A course
    back to the mission judged with an avoidance course's widening (the track opening on it,
    so widened for no time at all) was handed back to beside a slow intruder it overtook
    there: the alert took the vehicle again 1.6 s later (demo-multi, flown live)."""
    if scene.uncertainty_m is None or scene.ownship is None or tracks.velocity_sigma_m_s == 0.0:
        return 0.0
    own = scene.own
    course = np.asarray(own_velocity_m_s, dtype=np.float64)
    p, v = scene.position_m, scene.velocity_m_s
    then = approach_widening_m(p, v, own.position_m, course, tracks)
    now = approach_widening_m(p, v, own.position_m, own.velocity_m_s, tracks)
    # A filtered track's uncertainty is > 0 (its report's floor); an exact one or an obstacle 0.
    return np.where(scene.uncertainty_m > 0.0, np.maximum(then - now, 0.0), 0.0)


def still_closing(scene: Scene, ids: tuple[str, ...]) -> bool:
    """Whether any of the tracks ``ids`` is still there and closing on the ownship."""
    if scene.ownship is None:
        return False
    wanted = np.array([i in ids for i in scene.ids], dtype=bool)
    return bool((wanted & (scene.closing_product > 0.0)).any())
