"""Soak: one daemon against the mock autopilot for an hour of vehicle time (by default at 10x),
an encounter every 90 vehicle seconds among 200 background tracks (benchmarks/harness.py).

Printed: encounters, how many kept separation (on the mock's own positions against the
protected radius), the closest, the daemon's stops, the resident set size (RSS) after the
first encounter and at the end, and the CPU share of the process (mock, relay and daemon) and
of the daemon's own work. Targets: every encounter clear, RSS growth under 5 MB.

    .venv/bin/python benchmarks/soak.py                 # one hour at 10x (6 minutes)
    .venv/bin/python benchmarks/soak.py --minutes 5     # a short run
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import math
import resource
import sys
import time
from pathlib import Path

from harness import PROTECTED_M, Harness


def rss_mb() -> float:
    """The resident set size of this process, MB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return math.nan


async def run(args) -> int:
    logging.basicConfig(level=logging.ERROR)
    end_s = args.minutes * 60.0
    async with Harness(args.minutes, args.speedup, args.flavour, args.background, args.every) as h:
        wall0, cpu0 = time.monotonic(), time.process_time()
        rss = {"start": rss_mb(), "first": None}
        next_print = [300.0]

        def each_second() -> None:
            t = h.mock.t_s
            if rss["first"] is None and h.finished():
                rss["first"] = rss_mb()
            if t >= next_print[0]:
                next_print[0] += 300.0
                print(
                    f"  {t / 60:5.1f} min: {len(h.finished())} encounters, "
                    f"{len(h.kept())} clear, RSS {rss_mb():.1f} MB",
                    flush=True,
                )

        await h.fly(lambda: h.mock.t_s >= end_s, each_second)
        wall = time.monotonic() - wall0
        cpu = time.process_time() - cpu0
        done, kept, d = h.finished(), h.kept(), h.daemon
    rss_end = rss_mb()
    base = rss["first"] if rss["first"] is not None else rss["start"]
    closest = min((e.closest_m for e in done), default=math.nan)
    print(f"soak: {args.minutes:g} min of vehicle time at {args.speedup:g}x, {args.flavour}")
    print(
        f"  wall {wall:.0f} s; {args.background} background tracks, an intruder every "
        f"{args.every:g} s"
    )
    print(
        f"  encounters: {len(done)}, kept separation: {len(kept)} "
        f"(closest {closest:.1f} m, protected {PROTECTED_M:g} m)"
    )
    print(
        f"  decisions {d.decisions_made}, setpoints {d.setpoints_sent}, traffic shed "
        f"{d.pipeline.shed}, tracks {len(d.world.tracks)}, evicted {d.world.evicted}"
    )
    print(
        f"  RSS: {rss['start']:.1f} MB at start, {base:.1f} MB after the first encounter, "
        f"{rss_end:.1f} MB at the end: growth {rss_end - base:+.1f} MB"
    )
    print(
        f"  CPU: {100 * cpu / wall:.0f}% of one core for mock, relay and daemon; the "
        f"daemon's own work {100 * d._busy_s / wall:.0f}%; max RSS "
        f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB"
    )
    ok = len(kept) == len(done) and rss_end - base < 5.0
    print("  targets met" if ok else "  TARGETS MISSED")
    return 0 if ok else 1


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=60.0, help="vehicle minutes (default 60)")
    p.add_argument("--speedup", type=float, default=10.0)
    p.add_argument("--every", type=float, default=90.0, help="vehicle s between encounters")
    p.add_argument("--background", type=int, default=200, help="far tracks")
    p.add_argument("--flavour", choices=("px4", "ardupilot"), default="px4")
    return asyncio.run(run(p.parse_args()))


if __name__ == "__main__":
    sys.exit(main())
