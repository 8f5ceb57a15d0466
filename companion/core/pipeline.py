"""ingest -> world -> avoider, with no I/O: the one path the live daemon and the replay share.

Every time in it is the vehicle's, taken from the messages themselves (the last time_boot_ms
seen), so that the same messages in the same order give the same decisions, live or replayed.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.autopilot import Adapter
from companion.core.avoider import AvoiderState, Decision, step
from companion.core.clock import VehicleClock
from companion.core.ingest import (
    AttitudeFix,
    Heartbeat,
    Ingest,
    OwnshipFix,
    TrafficReport,
    VehicleClockTick,
)
from companion.core.world import World
from companion.service.config import CompanionConfig


class Pipeline:
    def __init__(self, config: CompanionConfig, clock: VehicleClock | None = None) -> None:
        c = config
        self.config = c
        self.avoider_config = c.avoider()
        self.clock = clock if clock is not None else VehicleClock(extrapolate=False)
        self.ingest = Ingest(
            c.connection.target_system, c.traffic.ownship_icao, c.safety.max_track_speed_m_s
        )
        self.world = World(
            c.avoidance.intruder_radius_m,
            c.safety.track_timeout_s,
            c.safety.max_tracks,
            c.safety.max_track_range_m,
            companion_mode_of=self.is_companion_mode,
        )
        self.adapter: Adapter | None = None
        self.state = AvoiderState()
        self.mode = ""
        self.last_heartbeat: Heartbeat | None = None

    def is_companion_mode(self, mode: str) -> bool:
        return self.adapter.is_companion_mode(mode) if self.adapter else False

    @property
    def vehicle_time_s(self) -> float:
        """The last vehicle time seen in a message (s), 0 before any."""
        return self.clock.vehicle_s if self.clock.vehicle_s is not None else 0.0

    def feed(self, msg) -> tuple[list, Decision | None]:
        """One decoded message: its events, and the decision it caused (on a new ownship
        state or a new track), if any."""
        events = self.ingest(msg)
        decide = False
        for ev in events:
            if isinstance(ev, OwnshipFix | AttitudeFix | VehicleClockTick):
                self.clock.update(ev.t_s)
            new_track = isinstance(ev, TrafficReport) and ev.id not in self.world.tracks
            self.world.update(ev, self.vehicle_time_s)
            if isinstance(ev, Heartbeat):
                self._heartbeat(ev)
            # Decide on every ownship state, and at once on a track never seen before (a new
            # intruder should not wait for the next position report).
            decide = (
                decide
                or isinstance(ev, OwnshipFix)
                or (new_track and ev.id in self.world.tracks and self.world.ownship is not None)
            )
        return events, (self.decide(self.vehicle_time_s) if decide else None)

    def _heartbeat(self, hb: Heartbeat) -> None:
        self.last_heartbeat = hb
        if self.adapter is None:
            flavour = self.config.vehicle.flavour
            if flavour == "auto":
                flavour = hb.flavour
            fixed = (
                self.config.vehicle.frame == "fixed_wing" or hb.mav_type == mav.MAV_TYPE_FIXED_WING
            )
            self.adapter = Adapter(flavour, fixed)
        self.mode = hb.mode

    def decide(self, t_s: float) -> Decision:
        """One avoider step on the world predicted to vehicle time ``t_s``."""
        snap = self.world.snapshot(t_s, self.config.safety.heartbeat_timeout_s)
        decision, self.state = step(snap, self.state, self.avoider_config)
        return decision
