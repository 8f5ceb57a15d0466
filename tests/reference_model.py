"""A plain reference of the vehicle model, eq 13 and the synthesis' prediction: the test oracle.

Written for clarity, one vehicle and one candidate at a time with numpy 3-vectors and the
``math`` module, from the docstrings and the paper's equations, sharing no code with the
compiled implementation (``guidance.vehicle_model``, ``guidance.engagement``,
``guidance.synthesis``). Slow, and only ever used to check that one.
"""

from __future__ import annotations

import math

import numpy as np

G = 9.80665
REACHED_FRACTION = 1e-4


def limit_velocity(v, lim):
    """Vertical rate clamped first, then the speed scaled into the band along the command."""
    v = np.array(v, dtype=float)
    if not np.all(np.isfinite(v)):
        raise ValueError("velocity command is not finite")
    v[2] = min(max(v[2], -lim.max_climb_rate_m_s), lim.max_descent_rate_m_s)
    speed = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
    if speed > lim.max_speed_m_s:
        v = v * (lim.max_speed_m_s / speed)
    elif lim.min_speed_m_s > 0.0 and 1e-9 < speed < lim.min_speed_m_s:
        v = v * (lim.min_speed_m_s / speed)
    return v


def limit_acceleration(a, v, lim):
    """Normal part to the load factor, part along the velocity to the tangential limit; from
    rest, the whole of it to the smaller of the two."""
    a = np.array(a, dtype=float)
    v = np.array(v, dtype=float)
    n_cap = lim.max_load_factor_g * G
    t_cap = lim.max_tangential_accel_m_s2
    speed = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
    if speed <= 1e-3:
        size = math.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2)
        return a * min(1.0, min(n_cap, t_cap) / max(size, 1e-300))
    u = v / speed
    along = a[0] * u[0] + a[1] * u[1] + a[2] * u[2]
    normal = a - along * u
    size = math.sqrt(normal[0] ** 2 + normal[1] ** 2 + normal[2] ** 2)
    normal = normal * min(1.0, n_cap / max(size, 1e-300))
    along = min(max(along, -t_cap), t_cap)
    return normal + along * u


def track_velocity(v, cmd, dt, lim, tau):
    """(new velocity, applied acceleration, wanted acceleration) of one step."""
    v = np.array(v, dtype=float)
    want = (limit_velocity(cmd, lim) - v) / max(tau, dt)
    acc = limit_acceleration(want, v, lim)
    new = v + acc * dt
    speed = math.sqrt(new[0] ** 2 + new[1] ** 2 + new[2] ** 2)
    if speed > lim.max_speed_m_s:
        new = new * (lim.max_speed_m_s / speed)
        acc = (new - v) / dt
    elif speed < lim.min_speed_m_s and np.linalg.norm(v) > 1e-3:
        vh = v / np.linalg.norm(v)  # the speed made up along the old velocity
        b = float(new @ vh)
        new = new + (-b + math.sqrt(max(b * b - speed**2 + lim.min_speed_m_s**2, 0.0))) * vh
        acc = (new - v) / dt
    return new, acc, want


def normal_accel(a, v):
    """|a| normal to v (all of it when v is 0)."""
    a = np.array(a, dtype=float)
    v = np.array(v, dtype=float)
    speed = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
    if speed > 1e-9:
        u = v / speed
        a = a - (a[0] * u[0] + a[1] * u[1] + a[2] * u[2]) * u
    return math.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2)


def law(aim, n, b0, b1, t, own, obs_p, obs_v):
    """Eq 13 toward B: (theta, psi, range, reached, ownship velocity command, the line of
    sight's in-plane coordinates)."""
    e1, e2 = np.asarray(aim.basis.e1), np.asarray(aim.basis.e2)
    b = np.asarray(obs_p) + np.asarray(aim.aim_offset_m) - np.asarray(own)
    dx = b[0] * e1[0] + b[1] * e1[1] + b[2] * e1[2]
    dy = b[0] * e2[0] + b[1] * e2[1] + b[2] * e2[2]
    theta = math.atan2(dy, dx)
    th0 = aim.theta0_rad
    reached = dx * math.cos(th0) + dy * math.sin(th0) <= REACHED_FRACTION * aim.range_to_aim_m
    if reached:
        psi = th0
    else:
        delta = (theta - th0 + math.pi) % (2.0 * math.pi) - math.pi
        psi = th0 + n * delta + b0 * math.exp(-b1 * t)
    speed = aim.rel_speed_in_plane_m_s
    rel = speed * math.cos(psi) * e1 + speed * math.sin(psi) * e2
    e3 = np.asarray(aim.basis.e3)
    ov = np.asarray(obs_v)
    own_oop = float(np.asarray(aim.own_velocity_after_m_s) @ e3) * e3
    cmd = rel + ov - float(ov @ e3) * e3 + own_oop  # the ownship keeps its out-of-plane motion
    return theta, psi, math.hypot(dx, dy), reached, cmd, (dx, dy)


def predict(aim, b0, gains, b1s, own_pos, own_vel, obs_pos, obs_vel, radius, lim, cfg):
    """Per candidate: (peak load factor g, min clearance m, time B reached s or NaN, within
    the velocity limits), flown exactly as ``guidance.synthesis`` documents it."""
    obs_pos = np.asarray(obs_pos, dtype=float).reshape(-1, 3)
    obs_vel = np.asarray(obs_vel, dtype=float).reshape(-1, 3)
    radius = np.broadcast_to(np.asarray(radius, dtype=float), obs_pos.shape[:1])
    window = cfg.window_factor * aim.t_reach_s
    tau = cfg.time_constant_s
    steps = cfg.steps
    if tau > 0.0:
        steps = int(min(max(steps, math.ceil(2.0 * window / tau)), 4000))
    dt = window / steps
    # The tracks that could be met within the window at any speed, and the binding one.
    keep = []
    for j in range(len(obs_pos)):
        reach = (lim.max_speed_m_s + np.linalg.norm(obs_vel[j])) * window
        if j == aim.track_index or np.linalg.norm(obs_pos[j] - own_pos) - reach <= radius[j]:
            keep.append(j)
    k = aim.track_index
    e1, e2 = np.asarray(aim.basis.e1), np.asarray(aim.basis.e2)
    speed = aim.rel_speed_in_plane_m_s
    out = []
    for n, b1 in zip(np.atleast_1d(gains), np.atleast_1d(b1s), strict=True):
        own = np.array(own_pos, dtype=float)
        vel = np.array(own_vel, dtype=float)
        peak, clear, reached_at, ok = 0.0, math.inf, math.nan, True
        for i in range(steps):
            t = i * dt
            obs_k = obs_pos[k] + obs_vel[k] * t
            _, psi, _, reached, cmd, (dx, dy) = law(aim, n, b0, b1, t, own, obs_k, obs_vel[k])
            if reached and math.isnan(reached_at):
                reached_at = t
            ok = ok and bool(np.all(np.abs(limit_velocity(cmd, lim) - cmd) < 1e-6))
            new_vel, _, want = track_velocity(vel, cmd, dt, lim, tau)
            peak = max(peak, normal_accel(want, vel) / G)
            if reached:
                psi_rate = 0.0
            else:
                rel = vel - obs_vel[k]
                vx, vy = float(rel @ e1), float(rel @ e2)
                theta_rate = (dy * vx - dx * vy) / max(dx * dx + dy * dy, 1e-9)  # eq 5
                psi_rate = n * theta_rate - b0 * b1 * math.exp(-b1 * t)  # eq 16-17
            a_law = speed * psi_rate * (-math.sin(psi) * e1 + math.cos(psi) * e2)  # eq 26
            peak = max(peak, normal_accel(a_law, vel) / G)
            vel = new_vel
            own = own + vel * dt
            for j in keep:
                d = own - (obs_pos[j] + obs_vel[j] * (t + dt))
                clear = min(clear, math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2) - radius[j])
        out.append((peak, clear, reached_at, ok))
    return out


def collision_cone_row(p, v, radius):
    """Eq 1 for one track in a plane: (geometry, in_cone, range, range rate, los, half-angle,
    relative speed, relative angle, (tangent -, tangent +), tangent length), geometry as the
    ``guidance.cone.Geometry`` value."""
    wrap = lambda a: (a + math.pi) % (2.0 * math.pi) - math.pi  # noqa: E731
    rng = math.hypot(p[0], p[1])
    speed = math.hypot(v[0], v[1])
    if rng < 1e-6:
        los = 0.0 if speed < 1e-9 else math.atan2(v[1], v[0])
        rel = los if speed < 1e-9 else math.atan2(v[1], v[0])
        return (
            5,
            True,
            rng,
            -speed,
            los,
            math.pi / 2,
            speed,
            rel,
            (wrap(los - math.pi / 2), wrap(los + math.pi / 2)),
            0.0,
        )
    los = math.atan2(p[1], p[0])
    rel = los if speed < 1e-9 else math.atan2(v[1], v[0])
    rate = -(p[0] * v[0] + p[1] * v[1]) / rng
    if rng <= radius:
        half = math.pi / 2
        return 3, True, rng, rate, los, half, speed, rel, (wrap(los - half), wrap(los + half)), 0.0
    half = math.asin(radius / rng)
    length = math.sqrt(rng**2 - radius**2)
    tangents = (wrap(los - half), wrap(los + half))
    if speed < 1e-9:
        return 4, False, rng, rate, los, half, speed, rel, tangents, length
    if rate >= 0.0:
        return 1, False, rng, rate, los, half, speed, rel, tangents, length
    if abs(wrap(rel - los)) < half:
        return 2, True, rng, rate, los, half, speed, rel, tangents, length
    return 0, False, rng, rate, los, half, speed, rel, tangents, length
