"""Controllers that are not the avoider, for comparison in ``guidance.sim``.

* :class:`Unequipped` flies its mission velocity whatever happens: the reference a risk ratio is
  taken against.
* :class:`PerpendicularEscape` avoids in the manner of ArduPilot's AP_Avoidance with the
  MOVE_PERPENDICULAR action: the most serious threat only (a track whose closest approach within
  the fail time falls inside both fail distances, horizontal and vertical), flown away from at
  right angles to the threat's own velocity (straight away from a slow threat) at cruise speed,
  until no track has been a threat for the recovery time; then the mission resumes.

The logics built on eq 13 and on the collision cone (the paper's, plain proportional
navigation, the greedy velocity obstacle) fly through the avoider's own sequencing instead:
``companion.core.avoider.Logic``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from guidance.cone import closest_apart
from guidance.limits import VehicleLimits, limit_velocity, shape_command
from guidance.sim import ControlOutput


@dataclass
class Unequipped:
    """Flies ``mission_velocity_m_s`` (NED m/s) throughout."""

    mission_velocity_m_s: NDArray[np.float64]

    def __call__(
        self, t_s, own_pos, own_vel, obs_pos, obs_vel, rows=None, widening_m=None
    ) -> ControlOutput:
        return ControlOutput(self.mission_velocity_m_s, "mission")


@dataclass
class PerpendicularEscape:
    """AP_Avoidance's MOVE_PERPENDICULAR against the tracks of one encounter."""

    mission_velocity_m_s: NDArray[np.float64]
    """Flown outside an avoidance, NED m/s; its horizontal speed is the escape's cruise speed."""
    limits: VehicleLimits
    fail_distance_xy_m: float
    fail_distance_z_m: float
    fail_time_s: float
    recovery_s: float = 2.0
    """No threat for this long before the mission resumes."""
    low_velocity_threshold_m_s: float = 1.0
    """A threat slower than this is fled straight away from."""
    velocity_time_constant_s: float = 0.3
    """The autopilot's response: its own position controller never asks more than the limits."""
    avoiding: bool = False
    clear_since_s: float | None = None
    avoided: bool = False
    """An avoidance has happened in this encounter."""
    _threat: int | None = field(default=None, repr=False)

    def most_serious_threat(self, own_pos, own_vel, obs_pos, obs_vel) -> int | None:
        """Index of the nearest track inside both fail distances within the fail time."""
        # AP_Avoidance judges the horizontal and the vertical closest approach apart.
        xy, z, rel_p = closest_apart(obs_pos, obs_vel, own_pos, own_vel, self.fail_time_s)
        high = (xy < self.fail_distance_xy_m) & (z < self.fail_distance_z_m)
        if not high.any():
            return None
        rng = np.linalg.norm(rel_p, axis=-1)
        return int(np.argmin(np.where(high, rng, np.inf)))

    def escape_velocity_m_s(self, own_pos, obs_pos, obs_vel) -> NDArray[np.float64]:
        """Away from the threat, at right angles to its velocity: horizontal part at cruise
        speed, vertical part at the climb or descent limit. NED m/s."""
        away = own_pos - obs_pos
        speed = float(np.linalg.norm(obs_vel))
        if speed >= self.low_velocity_threshold_m_s:
            unit_v = obs_vel / speed
            away = away - unit_v * float(away @ unit_v)
        n = float(np.linalg.norm(away))
        if n < 1e-6:
            # On the threat's own line of flight: break right of its velocity.
            away = np.array([-obs_vel[1], obs_vel[0], 0.0])
            n = float(np.linalg.norm(away)) or 1.0
        away = away / n
        cruise = float(np.hypot(*self.mission_velocity_m_s[:2]))
        vertical = (
            self.limits.max_descent_rate_m_s if away[2] > 0 else self.limits.max_climb_rate_m_s
        )
        return limit_velocity(
            np.array([away[0] * cruise, away[1] * cruise, away[2] * vertical]), self.limits
        )

    def __call__(
        self, t_s, own_pos, own_vel, obs_pos, obs_vel, rows=None, widening_m=None
    ) -> ControlOutput:
        """One step; ``rows`` are the intruders the arrays hold (None: all of them); the
        escape takes the tracks as reported (``widening_m`` unused)."""
        held = list(range(len(obs_pos))) if rows is None else [int(r) for r in rows]
        threat = self.most_serious_threat(own_pos, own_vel, obs_pos, obs_vel)
        if threat is not None:
            self.avoiding, self.avoided, self.clear_since_s = True, True, None
            self._threat = held[threat]  # by intruder: the rows held change with a sensor
        elif self.avoiding:
            if self.clear_since_s is None:
                self.clear_since_s = t_s
            if t_s - self.clear_since_s >= self.recovery_s:
                self.avoiding = False
        if not self.avoiding:
            return ControlOutput(self.mission_velocity_m_s, "mission")
        if self._threat not in held:  # the threat's track is lost: hold the last escape
            return ControlOutput(own_vel, "avoiding")
        j = held.index(self._threat)
        raw = self.escape_velocity_m_s(own_pos, obs_pos[j], obs_vel[j])
        cmd = shape_command(raw, own_vel, self.limits, self.velocity_time_constant_s)
        return ControlOutput(cmd, "avoiding")
