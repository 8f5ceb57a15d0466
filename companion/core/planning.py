"""Planning and flying one avoidance over a Scene: the aim point, the law's parameters, the
escape, and the velocity command of each tick. The maths is ``guidance``'s; this module only
chooses which of it applies (the avoider's table decides when).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from companion.core.scene import Scene
from companion.core.settings import AvoiderConfig, Logic
from companion.core.threats import conflicts, find_threats
from guidance.aim import (
    ESCAPE_LOOK_S,
    HORIZONTAL_BASIS,
    AimChoice,
    AimPoint,
    Plane,
    choose_aim_point,
    escape_accel_m_s2,
    escape_velocity,
    horizontal_edge_velocity,
)
from guidance.cone import closest_of_states, tangent_miss_m
from guidance.engagement import aim_geometry, law_command_1, law_state_one
from guidance.frames import heading_change_rad, norm_last
from guidance.kernel_args import kernel_array
from guidance.kinematics import (
    TURN_MIN_SPEED_M_S,
    ramped_offsets_m,
    track_offsets_m,
    turning_offsets_m,
)
from guidance.law import (
    PAPER_NAV_GAIN,
    LawParameters,
    b1_bounds,
    paper_b1_per_s,
    paper_parameters,
    plain_pn_parameters,
)
from guidance.limits import (
    limit_velocity,
    model_limits,
    shape_command,
    velocity_within_limits,
)
from guidance.synthesis import Synthesis, synthesize
from guidance.vehicle_model import guard_vertical_1

SPEED_CHANGE_REACHED_M_S = 0.05
"""A change of speed has put the relative velocity on its tangent once the vehicle's velocity
is this close to the one held, m/s (the reports' tangent reached, the hand-back's "done")."""

ESCAPE_NEAR_FIELD_S = float(ESCAPE_LOOK_S.max())
"""When no turn onto a tangent fits the limits, the vehicle escapes only from a closest
approach this close in time (s): the look-ahead over which an escape heading is judged."""


@dataclass(frozen=True)
class Plan:
    """An engagement: eq 13 toward the aim point, and what it was chosen from."""

    aim: AimPoint
    choice_reason: str
    params: LawParameters
    b1_bounds: tuple[float, float]
    synthesis: Synthesis | None
    start_s: float
    track_id: str
    track_velocity_m_s: NDArray[np.float64]
    heading_shift_rad: float
    track_position_m: NDArray[np.float64] | None = None
    """Where the binding track was when planned (NED m), when tracks are uncertain: the law
    then flies against the track as planned, moving on at ``track_velocity_m_s``, not against
    each noisy estimate (the plan's hysteresis; a track leaving its predicted path by more than
    its uncertainty is planned for again)."""
    track_uncertainty_m: float = 0.0
    """How far the binding track could be from ``track_position_m`` when planned, m."""
    anchored_s: float = -math.inf
    """When the plan was last anchored on the binding track's manoeuvre or path (kept through
    it, ``kept_through_manoeuvre``), vehicle s."""
    """The ownship's planned heading change, rad: from its course when planned to the course
    once converged on the tangent, positive clockwise seen from above (a right turn)."""
    climb_change_m_s: float = 0.0
    """The planned change of vertical speed, m/s, positive up (vertical-plane resolutions)."""
    speed_change_m_s: float = 0.0
    """The planned change of horizontal speed on the course flown, m/s, positive faster (a
    change of speed, ``AimPoint.speed_change``: no eq 13 turn)."""
    start_height_m: float | None = None
    """The vehicle's height above home when planned, m (the altitude band's centre)."""
    reached_s: float | None = None
    hold_m_s: NDArray[np.float64] | None = None
    """The course held (NED m/s) once the binding track turned away from it
    (``held_through_manoeuvre``): flown as it is, no longer eq 13 against the track. None:
    the law is flown."""
    escape: bool = False
    provisional: bool = False
    """Flown for want of a feasible turn (an escape, or the turn predicted closest to clear):
    planned again every ``replan_min_interval_s`` (a feasible turn may have appeared)."""
    answered_ids: tuple[str, ...] = ()
    """The tracks other than the binding one whose threat this plan was made for: while it is
    flown, their threat on the way to B is no reason to plan again (planned for again, they
    would be planned for the same way, every re-plan interval)."""

    @property
    def turn_word(self) -> str:
        """What the vehicle itself does, in a word: right, left, climb, descend, slow, speed up,
        escape."""
        if self.escape:
            return "escape"
        if self.aim.speed_change:
            return "slow" if self.speed_change_m_s < 0 else "speed up"
        if self.aim.basis.plane is Plane.VERTICAL:
            return "climb" if self.climb_change_m_s > 0 else "descend"
        return "right" if self.heading_shift_rad > 0 else "left"


def speed_text(plan: Plan) -> str:
    """A change of speed in words: "slow to 8.6 m/s on course" (or "speed up to")."""
    assert plan.hold_m_s is not None
    return f"{plan.turn_word} to {float(np.linalg.norm(plan.hold_m_s[:2])):.1f} m/s on course"


def plan_summary(plan: Plan) -> dict:
    """The plan as the reports show it: aim point, the vehicle's turn, law parameters."""
    p = plan.params
    flown = not plan.aim.speed_change  # a change of speed flies no eq 13: no parameters
    out = {
        "track": plan.track_id,
        "plane": plan.aim.basis.plane.value,
        "turn": plan.turn_word,
        "heading_shift_deg": round(math.degrees(plan.heading_shift_rad), 2),
        "tangent_side": plan.aim.side,
        "angle_shift_rad": round(plan.aim.angle_shift_rad, 5),
        "theta0_rad": round(p.theta0_rad, 5),
        "psi0_rad": round(p.psi0_rad, 5),
        "N": p.nav_gain if flown else None,
        "c": round(p.c_rad, 5) if flown else None,
        "b0": round(p.b0_rad, 5) if flown else None,
        "b1": round(p.b1_per_s, 5) if flown else None,
        "b1_bounds": [round(b, 5) if math.isfinite(b) else None for b in plan.b1_bounds]
        if flown
        else None,
        "speed_change_m_s": round(plan.speed_change_m_s, 3),
        "t_reach_s": round(plan.aim.t_reach_s, 3),
        "aim_choice": plan.choice_reason,
    }
    if plan.synthesis is not None:
        out["synthesis"] = plan.synthesis.reason
        out["predicted_peak_load_factor_g"] = round(plan.synthesis.predicted_peak_load_factor_g, 4)
        out["feasible"] = plan.synthesis.feasible
    return out


def _new_plan(scene: Scene, aim: AimPoint, reason: str, params, bounds, synth) -> Plan:
    own = scene.own
    row = aim.track_index
    after = aim.own_velocity_after_m_s
    return Plan(
        aim=aim,
        choice_reason=reason,
        params=params,
        b1_bounds=bounds,
        synthesis=synth,
        start_s=scene.t_s,
        track_id=scene.ids[row],
        track_velocity_m_s=scene.velocity_m_s[row].copy(),
        heading_shift_rad=heading_change_rad(own.velocity_m_s, after),
        track_position_m=None if scene.uncertainty_m is None else scene.position_m[row].copy(),
        track_uncertainty_m=0.0 if scene.uncertainty_m is None else float(scene.uncertainty_m[row]),
        climb_change_m_s=float(own.velocity_m_s[2] - after[2]),
        start_height_m=own.height_m,
    )


SPEED_CHANGE_CHECK_STEP_S = 0.1
"""The time step a change of speed is flown in by :func:`speed_change_enters`, s."""


def speed_change_enters(
    scene: Scene, velocity_after_m_s: NDArray[np.float64], cfg: AvoiderConfig
) -> str | None:
    """Whether changing to ``velocity_after_m_s`` (NED m/s) along the course, at the
    tangential acceleration limit, brings the vehicle inside any track's protected radius plus
    a quarter of the margin (``course_radius_extra_m``) within the alert horizon, the tracks
    flying on (an exact one measured turning turns on for ``turn_continues_s``: slowing on its
    course out of an escape from an intruder turning toward it, a vehicle met it 1 s later);
    what it enters, or None."""
    return _course_enters(
        scene, velocity_after_m_s, cfg.limits.max_tangential_accel_m_s2, cfg, None
    )


def turn_enters_turning(
    scene: Scene, velocity_after_m_s: NDArray[np.float64], cfg: AvoiderConfig
) -> str | None:
    """Whether going over to ``velocity_after_m_s`` (NED m/s, a plan's course after B) at the
    acceleration an escape flies with brings the vehicle inside the protected radius plus
    ``course_radius_extra_m`` of a track measured turning, within the alert horizon, the track
    turning on for ``turn_continues_s``; what it enters, or None. The aim choice judges every
    track straight: an escape from an intruder turning toward the vehicle, traded for a turn
    onto another's tangent, came within the turning one's radius about 4 s later
    (``small-uas-manoeuvring`` seed 1's 10627)."""
    turn = scene.turn_rate_rad_s
    if turn is None or not turn.any():
        return None
    return _course_enters(
        scene, velocity_after_m_s, escape_accel_m_s2(cfg.limits), cfg, turn != 0.0
    )


def _course_enters(
    scene: Scene,
    velocity_after_m_s: NDArray[np.float64],
    accel_m_s2: float,
    cfg: AvoiderConfig,
    rows: NDArray[np.bool_] | None,
) -> str | None:
    """The first track (of ``rows``, default all) whose protected radius plus
    ``course_radius_extra_m`` the vehicle enters within the alert horizon as its velocity
    ramps from the present one to ``velocity_after_m_s`` at ``accel_m_s2`` (m/s^2), the tracks
    flying on as measured (turning for ``turn_continues_s``): what it enters, or None."""
    own = scene.own
    v1 = np.asarray(velocity_after_m_s, dtype=np.float64)
    t = np.arange(0.0, cfg.alert_horizon_s + 1e-9, SPEED_CHANGE_CHECK_STEP_S)
    # The velocity ramps from the present one to v1 at the limit, then holds v1.
    moved = ramped_offsets_m(own.velocity_m_s, v1[None], t, accel_m_s2)
    ahead = track_offsets_m(scene.velocity_m_s, scene.turn_rate_rad_s, t, cfg.turn_continues_s)
    tracks = scene.rel_position_m[None, :, :] + ahead.transpose(1, 0, 2)
    gap = np.sqrt(((tracks - moved[0][:, None, :]) ** 2).sum(axis=-1))  # (T, K)
    limit = scene.radius_m + cfg.course_radius_extra_m
    inside = gap < limit[None, :]
    if rows is not None:
        inside &= rows[None, :]
    if not inside.any():
        return None
    step, k = np.unravel_index(int(np.argmax(inside)), inside.shape)
    return f"enters {scene.ids[int(k)]}'s radius in {float(t[step]):.1f} s"


def inside_rows(scene: Scene, cfg: AvoiderConfig) -> NDArray[np.bool_]:
    """Which tracks the vehicle is inside the alert radius of (K,): no tangent to their
    circle exists from here, and they are escaped from."""
    return norm_last(scene.rel_position_m) < scene.radius_m + cfg.alert_radius_extra_m


def plan_avoidance(
    scene: Scene, threat_ids: tuple[str, ...], cfg: AvoiderConfig
) -> tuple[Plan | None, str]:
    """Choose the aim point and the law's parameters from here; (None, why) if nothing is
    flyable. A track already inside its alert radius is escaped from instead."""
    own = scene.own
    rel = scene.rel_position_m
    vel = scene.velocity_m_s
    radius = scene.radius_m
    inside = inside_rows(scene, cfg)
    if inside.any():
        j = int(np.argmax(inside))
        return escape_plan(scene, j, cfg), f"{scene.ids[j]} inside the protected circle: escaping"
    threat = np.array([i in threat_ids for i in scene.ids], dtype=bool)
    sides = (cfg.fixed_side,) if cfg.fixed_side is not None else (-1, 1)
    # A new plan's altitude band is taken about the height it starts from (Plan.start_height_m).
    room = vertical_room_m(scene, own.height_m, cfg)
    urgent = -1
    if threat.any():
        ca = scene.closest
        urgent = int(np.argmin(np.where(threat, ca.time_s, np.inf)))
        if cfg.logic is not Logic.ANGLESHIFT:
            # The compared logics know one threat at a time: the most urgent.
            threat = np.arange(len(threat)) == urgent

    def choose(speed_change: bool) -> AimChoice:
        return choose_aim_point(
            own.velocity_m_s,
            rel,
            vel,
            radius,
            threat,
            cfg.limits,
            margin_m=cfg.separation_margin_m,
            horizon_s=cfg.alert_horizon_s,
            allow_vertical=cfg.allow_vertical,
            tie_side=cfg.tie_side,
            sides=sides,
            tie_band_rad=tie_band_rad(scene, urgent, cfg),
            vertical_room_m=room,
            altitude_guard_gain_per_s=ALTITUDE_GUARD_GAIN_PER_S,
            speed_change=speed_change,
        )

    choice: AimChoice = choose(cfg.logic is Logic.ANGLESHIFT and cfg.allow_speed_change)
    if choice.aim is not None and choice.aim.speed_change:
        hit = speed_change_enters(scene, choice.aim.own_velocity_after_m_s, cfg)
        if hit is not None:
            # The aim choice judges the new velocity as if it were flown at once; slowing
            # from 12 m/s to 0.5 takes four seconds, and in small-uas encounter 95185 those
            # brought a second intruder inside its radius. A turn instead.
            choice = replace(choose(False), reason=f"{choice.reason}; speed change {hit}")
    fallback = ""
    if choice.aim is None and urgent >= 0:
        # The union of the cones leaves no tangent: clear the most urgent threat, checking the
        # others only until its closest approach (later conflicts get their own re-plan).
        choice = choose_aim_point(
            own.velocity_m_s,
            rel,
            vel,
            radius,
            np.arange(len(threat)) == urgent,
            cfg.limits,
            margin_m=cfg.separation_margin_m,
            horizon_s=float(scene.closest.time_s[urgent]),
            allow_vertical=cfg.allow_vertical,
            tie_side=cfg.tie_side,
            sides=sides,
            vertical_room_m=room,
            altitude_guard_gain_per_s=ALTITUDE_GUARD_GAIN_PER_S,
        )
        fallback = " (no tangent clears every cone: most urgent first)"
    if choice.aim is None:
        return None, choice.reason[:300]
    aim = choice.aim
    if aim.speed_change:
        # A change of speed on the course flown: the new velocity is held from the start
        # (shaped within the tangential and load-factor limits), and checked against every
        # track as a held course is; eq 13 is not flown.
        params = paper_parameters(aim.theta0_rad, aim.psi0_rad, PAPER_NAV_GAIN, 1.0)
        plan = _new_plan(scene, aim, choice.reason, params, (0.0, math.inf), None)
        speed = float(np.linalg.norm(aim.own_velocity_after_m_s[:2]))
        change = speed - float(np.linalg.norm(own.velocity_m_s[:2]))
        plan = replace(plan, hold_m_s=aim.own_velocity_after_m_s.copy(), speed_change_m_s=change)
        return plan, f"avoiding {plan.track_id}: {speed_text(plan)}" + fallback
    b0 = aim.psi0_rad - aim.theta0_rad
    bounds = b1_bounds(
        b0,
        aim.t_reach_s,
        aim.rel_speed_in_plane_m_s,
        cfg.limits.max_load_factor_g,
        cfg.synthesis.settle_epsilon_rad,
    )
    synth = None
    nav_gain = cfg.fixed_nav_gain if cfg.fixed_nav_gain is not None else PAPER_NAV_GAIN
    if cfg.logic is Logic.PAPER:
        b1 = paper_b1_per_s(bounds[0], bounds[1], aim.t_reach_s)
        params = paper_parameters(aim.theta0_rad, aim.psi0_rad, nav_gain, b1)
    elif cfg.logic in (Logic.PLAIN_PN, Logic.GREEDY_VO):
        params = plain_pn_parameters(aim.theta0_rad, aim.psi0_rad, nav_gain)
    elif cfg.fixed_nav_gain is not None and cfg.fixed_b1_per_s is not None:
        params = paper_parameters(
            aim.theta0_rad, aim.psi0_rad, cfg.fixed_nav_gain, cfg.fixed_b1_per_s
        )
    else:
        synth = synthesize(
            aim,
            own.position_m,
            own.velocity_m_s,
            scene.position_m,
            vel,
            radius,
            cfg.limits,
            replace(cfg.synthesis, time_constant_s=cfg.velocity_time_constant_s),
        )
        params = synth.params
        row = aim.track_index
        if not synth.flyable and float(scene.closest.time_s[row]) <= ESCAPE_NEAR_FIELD_S:
            # No (N, b1) flies onto the tangent within the load-factor limit, and the closest
            # approach is in the near field: the least bad would be shaped into something the
            # law never meant. Escape instead (re-chosen every tick) and plan again soon.
            why = f"escaping {scene.ids[row]}: no turn onto a tangent fits ({synth.reason})"
            return replace(escape_plan(scene, row, cfg), provisional=True), why[:300]
        if not synth.flyable:
            # Further out, an escape (the fastest heading that its near-field look-ahead
            # scores best) turned vehicles round for what a moment later was a small turn:
            # the least-bad turn is flown, shaped within the limits, and planned again.
            fallback += f" (no turn fits yet: {synth.reason}; planning again)"
    plan = _new_plan(scene, aim, choice.reason, params, bounds, synth)
    if synth is not None and not synth.flyable:
        plan = replace(plan, provisional=True)
    elif synth is not None and not synth.feasible:
        # Flyable, but predicted short of clearance from some track flying straight: the
        # turn with the most clearance is flown and planned again every re-plan interval.
        plan = replace(plan, provisional=True)
        short = -synth.predicted_min_clearance_m
        fallback += f" (predicted {short:.1f} m short of clearance: planning again)"
    txt = (
        f"avoiding {plan.track_id}: {plan.turn_word} "
        f"{abs(math.degrees(plan.heading_shift_rad)):.0f} deg, B in {aim.t_reach_s:.1f} s"
    )
    return plan, txt + fallback


def tie_band_rad(scene: Scene, row: int, cfg: AvoiderConfig) -> float:
    """How close two sides' shifts must be to count as a tie, rad: twice what track ``row``'s
    uncertainty makes of the geometry, the angle its position's subtends plus the turn of
    the relative velocity its velocity's (``uncertainty_sigmas`` of it) can make (0 for exact
    tracks, or none urgent)."""
    if scene.uncertainty_m is None or row < 0:
        return 0.0
    rel_p = scene.rel_position_m[row]
    rel_v = scene.own.velocity_m_s - scene.velocity_m_s[row]
    rng = float(np.sqrt(rel_p @ rel_p))
    speed = float(np.sqrt(rel_v @ rel_v))
    tracks = cfg.tracks
    sight = math.atan2(float(scene.uncertainty_m[row]), max(rng, 1e-6))
    course = math.atan2(tracks.sigmas * tracks.velocity_sigma_m_s, max(speed, 1e-6))
    return 2.0 * (sight + course)


def escape_command(scene: Scene, row: int, cfg: AvoiderConfig) -> NDArray[np.float64]:
    """The escape velocity from here: away from track ``row`` without flying into another, each
    course judged as the vehicle flies into it and each track turning on as measured (for
    ``turn_continues_s``)."""
    return escape_velocity(
        scene.rel_position_m,
        scene.velocity_m_s,
        scene.radius_m,
        row,
        cfg.limits,
        scene.own.velocity_m_s,
        scene.turn_rate_rad_s,
        cfg.turn_continues_s,
        cfg.course_radius_extra_m,
    )


def escape_plan(scene: Scene, row: int, cfg: AvoiderConfig) -> Plan:
    """A plan with no aim point: flee track ``row`` (re-chosen every tick)."""
    v = escape_command(scene, row, cfg)
    aim = AimPoint(
        track_index=row,
        side=1,
        basis=HORIZONTAL_BASIS,
        theta0_rad=float(math.atan2(v[1], v[0])),
        psi0_rad=0.0,
        angle_shift_rad=0.0,
        aim_offset_m=np.zeros(3),
        range_to_aim_m=1.0,
        rel_speed_in_plane_m_s=1.0,
        rel_vel_out_of_plane_m_s=np.zeros(3),
        aim_radius_m=0.0,
        own_velocity_after_m_s=v,
    )
    params = LawParameters(3.0, 0.0, 0.0, 1.0, aim.theta0_rad, 0.0)
    plan = _new_plan(scene, aim, "inside the protected circle", params, (0.0, math.inf), None)
    return replace(plan, escape=True)


ALTITUDE_GUARD_GAIN_PER_S = 0.5
"""Vertical speed (m/s) per metre the vehicle is inside the altitude guard's margin: it meets a
bound of the altitude band (or the floor) exponentially, never crossing it."""


def altitude_band_m(
    scene: Scene, reference_m: float | None, cfg: AvoiderConfig
) -> tuple[float, float] | None:
    """The heights above home (m) the guard keeps a command between: the floor
    (``min_altitude_agl_m``) or ``altitude_band_m`` below the lower of the reference height and
    the mission's next item, and that much above the higher; None when the height is unknown."""
    own = scene.ownship
    h = own.height_m if own is not None else None
    if h is None:
        return None
    heights = [x for x in (reference_m, scene.vehicle.mission_height_m) if x is not None]
    if not heights:
        heights = [h]
    low = max(cfg.min_altitude_agl_m, min(heights) - cfg.altitude_band_m)
    return low, max(heights) + cfg.altitude_band_m


def vertical_room_m(
    scene: Scene, reference_m: float | None, cfg: AvoiderConfig
) -> tuple[float, float]:
    """How far the vehicle may climb and descend from its height (m, >= 0) inside the altitude
    band; unbounded when its height is unknown."""
    band = altitude_band_m(scene, reference_m, cfg)
    h = scene.own.height_m
    if band is None or h is None:
        return math.inf, math.inf
    low, high = band
    return max(high - h, 0.0), max(h - low, 0.0)


def guard_altitude(
    cmd_m_s: NDArray[np.float64], scene: Scene, reference_m: float | None, cfg: AvoiderConfig
) -> NDArray[np.float64]:
    """The command with its vertical part held inside the altitude band (NED m/s): never below
    ``min_altitude_agl_m`` above home, nor further than ``altitude_band_m`` below or above the
    reference height (the avoidance's start) and the mission's next item. Unchanged when the
    vehicle's height is unknown."""
    own = scene.own
    h = own.height_m if own is not None else None
    band = altitude_band_m(scene, reference_m, cfg)
    if h is None or band is None:
        return cmd_m_s
    low, high = band
    # NED: a positive vertical speed descends. Descend at most k (h - low), climb at most
    # k (high - h): below the floor that forces a climb, above the band a descent.
    vz = guard_vertical_1(
        float(cmd_m_s[2]), float(h), float(low), float(high), ALTITUDE_GUARD_GAIN_PER_S
    )
    if vz == cmd_m_s[2]:
        return cmd_m_s
    out = np.array(cmd_m_s, dtype=float)
    out[2] = vz
    return out


def resume_velocity(
    scene: Scene, taken_m_s: NDArray[np.float64] | None, restore_mode: str | None
) -> NDArray[np.float64]:
    """The velocity the vehicle flies once handed back (NED m/s): when it goes back to its
    mission and the mission is known, the mission's next leg at its speed (the speed it was
    taken at if the autopilot did not say); else the velocity it was taken at."""
    own = scene.own
    base = taken_m_s if taken_m_s is not None else own.velocity_m_s
    v = scene.vehicle
    if restore_mode and restore_mode == v.mission_mode and v.mission_course is not None:
        speed = v.mission_speed_m_s or float(np.sqrt(base @ base))
        return v.mission_course * speed
    return base


@dataclass(frozen=True)
class Command:
    """One tick's velocity setpoint (NED m/s) and what produced it."""

    velocity_m_s: NDArray[np.float64]
    phase: str
    """"law" (eq 13 toward B), "tangent" (B reached, holding it), "escape", "edge" (greedy
    velocity obstacle) or "recover" (back toward the course before the hand-back)."""
    plan: Plan | None
    sight_angle_rad: float | None = None
    psi_cmd_rad: float | None = None
    intended_m_s: NDArray[np.float64] | None = None
    """The velocity the plan asks for now, within the limits but not shaped about the
    vehicle's own (what a vehicle that follows flies)."""


def planned_track(
    scene: Scene, plan: Plan, row: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The binding track's position and velocity (NED m, m/s) the law flies against now: as
    the scene gives it when tracks are exact, else as planned (``Plan.track_position_m``)."""
    if plan.track_position_m is None:
        return scene.position_m[row], scene.velocity_m_s[row]
    dt = scene.t_s - plan.start_s
    return plan.track_position_m + plan.track_velocity_m_s * dt, plan.track_velocity_m_s


def off_plan_m(scene: Scene, plan: Plan, row: int) -> float:
    """How much further the binding track is from where the plan expects it than the
    uncertainties allow, m (<= 0: within them; always 0 when tracks are exact): the estimate
    now and the one the plan was anchored on are both uncertain (their widenings together)."""
    if plan.track_position_m is None or scene.uncertainty_m is None:
        return 0.0
    expected, _ = planned_track(scene, plan, row)
    miss = scene.position_m[row] - expected
    allowed = math.hypot(float(scene.uncertainty_m[row]), plan.track_uncertainty_m)
    return float(np.sqrt(miss @ miss)) - allowed


def held_on_tangent(plan: Plan, row: int | None) -> bool:
    """Whether the plan holds the binding track on its planned path (uncertain tracks) and has
    converged on the tangent (before that, the law's course is still turning onto it)."""
    return plan.track_position_m is not None and row is not None and plan.reached_s is not None


def still_clears(
    scene: Scene, row: int, flown_m_s: NDArray[np.float64], horizon_s: float, extra_m: float = 0.0
) -> bool:
    """Held against its planned path (uncertain tracks), whether the binding track ``row``
    still stays outside its protected radius (widened by its uncertainty) plus ``extra_m`` on
    the course the plan asks for now (``flown_m_s``, NED m/s), within ``horizon_s``: the law no
    longer follows its estimate, so this is what notices a plan that stopped clearing it.
    Noise between that radius and the planned margin does not re-plan."""
    own = scene.own
    ca, closing = closest_of_states(
        scene.position_m[row : row + 1],
        scene.velocity_m_s[row : row + 1],
        own.position_m,
        np.asarray(flown_m_s, dtype=float),
        horizon_s,
    )
    return not (ca.distance_m[0] < scene.radius_m[row] + extra_m and closing[0] > 0.0)


def tangent_clears(scene: Scene, plan: Plan, row: int) -> bool:
    """Before the tangent is reached (uncertain tracks), whether the binding track ``row``
    still stays outside its protected radius (widened by its uncertainty) on the way the law
    takes: from where the vehicle is to B, then along the tangent (the relative velocity
    after), both in the frame of the track as planned (B is ``aim_offset_m`` from it), the
    track where its estimate is now. The law flies against the planned path and not the
    estimate, so an estimate that drifts across, within the uncertainties (``off_plan_m``) but
    toward the way, is noticed here; and so is a law that has not brought the vehicle onto
    the line to B (a slow overtake, whose closest approach comes before B).

    The radius is widened by the track's uncertainty now or when planned, whichever is less:
    an uncertainty that grows while the track goes unheard (a drop-out dead-reckons it) moves
    nothing the plan knew, and chasing it turned vehicles round from a circle swelling by 20 m
    a second; what the reports say when they come back does move the estimate."""
    expected, velocity = planned_track(scene, plan, row)
    # Each piece as a straight course's closest approach to the estimate: the segment run
    # over unit "time" from here to B, the tangent from B on (one compiled call).
    miss = tangent_miss_m(
        kernel_array(scene.own.position_m),
        kernel_array(scene.position_m[row]),
        kernel_array(expected),
        kernel_array(velocity),
        kernel_array(plan.aim.aim_offset_m),
        kernel_array(plan.aim.own_velocity_after_m_s),
    )
    radius = float(scene.radius_m[row])
    if scene.uncertainty_m is not None:
        radius -= max(float(scene.uncertainty_m[row]) - plan.track_uncertainty_m, 0.0)
    return miss >= radius


TURN_STEP_S = 0.2
"""The time step of a turning track's predicted path, s."""


def turn_continued_enters(
    scene: Scene, plan: Plan, row: int, course_m_s: NDArray[np.float64], cfg: AvoiderConfig
) -> bool:
    """Whether the binding track ``row``, turning on at the rate it has turned since the plan
    last took its velocity (for ``turn_continues_s``, then straight), comes within its
    protected radius plus the separation margin of the ownship flying ``course_m_s`` (NED
    m/s) within the alert horizon. A course that clears the track's straight path alone was
    held while the track, turning toward it, had seconds of its turn still to fly: the course
    came into conflict 2.3 s before the closest approach, too late for any turn (seed 1's 318
    of ``small-uas-all``, 2.96 m inside the protected radius, where the unequipped pair kept
    12.6 m clear). The rate is the heading change over the time since the plan took the
    velocity (horizontal; its speed and climb as now)."""
    v0 = plan.track_velocity_m_s
    v1 = scene.velocity_m_s[row]
    dt = scene.t_s - max(plan.anchored_s, plan.start_s)
    s0, s1 = math.hypot(v0[0], v0[1]), math.hypot(v1[0], v1[1])
    if dt <= 0.0 or min(s0, s1) < TURN_MIN_SPEED_M_S:
        return False
    turned = math.atan2(v0[0] * v1[1] - v0[1] * v1[0], v0[0] * v1[0] + v0[1] * v1[1])
    rate = turned / dt
    t = np.arange(1, int(cfg.alert_horizon_s / TURN_STEP_S) + 1) * TURN_STEP_S
    track = scene.position_m[row] + turning_offsets_m(v1, rate, t, cfg.turn_continues_s)[0]
    own = scene.own.position_m + t[:, None] * np.asarray(course_m_s, dtype=float)
    gap = np.linalg.norm(track - own, axis=1)
    now = float(np.linalg.norm(scene.position_m[row] - scene.own.position_m))
    # Entered, as the straight test counts it: closer than now (a track already inside the
    # margin and leaving is no conflict).
    return bool(((gap < scene.radius_m[row] + cfg.separation_margin_m) & (gap < now)).any())


def held_through_manoeuvre(
    scene: Scene, plan: Plan, row: int, flown_m_s: NDArray[np.float64], cfg: AvoiderConfig
) -> Plan | None:
    """The plan turned into holding the course flown now (``flown_m_s``, NED m/s), if the
    binding track ``row``'s manoeuvre left that course clear of it: within the limits, and no
    track in conflict with it (protected radius plus the whole separation
    margin, the hand-back's test, within the alert horizon), the binding track turning on
    included (``turn_continued_enters``). An intruder that avoids too turns
    away; eq 13 adds each of its turns to the ownship's command (``v_rel + v_obs``), and the two
    would turn after each other. None: the law flies on (``kept_through_manoeuvre``)."""
    if plan.escape:
        return None
    course = np.asarray(flown_m_s, dtype=float)
    if not bool(velocity_within_limits(course, cfg.limits)):
        return None
    if conflicts(scene, course, cfg.separation_margin_m, cfg.alert_horizon_s, cfg.tracks):
        return None
    if turn_continued_enters(scene, plan, row, course, cfg):
        return None
    return replace(
        plan,
        hold_m_s=course.copy(),
        reached_s=plan.reached_s if plan.reached_s is not None else scene.t_s,
        track_velocity_m_s=scene.velocity_m_s[row].copy(),
        anchored_s=scene.t_s,
    )


def kept_through_manoeuvre(
    scene: Scene, plan: Plan, row: int, change_m_s: NDArray[np.float64], cfg: AvoiderConfig
) -> Plan | None:
    """The plan flown on against the binding track's new velocity (it changed by
    ``change_m_s``, NED m/s), if it still does: eq 13 guides the relative velocity, so the
    tangent is the same relative to the track and the ownship's velocity once on it moves by
    the track's (horizontal) change. Kept when that velocity is within the limits and brings no
    other track into conflict (an intruder avoiding too turns away: planning again each time it
    does would have the two chase each other's turns), and clears the track turning on
    (``turn_continued_enters``): kept through each step of a long turn as though it were the
    last, a plan was re-anchored 1.2 s before a closest approach 6.8 m off (seed 2's 993 of
    ``small-uas-all``, a 92 deg turn). Held against its planned path, the plan is anchored on
    where the track is now. None: plan again."""
    if plan.escape or plan.aim.basis.plane is not Plane.HORIZONTAL:
        return None
    # A horizontal turn: the track's vertical speed (often the noisiest) moves nothing.
    after = plan.aim.own_velocity_after_m_s + np.array([change_m_s[0], change_m_s[1], 0.0])
    if not bool(velocity_within_limits(after, cfg.limits)):
        return None
    others = find_threats(scene, cfg.alert_radius_extra_m, cfg.alert_horizon_s, after)
    if any(t.id != plan.track_id for t in others):
        return None
    if turn_continued_enters(scene, plan, row, after, cfg):
        return None
    if held_on_tangent(plan, row) and not still_clears(scene, row, after, cfg.alert_horizon_s):
        # On the tangent the course is what is flown: one that no longer clears the track's
        # estimate is not kept by anchoring the plan on it (the law would not turn again).
        return None
    velocity = scene.velocity_m_s[row].copy()
    anchor = plan.track_position_m
    uncertainty = plan.track_uncertainty_m
    if anchor is not None and scene.uncertainty_m is not None:
        # Held against its path: the path from where the track is now, at its new velocity.
        anchor = scene.position_m[row] - velocity * (scene.t_s - plan.start_s)
        uncertainty = float(scene.uncertainty_m[row])
    return replace(
        plan,
        aim=replace(plan.aim, own_velocity_after_m_s=after),
        track_velocity_m_s=velocity,
        track_position_m=anchor,
        track_uncertainty_m=uncertainty,
        anchored_s=scene.t_s,
    )


def avoidance_command(
    scene: Scene, plan: Plan, last_command_m_s: NDArray | None, cfg: AvoiderConfig
) -> Command:
    """The velocity setpoint of this tick, shaped so that it never implies more than the
    load-factor limit through the autopilot's response, within speed and climb limits."""
    own = scene.own
    row = scene.index(plan.track_id)
    angles: tuple[float | None, float | None] = (None, None)
    if plan.escape:
        # Re-chosen every tick: this close, the geometry changes faster than a re-plan.
        raw = plan.aim.own_velocity_after_m_s if row is None else escape_command(scene, row, cfg)
        phase = "escape"
    elif plan.hold_m_s is not None:
        # The binding track turned away (its turns are not followed), or a change of speed.
        raw = plan.hold_m_s
        if plan.reached_s is None:
            miss = own.velocity_m_s - plan.hold_m_s
            if float(np.sqrt(miss @ miss)) <= SPEED_CHANGE_REACHED_M_S:
                plan = replace(plan, reached_s=scene.t_s)  # on the tangent
        phase = "tangent" if plan.reached_s is not None else "law"
    elif row is None:
        # The binding track is gone (timed out): keep the last command.
        raw = last_command_m_s if last_command_m_s is not None else own.velocity_m_s
        phase = "tangent" if plan.reached_s is not None else "law"
    else:
        track_p, track_v = planned_track(scene, plan, row)
        if cfg.logic is not Logic.GREEDY_VO:
            fused = _law_command(scene, plan, track_p, track_v, cfg)
            if fused is not None:
                return fused
        # (Greedy VO's edge, or a non-finite command: said with its value below.)
        ls = law_state_one(
            plan.aim,
            plan.params.nav_gain,
            plan.params.b0_rad,
            plan.params.b1_per_s,
            scene.t_s - plan.start_s,
            own.position_m,
            track_p,
            track_v,
        )
        if bool(ls.reached) and plan.reached_s is None:
            plan = replace(plan, reached_s=scene.t_s)
        raw = ls.own_velocity_cmd_m_s
        phase = "tangent" if plan.reached_s is not None else "law"
        if cfg.logic is Logic.GREEDY_VO:
            raw = _cone_edge_velocity(scene, plan, row, cfg, raw)
            phase = "edge"
        elif phase == "law":
            angles = (float(ls.theta_rad), float(ls.psi_cmd_rad))
    raw = guard_altitude(np.asarray(raw, dtype=float), scene, plan.start_height_m, cfg)
    intended = limit_velocity(raw, cfg.limits)
    if cfg.shapes_commands:
        cmd = shape_command(raw, own.velocity_m_s, cfg.limits, cfg.velocity_time_constant_s)
    else:
        cmd = intended
    return Command(cmd, phase, plan, *angles, intended_m_s=intended)


def _law_command(
    scene: Scene,
    plan: Plan,
    track_p: NDArray[np.float64],
    track_v: NDArray[np.float64],
    cfg: AvoiderConfig,
) -> Command | None:
    """The law's tick of ``avoidance_command`` in one compiled call (``law_command_1``: eq 13,
    the altitude guard, the limits and the shaping, as the calls one by one make them); None
    when the command is not finite (the calls one by one then say so)."""
    own = scene.own
    band = altitude_band_m(scene, plan.start_height_m, cfg)
    low, high = band if band is not None else (0.0, 0.0)
    params = plan.params
    try:
        theta, psi, _, reached, intended, sent = law_command_1(
            aim_geometry(plan.aim),
            float(params.nav_gain),
            float(params.b0_rad),
            float(params.b1_per_s),
            float(scene.t_s - plan.start_s),
            _vec3(own.position_m),
            _vec3(track_p),
            _vec3(track_v),
            _vec3(own.velocity_m_s),
            band is not None,
            float(own.height_m) if own.height_m is not None else 0.0,
            float(low),
            float(high),
            ALTITUDE_GUARD_GAIN_PER_S,
            model_limits(cfg.limits),
            cfg.shapes_commands,
            float(cfg.velocity_time_constant_s),
        )
    except ValueError:
        return None
    if reached and plan.reached_s is None:
        plan = replace(plan, reached_s=scene.t_s)
    phase = "tangent" if plan.reached_s is not None else "law"
    angles: tuple[float | None, float | None] = (
        (float(theta), float(psi)) if phase == "law" else (None, None)
    )
    want = np.array(intended)
    cmd = np.array(sent) if cfg.shapes_commands else want
    return Command(cmd, phase, plan, *angles, intended_m_s=want)


def _vec3(v: NDArray[np.float64]) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def recovery_command(
    scene: Scene, resume_velocity_m_s: NDArray | None, cfg: AvoiderConfig
) -> Command:
    """Back toward the course the vehicle will fly once handed back (``resume_velocity``),
    gently (a fraction of the load factor), until the autopilot shows the restored mode (PX4
    would fail safe out of OFFBOARD without setpoints meanwhile); inside the altitude band."""
    own = scene.own
    target = resume_velocity_m_s if resume_velocity_m_s is not None else own.velocity_m_s
    target = guard_altitude(np.asarray(target, dtype=float), scene, own.height_m, cfg)
    gentle = replace(
        cfg.limits, max_load_factor_g=cfg.recover_load_fraction * cfg.limits.max_load_factor_g
    )
    cmd = shape_command(target, own.velocity_m_s, gentle, cfg.velocity_time_constant_s)
    return Command(cmd, "recover", None)


def _cone_edge_velocity(
    scene: Scene, plan: Plan, row: int, cfg: AvoiderConfig, default: NDArray
) -> NDArray:
    """Greedy velocity obstacle: the ownship velocity that puts the relative velocity on the
    binding track's cone edge (the plan's side) from where the ownship is now."""
    if plan.aim.basis.plane is Plane.HORIZONTAL:
        edge = horizontal_edge_velocity(
            scene.own.velocity_m_s,
            scene.rel_position_m[row],
            scene.velocity_m_s[row],
            float(scene.radius_m[row]),
            cfg.separation_margin_m,
            plan.aim.side,
            cfg.limits,
        )
        return default if edge is None else edge
    choice = choose_aim_point(
        scene.own.velocity_m_s,
        scene.rel_position_m[row][None, :],
        scene.velocity_m_s[row][None, :],
        scene.radius_m[row : row + 1],
        [True],
        cfg.limits,
        margin_m=cfg.separation_margin_m,
        allow_vertical=plan.aim.basis.plane is Plane.VERTICAL,
        sides=(plan.aim.side,),
    )
    if choice.aim is None or choice.aim.basis.plane is not plan.aim.basis.plane:
        return default
    return choice.aim.own_velocity_after_m_s
