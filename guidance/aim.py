"""Aim point of minimum angle shift: which tangent, in which plane, against which intruder.

In 3D the paper reduces the problem to a plane (section 4.1). Two planes are offered here:

* ``horizontal`` (the paper's B_xy): the relative velocity's horizontal part turns, its vertical
  part is kept; the protected volume is taken as the vertical cylinder over the protected
  circle, which is conservative for a sphere.
* ``vertical``: the relative velocity turns in the vertical plane that contains it; the sphere's
  cross-section by that plane is the circle to clear.

For each threatening track, each plane allowed and each side, the candidate is the relative
velocity turned onto that tangent with its magnitude kept (the paper's assumption), giving the
ownship velocity ``v_rel' + v_obs``. A candidate is valid when that velocity respects the
airframe's limits and leaves every other track's cone too: the valid candidates are the edges of
the union of the collision cones. The one of smallest angle shift wins; its track is binding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from guidance.cone import (
    COINCIDENT_RANGE_M,
    Geometry,
    closest_of_states,
    collision_cone,
    entry_time_rows,
    least_clearance_rows,
)
from guidance.frames import unit_vector, wrap_pi
from guidance.kernel_args import kernel_array
from guidance.kinematics import ramped_offsets_m, track_offsets_m
from guidance.limits import VehicleLimits, velocity_within_limits

TIE_TOLERANCE_RAD = 1e-6
"""Two shifts closer than this are a tie, settled by the configured side."""

ALERT_MARGIN_FRACTION = 0.5
"""A track is a threat when its closest approach falls inside its protected radius plus this
fraction of the separation margin. Converged on the tangent of R + margin, the closest approach
sits half a margin outside that alert radius, so a flown plan does not alert again; a
candidate tangent is checked against the other tracks' alert radii for the same reason."""

RELEASE_MARGIN_FRACTION = 0.75
"""A threat is released only outside its protected radius plus this fraction of the margin
(hysteresis: a track on the cone's edge does not make the alert chatter)."""

COURSE_MARGIN_FRACTION = 0.25
"""A plan's course is planned anew for a track other than its binding one that comes inside its
protected radius plus this fraction of the separation margin on it (or its alert margin, when
more). The aim was checked against the alert radius (half the margin); a quarter leaves the
law's convergence and the altitude guard room without a re-plan, while an exactly known track
is no longer passed at the bare protected radius, which those same small deviations spend."""

DOWN = np.array([0.0, 0.0, 1.0])

SPEED_CHANGE_MIN_SPEED_M_S = 0.5
"""Below this ground speed the ownship has no heading to keep: no speed change is offered."""


class Plane(StrEnum):
    HORIZONTAL = "horizontal"
    VERTICAL = "vertical"


@dataclass(frozen=True)
class PlaneBasis:
    """An avoidance plane through the ownship: in-plane axes e1, e2 and normal e3 (NED)."""

    plane: Plane
    e1: NDArray[np.float64]
    e2: NDArray[np.float64]
    e3: NDArray[np.float64]

    _to: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    """(3, 2): NED -> plane by one product (the decision loop calls these every tick)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "_to", np.stack([self.e1, self.e2], axis=1))

    def to_plane(self, vec: ArrayLike) -> NDArray[np.float64]:
        """(..., 3) NED -> (..., 2) in-plane coordinates."""
        return np.asarray(vec, dtype=float) @ self._to

    def from_plane(self, vec2: ArrayLike) -> NDArray[np.float64]:
        """(..., 2) in-plane coordinates -> (..., 3) NED."""
        return np.asarray(vec2, dtype=float) @ self._to.T


HORIZONTAL_BASIS = PlaneBasis(
    Plane.HORIZONTAL, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), DOWN.copy()
)


def vertical_basis(rel_vel_m_s: ArrayLike, rel_pos_m: ArrayLike) -> PlaneBasis:
    """The vertical plane containing the relative velocity (or, if it is vertical, the line of
    sight); e1 horizontal along it, e2 down, so positive angles descend."""
    for vec in (np.asarray(rel_vel_m_s, dtype=float), np.asarray(rel_pos_m, dtype=float)):
        h = np.array([vec[0], vec[1], 0.0])
        n = np.linalg.norm(h)
        if n > 1e-6:
            e1 = h / n
            return PlaneBasis(Plane.VERTICAL, e1, DOWN.copy(), np.cross(e1, DOWN))
    return PlaneBasis(
        Plane.VERTICAL, np.array([1.0, 0.0, 0.0]), DOWN.copy(), np.array([0.0, -1.0, 0.0])
    )


@dataclass(frozen=True)
class AimPoint:
    """The chosen aim point B and everything eq 13 needs to fly to it."""

    track_index: int
    """Index of the binding intruder in the arrays given."""
    side: int
    """+1: tangent at los + gamma (right turn / dive); -1: los - gamma (left turn / climb)."""
    basis: PlaneBasis
    theta0_rad: float
    """In-plane sight angle from the ownship to B at t0: the tangent direction."""
    psi0_rad: float
    """In-plane relative-velocity angle at t0."""
    angle_shift_rad: float
    """3D angle between the relative velocity now and once the law has converged."""
    aim_offset_m: NDArray[np.float64]
    """B relative to the binding intruder's centre, NED m (fixed in the intruder's frame)."""
    range_to_aim_m: float
    """In-plane distance from the ownship to B at t0 (r_Bu0)."""
    rel_speed_in_plane_m_s: float
    """Magnitude of the in-plane relative velocity, held by the law."""
    rel_vel_out_of_plane_m_s: NDArray[np.float64]
    """The relative velocity's part normal to the plane, kept as it is (NED m/s)."""
    aim_radius_m: float
    """Radius of the circle whose tangent is flown (protected radius plus margin)."""
    own_velocity_after_m_s: NDArray[np.float64]
    """Ownship velocity once converged on the tangent, NED m/s."""
    speed_change: bool = False
    """The tangent is reached by a change of speed on the course flown (the heading kept),
    not by eq 13's turn: the ownship flies ``own_velocity_after_m_s`` at once."""

    @property
    def t_reach_s(self) -> float:
        """T_reach = r_Bu0 / v_rel (section 3.4; in 3D the in-plane speed, section 4.2)."""
        return self.range_to_aim_m / self.rel_speed_in_plane_m_s


@dataclass(frozen=True)
class Candidate:
    """One tangent considered, valid or with the reason it was not."""

    track_index: int
    plane: Plane
    side: int
    angle_shift_rad: float
    valid: bool
    reason: str


@dataclass(frozen=True)
class AimChoice:
    """The result of :func:`choose_aim_point`: the aim point, or why there is none."""

    aim: AimPoint | None
    candidates: tuple[Candidate, ...]
    reason: str


def _aim_radius(radius_m: float, margin_m: float, range_m: float) -> float:
    """The radius whose tangent is flown: the protected radius plus the margin, or, for a track
    already inside that circle (but outside the protected one) at in-plane range ``range_m``,
    halfway from the protected radius to that range, m: a tangent still exists and still
    clears."""
    full = radius_m + margin_m
    if radius_m < range_m <= full:
        return radius_m + 0.5 * (range_m - radius_m)
    return full


def _plane_range(basis: PlaneBasis, p: NDArray) -> float:
    """A track's range in the avoidance plane (horizontal) or in 3D (vertical plane), m."""
    if basis.plane is Plane.HORIZONTAL:
        return math.hypot(float(p[0]), float(p[1]))
    return float(np.linalg.norm(p))


def _plane_cone(basis: PlaneBasis, p: NDArray, v: NDArray, radius: float):
    """In-plane cone of one track: projected geometry and the circle to clear (or None)."""
    p2, v2 = basis.to_plane(p), basis.to_plane(v)
    if basis.plane is Plane.HORIZONTAL:
        rho = radius
    else:
        off = float(p @ basis.e3)
        if abs(off) >= radius:
            return None, p2, v2, 0.0
        rho = float(np.sqrt(radius**2 - off**2))
    return collision_cone(p2[None], v2[None], rho), p2, v2, rho


def choose_aim_point(
    own_vel_m_s: ArrayLike,
    rel_pos_m: ArrayLike,
    obs_vel_m_s: ArrayLike,
    radius_m: ArrayLike,
    threats: ArrayLike,
    limits: VehicleLimits,
    *,
    margin_m: float = 0.0,
    horizon_s: float = np.inf,
    allow_vertical: bool = False,
    tie_side: int = 1,
    sides: tuple[int, ...] = (-1, 1),
    tie_band_rad: float = 0.0,
    vertical_room_m: tuple[float, float] = (math.inf, math.inf),
    altitude_guard_gain_per_s: float = math.inf,
    speed_change: bool = False,
) -> AimChoice:
    """Choose the aim point of minimum angle shift against K tracks.

    Args:
        own_vel_m_s: (3,) ownship velocity, NED m/s.
        rel_pos_m: (K, 3) intruder positions seen from the ownship, NED m.
        obs_vel_m_s: (K, 3) intruder velocities, NED m/s.
        radius_m: (K,) combined protected radius of each pair, m.
        threats: (K,) bool, the tracks to avoid (the others are only checked against).
        limits: the ownship's limits; a candidate velocity outside them is invalid.
        margin_m: added to each radius for the circle whose tangent is flown.
        horizon_s: a candidate only has to clear conflicts entered sooner than this.
        allow_vertical: also consider the vertical plane.
        tie_side: the side taken when both sides need the same shift (+1 right, -1 left).
        sides: the sides allowed (the paper's cases fix one).
        tie_band_rad: shifts this close are a tie too: with uncertain tracks, which side needs
            less cannot be told apart within it, and two aircraft that each avoid the other
            must not choose by their own noise (head-on, both turn to ``tie_side``).
        vertical_room_m: how far the ownship may climb and descend from here (m, both >= 0):
            a vertical-plane candidate whose climb or descent to its tangent point needs more
            is invalid (the altitude band would stop it short of the tangent).
        altitude_guard_gain_per_s: the altitude guard slows a climb or descent to this gain
            times the room left (1/s): the room a candidate needs grows by its vertical speed
            over the gain, where the guard would begin to hold it back.
    """
    own_v = np.asarray(own_vel_m_s, dtype=float)
    p = np.asarray(rel_pos_m, dtype=float).reshape(-1, 3)
    vo = np.asarray(obs_vel_m_s, dtype=float).reshape(-1, 3)
    radius = np.broadcast_to(np.asarray(radius_m, dtype=float), p.shape[:1])
    threat = np.asarray(threats, dtype=bool).reshape(-1)
    rel_v = own_v[None, :] - vo

    candidates: list[Candidate] = []
    valid: list[tuple[float, float, int, int, int, AimPoint]] = []
    # Tangents that only fail by entering another cone, with how far in: the least bad of
    # them is flown when the union of the cones leaves no edge at all.
    least_bad: list[tuple[float, int, AimPoint, str]] = []
    planes = [Plane.HORIZONTAL, Plane.VERTICAL] if allow_vertical else [Plane.HORIZONTAL]
    alert_radius = radius + ALERT_MARGIN_FRACTION * margin_m
    for k in np.flatnonzero(threat):
        for plane in planes:
            basis = (
                HORIZONTAL_BASIS if plane is Plane.HORIZONTAL else vertical_basis(rel_v[k], p[k])
            )
            aim_r = _aim_radius(float(radius[k]), margin_m, _plane_range(basis, p[k]))
            cone, _, v2, rho = _plane_cone(basis, p[k], rel_v[k], aim_r)
            if cone is None:
                for s in sides:
                    candidates.append(
                        Candidate(int(k), plane, s, np.nan, False, "plane misses the sphere")
                    )
                continue
            geometry = Geometry(int(cone.geometry[0]))
            if geometry in (Geometry.INSIDE_PROTECTED, Geometry.COINCIDENT):
                for s in sides:
                    candidates.append(
                        Candidate(
                            int(k), plane, s, np.nan, False, f"{geometry.name.lower()}: no tangent"
                        )
                    )
                continue
            speed2 = float(cone.rel_speed_m_s[0])
            if speed2 <= 1e-6:
                for s in sides:
                    candidates.append(
                        Candidate(int(k), plane, s, np.nan, False, "no in-plane relative motion")
                    )
                continue
            out_of_plane = rel_v[k] - basis.from_plane(v2)
            for s, theta0, rel_speed, shift, speed_kept in _variants(
                cone,
                basis,
                sides,
                own_v,
                rel_v[k],
                vo[k],
                out_of_plane,
                speed2,
                limits,
                speed_change and plane is Plane.HORIZONTAL,
            ):
                along = basis.from_plane(unit_vector(theta0))
                new_rel = along * rel_speed + out_of_plane
                own_after = new_rel + vo[k]
                ok, why, depth = _check_candidate(
                    own_after, int(k), p, vo, alert_radius, horizon_s, limits
                )
                if ok and plane is Plane.VERTICAL:
                    short = _vertical_room_why(
                        float(own_after[2]),
                        float(cone.tangent_length_m[0]) / rel_speed,
                        vertical_room_m,
                        altitude_guard_gain_per_s,
                    )
                    if short:
                        ok, why, depth = False, short, np.inf
                tangent_pt = basis.from_plane(cone.tangent_point_m[0, 0 if s < 0 else 1])
                candidates.append(Candidate(int(k), plane, s, shift, ok, why))
                if ok or np.isfinite(depth):
                    aim = AimPoint(
                        track_index=int(k),
                        side=s,
                        basis=basis,
                        theta0_rad=theta0,
                        psi0_rad=float(cone.rel_angle_rad[0]),
                        angle_shift_rad=shift,
                        aim_offset_m=tangent_pt - p[k],
                        range_to_aim_m=float(cone.tangent_length_m[0]),
                        rel_speed_in_plane_m_s=rel_speed,
                        rel_vel_out_of_plane_m_s=out_of_plane,
                        aim_radius_m=rho,
                        own_velocity_after_m_s=own_after,
                        speed_change=speed_kept,
                    )
                    if not ok:
                        least_bad.append((depth, len(least_bad), aim, why))
                        continue
                    # Sort key: shift (ties broken by the change of the ownship's velocity, a
                    # speed change against the turn onto the same tangent; then side; then
                    # plane, horizontal first).
                    valid.append(
                        (
                            round(shift / TIE_TOLERANCE_RAD),
                            round(float(np.linalg.norm(own_after - own_v)), 3),
                            0 if s == tie_side else 1,
                            0 if plane is Plane.HORIZONTAL else 1,
                            len(valid),
                            aim,
                        )
                    )
    if not valid and least_bad:
        depth, _, aim, why = min(least_bad, key=lambda item: item[:2])
        return AimChoice(
            aim,
            tuple(candidates),
            f"no tangent clears every cone: track {aim.track_index} "
            f"{aim.basis.plane.value} side {aim.side:+d} {why} least ({depth:.1f} m inside)",
        )
    if not valid:
        if not threat.any():
            return AimChoice(None, tuple(candidates), "no threat to avoid")
        reasons = "; ".join(
            f"track {c.track_index} {c.plane.value} side {c.side:+d}: {c.reason}"
            for c in candidates
        )
        return AimChoice(None, tuple(candidates), f"no tangent clears every cone ({reasons})")
    valid.sort(key=lambda item: item[:5])
    best = valid[0][5]
    if tie_band_rad > 0.0 and best.side != tie_side:
        # The sense convention: the tie side wins when it needs less than the band more.
        for *_, aim in valid:
            same_plane = aim.basis.plane is best.basis.plane
            if aim.side == tie_side and same_plane:
                if aim.angle_shift_rad <= best.angle_shift_rad + tie_band_rad:
                    best = aim
                break
    why = (
        f"track {best.track_index}: {best.basis.plane.value} tangent side {best.side:+d}, "
        f"shift {np.degrees(best.angle_shift_rad):.1f} deg, smallest of {len(valid)} valid "
        f"of {len(candidates)} candidates"
    )
    return AimChoice(best, tuple(candidates), why)


def horizontal_edge_velocity(
    own_vel_m_s: NDArray[np.float64],
    rel_pos_m: NDArray[np.float64],
    obs_vel_m_s: NDArray[np.float64],
    radius_m: float,
    margin_m: float,
    side: int,
    limits: VehicleLimits,
) -> NDArray[np.float64] | None:
    """:func:`choose_aim_point`'s horizontal candidate for one track (``rel_pos_m`` NED m,
    ``obs_vel_m_s`` NED m/s, protected radius m) on one ``side``: the ownship velocity (NED m/s)
    that puts the relative velocity on that tangent of the circle of radius plus ``margin_m``,
    its speed kept (within the band); None where that candidate is invalid. For a caller that
    re-chooses the edge every tick (greedy_vo) without the whole choice's bookkeeping."""
    rel_v = own_vel_m_s - obs_vel_m_s
    rng = math.hypot(float(rel_pos_m[0]), float(rel_pos_m[1]))
    aim_r = _aim_radius(radius_m, margin_m, rng)
    speed2 = math.hypot(float(rel_v[0]), float(rel_v[1]))
    # No tangent inside the circle (or on the track), none without in-plane relative motion.
    if rng < COINCIDENT_RANGE_M or rng <= aim_r or speed2 <= 1e-6:
        return None
    los = math.atan2(float(rel_pos_m[1]), float(rel_pos_m[0]))
    theta0 = float(wrap_pi(los + side * math.asin(aim_r / rng)))
    along = np.array([math.cos(theta0), math.sin(theta0), 0.0])
    out_of_plane = np.array([0.0, 0.0, float(rel_v[2])])
    rel_speed = _speed_on_tangent(along, out_of_plane + obs_vel_m_s, speed2, limits)
    own_after = along * rel_speed + out_of_plane + obs_vel_m_s
    if not bool(velocity_within_limits(own_after, limits)):
        return None
    return own_after


ESCAPE_HEADINGS = 72
"""Headings (every 5 degrees) an escape chooses among."""
ESCAPE_LOOK_S = np.array([0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0])
"""Times ahead (s) at which an escape heading's separations are judged: the near field."""


def escape_accel_m_s2(limits: VehicleLimits) -> float:
    """The acceleration an escape is judged to change velocity at, m/s^2: the lesser of the
    normal and tangential limits (a reversal is a turn and a braking at once); inf if
    neither is bounded."""
    return float(min(limits.max_normal_accel_m_s2, limits.max_tangential_accel_m_s2))


def escape_velocity(
    rel_pos_m: ArrayLike,
    obs_vel_m_s: ArrayLike,
    radius_m: ArrayLike,
    nearest: int,
    limits: VehicleLimits,
    own_velocity_m_s: ArrayLike | None = None,
    turn_rate_rad_s: ArrayLike | None = None,
    turn_for_s: float = 0.0,
    outside_margin_m: float = 0.0,
) -> NDArray[np.float64]:
    """Inside (or at the edge of) a protected circle: no tangent exists, escape.

    Among ESCAPE_HEADINGS horizontal headings at the maximum speed, the one whose straight
    course keeps the largest least clearance (distance minus protected radius) to every track
    over the next ESCAPE_LOOK_S, ties going to straight away from track ``nearest``. Fleeing one
    intruder must not fly into another. A track the vehicle is already inside counts by how
    much deeper the course takes it than it is now (its clearance less today's): its depth
    now is the same on every heading and would otherwise outweigh a track outside that one
    heading runs into and another clears. ``rel_pos_m`` (K, 3) are the tracks seen from the
    ownship, NED m; ``obs_vel_m_s`` (K, 3) NED m/s; ``radius_m`` (K,) m. Given
    ``own_velocity_m_s`` (NED m/s), each course is judged as the vehicle flies into it: its
    velocity going over from this one at the acceleration the limits give
    (``guidance.kinematics.ramped_offsets_m``), not as if it were flown at once. Given
    ``turn_rate_rad_s`` ((K,) rad/s, as measured), each track is judged turning on at its rate
    for ``turn_for_s`` (s), then straight (``guidance.kinematics.turning_offsets_m``). A track
    the vehicle is not inside counts by its clearance less ``outside_margin_m`` (m): the
    score of a track it is inside begins at 0 on every heading, and without a margin another
    track mattered only once a heading all but ran into it. Returns NED m/s.
    """
    p = np.asarray(rel_pos_m, dtype=float).reshape(-1, 3)
    vo = np.asarray(obs_vel_m_s, dtype=float).reshape(-1, 3)
    radius = np.broadcast_to(np.asarray(radius_m, dtype=float), p.shape[:1])
    h = np.array([p[nearest, 0], p[nearest, 1], 0.0])
    n = float(np.linalg.norm(h))
    away = -h / n if n > 1e-6 else np.array([1.0, 0.0, 0.0])
    speed = limits.max_speed_m_s if np.isfinite(limits.max_speed_m_s) else 1.0
    rng = np.linalg.norm(p, axis=-1)
    # A track's score is its clearance, raised by its depth now when it is inside (> 0).
    depth = np.maximum(radius - rng, 0.0)
    # A track outside is kept the margin further off (its depth is 0).
    radius = np.where(depth > 0.0, radius, radius + outside_margin_m)
    # Only the tracks that may be the lowest scored on some heading can set a heading's
    # score: one whose least possible score over the look-ahead exceeds another's greatest
    # never does, and leaving it out changes no score (among 200 tracks this was 115,000
    # distances a call).
    own_v = None if own_velocity_m_s is None else np.asarray(own_velocity_m_s, dtype=float)
    fastest = speed if own_v is None else max(speed, float(np.linalg.norm(own_v)))
    rel_speed = fastest + np.linalg.norm(vo, axis=-1)
    reach = rel_speed * float(ESCAPE_LOOK_S.max())
    base = rng - radius + depth
    may = base - reach <= float((base + reach).min())
    turn = None if turn_rate_rad_s is None else np.asarray(turn_rate_rad_s, dtype=float)
    if not may.all():
        p, vo, radius, depth = p[may], vo[may], radius[may], depth[may]
        turn = None if turn is None else turn[may]
    angles = np.arange(ESCAPE_HEADINGS) * (2.0 * np.pi / ESCAPE_HEADINGS)
    cand = np.zeros((ESCAPE_HEADINGS, 3))
    cand[:, 0], cand[:, 1] = np.cos(angles) * speed, np.sin(angles) * speed
    if own_v is None:
        own_m = cand[:, None, :] * ESCAPE_LOOK_S[None, :, None]
    else:
        own_m = ramped_offsets_m(own_v, cand, ESCAPE_LOOK_S, escape_accel_m_s2(limits))
    # A turning track on its arc (its length no more than straight: the prune holds).
    track_m = track_offsets_m(vo, turn, ESCAPE_LOOK_S, turn_for_s)
    # Separation from track k at time tau on course j (where the track is less the vehicle),
    # less its radius, plus its depth: the least over every time and track, per course.
    worst = least_clearance_rows(
        kernel_array(p),
        kernel_array(track_m),
        kernel_array(own_m),
        kernel_array(radius),
        kernel_array(depth),
    )
    # Clearances within a centimetre are a tie: then the heading nearest "away" wins.
    score = np.round(worst, 2) + 1e-4 * (cand @ away) / speed
    return cand[int(np.argmax(score))]


def _variants(
    cone,
    basis: PlaneBasis,
    sides: tuple[int, ...],
    own_v: NDArray,
    rel_v: NDArray,
    vo: NDArray,
    out_of_plane: NDArray,
    speed2: float,
    limits: VehicleLimits,
    speed_change: bool,
) -> list[tuple[int, float, float, float, bool]]:
    """The ways onto each side's tangent of one track's cone: (side, tangent angle rad,
    relative speed m/s, angle shift rad, heading kept). The paper's turn keeps the relative
    speed (``_speed_on_tangent``); with ``speed_change`` (horizontal plane) the same tangent is
    also offered at the relative speed that keeps the ownship's heading, when the speed that
    needs is within the band: the intruder is let past, or passed, by a change of speed."""
    out = []
    heading = math.hypot(float(own_v[0]), float(own_v[1]))
    speed_change = speed_change and heading >= SPEED_CHANGE_MIN_SPEED_M_S
    ux, uy = (float(own_v[0]) / heading, float(own_v[1]) / heading) if speed_change else (0.0, 0.0)
    for s in sides:
        theta0 = float(cone.tangent_rad[0, 0 if s < 0 else 1])
        along = basis.from_plane(unit_vector(theta0))
        rel_speed = _speed_on_tangent(along, out_of_plane + vo, speed2, limits)
        shift = _angle_between(rel_v, along * rel_speed + out_of_plane)
        out.append((s, theta0, rel_speed, shift, False))
        if not speed_change:
            continue
        # speed * u - lam * along = v_obs (horizontal): the ownship on its heading u at
        # ``speed``, the relative velocity on the tangent at ``lam``.
        ax, ay = math.cos(theta0), math.sin(theta0)
        bx, by = float(vo[0]), float(vo[1])
        det = ax * uy - ux * ay
        if abs(det) < 1e-6:
            continue  # the tangent runs along the heading: no speed reaches it
        speed = (ax * by - bx * ay) / det
        lam = (ux * by - uy * bx) / det
        if lam > 0.1 and max(limits.min_speed_m_s, 0.0) <= speed <= limits.max_speed_m_s:
            out.append((s, theta0, lam, shift, True))
    return out


def _speed_on_tangent(
    along: NDArray, rest: NDArray, rel_speed: float, limits: VehicleLimits
) -> float:
    """The relative speed (m/s) to fly along the tangent ``along`` (a unit NED vector): the
    paper's, the current relative speed kept, unless that asks the ownship for a speed outside
    its band (``rest`` is the rest of the ownship velocity, the intruder's and the out-of-plane
    part); then the relative speed that puts the ownship at the band's edge on the same tangent,
    if there is one. The turn onto the tangent is the same; only its speed differs, and the law
    holds that speed as it holds the paper's."""
    own = along * rel_speed + rest
    speed = float(np.sqrt(own @ own))
    if limits.min_speed_m_s - 1e-9 <= speed <= limits.max_speed_m_s + 1e-9:
        return rel_speed
    target = limits.max_speed_m_s if speed > limits.max_speed_m_s else limits.min_speed_m_s
    # |lambda * along + rest| = target: the root with lambda > 0 nearest the kept speed.
    b = float(along @ rest)
    disc = b * b - float(rest @ rest) + target * target
    if disc < 0.0 or not np.isfinite(target):
        return rel_speed
    roots = [r for r in (-b + np.sqrt(disc), -b - np.sqrt(disc)) if r > 1e-6]
    if not roots:
        return rel_speed
    return float(min(roots, key=lambda r: abs(r - rel_speed)))


def _angle_between(a: NDArray, b: NDArray) -> float:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-12 or nb < 1e-12:
        return 0.0
    return float(np.arccos(np.clip(a @ b / (na * nb), -1.0, 1.0)))


def _vertical_room_why(
    vz_m_s: float, t_reach_s: float, room_m: tuple[float, float], gain_per_s: float
) -> str:
    """Why a vertical candidate flying ``vz_m_s`` (NED: > 0 descends) for ``t_reach_s`` to its
    tangent point does not fit the room to climb and descend (``room_m``), or ""."""
    up, down = room_m
    need = abs(vz_m_s) * t_reach_s + abs(vz_m_s) / gain_per_s
    room = down if vz_m_s > 0 else up
    if need <= room:
        return ""
    way = "descends" if vz_m_s > 0 else "climbs"
    return f"{way} {need:.1f} m to its tangent point, {room:.1f} m of altitude band left"


def _check_candidate(
    own_after: NDArray,
    k: int,
    p: NDArray,
    vo: NDArray,
    radius: NDArray,
    horizon_s: float,
    limits: VehicleLimits,
) -> tuple[bool, str, float]:
    """Whether the candidate is valid, why not, and (when it only enters other cones) how far
    inside the deepest one its closest approach falls (m; inf when it breaks a limit)."""
    if not bool(velocity_within_limits(own_after, limits)):
        why = f"needs ownship velocity {np.round(own_after, 2).tolist()} m/s, outside the limits"
        return False, why, np.inf
    if p.shape[0] == 1:
        return True, "clears the only cone", 0.0
    # Every row at once (no copies of the others), the binding track's own row left out.
    ca, closing = closest_of_states(p, vo, _ORIGIN, own_after)
    # Entered within the horizon, as the alert's test has it (threat_rows).
    entry = entry_time_rows(ca.time_s, ca.distance_m, closing, kernel_array(radius))
    conflict = (ca.distance_m < radius) & (entry <= horizon_s)
    conflict[k] = False
    if conflict.any():
        inside = np.where(conflict, radius - ca.distance_m, -np.inf)
        j = int(np.argmax(inside))
        return False, f"enters the cone of track {j}", float(inside[j])
    return True, "clears every cone", 0.0


_ORIGIN = np.zeros(3)
