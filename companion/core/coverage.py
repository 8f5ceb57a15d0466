"""How long the vehicle may have gone without the companion's setpoints: the evidence that tells
the autopilot's own setpoint-loss failsafe from a pilot's mode change.

PX4 leaves OFFBOARD once it has *received* no setpoint for COM_OF_LOSS_T. The companion knows
when it sent its setpoints, not when they arrived, and a setpoint is lost with the link: a link
that goes silent loses both ways. So a stretch of vehicle time is uncovered when the companion
sent nothing in it (its stream stopped, or its loop stalled) or when the autopilot's position
stream was silent in it. The longest uncovered stretch that reaches past the moment the vehicle
last showed the companion's mode is the setpoint gap the avoider's failsafe rule compares with
COM_OF_LOSS_T: measured when the mode change is seen, the gap since the last setpoint alone
would miss a failsafe that began before the companion resumed (the heartbeat showing it comes
up to a second later).

Times are the continuous vehicle clock's (``companion.core.clock``).
"""

from __future__ import annotations

import math
from collections import deque

RECORDED_GAP_S = 0.25
"""Gaps shorter than this are not kept: far below any autopilot's setpoint timeout, and the
streams' own periods (setpoints at 20 Hz, positions at 10 Hz) are well inside it."""
KEPT_GAPS = 32


class SetpointCoverage:
    """The companion's setpoints sent and the autopilot's positions heard, as gaps."""

    def __init__(self, recorded_gap_s: float = RECORDED_GAP_S, kept: int = KEPT_GAPS) -> None:
        self.recorded_gap_s = recorded_gap_s
        self._gaps: deque[tuple[float, float]] = deque(maxlen=kept)
        self.last_sent_s: float | None = None
        self.last_heard_s: float | None = None

    def sent(self, t_s: float) -> None:
        """A setpoint went out at vehicle time ``t_s``."""
        self.last_sent_s = self._mark(self.last_sent_s, t_s)

    def heard(self, t_s: float) -> None:
        """A position of the autopilot's, stamped ``t_s``, was accepted."""
        self.last_heard_s = self._mark(self.last_heard_s, t_s)

    def _mark(self, last: float | None, t_s: float) -> float:
        if last is None:
            return t_s
        if t_s - last > self.recorded_gap_s:
            self._gaps.append((last, t_s))
        return max(last, t_s)

    def longest_gap_s(self, now_s: float, since_s: float | None = None) -> float:
        """The longest uncovered stretch up to ``now_s`` that ends after ``since_s`` (the last
        time the vehicle showed the companion's mode; None: any), s; inf before any setpoint."""
        if self.last_sent_s is None:
            return math.inf
        spans = [*self._gaps, (self.last_sent_s, now_s)]
        if self.last_heard_s is not None and now_s - self.last_heard_s > self.recorded_gap_s:
            spans.append((self.last_heard_s, now_s))
        longest = 0.0
        ordered = sorted(spans)
        start, end = ordered[0]
        for a, b in ordered[1:]:
            if a < end:  # touching at a setpoint is not joined
                end = max(end, b)
                continue
            if since_s is None or end >= since_s:
                longest = max(longest, end - start)
            start, end = a, b
        if since_s is None or end >= since_s:
            longest = max(longest, end - start)
        return max(longest, 0.0)
