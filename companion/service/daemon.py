"""The avoidance daemon: a loop that moves bytes and time between the link and the core.

What arrives on the link is fed to ``companion.core.pipeline.Pipeline`` (in the order it
handles, the autopilot's own messages before traffic under overload, and recorded in that
order), and what the pipeline returns is sent. A ticker lets vehicle time pass between messages
(the link is read first, so that only real silence ages the data), which is how stale data
stops the setpoints and how the setpoints stay paced. Tasks (one TaskGroup): the link, the
ticker, the companion's own heartbeat, systemd. SIGTERM/SIGINT: hand back, stop, exit.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import math
import os
import time

from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.avoider import Action, Decision, Event, State
from companion.core.pipeline import Output, Pipeline
from companion.service.config import CompanionConfig, core_config, load_signing_key
from companion.service.link import Link
from companion.service.logs import log_event
from companion.service.recorder import RotatingTlog
from companion.service.sdnotify import Notifier
from guidance.compiled import warm_up

log = logging.getLogger("angleshift.daemon")


SHED_SAY_EVERY_S = 10.0
"""Traffic shed under overload is said at most this often (and counted always)."""
TRAFFIC_SHARE = 0.5
"""A read spends at most this share of a setpoint period (of wall time) on traffic; the rest
of its traffic is shed, a threat's reports excepted. The count budget of the core bounds the
messages; this bounds the time, which grows with them when the CPU is short."""

ESSENTIAL_TASKS = ("link", "ticker", "heartbeat")
"""The tasks the service is dead without (the watchdog stops when one ends)."""


class _Shutdown(Exception):
    pass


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
        self.pipeline = Pipeline(core_config(c))
        self.link = Link(
            c.connection.url,
            c.connection.system_id,
            c.connection.component_id,
            None,
            c.connection.reconnect_max_s,
            on_batch=self._feed,
        )
        if c.signing.key_file:
            self.link.enable_signing(
                load_signing_key(c.signing.key_file),
                c.signing.link_id,
                c.signing.require_signed_commands,
                c.signing.state_file,
            )
        self.recorder: RotatingTlog | None = None
        if c.recording.record_tlog:
            where = c.recording.directory or os.environ.get("LOGS_DIRECTORY", "angleshift-logs")
            self.recorder = RotatingTlog(
                where.split(":")[0], c.recording.max_file_bytes, c.recording.max_files
            )
            self.link.on_frame_out = self.recorder.write
        self.notifier = notifier if notifier is not None else Notifier()
        self._tasks: dict[str, asyncio.Task] = {}
        self._last_fix_wall = 0.0
        self.watchdog_pings = 0
        self.decisions: list[Decision] | None = [] if record_decisions else None
        self.message_decisions: list[Decision] | None = [] if record_decisions else None
        """The decisions taken on a message (a new ownship state): what a replay of the same
        messages reproduces. The others are the ticker's, on a silent link."""
        self.ready = asyncio.Event()
        self.last_decision_wall = 0.0
        self.decisions_made = 0
        self._shed_said_at = -math.inf
        self._busy_s = 0.0
        """Wall seconds spent in the daemon's own work (deciding, planning)."""
        self._busy_at_fix_s = 0.0
        """``_busy_s`` when the vehicle clock last accepted a position."""

    def listening_time(self, wall_s: float | None = None) -> float:
        """The monotonic clock (now, or ``wall_s``) less the daemon's own busy time since the
        last position, s: the wall clock the vehicle clock is extrapolated with. Time the
        daemon spent working was not time the link was silent: what the autopilot sent
        meanwhile is waiting in the socket. (Positions are stamped with the monotonic clock
        itself, so that the vehicle/wall ratio is the vehicle's, however busy the daemon.)"""
        wall = time.monotonic() if wall_s is None else wall_s
        return wall - (self._busy_s - self._busy_at_fix_s)

    def vehicle_now(self, wall_s: float | None = None) -> float:
        """The vehicle time now (or at ``wall_s``), extrapolated from the last position."""
        return self.clock.now(self.listening_time(wall_s))

    # The pipeline's parts, as the daemon's.
    @property
    def clock(self):
        return self.pipeline.clock

    @property
    def world(self):
        return self.pipeline.world

    @property
    def ingest(self):
        return self.pipeline.ingest

    @property
    def session(self):
        return self.pipeline.session

    @property
    def adapter(self):
        return self.pipeline.adapter

    @property
    def state(self):
        return self.pipeline.state

    @property
    def streaming(self) -> bool:
        return self.session.streaming

    @property
    def setpoints_sent(self) -> int:
        return self.session.setpoints_sent

    @property
    def statustexts(self) -> list[str]:
        return list(self.session.texts)

    # ----- inputs -------------------------------------------------------------------------
    def _feed(self, msgs: list) -> None:
        began = time.monotonic()
        ordered, shed = self.pipeline.order_batch(msgs)
        traffic_until = began + self.clock.wall_seconds(
            TRAFFIC_SHARE / self.config.connection.setpoint_rate_hz
        )
        for msg in ordered:
            if (
                self.pipeline.is_traffic(msg)
                and time.monotonic() > traffic_until
                and not self.pipeline.is_threat_report(msg)
            ):
                shed += 1
                continue
            if self.recorder is not None:
                self.recorder.write(msg.get_msgbuf())  # in the order handled: replays the same
            had_autopilot = self.adapter is not None
            fix = self.clock.t_s
            try:
                out = self.pipeline.feed(msg, began)
            except Exception:  # one message must never stop the reader
                log.exception("handling %s failed", msg.get_type())
                continue
            if self.clock.t_s != fix:
                self._busy_at_fix_s = self._busy_s  # this batch's work counts from ``began``
            if msg.get_type() == "GLOBAL_POSITION_INT" and self.world.ownship is not None:
                self._last_fix_wall = began
            found = not had_autopilot and self.adapter is not None
            if found:
                # Answer the autopilot only, at the address it speaks from (udpin), from its
                # first stream request on.
                self.link.lock_to(self.ingest.autopilot_system, self.ingest.autopilot_component)
            self._handle(out, on_message=True)
            if found:
                self.ready.set()
        if shed:
            self._shed(shed, began)
        if self.clock.t_s is not None and not self.link.more_waiting:
            # What has come due by now goes out with what the messages caused. With a
            # backlog still in the socket (a stalled loop catching up) the tick waits for the
            # rest: judged now, the state read so far is old and the vehicle would be stopped
            # and taken again once per read while fresher states wait unread. In a flood the
            # ticker still ticks (after at most 64 more reads, the excess shed unread).
            self._tick(self.vehicle_now(began))
        self._busy_s += time.monotonic() - began

    def _shed(self, count: int, wall_s: float) -> None:
        self.pipeline.shed += count
        if wall_s - self._shed_said_at >= SHED_SAY_EVERY_S:
            self._shed_said_at = wall_s
            log_event(
                log,
                "traffic_shed",
                logging.WARNING,
                count=count,
                total=self.pipeline.shed,
                why="overloaded: traffic beyond the budget dropped, the ownship kept",
            )

    def _tick(self, t_s: float) -> None:
        try:
            out = self.pipeline.tick(t_s)
        except Exception:  # the service must outlive a bug: the watchdog tells systemd
            log.exception("the tick at t=%.3f failed", t_s)
            return
        self._handle(out)

    def _handle(self, out: Output, on_message: bool = False) -> None:
        for n in out.notices:
            log_event(log, n.name, n.level, **n.fields)
        for d in out.decisions:
            self.last_decision_wall = time.monotonic()
            self.decisions_made += 1
            if self.decisions is not None:
                self.decisions.append(d)
            if on_message and self.message_decisions is not None:
                self.message_decisions.append(d)
            if d.transition:
                log_decision(d)
        for m in out.messages:
            self.link.send(m)

    # ----- time passing -------------------------------------------------------------------
    def _tick_period_vehicle_s(self) -> float:
        s = self.pipeline.session
        period = self.config.safety.state_timeout_s / 4.0
        if s.streaming or s.pending_mode is not None:
            period = min(period, 1.0 / self.config.connection.setpoint_rate_hz)
        return period

    async def _ticker(self) -> None:
        while True:
            wait = self.clock.wall_seconds(self._tick_period_vehicle_s())
            await asyncio.sleep(min(max(wait, 0.001), 0.1))
            # Everything that has arrived counts before the link is judged silent (our own work
            # may have kept the loop from reading for a while). One read budget a callback:
            # drained in one go, a burst of traffic held the loop for tens of milliseconds.
            for _ in range(64):
                if self.link.poll() < self.link.max_reads:
                    break
                await asyncio.sleep(0)
            if self.clock.t_s is None:
                continue
            began = time.monotonic()
            self._tick(self.vehicle_now(began))
            self._busy_s += time.monotonic() - began

    async def _heartbeat(self) -> None:
        period = 1.0 / self.config.connection.heartbeat_rate_hz
        await self.link.connected.wait()
        while True:
            self.link.send(
                mav.MAVLink_heartbeat_message(
                    mav.MAV_TYPE_ONBOARD_CONTROLLER,
                    mav.MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    mav.MAV_STATE_ACTIVE,
                    3,
                )
            )
            await asyncio.sleep(period)

    # ----- systemd ------------------------------------------------------------------------
    def healthy(self) -> bool:
        """Whether the service is doing its job: every task alive, the link open, and, while
        ownship states arrive, decisions being taken on them."""
        if any(t.done() for name, t in self._tasks.items() if name in ESSENTIAL_TASKS):
            return False
        if self.link.conn is None:
            return False
        now = time.monotonic()
        fixes_recent = now - self._last_fix_wall < 2.0
        return not (fixes_recent and now - self.last_decision_wall > 2.0)

    def status_line(self) -> str:
        """A human line for systemd's STATUS= (what ``systemctl status`` shows)."""
        if self.adapter is None:
            return f"link up, waiting for an autopilot heartbeat on {self.config.connection.url}"
        n = len(self.world.tracks)
        st = self.state
        if st.state is State.AVOIDING and st.plan is not None:
            return f"tracking {n}, avoiding {st.plan.track_id}"
        if st.state is State.ALERT:
            return f"tracking {n}, alert {', '.join(st.threat_ids)}"
        return f"tracking {n}, {st.state.value}, vehicle {self.pipeline.mode}"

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

    async def _waiting_for_autopilot(self) -> None:
        """Say what the service waits for, until an autopilot is heard."""
        await self.link.connected.wait()
        while self.adapter is None:
            log_event(log, "waiting", url=self.config.connection.url, what="autopilot heartbeat")
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.ready.wait(), 10.0)

    # ----- life cycle ---------------------------------------------------------------------
    async def run(self, stop: asyncio.Event) -> None:
        """Run until ``stop`` is set; then hand back and return."""
        log_event(log, "starting", url=self.config.connection.url)
        # The compiled guidance is loaded (or compiled, on a cold cache) now, before READY,
        # never inside the first take-over.
        log_event(log, "compiled", what=str(warm_up()))
        # What the start-up made (modules, the compiled kernels, the dialect's classes: most
        # of the heap) lives as long as the process: frozen out of the collector's reach, a
        # full collection no longer walks it in the middle of a take-over (126-135 ms here).
        gc.collect()
        gc.freeze()
        with contextlib.suppress(_Shutdown):
            try:
                async with asyncio.TaskGroup() as tg:
                    for name, coro in (
                        ("link", self.link.run()),
                        ("ticker", self._ticker()),
                        ("heartbeat", self._heartbeat()),
                        ("systemd", self._systemd()),
                        ("waiting", self._waiting_for_autopilot()),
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
        """Stop commanding; if the vehicle is the companion's, ask for its mode back first."""
        self.notifier.stopping()
        now = self.vehicle_now()
        out = self.pipeline.shutdown(now)
        self._handle(out)
        restore = out.decisions[0].restore_mode if out.decisions else None
        deadline = time.monotonic() + wait_s
        while restore and self.pipeline.mode != restore and time.monotonic() < deadline:
            await asyncio.sleep(0.02)
            self.link.poll()
            self._handle(Output(messages=self.session.tick(self.vehicle_now())))
        log_event(log, "stopping", mode=self.pipeline.mode)


def log_decision(d: Decision) -> None:
    """One log line for a decision that changed something."""
    fields = d.summary()
    fields.pop("plan", None)
    if d.plan is not None and d.action in (Action.TAKE_OVER, Action.REPLAN):
        fields["turn"] = d.plan.turn_word
        fields["heading_shift_deg"] = round(math.degrees(d.plan.heading_shift_rad), 1)
    level = (
        logging.WARNING if d.action is Action.STOP or d.event is Event.OVERRIDE else logging.INFO
    )
    name = d.action.value if d.action is not Action.NONE else d.event.value
    log_event(log, name, level, **{**fields, "event": d.event.value})
