"""Whether an encounter could have been flown clear at all: the campaign's honest denominator.

An encounter is *feasible* when some manoeuvre within the vehicle's limits, started when the
threat is first confirmed, keeps the separation against the intruders as they really flew
(their manoeuvres included). The alert is the service's own rule on the truth: a closing
intruder whose closest approach on the straight courses falls inside its alert radius
(protected radius plus half the margin, ``guidance.aim.ALERT_MARGIN_FRACTION``) within the
alert horizon, held for ``alert_confirm_s`` (or the fraction ``alert_confirm_cpa_fraction`` of
the time to its closest approach, if shorter). Until then the ownship flies its mission.

The manoeuvres searched, by brute force: every combination of a constant turn (none, or a
third, two thirds or all of the load-factor limit, either way), a climb (none, the climb limit,
the descent limit) and a speed change (none, to the top speed, to the bottom of the speed band
or a stop), the speed and the vertical rate reached at the tangential-acceleration limit and
through the vehicle's response. A loss of separation in an infeasible encounter is not the
logic's failure; one in a feasible encounter is.

Frames: NED metres and m/s, times in seconds from the encounter's start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from companion.core.threats import confirm_after_s
from guidance.aim import ALERT_MARGIN_FRACTION
from guidance.cone import closest_of_states
from guidance.frames import G_M_S2
from guidance.scenario import Scenario

TURN_FRACTIONS = (0.0, 1 / 3, -1 / 3, 2 / 3, -2 / 3, 1.0, -1.0)
"""Turn rates searched, as fractions of the load-factor limit (positive: right)."""


@dataclass(frozen=True)
class Feasibility:
    """The verdict on one encounter."""

    feasible: bool
    start_s: float
    """When the searched manoeuvres begin: the confirmed alert (inf: never alerted)."""
    best_clearance_m: float
    """The best manoeuvre's least distance less the protected radius, m (the mission's when
    never alerted)."""


def first_alert(
    scenario: Scenario, obs_pos_m: NDArray[np.float64], obs_vel_m_s: NDArray[np.float64]
) -> tuple[float, float]:
    """The first step time (s) at which a track is a threat to the ownship on its mission (the
    service's alert rule on the truth, (T, K, 3) positions and velocities), and the time from
    it to that threat's closest approach, s (inf, inf if never)."""
    own, av = scenario.ownship, scenario.avoidance
    t = np.arange(obs_pos_m.shape[0]) * scenario.step_s
    radius = scenario.protected_radius_m + ALERT_MARGIN_FRACTION * av.separation_margin_m
    for i, ti in enumerate(t):
        own_p = own.position_m + own.velocity_m_s * ti
        ca, closing = closest_of_states(
            obs_pos_m[i], obs_vel_m_s[i], own_p, own.velocity_m_s, av.alert_horizon_s
        )
        alerting = (ca.distance_m < radius) & (closing >= 0.0)
        if bool(alerting.any()):
            return float(ti), float(ca.time_s[alerting].min())
    return math.inf, math.inf


def _candidates(scenario: Scenario, v0: NDArray[np.float64]):
    """(turn rad/s, target vertical speed NED m/s, target horizontal speed m/s) of each
    searched manoeuvre."""
    lim = scenario.limits
    speed = float(np.hypot(v0[0], v0[1]))
    a_n = lim.max_load_factor_g * G_M_S2
    turn = a_n / max(speed, 1.0)
    climbs = (float(v0[2]), -lim.max_climb_rate_m_s, lim.max_descent_rate_m_s)
    speeds = {speed, min(lim.max_speed_m_s, 1e9), lim.min_speed_m_s}
    return [(f * turn, vz, s) for f in TURN_FRACTIONS for vz in climbs for s in sorted(speeds)]


def feasibility(
    scenario: Scenario, obs_pos_m: NDArray[np.float64], obs_vel_m_s: NDArray[np.float64]
) -> Feasibility:
    """Whether a manoeuvre within the limits, from the confirmed alert on, keeps the
    separation from the intruders' true paths ((T, K, 3) NED m and m/s, one row a step)."""
    dt = scenario.step_s
    steps = obs_pos_m.shape[0]
    t = np.arange(steps) * dt
    own = scenario.ownship
    radius = scenario.protected_radius_m  # (K,)
    mission = own.position_m + own.velocity_m_s * t[:, None]
    gap = np.linalg.norm(obs_pos_m - mission[:, None, :], axis=-1) - radius[None, :]
    alert, cpa_s = first_alert(scenario, obs_pos_m, obs_vel_m_s)
    if not math.isfinite(alert):
        return Feasibility(bool(gap.min() >= 0.0), math.inf, float(gap.min()))
    av = scenario.avoidance
    start_s = alert + confirm_after_s(av.alert_confirm_s, av.alert_confirm_cpa_fraction, cpa_s)
    i0 = min(math.ceil(start_s / dt - 1e-9), steps - 1)
    before = float(gap[: i0 + 1].min())
    if before < 0.0:
        return Feasibility(False, start_s, before)
    lim = scenario.limits
    tau = max(scenario.velocity_time_constant_s, dt)
    v0 = own.velocity_m_s
    heading0 = math.atan2(v0[1], v0[0])
    speed0 = float(np.hypot(v0[0], v0[1]))
    s = t[i0:] - t[i0]
    best = -math.inf
    for turn, vz, target in _candidates(scenario, v0):
        # Speed at the tangential limit toward the target; the turn never above the load
        # factor at the speed flown; the vertical speed through the vehicle's response.
        ramp = lim.max_tangential_accel_m_s2 * s
        speed = (
            np.minimum(speed0 + ramp, target)
            if target >= speed0
            else np.maximum(speed0 - ramp, target)
        )
        rate = np.sign(turn) * np.minimum(
            abs(turn), lim.max_load_factor_g * G_M_S2 / np.maximum(speed, 1.0)
        )
        heading = heading0 + np.concatenate([[0.0], np.cumsum(rate[:-1]) * dt])
        down = vz + (v0[2] - vz) * np.exp(-s / tau)
        vel = np.stack([speed * np.cos(heading), speed * np.sin(heading), down], axis=-1)
        pos = mission[i0] + np.concatenate([np.zeros((1, 3)), np.cumsum(vel[:-1], axis=0) * dt])
        clearance = float(
            (np.linalg.norm(obs_pos_m[i0:] - pos[:, None, :], axis=-1) - radius[None, :]).min()
        )
        best = max(best, clearance)
        if best >= 0.0:
            break
    return Feasibility(best >= 0.0, start_s, min(best, before))
