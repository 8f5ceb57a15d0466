"""``angleshift demo``: the mock autopilot, a built-in encounter, the daemon, and a summary."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from companion.offline.live import LiveResult, daemon_config_for, fly_live
from companion.offline.scenario_file import builtin_scenarios
from sitl_mock.scenarios import load_mock_config


class DemoError(Exception):
    """The demo cannot run (a bad scenario); the message is one line naming the fix."""


class AirframeLog:
    """A fixed-wing's airspeed (m/s), altitude (m) and bank (rad) as the mock flew them, every
    step: what its limits are checked against."""

    def __init__(self) -> None:
        self.rows: list[tuple[float, float, float, float]] = []

    def record(self, ap, daemon) -> None:
        v = ap.vehicle
        self.rows.append((ap.t_s, v.airspeed_m_s, -float(v.pos[2]), v.roll))

    def figures(self, since_s: float) -> dict:
        """Ranges from vehicle time ``since_s`` (the take-over) to the end of the flight."""
        rows = np.array([r for r in self.rows if r[0] >= since_s] or self.rows)
        return {
            "airspeed_m_s": [float(rows[:, 1].min()), float(rows[:, 1].max())],
            "altitude_m": [float(rows[:, 2].min()), float(rows[:, 2].max())],
            "max_bank_deg": float(np.degrees(np.abs(rows[:, 3]).max())),
        }


def resolve_scenario(name: str | None) -> Path:
    """A built-in scenario name (demo, demo-multi, ...) or a file path."""
    if name is None:
        return builtin_scenarios()["demo"]
    if Path(name).exists():
        return Path(name)
    if name in builtin_scenarios():
        return builtin_scenarios()[name]
    raise DemoError(f"scenario {name!r}: no such file (built-in: {', '.join(builtin_scenarios())})")


def summary(result: LiveResult, flavour: str, airframe: AirframeLog | None = None) -> dict:
    """The figures the demo prints and writes to summary.json (a fixed-wing's airspeed,
    altitude and bank from the take-over on, when ``airframe`` recorded them)."""
    radius = result.protected_radius_m
    sep = result.separation_m.min(axis=0)
    worst = int(np.argmin(sep - radius))
    lim = result.mock.config.scenario.limits.max_load_factor_g
    planned = result.planned_shifts()
    ids = result.track_ids()
    return {
        "flavour": flavour,
        "scenario": result.mock.config.scenario.name,
        "min_separation_m": float(sep.min()),
        "protected_radius_m": float(radius[worst]),
        "separation_kept": bool(np.all(sep >= radius)),
        "max_load_factor_g": result.max_load_factor_g,
        "max_load_factor_overall_g": result.max_load_factor_overall_g,
        "load_factor_limit_g": lim,
        "heading_shift_rad": result.heading_shift_rad(),
        "planned_heading_shifts": [
            {"turn": word, "heading_shift_rad": shift} for word, shift in planned
        ],
        "avoiding_s": result.avoiding_s(),
        "took_over": result.took_over,
        "handed_back": result.handed_back,
        "mission_resumed": result.mission_resumed(),
        "episodes": [{"start_s": a, "end_s": b} for a, b in result.episodes()],
        "intruders": [
            {
                "id": ids[j],
                "scenario_id": b.id,
                "min_separation_m": float(sep[j]),
                "protected_radius_m": float(radius[j]),
            }
            for j, b in enumerate(result.mock.config.scenario.intruders)
        ],
        "vehicle_time_s": result.mock.t_s,
        "wall_time_s": result.wall_s,
        "setpoints_sent": result.daemon.setpoints_sent,
        "statustext": result.daemon.statustexts,
        **_fixed_wing(result, airframe),
    }


def _fixed_wing(result: LiveResult, airframe: AirframeLog | None) -> dict:
    if airframe is None or not airframe.rows:
        return {}
    lim = result.mock.config.scenario.limits
    episodes = result.episodes()
    figures = airframe.figures(episodes[0][0] if episodes else 0.0)
    figures["airspeed_limits_m_s"] = [lim.min_speed_m_s, lim.max_speed_m_s]
    figures["bank_limit_deg"] = math.degrees(result.mock.config.airframe.max_bank_rad)
    return {"fixed_wing": figures}


def table(s: dict) -> str:
    yes = {True: "yes", False: "no"}
    rows = [
        ("flavour / scenario", f"{s['flavour']} / {s['scenario']}"),
        (
            "min separation",
            f"{s['min_separation_m']:.1f} m (protected radius "
            f"{s['protected_radius_m']:.0f} m) {'kept' if s['separation_kept'] else 'LOST'}",
        ),
        (
            "max load factor",
            f"{s['max_load_factor_g']:.2f} g while avoiding, "
            f"{s['max_load_factor_overall_g']:.2f} g in the whole flight "
            f"(limit {s['load_factor_limit_g']:.2f} g)",
        ),
        (
            "heading shift",
            ", ".join(
                f"{p['turn']} {abs(math.degrees(p['heading_shift_rad'])):.0f} deg planned"
                for p in s["planned_heading_shifts"]
            )
            + ("; " if s["planned_heading_shifts"] else "")
            + f"{math.degrees(s['heading_shift_rad']):.1f} deg flown at most",
        ),
        *_fixed_wing_rows(s.get("fixed_wing")),
        ("time avoiding", f"{s['avoiding_s']:.1f} s"),
        ("mission resumed", yes[s["mission_resumed"]]),
        ("vehicle time / wall", f"{s['vehicle_time_s']:.0f} s in {s['wall_time_s']:.1f} s"),
    ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k.ljust(w)}  {v}" for k, v in rows)


def _fixed_wing_rows(fw: dict | None) -> list[tuple[str, str]]:
    if fw is None:
        return []
    (lo, hi), (amin, amax) = fw["airspeed_m_s"], fw["airspeed_limits_m_s"]
    (hlo, hhi) = fw["altitude_m"]
    return [
        ("airspeed", f"{lo:.1f} to {hi:.1f} m/s from the take-over (limits {amin:g}-{amax:g})"),
        ("altitude", f"{hlo:.1f} to {hhi:.1f} m"),
        ("max bank", f"{fw['max_bank_deg']:.0f} deg (limit {fw['bank_limit_deg']:.0f} deg)"),
    ]


def plot(result: LiveResult, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, own, _, obs, load = result.truth.arrays()
    radius = result.protected_radius_m
    sep = result.separation_m
    fig, (ax, axl) = plt.subplots(1, 2, figsize=(14, 6), gridspec_kw={"width_ratios": [1.2, 1]})
    ax.plot(own[:, 1], own[:, 0], c="k", lw=1.2, label="ownship")
    for start, end in result.episodes():
        sel = (t >= start) & (t <= (end if end is not None else t[-1]))
        ax.plot(
            own[sel, 1],
            own[sel, 0],
            c="tab:red",
            lw=2.5,
            label="avoiding" if start == result.episodes()[0][0] else None,
        )
    for j, tid in enumerate(result.track_ids()):
        (line,) = ax.plot(obs[:, j, 1], obs[:, j, 0], lw=1, label=tid)
        i = int(np.argmin(sep[:, j]))
        ax.add_patch(
            plt.Circle(
                (obs[i, j, 1], obs[i, j, 0]), radius[j], fill=False, ls="--", color=line.get_color()
            )
        )
        ax.plot([own[i, 1], obs[i, j, 1]], [own[i, 0], obs[i, j, 0]], c="grey", lw=0.6)
        ax.annotate(f"{sep[i, j]:.0f} m", (own[i, 1], own[i, 0]), fontsize=8)
    ax.set(
        xlabel="east (m)",
        ylabel="north (m)",
        title="Trajectories; protected circles at closest approach",
    )
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)
    lim = result.mock.config.scenario.limits.max_load_factor_g
    axl.plot(t, load, label="normal load factor")
    axl.axhline(lim, c="r", ls="--", lw=0.8, label="limit")
    for start, end in result.episodes():
        axl.axvspan(start, end if end is not None else t[-1], color="tab:red", alpha=0.12)
    axl.set(xlabel="vehicle time (s)", ylabel="g", title="Load factor (avoidance shaded)")
    axl.set_ylim(0, lim * 1.25)
    axl.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


async def run_demo(flavour: str, scenario: str | None, speedup: float, out_dir: Path) -> dict:
    """Fly the demo; the summary (also written to OUT/summary.json), with the files written."""
    path = resolve_scenario(scenario)
    try:
        config = load_mock_config(path, flavour)
        daemon_config_for(config)  # the companion's reading of the same file, checked now
    except ValueError as exc:  # the mock's and the companion's scenario errors are ValueErrors
        text = str(exc)
        raise DemoError(text if str(path) in text else f"{path}: {text}") from None
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DemoError(f"--out {str(out_dir)!r}: cannot make it: {exc.strerror}") from None

    def progress(ap, daemon) -> None:
        own = ap.vehicle.pos
        seps = [float(np.linalg.norm(i.position_m - own)) for i in ap.traffic.intruders]
        print(
            f"  t={ap.t_s:6.1f} s  mode={ap.mode:<9} companion={daemon.state.state.value:<10} "
            f"closest={min(seps):7.1f} m",
            file=sys.stderr,
            flush=True,
        )

    print(
        f"angleshift demo: {config.scenario.name}, {flavour}, {speedup:g}x real time",
        file=sys.stderr,
    )
    airframe = AirframeLog() if config.airframe.frame.value == "fixed_wing" else None
    result = await fly_live(
        config,
        speedup=speedup,
        record=out_dir / "flight.tlog",
        progress=progress,
        during=None if airframe is None else airframe.record,
    )
    s = summary(result, flavour, airframe)
    s["files"] = ["flight.tlog", "summary.json"]
    try:
        plot(result, out_dir / "flight.png")
        s["files"].append("flight.png")
    except ModuleNotFoundError as exc:
        if exc.name != "matplotlib":
            raise
        print(
            "angleshift demo: no flight.png without matplotlib (pip install 'angleshift[plots]')",
            file=sys.stderr,
        )
    (out_dir / "summary.json").write_text(json.dumps(s, indent=2))
    return s
