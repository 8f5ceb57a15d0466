"""``python -m sitl_mock``: run the mock autopilot as a process.

Exit status: 0 when the --duration is flown or on SIGTERM, 130 on Ctrl-C (SIGINT), 2 for
anything it cannot start with (a bad scenario, --connect URL or --pilot-takeover, a busy
port, an unwritable --record file), always as one line on stderr.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import math
import signal
import sys
from collections.abc import Sequence

EXIT_USAGE = 2
EXIT_SIGINT = 128 + signal.SIGINT


class _Terminated(BaseException):
    """SIGTERM before the event loop took the signal over."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sitl_mock",
        description=(
            "A mock autopilot speaking MAVLink 2 (system 1, component 1) as PX4 or ArduPilot "
            "does, flying a point-mass vehicle and broadcasting scripted traffic as ADSB_VEHICLE. "
            "Point QGroundControl, MAVProxy, MAVSDK or the angleshift companion at it."
        ),
    )
    p.add_argument(
        "--connect",
        action="append",
        metavar="URL",
        help="a MAVLink link, as pymavlink spells it: udpout:HOST:PORT sends there (the client "
        "listens, e.g. QGroundControl on 14550), udpin:HOST:PORT listens and answers whoever "
        "sends (e.g. MAVSDK's udpout://). Repeat for several links. Default udpout:127.0.0.1:14540",
    )
    p.add_argument(
        "--flavour",
        choices=("px4", "ardupilot"),
        help="autopilot flavour (default: the scenario's mock.flavour, else px4)",
    )
    p.add_argument(
        "--scenario",
        metavar="FILE.yaml",
        help="scenario file: ownship, intruders, "
        "limits and the mock: section (default: a hovering vehicle and one intruder)",
    )
    p.add_argument(
        "--speedup", type=float, default=1.0, help="sim time per wall-clock second (default 1)"
    )
    p.add_argument("--record", metavar="FILE.tlog", help="record every frame in and out")
    p.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="stop after S seconds of sim time (default: run until interrupted)",
    )
    p.add_argument(
        "--pilot-takeover",
        metavar="S[:MODE]",
        action="append",
        default=[],
        help="at S seconds of sim time switch to MODE as an RC pilot would (default "
        "the hold mode: POSCTL or LOITER); repeatable",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="log what the mock does")
    return p


class UsageError(ValueError):
    """A command-line value the mock cannot run with."""


def takeovers(specs: Sequence[str], modes: Sequence[str]) -> list[tuple[float, str | None]]:
    """``S[:MODE]`` specs as (sim time s, mode or None for the hold mode), earliest first."""
    out = []
    for spec in specs:
        t, _, mode = spec.partition(":")
        try:
            at = float(t)
        except ValueError:
            at = math.nan
        if not (math.isfinite(at) and at >= 0):
            raise UsageError(f"--pilot-takeover {spec!r}: expected SECONDS or SECONDS:MODE")
        if mode and mode not in modes:
            known = ", ".join(modes)
            raise UsageError(f"--pilot-takeover {spec!r}: {mode!r} is not one of {known}")
        out.append((at, mode or None))
    return sorted(out, key=lambda x: x[0])


async def _main(args: argparse.Namespace) -> int:
    from sitl_mock.endpoint import MockAutopilot
    from sitl_mock.scenarios import load_mock_config

    if not (math.isfinite(args.speedup) and args.speedup > 0):
        raise UsageError(f"--speedup {args.speedup:g}: must be a number above 0")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration >= 0):
        raise UsageError(f"--duration {args.duration:g}: must be a number of seconds, >= 0")
    config = load_mock_config(args.scenario, args.flavour)
    ap = MockAutopilot(
        config, args.connect or ["udpout:127.0.0.1:14540"], args.speedup, args.record
    )
    pending = takeovers(args.pilot_takeover, ap.table.names())
    stopped_by: list[str] = []
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()

    def on_signal(sig: signal.Signals) -> None:
        stopped_by.append(sig.name)
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError):
            loop.add_signal_handler(sig, on_signal, sig)
    try:
        await ap.start()
    except OSError as exc:  # the recording cannot be written
        raise UsageError(f"--record {args.record!r}: {exc.strerror or exc}") from None
    try:
        print(
            f"sitl_mock: {config.flavour} {config.airframe.frame} on {', '.join(ap.urls)}, "
            f"speedup {args.speedup:g}, mode {ap.mode}",
            file=sys.stderr,
            flush=True,
        )
        while not stop.is_set():
            if pending and ap.t_s >= pending[0][0]:
                _, mode = pending.pop(0)
                ap.pilot_takeover(mode)
                print(
                    f"sitl_mock: pilot takes over at {ap.t_s:.1f} s: {ap.mode}",
                    file=sys.stderr,
                    flush=True,
                )
            if args.duration is not None and ap.t_s >= args.duration:
                break
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), 0.05)
    finally:
        await ap.stop()
    why = f" ({stopped_by[0]})" if stopped_by else ""
    print(f"sitl_mock: stopped at {ap.t_s:.1f} s sim time{why}; {ap.stats}", file=sys.stderr)
    return EXIT_SIGINT if stopped_by and stopped_by[0] == "SIGINT" else 0


def _terminated(signum, frame) -> None:
    raise _Terminated


def main(argv: list[str] | None = None) -> int:
    # Until the event loop takes the signals over, SIGTERM ends the start-up quietly too.
    signal.signal(signal.SIGTERM, _terminated)
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING)
    try:
        return asyncio.run(_main(args))
    except ValueError as exc:  # the scenario, a --connect URL (a busy port), a command-line value
        print(f"sitl_mock: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("sitl_mock: stopped (SIGINT)", file=sys.stderr)
        return EXIT_SIGINT
    except _Terminated:
        print("sitl_mock: stopped (SIGTERM)", file=sys.stderr)
        return 0


if __name__ == "__main__":
    sys.exit(main())
