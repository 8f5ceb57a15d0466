"""The avoider: one pure decision step, ``step(snapshot, state, config) -> (decision, state)``.

Rules (each tick, in this order, the first that applies names the event):

1. STALE: the ownship state is older than ``state_timeout_s``, or the vehicle's heartbeat is
   lost. While commanding, stop at once and say so (the autopilot's own failsafe then applies).
2. OVERRIDE: while the companion commands, the vehicle leaves the companion's mode without the
   companion asking (a pilot, a GCS, or an autopilot failsafe): yield at once, and do not retake
   the vehicle for that encounter unless ``retake_after_pilot_override``.
   TAKEOVER_FAILED: the vehicle has not shown the companion's mode ``takeover_timeout_s`` after
   the take-over began (the autopilot refused it): stop and say so.
3. HANDED_BACK: while recovering, the vehicle shows the mode it was handed back to.
4. INELIGIBLE: the vehicle is disarmed, landed, or in an excluded mode (takeoff, landing, ...):
   never take over.
5. REPLAN: while avoiding, the binding intruder's velocity has changed by more than
   ``replan_velocity_tolerance_m_s``, or a new threat conflicts with the current manoeuvre.
6. CLEAR_TO_RESUME: while avoiding, the aim point is reached (or passed) and the velocity the
   vehicle had when taken over conflicts with no track within the horizon.
7. THREAT_CONFIRMED / THREAT / NO_THREAT: a track's closest approach falls inside the alert
   radius within the alert horizon (a threat), for ``alert_confirm_s`` (confirmed). A threat
   ends only when its closest approach is outside the wider release radius for
   ``clear_hysteresis_s`` (hysteresis: a track on the cone's edge does not make it chatter).

The table below maps (state, event) to (next state, action); ``step`` consults it and decides
nothing else. The guidance maths (cone, aim point, parameter synthesis, eq 13) is in
``guidance``; this module only sequences it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from guidance.aim import (
    HORIZONTAL_BASIS,
    AimChoice,
    AimPoint,
    Plane,
    choose_aim_point,
    escape_velocity,
)
from guidance.cone import closest_approach
from guidance.engagement import law_state
from guidance.law import (
    PAPER_NAV_GAIN,
    LawParameters,
    b1_bounds,
    paper_b1_per_s,
    paper_parameters,
    plain_pn_parameters,
)
from guidance.limits import VehicleLimits, limit_velocity, shape_command
from guidance.synthesis import Synthesis, SynthesisConfig, synthesize


class State(StrEnum):
    CLEAR = "clear"
    ALERT = "alert"
    AVOIDING = "avoiding"
    RECOVERING = "recovering"
    YIELDED = "yielded"


class Event(StrEnum):
    STALE = "stale"
    OVERRIDE = "override"
    TAKEOVER_FAILED = "takeover_failed"
    HANDED_BACK = "handed_back"
    INELIGIBLE = "ineligible"
    REPLAN = "replan"
    CLEAR_TO_RESUME = "clear_to_resume"
    THREAT_CONFIRMED = "threat_confirmed"
    THREAT = "threat"
    NO_THREAT = "no_threat"


class Action(StrEnum):
    NONE = "none"
    ANNOUNCE = "announce"  # an alert starts: tell the GCS
    TAKE_OVER = "take_over"  # plan, take the vehicle, command
    COMMAND = "command"  # keep commanding the plan
    REPLAN = "replan"  # plan again from here, keep commanding
    HAND_BACK = "hand_back"  # restore the previous mode
    STOP = "stop"  # stop commanding at once (and say why)
    RELEASE = "release"  # forget the encounter


# The transition table: (state, event) -> (next state, action). Pairs not listed keep the state
# with no action.
TABLE: dict[tuple[State, Event], tuple[State, Action]] = {
    (State.CLEAR, Event.THREAT): (State.ALERT, Action.ANNOUNCE),
    (State.CLEAR, Event.THREAT_CONFIRMED): (State.AVOIDING, Action.TAKE_OVER),
    (State.ALERT, Event.THREAT_CONFIRMED): (State.AVOIDING, Action.TAKE_OVER),
    (State.ALERT, Event.NO_THREAT): (State.CLEAR, Action.RELEASE),
    (State.ALERT, Event.STALE): (State.ALERT, Action.NONE),
    (State.AVOIDING, Event.THREAT): (State.AVOIDING, Action.COMMAND),
    (State.AVOIDING, Event.THREAT_CONFIRMED): (State.AVOIDING, Action.COMMAND),
    (State.AVOIDING, Event.NO_THREAT): (State.AVOIDING, Action.COMMAND),
    (State.AVOIDING, Event.INELIGIBLE): (State.AVOIDING, Action.COMMAND),
    (State.AVOIDING, Event.REPLAN): (State.AVOIDING, Action.REPLAN),
    (State.AVOIDING, Event.CLEAR_TO_RESUME): (State.RECOVERING, Action.HAND_BACK),
    (State.AVOIDING, Event.OVERRIDE): (State.YIELDED, Action.STOP),
    (State.AVOIDING, Event.STALE): (State.YIELDED, Action.STOP),
    (State.AVOIDING, Event.TAKEOVER_FAILED): (State.YIELDED, Action.STOP),
    (State.RECOVERING, Event.HANDED_BACK): (State.CLEAR, Action.RELEASE),
    (State.RECOVERING, Event.THREAT_CONFIRMED): (State.AVOIDING, Action.TAKE_OVER),
    (State.RECOVERING, Event.OVERRIDE): (State.CLEAR, Action.RELEASE),
    (State.RECOVERING, Event.STALE): (State.CLEAR, Action.STOP),
    (State.YIELDED, Event.NO_THREAT): (State.CLEAR, Action.RELEASE),
}


class Logic(StrEnum):
    """The guidance flown once the vehicle is taken. Only ``angleshift`` is for flight; the
    others fly the same sequencing (alert, take-over, hand-back) with the logics it is compared
    against in ``angleshift evaluate``."""

    ANGLESHIFT = "angleshift"
    """Eq 13 with synthesised parameters (or fixed ones), every threat's cone, shaped commands."""
    PAPER = "paper"
    """Eq 13 with the paper's rules (N = 4, b1 from the eq 20 band), the most urgent threat
    only, commands sent as the law gives them (the paper's "offered wholly")."""
    PLAIN_PN = "plain_pn"
    """Proportional navigation toward the same B without eq 13's decaying term."""
    GREEDY_VO = "greedy_vo"
    """Turn at the load-factor limit onto the nearest edge of the most urgent threat's cone,
    recomputed every tick."""


RETAKE_TABLE = {(State.YIELDED, Event.THREAT_CONFIRMED): (State.AVOIDING, Action.TAKE_OVER)}
"""Added to TABLE when ``retake_after_pilot_override`` is set."""


@dataclass(frozen=True)
class AvoiderConfig:
    """Everything the avoider decides with. Units in the names."""

    limits: VehicleLimits = field(default_factory=VehicleLimits)
    ownship_radius_m: float = 5.0
    separation_margin_m: float = 10.0
    alert_horizon_s: float = 30.0
    alert_confirm_s: float = 0.5
    clear_hysteresis_s: float = 2.0
    replan_velocity_tolerance_m_s: float = 1.5
    allow_vertical: bool = False
    tie_side: int = 1
    velocity_time_constant_s: float = 0.3
    """The autopilot's velocity response: a setpoint never implies more than the load factor
    through it."""
    state_timeout_s: float = 0.5
    takeover_timeout_s: float = 3.0
    recover_load_fraction: float = 0.5
    """Turning back toward the course is flown at this fraction of the load-factor limit."""
    replan_min_interval_s: float = 1.0
    retake_after_pilot_override: bool = False
    excluded_modes: tuple[str, ...] = ("LAND", "TAKEOFF", "RTL", "QLAND", "AUTOLAND")
    resume: bool = True
    fixed_nav_gain: float | None = None
    fixed_b1_per_s: float | None = None
    fixed_side: int | None = None
    synthesis: SynthesisConfig = field(default_factory=SynthesisConfig)
    logic: Logic = Logic.ANGLESHIFT

    @property
    def shapes_commands(self) -> bool:
        """Whether setpoints are shaped to the load-factor limit through the vehicle's
        response (the paper and plain PN send the law's velocity as it is)."""
        return self.logic in (Logic.ANGLESHIFT, Logic.GREEDY_VO)

    @property
    def alert_radius_extra_m(self) -> float:
        """Half the margin: converged on the tangent of R + margin, the closest approach sits
        half a margin outside the alert radius."""
        return 0.5 * self.separation_margin_m

    @property
    def release_radius_extra_m(self) -> float:
        return 0.75 * self.separation_margin_m


@dataclass(frozen=True)
class Ownship:
    """Ownship state at vehicle time t_s: NED m, m/s, yaw rad."""

    t_s: float
    position_m: NDArray[np.float64]
    velocity_m_s: NDArray[np.float64]
    yaw_rad: float | None = None


@dataclass(frozen=True)
class Track:
    """A track predicted to the snapshot time: NED m, m/s; radius its own protected radius."""

    id: str
    position_m: NDArray[np.float64]
    velocity_m_s: NDArray[np.float64]
    radius_m: float
    source: str = "adsb"


@dataclass(frozen=True)
class VehicleStatus:
    armed: bool = True
    landed: bool = False
    mode: str = ""
    companion_mode: bool = False
    """The vehicle shows the companion's own mode (PX4 OFFBOARD, ArduPilot GUIDED)."""
    heartbeat_ok: bool = True


@dataclass(frozen=True)
class Snapshot:
    """The world at one vehicle time."""

    t_s: float
    ownship: Ownship | None
    vehicle: VehicleStatus
    tracks: tuple[Track, ...] = ()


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
    reached_s: float | None = None
    escape: bool = False


@dataclass(frozen=True)
class AvoiderState:
    state: State = State.CLEAR
    since_s: float = 0.0
    threat_since_s: float | None = None
    release_since_s: float | None = None
    threat_ids: tuple[str, ...] = ()
    plan: Plan | None = None
    restore_mode: str | None = None
    resume_velocity_m_s: NDArray[np.float64] | None = None
    last_command_m_s: NDArray[np.float64] | None = None
    companion_mode_seen: bool = False
    """The vehicle has shown the companion's mode since the take-over."""
    yielded_ids: tuple[str, ...] = ()
    """Tracks of the encounter the companion yielded: it is over only when they all open."""
    last_plan_s: float = -math.inf


@dataclass(frozen=True)
class Decision:
    """What one tick decided, and why (for logs, the GCS and replay)."""

    t_s: float
    state: State
    event: Event
    action: Action
    velocity_cmd_m_s: NDArray[np.float64] | None
    """Velocity setpoint, NED m/s, or None: send nothing."""
    restore_mode: str | None
    reason: str
    threat_id: str | None = None
    cpa_distance_m: float | None = None
    cpa_time_s: float | None = None
    plan: Plan | None = None
    phase: str = ""
    """While avoiding: "law" (eq 13 toward B), "tangent" (B reached, holding it), "escape",
    or "edge" (the greedy velocity-obstacle comparison logic)."""
    sight_angle_rad: float | None = None
    """In-plane sight angle to B while the law runs (eq 13's theta_Bu)."""
    psi_cmd_rad: float | None = None
    """The relative-velocity angle eq 13 commands."""
    transition: bool = False

    def summary(self) -> dict:
        """A flat, JSON-ready view of the decision."""
        out = {
            "t_s": round(self.t_s, 3),
            "state": self.state.value,
            "event": self.event.value,
            "action": self.action.value,
            "reason": self.reason,
        }
        if self.velocity_cmd_m_s is not None:
            out["velocity_cmd_m_s"] = [round(float(x), 4) for x in self.velocity_cmd_m_s]
        if self.threat_id is not None:
            out["threat"] = self.threat_id
        if self.cpa_distance_m is not None:
            out["cpa_distance_m"] = round(self.cpa_distance_m, 2)
            out["cpa_time_s"] = round(self.cpa_time_s or 0.0, 2)
        if self.phase:
            out["phase"] = self.phase
        if self.plan is not None and self.action in (Action.TAKE_OVER, Action.REPLAN):
            out["plan"] = plan_summary(self.plan)
        if self.restore_mode:
            out["restore_mode"] = self.restore_mode
        return out


def plan_summary(plan: Plan) -> dict:
    """The plan as the reports show it: aim point, side, shift, law parameters."""
    p = plan.params
    side = (
        {1: "right", -1: "left"}
        if plan.aim.basis.plane is Plane.HORIZONTAL
        else {1: "down", -1: "up"}
    )
    out = {
        "track": plan.track_id,
        "plane": plan.aim.basis.plane.value,
        "side": side[plan.aim.side] if not plan.escape else "away",
        "angle_shift_rad": round(plan.aim.angle_shift_rad, 5),
        "theta0_rad": round(p.theta0_rad, 5),
        "psi0_rad": round(p.psi0_rad, 5),
        "N": p.nav_gain,
        "c": round(p.c_rad, 5),
        "b0": round(p.b0_rad, 5),
        "b1": round(p.b1_per_s, 5),
        "b1_bounds": [round(b, 5) if math.isfinite(b) else None for b in plan.b1_bounds],
        "t_reach_s": round(plan.aim.t_reach_s, 3),
        "aim_choice": plan.choice_reason,
    }
    if plan.synthesis is not None:
        out["synthesis"] = plan.synthesis.reason
        out["predicted_peak_load_factor_g"] = round(plan.synthesis.predicted_peak_load_factor_g, 4)
        out["feasible"] = plan.synthesis.feasible
    return out


# ----- the step --------------------------------------------------------------------------


def step(snap: Snapshot, st: AvoiderState, cfg: AvoiderConfig) -> tuple[Decision, AvoiderState]:
    """One decision at vehicle time ``snap.t_s``."""
    # The threats on the current velocity, once per tick (the event and the timers use them).
    current = _threats(snap, st, cfg, snap.ownship.velocity_m_s) if snap.ownship is not None else []
    event, why, threat = _event(snap, st, cfg, current)
    table = TABLE | RETAKE_TABLE if cfg.retake_after_pilot_override else TABLE
    nxt, action = table.get((st.state, event), (st.state, Action.NONE))
    if action is Action.TAKE_OVER and not _eligible(snap, cfg):
        nxt, action = State.ALERT, Action.NONE  # a threat we may not act on: keep watching
    new = _track_timers(snap, st, cfg, current)
    new = _update(new, state=nxt, since_s=snap.t_s if nxt is not st.state else st.since_s)
    if action is Action.TAKE_OVER:
        new = _update(new, companion_mode_seen=snap.vehicle.companion_mode)
    elif new.state is State.AVOIDING and snap.vehicle.companion_mode:
        new = _update(new, companion_mode_seen=True)
    command = None
    phase = ""
    restore = None
    if action is Action.TAKE_OVER:
        new, why = _plan(snap, new, cfg, restore_mode=snap.vehicle.mode, why=why)
        if new.plan is None:
            # Nothing flyable: keep the alert up, do not take the vehicle.
            new = replace(new, state=State.ALERT, since_s=snap.t_s)
            action = Action.NONE
    elif action is Action.REPLAN:
        new, why = _plan(snap, new, cfg, restore_mode=st.restore_mode, why=why)
    law_angles: tuple[float | None, float | None] = (None, None)
    if new.state is State.AVOIDING and new.plan is not None and snap.ownship is not None:
        command, phase, law_angles, new = _command(snap, new, cfg)
    elif new.state is State.RECOVERING and snap.ownship is not None:
        # Until the vehicle shows the restored mode, keep streaming (PX4 would otherwise fail
        # safe out of OFFBOARD): head back toward the course it was taken from.
        target = new.resume_velocity_m_s
        if target is None:
            target = snap.ownship.velocity_m_s
        gentle = replace(
            cfg.limits, max_load_factor_g=cfg.recover_load_fraction * cfg.limits.max_load_factor_g
        )
        command = shape_command(
            target, snap.ownship.velocity_m_s, gentle, cfg.velocity_time_constant_s
        )
    if new.state is State.YIELDED and st.state is not State.YIELDED:
        ids = st.threat_ids + ((st.plan.track_id,) if st.plan is not None else ())
        new = _update(new, yielded_ids=tuple(dict.fromkeys(ids)))
    if new.state is State.CLEAR:
        new = _update(new, yielded_ids=())
    if new.state in (State.CLEAR, State.YIELDED):
        new = _update(new, plan=None, last_command_m_s=None)
    if action is Action.RELEASE:
        new = _update(new, restore_mode=None, resume_velocity_m_s=None)
    if new.state is State.RECOVERING:
        restore = new.restore_mode
    best = threat
    decision = Decision(
        t_s=snap.t_s,
        state=new.state,
        event=event,
        action=action,
        velocity_cmd_m_s=command,
        restore_mode=restore,
        reason=why,
        threat_id=None if best is None else best[0],
        cpa_distance_m=None if best is None else best[1],
        cpa_time_s=None if best is None else best[2],
        plan=new.plan,
        phase=phase,
        sight_angle_rad=law_angles[0],
        psi_cmd_rad=law_angles[1],
        transition=nxt is not st.state or action not in (Action.NONE, Action.COMMAND),
    )
    return decision, new


def _eligible(snap: Snapshot, cfg: AvoiderConfig) -> bool:
    v = snap.vehicle
    return v.armed and not v.landed and v.mode not in cfg.excluded_modes


def _event(snap: Snapshot, st: AvoiderState, cfg: AvoiderConfig, threats: list):
    """The event of this tick (rules 1-7 of the module docstring), its reason, and the most
    urgent threat (id, cpa distance, cpa time) if any."""
    v = snap.vehicle
    commanding = st.state is State.AVOIDING
    own = snap.ownship
    if own is None or snap.t_s - own.t_s > cfg.state_timeout_s or not v.heartbeat_ok:
        if own is None:
            why = "no ownship state"
        elif not v.heartbeat_ok:
            why = "vehicle heartbeat lost"
        else:
            why = f"ownship state {snap.t_s - own.t_s:.2f} s old (> {cfg.state_timeout_s} s)"
        return Event.STALE, why + (": stopped commanding" if commanding else ""), None
    if commanding and st.companion_mode_seen and not v.companion_mode:
        return Event.OVERRIDE, f"mode changed to {v.mode} by someone else: yielding", None
    if (
        commanding
        and not st.companion_mode_seen
        and not v.companion_mode
        and snap.t_s - st.since_s > cfg.takeover_timeout_s
    ):
        return (
            Event.TAKEOVER_FAILED,
            (
                f"vehicle still in {v.mode} {cfg.takeover_timeout_s} s after the take-over: "
                "stopped commanding"
            ),
            None,
        )
    if st.state is State.RECOVERING:
        if v.mode == st.restore_mode:
            return Event.HANDED_BACK, f"handed back to {v.mode}", None
        if not v.companion_mode and v.mode and v.mode != st.restore_mode:
            return Event.OVERRIDE, f"mode changed to {v.mode} during hand-back", None
    best = min(threats, key=lambda x: x[2]) if threats else None
    if (
        st.state is State.YIELDED
        and not cfg.retake_after_pilot_override
        and _still_closing(snap, own, st.yielded_ids)
    ):
        return Event.THREAT, "yielded: the encounter goes on", best
    if not commanding and not _eligible(snap, cfg) and st.state is not State.ALERT:
        state = "disarmed" if not v.armed else "landed" if v.landed else f"mode {v.mode}"
        return Event.INELIGIBLE, f"{state}: never taking over", best
    if commanding and st.plan is not None:
        plan = st.plan
        tr = next((t for t in snap.tracks if t.id == plan.track_id), None)
        may_replan = snap.t_s - st.last_plan_s >= cfg.replan_min_interval_s and not plan.escape
        if (
            may_replan
            and tr is not None
            and np.linalg.norm(tr.velocity_m_s - plan.track_velocity_m_s)
            > cfg.replan_velocity_tolerance_m_s
        ):
            return Event.REPLAN, f"{tr.id} manoeuvred: re-planning", best
        # A track the plan did not clear: the same test the aim choice passed (alert radius,
        # alert horizon), so that a re-plan is not asked for again and again.
        on_course = _threats(
            snap, st, cfg, plan.aim.own_velocity_after_m_s, extra_m=cfg.alert_radius_extra_m
        )
        new = [t for t in on_course if t[0] != plan.track_id]
        if new and may_replan:
            return Event.REPLAN, f"new threat {new[0][0]}: re-planning", best
        if (plan.reached_s is not None or plan.escape or tr is None) and cfg.resume:
            resume = (
                st.resume_velocity_m_s if st.resume_velocity_m_s is not None else own.velocity_m_s
            )
            if not _conflicts(snap, cfg, resume):
                return Event.CLEAR_TO_RESUME, "clear of conflict: handing back", best
    since = st.threat_since_s if st.threat_since_s is not None else snap.t_s
    confirmed = best is not None and snap.t_s - since >= cfg.alert_confirm_s - 1e-9
    if best is not None:
        txt = f"{best[0]}: closest approach {best[1]:.1f} m in {best[2]:.1f} s"
        return (Event.THREAT_CONFIRMED if confirmed else Event.THREAT), txt, best
    if (
        st.state in (State.ALERT, State.YIELDED)
        and st.release_since_s is not None
        and snap.t_s - st.release_since_s < cfg.clear_hysteresis_s
    ):
        return Event.THREAT, "threat fading (hysteresis)", None
    return Event.NO_THREAT, "no threat", None


def _still_closing(snap: Snapshot, own: Ownship, ids: tuple[str, ...]) -> bool:
    """Whether any of the tracks ``ids`` is still there and closing on the ownship."""
    for t in snap.tracks:
        if t.id in ids:
            rel = t.position_m - own.position_m
            if float(rel @ (own.velocity_m_s - t.velocity_m_s)) > 0.0:
                return True
    return False


def _radii(snap: Snapshot, cfg: AvoiderConfig) -> NDArray[np.float64]:
    return np.array([cfg.ownship_radius_m + t.radius_m for t in snap.tracks])


def _threats(
    snap: Snapshot,
    st: AvoiderState,
    cfg: AvoiderConfig,
    own_vel,
    extra_m: float | None = None,
) -> list[tuple[str, float, float]]:
    """(id, cpa distance m, cpa time s) of each threat on the given ownship velocity: inside
    the protected radius plus ``extra_m`` (default: the alert radius, or the release radius
    for a track already a threat) within the alert horizon."""
    if not snap.tracks or snap.ownship is None:
        return []
    own = snap.ownship
    pos = np.array([t.position_m for t in snap.tracks])
    vel = np.array([t.velocity_m_s for t in snap.tracks])
    radius = _radii(snap, cfg)
    rel_p, rel_v = pos - own.position_m, np.asarray(own_vel) - vel
    ca = closest_approach(rel_p, rel_v)
    # A track already opening is past its closest approach: not a threat, however near (else
    # an escape, once the intruder opens, would hand back and take over again and again).
    opening = (rel_p * rel_v).sum(axis=-1) < 0.0
    out = []
    for i, t in enumerate(snap.tracks):
        extra = cfg.alert_radius_extra_m if extra_m is None else extra_m
        if extra_m is None and t.id in st.threat_ids:
            extra = cfg.release_radius_extra_m  # hysteresis: released only further out
        if opening[i]:
            continue
        if ca.distance_m[i] < radius[i] + extra and ca.time_s[i] <= cfg.alert_horizon_s:
            out.append((t.id, float(ca.distance_m[i]), float(ca.time_s[i])))
    return out


def _conflicts(snap: Snapshot, cfg: AvoiderConfig, own_vel) -> bool:
    """Whether flying ``own_vel`` conflicts with a track: inside its protected radius plus the
    whole margin within the horizon while closing (the course after the hand-back is the
    autopilot's, so the hand-back wants room to spare)."""
    if not snap.tracks:
        return False
    own = snap.ownship
    pos = np.array([t.position_m for t in snap.tracks]) - own.position_m
    vel = np.asarray(own_vel) - np.array([t.velocity_m_s for t in snap.tracks])
    ca = closest_approach(pos, vel)
    closing = np.einsum("ki,ki->k", pos, vel) > 0.0
    bad = (ca.distance_m < _radii(snap, cfg) + cfg.separation_margin_m) & (
        ca.time_s <= cfg.alert_horizon_s
    )
    return bool((bad & closing).any())


def _track_timers(snap, st, cfg, current: list) -> AvoiderState:
    """The threat set and its timers (since when a threat, since when released) after this tick."""
    own = snap.ownship
    if own is None:
        return st
    ids = tuple(t[0] for t in current)
    if st.state is State.AVOIDING and st.plan is not None:
        # While avoiding, the binding track stays a threat until the hand-back decides.
        ids = tuple(dict.fromkeys((*ids, st.plan.track_id)))
    threat_since = st.threat_since_s if ids else None
    if ids and threat_since is None:
        threat_since = snap.t_s
    release = st.release_since_s
    if ids:
        release = None
    elif st.threat_ids and release is None:
        release = snap.t_s
    return _update(st, threat_ids=ids, threat_since_s=threat_since, release_since_s=release)


_PLAIN = (float, int, bool, str, tuple, State)


def _update(st: AvoiderState, **changes) -> AvoiderState:
    """``replace`` that returns ``st`` itself when no field changes (most ticks change
    nothing, and a replace costs more than the rest of a quiet tick)."""
    for key, value in changes.items():
        old = getattr(st, key)
        if old is not value and not (isinstance(value, _PLAIN) and old == value):
            return replace(st, **changes)
    return st


def _plan(snap: Snapshot, st: AvoiderState, cfg: AvoiderConfig, restore_mode, why: str):
    """Choose the aim point and the law's parameters from here."""
    own = snap.ownship
    pos = np.array([t.position_m for t in snap.tracks])
    vel = np.array([t.velocity_m_s for t in snap.tracks])
    radius = _radii(snap, cfg)
    threat = np.array([t.id in st.threat_ids for t in snap.tracks])
    resume = st.resume_velocity_m_s if st.resume_velocity_m_s is not None else own.velocity_m_s
    base = replace(st, restore_mode=restore_mode, resume_velocity_m_s=resume)
    inside = np.linalg.norm(pos - own.position_m, axis=1) < radius + cfg.alert_radius_extra_m
    if inside.any():
        j = int(np.argmax(inside))
        tr = snap.tracks[j]
        aim_like = _escape_plan(snap, tr, cfg)
        return replace(base, plan=aim_like), f"{tr.id} inside the protected circle: escaping"
    sides = (cfg.fixed_side,) if cfg.fixed_side is not None else (-1, 1)
    if threat.any():
        ca = closest_approach(pos - own.position_m, own.velocity_m_s - vel)
        urgent = int(np.argmin(np.where(threat, ca.time_s, np.inf)))
    if cfg.logic is not Logic.ANGLESHIFT and threat.any():
        # The compared logics know one threat at a time: the most urgent.
        threat = np.arange(len(threat)) == urgent
    choice: AimChoice = choose_aim_point(
        own.velocity_m_s,
        pos - own.position_m,
        vel,
        radius,
        threat,
        cfg.limits,
        margin_m=cfg.separation_margin_m,
        horizon_s=cfg.alert_horizon_s,
        allow_vertical=cfg.allow_vertical,
        tie_side=cfg.tie_side,
        sides=sides,
    )
    fallback = ""
    if choice.aim is None and threat.any():
        # The union of the cones leaves no tangent: clear the most urgent threat, checking the
        # others only until its closest approach (later conflicts get their own re-plan).
        only = np.arange(len(threat)) == urgent
        choice = choose_aim_point(
            own.velocity_m_s,
            pos - own.position_m,
            vel,
            radius,
            only,
            cfg.limits,
            margin_m=cfg.separation_margin_m,
            horizon_s=float(ca.time_s[urgent]),
            allow_vertical=cfg.allow_vertical,
            tie_side=cfg.tie_side,
            sides=sides,
        )
        fallback = " (no tangent clears every cone: most urgent first)"
    if choice.aim is None:
        if st.plan is not None:
            return base, f"no better aim point: keeping the plan ({choice.reason})"[:300]
        return replace(base, plan=None), f"no flyable aim point: {choice.reason}"
    aim = choice.aim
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
            pos,
            vel,
            radius,
            cfg.limits,
            replace(cfg.synthesis, time_constant_s=cfg.velocity_time_constant_s),
        )
        params = synth.params
    tr = snap.tracks[aim.track_index]
    plan = Plan(aim, choice.reason, params, bounds, synth, snap.t_s, tr.id, tr.velocity_m_s.copy())
    base = replace(base, last_plan_s=snap.t_s)
    side = "right" if aim.side > 0 else "left"
    if aim.basis.plane is Plane.VERTICAL:
        side = "down" if aim.side > 0 else "up"
    txt = (
        f"avoiding {tr.id}: {side} {math.degrees(aim.angle_shift_rad):.0f} deg, "
        f"B in {aim.t_reach_s:.1f} s"
    )
    if synth is not None and not synth.feasible:
        txt += f" ({synth.reason})"
    txt += fallback
    return replace(base, plan=plan), txt


def _escape(snap: Snapshot, tr: Track, cfg: AvoiderConfig) -> NDArray[np.float64]:
    """The escape velocity from here: away from ``tr`` without flying into another track."""
    own = snap.ownship
    pos = np.array([t.position_m for t in snap.tracks]) - own.position_m
    vel = np.array([t.velocity_m_s for t in snap.tracks])
    nearest = [t.id for t in snap.tracks].index(tr.id)
    return escape_velocity(pos, vel, _radii(snap, cfg), nearest, cfg.limits)


def _escape_plan(snap: Snapshot, tr: Track, cfg: AvoiderConfig) -> Plan:
    # An escape has no aim point; a degenerate plan keeps the record uniform.
    v = _escape(snap, tr, cfg)
    aim = AimPoint(
        track_index=[t.id for t in snap.tracks].index(tr.id),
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
    return Plan(
        aim,
        "inside the protected circle",
        params,
        (0.0, math.inf),
        None,
        snap.t_s,
        tr.id,
        tr.velocity_m_s.copy(),
        escape=True,
    )


def _command(snap: Snapshot, st: AvoiderState, cfg: AvoiderConfig):
    """The velocity setpoint of this tick, shaped so that it never implies more than the
    load-factor limit through the autopilot's response, within speed and climb limits."""
    own = snap.ownship
    plan = st.plan
    angles: tuple[float | None, float | None] = (None, None)
    if plan.escape:
        # Re-chosen every tick: this close, the geometry changes faster than a re-plan.
        tr = next((t for t in snap.tracks if t.id == plan.track_id), None)
        raw = plan.aim.own_velocity_after_m_s if tr is None else _escape(snap, tr, cfg)
        phase = "escape"
    else:
        tr = next((t for t in snap.tracks if t.id == plan.track_id), None)
        if tr is None:
            # The binding track is gone (timed out): keep the last command.
            raw = st.last_command_m_s if st.last_command_m_s is not None else own.velocity_m_s
            phase = "tangent" if plan.reached_s is not None else "law"
        else:
            ls = law_state(
                plan.aim,
                plan.params.nav_gain,
                plan.params.b0_rad,
                plan.params.b1_per_s,
                snap.t_s - plan.start_s,
                own.position_m,
                tr.position_m,
                tr.velocity_m_s,
            )
            if bool(ls.reached) and plan.reached_s is None:
                plan = replace(plan, reached_s=snap.t_s)
            raw = ls.own_velocity_cmd_m_s
            phase = "tangent" if plan.reached_s is not None else "law"
            if cfg.logic is Logic.GREEDY_VO:
                raw = _cone_edge_velocity(snap, plan, tr, cfg, raw)
                phase = "edge"
            elif phase == "law":
                angles = (float(ls.theta_rad), float(ls.psi_cmd_rad))
    if cfg.shapes_commands:
        cmd = shape_command(raw, own.velocity_m_s, cfg.limits, cfg.velocity_time_constant_s)
    else:
        cmd = limit_velocity(raw, cfg.limits)
    return cmd, phase, angles, replace(st, plan=plan, last_command_m_s=cmd)


def _cone_edge_velocity(snap: Snapshot, plan: Plan, tr: Track, cfg: AvoiderConfig, default):
    """Greedy velocity obstacle: the ownship velocity that puts the relative velocity on the
    binding track's cone edge (the plan's side) from where the ownship is now."""
    own = snap.ownship
    choice = choose_aim_point(
        own.velocity_m_s,
        (tr.position_m - own.position_m)[None, :],
        tr.velocity_m_s[None, :],
        [cfg.ownship_radius_m + tr.radius_m],
        [True],
        cfg.limits,
        margin_m=cfg.separation_margin_m,
        allow_vertical=plan.aim.basis.plane is Plane.VERTICAL,
        sides=(plan.aim.side,),
    )
    if choice.aim is None or choice.aim.basis.plane is not plan.aim.basis.plane:
        return default
    return choice.aim.own_velocity_after_m_s
