"""Throughput of ``angleshift evaluate``: encounters per second (each flown with all six logics)
in one process, on a local process pool of every core, and on a Dask LocalCluster of as many
workers. The ratios to the single process are what carries over to another machine.
"""

from __future__ import annotations

import os
import sys
import time

import figures

from companion.evaluation.campaign import load_campaign
from companion.evaluation.evaluate import DEFAULT_BATCH, rounded, run_dask, run_local, summarise

ENCOUNTERS = int(os.environ.get("BENCH_EVALUATE_ENCOUNTERS", "120"))
SEED = 1


def main() -> None:
    campaign = load_campaign("small-uas")
    cores = os.cpu_count() or 1
    print(__doc__.strip().splitlines()[0])
    print(
        f"{ENCOUNTERS} small-uas encounters x 6 logics, batches of {DEFAULT_BATCH}, {cores} cores"
    )
    runs = {}
    for name, fn in (
        ("1 process", lambda: run_local(campaign, SEED, ENCOUNTERS, workers=1)),
        (f"process pool ({cores})", lambda: run_local(campaign, SEED, ENCOUNTERS)),
        (
            f"Dask LocalCluster ({cores})",
            lambda: run_dask(campaign, SEED, ENCOUNTERS, "local", local_workers=cores),
        ),
    ):
        t0 = time.perf_counter()
        cols = fn()
        elapsed = time.perf_counter() - t0
        runs[name] = (elapsed, summarise(cols, campaign, SEED, resamples=50))
    base = ENCOUNTERS / runs["1 process"][0]
    print(f"{'where':>24} {'seconds':>8} {'encounters/s':>13} {'vs 1 process':>13}")
    for name, (elapsed, _) in runs.items():
        rate = ENCOUNTERS / elapsed
        print(f"{name:>24} {elapsed:>8.1f} {rate:>13.2f} {rate / base:>12.2f}x")
    figures.record("evaluate, every core", ENCOUNTERS / runs[f"process pool ({cores})"][0])
    texts = {rounded(s)["logics"]["angleshift"]["los_rate"] for _, s in runs.values()}
    same = len({str(rounded(s)) for _, s in runs.values()}) == 1
    print(f"results identical across the three: {same} (angleshift LoS rate {texts})")
    if not same:
        sys.exit(1)


if __name__ == "__main__":
    main()
