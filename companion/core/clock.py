"""The vehicle's clock as the companion keeps it: one continuous time out of ``time_boot_ms``.

The autopilot stamps its messages with its boot time. The companion keeps a continuous
vehicle time ``t = boot + offset`` that survives reboots, and every timer of the core (track
ages, the avoider's timers, the setpoint schedule) runs on it; only outgoing messages carry the
autopilot's own boot time again (``boot_ms``).

The clock is defended:

* only the ownship position stream moves it (``observe``); the other messages' stamps are
  mapped onto it and dropped when implausible (``map``);
* a single position claiming a jump (forward by more than ``jump_s`` beyond what the wall clock
  allows, or backward) is an outlier: dropped and counted, unless the next one confirms the new
  time base;
* a jump back is a reboot once positions on the new time base have run on, in step with the
  wall clock, for 0.4 s (0.2 s after the heartbeat said the autopilot is booting):
  old frames replayed onto the link jump about instead; the offset is then re-anchored so
  that the continuous time goes on from where it was.

Between messages it is extrapolated with the observed ratio of vehicle time to the wall clock
(1 on a real vehicle, N against a simulator N times faster), so that a silent link still ages
the data. It is extrapolated from the last position that arrived on time: positions queued
while the companion's loop stalled are read late, all at once, and they tell where the vehicle
was, not what time it is now. Every wall time is passed in (the core reads no clock): live it
is the monotonic clock, in a replay the tlog's own timestamps. The wall times given to
``observe`` are when the positions arrived, so that the ratio is the vehicle's; the one given
to ``now`` may leave out time the caller spent working since the last position (it was not time
the link was silent, see ``companion.service.daemon``).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class Verdict(StrEnum):
    ACCEPTED = "accepted"
    LATE = "late"
    """Older than the last position: reordered on the way, dropped (time does not go back)."""
    OUTLIER = "outlier"
    """A jump nothing confirms (yet): dropped and counted."""
    REBOOT = "reboot"
    """The autopilot's clock restarted: re-anchored, accepted."""
    JUMP = "jump"
    """A forward jump confirmed by the next position (a link gap): accepted."""
    RESTARTING = "restarting"
    """On an earlier time base that has not yet run long enough to be a restart: dropped."""


@dataclass(frozen=True)
class ClockSettings:
    jump_s: float = 2.0
    """A position stamp further than this from where the clock expects it needs confirming."""
    ratio_window_s: float = 5.0
    """Wall seconds over which the vehicle/wall ratio is estimated."""
    ratio_min_wall_s: float = 0.2
    """The first estimate is made after this many wall seconds of positions: until then the
    ratio is taken as 1 (a simulator N times faster is extrapolated N times too slowly for its
    first 0.2 s, 4 vehicle seconds at 20x)."""
    on_time_s: float = 0.2
    on_time_wall_s: float = 0.05
    on_time_fraction: float = 0.05
    """A position is on time when it is no further behind the time extrapolated for its arrival
    than the largest of ``on_time_s``, ``on_time_wall_s`` of wall time (the jitter of a busy
    host, 1 vehicle second against a simulator at 20x) and this fraction of the time
    extrapolated over (a ratio estimate a little off is not a backlog)."""
    restart_confirm_s: float = 0.4
    restart_booting_s: float = 0.2
    """A time base earlier than the stream's is a restart once positions on it have run this
    long, one after the other, in step with the wall clock, with none on the old base between
    (the shorter after a heartbeat said the autopilot is booting). Old frames replayed onto
    the link jump about; an autopilot that restarted streams on."""
    hold_max_s: float = 10.0
    """Extrapolated this far past the last on-time position, the next position is taken as
    the clock's anchor whatever its delay."""


class VehicleClock:
    """The continuous vehicle time, s, built from the autopilot's boot time."""

    def __init__(self, settings: ClockSettings = ClockSettings()) -> None:
        self.settings = settings
        self.offset_s = 0.0
        self.t_s: float | None = None
        """Continuous vehicle time of the last accepted position, s."""
        self._boot_s: float | None = None
        self._wall_s: float | None = None
        self._anchor: tuple[float, float] | None = None
        self._extrapolate_from: tuple[float, float] | None = None
        """The last on-time position: (vehicle s, wall s) that ``now`` extrapolates from."""
        self.late_positions = 0
        """Positions that arrived later than on time (read from a backlog): they tell the
        vehicle's state, but not the time now."""
        self.ratio = 1.0
        self._candidate: tuple[float, float | None] | None = None
        self._restart: tuple[float, float | None, float, int] | None = None
        """A run of positions on an earlier time base: (first boot s, its wall s, last boot s,
        how many)."""
        self._booting = False
        self.reboots = 0
        self.rebooted_s: float | None = None
        """Continuous time at which the last reboot was seen (its boot clock's zero is earlier,
        but known only through the wall clock, which a loaded host makes jitter)."""
        self.outliers = 0
        self.jumps = 0

    # ----- the position stream moves it ---------------------------------------------------
    def observe(self, boot_s: float, wall_s: float | None = None) -> Verdict:
        """A position stamped ``boot_s`` (the autopilot's boot time, s) arrived at ``wall_s``."""
        if self._boot_s is None or self.t_s is None:
            self._accept(boot_s, wall_s, offset=0.0)
            return Verdict.ACCEPTED
        d = boot_s - self._boot_s
        if 0.0 <= d <= self._allowed_forward_s(wall_s):
            self._candidate = None
            self._restart = None
            self._booting = False
            self._accept(boot_s, wall_s, self.offset_s)
            return Verdict.ACCEPTED
        if -self.settings.jump_s <= d < 0.0 and not self._booting:
            return Verdict.LATE
        if d < 0.0:
            return self._restarting(boot_s, wall_s)
        cand = self._candidate
        if cand is not None and 0.0 <= boot_s - cand[0] <= self.settings.jump_s:
            # Two positions agree on the new, later time base: a link gap, not a forgery.
            self._candidate = None
            self.jumps += 1
            self._accept(boot_s, wall_s, self.offset_s)
            return Verdict.JUMP
        if cand is not None:
            self.outliers += 1  # the previous candidate was not confirmed either
        self._candidate = (boot_s, wall_s)
        self.outliers += 1
        return Verdict.OUTLIER

    def _restarting(self, boot_s: float, wall_s: float | None) -> Verdict:
        """A position on an earlier time base: the autopilot restarted once such positions
        have run on, in step with the wall clock, for ``restart_confirm_s``."""
        s = self.settings
        run = self._restart
        if run is not None and 0.0 < boot_s - run[2] <= s.jump_s:
            run = (run[0], run[1], boot_s, run[3] + 1)
        else:
            if run is not None:
                self.outliers += 1  # the run before did not go on: not a restart
            run = (boot_s, wall_s, boot_s, 1)
        self._restart = run
        span = run[2] - run[0]
        steady = True
        if wall_s is not None and run[1] is not None:
            # In step with the wall clock to within 30 % of the run (jitter is absorbed as the
            # run grows; a burst of replayed frames spans vehicle time in no wall time).
            steady = abs(span - (wall_s - run[1]) * self.ratio) <= 0.3 * span
        need = s.restart_booting_s if self._booting else s.restart_confirm_s
        if run[3] >= 3 and span >= need - 1e-9 and steady:
            self._restart = None
            self._candidate = None
            return self._reboot(boot_s, wall_s)
        return Verdict.RESTARTING

    def note_booting(self) -> None:
        """The heartbeat said the autopilot is booting (MAV_STATE_BOOT): an earlier time base,
        even one less than ``jump_s`` back, is a restart after ``restart_booting_s``."""
        self._booting = True

    def _allowed_forward_s(self, wall_s: float | None) -> float:
        allowed = self.settings.jump_s
        if wall_s is not None and self._wall_s is not None:
            allowed += 1.5 * max(wall_s - self._wall_s, 0.0) * self.ratio
        return allowed

    def _reboot(self, boot_s: float, wall_s: float | None) -> Verdict:
        assert self.t_s is not None
        gap = 0.0
        if wall_s is not None and self._wall_s is not None:
            gap = max(wall_s - self._wall_s, 0.0) * self.ratio
        # The continuous time goes on from where it was: nothing that waits on it jumps.
        self.reboots += 1
        self._booting = False
        self._candidate = None
        self._anchor = None
        self._extrapolate_from = None
        self._accept(boot_s, wall_s, offset=self.t_s + gap - boot_s)
        self.rebooted_s = self.t_s
        return Verdict.REBOOT

    def _accept(self, boot_s: float, wall_s: float | None, offset: float) -> None:
        self.offset_s = offset
        self._boot_s = boot_s
        self.t_s = boot_s + offset
        if wall_s is not None:
            if self._on_time(self.t_s, wall_s):
                self._extrapolate_from = (self.t_s, wall_s)
                self._estimate_ratio(self.t_s, wall_s)
            else:
                self.late_positions += 1
            self._wall_s = wall_s

    def _on_time(self, t_s: float, wall_s: float) -> bool:
        """Whether a position of time ``t_s`` arriving at ``wall_s`` is on time: positions
        queued while the companion's loop stalled are read late, all at once, and extrapolating
        from them would put the vehicle back in the stall."""
        ref = self._extrapolate_from
        if ref is None:
            return True
        over = max(wall_s - ref[1], 0.0) * self.ratio
        s = self.settings
        if over > s.hold_max_s:
            return True
        slack = max(s.on_time_s, s.on_time_wall_s * self.ratio, s.on_time_fraction * over)
        return ref[0] + over - t_s <= slack

    def _estimate_ratio(self, t_s: float, wall_s: float) -> None:
        if self._anchor is None:
            self._anchor = (t_s, wall_s)
            return
        dv, dw = t_s - self._anchor[0], wall_s - self._anchor[1]
        if dw > self.settings.ratio_min_wall_s and dv > 0:
            self.ratio = dv / dw
        if dw > self.settings.ratio_window_s:  # keep the estimate recent: a speed-up can change
            self._anchor = (self._anchor[0] + 0.5 * dv, self._anchor[1] + 0.5 * dw)

    # ----- reading it ---------------------------------------------------------------------
    def map(self, boot_s: float) -> float | None:
        """The continuous time of another message's stamp, or None when it is implausible
        (further than ``jump_s`` from the position stream's time base)."""
        if self._boot_s is None:
            return None
        if abs(boot_s - self._boot_s) > self.settings.jump_s:
            return None
        return boot_s + self.offset_s

    def now(self, wall_s: float | None = None) -> float:
        """Vehicle time now, s: the last position's, or extrapolated to ``wall_s`` from the last
        position that arrived on time if given (0 before any position)."""
        if self.t_s is None:
            return 0.0
        ref = self._extrapolate_from
        if wall_s is None or ref is None:
            return self.t_s
        return max(self.t_s, ref[0] + max(wall_s - ref[1], 0.0) * self.ratio)

    def boot_ms(self, t_s: float) -> int:
        """The autopilot's time_boot_ms for continuous time ``t_s`` (uint32)."""
        return round((t_s - self.offset_s) * 1000.0) & 0xFFFFFFFF

    def wall_seconds(self, vehicle_seconds: float) -> float:
        """How long ``vehicle_seconds`` of vehicle time lasts on the wall clock."""
        return vehicle_seconds / max(self.ratio, 1e-6)
