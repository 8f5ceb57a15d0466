"""``angleshift replay``: recorded tlogs through the same pipeline as the live daemon.

Messages are read in file order with pymavlink (MAVLink 1 and 2, robust parsing), fed to
``companion.core.pipeline.Pipeline`` (ingest -> world -> avoider: no second implementation),
and the decisions are reported. What-if (default): what the service would decide on that flight with
the given configuration. Audit: also compare what the service recorded then (its setpoints and
STATUSTEXT) with what it decides now.
"""

from __future__ import annotations

import math
import sys
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.avoider import Action, Decision, State
from companion.core.pipeline import READS, Pipeline
from companion.offline.tlog_index import TlogIndex, use_mavlink2
from companion.service.config import CompanionConfig, core_config
from guidance.frames import G_M_S2

AUDITED = frozenset({"SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET", "STATUSTEXT"})
"""What an audit reads beyond the pipeline's messages: the service's own setpoints and texts."""


class ReplayError(Exception):
    """The file is not a readable tlog."""


@dataclass
class Episode:
    start_s: float
    threat: str
    direction: str
    heading_shift_rad: float
    end_s: float | None = None
    min_separation_m: float = math.inf
    max_load_factor_g: float = 0.0
    predicted_peak_load_factor_g: float | None = None
    recorded_load: bool = False
    """Whether max_load_factor_g was measured on the vehicle flying the service's setpoints
    (else it is the planned peak)."""


@dataclass
class ReplayReport:
    path: str
    mode: str
    messages: int = 0
    bad_frames: int = 0
    by_type: Counter = field(default_factory=Counter)
    duration_s: float = 0.0
    vehicle_duration_s: float = 0.0
    vehicle: dict = field(default_factory=dict)
    tracks_seen: set = field(default_factory=set)
    alerts: int = 0
    episodes: list[Episode] = field(default_factory=list)
    decisions: list[Decision] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    own_t: list[float] = field(default_factory=list)
    own_pos: list[np.ndarray] = field(default_factory=list)
    track_pos: dict = field(default_factory=dict)
    load_g: list[float] = field(default_factory=list)
    audit: dict | None = None
    wall_s: float = 0.0

    def to_json(self) -> dict:
        return {
            "path": self.path,
            "mode": self.mode,
            "messages": self.messages,
            "bad_frames": self.bad_frames,
            "duration_s": self.duration_s,
            "vehicle_duration_s": self.vehicle_duration_s,
            "vehicle": self.vehicle,
            "tracks_seen": sorted(self.tracks_seen),
            "alerts": self.alerts,
            "episodes": [
                {
                    "start_s": e.start_s,
                    "end_s": e.end_s,
                    "threat": e.threat,
                    "direction": e.direction,
                    "heading_shift_rad": e.heading_shift_rad,
                    "min_separation_m": None
                    if math.isinf(e.min_separation_m)
                    else e.min_separation_m,
                    "max_load_factor_g": e.max_load_factor_g,
                    "predicted_peak_load_factor_g": e.predicted_peak_load_factor_g,
                }
                for e in self.episodes
            ],
            "notes": self.notes,
            "message_counts": dict(self.by_type.most_common()),
            "audit": self.audit,
            "ticks": len(self.decisions),
            "timeline": [d.summary() for d in self.decisions],
        }


def _check(path: Path) -> None:
    """Raise ReplayError unless ``path`` is a non-empty file this process can read."""
    if not path.exists():
        raise ReplayError(f"{path}: no such file")
    if not path.is_file():
        raise ReplayError(f"{path}: not a file")
    try:
        with path.open("rb") as f:
            head = f.read(64)
    except OSError as exc:
        raise ReplayError(f"{path}: cannot read it: {exc.strerror}") from None
    if not head:
        raise ReplayError(f"{path}: empty file, not a tlog")


def _sequential(path: Path):
    """pymavlink's tlog reader on ``path`` (robust parsing), opened as a tlog whatever the
    file is named: ``mavlink_connection`` picks a reader by the path's spelling (a name with a
    colon is a socket, ``.bin`` a DataFlash log, anything under a ``/bin/`` directory a
    program it runs)."""
    use_mavlink2()
    try:
        return mavutil.mavlogfile(str(path), robust_parsing=True)
    except Exception as exc:
        raise ReplayError(f"{path}: pymavlink cannot open it: {exc}") from None


def _stream(
    log, size: int, report: ReplayReport
) -> Iterator[tuple[str, float | None, object, int]]:
    """Every frame through pymavlink's robust parser, in file order: (type name, recorder
    time s, message, where it ends); for a file the frame index cannot lay out."""
    while True:
        try:
            msg = log.recv_msg()
        except Exception as exc:  # pymavlink on a mangled file: keep what was read
            report.notes.append(f"stopped reading at a frame pymavlink could not decode: {exc}")
            return
        if msg is None:
            if log.f.tell() >= size:
                return
            continue
        yield msg.get_type(), getattr(msg, "_timestamp", None), msg, log.f.tell()


def replay(
    path: str | Path,
    config: CompanionConfig | None = None,
    audit: bool = False,
    progress: bool = False,
    indexed: bool = True,
) -> ReplayReport:
    """Replay a tlog; raises ReplayError only for a file that is not a readable tlog.

    ``indexed``: read through the frame index (``TlogIndex``: frames of types the pipeline
    does not read are counted and CRC-checked, not decoded) where the file allows it; False
    reads every frame through pymavlink's robust parser, as for a damaged file."""
    path = Path(path)
    cfg = config or CompanionConfig()
    _check(path)
    size = max(path.stat().st_size, 1)
    report = ReplayReport(str(path), "audit" if audit else "what-if")
    pipe = Pipeline(core_config(cfg))
    t_first = t_last = None
    backwards = 0
    vt_spans: list[list[float]] = []
    reboots = 0
    recorded_setpoints: list[tuple[float, tuple]] = []
    recorded_texts: list[tuple[float, str]] = []
    episode: Episode | None = None
    last_vel: tuple[float, np.ndarray] | None = None
    read_to = 0
    """Where the last whole message ended in the file (bytes)."""
    wall0 = time.monotonic()
    next_progress = wall0 + 1.0
    wanted = READS | AUDITED if audit else READS
    index = TlogIndex.open(path) if indexed else None
    log = _sequential(path) if index is None else None
    frames = index.frames(wanted) if index is not None else _stream(log, size, report)
    try:
        for name, ts, msg, end in frames:
            if name == "BAD_DATA" or name.startswith("UNKNOWN"):
                report.bad_frames += 1
                continue
            read_to = end
            report.messages += 1
            report.by_type[name] += 1
            if ts is not None:
                if t_last is not None and ts < t_last:
                    backwards += 1
                t_first = ts if t_first is None else min(t_first, ts)
                t_last = ts if t_last is None else max(t_last, ts)
            if ts is not None and pipe.clock.t_s is not None:
                # Time passes between messages as it did live: a gap in the log is a silence.
                for decision in pipe.tick(pipe.clock.now(ts)).decisions:
                    report.decisions.append(decision)
                    episode = _episode_step(report, episode, decision, pipe)
            if progress and time.monotonic() > next_progress:
                frac = min(end / size, 1.0)
                bar = "#" * int(frac * 30)
                print(
                    f"\r  replay [{bar:<30}] {frac:4.0%} {report.messages} messages",
                    end="",
                    file=sys.stderr,
                    flush=True,
                )
                next_progress += 0.25
            if msg is None:
                continue  # a type the pipeline does not read (left undecoded): it changes nothing
            if audit and msg.get_srcComponent() == cfg.connection.component_id:
                if name in ("SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET"):
                    recorded_setpoints.append((pipe.clock.now(ts), (name,)))
                elif name == "STATUSTEXT":
                    recorded_texts.append((pipe.clock.now(ts), msg.text))
            before = pipe.clock.t_s
            own_before = pipe.world.ownship
            out = pipe.feed(msg, ts)
            now_v = pipe.clock.t_s
            if now_v is not None and (
                before is None or pipe.clock.reboots > reboots or not vt_spans
            ):
                vt_spans.append([now_v, now_v])
                reboots = pipe.clock.reboots
            elif now_v is not None:
                vt_spans[-1][1] = now_v
            if name in ("ADSB_VEHICLE", "GLOBAL_POSITION_INT"):
                report.tracks_seen.update(pipe.world.tracks)
            own = pipe.world.ownship
            if own is not None and own is not own_before:
                report.own_t.append(own.t_s)
                report.own_pos.append(own.position_m.copy())
                g = 0.0
                if last_vel is not None and own.t_s - last_vel[0] > 1e-3:
                    acc = (own.velocity_m_s - last_vel[1]) / (own.t_s - last_vel[0])
                    v = own.velocity_m_s
                    sp = float(np.linalg.norm(v))
                    n = acc - (acc @ v) / sp**2 * v if sp > 0.5 else acc
                    g = float(np.linalg.norm(n)) / G_M_S2
                last_vel = (own.t_s, own.velocity_m_s.copy())
                report.load_g.append(g)
                for tid, tr in pipe.world.tracks.items():
                    report.track_pos.setdefault(tid, []).append(
                        (own.t_s, tr.position_m + tr.velocity_m_s * max(own.t_s - tr.t_s, 0))
                    )
            for decision in out.decisions:
                report.decisions.append(decision)
                episode = _episode_step(report, episode, decision, pipe)
    finally:
        if index is not None:
            index.close()
        if log is not None:
            log.close()
    if progress and time.monotonic() - wall0 > 1.0:
        print(file=sys.stderr)
    report.wall_s = time.monotonic() - wall0
    if report.messages == 0:
        raise ReplayError(
            f"{path}: no MAVLink message in it ({report.bad_frames} bad frames): not a tlog"
        )
    report.duration_s = (t_last - t_first) if t_first is not None else 0.0
    report.vehicle_duration_s = sum(b - a for a, b in vt_spans)
    hb = pipe.last_heartbeat
    if hb is not None:
        report.vehicle = {
            "type": mav.enums["MAV_TYPE"][hb.mav_type].name,
            "autopilot": mav.enums["MAV_AUTOPILOT"][hb.autopilot].name,
            "flavour": hb.flavour,
            "system_id": hb.system_id,
        }
    else:
        report.notes.append("no autopilot heartbeat: the vehicle is unknown")
    if 0 < read_to < size:
        report.notes.append(
            f"the log ends with {size - read_to} bytes that are not a whole message (cut short?)"
        )
    if report.bad_frames:
        report.notes.append(
            f"skipped {report.bad_frames} bad frames (CRC errors, garbage, "
            "truncated or unknown messages)"
        )
    if backwards:
        report.notes.append(
            f"tlog timestamps went backwards {backwards} times (kept in file order)"
        )
    if len(vt_spans) > 1:
        report.notes.append(f"the vehicle clock restarted {len(vt_spans) - 1} times (reboots)")
    if not report.own_t:
        report.notes.append(
            "no usable ownship position (GLOBAL_POSITION_INT of the autopilot): no decisions"
        )
    if not report.tracks_seen:
        report.notes.append("no traffic (ADSB_VEHICLE or other systems' positions)")
    rejected = pipe.ingest.stats.rejected
    if rejected:
        top = ", ".join(
            f"{m}.{f}: {n}" for (m, f), n in sorted(rejected.items(), key=lambda kv: -kv[1])[:5]
        )
        report.notes.append(f"rejected values: {top}")
    if episode is not None and episode.end_s is None:
        report.notes.append(f"the log ends during an avoidance of {episode.threat}")
    if audit:
        report.audit = _audit(report, recorded_setpoints, recorded_texts)
    return report


def _episode_step(report: ReplayReport, ep: Episode | None, d: Decision, pipe: Pipeline):
    if d.action is Action.ANNOUNCE:
        report.alerts += 1
    if d.action is Action.TAKE_OVER and d.plan is not None:
        ep = Episode(d.t_s, d.plan.track_id, d.plan.turn_word, abs(d.plan.heading_shift_rad))
        if d.plan.synthesis is not None:
            ep.predicted_peak_load_factor_g = d.plan.synthesis.predicted_peak_load_factor_g
        report.episodes.append(ep)
    if ep is not None and ep.end_s is None:
        own = pipe.world.ownship
        tr = pipe.world.tracks.get(ep.threat)
        if own is not None and tr is not None:
            pos = tr.position_m + tr.velocity_m_s * max(d.t_s - tr.t_s, 0.0)
            ep.min_separation_m = min(
                ep.min_separation_m, float(np.linalg.norm(pos - own.position_m))
            )
        if report.load_g and pipe.is_companion_mode(pipe.mode):
            # The load factor the vehicle pulled while it flew the service's setpoints (the
            # autopilot's own turns before and after are not the service's).
            ep.max_load_factor_g = max(ep.max_load_factor_g, report.load_g[-1])
            ep.recorded_load = True
        if d.state in (State.CLEAR, State.YIELDED, State.SUSPENDED) or d.action is Action.STOP:
            ep.end_s = d.t_s
            if not ep.recorded_load and ep.predicted_peak_load_factor_g is not None:
                # Recorded without the service (what-if): what it would have pulled.
                ep.max_load_factor_g = ep.predicted_peak_load_factor_g
            return None
    return ep


def _audit(report: ReplayReport, setpoints, texts) -> dict:
    """Compare what the service recorded with what it decides now."""
    commanding_now = [d.t_s for d in report.decisions if d.velocity_cmd_m_s is not None]

    def spans(times, gap=1.0):
        out = []
        for t in times:
            if out and t - out[-1][1] <= gap:
                out[-1][1] = t
            else:
                out.append([t, t])
        return out

    rec = spans([t for t, _ in setpoints])
    now = spans(commanding_now)
    differences = []
    for a, b in rec:
        if not any(x <= b + 1.0 and y >= a - 1.0 for x, y in now):
            differences.append(f"recorded setpoints {a:.1f}-{b:.1f} s: the replay does not command")
    for a, b in now:
        if not any(x <= b + 1.0 and y >= a - 1.0 for x, y in rec):
            differences.append(f"the replay commands {a:.1f}-{b:.1f} s: nothing was recorded")
    return {
        "recorded_setpoints": len(setpoints),
        "recorded_statustext": [t for _, t in texts],
        "recorded_commanding_spans_s": rec,
        "replay_commanding_spans_s": now,
        "differences": differences,
        "agree": not differences,
    }


def format_summary(r: ReplayReport) -> str:
    v = r.vehicle
    lines = [
        f"replay ({r.mode}): {r.path}",
        f"  messages {r.messages}, bad frames {r.bad_frames}; duration {r.duration_s:.1f} s "
        f"(recorder clock), {r.vehicle_duration_s:.1f} s of vehicle time",
        f"  vehicle: {v.get('type', 'unknown')} / {v.get('autopilot', 'unknown')}",
        f"  tracks seen: {len(r.tracks_seen)}"
        + (
            f" ({', '.join(sorted(r.tracks_seen)[:8])}{'...' if len(r.tracks_seen) > 8 else ''})"
            if r.tracks_seen
            else ""
        ),
        f"  alerts: {r.alerts}, avoidance episodes: {len(r.episodes)}",
    ]
    for e in r.episodes:
        end = f"{e.end_s:.1f}" if e.end_s is not None else "end of log"
        sep = "-" if math.isinf(e.min_separation_m) else f"{e.min_separation_m:.1f} m"
        pk = (
            ""
            if e.predicted_peak_load_factor_g is None
            else f", planned peak {e.predicted_peak_load_factor_g:.2f} g"
        )
        lines.append(
            f"    {e.start_s:.1f}-{end} s: {e.threat}, {e.direction}, heading shift "
            f"{math.degrees(e.heading_shift_rad):.1f} deg, closest {sep}, max load factor "
            f"{e.max_load_factor_g:.2f} g{pk}"
        )
    if r.audit is not None:
        a = r.audit
        lines.append(
            f"  audit: {'agrees' if a['agree'] else 'DIFFERS'} "
            f"({a['recorded_setpoints']} recorded setpoints)"
        )
        lines += [f"    {x}" for x in a["differences"]]
    lines += [f"  note: {n}" for n in r.notes]
    return "\n".join(lines)


def write_csv(r: ReplayReport, path: Path) -> None:
    import csv

    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            [
                "t_s",
                "state",
                "event",
                "action",
                "threat",
                "cpa_distance_m",
                "cpa_time_s",
                "vn_cmd_m_s",
                "ve_cmd_m_s",
                "vd_cmd_m_s",
                "phase",
                "reason",
            ]
        )
        for d in r.decisions:
            v = d.velocity_cmd_m_s if d.velocity_cmd_m_s is not None else [None] * 3
            w.writerow(
                [
                    f"{d.t_s:.3f}",
                    d.state.value,
                    d.event.value,
                    d.action.value,
                    d.threat_id or "",
                    d.cpa_distance_m or "",
                    d.cpa_time_s or "",
                    *(("" if x is None else f"{x:.4f}") for x in v),
                    d.phase,
                    d.reason,
                ]
            )


def plot(r: ReplayReport, path: Path, radius_m: float, load_limit_g: float | None = None) -> None:
    """Trajectories with protected circles at closest approach, and the load factor and
    heading with the avoidance episodes shaded, the limit drawn; legends on both."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(14, 6), gridspec_kw={"width_ratios": [1.2, 1]})
    t = np.array(r.own_t)
    if r.own_pos:
        own = np.array(r.own_pos)
        ax.plot(own[:, 1], own[:, 0], c="k", lw=1.2, label="ownship")
        for e in r.episodes:
            sel = (t >= e.start_s) & (t <= (e.end_s if e.end_s is not None else t[-1]))
            ax.plot(own[sel, 1], own[sel, 0], c="tab:red", lw=2.5)
    for tid, pts in list(r.track_pos.items())[:30]:
        arr = np.array([p for _, p in pts])
        (line,) = ax.plot(arr[:, 1], arr[:, 0], lw=0.8, label=tid)
        if r.own_pos:
            tt = np.array([x for x, _ in pts])
            own_at = np.array(
                [r.own_pos[int(np.searchsorted(t, x).clip(0, len(t) - 1))] for x in tt]
            )
            i = int(np.argmin(np.linalg.norm(arr - own_at, axis=1)))
            ax.add_patch(
                plt.Circle(
                    (arr[i, 1], arr[i, 0]), radius_m, fill=False, ls="--", color=line.get_color()
                )
            )
    ax.set(
        xlabel="east (m)",
        ylabel="north (m)",
        title="Ownship and tracks (local NED), "
        "protected circles at closest approach; avoidance in red",
    )
    ax.title.set_fontsize(9)
    ax.set_aspect("equal", adjustable="datalim")
    if r.track_pos or r.own_pos:
        ax.legend(fontsize=7, loc="best")
    if len(t):
        ax2.plot(t, r.load_g, label="normal load factor (g)")
        if load_limit_g is not None:
            ax2.axhline(load_limit_g, c="r", ls="--", lw=0.8, label="load factor limit")
        ax3 = ax2.twinx()
        own = np.array(r.own_pos)
        vel = np.gradient(own[:, :2], t, axis=0) if len(t) > 2 else np.zeros((len(t), 2))
        heading = np.degrees(np.arctan2(vel[:, 1], vel[:, 0]))
        heading[np.hypot(vel[:, 0], vel[:, 1]) < 0.5] = np.nan  # no heading in a hover
        ax3.plot(t, heading, c="tab:green", lw=0.8, label="heading (deg)")
        ax3.set_ylabel("heading (deg)")
        lines = ax2.get_legend_handles_labels()
        more = ax3.get_legend_handles_labels()
        ax2.legend(lines[0] + more[0], lines[1] + more[1], fontsize=7, loc="upper left")
    for e in r.episodes:
        ax2.axvspan(
            e.start_s,
            e.end_s if e.end_s is not None else (t[-1] if len(t) else e.start_s),
            color="tab:red",
            alpha=0.15,
        )
    ax2.set(xlabel="vehicle time (s)", ylabel="g", title="Load factor and heading; episodes shaded")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
