"""``python -m sitl_mock``: run the mock autopilot as a process."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import sys

from guidance.scenario import ScenarioError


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


def _takeovers(specs: list[str]) -> list[tuple[float, str | None]]:
    out = []
    for spec in specs:
        t, _, mode = spec.partition(":")
        try:
            out.append((float(t), mode or None))
        except ValueError:
            raise SystemExit(
                f"--pilot-takeover {spec!r}: expected SECONDS or SECONDS:MODE"
            ) from None
    return sorted(out)


async def _main(args: argparse.Namespace) -> int:
    from sitl_mock.endpoint import MockAutopilot
    from sitl_mock.scenarios import load_mock_config

    config = load_mock_config(args.scenario, args.flavour)
    takeovers = _takeovers(args.pilot_takeover)
    ap = MockAutopilot(
        config, args.connect or ["udpout:127.0.0.1:14540"], args.speedup, args.record
    )
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError):
            loop.add_signal_handler(sig, stop.set)
    async with ap:
        print(
            f"sitl_mock: {config.flavour} {config.airframe.frame} on {', '.join(ap.urls)}, "
            f"speedup {args.speedup:g}, mode {ap.mode}",
            file=sys.stderr,
            flush=True,
        )
        end = args.duration
        while not stop.is_set():
            if takeovers and ap.t_s >= takeovers[0][0]:
                _, mode = takeovers.pop(0)
                ap.pilot_takeover(mode)
                print(f"sitl_mock: pilot takes over at {ap.t_s:.1f} s: {ap.mode}", file=sys.stderr)
            if end is not None and ap.t_s >= end:
                break
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), 0.05)
        print(f"sitl_mock: stopped at {ap.t_s:.1f} s sim time; {ap.stats}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING)
    try:
        return asyncio.run(_main(args))
    except (ScenarioError, ValueError) as exc:
        print(f"sitl_mock: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
