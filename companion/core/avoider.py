"""The avoider: one pure decision step, ``step(scene, state, config) -> (decision, state)``.

Read it in this order: the states, the events, the actions; the rules, which name the event
of a tick (the first that fires, in order); the table, which maps (state, event) to (next
state, action); and ``step()``, which consults the table and does what the action says. Nothing
else moves the state: a shutdown and an internal error are events too (``inject``), and a pair
that is not in the table raises ``TransitionError``.

The rules, in order:

1. STALE: no ownship state, the ownship state is older than ``state_timeout_s``, or the
   vehicle's heartbeat is lost. While commanding: stop at once (the autopilot's own failsafe
   then applies) and SUSPEND: a stop is not the end of the encounter.
2. OVERRIDE / AUTOPILOT_REBOOTED / AUTOPILOT_FAILSAFE: the vehicle left the companion's mode
   without the companion asking. It was the autopilot's doing when the autopilot restarted
   since the vehicle last showed the companion's mode or any other (a restarted autopilot
   comes up in its own mode), or when it is one that leaves the mode by itself (PX4:
   OFFBOARD is left after COM_OF_LOSS_T without setpoints) and the vehicle may have gone
   that long without the companion's setpoints (none sent, or the link silent:
   ``companion.core.coverage``): then suspend and plan again once the data is fresh.
   Otherwise (ArduPilot, whose GUIDED timeout keeps the mode, or PX4 while the setpoints and
   the data flowed) a pilot or a GCS took the vehicle: yield, and do not take it again for
   that encounter unless ``retake_after_pilot_override``.
3. TAKEOVER_FAILED: the vehicle has not shown the companion's mode ``takeover_timeout_s``
   after the take-over began (the autopilot refused it): stop, suspend, try again after
   ``takeover_retry_s`` while the threat lasts.
4. HANDED_BACK: while recovering, the vehicle shows the mode it was handed back to.
5. HOLD_OFF: suspended, and the retry delay has not passed.
6. STILL_YIELDED: yielded to a pilot, and a track of that encounter is still closing.
7. REPLAN / NO_BETTER_PLAN: while avoiding, the binding intruder's velocity changed by more
   than ``replan_velocity_tolerance_m_s`` (the plan kept, re-anchored on the new velocity,
   when eq 13 can fly it on), or, with uncertain tracks, it strayed off its planned path while
   the course no longer clears it (re-anchored likewise) or stopped being cleared on the
   tangent, or a new threat conflicts with the manoeuvre; at most every
   ``replan_min_interval_s`` (``companion.core.planning``, "holding the plan").
8. CLEAR_TO_RESUME / RESUME_PLAN / RESUME_BLOCKED: avoiding with the aim point reached (or
   escaping, or the track gone), or suspended with no threat on the present course and the
   vehicle still the companion's (or in the mode the autopilot's failsafe or restart put it
   in), and the course to resume conflicts with no track. Suspended, when that course still
   conflicts, the encounter is not over: the manoeuvre the stop interrupted is taken up again
   (its plan is kept through a stop on stale data, a failsafe or a restart), or, with none to
   take up, the companion waits while the autopilot holds the vehicle, and hands it back to
   the mode it was taken from once the way is clear.
9. INELIGIBLE / NO_FLYABLE_PLAN / THREAT_CONFIRMED / THREAT / FADING / NO_THREAT: a track's
   closest approach falls inside its alert radius within the alert horizon (a threat), for
   ``alert_confirm_s`` or ``alert_confirm_cpa_fraction`` of the time to its closest approach,
   whichever is shorter (confirmed); a confirmed threat is acted on only when the vehicle is
   eligible (armed, airborne, not in an excluded mode) and a plan is flyable. A threat ends
   only when its closest approach is outside the wider release radius for
   ``clear_hysteresis_s`` (FADING meanwhile).

Right after rule 3, while commanding (avoiding or recovering): AIRFRAME_LIMIT, the airframe
guard (``companion.core.airframe_guard``) saw the vehicle break a limit of its airframe for
long enough (a fixed-wing's airspeed, altitude band, bank, or a turn not followed): stop
commanding and FALL_BACK to the autopilot's own safe mode (``airframe_fallback_mode``, or the
mode the vehicle was taken from), and keep off the vehicle for the rest of that encounter.

The guidance maths (cone, aim point, parameter synthesis, eq 13) is in ``guidance``, the
planning over a scene in ``companion.core.planning``; this module only sequences them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.core.airframe_guard import Violation
from companion.core.planning import (
    Plan,
    avoidance_command,
    escape_command,
    guard_altitude,
    held_on_tangent,
    held_through_manoeuvre,
    inside_rows,
    kept_through_manoeuvre,
    off_plan_m,
    plan_avoidance,
    plan_summary,
    recovery_command,
    resume_velocity,
    still_clears,
    tangent_clears,
    turn_enters_turning,
)
from companion.core.scene import Scene, TrackSource, VehicleStatus
from companion.core.settings import AvoiderConfig, Logic
from companion.core.threats import (
    Threat,
    alert_threats,
    confirm_after_s,
    conflicts,
    held_threats,
    most_urgent,
    still_closing,
    threatened,
)
from guidance.aim import escape_accel_m_s2

__all__ = [
    "TABLE",
    "Action",
    "AvoiderConfig",
    "AvoiderState",
    "Cause",
    "Decision",
    "Event",
    "Logic",
    "State",
    "TransitionError",
    "fresh",
    "inject",
    "plan_summary",
    "quiet",
    "step",
    "watch",
]


class State(StrEnum):
    CLEAR = "clear"
    ALERT = "alert"
    AVOIDING = "avoiding"
    RECOVERING = "recovering"
    SUSPENDED = "suspended"
    """Stopped by a fault (stale data, a lost heartbeat, the autopilot's failsafe, a refused
    take-over, an internal error) in the middle of an encounter: planning again when it can."""
    YIELDED = "yielded"
    """A pilot or a GCS took the vehicle, or the airframe guard gave it to the autopilot's
    safe mode: hands off for the rest of that encounter."""


class Event(StrEnum):
    SHUTDOWN = "shutdown"
    INTERNAL_ERROR = "internal_error"
    STALE = "stale"
    OVERRIDE = "override"
    AUTOPILOT_REBOOTED = "autopilot_rebooted"
    AUTOPILOT_FAILSAFE = "autopilot_failsafe"
    TAKEOVER_FAILED = "takeover_failed"
    AIRFRAME_LIMIT = "airframe_limit"
    HANDED_BACK = "handed_back"
    HOLD_OFF = "hold_off"
    STILL_YIELDED = "still_yielded"
    REPLAN = "replan"
    NO_BETTER_PLAN = "no_better_plan"
    CLEAR_TO_RESUME = "clear_to_resume"
    RESUME_PLAN = "resume_plan"
    RESUME_BLOCKED = "resume_blocked"
    INELIGIBLE = "ineligible"
    NO_FLYABLE_PLAN = "no_flyable_plan"
    THREAT_CONFIRMED = "threat_confirmed"
    THREAT = "threat"
    FADING = "fading"
    NO_THREAT = "no_threat"


class Action(StrEnum):
    NONE = "none"
    ANNOUNCE = "announce"  # an alert starts: tell the GCS
    TAKE_OVER = "take_over"  # plan, take the vehicle (again), command
    COMMAND = "command"  # keep commanding the plan
    REPLAN = "replan"  # a new plan from here, keep commanding
    HAND_BACK = "hand_back"  # restore the mode the vehicle was taken from
    STOP = "stop"  # stop commanding at once (and say why)
    FALL_BACK = "fall_back"  # stop commanding, ask for the autopilot's safe mode (and say why)
    RELEASE = "release"  # the encounter is over: forget it
    RELINQUISH = "relinquish"  # the service stops: stop commanding, restore the mode if ours


MODE_TAKEN = frozenset({Event.OVERRIDE, Event.AUTOPILOT_REBOOTED, Event.AUTOPILOT_FAILSAFE})
"""The events that say who took the companion's mode away."""


class Cause(StrEnum):
    """Why the data was judged stale."""

    NO_OWNSHIP = "no_ownship"
    STATE_TIMEOUT = "state_timeout"
    HEARTBEAT_LOST = "heartbeat_lost"


class TransitionError(RuntimeError):
    """A (state, event) pair the table does not list: a bug in the rules or the table."""


# ----- the table ---------------------------------------------------------------------------

_S, _E, _A = State, Event, Action

TABLE: dict[tuple[State, Event], tuple[State, Action]] = {
    # CLEAR: watching.
    (_S.CLEAR, _E.SHUTDOWN): (_S.CLEAR, _A.NONE),
    (_S.CLEAR, _E.INTERNAL_ERROR): (_S.CLEAR, _A.NONE),
    (_S.CLEAR, _E.STALE): (_S.CLEAR, _A.NONE),
    (_S.CLEAR, _E.INELIGIBLE): (_S.CLEAR, _A.NONE),
    (_S.CLEAR, _E.NO_FLYABLE_PLAN): (_S.ALERT, _A.ANNOUNCE),
    (_S.CLEAR, _E.THREAT_CONFIRMED): (_S.AVOIDING, _A.TAKE_OVER),
    (_S.CLEAR, _E.THREAT): (_S.ALERT, _A.ANNOUNCE),
    (_S.CLEAR, _E.NO_THREAT): (_S.CLEAR, _A.NONE),
    # ALERT: a threat, not (yet) acted on.
    (_S.ALERT, _E.SHUTDOWN): (_S.CLEAR, _A.RELEASE),
    (_S.ALERT, _E.INTERNAL_ERROR): (_S.ALERT, _A.NONE),
    (_S.ALERT, _E.STALE): (_S.ALERT, _A.NONE),
    (_S.ALERT, _E.INELIGIBLE): (_S.ALERT, _A.NONE),
    (_S.ALERT, _E.NO_FLYABLE_PLAN): (_S.ALERT, _A.NONE),
    (_S.ALERT, _E.THREAT_CONFIRMED): (_S.AVOIDING, _A.TAKE_OVER),
    (_S.ALERT, _E.THREAT): (_S.ALERT, _A.NONE),
    (_S.ALERT, _E.FADING): (_S.ALERT, _A.NONE),
    (_S.ALERT, _E.NO_THREAT): (_S.CLEAR, _A.RELEASE),
    # AVOIDING: the vehicle is the companion's (or being taken).
    (_S.AVOIDING, _E.SHUTDOWN): (_S.CLEAR, _A.RELINQUISH),
    (_S.AVOIDING, _E.INTERNAL_ERROR): (_S.SUSPENDED, _A.STOP),
    (_S.AVOIDING, _E.STALE): (_S.SUSPENDED, _A.STOP),
    (_S.AVOIDING, _E.OVERRIDE): (_S.YIELDED, _A.STOP),
    (_S.AVOIDING, _E.AUTOPILOT_REBOOTED): (_S.SUSPENDED, _A.STOP),
    (_S.AVOIDING, _E.AUTOPILOT_FAILSAFE): (_S.SUSPENDED, _A.STOP),
    (_S.AVOIDING, _E.TAKEOVER_FAILED): (_S.SUSPENDED, _A.STOP),
    (_S.AVOIDING, _E.AIRFRAME_LIMIT): (_S.YIELDED, _A.FALL_BACK),
    (_S.AVOIDING, _E.REPLAN): (_S.AVOIDING, _A.REPLAN),
    (_S.AVOIDING, _E.NO_BETTER_PLAN): (_S.AVOIDING, _A.COMMAND),
    (_S.AVOIDING, _E.CLEAR_TO_RESUME): (_S.RECOVERING, _A.HAND_BACK),
    (_S.AVOIDING, _E.THREAT_CONFIRMED): (_S.AVOIDING, _A.COMMAND),
    (_S.AVOIDING, _E.THREAT): (_S.AVOIDING, _A.COMMAND),
    (_S.AVOIDING, _E.NO_THREAT): (_S.AVOIDING, _A.COMMAND),
    # RECOVERING: handing back, streaming toward the course until the mode shows.
    (_S.RECOVERING, _E.SHUTDOWN): (_S.CLEAR, _A.RELINQUISH),
    (_S.RECOVERING, _E.INTERNAL_ERROR): (_S.SUSPENDED, _A.STOP),
    (_S.RECOVERING, _E.STALE): (_S.SUSPENDED, _A.STOP),
    (_S.RECOVERING, _E.OVERRIDE): (_S.CLEAR, _A.RELEASE),
    (_S.RECOVERING, _E.AUTOPILOT_REBOOTED): (_S.SUSPENDED, _A.STOP),
    (_S.RECOVERING, _E.AUTOPILOT_FAILSAFE): (_S.SUSPENDED, _A.STOP),
    (_S.RECOVERING, _E.HANDED_BACK): (_S.CLEAR, _A.RELEASE),
    (_S.RECOVERING, _E.AIRFRAME_LIMIT): (_S.YIELDED, _A.FALL_BACK),
    (_S.RECOVERING, _E.INELIGIBLE): (_S.RECOVERING, _A.COMMAND),
    (_S.RECOVERING, _E.NO_FLYABLE_PLAN): (_S.RECOVERING, _A.COMMAND),
    (_S.RECOVERING, _E.THREAT_CONFIRMED): (_S.AVOIDING, _A.TAKE_OVER),
    (_S.RECOVERING, _E.THREAT): (_S.RECOVERING, _A.COMMAND),
    (_S.RECOVERING, _E.NO_THREAT): (_S.RECOVERING, _A.COMMAND),
    # SUSPENDED: stopped by a fault, the encounter goes on.
    (_S.SUSPENDED, _E.SHUTDOWN): (_S.CLEAR, _A.RELINQUISH),
    (_S.SUSPENDED, _E.INTERNAL_ERROR): (_S.SUSPENDED, _A.NONE),
    (_S.SUSPENDED, _E.STALE): (_S.SUSPENDED, _A.NONE),
    (_S.SUSPENDED, _E.OVERRIDE): (_S.YIELDED, _A.NONE),
    (_S.SUSPENDED, _E.AUTOPILOT_REBOOTED): (_S.SUSPENDED, _A.NONE),
    (_S.SUSPENDED, _E.AUTOPILOT_FAILSAFE): (_S.SUSPENDED, _A.NONE),
    (_S.SUSPENDED, _E.HOLD_OFF): (_S.SUSPENDED, _A.NONE),
    (_S.SUSPENDED, _E.CLEAR_TO_RESUME): (_S.RECOVERING, _A.HAND_BACK),
    (_S.SUSPENDED, _E.RESUME_PLAN): (_S.AVOIDING, _A.TAKE_OVER),
    (_S.SUSPENDED, _E.RESUME_BLOCKED): (_S.SUSPENDED, _A.NONE),
    (_S.SUSPENDED, _E.INELIGIBLE): (_S.SUSPENDED, _A.NONE),
    (_S.SUSPENDED, _E.NO_FLYABLE_PLAN): (_S.SUSPENDED, _A.NONE),
    (_S.SUSPENDED, _E.THREAT_CONFIRMED): (_S.AVOIDING, _A.TAKE_OVER),
    (_S.SUSPENDED, _E.THREAT): (_S.SUSPENDED, _A.NONE),
    (_S.SUSPENDED, _E.FADING): (_S.SUSPENDED, _A.NONE),
    (_S.SUSPENDED, _E.NO_THREAT): (_S.CLEAR, _A.RELEASE),
    # YIELDED: a pilot or a GCS has the vehicle.
    (_S.YIELDED, _E.SHUTDOWN): (_S.CLEAR, _A.RELEASE),
    (_S.YIELDED, _E.INTERNAL_ERROR): (_S.YIELDED, _A.NONE),
    (_S.YIELDED, _E.STALE): (_S.YIELDED, _A.NONE),
    (_S.YIELDED, _E.STILL_YIELDED): (_S.YIELDED, _A.NONE),
    (_S.YIELDED, _E.INELIGIBLE): (_S.YIELDED, _A.NONE),
    (_S.YIELDED, _E.NO_FLYABLE_PLAN): (_S.YIELDED, _A.NONE),
    (_S.YIELDED, _E.THREAT_CONFIRMED): (_S.AVOIDING, _A.TAKE_OVER),
    (_S.YIELDED, _E.THREAT): (_S.YIELDED, _A.NONE),
    (_S.YIELDED, _E.FADING): (_S.YIELDED, _A.NONE),
    (_S.YIELDED, _E.NO_THREAT): (_S.CLEAR, _A.RELEASE),
}


# ----- values ------------------------------------------------------------------------------


@dataclass(frozen=True)
class LostTrack:
    """A track last seen at ``t_s`` (vehicle s) at ``position_m`` (NED m) flying
    ``velocity_m_s`` (NED m/s), with its combined protected radius then (m), the uncertainty
    that radius was widened by (m) and where it came from."""

    id: str
    t_s: float
    position_m: NDArray[np.float64]
    velocity_m_s: NDArray[np.float64]
    radius_m: float
    uncertainty_m: float
    source: TrackSource
    number: int


@dataclass(frozen=True)
class HandedBack:
    """A hand-back to the mission: the course handed back to (NED m/s), the mode, when (vehicle
    s), and until when the vehicle may still be going back onto that course (vehicle s)."""

    course_m_s: NDArray[np.float64]
    mode: str
    t_s: float
    until_s: float


@dataclass(frozen=True)
class AvoiderState:
    state: State = State.CLEAR
    since_s: float = 0.0
    threat_since_s: float | None = None
    release_since_s: float | None = None
    quiet_since_s: float | None = None
    """Since when no track threatens on the current velocity (the binding track included)."""
    threat_ids: tuple[str, ...] = ()
    plan: Plan | None = None
    """The manoeuvre flown (kept through a stop on stale data, a failsafe or a restart)."""
    restore_mode: str | None = None
    """The mode the vehicle was taken from: the hand-back restores it (kept across stops)."""
    resume_velocity_m_s: NDArray[np.float64] | None = None
    handed_back: HandedBack | None = None
    """The mission's course last handed back to, kept while the vehicle may still be going back
    onto it: a take-over then hands back to it too."""
    last_command_m_s: NDArray[np.float64] | None = None
    intended_m_s: NDArray[np.float64] | None = None
    """Avoiding: the velocity the plan asked for at the last tick (unshaped)."""
    off_command_since_s: float | None = None
    """Avoiding: since when the vehicle has flown further from what the plan asks than its
    response explains (the follow watch)."""
    companion_mode_seen: bool = False
    """The vehicle has shown the companion's mode since the take-over."""
    yielded_ids: tuple[str, ...] = ()
    """Tracks of the encounter the companion yielded: it is over only when they all open."""
    airframe_fallback: bool = False
    """Yielded to the autopilot's safe mode on an airframe limit: off the vehicle for the
    encounter, whatever ``retake_after_pilot_override`` says."""
    last_plan_s: float = -math.inf
    heard_ids: frozenset[str] = frozenset()
    """The tracks the scene held when the plan in force was made, taken up again or last tried
    again: a threat first heard since may be planned for inside the re-plan interval
    (``urgent_replan_s``)."""
    urgent_s: float = -math.inf
    """When the re-plan interval last gave way to such a threat, vehicle s (it does so at most
    once an interval)."""
    resume_after_s: float = -math.inf
    """Suspended: no new take-over before this vehicle time."""
    suspended_ours: bool = False
    """Suspended while the vehicle showed the companion's mode."""
    fallback_mode: str | None = None
    """The mode the autopilot's own failsafe (or its restart) put the vehicle in after the
    companion stopped."""
    seen: Scene | None = None
    """Avoiding or recovering: the last tick's scene (which tracks it held, and where)."""
    lost: tuple[LostTrack, ...] = ()
    """Tracks that vanished from the scene (timed out) while the companion had the vehicle,
    remembered for ``alert_horizon_s``: every decision of the encounter keeps clear of where
    they may be (``_held``)."""


@dataclass(frozen=True)
class Decision:
    """What one tick decided, and why: structured fields for the session, the logs, the GCS
    and the replay; ``reason`` is prose for people."""

    t_s: float
    state: State
    previous: State
    event: Event
    action: Action
    reason: str
    velocity_cmd_m_s: NDArray[np.float64] | None = None
    """Velocity setpoint, NED m/s, or None: send nothing."""
    restore_mode: str | None = None
    """While recovering, or when the service relinquishes: the mode to ask for."""
    vehicle_mode: str = ""
    """The mode the vehicle showed at this tick."""
    cause: Cause | None = None
    """For STALE: what was stale."""
    state_age_s: float | None = None
    setpoint_gap_s: float | None = None
    """For AUTOPILOT_FAILSAFE and OVERRIDE: how long the vehicle may have gone without the
    companion's setpoints (``VehicleStatus.setpoint_gap_s``)."""
    threat: Threat | None = None
    threat_source: TrackSource | None = None
    threat_number: int = 0
    plan: Plan | None = None
    phase: str = ""
    """While commanding: "law", "tangent", "escape", "edge" or "recover"."""
    sight_angle_rad: float | None = None
    """In-plane sight angle to B while the law runs (eq 13's theta_Bu)."""
    psi_cmd_rad: float | None = None
    """The relative-velocity angle eq 13 commands."""
    violation: Violation | None = None
    """For AIRFRAME_LIMIT: the limit the vehicle broke."""

    @property
    def transition(self) -> bool:
        """Whether this tick changed the state, did more than keep commanding, or found who
        took the vehicle's mode (suspended, the state stays and the fallback mode is noted)."""
        return (
            self.state is not self.previous
            or self.action not in (Action.NONE, Action.COMMAND)
            or self.event in MODE_TAKEN
        )

    @property
    def threat_id(self) -> str | None:
        return None if self.threat is None else self.threat.id

    @property
    def cpa_distance_m(self) -> float | None:
        return None if self.threat is None else self.threat.cpa_distance_m

    @property
    def cpa_time_s(self) -> float | None:
        return None if self.threat is None else self.threat.cpa_time_s

    def summary(self) -> dict:
        """A flat, JSON-ready view of the decision."""
        out: dict = {
            "t_s": round(self.t_s, 3),
            "state": self.state.value,
            "event": self.event.value,
            "action": self.action.value,
            "reason": self.reason,
        }
        if self.velocity_cmd_m_s is not None:
            out["velocity_cmd_m_s"] = [round(float(x), 4) for x in self.velocity_cmd_m_s]
        if self.threat is not None:
            out["threat"] = self.threat.id
            out["cpa_distance_m"] = round(self.threat.cpa_distance_m, 2)
            out["cpa_time_s"] = round(self.threat.cpa_time_s, 2)
        if self.phase:
            out["phase"] = self.phase
        if self.plan is not None and self.action in (Action.TAKE_OVER, Action.REPLAN):
            out["plan"] = plan_summary(self.plan)
        if self.restore_mode:
            out["restore_mode"] = self.restore_mode
        if self.cause is not None:
            out["cause"] = self.cause.value
        if self.violation is not None:
            out["airframe"] = self.violation.limit.value
            out["airframe_value"] = round(self.violation.value, 3)
            out["airframe_bound"] = round(self.violation.bound, 3)
        return out


# ----- the rules ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Fired:
    event: Event
    reason: str
    threat: Threat | None = None
    plan: Plan | None = None
    cause: Cause | None = None
    state_age_s: float | None = None


class _Tick:
    """What the rules of one tick share: the scene (with the tracks lost in the encounter put
    back), the state, the config and the threats on the current velocity (computed once)."""

    def __init__(self, seen: Scene, st: AvoiderState, cfg: AvoiderConfig) -> None:
        self.seen = seen
        """The scene as given (what the next tick's lost tracks are found against)."""
        self.lost = _lost_tracks(seen, st, cfg)
        """The tracks lost in the encounter (the companion has had the vehicle), this tick's
        included."""
        scene = _held(seen, self.lost, cfg.lost_track_growth_m_s) if self.lost else seen
        self.scene, self.st, self.cfg = scene, st, cfg
        self.threats: list[Threat] = []
        if scene.ownship is not None and scene.count:
            # Hysteresis: a track already a threat is released only outside the release radius.
            self.threats = held_threats(
                scene,
                cfg.alert_radius_extra_m,
                st.threat_ids,
                cfg.release_radius_extra_m,
                cfg.alert_horizon_s,
            )
        self.best = most_urgent(self.threats)
        ids = tuple(t.id for t in self.threats)
        if st.state is State.AVOIDING and st.plan is not None:
            # While avoiding, the binding track stays a threat until the hand-back decides.
            ids = tuple(dict.fromkeys((*ids, st.plan.track_id)))
        self.threat_ids = ids

    @property
    def eligible(self) -> bool:
        v = self.scene.vehicle
        return v.armed and not v.landed and v.mode not in self.cfg.excluded_modes

    def ineligible_why(self) -> str:
        v = self.scene.vehicle
        return "disarmed" if not v.armed else "landed" if v.landed else f"mode {v.mode}"


def _stale(k: _Tick) -> _Fired | None:
    own, v, t = k.scene.ownship, k.scene.vehicle, k.scene.t_s
    commanding = k.st.state in (State.AVOIDING, State.RECOVERING)
    tail = ": stopped commanding" if commanding else ""
    if own is None:
        return _Fired(Event.STALE, "no ownship state" + tail, cause=Cause.NO_OWNSHIP)
    if not v.heartbeat_ok:
        return _Fired(Event.STALE, "vehicle heartbeat lost" + tail, cause=Cause.HEARTBEAT_LOST)
    age = t - own.t_s
    if age > k.cfg.state_timeout_s:
        why = f"ownship state {age:.2f} s old (> {k.cfg.state_timeout_s} s)"
        return _Fired(Event.STALE, why + tail, cause=Cause.STATE_TIMEOUT, state_age_s=age)
    return None


def _restarted(k: _Tick) -> bool:
    """Whether a restart explains the vehicle's present mode: the autopilot was seen to
    restart after the vehicle last showed the companion's mode or any other mode (a restarted
    autopilot comes up in a mode of its own; a mode shown after the restart's first was
    someone's choice, however long the companion was stopped or the heartbeat unheard).
    Heartbeats of the new autopilot read before its restart was seen (the positions that show
    it take a few tenths of a second) keep its first mode, and so move neither time."""
    v = k.scene.vehicle
    if v.rebooted_s is None:
        return False
    shown = [s for s in (v.companion_mode_s, v.other_mode_s) if s is not None]
    return all(s < v.rebooted_s for s in shown)


def _failsafe_or_pilot(k: _Tick, what: str) -> _Fired:
    """Who took the companion's mode away: the autopilot restarting, its own setpoint-loss
    failsafe, or a pilot or GCS (see rule 2)."""
    v = k.scene.vehicle
    if _restarted(k):
        why = f"{what}: the autopilot restarted, vehicle in {v.mode}: will plan again"
        return _Fired(Event.AUTOPILOT_REBOOTED, why)
    gap = v.setpoint_gap_s
    if v.failsafe_gap_s is not None and gap >= v.failsafe_gap_s:
        why = (
            f"{what}: {v.mode} after {gap:.1f} s without setpoints (autopilot failsafe at "
            f"{v.failsafe_gap_s:g} s): will plan again"
        )
        return _Fired(Event.AUTOPILOT_FAILSAFE, why)
    return _Fired(Event.OVERRIDE, f"{what}: mode changed to {v.mode} by a pilot or GCS")


def _mode_lost(k: _Tick) -> _Fired | None:
    st, v = k.st, k.scene.vehicle
    if v.companion_mode or not v.mode:
        return None
    if st.state is State.AVOIDING and st.companion_mode_seen:
        return _failsafe_or_pilot(k, "left the companion's mode")
    if st.state is State.RECOVERING and v.mode not in (st.restore_mode, st.fallback_mode):
        return _failsafe_or_pilot(k, "during the hand-back")
    if st.state is State.SUSPENDED and v.mode != st.fallback_mode:
        if st.fallback_mode is not None:
            if _restarted(k):
                return _failsafe_or_pilot(k, "while suspended")
            return _Fired(Event.OVERRIDE, f"mode changed to {v.mode} by a pilot or GCS")
        if st.suspended_ours:
            return _failsafe_or_pilot(k, "while suspended")
    return None


def _takeover_failed(k: _Tick) -> _Fired | None:
    st, v, cfg = k.st, k.scene.vehicle, k.cfg
    if st.companion_mode_seen or v.companion_mode:
        return None
    if k.scene.t_s - st.since_s <= cfg.takeover_timeout_s:
        return None
    return _Fired(
        Event.TAKEOVER_FAILED,
        f"vehicle still in {v.mode} {cfg.takeover_timeout_s:g} s after the take-over: "
        f"stopped commanding, trying again in {cfg.takeover_retry_s:g} s",
    )


def _airframe_limit(k: _Tick) -> _Fired | None:
    v = k.scene.vehicle.airframe
    if v is None:
        return None
    return _Fired(Event.AIRFRAME_LIMIT, f"airframe limit: {v.text()}: falling back")


def _handed_back(k: _Tick) -> _Fired | None:
    if k.scene.vehicle.mode == k.st.restore_mode:
        return _Fired(Event.HANDED_BACK, f"handed back to {k.scene.vehicle.mode}")
    return None


def _hold_off(k: _Tick) -> _Fired | None:
    if k.scene.t_s < k.st.resume_after_s:
        return _Fired(Event.HOLD_OFF, "suspended: waiting before trying again", k.best)
    return None


def _still_yielded(k: _Tick) -> _Fired | None:
    retake = k.cfg.retake_after_pilot_override and not k.st.airframe_fallback
    if retake or not still_closing(k.scene, k.st.yielded_ids):
        return None
    return _Fired(Event.STILL_YIELDED, "yielded: the encounter goes on", k.best)


def _replan(k: _Tick) -> _Fired | None:
    st, scene, cfg = k.st, k.scene, k.cfg
    plan = st.plan
    if plan is None:
        return None
    if scene.t_s - st.last_plan_s < cfg.replan_min_interval_s and not _urgent(k):
        return None
    row = scene.index(plan.track_id)
    why = "no feasible turn yet: planning again" if plan.provisional else None
    new: list[Threat] = []
    margin_only = False
    if plan.escape and not plan.provisional:
        if row is not None and inside_rows(scene, cfg)[row]:
            return None  # inside a protected circle: the escape is re-chosen every tick
        if not k.threat_ids:
            return None  # nothing to plan for: the hand-back's to judge
        # Out of the circle, or the track gone (its escape would hold the last heading
        # blind): a turn onto a tangent, or an escape from another track, from here.
        why = (
            f"{plan.track_id} no longer heard: planning again"
            if row is None
            else f"out of {plan.track_id}'s protected circle: planning again"
        )
    off = st.off_command_since_s
    wanted = st.intended_m_s
    due = off is not None and scene.t_s - off >= cfg.follow_timeout_s - 1e-9
    if why is None and off is not None and due and wanted is not None:
        miss = float(np.linalg.norm(scene.own.velocity_m_s - wanted))
        why = (
            f"vehicle {miss:.1f} m/s off the command for {scene.t_s - off:.1f} s: "
            "planning again from the flown state"
        )
    if why is None and row is not None:
        change = scene.velocity_m_s[row] - plan.track_velocity_m_s
        if float(np.sqrt(change @ change)) > cfg.replan_velocity_tolerance_m_s:
            held = held_through_manoeuvre(scene, plan, row, _flown(k), cfg)
            if held is not None:
                why = f"{plan.track_id} manoeuvred clear of the course flown: holding the course"
                return _Fired(Event.REPLAN, why, k.best, plan=held)
            if plan.hold_m_s is not None:
                why = f"{plan.track_id} manoeuvred into the course held: re-planning"
            else:
                kept = kept_through_manoeuvre(scene, plan, row, change, cfg)
                if kept is not None:
                    why = f"{plan.track_id} manoeuvred; the plan still clears it: kept, re-anchored"
                    return _Fired(Event.REPLAN, why, k.best, plan=kept)
                why = f"{plan.track_id} manoeuvred: re-planning"
        elif (strayed := off_plan_m(scene, plan, row)) > 0.0 and not still_clears(
            scene, row, _flown(k), cfg.alert_horizon_s, cfg.alert_radius_extra_m
        ):
            # Its path was misjudged beyond the noise (a velocity error adds up) and the
            # course flown no longer clears its estimate by the alert radius: the plan is
            # anchored on the estimate now, and planned again only if that no longer flies.
            # (A course that still clears it is kept: anchoring the law anew at close range
            # would only swing the command.)
            kept = kept_through_manoeuvre(scene, plan, row, change, cfg)
            if kept is not None:
                why = (
                    f"{plan.track_id} {strayed:.1f} m off its planned path: plan kept, re-anchored"
                )
                return _Fired(Event.REPLAN, why, k.best, plan=kept)
            why = f"{plan.track_id} {strayed:.1f} m off its planned path: re-planning"
    if why is None:
        # A track the plan did not clear: the alert's own test on the course flown (its alert
        # radius, at most the one the aim choice checked, and its horizon), with at least a
        # quarter of the margin (COURSE_MARGIN_FRACTION): a track known exactly has no alert
        # margin, and a course passing it at the bare protected radius loses separation to
        # the law's last fraction of a degree or the altitude guard's change of climb.
        holding = plan.hold_m_s is not None
        course = plan.hold_m_s if plan.hold_m_s is not None else plan.aim.own_velocity_after_m_s
        # As the altitude guard lets it be flown: a descent held from the take-over ends at
        # the band's floor, and a course checked with it passed a climbing intruder 2.5 m
        # clear that the level course flown came within the protected radius of.
        course = guard_altitude(course, scene, plan.start_height_m, cfg)
        on_course = alert_threats(
            scene, cfg.alert_radius_extra_m, cfg.alert_horizon_s, course, cfg.course_radius_extra_m
        )
        # A course held is checked against the binding track too (the law no longer is).
        new = [t for t in on_course if holding or t.id != plan.track_id]
        if new:
            alert = alert_threats(scene, cfg.alert_radius_extra_m, cfg.alert_horizon_s, course)
            alerting = {t.id for t in alert}
            # A track this plan was made for asks again only on the alert's own test: the
            # plan made again for the quarter margin alone came out the same, every second.
            new = [t for t in new if t.id not in plan.answered_ids or t.id in alerting]
            # Nor is it the margin alone when the track is a threat on the velocity flown now
            # (the vehicle is not on that course yet): kept to for the quarter margin, a track
            # alerting 1.2 s ahead was passed 0.8 m inside (small-uas-manoeuvring seed 1's
            # 27737).
            flown = {t.id for t in k.threats}
            margin_only = bool(new) and not any(t.id in alerting or t.id in flown for t in new)
        if not new and not holding:
            new = _threats_before_b(k)
        if new:
            why = f"new threat {new[0].id}: re-planning"
        elif row is not None and plan.track_position_m is not None and not _course_clears(k, row):
            why = f"{plan.track_id} no longer cleared on the course flown: re-planning"
        else:
            return None
    fresh, how = plan_avoidance(scene, k.threat_ids, cfg)
    if fresh is None:
        return _Fired(Event.NO_BETTER_PLAN, f"{why}; no better aim point: keeping the plan")
    if margin_only and (fresh.escape or fresh.provisional) and not plan.escape:
        # Asked for by the quarter margin alone (no track a threat on the course by the
        # alert's test), a plan is not traded for an escape or a turn that does not fit: four
        # seconds before the binding track's closest approach that flew the vehicle into it.
        return _Fired(Event.NO_BETTER_PLAN, f"{why}; {how}: keeping the plan")
    if plan.escape and plan.provisional and not fresh.escape and row is not None:
        # An escape (each heading judged against the tracks turning on as measured) is not
        # traded for a turn the aim choice judged with every track straight, if the turn's
        # course runs into a track turning now and the escape's, checked the same way, does
        # not. (With its track gone the escape would hold its last heading blind.)
        hit = turn_enters_turning(scene, fresh.aim.own_velocity_after_m_s, cfg)
        if (
            hit is not None
            and turn_enters_turning(scene, escape_command(scene, row, cfg), cfg) is None
        ):
            return _Fired(Event.NO_BETTER_PLAN, f"{why}; {how}, but it {hit}: escaping on")
    if new:
        answered = tuple(t.id for t in new)
        if fresh.track_id == plan.track_id:
            # Made again against the same track, the plan answers what the one it replaces
            # did too: answering only the newest, two crossing tracks took turns asking for
            # the same plan every second for 20 s.
            answered = tuple(dict.fromkeys((*plan.answered_ids, *answered)))
        fresh = replace(fresh, answered_ids=answered)
    return _Fired(Event.REPLAN, f"{why}; {how}", k.best, plan=fresh)


def _urgent(k: _Tick) -> bool:
    """Whether the re-plan interval gives way this tick (``_replan`` then judges as after it):
    a threat on the current velocity (the alert's test, its release hysteresis included) from
    a track first heard since the plan in force was made or last tried again, its closest
    approach nearer than ``urgent_replan_s``. At most once an interval (``urgent_s``), and
    never for a proximity sensor's return: its id is a sector, new whenever the vehicle turns
    past the same wall, and a new id every tick would otherwise re-plan every tick."""
    st, cfg = k.st, k.cfg
    if k.scene.t_s - st.urgent_s < cfg.replan_min_interval_s:
        return False
    sources = k.scene.sources
    return any(
        t.cpa_time_s < cfg.urgent_replan_s
        and t.id not in st.heard_ids
        and not (sources and sources[t.index] is TrackSource.OBSTACLE)
        for t in k.threats
    )


def _threats_before_b(k: _Tick) -> list[Threat]:
    """Before the law has brought the vehicle onto the course after B, it flies the law's way,
    not that course: the tracks other than the binding one that threaten on the velocity flown
    (the alert's test) with their closest approach before B is due, once per plan
    (``Plan.answered_ids``). A late threat a few seconds off is decided by where the vehicle
    goes now, not by where the plan will have it."""
    plan, t = k.st.plan, k.scene.t_s
    assert plan is not None
    if plan.reached_s is not None:
        return []
    before_b_s = plan.start_s + plan.aim.t_reach_s - t
    if before_b_s <= 0.0:
        return []
    cfg = k.cfg
    flown = alert_threats(k.scene, cfg.alert_radius_extra_m, cfg.alert_horizon_s, _flown(k))
    return [
        x
        for x in flown
        if x.id != plan.track_id and x.cpa_time_s < before_b_s and x.id not in plan.answered_ids
    ]


def _course_clears(k: _Tick, row: int) -> bool:
    """Whether the course a plan held against its track's planned path takes the vehicle
    onto still clears that track's estimate: once on the tangent (or holding a velocity), the
    course flown; before, the way the law takes to B and the tangent (``tangent_clears``)."""
    plan = k.st.plan
    assert plan is not None
    if held_on_tangent(plan, row) or plan.hold_m_s is not None:
        return still_clears(k.scene, row, _flown(k), k.cfg.alert_horizon_s)
    return tangent_clears(k.scene, plan, row)


def _flown(k: _Tick) -> NDArray[np.float64]:
    """The velocity the plan asks for now (its last unshaped command), else the vehicle's own,
    NED m/s."""
    st = k.st
    return st.intended_m_s if st.intended_m_s is not None else k.scene.own.velocity_m_s


def _resumable(k: _Tick) -> bool:
    """Suspended with nothing in the way of a hand-back but the course: no threat on the present
    course, a mode to restore, the vehicle eligible and still the companion's (or in the mode
    the autopilot's failsafe or restart put it in)."""
    st, v = k.st, k.scene.vehicle
    ours = v.companion_mode or (st.fallback_mode is not None and v.mode == st.fallback_mode)
    return k.cfg.resume and not k.threats and st.restore_mode is not None and ours and k.eligible


def _resume_velocity(k: _Tick) -> NDArray[np.float64]:
    """The course the hand-back would fly (the mission's, when known), NED m/s."""
    return resume_velocity(k.scene, k.st.resume_velocity_m_s, k.st.restore_mode)


def _clear_to_resume(k: _Tick) -> _Fired | None:
    st, scene, cfg = k.st, k.scene, k.cfg
    if not cfg.resume:
        return None
    if st.state is State.AVOIDING:
        plan = st.plan
        # Early, only once the binding track has also flown steady that long: an intruder
        # still manoeuvring (avoiding too, say) may turn back into the course handed back to.
        steady = plan is None or scene.t_s - plan.anchored_s >= cfg.clear_hysteresis_s - 1e-9
        # A held velocity (a course the binding track turned clear of, or a change of speed)
        # is done the same way: the binding track is the one most likely to turn back.
        held = plan is not None and plan.hold_m_s is not None
        done = plan is None or plan.escape or (plan.reached_s is not None and (steady or not held))
        quiet = (
            cfg.early_hand_back
            and not k.threats
            and st.quiet_since_s is not None
            and scene.t_s - st.quiet_since_s >= cfg.clear_hysteresis_s - 1e-9
            and steady
        )
        # The binding track gone from the reports: as done, if nothing (it, flown on from where
        # it was last seen, included) is in the way of the course back.
        gone = plan is not None and (
            scene.index(plan.track_id) is None or any(t.id == plan.track_id for t in k.lost)
        )
        if not (done or quiet or plan is None or gone):
            return None
    elif not _resumable(k):  # suspended: the threat has passed while the companion was stopped
        return None
    resume = _resume_velocity(k)
    # The scene holds the tracks lost in the encounter (``_held``): a track whose reports
    # stopped (a drop-out), flown on from where it was last seen, also holds the hand-back.
    if conflicts(scene, resume, cfg.separation_margin_m, cfg.alert_horizon_s, cfg.tracks):
        return None
    return _Fired(Event.CLEAR_TO_RESUME, "clear of conflict: handing back")


def _lost_tracks(seen: Scene, st: AvoiderState, cfg: AvoiderConfig) -> tuple[LostTrack, ...]:
    """The tracks lost in the encounter (the companion has had the vehicle), this tick's
    included: one the last scene held and this one does not (an obstacle return excepted),
    remembered for the alert horizon; one that comes back is forgotten."""
    prev = st.seen
    if not st.lost and (prev is None or prev.ids == seen.ids):
        return ()  # nothing lost, nothing remembered: most ticks
    ids = set(seen.ids)
    kept = tuple(t for t in st.lost if t.id not in ids and seen.t_s - t.t_s <= cfg.alert_horizon_s)
    if prev is not None and prev.t_s < seen.t_s <= prev.t_s + cfg.alert_horizon_s:
        sources, numbers = prev.sources, prev.numbers
        kept += tuple(
            LostTrack(
                tid,
                prev.t_s,
                prev.position_m[i].copy(),
                prev.velocity_m_s[i].copy(),
                float(prev.radius_m[i]),
                0.0 if prev.uncertainty_m is None else float(prev.uncertainty_m[i]),
                sources[i],
                numbers[i],
            )
            for i, tid in enumerate(prev.ids)
            if tid not in ids and sources[i] is not TrackSource.OBSTACLE
        )
    return kept


def _held(seen: Scene, lost: tuple[LostTrack, ...], growth_m_s: float) -> Scene:
    """``seen`` with the tracks ``lost`` put back: each flown on from where it was last seen at
    the velocity it had, its protected radius (and uncertainty) grown by ``growth_m_s`` (m/s)
    for every second since. A track whose reports stopped (a drop-out) has not stopped flying:
    the plan, the escape and the hand-back keep clear of where it may be."""
    age = np.array([seen.t_s - t.t_s for t in lost])
    grown = growth_m_s * age
    velocity = np.array([t.velocity_m_s for t in lost])
    return seen.with_rows(
        ids=[t.id for t in lost],
        position_m=np.array([t.position_m for t in lost]) + velocity * age[:, None],
        velocity_m_s=velocity,
        radius_m=np.array([t.radius_m for t in lost]) + grown,
        uncertainty_m=np.array([t.uncertainty_m for t in lost]) + grown,
        sources=[t.source for t in lost],
        numbers=[t.number for t in lost],
    )


ENCOUNTER_STATES = (State.AVOIDING, State.RECOVERING, State.SUSPENDED)
"""The states in which a track lost from the reports is remembered (``_lost_tracks``)."""


def _remember_lost(k: _Tick, nxt: State) -> dict:
    """The ``seen`` and ``lost`` fields after this tick: kept while the encounter goes on
    (avoiding, recovering, and suspended: a stop is not its end), cleared otherwise. A scene
    without an ownship leaves the memory as it was, to be compared with the next that has
    one."""
    st = k.st
    if nxt not in ENCOUNTER_STATES:
        return {"seen": None, "lost": ()} if st.seen is not None or st.lost else {}
    if k.seen.ownship is None:
        return {}
    return {"seen": k.seen, "lost": k.lost}


def _resume_blocked(k: _Tick) -> _Fired | None:
    """Suspended, nothing on the present course, the course back in conflict (this runs after
    _clear_to_resume): take up the interrupted manoeuvre, or wait if there is none."""
    if not _resumable(k):
        return None
    plan = k.st.plan
    if plan is not None and k.scene.index(plan.track_id) is not None:
        why = f"the course back still conflicts: taking up the manoeuvre against {plan.track_id}"
        return _Fired(Event.RESUME_PLAN, why, plan=plan)
    return _Fired(Event.RESUME_BLOCKED, "suspended: the course to resume still conflicts: waiting")


def _threat_text(best: Threat) -> str:
    return f"{best.id}: closest approach {best.cpa_distance_m:.1f} m in {best.cpa_time_s:.1f} s"


def _confirmed(k: _Tick) -> bool:
    if k.best is None:
        return False
    since = k.st.threat_since_s if k.st.threat_since_s is not None else k.scene.t_s
    cfg = k.cfg
    wait = confirm_after_s(cfg.alert_confirm_s, cfg.alert_confirm_cpa_fraction, k.best.cpa_time_s)
    return k.scene.t_s - since >= wait - 1e-9


def _threat_while_avoiding(k: _Tick) -> _Fired:
    if k.best is None:
        return _Fired(Event.NO_THREAT, "no threat")
    event = Event.THREAT_CONFIRMED if _confirmed(k) else Event.THREAT
    return _Fired(event, _threat_text(k.best), k.best)


def _released_s(k: _Tick) -> float | None:
    """Since when the threats have been released (no track within its release radius), s:
    this tick if the last one still held one; None while one is held, or never was."""
    st = k.st
    if k.threat_ids:
        return None
    if st.release_since_s is None and st.threat_ids:
        return k.scene.t_s
    return st.release_since_s


def _fading(k: _Tick) -> _Fired | None:
    release = _released_s(k)
    if k.best is not None or release is None:
        return None
    if k.scene.t_s - release >= k.cfg.clear_hysteresis_s:
        return None
    return _Fired(Event.FADING, "threat fading (hysteresis)")


def _threat(k: _Tick) -> _Fired:
    best = k.best
    if best is None:
        return _Fired(Event.NO_THREAT, "no threat")
    if not _confirmed(k):
        return _Fired(Event.THREAT, _threat_text(best), best)
    if not k.eligible:
        return _Fired(Event.INELIGIBLE, f"{k.ineligible_why()}: never taking over", best)
    plan, how = plan_avoidance(k.scene, k.threat_ids, k.cfg)
    if plan is None:
        return _Fired(Event.NO_FLYABLE_PLAN, f"no flyable aim point: {how}", best)
    return _Fired(Event.THREAT_CONFIRMED, how, best, plan=plan)


@dataclass(frozen=True)
class Rule:
    """One rule: the states it applies in, the events it can name, and the test."""

    name: str
    states: frozenset[State]
    events: frozenset[Event]
    fire: Callable[[_Tick], _Fired | None]


_ALL = frozenset(State)

RULES: tuple[Rule, ...] = (
    Rule("stale", _ALL, frozenset({Event.STALE}), _stale),
    Rule(
        "mode_lost",
        frozenset({State.AVOIDING, State.RECOVERING, State.SUSPENDED}),
        frozenset({Event.OVERRIDE, Event.AUTOPILOT_REBOOTED, Event.AUTOPILOT_FAILSAFE}),
        _mode_lost,
    ),
    Rule(
        "takeover_failed",
        frozenset({State.AVOIDING}),
        frozenset({Event.TAKEOVER_FAILED}),
        _takeover_failed,
    ),
    Rule(
        "airframe_limit",
        frozenset({State.AVOIDING, State.RECOVERING}),
        frozenset({Event.AIRFRAME_LIMIT}),
        _airframe_limit,
    ),
    Rule(
        "handed_back", frozenset({State.RECOVERING}), frozenset({Event.HANDED_BACK}), _handed_back
    ),
    Rule("hold_off", frozenset({State.SUSPENDED}), frozenset({Event.HOLD_OFF}), _hold_off),
    Rule(
        "still_yielded",
        frozenset({State.YIELDED}),
        frozenset({Event.STILL_YIELDED}),
        _still_yielded,
    ),
    Rule(
        "replan",
        frozenset({State.AVOIDING}),
        frozenset({Event.REPLAN, Event.NO_BETTER_PLAN}),
        _replan,
    ),
    Rule(
        "clear_to_resume",
        frozenset({State.AVOIDING, State.SUSPENDED}),
        frozenset({Event.CLEAR_TO_RESUME}),
        _clear_to_resume,
    ),
    Rule(
        "resume_blocked",
        frozenset({State.SUSPENDED}),
        frozenset({Event.RESUME_PLAN, Event.RESUME_BLOCKED}),
        _resume_blocked,
    ),
    Rule(
        "threat_while_avoiding",
        frozenset({State.AVOIDING}),
        frozenset({Event.THREAT_CONFIRMED, Event.THREAT, Event.NO_THREAT}),
        _threat_while_avoiding,
    ),
    Rule(
        "fading",
        frozenset({State.ALERT, State.YIELDED, State.SUSPENDED}),
        frozenset({Event.FADING}),
        _fading,
    ),
    Rule(
        "threat",
        _ALL - {State.AVOIDING},
        frozenset(
            {
                Event.INELIGIBLE,
                Event.NO_FLYABLE_PLAN,
                Event.THREAT_CONFIRMED,
                Event.THREAT,
                Event.NO_THREAT,
            }
        ),
        _threat,
    ),
)
"""In order: the first that fires names the tick's event (in every state one of the last
two always fires)."""

INJECTED = frozenset({Event.SHUTDOWN, Event.INTERNAL_ERROR})
"""Events that come from outside a tick (``inject``)."""


# ----- the step ----------------------------------------------------------------------------


def step(scene: Scene, st: AvoiderState, cfg: AvoiderConfig) -> tuple[Decision, AvoiderState]:
    """One decision at vehicle time ``scene.t_s``."""
    own = scene.ownship
    if quiet(st) and own is not None and fresh(scene.t_s, own.t_s, scene.vehicle, cfg):
        # Most ticks of a watching service: the quiet watch, a batch of one.
        (decided,) = watch(
            scene.t_s,
            (st,),
            (cfg,),
            own.position_m,
            own.velocity_m_s,
            scene.position_m,
            scene.velocity_m_s,
            scene.radius_m,
            _accelerations(scene),
            (0,),
            (scene.count,),
            (scene.vehicle.mode,),
        )
        if decided is not None:
            return decided, st
    return _step_rules(scene, st, cfg)


def _accelerations(scene: Scene) -> NDArray[np.float64]:
    """The scene's measured accelerations for the watch: inf (the whole margin) when none."""
    if scene.acceleration_m_s2 is None:
        return np.full(scene.count, np.inf)
    return scene.acceleration_m_s2


def _step_rules(
    scene: Scene, st: AvoiderState, cfg: AvoiderConfig
) -> tuple[Decision, AvoiderState]:
    """One decision by the rules, in order (what ``step`` does unless the tick is quiet)."""
    k = _Tick(scene, st, cfg)
    fired = None
    for rule in RULES:
        if st.state in rule.states:
            fired = rule.fire(k)
            if fired is not None:
                break
    assert fired is not None  # the last rule always fires
    return _transition(k, fired)


def fresh(t_s: float, own_t_s: float, vehicle: VehicleStatus, cfg: AvoiderConfig) -> bool:
    """Whether an ownship state of vehicle time ``own_t_s`` is fresh at ``t_s`` (s): the stale
    rule's test on a scene with an ownship, negated as written there (a NaN age is not stale)."""
    return vehicle.heartbeat_ok and not t_s - own_t_s > cfg.state_timeout_s


def quiet(st: AvoiderState) -> bool:
    """Whether a tick from ``st`` can only end as a quiet watch unless a track threatens: CLEAR,
    no threat held and none timing. Such a tick (fresh data, no threat) decides NO_THREAT and
    leaves the state as it is."""
    return (
        st.state is State.CLEAR
        and not st.threat_ids
        and st.threat_since_s is None
        and st.quiet_since_s is not None
        and st.off_command_since_s is None
    )


def watch(
    t_s: float,
    states: Sequence[AvoiderState],
    configs: Sequence[AvoiderConfig],
    own_position_m: ArrayLike,
    own_velocity_m_s: ArrayLike,
    position_m: ArrayLike,
    velocity_m_s: ArrayLike,
    radius_m: ArrayLike,
    acceleration_m_s2: ArrayLike,
    first: Sequence[int],
    stop: Sequence[int],
    vehicle_modes: Sequence[str],
) -> list[Decision | None]:
    """The watching ticks of E avoiders at vehicle time ``t_s`` at once, every one with a fresh
    ownship state (heartbeat seen, age within ``state_timeout_s``: the caller's test).

    Avoider e is in ``states[e]`` with ``configs[e]``, its ownship at ``own_position_m[e]``
    flying ``own_velocity_m_s[e]`` (NED m, m/s, (E, 3)), its tracks rows ``first[e]:stop[e]`` of
    ``position_m``, ``velocity_m_s`` (NED m, m/s), ``radius_m`` (combined protected radius,
    m) and ``acceleration_m_s2`` (``Scene.acceleration_m_s2``, inf for none measured), its
    vehicle in ``vehicle_modes[e]``. For each one whose state is :func:`quiet` and whose
    tracks hold no threat: the decision :func:`step` makes (the state stays as it is); else
    None, and ``step`` decides.
    """
    extra = np.array([c.alert_radius_extra_m for c in configs], dtype=np.float64)
    horizon = np.array([c.alert_horizon_s for c in configs], dtype=np.float64)
    hit = threatened(
        own_position_m,
        own_velocity_m_s,
        position_m,
        velocity_m_s,
        radius_m,
        acceleration_m_s2,
        first,
        stop,
        extra,
        horizon,
    )
    return [
        None if h or not quiet(st) else _quiet_decision(t_s, st, mode)
        for h, st, mode in zip(hit.tolist(), states, vehicle_modes, strict=True)
    ]


def _quiet_decision(t_s: float, st: AvoiderState, mode: str) -> Decision:
    """The decision of a quiet watch: the fields _transition gives (CLEAR, NO_THREAT)."""
    return _decision(
        t_s=t_s,
        state=State.CLEAR,
        previous=State.CLEAR,
        event=Event.NO_THREAT,
        action=TABLE[(State.CLEAR, Event.NO_THREAT)][1],
        reason="no threat",
        velocity_cmd_m_s=None,
        restore_mode=None,
        vehicle_mode=mode,
        cause=None,
        state_age_s=None,
        setpoint_gap_s=None,
        threat=None,
        threat_source=None,
        threat_number=0,
        plan=st.plan,
        phase="",
        sight_angle_rad=None,
        psi_cmd_rad=None,
        violation=None,
    )


def inject(
    event: Event, scene: Scene, st: AvoiderState, cfg: AvoiderConfig, reason: str
) -> tuple[Decision, AvoiderState]:
    """A decision on an event from outside the tick: SHUTDOWN or INTERNAL_ERROR."""
    if event not in INJECTED:
        raise ValueError(f"{event} is a tick's event, not one to inject")
    k = _Tick(scene, st, cfg)
    return _transition(k, _Fired(event, reason))


def _transition(k: _Tick, fired: _Fired) -> tuple[Decision, AvoiderState]:
    scene, st, cfg = k.scene, k.st, k.cfg
    t = scene.t_s
    try:
        nxt, action = TABLE[(st.state, fired.event)]
    except KeyError:
        raise TransitionError(f"no transition for ({st.state}, {fired.event})") from None
    new = _timers(k) if scene.ownship is not None else st
    changes: dict = {}
    if nxt is not st.state:
        changes["since_s"] = t
    vehicle = scene.vehicle
    if action is Action.TAKE_OVER:
        changes.update(
            plan=fired.plan,
            last_plan_s=t,
            heard_ids=frozenset(scene.ids),
            companion_mode_seen=vehicle.companion_mode,
            restore_mode=st.restore_mode or vehicle.mode or None,
            resume_velocity_m_s=_course_taken_from(st, scene),
            handed_back=None,
            resume_after_s=-math.inf,
            airframe_fallback=False,
        )
    elif action is Action.REPLAN or fired.event is Event.NO_BETTER_PLAN:
        # A no better plan is tried again after the interval, not every tick: the tracks heard
        # now were tried with, an urgent threat included.
        changes.update(last_plan_s=t, heard_ids=frozenset(scene.ids))
        if t - st.last_plan_s < cfg.replan_min_interval_s:
            changes["urgent_s"] = t  # the interval gave way (``_urgent``)
        if action is Action.REPLAN:
            changes.update(plan=fired.plan, off_command_since_s=None)
    if nxt in (State.AVOIDING, State.RECOVERING) and vehicle.companion_mode:
        changes.setdefault("companion_mode_seen", True)
    if nxt is State.SUSPENDED and st.state is not State.SUSPENDED:
        delay = {
            Event.TAKEOVER_FAILED: cfg.takeover_retry_s,
            Event.INTERNAL_ERROR: cfg.error_retry_s,
        }.get(fired.event, 0.0)
        changes.update(
            # No hold-off after a stop on stale data, a failsafe or a restart: the next fresh
            # state may plan again (even if its time is before a stop decided on extrapolation).
            resume_after_s=t + delay if delay > 0 else -math.inf,
            # The vehicle may have left the companion's mode in the very tick it stopped (a
            # restart's heartbeat before its positions): who did it is asked once data is fresh.
            suspended_ours=vehicle.companion_mode or _mode_lost(k) is not None,
            last_command_m_s=None,
            intended_m_s=None,
        )
        if delay > 0:
            # Planned afresh after a refused take-over or an internal error (the plan may be
            # the fault); after any other stop the manoeuvre may be taken up again.
            changes["plan"] = None
    if fired.event in (Event.AUTOPILOT_FAILSAFE, Event.AUTOPILOT_REBOOTED):
        changes.update(fallback_mode=vehicle.mode, suspended_ours=True)
    if nxt is State.YIELDED and st.state is not State.YIELDED:
        # The pilot's mode is now the one to come back to, should a retake be configured.
        ids = st.threat_ids + ((st.plan.track_id,) if st.plan is not None else ())
        changes.update(
            yielded_ids=tuple(dict.fromkeys(ids)),
            plan=None,
            last_command_m_s=None,
            intended_m_s=None,
            restore_mode=None,
            resume_velocity_m_s=None,
            fallback_mode=None,
        )
    if action in (Action.RELEASE, Action.RELINQUISH):
        changes.update(
            restore_mode=None,
            resume_velocity_m_s=None,
            fallback_mode=None,
            plan=None,
            last_command_m_s=None,
            intended_m_s=None,
            yielded_ids=(),
            suspended_ours=False,
            airframe_fallback=False,
        )
    if fired.event is Event.HANDED_BACK:
        changes.update(_handed_back_course(k))
    if action is Action.FALL_BACK:
        changes["airframe_fallback"] = True
    changes.update(_remember_lost(k, nxt))
    new = _update(new, state=nxt, **changes)
    command = None
    if nxt is State.AVOIDING and new.plan is not None and scene.ownship is not None:
        command = avoidance_command(scene, new.plan, new.last_command_m_s, cfg)
        new = _evolve(
            new,
            plan=command.plan,
            last_command_m_s=command.velocity_m_s,
            intended_m_s=command.intended_m_s,
        )
    elif nxt is State.RECOVERING and scene.ownship is not None:
        resume = resume_velocity(scene, new.resume_velocity_m_s, new.restore_mode)
        command = recovery_command(scene, resume, cfg)
    restore = None
    if nxt is State.RECOVERING:
        restore = new.restore_mode
    elif action is Action.RELINQUISH:
        restore = st.restore_mode
    elif action is Action.FALL_BACK:
        restore = cfg.airframe_fallback_mode or st.restore_mode or "LOITER"
    threat = fired.threat if fired.threat is not None else k.best
    row = scene.index(threat.id) if threat is not None else None
    decision = _decision(
        t_s=t,
        state=nxt,
        previous=st.state,
        event=fired.event,
        action=action,
        reason=fired.reason,
        velocity_cmd_m_s=None if command is None else command.velocity_m_s,
        restore_mode=restore,
        vehicle_mode=vehicle.mode,
        cause=fired.cause,
        state_age_s=fired.state_age_s,
        setpoint_gap_s=(
            vehicle.setpoint_gap_s
            if fired.event in (Event.AUTOPILOT_FAILSAFE, Event.AUTOPILOT_REBOOTED, Event.OVERRIDE)
            else None
        ),
        threat=threat,
        threat_source=None if row is None else scene.sources[row],
        threat_number=0 if row is None else scene.numbers[row],
        plan=new.plan,
        phase="" if command is None else command.phase,
        sight_angle_rad=None if command is None else command.sight_angle_rad,
        psi_cmd_rad=None if command is None else command.psi_cmd_rad,
        violation=vehicle.airframe if fired.event is Event.AIRFRAME_LIMIT else None,
    )
    return decision, new


_PLAIN = (float, int, bool, str, tuple, State, type(None))
_STATE_FIELDS = frozenset(f.name for f in fields(AvoiderState))


def _course_taken_from(st: AvoiderState, scene: Scene) -> NDArray[np.float64]:
    """The course a take-over is to hand back to (NED m/s): the encounter's, if it has one;
    the mission's course last handed back to while the vehicle may still be going back onto it
    (in the mode handed back to, no restart since); else the velocity it is taken at. Taken
    0.1 s after a hand-back, as the vehicle turned back onto its mission, a take-over that
    remembered the turn's velocity judged its own hand-back on a course nobody flew (before
    the campaign's autopilot reported its mission: ``small-uas-manoeuvring`` seed 1's 32185)."""
    if st.resume_velocity_m_s is not None:
        return st.resume_velocity_m_s
    back, v = st.handed_back, scene.vehicle
    if (
        back is not None
        and scene.t_s <= back.until_s
        and v.mode == back.mode
        and (v.rebooted_s is None or v.rebooted_s < back.t_s)
    ):
        return back.course_m_s
    return scene.own.velocity_m_s.copy()


def _handed_back_course(k: _Tick) -> dict:
    """On a hand-back to the mission: the course handed back to, and until when the vehicle may
    still be going back onto it. A rough bound: its change of velocity at the escape's
    acceleration, then its response time (the autopilot's own mission acceleration may be
    lower, and a fixed-wing turns faster than it changes speed)."""
    st, scene, cfg = k.st, k.scene, k.cfg
    mode = st.restore_mode
    if scene.ownship is None or not mode or mode != scene.vehicle.mission_mode:
        return {"handed_back": None}
    course = resume_velocity(scene, st.resume_velocity_m_s, mode)
    change_m_s = float(np.linalg.norm(course - scene.own.velocity_m_s))
    going_s = change_m_s / escape_accel_m_s2(cfg.limits) + cfg.velocity_time_constant_s
    t = scene.t_s
    return {"handed_back": HandedBack(course, mode, t, t + going_s)}


def _update(st: AvoiderState, **changes) -> AvoiderState:
    """``replace`` that returns ``st`` itself when no field changes (most ticks change
    nothing, and a replace costs more than the rest of a quiet tick)."""
    for key, value in changes.items():
        old = getattr(st, key)
        if old is not value and not (isinstance(value, _PLAIN) and old == value):
            return _evolve(st, **changes)
    return st


def _evolve(st: AvoiderState, **changes) -> AvoiderState:
    """``dataclasses.replace`` for the avoider's state, at a fifth of its cost: a copy of the
    fields with ``changes`` written over them (the state has no __post_init__ to run)."""
    if not changes.keys() <= _STATE_FIELDS:
        raise TypeError(f"AvoiderState has no field {sorted(changes.keys() - _STATE_FIELDS)}")
    new = object.__new__(AvoiderState)
    new.__dict__.update(st.__dict__)
    new.__dict__.update(changes)
    return new


_DECISION_FIELDS = frozenset(f.name for f in fields(Decision))


def _decision(**values) -> Decision:
    """A Decision with every field given, built without the frozen dataclass's __init__ (a
    setattr per field: a tenth of a quiet tick). It has no __post_init__ to run."""
    if values.keys() != _DECISION_FIELDS:
        raise TypeError(f"Decision fields differ: {sorted(values.keys() ^ _DECISION_FIELDS)}")
    new = object.__new__(Decision)
    new.__dict__.update(values)
    return new


def _timers(k: _Tick) -> AvoiderState:
    """The threat set and its timers (since when a threat, since when released) after this tick."""
    st, t = k.st, k.scene.t_s
    ids = k.threat_ids
    release = _released_s(k)
    # An alert fading keeps its start: a threat that noise drops for a report or two and
    # then shows again is confirmed from when it first showed, not held off each time.
    fading = (
        st.state is State.ALERT and release is not None and t - release < k.cfg.clear_hysteresis_s
    )
    threat_since = st.threat_since_s if ids or fading else None
    if ids and threat_since is None:
        threat_since = t
    quiet = None if k.threats else (st.quiet_since_s if st.quiet_since_s is not None else t)
    off = _off_command_since(k)
    old = (st.threat_ids, st.threat_since_s, st.release_since_s, st.quiet_since_s)
    if (ids, threat_since, release, quiet) == old and off == st.off_command_since_s:
        return st
    return _evolve(
        st,
        threat_ids=ids,
        threat_since_s=threat_since,
        release_since_s=release,
        quiet_since_s=quiet,
        off_command_since_s=off,
    )


def _off_command_since(k: _Tick) -> float | None:
    """The follow watch: since when the vehicle, avoiding on a turn (not an escape), has flown
    further from the last command than its response explains; None while it follows."""
    st, cfg, own = k.st, k.cfg, k.scene.ownship
    cmd = st.intended_m_s
    if st.state is not State.AVOIDING or cmd is None or own is None or st.plan is None:
        return None
    if st.plan.escape or not math.isfinite(cfg.follow_tolerance_m_s):
        return None
    lag = cfg.limits.max_normal_accel_m_s2 * cfg.velocity_time_constant_s
    if math.dist(own.velocity_m_s.tolist(), cmd.tolist()) <= cfg.follow_tolerance_m_s + lag:
        return None
    return st.off_command_since_s if st.off_command_since_s is not None else k.scene.t_s
