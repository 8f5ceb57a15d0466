"""The avoidance daemon: link -> ingest -> world -> avoider -> autopilot -> link, in asyncio.

Tasks (one TaskGroup): the link reader, the vehicle-time ticker (setpoint stream, mode requests,
COLLISION reports, all paced by the vehicle's own clock), the supervisor (which decides even
when the link falls silent, so stale data stops the commanding), and the companion's heartbeat.
A decision is taken on every new ownship state. SIGTERM/SIGINT: hand back, stop, exit.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.avoider import Action, AvoiderState, Decision, State
from companion.core.clock import VehicleClock
from companion.core.pipeline import Pipeline
from companion.service.config import CompanionConfig, load_signing_key
from companion.service.link import Link
from companion.service.logs import log_event
from companion.service.recorder import RotatingTlog
from companion.service.sdnotify import Notifier

log = logging.getLogger("angleshift.daemon")

MODE_RETRY_S = 1.0
COLLISION_PERIOD_S = 1.0


class _Shutdown(Exception):
    pass


def _stop_text(d: Decision) -> str:
    """The STATUSTEXT (50 characters) for a decision that stops the commanding."""
    if d.event.value == "override":
        return f"yielding: mode changed to {d.reason.split()[3]}"
    if d.event.value == "takeover_failed":
        return "stopped commanding: take-over refused"
    if "heartbeat" in d.reason:
        return "stopped commanding: heartbeat lost"
    return "stopped commanding: stale state"


class Daemon:
    """The service. ``run(stop)`` until ``stop`` is set."""

    def __init__(
        self,
        config: CompanionConfig,
        record_decisions: bool = False,
        notifier: Notifier | None = None,
    ) -> None:
        c = config
        self.config = c
        self.clock = VehicleClock()
        self.pipeline = Pipeline(c, self.clock)
        self.link = Link(
            c.connection.url,
            c.connection.system_id,
            c.connection.component_id,
            self._on_message,
            c.connection.reconnect_max_s,
        )
        if c.signing.key_file:
            self.link.enable_signing(
                load_signing_key(c.signing.key_file),
                c.signing.link_id,
                c.signing.require_signed_commands,
            )
        self.recorder: RotatingTlog | None = None
        if c.recording.record_tlog:
            where = c.recording.directory or os.environ.get("LOGS_DIRECTORY", "angleshift-logs")
            self.recorder = RotatingTlog(
                where.split(":")[0], c.recording.max_file_bytes, c.recording.max_files
            )
            self.link.on_frame_in = self.recorder.write
            self.link.on_frame_out = self.recorder.write
        self.notifier = notifier if notifier is not None else Notifier()
        self._tasks: dict[str, asyncio.Task] = {}
        self._next_setpoint_t: float | None = None
        self._last_fix_wall = 0.0
        self.watchdog_pings = 0
        self.decisions: list[Decision] | None = [] if record_decisions else None
        self.message_decisions: list[Decision] | None = [] if record_decisions else None
        """The decisions taken on a message (a new ownship state): what a replay of the same
        messages reproduces. The others are the supervisor's, on a silent link."""
        self.ready = asyncio.Event()
        self.streaming = False
        self.setpoint: np.ndarray | None = None
        self.pending_mode: str | None = None
        self._takeover_t = 0.0
        self._last_mode_request_t = -math.inf
        self._next_collision_t = 0.0
        self.last_decision_wall = 0.0
        self.decisions_made = 0
        self.setpoints_sent = 0
        self.statustexts: list[str] = []

    # The pipeline's parts, as the daemon's.
    @property
    def world(self):
        return self.pipeline.world

    @property
    def ingest(self):
        return self.pipeline.ingest

    @property
    def adapter(self):
        return self.pipeline.adapter

    @property
    def state(self):
        return self.pipeline.state

    @property
    def _mode(self) -> str:
        return self.pipeline.mode

    # ----- inputs -------------------------------------------------------------------------
    def _is_companion_mode(self, mode: str) -> bool:
        return self.pipeline.is_companion_mode(mode)

    def _on_message(self, msg) -> None:
        had_autopilot = self.adapter is not None
        mode_before = self._mode
        began = time.monotonic()
        try:
            _, decision = self.pipeline.feed(msg)
        except Exception:  # never let one message stop the reader
            log.exception("handling %s failed", msg.get_type())
            return
        if not had_autopilot and self.adapter is not None:
            hb = self.pipeline.last_heartbeat
            log_event(
                log,
                "autopilot",
                system=hb.system_id,
                flavour=self.adapter.flavour,
                frame="fixed_wing" if self.adapter.fixed_wing else "multirotor",
                mode=hb.mode,
                armed=hb.armed,
            )
            self._request_streams()
            self.ready.set()
        if self._mode != mode_before:
            log_event(
                log,
                "vehicle_mode",
                t=self.pipeline.vehicle_time_s,
                mode=self._mode,
                was=mode_before,
            )
        if (
            msg.get_type() == "COMMAND_ACK"
            and msg.command == mav.MAV_CMD_DO_SET_MODE
            and msg.result not in (mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_IN_PROGRESS)
        ):
            log_event(
                log,
                "mode_refused",
                logging.WARNING,
                t=self.clock.now(),
                mode=self.pending_mode,
                result=msg.result,
            )
        if msg.get_type() == "GLOBAL_POSITION_INT" and self.pipeline.world.ownship is not None:
            self._last_fix_wall = time.monotonic()
        if decision is not None:
            # Time spent deciding (a synthesis takes tens of ms) is ours, not the link's
            # silence: messages sent meanwhile wait in the socket.
            self.clock.forgive(time.monotonic() - began)
            if self.message_decisions is not None:
                self.message_decisions.append(decision)
            self._decided(decision)

    def _request_streams(self) -> None:
        c = self.config.connection
        target = self.ingest.autopilot_system or 1
        rates = {
            mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: c.position_rate_hz,
            mav.MAVLINK_MSG_ID_ATTITUDE: max(c.attitude_rate_hz, c.setpoint_rate_hz),
            mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
            mav.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
        }
        for msg_id, hz in rates.items():
            self.link.send(
                self.link.codec.command_long_encode(
                    target,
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
            )

    # ----- deciding ----------------------------------------------------------------------
    def decide(self) -> Decision | None:
        """One avoider step at the vehicle time now (extrapolated when the link is silent)."""
        if self.clock.vehicle_s is None:
            return None
        began = time.monotonic()
        try:
            decision = self.pipeline.decide(self.clock.now())
        except Exception:  # a bug must stop the commanding, not the service
            log.exception("decision failed: stopping the commanding")
            self._stop_commanding(self.clock.now(), "internal error in the decision step")
            self.pipeline.state = AvoiderState(state=State.YIELDED, since_s=self.clock.now())
            return None
        self.clock.forgive(time.monotonic() - began)
        self._decided(decision)
        return decision

    def _decided(self, decision: Decision) -> None:
        self.last_decision_wall = time.monotonic()
        self.decisions_made += 1
        if self.decisions is not None:
            self.decisions.append(decision)
        self._act(decision)

    def _act(self, d: Decision) -> None:
        t = d.t_s
        if d.transition:
            fields = d.summary()
            log_event(
                log,
                d.action.value if d.action is not Action.NONE else d.event.value,
                **{k: v for k, v in fields.items() if k not in ("plan",)},
            )
        if d.action is Action.ANNOUNCE:
            cpa = (
                f": CPA {d.cpa_distance_m:.0f}m in {d.cpa_time_s:.0f}s"
                if d.cpa_distance_m is not None
                else ""
            )
            self._status(mav.MAV_SEVERITY_WARNING, f"ALERT {d.threat_id}{cpa}")
        elif d.action is Action.TAKE_OVER:
            self._takeover_t = t
            self._last_mode_request_t = -math.inf
            self.pending_mode = self.adapter.companion_mode if self.adapter else None
            self.streaming = True
            self._next_setpoint_t = None  # the first setpoint goes at once, below
            self._status(mav.MAV_SEVERITY_WARNING, d.reason[:50])
        elif d.action is Action.REPLAN:
            self._status(mav.MAV_SEVERITY_WARNING, d.reason[:50])
        elif d.action is Action.HAND_BACK:
            self.pending_mode = d.restore_mode
            self._last_mode_request_t = -math.inf
            self._request_mode(t)
        elif d.action is Action.STOP:
            self._stop_commanding(t, d.reason, short=_stop_text(d))
        elif d.action is Action.RELEASE:
            if d.event.value == "handed_back":
                self._status(mav.MAV_SEVERITY_INFO, f"handed back to {self._mode}")
            self.streaming = False
            self.pending_mode = None
        if d.velocity_cmd_m_s is not None and d.state in (State.AVOIDING, State.RECOVERING):
            self.setpoint = d.velocity_cmd_m_s
            if d.action is Action.TAKE_OVER:
                self._stream(t)
            if self.pending_mode == (self.adapter.companion_mode if self.adapter else None) and (
                self._is_companion_mode(self._mode)
            ):
                self.pending_mode = None
        elif d.state not in (State.AVOIDING, State.RECOVERING):
            self.streaming = False
            self.setpoint = None

    def _stop_commanding(self, t: float, why: str, short: str | None = None) -> None:
        self.streaming = False
        self.setpoint = None
        self.pending_mode = None
        self._status(mav.MAV_SEVERITY_CRITICAL, short or why)
        log_event(log, "stopped_commanding", logging.WARNING, t=t, reason=why)

    def _status(self, severity: int, text: str) -> None:
        text = f"angleshift: {text}"[:50]
        self.statustexts.append(text)
        if self.config.logging.status_text:
            self.link.send(self.link.codec.statustext_encode(severity, text.encode()))

    def _request_mode(self, t: float) -> None:
        if self.pending_mode is None or self.adapter is None:
            return
        if self._mode == self.pending_mode:
            self.pending_mode = None
            return
        if t - self._last_mode_request_t < MODE_RETRY_S:
            return
        msg = self.adapter.set_mode(
            self.link.codec, self.ingest.autopilot_system or 1, self.pending_mode
        )
        if msg is None:
            log_event(log, "unknown_mode", logging.WARNING, mode=self.pending_mode)
            self.pending_mode = None
            return
        self._last_mode_request_t = t
        self.link.send(msg)
        log_event(log, "mode_request", t=t, mode=self.pending_mode)

    # ----- outputs paced by the vehicle's clock ------------------------------------------
    def _send_setpoint(self, t: float) -> None:
        if self.setpoint is None or self.adapter is None or self.world.ownship is None:
            return
        vc = self.config.vehicle
        msg = self.adapter.setpoint(
            self.link.codec,
            self.ingest.autopilot_system or 1,
            int(t * 1000) & 0xFFFFFFFF,
            self.setpoint,
            self.world.ownship.velocity_m_s,
            self.config.limits,
            math.radians(vc.max_bank_deg),
            vc.velocity_time_constant_s,
        )
        if self.link.send(msg):
            self.setpoints_sent += 1

    def _collision(self, t: float) -> None:
        d_state = self.state
        if not self.config.logging.collision_messages or d_state.state not in (
            State.ALERT,
            State.AVOIDING,
        ):
            return
        if t < self._next_collision_t:
            return
        self._next_collision_t = t + COLLISION_PERIOD_S
        snap_tracks = {tr.id: tr for tr in self.world.tracks.values()}
        own = self.world.ownship
        for tid in d_state.threat_ids:
            tr = snap_tracks.get(tid)
            if tr is None or own is None:
                continue
            rel = tr.position_m - own.position_m
            relv = own.velocity_m_s - tr.velocity_m_s
            v2 = float(relv @ relv)
            tca = max(float(rel @ relv) / v2, 0.0) if v2 > 1e-9 else 0.0
            miss = rel - relv * tca
            if tid.startswith("MAV"):
                src, ident = mav.MAV_COLLISION_SRC_MAVLINK_GPS_GLOBAL_INT, int(tid[3:])
            else:
                src, ident = mav.MAV_COLLISION_SRC_ADSB, int(tid, 16)
            level = (
                mav.MAV_COLLISION_THREAT_LEVEL_HIGH
                if d_state.state is State.AVOIDING
                else mav.MAV_COLLISION_THREAT_LEVEL_LOW
            )
            action = (
                mav.MAV_COLLISION_ACTION_MOVE_HORIZONTALLY
                if d_state.state is State.AVOIDING
                else mav.MAV_COLLISION_ACTION_REPORT
            )
            self.link.send(
                self.link.codec.collision_encode(
                    src,
                    ident,
                    action,
                    level,
                    tca,
                    float(abs(miss[2])),
                    float(math.hypot(miss[0], miss[1])),
                )
            )

    def _stream(self, t: float) -> None:
        """Send the setpoint if one is due (the stream is paced in vehicle time)."""
        period = 1.0 / self.config.connection.setpoint_rate_hz
        due = self._next_setpoint_t
        if due is None or t >= due - 1e-6:
            self._send_setpoint(t)
            due = (t if due is None else due) + period
            self._next_setpoint_t = due if due > t else t + period

    async def _vehicle_ticker(self) -> None:
        while True:
            await self.clock.changed()
            t = self.clock.now()
            self._collision(t)
            if self.pending_mode is not None and t - self._takeover_t >= (
                self.adapter.prestream_s if self.adapter else 0.0
            ):
                self._request_mode(t)
            if not self.streaming:
                self._next_setpoint_t = None
                continue
            self._stream(t)

    async def _supervisor(self) -> None:
        # Decide even when nothing arrives: that is how stale data and a lost heartbeat are
        # noticed (in vehicle time, extrapolated from the last message).
        while True:
            timeout = self.config.safety.state_timeout_s
            period = min(self.clock.wall_seconds(timeout / 4), 0.1)
            expected = time.monotonic() + period
            await asyncio.sleep(period)
            self.clock.forgive(time.monotonic() - expected)
            self.link.poll()
            own = self.world.ownship
            if own is None or self.clock.vehicle_s is None:
                continue
            if self.clock.now() - own.t_s > timeout or (
                self.state.state in (State.AVOIDING, State.RECOVERING)
                and time.monotonic() - self.last_decision_wall > self.clock.wall_seconds(timeout)
            ):
                self.decide()

    async def _heartbeat(self) -> None:
        period = 1.0 / self.config.connection.heartbeat_rate_hz
        await self.link.connected.wait()
        while True:
            self.link.send(
                self.link.codec.heartbeat_encode(
                    mav.MAV_TYPE_ONBOARD_CONTROLLER,
                    mav.MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    mav.MAV_STATE_ACTIVE,
                )
            )
            await asyncio.sleep(period)

    # ----- systemd ------------------------------------------------------------------------
    def healthy(self) -> bool:
        """Whether the service is doing its job: every task alive, the link open, and, while
        ownship states arrive, decisions being taken on them."""
        if any(t.done() for name, t in self._tasks.items() if name != "systemd"):
            return False
        if self.link.conn is None:
            return False
        now = time.monotonic()
        fixes_recent = now - self._last_fix_wall < 2.0
        return not (fixes_recent and now - self.last_decision_wall > 2.0)

    def status_line(self) -> str:
        """A human line for systemd's STATUS= (what ``systemctl status`` shows)."""
        if self.adapter is None:
            return "link up, waiting for the autopilot"
        n = len(self.world.tracks)
        st = self.state
        if st.state is State.AVOIDING and st.plan is not None:
            return f"tracking {n}, avoiding {st.plan.track_id}"
        if st.state is State.ALERT:
            return f"tracking {n}, alert {', '.join(st.threat_ids)}"
        return f"tracking {n}, {st.state.value}, vehicle {self._mode}"

    async def _systemd(self) -> None:
        n = self.notifier
        if not n.enabled:
            return
        await self.link.connected.wait()
        n.ready(self.status_line())
        period = n.watchdog_s / 2 if n.watchdog_s else 1.0
        while True:
            if n.watchdog_s and self.healthy() and n.watchdog():
                self.watchdog_pings += 1
            n.status(self.status_line())
            await asyncio.sleep(period)

    # ----- life cycle ---------------------------------------------------------------------
    async def run(self, stop: asyncio.Event) -> None:
        """Run until ``stop`` is set; then hand back and return."""
        log_event(log, "starting", url=self.config.connection.url)
        with contextlib.suppress(_Shutdown):
            try:
                async with asyncio.TaskGroup() as tg:
                    for name, coro in (
                        ("link", self.link.run()),
                        ("ticker", self._vehicle_ticker()),
                        ("supervisor", self._supervisor()),
                        ("heartbeat", self._heartbeat()),
                        ("systemd", self._systemd()),
                    ):
                        self._tasks[name] = tg.create_task(coro, name=name)
                    tg.create_task(self._until(stop), name="stop")
            except* _Shutdown:
                pass
        if self.recorder is not None:
            self.recorder.close()
        log_event(log, "stopped", decisions=self.decisions_made, setpoints=self.setpoints_sent)

    async def _until(self, stop: asyncio.Event) -> None:
        await stop.wait()
        await self.shutdown()
        raise _Shutdown

    async def shutdown(self, wait_s: float = 1.0) -> None:
        """Stop commanding; if the vehicle is ours, hand it back first."""
        self.notifier.stopping()
        restore = self.state.restore_mode
        if self.state.state in (State.AVOIDING, State.RECOVERING) and restore:
            self._status(mav.MAV_SEVERITY_WARNING, f"stopping: handing back to {restore}")
            self.pending_mode = restore
            self._last_mode_request_t = -math.inf
            self._request_mode(self.clock.now())
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline and self._mode != restore:
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self.clock.changed(), deadline - time.monotonic())
        self.streaming = False
        self.setpoint = None
        self.pipeline.state = AvoiderState(state=State.CLEAR, since_s=self.clock.now())
        log_event(log, "stopping", mode=self._mode)
