"""Messages in, messages out, with no I/O: ingest -> world -> avoider -> session.

The one path the live daemon and the replay share. ``feed(msg)`` takes one decoded message
and returns what it caused (decisions, messages to send, notices for the log); ``tick(t_s)``
lets vehicle time pass (the daemon's clock between messages) so that stale data is noticed and
setpoints stay paced. Every time here is the continuous vehicle time of
``companion.core.clock``, moved only by the ownship position stream, so the same messages in
the same order give the same decisions, live or replayed.

Under overload ``order_batch`` puts the autopilot's own messages before the traffic and sheds
traffic beyond a budget (older reports of the same track first, then the farthest and the
opening tracks), so that the ownship state never goes stale behind an ADS-B flood. (The daemon
also bounds the time a read spends on traffic, which the core, reading no clock, cannot.)
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.airframe_guard import GuardSettings, GuardState, Sample, observe
from companion.core.autopilot import Adapter
from companion.core.autopilot_limits import autopilot_caps, tighter
from companion.core.avoider import AvoiderState, Decision, Event, State, inject, step
from companion.core.clock import ClockSettings, VehicleClock, Verdict
from companion.core.ingest import READS as INGEST_READS
from companion.core.ingest import (
    AttitudeFix,
    AutopilotLocked,
    ForeignAutopilot,
    Heartbeat,
    Ingest,
    IngestSettings,
    OwnshipFix,
    PositionStamp,
    TrafficReport,
)
from companion.core.mission import READS as MISSION_READS
from companion.core.mission import MissionReader
from companion.core.scene import Scene, TrackSource
from companion.core.session import Session, SessionSettings
from companion.core.settings import AvoiderConfig
from companion.core.sources import (
    ObstaclePoint,
    ObstacleScan,
    remote_id_track_id,
    utm_track_id,
)
from companion.core.world import OwnTransponder, World, WorldSettings
from guidance.cone import closest_approach
from guidance.track_filter import approach_widening_m, position_sigma_m, widening_m

log = logging.getLogger("angleshift.pipeline")


@dataclass(frozen=True)
class VehicleSettings:
    frame: str = "multirotor"
    """multirotor or fixed_wing (a fixed-wing heartbeat makes it fixed_wing either way)."""
    flavour: str = "auto"
    """auto (from the heartbeat), px4 or ardupilot."""


@dataclass(frozen=True)
class CoreConfig:
    """Everything the core runs with."""

    avoider: AvoiderConfig = field(default_factory=AvoiderConfig)
    world: WorldSettings = field(default_factory=WorldSettings)
    ingest: IngestSettings = field(default_factory=IngestSettings)
    session: SessionSettings = field(default_factory=SessionSettings)
    clock: ClockSettings = field(default_factory=ClockSettings)
    vehicle: VehicleSettings = field(default_factory=VehicleSettings)
    traffic_budget: int = 200
    """Traffic messages handled per batch under overload; the rest are shed."""
    guard: GuardSettings | None = None
    """The airframe guard's limits for a fixed-wing; None: the session's limits and bank
    limit with the guard's own defaults."""


@dataclass(frozen=True)
class Notice:
    """Something worth one log line: a name and its fields."""

    name: str
    level: int
    fields: dict


@dataclass
class Output:
    """What one input caused."""

    decisions: list[Decision] = field(default_factory=list)
    messages: list = field(default_factory=list)
    notices: list[Notice] = field(default_factory=list)

    def extend(self, other: Output) -> None:
        self.decisions += other.decisions
        self.messages += other.messages
        self.notices += other.notices


TRAFFIC = ("ADSB_VEHICLE", "OPEN_DRONE_ID_LOCATION", "UTM_GLOBAL_POSITION")

READS = INGEST_READS | MISSION_READS | {"COMMAND_ACK", "PARAM_VALUE"}
"""Every message type ``Pipeline.feed`` can act on; a message of any other type changes
nothing, so a replay may leave it undecoded."""


class Pipeline:
    """The core, fed messages and time."""

    def __init__(self, config: CoreConfig = CoreConfig()) -> None:
        self.config = config
        self.configured_limits = config.avoider.limits
        """The limits of the configuration; the avoider plans with the tighter of these and
        the autopilot's own (``companion.core.autopilot_limits``)."""
        self.clock = VehicleClock(config.clock)
        self.ingest = Ingest(config.ingest)
        self.world = World(
            config.world,
            companion_mode_of=self.is_companion_mode,
            flavour_of=lambda: self.adapter.flavour if self.adapter else None,
        )
        self.session = Session(config.session, self.clock)
        self.mission = MissionReader()
        self.adapter: Adapter | None = None
        self.state = AvoiderState()
        self.mode = ""
        self.last_heartbeat: Heartbeat | None = None
        self.last_decision_s = -math.inf
        self.shed = 0
        self.dropped_stamps = 0
        self._obstacle_decided_s: float | None = None
        self.stopped = False
        """Set by ``shutdown``: messages are still read (the mode, for the hand-back), nothing
        is decided any more."""
        s = config.session
        self.guard_settings = config.guard or GuardSettings(
            min_airspeed_m_s=s.limits.min_speed_m_s,
            max_airspeed_m_s=s.limits.max_speed_m_s,
            max_bank_rad=s.max_bank_rad,
        )
        self.guard = GuardState()

    def is_companion_mode(self, mode: str) -> bool:
        return self.adapter.is_companion_mode(mode) if self.adapter else False

    @property
    def vehicle_time_s(self) -> float:
        """The continuous vehicle time of the last accepted position (s), 0 before any."""
        return self.clock.now()

    # ----- input --------------------------------------------------------------------------
    def order_batch(self, msgs: Sequence) -> tuple[list, int]:
        """The messages of one read in the order to handle them, and how many were shed.

        Within the budget: arrival order. Over it: the autopilot's messages first, then the
        newest report of each track, nearest and closing first, up to the budget."""
        budget = self.config.traffic_budget
        if len(msgs) <= budget:
            return list(msgs), 0
        own, latest = [], {}
        for m in msgs:
            if self.is_traffic(m):
                latest[self._traffic_key(m)] = m
            else:
                own.append(m)
        traffic = sorted(latest.values(), key=self._traffic_priority)
        kept = traffic[:budget]
        return own + kept, len(msgs) - len(own) - len(kept)

    def is_traffic(self, m) -> bool:
        """Whether ``m`` reports another aircraft (what is shed under overload)."""
        name = m.get_type()
        if name in TRAFFIC:
            return True
        return (
            name == "GLOBAL_POSITION_INT"
            and self.ingest.locked
            and m.get_srcSystem() != self.ingest.autopilot_system
        )

    @staticmethod
    def _traffic_key(m) -> tuple:
        name = m.get_type()
        if name == "ADSB_VEHICLE":
            return ("adsb", m.ICAO_address)
        if name == "OPEN_DRONE_ID_LOCATION":
            return ("id", remote_id_track_id(m))
        if name == "UTM_GLOBAL_POSITION":
            # Without a uas_id ingest refuses it; keyed by its system meanwhile, not all under ''.
            return ("id", utm_track_id(m) or f"MAV{m.get_srcSystem()}")
        return ("mav", m.get_srcSystem())

    def is_threat_report(self, m) -> bool:
        """Whether traffic message ``m`` reports a track the avoider holds as a threat (never
        shed)."""
        tid = self._traffic_id(m)
        plan = self.state.plan
        return tid in self.state.threat_ids or (plan is not None and tid == plan.track_id)

    def _traffic_id(self, m) -> str:
        key = self._traffic_key(m)
        if key[0] == "adsb":
            return f"{key[1]:06X}"
        return key[1] if key[0] == "id" else f"MAV{key[1]}"

    def _traffic_priority(self, m) -> tuple:
        tid = self._traffic_id(m)
        if tid in self.state.threat_ids:
            return (0, 0.0)
        entry = self.world.tracks.get(tid)
        own = self.world.ownship
        if entry is None or own is None:
            return (1, 0.0)  # a new track may be a new threat: keep it
        rel = entry.position_m - own.position_m
        opening = float(rel @ (own.velocity_m_s - entry.velocity_m_s)) < 0.0
        return (2 + int(opening), float(rel @ rel))

    def feed(self, msg, wall_s: float | None = None) -> Output:
        """One decoded message (received at ``wall_s``, if known): what it caused."""
        out = Output()
        events = self.ingest(msg)
        decide = False
        for ev in events:
            if isinstance(ev, OwnshipFix | PositionStamp):
                verdict = self.clock.observe(ev.t_s, wall_s)
                if verdict in (Verdict.LATE, Verdict.OUTLIER, Verdict.RESTARTING):
                    self.dropped_stamps += 1
                    if verdict is Verdict.OUTLIER:
                        out.notices.append(
                            Notice(
                                "clock_outlier",
                                logging.WARNING,
                                {"time_boot_s": ev.t_s, "outliers": self.clock.outliers},
                            )
                        )
                    continue
                now_s = self.clock.t_s
                assert now_s is not None  # an accepted position has set the vehicle clock
                if verdict is Verdict.REBOOT:
                    out.notices.append(
                        Notice(
                            "autopilot_rebooted",
                            logging.WARNING,
                            {"t": round(now_s, 3), "reboots": self.clock.reboots},
                        )
                    )
                    if self.adapter is not None:
                        out.messages += self.session.connected(
                            self.adapter, self.ingest.autopilot_system or 1
                        )
                        out.messages += self.mission.start(self.clock.now(), self._autopilot())
                self.session.coverage.heard(now_s)
                if isinstance(ev, PositionStamp):
                    continue
                self.world.update(ev, now_s)
                decide = True
                continue
            if isinstance(ev, AttitudeFix) and self.clock.map(ev.t_s) is None:
                self.dropped_stamps += 1
                continue
            if isinstance(ev, AutopilotLocked):
                out.notices.append(
                    Notice("autopilot_locked", logging.INFO, {"system": ev.system_id})
                )
                continue
            if isinstance(ev, ForeignAutopilot):
                out.notices.append(
                    Notice(
                        "foreign_autopilot",
                        logging.WARNING,
                        {"system": ev.system_id, "component": ev.component_id, "ignored": True},
                    )
                )
                continue
            if isinstance(ev, Heartbeat):
                out.extend(self._heartbeat(ev))
            new_track = isinstance(ev, TrafficReport) and ev.id not in self.world.tracks
            created = self.world.obstacles.created
            notice = self.world.update(ev, self._event_time(ev))
            if isinstance(notice, OwnTransponder):
                out.notices.append(self._own_notice(notice))
            if (
                self.world.obstacles.created > created
                and self.world.ownship is not None
                and self.clock.now() != self._obstacle_decided_s
            ):
                # A new obstacle, like a new track, does not wait for the next position; once
                # per position at most, so that a burst of a sensor's points is one decision.
                self._obstacle_decided_s = self.clock.now()
                decide = True
            # Decide at once on a track never seen before that may threaten: a new intruder
            # should not wait for the next position report.
            if new_track and self._may_threaten(ev.id):
                decide = True
        # Only the autopilot's own acknowledgements and parameters count: anyone on the link
        # can send a PARAM_VALUE named COM_OF_LOSS_T.
        ours = self.ingest.from_autopilot(msg)
        if ours and self._is_mode_refusal(msg):
            out.notices.append(
                Notice(
                    "mode_refused",
                    logging.WARNING,
                    {"mode": self.session.pending_mode, "result": msg.result},
                )
            )
        if ours and msg.get_type().startswith("MISSION_"):
            out.messages += self.mission.handle(msg, self.clock.now())
        if ours and msg.get_type() == "PARAM_VALUE" and self.adapter is not None:
            out.notices += self._param(msg)
        if decide and not self.stopped:
            # Decided at the message's time, sent now: the coverage counts the setpoint when
            # it goes out (from the wall clock), which a backlog puts later than the message.
            self.session.sent_at_s = None if wall_s is None else self.clock.now(wall_s)
            out.extend(self.decide(self.clock.now()))
            self.session.sent_at_s = None
        return self._with_session_notes(out)

    def _event_time(self, ev) -> float:
        """The vehicle time an event belongs to: an attitude's or a scan's own stamp when it
        maps onto the clock (a scan no later than now), else now."""
        now = self.clock.now()
        t = None
        if isinstance(ev, AttitudeFix):
            t = self.clock.map(ev.t_s)
        elif isinstance(ev, ObstacleScan | ObstaclePoint) and ev.t_boot_s is not None:
            t = self.clock.map(ev.t_boot_s)
        return now if t is None else min(t, now)

    @staticmethod
    def _own_notice(notice: OwnTransponder) -> Notice:
        if notice.source is TrackSource.REMOTE_ID:
            fix = f"set traffic.ownship_remote_id: {notice.id}"
        else:
            fix = f"set traffic.ownship_icao: 0x{notice.number:06X}"
        return Notice("own_transponder", logging.WARNING, {"track": notice.id, "fix": fix})

    def _with_session_notes(self, out: Output) -> Output:
        out.notices += [Notice(n, logging.INFO, f) for n, f in self.session.take_notes()]
        return out

    def _heartbeat(self, hb: Heartbeat) -> Output:
        out = Output()
        self.last_heartbeat = hb
        if hb.booting:
            self.clock.note_booting()
        if self.adapter is None:
            flavour = self.config.vehicle.flavour
            if flavour == "auto":
                flavour = hb.flavour
            fixed = (
                self.config.vehicle.frame == "fixed_wing" or hb.mav_type == mav.MAV_TYPE_FIXED_WING
            )
            self.adapter = Adapter(flavour, fixed)
            if fixed and self.config.avoider.allow_speed_change:
                # A fixed-wing's autopilot keeps its airspeed: it avoids by turning only.
                self.config = replace(
                    self.config, avoider=replace(self.config.avoider, allow_speed_change=False)
                )
            out.notices.append(
                Notice(
                    "autopilot",
                    logging.INFO,
                    {
                        "system": hb.system_id,
                        "flavour": flavour,
                        "frame": "fixed_wing" if fixed else "multirotor",
                        "mode": hb.mode,
                        "armed": hb.armed,
                    },
                )
            )
            out.messages += self.session.connected(self.adapter, hb.system_id)
            self.mission = MissionReader(skip_home=flavour == "ardupilot")
            out.messages += self.mission.start(self.clock.now(), self._autopilot())
        if hb.mode != self.mode:
            if self.mode:
                out.notices.append(
                    Notice(
                        "vehicle_mode",
                        logging.INFO,
                        {"t": round(self.clock.now(), 3), "mode": hb.mode, "was": self.mode},
                    )
                )
            self.mode = hb.mode
        self.session.mode_seen(hb.mode)
        return out

    def _param(self, msg) -> list[Notice]:
        """A parameter the companion asked for; the limits it plans with follow the
        autopilot's own when they are tighter."""
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        name = name.split("\x00", 1)[0]
        ap = self.adapter
        if ap is None or name not in ap.params_wanted or not math.isfinite(msg.param_value):
            return []
        ap.params[name] = ap.decode_param(msg.param_value, msg.param_type)
        caps = autopilot_caps(ap.flavour, ap.fixed_wing, ap.params)
        limits = tighter(self.configured_limits, caps)
        if limits == self.config.avoider.limits:
            return []
        self.config = replace(
            self.config,
            avoider=replace(self.config.avoider, limits=limits),
            session=replace(self.config.session, limits=limits),
        )
        self.session.settings = self.config.session
        lowered = {
            k: round(getattr(limits, k), 3)
            for k in caps
            if getattr(limits, k) < getattr(self.configured_limits, k)
        }
        return [Notice("autopilot_limits", logging.INFO, {**lowered, "from": name})]

    @staticmethod
    def _is_mode_refusal(msg) -> bool:
        return (
            msg.get_type() == "COMMAND_ACK"
            and msg.command == mav.MAV_CMD_DO_SET_MODE
            and msg.result not in (mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_IN_PROGRESS)
        )

    # ----- deciding -----------------------------------------------------------------------
    def _autopilot(self) -> tuple[int, int]:
        return (self.ingest.autopilot_system or 1, self.ingest.autopilot_component)

    def _mission(self) -> dict:
        """What the scene says of the mission: its mode, the course to its next item, its
        speed and that item's height above home."""
        if self.adapter is None:
            return {}
        out: dict = {
            "mission_mode": self.adapter.mission_mode,
            "mission_speed_m_s": self.adapter.mission_speed_m_s,
        }
        w = self.world
        if w.ownship is not None and w.origin is not None and w.home_alt_m is not None:
            course, height = self.mission.next_leg(w.ownship.position_m, w.origin, w.home_alt_m)
            out.update(mission_course=course, mission_height_m=height)
        return out

    def _may_threaten(self, track_id: str) -> bool:
        """Whether a track just seen for the first time could change this instant's decision:
        its closest approach, on the present velocity or on any the companion may be flying or
        handing back to (the last command, the course to resume), falls inside the wider
        release radius within the alert horizon. A harmless newcomer waits for the next
        position's decision (at most a position period): in busy airspace a burst of them,
        each deciding over every track, held the loop for a tenth of a second."""
        entry, own = self.world.tracks.get(track_id), self.world.ownship
        if entry is None or own is None:
            return False
        st = self.state
        velocities = [own.velocity_m_s]
        velocities += [v for v in (st.last_command_m_s, st.resume_velocity_m_s) if v is not None]
        cfg, w = self.config.avoider, self.world.settings
        rel_p = np.broadcast_to(entry.position_m - own.position_m, (len(velocities), 3))
        rel_v = np.array(velocities, dtype=float) - entry.velocity_m_s
        ca = closest_approach(rel_p, rel_v, cfg.alert_horizon_s)
        radius = w.ownship_radius_m + w.intruder_radius_m + cfg.release_radius_extra_m
        sigma = position_sigma_m([entry.estimate], np.zeros(1), w.tracks)
        radius += float(widening_m(sigma, np.zeros(1), w.tracks)[0])
        if not entry.estimate.exact:  # as the scene widens it (World.scene)
            radius += float(
                approach_widening_m(
                    entry.position_m[None],
                    entry.velocity_m_s[None],
                    own.position_m,
                    own.velocity_m_s,
                    w.tracks,
                )[0]
            )
        return bool((ca.distance_m < radius).any())

    def scene(self, t_s: float):
        """The scene at vehicle time ``t_s``, with the gap the vehicle may have had in the
        companion's setpoints since it last showed the companion's mode, and what the companion
        knows of the mission."""
        gap = self.session.coverage.longest_gap_s(t_s, self.world.companion_mode_t_s)
        failsafe = self.adapter.failsafe_gap_s if self.adapter else None
        return self.world.scene(
            t_s, gap, failsafe, mission=self._mission(), rebooted_s=self.clock.rebooted_s
        )

    def decide(self, t_s: float) -> Output:
        """One avoider step at vehicle time ``t_s``, and what the session sends on it."""
        scene = self._guarded(self.scene(t_s))
        try:
            decision, self.state = step(scene, self.state, self.config.avoider)
        except Exception:  # a bug must stop the commanding, not the service
            log.exception("decision failed at t=%.3f: stopping the commanding", t_s)
            decision, self.state = inject(
                Event.INTERNAL_ERROR,
                scene,
                self.state,
                self.config.avoider,
                "internal error in the decision step: stopped commanding",
            )
        self.last_decision_s = t_s
        out = Output([decision], self.session.decided(decision, scene))
        if decision.violation is not None:
            v = decision.violation
            out.notices.append(
                Notice(
                    "airframe_limit",
                    logging.WARNING,
                    {
                        "t": round(t_s, 3),
                        "limit": v.limit.value,
                        "value": round(v.value, 3),
                        "bound": round(v.bound, 3),
                        "since": round(v.since_s, 3),
                        "fallback_mode": decision.restore_mode,
                    },
                )
            )
        return self._with_session_notes(out)

    def _guarded(self, scene: Scene) -> Scene:
        """The scene with what the airframe guard saw: a fixed-wing's airspeed, altitude band,
        bank and turn, checked while the companion commands it (``core.airframe_guard``)."""
        fw, own, origin = self.session.fixed_wing, scene.ownship, scene.origin
        commanding = self.state.state in (State.AVOIDING, State.RECOVERING)
        ours = commanding and scene.vehicle.companion_mode
        if fw is None or own is None or origin is None or not ours:
            self.guard = GuardState()
            return scene
        v = own.velocity_m_s
        ground = math.hypot(v[0], v[1])
        airspeed = own.airspeed_m_s
        if airspeed is None:
            airspeed = math.sqrt(float(v @ v))  # no airspeed reported: no wind assumed
        sample = Sample(
            t_s=scene.t_s,
            airspeed_m_s=airspeed,
            altitude_m=origin[2] - float(own.position_m[2]),
            altitude_target_m=fw.altitude_m,
            course_rad=math.atan2(v[1], v[0]) if ground > 1.0 else None,
            roll_rad=own.roll_rad,
            wanted_turn_rate_rad_s=None if fw.turn is None else fw.turn.turn_rate_rad_s,
        )
        verdict, self.guard = observe(self.guard, sample, self.guard_settings)
        if verdict is None:
            return scene
        return replace(scene, vehicle=replace(scene.vehicle, airframe=verdict))

    def tick(self, t_s: float) -> Output:
        """Vehicle time ``t_s`` has come (between messages): notice stale data, pace the
        session."""
        out = Output()
        own = self.world.ownship
        if self.stopped:
            out.messages += self.session.tick(t_s)
            return self._with_session_notes(out)
        if own is not None and t_s - self.last_decision_s >= self._decide_interval_s():
            hb_t = self.world.heartbeat_t_s
            stale = t_s - own.t_s > self.config.avoider.state_timeout_s or (
                hb_t is not None and t_s - hb_t > self.config.world.heartbeat_timeout_s
            )
            # Only a fault is decided between messages: on healthy data every decision is
            # taken on a position, so that a replay of the same messages gives the same ones.
            if stale:
                out.extend(self.decide(t_s))
        out.messages += self.session.tick(t_s)
        out.messages += self.mission.tick(t_s)
        return self._with_session_notes(out)

    def _decide_interval_s(self) -> float:
        return self.config.avoider.state_timeout_s / 4.0

    def shutdown(self, t_s: float) -> Output:
        """The service stops: hand the vehicle back if it is the companion's."""
        self.stopped = True
        scene = self.scene(t_s)
        decision, self.state = inject(
            Event.SHUTDOWN, scene, self.state, self.config.avoider, "service stopping"
        )
        return self._with_session_notes(Output([decision], self.session.decided(decision, scene)))
