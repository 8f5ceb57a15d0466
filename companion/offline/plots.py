"""Plots of a simulated encounter: the paper's figures 4-9 (or 11-16) in one PNG."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from companion.offline.simreport import engagements, relative_angle_history
from guidance.frames import paper_angle_from_heading, plane_angle
from guidance.sim import SimResult


def _angle(values: np.ndarray, paper: bool) -> np.ndarray:
    a = paper_angle_from_heading(values) if paper else values
    good = ~np.isnan(a)
    out = np.full_like(a, np.nan)
    out[good] = np.unwrap(a[good])
    return out


PAPER_FIGURES = {"paper-2d": (4, 5, 6, 7, 8, 9), "paper-3d": (11, 12, 13, 14, 15, 16)}
"""The paper's figure numbers each panel reproduces: section 3.4 (2D) and section 4.2 (3D)."""


def plot_simulation(result: SimResult, path: str | Path, paper_frame: bool = False) -> Path:
    """Write a 2x3 figure: sight angle, relative-velocity angle, speed, heading, load factor and
    the trajectories with protected circles; for the paper's cases each panel names the
    figure it reproduces. Returns the path written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sc = result.scenario
    numbers = PAPER_FIGURES.get(sc.name) if paper_frame else None

    def fig_no(i: int) -> str:
        return f" (fig {numbers[i]})" if numbers else ""

    t = result.t_s
    recs = engagements(result)
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5))
    frame = "paper frame, CCW from east" if paper_frame else "NED, from north"
    fig.suptitle(f"{sc.name}: minimum-angle-shift avoidance ({frame})")

    ax = axes[0, 0]
    ax.plot(t, _angle(result.theta_rad, paper_frame), label="sight angle to B")
    if recs:
        th0 = recs[0].params.theta0_rad
        th0 = float(paper_angle_from_heading(th0)) if paper_frame else th0
        ax.axhline(th0, ls="--", c="k", lw=0.8, label="theta_Bu(t0)")
    ax.set(title=f"Sight angle theta_Bu{fig_no(0)}", xlabel="t (s)", ylabel="rad")
    ax.legend(loc="best", fontsize=8)

    ax = axes[0, 1]
    if recs:
        psi = relative_angle_history(result, recs[0])
        ax.plot(t, _angle(psi, paper_frame), label="relative velocity angle")
        ax.axhline(th0, ls="--", c="k", lw=0.8, label="theta_Bu(t0)")
    ax.set(title=f"Relative velocity angle psi_rel{fig_no(1)}", xlabel="t (s)", ylabel="rad")
    ax.legend(loc="best", fontsize=8)

    ax = axes[0, 2]
    speed = np.linalg.norm(result.own_vel_m_s, axis=1)
    ax.plot(t, speed, label="ownship speed")
    if np.isfinite(sc.limits.max_speed_m_s) and sc.limits.max_speed_m_s < 2 * speed.max():
        ax.axhline(sc.limits.max_speed_m_s, ls="--", c="r", lw=0.8, label="speed limit")
    ax.set(title=f"Ownship speed{fig_no(2)}", xlabel="t (s)", ylabel="m/s")
    ax.legend(loc="best", fontsize=8)

    ax = axes[1, 0]
    ax.plot(t, _angle(plane_angle(result.own_vel_m_s), paper_frame), label="ownship heading")
    ax.set(title=f"Ownship heading{fig_no(3)}", xlabel="t (s)", ylabel="rad")
    ax.legend(loc="best", fontsize=8)

    ax = axes[1, 1]
    ax.plot(t[:-1], result.load_factor_g[:-1], label="normal load factor")
    ax.axhline(sc.limits.max_load_factor_g, ls="--", c="r", lw=0.8, label="limit")
    ax.set(title=f"Normal load factor{fig_no(4)}", xlabel="t (s)", ylabel="g")
    ax.set_ylim(0, max(sc.limits.max_load_factor_g, result.max_load_factor_g) * 1.1)
    ax.legend(loc="best", fontsize=8)

    ax = axes[1, 2]
    # Drawn with east to the right and north up, as a map (and as the paper's figures).
    own = result.own_pos_m
    ax.plot(own[:, 1], own[:, 0], label="ownship")
    radius = sc.protected_radius_m
    for j, body in enumerate(sc.intruders):
        obs = result.obs_pos_m[:, j]
        (line,) = ax.plot(obs[:, 1], obs[:, 0], label=body.id)
        i_min = int(np.argmin(result.separation_m[:, j]))
        for i, style in ((0, ":"), (i_min, "--")):
            circle = plt.Circle(
                (obs[i, 1], obs[i, 0]), radius[j], fill=False, ls=style, color=line.get_color()
            )
            ax.add_patch(circle)
        ax.plot([own[i_min, 1], obs[i_min, 1]], [own[i_min, 0], obs[i_min, 0]], c="grey", lw=0.6)
    for rec in recs:
        if rec.reached_s is not None:
            i = int(np.argmin(np.abs(t - rec.reached_s)))
            ax.plot(own[i, 1], own[i, 0], "k*", label="aim point B reached")
    ax.set(
        title=f"Trajectories, protected circles at t0 and closest approach{fig_no(5)}",
        xlabel="east (m)",
        ylabel="north (m)",
    )
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize=8)
    ax.title.set_fontsize(9)

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
