"""``angleshift evaluate``: a Monte Carlo campaign of encounters flown with every compared logic.

The campaign is split into batches of consecutive encounter indices; each batch is drawn and
flown on its own (``companion.evaluation.campaign.run_chunk``), in this process, on a local
process pool, or on a Dask cluster. Every encounter is drawn from (seed, index) alone and the
batches are put back in index order before anything is counted, so the result is the same
whichever way it ran, byte for byte.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any, TextIO

import numpy as np

from companion.evaluation.campaign import (
    GEOMETRY_FIELDS,
    LOGICS,
    METRIC_FIELDS,
    Campaign,
    run_chunk,
)
from companion.evaluation.metrics import interval95, resampled_sums

DEFAULT_BATCH = 20
"""Encounters per batch: big enough that scheduling costs little next to flying them (about
a second of work each), small enough to spread over the cores and show progress."""


SHIFT_MEDIAN_RESAMPLES = 200
"""Resamples the heading shift's interval is taken over (a median per resample is the slow
part; the rates and ratios use them all)."""

DASK_CONNECT_TIMEOUT_S = 10.0
"""How long to try a Dask scheduler's address before giving up."""


@dataclass(frozen=True)
class Columns:
    """A finished campaign: per-encounter geometry and per-logic metric arrays, index order."""

    index: np.ndarray
    geometry: dict[str, np.ndarray]
    logics: dict[str, dict[str, np.ndarray]]

    @property
    def encounters(self) -> int:
        return int(self.index.size)


def batches(encounters: int, batch: int) -> list[list[int]]:
    """Encounter indices 0..encounters-1 in consecutive batches."""
    return [list(range(i, min(i + batch, encounters))) for i in range(0, encounters, batch)]


def merge(chunks: Iterable[dict[str, Any]]) -> Columns:
    """Put batches back together in index order."""
    parts = sorted(chunks, key=lambda c: int(c["index"][0]) if c["index"].size else -1)
    index = np.concatenate([c["index"] for c in parts])
    geometry = {f: np.concatenate([c["geometry"][f] for c in parts]) for f in GEOMETRY_FIELDS}
    logics = {
        lg: {f: np.concatenate([c["logics"][lg][f] for c in parts]) for f in METRIC_FIELDS}
        for lg in parts[0]["logics"]
    }
    return Columns(index, geometry, logics)


ProgressCallback = Callable[[int], None]
"""Called with the number of encounters just finished."""


def run_local(
    campaign: Campaign,
    seed: int,
    encounters: int,
    *,
    workers: int | None = None,
    batch: int = DEFAULT_BATCH,
    logics: Sequence[str] = LOGICS,
    progress: ProgressCallback | None = None,
) -> Columns:
    """Run the campaign here: in this process with ``workers=1``, else on a process pool of
    ``workers`` (default: every core)."""
    workers = workers or os.cpu_count() or 1
    jobs = batches(encounters, batch)
    done: list[dict[str, Any]] = []
    if workers == 1 or len(jobs) == 1:
        for job in jobs:
            done.append(run_chunk(campaign, seed, job, logics))
            if progress:
                progress(len(job))
        return merge(done)
    pool = ProcessPoolExecutor(max_workers=min(workers, len(jobs)), initializer=_worker_init)
    try:
        with _ctrl_c_held():
            futures = [pool.submit(run_chunk, campaign, seed, job, logics) for job in jobs]
        for fut in as_completed(futures):
            chunk = fut.result()
            done.append(chunk)
            if progress:
                progress(int(chunk["index"].size))
    except BaseException:
        # Ctrl-C, SIGTERM or an error: no worker may outlive the campaign it was working for.
        _stop_pool(pool)
        raise
    pool.shutdown()
    return merge(done)


@contextlib.contextmanager
def _ctrl_c_held() -> Iterator[None]:
    """Hold SIGINT back while the pool forks its workers, and take it after: a KeyboardInterrupt
    raised in the interpreter's own at-fork handlers is printed and dropped (CPython runs them
    with their exceptions ignored), so a Ctrl-C in that moment was lost and the campaign ran
    on."""
    held = {signal.SIGINT}
    before = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        if signal.SIGINT not in before:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, held)  # a held Ctrl-C is raised now


def _worker_init() -> None:
    """In each pool worker: Ctrl-C is the parent's to handle (the terminal sends it to the
    whole group), and the worker dies with its parent, however the parent ends."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # forked while it was held
    if sys.platform.startswith("linux"):
        import ctypes

        pr_set_pdeathsig = 1
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel what has not started and end the workers now."""
    procs = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.terminate()
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.join(timeout=2)


def run_dask(
    campaign: Campaign,
    seed: int,
    encounters: int,
    scheduler: str,
    *,
    batch: int = DEFAULT_BATCH,
    logics: Sequence[str] = LOGICS,
    progress: ProgressCallback | None = None,
    local_workers: int | None = None,
) -> Columns:
    """Run the campaign on a Dask distributed cluster at ``scheduler`` (``tcp://host:8786``),
    or on a LocalCluster started here for ``scheduler == "local"``. The workers need this
    package installed (the same version)."""
    try:
        from distributed import Client, LocalCluster
        from distributed import as_completed as dask_completed
    except ImportError:
        raise RuntimeError(
            "--dask needs the Dask distributed scheduler: pip install 'angleshift[dask]'"
        ) from None
    cluster = None
    if scheduler == "local":
        cluster = LocalCluster(
            n_workers=local_workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
        )
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout=DASK_CONNECT_TIMEOUT_S)
        except ValueError as exc:
            raise RuntimeError(
                f"--dask {scheduler!r}: not a scheduler address ({exc}); give "
                "tcp://HOST:PORT (a scheduler listens on 8786 by default) or local"
            ) from None
        except (OSError, TimeoutError) as exc:
            raise RuntimeError(
                f"--dask {scheduler}: no Dask scheduler answered within "
                f"{DASK_CONNECT_TIMEOUT_S:g} s ({type(exc).__name__}: {exc}); start one with "
                "'dask scheduler' and workers with 'dask worker ADDRESS', or use --dask local"
            ) from None
    try:
        jobs = batches(encounters, batch)
        spread = client.scatter(campaign, broadcast=True)
        futures = [
            client.submit(run_chunk, spread, seed, job, tuple(logics), pure=False) for job in jobs
        ]
        done = []
        for fut in dask_completed(futures):
            chunk = fut.result()
            done.append(chunk)
            if progress:
                progress(int(chunk["index"].size))
        return merge(done)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


# ----- the figures ------------------------------------------------------------------------


def _rate(values: np.ndarray, sums: np.ndarray) -> tuple[float, list[float]]:
    """The rate of 0/1 ``values`` and its interval from their resampled ``sums``."""
    return float(values.astype(float).mean()), list(interval95(sums / values.size))


def _rate_within(values: np.ndarray, within: np.ndarray, sums: np.ndarray, within_sums: np.ndarray):
    """The rate of ``values`` among the encounters ``within`` (None when there are none),
    with its interval over the same paired resamples (``sums`` of ``values & within``,
    ``within_sums`` of ``within``)."""
    if not within.any():
        return None, [None, None]
    v, w = values.astype(float) * within, within.astype(float)
    with np.errstate(divide="ignore", invalid="ignore"):
        boot = sums / within_sums
    boot = boot[np.isfinite(boot)]
    return float(v.sum() / w.sum()), list(interval95(boot)) if boot.size else [None, None]


def _ratio(num: np.ndarray, den: np.ndarray, num_sums: np.ndarray, den_sums: np.ndarray):
    n, d = num.astype(float), den.astype(float)
    if d.sum() == 0:
        return None, [None, None]
    size = num.size
    with np.errstate(divide="ignore", invalid="ignore"):
        boot = (num_sums / size) / (den_sums / size)
    return float(n.mean() / d.mean()), list(interval95(boot))


def _quantiles(values: np.ndarray) -> dict[str, float | None]:
    if values.size == 0:
        return {"median": None, "p95": None, "max": None}
    return {
        "median": float(np.median(values)),
        "p95": float(np.percentile(values, 95)),
        "max": float(values.max()),
    }


def _median(values: np.ndarray) -> float | None:
    return float(np.median(values)) if values.size else None


def summarise(
    cols: Columns, campaign: Campaign, seed: int, resamples: int = 1000
) -> dict[str, Any]:
    """The campaign's figures per logic, with 95 % bootstrap intervals (paired over
    encounters: the same resampled encounters for every logic)."""
    n = cols.encounters
    limit = campaign.model.limits.max_load_factor_g
    feasible = cols.geometry["feasible"].astype(bool)
    risk_key = "small_nmac" if campaign.risk_volume == "small_uas" else "nmac"
    # The reference is the unequipped pair (the ownship on its course, the intruders as
    # scripted, equipped ones flying straight): the "unequipped" logic itself when no
    # intruder is equipped.
    g = cols.geometry
    ref = {
        "nmac": g["pair_nmac"],
        "small_nmac": g["pair_small_nmac"],
        "min_clearance_m": g["pair_min_clearance_m"],
    }
    ref_los = ref["min_clearance_m"] < 0.0
    # Every interval is over the same resamples: one pass over them sums every 0/1 column the
    # rates and ratios need, and takes the heading shift's median in the first few.
    columns: list[np.ndarray] = [feasible, ref[risk_key], ref_los]
    rows: dict[str, dict[str, int]] = {}
    for lg, m in cols.logics.items():
        los = m["min_clearance_m"] < 0.0
        wanted = {
            "nmac": m["nmac"],
            "small_nmac": m["small_nmac"],
            "los": los,
            "los_feasible": los & feasible,
            "risk": m[risk_key],
            "induced": los & ~ref_los,
        }
        rows[lg] = {}
        for key, values in wanted.items():
            rows[lg][key] = len(columns)
            columns.append(values)
    shift_boot: dict[str, list[float]] = {lg: [] for lg in cols.logics}

    def shift_medians(number: int, draw: np.ndarray) -> None:
        if number < SHIFT_MEDIAN_RESAMPLES:
            for lg, m in cols.logics.items():
                picked = draw[m["alerted"].astype(bool)[draw]]
                if picked.size:
                    shift_boot[lg].append(float(np.median(m["heading_shift_rad"][picked])))

    sums = resampled_sums(
        np.vstack([np.asarray(c, dtype=np.float64) for c in columns]),
        resamples,
        seed,
        shift_medians,
    ).T
    out: dict[str, Any] = {}
    for lg, m in cols.logics.items():
        r = {key: sums[i] for key, i in rows[lg].items()}
        los = m["min_clearance_m"] < 0.0
        alerted = m["alerted"].astype(bool)
        nmac, nmac_ci = _rate(m["nmac"], r["nmac"])
        small, small_ci = _rate(m["small_nmac"], r["small_nmac"])
        los_rate, los_ci = _rate(los, r["los"])
        # Among the encounters some manoeuvre within the limits could have kept clear.
        los_feasible, los_feasible_ci = _rate_within(los, feasible, r["los_feasible"], sums[0])
        entry: dict[str, Any] = {
            "nmac_rate": nmac,
            "nmac_rate_ci95": nmac_ci,
            "small_uas_nmac_rate": small,
            "small_uas_nmac_rate_ci95": small_ci,
            "los_rate": los_rate,
            "los_rate_ci95": los_ci,
            "los_rate_feasible": los_feasible,
            "los_rate_feasible_ci95": los_feasible_ci,
        }
        rr, rr_ci = _ratio(m[risk_key], ref[risk_key], r["risk"], sums[1])
        lr, lr_ci = _ratio(los, ref_los, r["los"], sums[2])
        unnecessary = alerted & ~ref_los
        induced, induced_ci = _rate(los & ~ref_los, r["induced"])
        load = m["max_load_factor_g"][alerted]
        shift = m["heading_shift_rad"][alerted]
        boot_shift = shift_boot[lg]
        entry.update(
            {
                "risk_ratio": rr,
                "risk_ratio_ci95": rr_ci,
                "induced_los_rate": induced,
                "induced_los_rate_ci95": induced_ci,
                "los_risk_ratio": lr,
                "los_risk_ratio_ci95": lr_ci,
                "min_separation_m": _quantiles(m["min_separation_m"]),
                "max_load_factor_g": _quantiles(load),
                "max_applied_load_factor_g": _quantiles(m["max_applied_load_factor_g"][alerted]),
                "over_limit_fraction": float((load > limit * (1 + 1e-9)).mean())
                if load.size
                else 0.0,
                "median_heading_shift_rad": _median(shift),
                "median_heading_shift_rad_ci95": list(interval95(np.array(boot_shift)))
                if boot_shift
                else [None, None],
                "altitude_change_m": _quantiles(m["altitude_change_m"][alerted]),
                "median_path_length_increase_m": _median(m["path_length_increase_m"][alerted]),
                "max_jerk_m_s3": _quantiles(m["max_jerk_m_s3"][alerted]),
                "mean_turn_reversals": float(m["turn_reversals"][alerted].mean())
                if alerted.any()
                else 0.0,
                "median_avoiding_s": _median(m["avoiding_s"][alerted]),
                "alert_rate": float(alerted.mean()),
                "unnecessary_alert_fraction": float(unnecessary.sum() / alerted.sum())
                if alerted.any()
                else 0.0,
                "handed_back_fraction": float(m["handed_back"][alerted].mean())
                if alerted.any()
                else None,
            }
        )
        out[lg] = entry
    return {
        "campaign": campaign.name,
        "encounters": n,
        "seed": seed,
        "load_factor_limit_g": limit,
        "protected_radius_m": campaign.model.protected_radius_m,
        "risk_ratio_volume": campaign.risk_volume,
        "sensor": campaign.model.sensor.name,
        # What the receiver assumed of the reports (0 and 0: taken as exact).
        "receiver_position_sigma_m": campaign.model.avoidance.tracks.position_sigma_m,
        "receiver_velocity_sigma_m_s": campaign.model.avoidance.tracks.velocity_sigma_m_s,
        "intruders_manoeuvring": campaign.model.manoeuvres.share,
        "intruders_equipped": campaign.model.equipped_share,
        "feasible_fraction": float(feasible.mean()) if n else None,
        "bootstrap_resamples": resamples,
        "logics": out,
    }


def rounded(value: Any, digits: int = 6) -> Any:
    """The summary with floats to ``digits`` significant digits and NaN as None: what the JSON
    carries, so that it is the same text on every machine."""
    if isinstance(value, dict):
        return {k: rounded(v, digits) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [rounded(v, digits) for v in value]
    if isinstance(value, float | np.floating):
        f = float(value)
        if not math.isfinite(f):
            return None
        return float(f"{f:.{digits}g}")
    if isinstance(value, np.integer):
        return int(value)
    return value


# ----- the table --------------------------------------------------------------------------

_ROWS: tuple[tuple[str, Callable[[dict], Any], str], ...] = (
    ("NMAC rate (500 ft / 100 ft)", lambda e: e["nmac_rate"], "pct_ci:nmac_rate"),
    ("small-UAS NMAC rate", lambda e: e["small_uas_nmac_rate"], "pct_ci:small_uas_nmac_rate"),
    ("loss of separation rate", lambda e: e["los_rate"], "pct_ci:los_rate"),
    (
        "  among the feasible",
        lambda e: e["los_rate_feasible"],
        "pct_ci:los_rate_feasible",
    ),
    ("induced losses", lambda e: e["induced_los_rate"], "pct_ci:induced_los_rate"),
    ("risk ratio", lambda e: e["risk_ratio"], "num:3"),
    ("LoS risk ratio", lambda e: e["los_risk_ratio"], "num:3"),
    ("min separation median (m)", lambda e: e["min_separation_m"]["median"], "num:1"),
    ("max load factor median (g)", lambda e: e["max_load_factor_g"]["median"], "num:3"),
    ("max load factor p95 (g)", lambda e: e["max_load_factor_g"]["p95"], "num:3"),
    ("max load factor max (g)", lambda e: e["max_load_factor_g"]["max"], "num:3"),
    ("over the limit", lambda e: e["over_limit_fraction"], "pct"),
    ("heading shift median (deg)", lambda e: e["median_heading_shift_rad"], "deg"),
    ("altitude change p95 (m)", lambda e: e["altitude_change_m"]["p95"], "num:1"),
    ("path length increase median (m)", lambda e: e["median_path_length_increase_m"], "num:1"),
    ("max jerk median (m/s^3)", lambda e: e["max_jerk_m_s3"]["median"], "num:1"),
    ("turn reversals (mean)", lambda e: e["mean_turn_reversals"], "num:2"),
    ("time avoiding median (s)", lambda e: e["median_avoiding_s"], "num:1"),
    ("alert rate", lambda e: e["alert_rate"], "pct"),
    ("unnecessary alerts", lambda e: e["unnecessary_alert_fraction"], "pct"),
    ("handed back", lambda e: e["handed_back_fraction"], "pct"),
)


def _cell(value: Any, fmt: str, entry: dict) -> str:
    if value is None:
        return "-"
    kind, _, arg = fmt.partition(":")
    if kind == "pct":
        return f"{100 * value:.1f}%"
    if kind == "pct_ci":
        lo, hi = entry[f"{arg}_ci95"]
        if lo is None:
            return f"{100 * value:.2f}%"
        return f"{100 * value:.2f}% [{100 * lo:.2f},{100 * hi:.2f}]"
    if kind == "deg":
        return f"{math.degrees(value):.1f}"
    return f"{value:.{int(arg)}f}"


def format_table(summary: dict[str, Any]) -> str:
    """The comparison as a fixed-width table: one column per logic."""
    logics = list(summary["logics"])
    rows = [["", *logics]]
    for label, get, fmt in _ROWS:
        rows.append(
            [
                label,
                *(_cell(get(summary["logics"][lg]), fmt, summary["logics"][lg]) for lg in logics),
            ]
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = [
        f"{summary['campaign']}: {summary['encounters']} encounters, seed {summary['seed']}, "
        f"protected radius {summary['protected_radius_m']:g} m, load-factor limit "
        f"{summary['load_factor_limit_g']:g} g; 95 % bootstrap intervals in brackets; risk "
        f"ratio on the {summary['risk_ratio_volume'].replace('_', '-')} NMAC volume; load "
        "factor, shift, jerk and time over the encounters the logic acted in"
    ]
    for r in rows:
        lines.append(
            "  ".join(
                c.ljust(w) if i == 0 else c.rjust(w)
                for i, (c, w) in enumerate(zip(r, widths, strict=True))
            )
        )
    return "\n".join(lines)


class Progress:
    """How far a campaign is: a one-line bar on a terminal, else a log line every
    ``every_s`` seconds (so that a campaign run by a script or a CI job is not silent)."""

    def __init__(
        self,
        total: int,
        stream: TextIO | None = None,
        bar: bool = False,
        every_s: float = 10.0,
    ):
        self.total = total
        self.done = 0
        self.stream = stream if stream is not None else sys.stderr  # the one current now
        self.bar = bar
        self.every_s = every_s
        self.start = time.perf_counter()
        self._next_line = self.start + every_s

    def __call__(self, finished: int) -> None:
        self.done += finished
        now = time.perf_counter()
        elapsed = now - self.start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else 0.0
        if self.bar:
            width = 30
            filled = int(width * self.done / max(self.total, 1))
            self.stream.write(
                f"\r[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} "
                f"encounters {rate:.1f}/s, {left:.0f} s left "
            )
            if self.done >= self.total:
                self.stream.write("\n")
        elif now >= self._next_line and self.done < self.total:
            self._next_line = now + self.every_s
            self.stream.write(
                f"evaluate: {self.done}/{self.total} encounters, {rate:.1f}/s, {left:.0f} s left\n"
            )
        self.stream.flush()
