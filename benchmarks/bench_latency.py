"""The daemon's reaction latency, its longest callback and its CPU use.

Latency: from the first ADSB_VEHICLE of a threat read off the daemon's socket to the first
setpoint leaving it (``alert_confirm_s: 0``), with 0, 50, 200 and 1000 other tracks updating
at 2 Hz (positions at 10 Hz) and ``max_tracks`` raised to hold them all. The mock autopilot
runs as its own process at real time, so the CPU figure is the daemon's alone (its process time
over wall time, before the threat appears). The longest callback is the longest the daemon held
the event loop in one go (every callback timed, from READY to the first setpoint). Targets:
latency p99 <= 5 ms, no callback over 5 ms, CPU <= 5 % of a core with 200 tracks and with
1000 (``benchmarks/figures.py``).

    .venv/bin/python benchmarks/bench_latency.py          # 8 trials a row
    BENCH_LATENCY_TRIALS=20 .venv/bin/python benchmarks/bench_latency.py
"""

from __future__ import annotations

import asyncio
import logging
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import figures
import yaml

from companion.service.config import CompanionConfig
from companion.service.daemon import Daemon

THREAT_AT_S = 4.0
TRIALS = int(os.environ.get("BENCH_LATENCY_TRIALS", "8"))
BACKGROUND = tuple(
    int(n) for n in os.environ.get("BENCH_LATENCY_TRACKS", "0,50,200,1000").split(",")
)
LONGEST = [0.0]
"""The longest callback of the event loop since it was last reset, s."""


def _time_callbacks() -> None:
    """Time every callback the event loop runs (asyncio's Handle._run), keeping the longest."""
    run = asyncio.events.Handle._run

    def timed(handle) -> None:
        t0 = time.perf_counter()
        run(handle)
        LONGEST[0] = max(LONGEST[0], time.perf_counter() - t0)

    asyncio.events.Handle._run = timed  # type: ignore[method-assign]


def scenario(n_background: int) -> dict:
    intruders = [
        {"id": "THREAT", "position_m": [160, 0.5, -30], "velocity_m_s": [-8, 0, 0], "radius_m": 10}
    ]
    for i in range(n_background):
        # Far off, harmless, each reported at 2 Hz.
        intruders.append(
            {
                "id": f"BG{i}",
                "position_m": [4000 + 20 * i, -3000, -80],
                "velocity_m_s": [0, 5, 0],
                "radius_m": 10,
            }
        )
    return {
        "duration_s": 600,
        "ownship": {"position_m": [0, 0, -30], "velocity_m_s": [0, 0, 0]},
        "intruders": intruders,
        "limits": {"max_load_factor_g": 0.5, "max_speed_m_s": 12},
        "mock": {
            "start": "airborne",
            "absent": {"THREAT": [[0, THREAT_AT_S]]},
            "traffic": {"rate_hz": 2},
        },
    }


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def trial(n_background: int, tmp: Path) -> tuple[float, float, float, float]:
    """One run: (latency s, daemon CPU share, longest callback s, ADS-B reports a second the
    daemon heard: the mock, a Python process at real time, may deliver fewer than asked)."""
    path = tmp / f"s{n_background}.yaml"
    path.write_text(yaml.safe_dump(scenario(n_background)))
    port = _port()
    mock = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl_mock",
            "--scenario",
            str(path),
            "--connect",
            f"udpin:127.0.0.1:{port}",
            "--speedup",
            "1",
        ],
        stderr=subprocess.DEVNULL,
    )
    base = CompanionConfig()
    cfg = replace(
        base,
        connection=replace(base.connection, url=f"udpout:127.0.0.1:{port}"),
        avoidance=replace(base.avoidance, alert_confirm_s=0.0),
        safety=replace(base.safety, max_tracks=max(base.safety.max_tracks, n_background + 50)),
    )
    daemon = Daemon(cfg)
    marks: dict[str, float] = {}
    # Woken by the daemon's own callbacks, not by polling: the benchmark's process time is the
    # daemon's, and a poll every few milliseconds would be counted in it.
    heard, sent = asyncio.Event(), asyncio.Event()
    on_batch, send = daemon.link.on_batch, daemon.link.send
    assert on_batch is not None

    reports = [0]

    def watch_in(msgs):
        for msg in msgs:
            if msg.get_type() == "ADSB_VEHICLE":
                reports[0] += 1
                if msg.ICAO_address == 0xA00001:
                    marks.setdefault("adsb", time.monotonic())
                    heard.set()
        on_batch(msgs)

    def watch_out(msg):
        ok = send(msg)
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            marks.setdefault("setpoint", time.monotonic())
            sent.set()
        return ok

    daemon.link.on_batch = watch_in
    daemon.link.send = watch_out
    stop = asyncio.Event()
    task = asyncio.create_task(daemon.run(stop))
    try:
        await asyncio.wait_for(daemon.ready.wait(), 20)
        await asyncio.sleep(1.0)
        LONGEST[0] = 0.0
        cpu0, wall0, heard0 = time.process_time(), time.monotonic(), reports[0]
        await asyncio.wait_for(heard.wait(), 60)
        cpu = (time.process_time() - cpu0) / (time.monotonic() - wall0)
        rate = (reports[0] - heard0) / (time.monotonic() - wall0)
        await asyncio.wait_for(sent.wait(), 30)
        longest = LONGEST[0]
    finally:
        stop.set()
        await asyncio.wait_for(task, 10)
        mock.terminate()
        mock.wait()
    return marks["setpoint"] - marks["adsb"], cpu, longest, rate


async def main() -> None:
    logging.getLogger("angleshift").setLevel(logging.ERROR)
    _time_callbacks()
    print(__doc__.strip().splitlines()[0])
    print(f"{TRIALS} trials a row, the mock at real time in its own process")
    print(
        f"{'other tracks':>12} {'latency ms (median / p99)':>27} {'longest callback ms':>20} "
        f"{'daemon CPU':>11} {'reports/s heard (asked)':>24}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for n in BACKGROUND:
            lat, cpu, longest, heard = [], [], [], []
            for _ in range(TRIALS):
                a, b, c, d = await trial(n, Path(tmp))
                lat.append(a * 1000)
                cpu.append(b)
                longest.append(c * 1000)
                heard.append(d)
            lat.sort()
            p99 = lat[min(len(lat) - 1, round(0.99 * (len(lat) - 1)))]
            print(
                f"{n:>12} {statistics.median(lat):>14.1f} / {p99:>10.1f} {max(longest):>20.1f} "
                f"{statistics.median(cpu):>10.1%} "
                f"{statistics.median(heard):>15.0f} ({2 * (n + 1)})"
            )
            if n == 200:
                figures.record("reaction latency p99, 200 tracks", p99)
                figures.record("longest callback, 200 tracks", max(longest))
            if n in (200, 1000):
                figures.record(f"daemon CPU, {n} tracks", 100 * statistics.median(cpu))


if __name__ == "__main__":
    asyncio.run(main())
