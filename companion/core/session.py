"""The companion's side of the conversation with the autopilot: decisions -> messages.

Sans-I/O: ``decided(decision, scene)`` and ``tick(t_s)`` return the MAVLink messages to send
now, all paced in vehicle time (the continuous clock of ``companion.core.clock``), so that every
handshake and every fault can be tested without a socket and a replay reproduces them.

* The take-over: setpoints start at once; the companion's mode (PX4 OFFBOARD, ArduPilot GUIDED)
  is asked for after the flavour's prestream (PX4 enters OFFBOARD only while setpoints flow) and
  again every ``mode_retry_s`` until the vehicle shows it.
* Setpoints: every ``1 / setpoint_rate_hz`` of vehicle time while avoiding or recovering, each
  a new value: a step from the last one toward what the avoider commands, no larger than the
  load factor and the tangential limit allow over that period (``guidance.limits.shape_command``
  about the last setpoint). Whatever the avoider's command does at a phase change (take-over,
  re-plan, recovery, hand-back), the setpoints never imply more than the limits through any
  response. They stop at once on a STOP. Each is noted in ``coverage``
  (``companion.core.coverage``), whose gaps the avoider's failsafe rule measures.
* The hand-back: the restored mode is asked for at once and again every ``mode_retry_s`` while
  the recovery setpoints keep PX4 from failing safe meanwhile.
* STATUSTEXT to the GCS, built from the decision's fields (never parsed back from prose), split
  into MAVLink 2 chunks when longer than 50 characters, at most one per kind every
  ``status_min_interval_s`` (a stop is always said); COLLISION for each threat every
  ``collision_period_s`` while it lasts.
* At connection: the streams the companion needs (SET_MESSAGE_INTERVAL) and the parameters
  that set the autopilot's failsafe (PARAM_REQUEST_READ).
* A fixed-wing keeps its autopilot's own speed and height control (``companion.core.fixed_wing``):
  at the take-over the session holds the altitude and airspeed the vehicle has (within the
  band and the stall margin). PX4 gets the path stream at the setpoint rate. ArduPlane gets
  commands, one per setpoint period at most and only while it shows GUIDED (they are refused
  outside it): CHANGE_HEADING when its course target moves by ``heading_resend_rad`` and at
  least every ``command_refresh_s``, CHANGE_ALTITUDE and CHANGE_SPEED at the take-over and
  every ``command_refresh_s`` (the altitude also when the held altitude moves by a metre).
  CHANGE_HEADING has no timeout, so when the commanding stops with the vehicle still in
  GUIDED, the heading is released (HEADING_TYPE_DEFAULT: ArduPlane circles its GUIDED target)
  and the GCS is told.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core import fixed_wing as fw_math
from companion.core.autopilot import Adapter
from companion.core.avoider import Action, Cause, Decision, Event, State
from companion.core.clock import VehicleClock
from companion.core.coverage import SetpointCoverage
from companion.core.planning import speed_text
from companion.core.scene import Scene, TrackSource
from guidance.aim import Plane
from guidance.frames import ned_to_geodetic, wrap_pi
from guidance.limits import VehicleLimits, shape_command

STATUS_PREFIX = "angleshift: "
STATUSTEXT_CHUNK = 50
"""Characters per STATUSTEXT (MAVLink 2 chains longer texts by ``id`` and ``chunk_seq``)."""


@dataclass(frozen=True)
class SessionSettings:
    setpoint_rate_hz: float = 20.0
    """Setpoints per second of vehicle time while avoiding."""
    mode_retry_s: float = 1.0
    collision_period_s: float = 1.0
    status_text: bool = True
    collision_messages: bool = True
    status_min_interval_s: float = 2.0
    """At most one STATUSTEXT of a kind (alert, plan, hand-back) this often; stops always."""
    plan_text_change_deg: float = 10.0
    """A re-plan is said when its track or way of turning changes, or its heading shift by at
    least this much from the plan last said."""
    position_rate_hz: float = 10.0
    attitude_rate_hz: float = 20.0
    limits: VehicleLimits = field(default_factory=VehicleLimits)
    max_bank_rad: float = math.radians(35.0)
    velocity_time_constant_s: float = 0.3
    min_airspeed_margin_m_s: float = 2.0
    """A fixed-wing's airspeed is held at least this far above ``limits.min_speed_m_s``."""
    altitude_band_m: float = 10.0
    """A fixed-wing's held altitude never leaves this far from the take-over altitude (the
    avoidance's altitude band)."""
    heading_resend_rad: float = math.radians(3.0)
    command_refresh_s: float = 1.0
    """ArduPlane: each standing command (heading, altitude, speed) is sent again this often."""
    airspeed_rate_hz: float = 5.0
    """VFR_HUD (the airspeed) asked of a fixed-wing's autopilot."""


@dataclass
class FixedWingHold:
    """What the session holds of a fixed-wing while it commands it (from the take-over)."""

    takeover_altitude_m: float
    """m AMSL."""
    altitude_m: float
    """The altitude held, m AMSL."""
    airspeed_m_s: float
    decided_s: float = 0.0
    """When the held altitude was last moved (vehicle s)."""
    turn: fw_math.Turn | None = None
    """The turn last asked for."""
    heading_sent: tuple[float, float] | None = None
    """(vehicle s, course target rad) of the last CHANGE_HEADING."""
    altitude_sent: tuple[float, float] | None = None
    speed_sent: tuple[float, float] | None = None


class Session:
    """The handshake and the pacing of everything the companion sends."""

    def __init__(self, settings: SessionSettings, clock: VehicleClock) -> None:
        self.settings = settings
        self.clock = clock
        self.adapter: Adapter | None = None
        self.target_system = 1
        self.vehicle_mode = ""
        self.streaming = False
        self.setpoint: NDArray[np.float64] | None = None
        """What the avoider commands now (NED m/s): where the setpoints are heading."""
        self.sent: NDArray[np.float64] | None = None
        """The last setpoint sent in this stream (NED m/s), None at the start of one."""
        self.pending_mode: str | None = None
        self.last_setpoint_s: float | None = None
        self.sent_at_s: float | None = None
        """The vehicle time a setpoint sent now reaches the autopilot, when it is later than
        the decision's (a backlog read after a stall: the decision is on old data, the
        setpoint goes out now). Set by the pipeline; None: the decision's time."""
        self.coverage = SetpointCoverage()
        """The setpoints sent (and, fed by the pipeline, the positions heard), as gaps."""
        self.setpoints_sent = 0
        self.texts: deque[str] = deque(maxlen=200)
        """The STATUSTEXT sent (whole texts), most recent last."""
        self.notes: list[tuple[str, dict]] = []
        """What is worth a log line (mode requests), until ``take_notes``."""
        self._takeover_s = -math.inf
        self._last_mode_request_s = -math.inf
        self._next_setpoint_s: float | None = None
        self._next_collision_s = -math.inf
        self._last_status: dict[str, float] = {}
        self._said_plan: tuple[str, str, float] | None = None
        """The plan last said (track, turn word, heading shift in deg): a re-plan to much the
        same turn is not said again."""
        self._status_id = 0
        self._scene: Scene | None = None
        self._avoiding = False
        self._threat_ids: tuple[str, ...] = ()
        self.fixed_wing: FixedWingHold | None = None
        """While commanding a fixed-wing: what is held and what was last asked for."""

    # ----- the autopilot ------------------------------------------------------------------
    def connected(self, adapter: Adapter, target_system: int) -> list:
        """The autopilot is known: ask for the streams and the parameters the companion needs."""
        self.adapter = adapter
        self.target_system = target_system
        s = self.settings
        rates = {
            mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: s.position_rate_hz,
            mav.MAVLINK_MSG_ID_ATTITUDE: max(s.attitude_rate_hz, s.setpoint_rate_hz),
            mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
            mav.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
        }
        if adapter.fixed_wing:
            rates[mav.MAVLINK_MSG_ID_VFR_HUD] = s.airspeed_rate_hz  # the airspeed
        out: list = [
            mav.MAVLink_command_long_message(
                target_system,
                mav.MAV_COMP_ID_AUTOPILOT1,
                mav.MAV_CMD_SET_MESSAGE_INTERVAL,
                0,
                msg_id,
                1e6 / hz,
                0,
                0,
                0,
                0,
                0,
            )
            for msg_id, hz in rates.items()
        ]
        out += [
            mav.MAVLink_param_request_read_message(
                target_system, mav.MAV_COMP_ID_AUTOPILOT1, name.encode(), -1
            )
            for name in adapter.params_wanted
        ]
        return out

    def mode_seen(self, mode: str) -> None:
        """The vehicle's mode, from its heartbeat."""
        self.vehicle_mode = mode
        if self.pending_mode == mode:
            self.pending_mode = None

    # ----- decisions ----------------------------------------------------------------------
    def decided(self, d: Decision, scene: Scene) -> list:
        """What to send on decision ``d`` (taken on ``scene``)."""
        t = d.t_s
        out: list = []
        said: list = []  # a take-over's text goes after its first setpoint: that is the urgent one
        self._scene = scene
        self._avoiding = d.state is State.AVOIDING
        self._threat_ids = tuple(
            i for i in (d.threat_id,) if i is not None and d.state in (State.ALERT, State.AVOIDING)
        )
        a = d.action
        if a is Action.ANNOUNCE and d.threat is not None:
            cpa = f": CPA {d.threat.cpa_distance_m:.0f} m in {d.threat.cpa_time_s:.0f} s"
            out += self._status(t, "alert", mav.MAV_SEVERITY_WARNING, f"ALERT {d.threat.id}{cpa}")
        elif a is Action.TAKE_OVER:
            self.fixed_wing = self._hold(scene, t)
            self._takeover_s = t
            self._last_mode_request_s = -math.inf
            self.pending_mode = self.adapter.companion_mode if self.adapter else None
            if self.pending_mode == self.vehicle_mode:
                self.pending_mode = None  # still ours (suspended in GUIDED, say)
            if not self.streaming:
                self._next_setpoint_s = None  # a new stream: its first setpoint goes at once
            self.streaming = True
            word = "resuming" if d.previous is State.SUSPENDED else "avoiding"
            said = self._status(t, "plan", mav.MAV_SEVERITY_WARNING, self._plan_text(d, word))
            self._said_plan = self._plan_key(d)
        elif a is Action.REPLAN and self._plan_changed(d):
            out += self._status(t, "plan", mav.MAV_SEVERITY_WARNING, self._plan_text(d, "replan"))
            self._said_plan = self._plan_key(d)
        elif a is Action.HAND_BACK:
            self.pending_mode = d.restore_mode
            self._last_mode_request_s = -math.inf
            out += self._request_mode(t)
        elif a is Action.STOP:
            out += self._end_turn(t)
            self._stop()
            out += self._status(t, "stop", mav.MAV_SEVERITY_CRITICAL, stop_text(d), force=True)
        elif d.event in (Event.AUTOPILOT_FAILSAFE, Event.AUTOPILOT_REBOOTED):
            # Seen while already stopped: say why the vehicle is now in the autopilot's mode.
            out += self._status(t, "stop", mav.MAV_SEVERITY_WARNING, stop_text(d), force=True)
        elif a is Action.RELEASE:
            if d.event is Event.HANDED_BACK:
                out += self._status(
                    t, "handback", mav.MAV_SEVERITY_INFO, f"handed back to {d.vehicle_mode}"
                )
            self._stop()
        elif a is Action.RELINQUISH:
            out += self._end_turn(t)
            self._stop()
            if d.restore_mode and self.adapter and self.adapter.is_companion_mode(d.vehicle_mode):
                self.pending_mode = d.restore_mode
                self._last_mode_request_s = -math.inf
                text = f"stopping: handing back to {d.restore_mode}"
                out += self._status(t, "stop", mav.MAV_SEVERITY_WARNING, text, force=True)
                out += self._request_mode(t)
        elif a is Action.FALL_BACK:
            out += self._end_turn(t)
            self._stop()
            self.pending_mode = d.restore_mode
            self._last_mode_request_s = -math.inf
            out += self._status(t, "stop", mav.MAV_SEVERITY_CRITICAL, stop_text(d), force=True)
            out += self._request_mode(t)
        if d.velocity_cmd_m_s is not None and d.state in (State.AVOIDING, State.RECOVERING):
            self.setpoint = d.velocity_cmd_m_s
            self._hold_altitude(d, t)
            if a is Action.TAKE_OVER:
                out += self._stream(t)  # at once if the stream starts now, else when due
        elif d.state not in (State.AVOIDING, State.RECOVERING):
            self.streaming = False
            self.setpoint = None
            self.sent = None
        return out + said

    def _stop(self) -> None:
        self.streaming = False
        self.setpoint = None
        self.sent = None
        self.pending_mode = None
        self._next_setpoint_s = None
        self.fixed_wing = None

    # ----- fixed-wings --------------------------------------------------------------------
    def _hold(self, scene: Scene, t_s: float) -> FixedWingHold | None:
        """What a fixed-wing taken now is to hold: its altitude, and its airspeed within the
        band above the stall margin (and the autopilot's own band, where read)."""
        own = scene.ownship
        if self.adapter is None or not self.adapter.fixed_wing or own is None:
            return None
        if scene.origin is None:
            return None
        altitude = scene.origin[2] - float(own.position_m[2])
        speed = own.airspeed_m_s
        if speed is None:
            speed = float(np.linalg.norm(own.velocity_m_s))
        ap = self.adapter
        band = (ap.param("AIRSPEED_MIN"), ap.param("AIRSPEED_MAX"))
        s = self.settings
        airspeed = fw_math.airspeed_target_m_s(speed, s.limits, s.min_airspeed_margin_m_s, band)
        return FixedWingHold(altitude, altitude, airspeed, decided_s=t_s)

    def _hold_altitude(self, d: Decision, t_s: float) -> None:
        """A vertical plan moves the held altitude at its climb rate until its aim point is
        reached; the rest of the time it stays where the take-over found it."""
        fw = self.fixed_wing
        if fw is None:
            return
        plan = d.plan
        climb = 0.0
        vertical = plan is not None and plan.aim.basis.plane is Plane.VERTICAL
        if plan is not None and vertical and plan.reached_s is None and d.state is State.AVOIDING:
            climb = -float(plan.aim.own_velocity_after_m_s[2])
        s = self.settings
        fw.altitude_m = fw_math.altitude_step_m(
            fw.altitude_m,
            fw.takeover_altitude_m,
            climb,
            t_s - fw.decided_s,
            s.limits,
            s.altitude_band_m,
        )
        fw.decided_s = t_s

    def _end_turn(self, t_s: float) -> list:
        """ArduPlane, still in GUIDED with a heading of ours standing: release it (it has no
        timeout) and say so."""
        fw, ap = self.fixed_wing, self.adapter
        if fw is None or ap is None or fw.heading_sent is None or not ap.commands_turns:
            return []
        if not ap.is_companion_mode(self.vehicle_mode):
            return []  # a mode change has cleared it already
        fw.heading_sent = None
        self.notes.append(("heading_released", {"t": round(t_s, 3), "mode": self.vehicle_mode}))
        text = "heading released: GUIDED circles its target"
        out = [ap.release_heading(self.target_system)]
        return out + self._status(t_s, "release", mav.MAV_SEVERITY_WARNING, text, force=True)

    def _fixed_wing_message(self, t_s: float):
        """The fixed-wing's message due now, if any: PX4's path setpoint, or the one ArduPlane
        command most due."""
        fw, ap, scene = self.fixed_wing, self.adapter, self._scene
        if fw is None or ap is None or scene is None or scene.ownship is None:
            return None
        if self.setpoint is None:
            return None
        s = self.settings
        own = scene.ownship
        bank = s.max_bank_rad
        if (roll_limit := ap.param("ROLL_LIMIT_DEG")) is not None and roll_limit > 0:
            bank = min(bank, math.radians(roll_limit))  # ArduPlane's own clamp, if lower
        turn = fw_math.turn_of(
            self.setpoint, own.velocity_m_s, s.velocity_time_constant_s, s.limits, bank
        )
        fw.turn = turn
        if not ap.commands_turns:
            return self._path(t_s, turn, scene)
        if not ap.is_companion_mode(self.vehicle_mode):
            return None  # refused outside GUIDED: wait until the vehicle shows it
        target = fw_math.heading_target_rad(turn, ap.param("GUIDED_P") or fw_math.GUIDED_P_DEFAULT)
        sent = fw.heading_sent
        if (
            sent is None
            or abs(float(wrap_pi(target - sent[1]))) > s.heading_resend_rad
            or t_s - sent[0] >= s.command_refresh_s
        ):
            fw.heading_sent = (t_s, target)
            return ap.change_heading(self.target_system, target, turn.lateral_limit_m_s2)
        alt = fw.altitude_sent
        if alt is None or abs(fw.altitude_m - alt[1]) > 1.0 or t_s - alt[0] >= s.command_refresh_s:
            fw.altitude_sent = (t_s, fw.altitude_m)
            rate = min(s.limits.max_climb_rate_m_s, s.limits.max_descent_rate_m_s)
            return ap.change_altitude(self.target_system, fw.altitude_m, rate)
        spd = fw.speed_sent
        if spd is None or t_s - spd[0] >= s.command_refresh_s:
            fw.speed_sent = (t_s, fw.airspeed_m_s)
            return ap.change_speed(
                self.target_system, fw.airspeed_m_s, s.limits.max_tangential_accel_m_s2
            )
        return None

    def _path(self, t_s: float, turn: fw_math.Turn, scene: Scene):
        """PX4: the line through the aircraft along its course at the held altitude, curving
        with the turn (a velocity of the ground speed, so that PX4's |v|^2 / a_n is the turn's
        radius)."""
        fw, ap = self.fixed_wing, self.adapter
        if scene.origin is None or fw is None or ap is None:
            return None
        own = scene.own
        lat, lon, _ = ned_to_geodetic(own.position_m, scene.origin)
        c, s_ = math.cos(turn.course_rad), math.sin(turn.course_rad)
        speed = max(turn.ground_speed_m_s, 1.0)
        accel = None
        if abs(turn.lateral_accel_m_s2) > 0.05:
            accel = (-s_ * turn.lateral_accel_m_s2, c * turn.lateral_accel_m_s2)
        return ap.path_setpoint(
            self.target_system,
            self.clock.boot_ms(t_s),
            float(lat),
            float(lon),
            fw.altitude_m,
            (speed * c, speed * s_),
            accel,
        )

    @staticmethod
    def _plan_key(d: Decision) -> tuple[str, str, float] | None:
        plan = d.plan
        if plan is None:
            return None
        return (plan.track_id, plan.turn_word, math.degrees(plan.heading_shift_rad))

    def _plan_changed(self, d: Decision) -> bool:
        """Whether a re-plan is worth saying: another track, another way of turning, or a
        heading shift more than ``plan_text_change_deg`` away from the one last said."""
        new, old = self._plan_key(d), self._said_plan
        if new is None or old is None or new[:2] != old[:2]:
            return True
        return abs(new[2] - old[2]) >= self.settings.plan_text_change_deg

    @staticmethod
    def _plan_text(d: Decision, word: str) -> str:
        plan = d.plan
        if plan is None:
            return f"{word}: {d.reason}"
        if plan.escape:
            return f"{word} {plan.track_id}: escaping"
        if plan.aim.speed_change:
            return f"{word} {plan.track_id}: {speed_text(plan)}"
        deg = abs(math.degrees(plan.heading_shift_rad))
        return f"{word} {plan.track_id}: {plan.turn_word} {deg:.0f} deg"

    def take_notes(self) -> list[tuple[str, dict]]:
        """The notes since the last call."""
        notes, self.notes = self.notes, []
        return notes

    # ----- time passing -------------------------------------------------------------------
    def tick(self, t_s: float) -> list:
        """What is due at vehicle time ``t_s``: setpoints, mode requests, COLLISION."""
        out = self._collision(t_s)
        if self.pending_mode is not None:
            prestream = self.adapter.prestream_s if self.adapter else 0.0
            handing_back = not self._avoiding
            if handing_back or t_s - self._takeover_s >= prestream:
                out += self._request_mode(t_s)
        if self.streaming:
            out += self._stream(t_s)
        else:
            self._next_setpoint_s = None
        return out

    def _request_mode(self, t_s: float) -> list:
        if self.pending_mode is None or self.adapter is None:
            return []
        if self.vehicle_mode == self.pending_mode:
            self.pending_mode = None
            return []
        if t_s - self._last_mode_request_s < self.settings.mode_retry_s:
            return []
        msg = self.adapter.set_mode(self.target_system, self.pending_mode)
        if msg is None:
            self.pending_mode = None
            return []
        self._last_mode_request_s = t_s
        self.notes.append(("mode_request", {"t": round(t_s, 3), "mode": self.pending_mode}))
        return [msg]

    def _stream(self, t_s: float) -> list:
        """The setpoint, if one is due (the stream is paced in vehicle time)."""
        period = 1.0 / self.settings.setpoint_rate_hz
        due = self._next_setpoint_s
        if due is not None and t_s < due - 1e-6:
            return []
        msg = self._setpoint_message(t_s)
        nxt = (t_s if due is None else due) + period
        self._next_setpoint_s = nxt if nxt > t_s else t_s + period
        if msg is None:
            return []
        self.last_setpoint_s = t_s
        self.coverage.sent(t_s if self.sent_at_s is None else max(t_s, self.sent_at_s))
        self.setpoints_sent += 1
        return [msg]

    def _next_setpoint(self, t_s: float) -> NDArray[np.float64] | None:
        """The setpoint to send at ``t_s``: the first of a stream is the avoider's command
        (shaped about the vehicle's velocity); each next one steps toward it within the limits
        over the time since the last."""
        if self.setpoint is None:
            return None
        if self.sent is None or self.last_setpoint_s is None:
            return self.setpoint
        dt = max(t_s - self.last_setpoint_s, 1e-3)
        return shape_command(self.setpoint, self.sent, self.settings.limits, dt)

    def _setpoint_message(self, t_s: float):
        if self.adapter is None:
            return None
        if self.adapter.fixed_wing:
            if self.setpoint is None:
                return None
            # The turn is derived from the avoider's command itself: the fixed-wing interface
            # bounds it (bank, load factor) on its own.
            return self._fixed_wing_message(t_s)
        setpoint = self._next_setpoint(t_s)
        if setpoint is None:
            return None
        self.sent = setpoint
        return self.adapter.setpoint(self.target_system, self.clock.boot_ms(t_s), setpoint)

    def _collision(self, t_s: float) -> list:
        s = self.settings
        scene = self._scene
        if not s.collision_messages or not self._threat_ids or scene is None:
            return []
        if scene.ownship is None or t_s < self._next_collision_s:
            return []
        self._next_collision_s = t_s + s.collision_period_s
        out = []
        for tid in self._threat_ids:
            row = scene.index(tid)
            if row is None:
                continue
            rel = scene.rel_position_m[row]
            relv = scene.ownship.velocity_m_s - scene.velocity_m_s[row]
            v2 = float(relv @ relv)
            tca = max(float(rel @ relv) / v2, 0.0) if v2 > 1e-9 else 0.0
            miss = rel - relv * tca
            src = (
                mav.MAV_COLLISION_SRC_ADSB
                if scene.sources[row] is TrackSource.ADSB
                else mav.MAV_COLLISION_SRC_MAVLINK_GPS_GLOBAL_INT
            )
            level, action = (
                (mav.MAV_COLLISION_THREAT_LEVEL_HIGH, mav.MAV_COLLISION_ACTION_MOVE_HORIZONTALLY)
                if self._avoiding
                else (mav.MAV_COLLISION_THREAT_LEVEL_LOW, mav.MAV_COLLISION_ACTION_REPORT)
            )
            out.append(
                mav.MAVLink_collision_message(
                    src,
                    scene.numbers[row],
                    action,
                    level,
                    tca,
                    float(abs(miss[2])),
                    float(math.hypot(miss[0], miss[1])),
                )
            )
        return out

    # ----- status text --------------------------------------------------------------------
    def _status(self, t_s: float, kind: str, severity: int, text: str, force: bool = False) -> list:
        if not force and t_s - self._last_status.get(kind, -math.inf) < (
            self.settings.status_min_interval_s
        ):
            return []
        self._last_status[kind] = t_s
        whole = STATUS_PREFIX + text
        self.texts.append(whole)
        if not self.settings.status_text:
            return []
        return statustext_chunks(severity, whole, self._next_status_id())

    def _next_status_id(self) -> int:
        self._status_id = self._status_id % 0xFFFF + 1
        return self._status_id


def statustext_chunks(severity: int, text: str, status_id: int) -> list:
    """STATUSTEXT messages carrying ``text``: one if it fits in 50 characters (id 0), else
    MAVLink 2 chunks sharing ``status_id`` (1..65535), the last one shorter than 50 (an empty
    one follows a text that fills its last chunk exactly, so that the end is known)."""
    data = text.encode("utf-8", "replace")
    if len(data) <= STATUSTEXT_CHUNK:
        return [mav.MAVLink_statustext_message(severity, data, 0, 0)]
    parts = [data[i : i + STATUSTEXT_CHUNK] for i in range(0, len(data), STATUSTEXT_CHUNK)]
    if len(parts[-1]) == STATUSTEXT_CHUNK:
        parts.append(b"")
    return [
        mav.MAVLink_statustext_message(severity, part, status_id, seq)
        for seq, part in enumerate(parts[:256])
    ]


def stop_text(d: Decision) -> str:
    """The GCS's line for a decision that stops the commanding, from its fields."""
    if d.event is Event.AIRFRAME_LIMIT and d.violation is not None:
        return f"stopped: {d.violation.text()}: {d.restore_mode or 'autopilot'} takes over"
    if d.event is Event.OVERRIDE:
        return f"yielding: {d.vehicle_mode} chosen by a pilot or GCS"
    if d.event is Event.AUTOPILOT_REBOOTED:
        return f"stopped: autopilot restarted, vehicle in {d.vehicle_mode}: will resume"
    if d.event is Event.AUTOPILOT_FAILSAFE:
        gap = d.setpoint_gap_s if d.setpoint_gap_s is not None else math.nan
        return f"stopped: autopilot failsafe to {d.vehicle_mode} ({gap:.1f} s gap): will resume"
    if d.event is Event.TAKEOVER_FAILED:
        return f"stopped: take-over refused, vehicle in {d.vehicle_mode}: will retry"
    if d.event is Event.INTERNAL_ERROR:
        return "stopped: internal error: will retry"
    if d.cause is Cause.HEARTBEAT_LOST:
        return "stopped: heartbeat lost: will resume"
    if d.cause is Cause.STATE_TIMEOUT and d.state_age_s is not None:
        return f"stopped: position {d.state_age_s:.1f} s old: will resume"
    return "stopped: no position: will resume"
