"""Replay rate: messages per second through the whole pipeline, against a bare pymavlink read
of the same file, and as a multiple of the flight's real duration. The ratio to the bare read
is recorded for the SITL log (``arducopter_sitl_guided_adsb_speedup1``) and for a log with an
avoidance (the demo's ``demo-out/flight.tlog``: run ``make demo`` first); "warm" is the ratio
of a second replay in the same process, once the compiled kernels are loaded."""

from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

import figures
from pymavlink import mavutil

from companion.offline.replay import replay

ROOT = Path(__file__).resolve().parents[1]
CANDIDATES = [
    ROOT.parent / "shared" / "tlogs" / "arducopter_sitl_guided_adsb_speedup1.tlog",
    ROOT / "demo-out" / "flight.tlog",
]


def bare_read(path: Path) -> tuple[int, float]:
    t0 = time.perf_counter()
    log = mavutil.mavlink_connection(str(path), robust_parsing=True, dialect="ardupilotmega")
    n = 0
    size = path.stat().st_size
    while True:
        m = log.recv_msg()
        if m is None:
            if log.f.tell() >= size:
                break
            continue
        n += 1
    return n, time.perf_counter() - t0


def main() -> None:
    logging.getLogger("angleshift").setLevel(logging.ERROR)
    paths = [p for p in CANDIDATES if p.exists()] + [Path(a) for a in sys.argv[1:]]
    if not paths:
        print("bench_replay: no tlog found (run make demo, or pass a .tlog)")
        return
    print(
        f"{'log':<48} {'messages':>9} {'bare read msg/s':>16} {'replay msg/s':>13} "
        f"{'replay/bare':>11} {'warm':>6} {'x real time':>11}"
    )
    for p in paths:
        _, bare_s = bare_read(p)
        t0 = time.perf_counter()
        r = replay(p)
        rep_s = time.perf_counter() - t0
        # The same replay again in this process: the compiled kernels are loaded by now (the
        # first replay of a process loads them from the JIT cache, as `angleshift replay`
        # does at each start). The figure recorded is the first one.
        t0 = time.perf_counter()
        replay(p)
        warm_s = time.perf_counter() - t0
        if p == CANDIDATES[0]:
            figures.record("replay / bare read, SITL log", bare_s / rep_s)
        elif p == CANDIDATES[1]:
            figures.record("replay / bare read, avoidance log", bare_s / rep_s)
        print(
            f"{p.name:<48} {r.messages:>9} {r.messages / bare_s:>16.0f} "
            f"{r.messages / rep_s:>13.0f} {bare_s / rep_s:>11.2f} {bare_s / warm_s:>6.2f} "
            f"{max(r.duration_s, r.vehicle_duration_s) / rep_s:>11.1f}"
        )


if __name__ == "__main__":
    main()
