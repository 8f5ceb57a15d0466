"""Figures of an evaluation campaign: distributions per logic, and miss distance against the
drawn geometry."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from companion.evaluation.campaign import Campaign
from companion.evaluation.evaluate import Columns

LOGIC_COLOURS = {
    "unequipped": "tab:gray",
    "perpendicular": "tab:brown",
    "plain_pn": "tab:orange",
    "greedy_vo": "tab:purple",
    "paper": "tab:blue",
    "angleshift": "tab:red",
}
"""One colour per logic in every panel and every figure."""


def _hist(ax, cols: Columns, field: str, scale: float, only_alerted: bool, bins) -> None:
    for lg, m in cols.logics.items():
        values = m[field] * scale
        if only_alerted:
            values = values[m["alerted"].astype(bool)]
        if values.size:
            ax.hist(
                values,
                bins=bins,
                histtype="step",
                linewidth=1.4,
                label=lg,
                color=LOGIC_COLOURS.get(lg, "k"),
            )


def plot_campaign(cols: Columns, campaign: Campaign, out_dir: str | Path) -> list[Path]:
    """Write the campaign's figures into ``out_dir``; returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    radius = campaign.model.protected_radius_m
    limit = campaign.model.limits.max_load_factor_g
    written = []

    fig, axes = plt.subplots(1, 3, figsize=(17, 5))
    fig.suptitle(f"{campaign.name}: {cols.encounters} encounters")
    top = max(float(np.percentile(m["min_separation_m"], 99)) for m in cols.logics.values())
    ax = axes[0]
    _hist(ax, cols, "min_separation_m", 1.0, False, np.linspace(0, max(top, 2 * radius), 60))
    ax.axvline(radius, color="k", linestyle="--", label="protected radius")
    ax.set(xlabel="miss distance (least 3D separation), m", ylabel="encounters")
    ax.legend(fontsize=8)
    ax = axes[1]
    load_top = max(
        [float(m["max_load_factor_g"].max()) for m in cols.logics.values()] + [1.2 * limit]
    )
    _hist(ax, cols, "max_load_factor_g", 1.0, True, np.linspace(0, load_top, 60))
    ax.axvline(limit, color="k", linestyle="--", label="limit")
    ax.set(xlabel="largest normal load factor asked, g (encounters acted in)", ylabel="encounters")
    ax.legend(fontsize=8)
    ax = axes[2]
    _hist(ax, cols, "heading_shift_rad", 180 / np.pi, True, np.linspace(0, 180, 60))
    ax.set(xlabel="largest heading shift, deg (encounters acted in)", ylabel="encounters")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / "distributions.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)

    logics = list(cols.logics)
    ncol = 3
    nrow = int(np.ceil(len(logics) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(16, 4.6 * nrow), squeeze=False)
    fig.suptitle(f"{campaign.name}: miss distance against the unequipped geometry")
    hmd = np.abs(cols.geometry["horizontal_miss_m"])
    count = cols.geometry["intruders"]
    for ax, lg in zip(axes.flat, logics, strict=False):
        sep = cols.logics[lg]["min_separation_m"]
        sc = ax.scatter(hmd, sep, c=count, s=6, cmap="viridis", vmin=1, vmax=max(count.max(), 2))
        ax.axhline(radius, color="r", linestyle="--", linewidth=1, label="protected radius")
        ax.legend(fontsize=7, loc="upper left")
        ax.title.set_color(LOGIC_COLOURS.get(lg, "k"))
        ax.set(title=lg, xlabel="drawn horizontal miss (first intruder), m", ylabel="miss, m")
    fig.colorbar(sc, ax=axes, label="intruders", shrink=0.6)
    for ax in list(axes.flat)[len(logics) :]:
        ax.set_visible(False)
    path = out / "miss_vs_geometry.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)
    return written
