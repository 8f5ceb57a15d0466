"""The vehicle's clock, as the companion knows it: the autopilot's time_boot_ms.

Between messages it is extrapolated with the observed ratio of vehicle time to the monotonic
clock (1 on a real vehicle, N against a simulator N times faster than real time), so that a
silent link still ages the data. A replay feeds the log's own times and does not extrapolate.
"""

from __future__ import annotations

import asyncio
import time


class VehicleClock:
    REBOOT_JUMP_S = 1.0

    def __init__(self, extrapolate: bool = True) -> None:
        self.extrapolate = extrapolate
        self.vehicle_s: float | None = None
        self._wall_s = 0.0
        self._anchor: tuple[float, float] | None = None
        self.ratio = 1.0
        self.reboots = 0
        self._changed = asyncio.Event() if extrapolate else None

    def update(self, vehicle_s: float, wall_s: float | None = None) -> None:
        """A message stamped ``vehicle_s`` arrived (at monotonic ``wall_s``)."""
        wall = time.monotonic() if wall_s is None else wall_s
        if self.vehicle_s is not None and vehicle_s < self.vehicle_s - self.REBOOT_JUMP_S:
            self.reboots += 1  # the autopilot rebooted: its clock starts again
            self._anchor = None
        elif self.vehicle_s is not None and vehicle_s < self.vehicle_s:
            return  # a late message: time does not go back
        if self._anchor is None:
            self._anchor = (vehicle_s, wall)
        else:
            dv, dw = vehicle_s - self._anchor[0], wall - self._anchor[1]
            if dw > 0.5 and dv > 0:
                self.ratio = dv / dw
            if dw > 5.0:  # keep the estimate recent: a speed-up can change
                self._anchor = (self._anchor[0] + 0.5 * dv, self._anchor[1] + 0.5 * dw)
        self.vehicle_s = vehicle_s
        self._wall_s = wall
        if self._changed is not None:
            self._changed.set()
            self._changed = asyncio.Event()

    def now(self) -> float:
        """Vehicle time now, s (0 before any message)."""
        if self.vehicle_s is None:
            return 0.0
        if not self.extrapolate:
            return self.vehicle_s
        return self.vehicle_s + (time.monotonic() - self._wall_s) * self.ratio

    def forgive(self, lag_wall_s: float) -> None:
        """Our own event loop was blocked for ``lag_wall_s``: that time is not the link's
        silence (the messages sent meanwhile are still in the socket), so do not age by it."""
        if lag_wall_s > 0 and self.vehicle_s is not None:
            self._wall_s = min(self._wall_s + lag_wall_s, time.monotonic())

    def wall_seconds(self, vehicle_seconds: float) -> float:
        """How long ``vehicle_seconds`` of vehicle time lasts on the monotonic clock."""
        return vehicle_seconds / max(self.ratio, 1e-6)

    async def changed(self) -> None:
        """Wait for the next message stamp."""
        if self._changed is not None:
            await self._changed.wait()
