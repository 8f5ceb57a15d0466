"""The ``angleshift`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from guidance.paper import PAPER_CASES


def _simulate(args: argparse.Namespace) -> int:
    from companion.evaluation.closed_loop import fly
    from companion.offline.scenario_file import load_scenario
    from companion.offline.simreport import format_table, summarise
    from companion.schema.scenario import ScenarioError

    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f"angleshift simulate: {exc}", file=sys.stderr)
        return 2
    paper = args.scenario in PAPER_CASES
    result = fly(scenario)
    summary = summarise(result, paper_frame=paper)
    if args.plot:
        from companion.offline.plots import plot_simulation

        written = plot_simulation(result, args.plot, paper_frame=paper)
        summary["plot"] = str(written)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_table(summary))
        if args.plot:
            print(f"plot written to {summary['plot']}")
    return 0 if summary["success"] else 1


def _demo(args: argparse.Namespace) -> int:
    import asyncio
    from pathlib import Path

    from companion.offline.demo import run_demo, table
    from companion.schema.scenario import ScenarioError

    try:
        s = asyncio.run(run_demo(args.flavour, args.scenario, args.speedup, Path(args.out)))
    except (ScenarioError, FileNotFoundError, ValueError) as exc:
        print(f"angleshift demo: {exc}", file=sys.stderr)
        return 2
    print(table(s))
    print(f"wrote {args.out}/flight.tlog, {args.out}/summary.json, {args.out}/flight.png")
    ok = s["separation_kept"] and s["max_load_factor_g"] <= s["load_factor_limit_g"] + 1e-9
    return 0 if ok and (s["mission_resumed"] or not s["took_over"]) else 1


def _check_config(args: argparse.Namespace) -> int:
    from companion.service.config import ConfigError, check_config

    try:
        cfg = check_config(args.file)
    except ConfigError as exc:
        print(f"angleshift check-config: {exc}", file=sys.stderr)
        return 2
    print(
        f"{args.file}: ok (connection {cfg.connection.url}, {cfg.vehicle.frame}, "
        f"load factor limit {cfg.limits.max_load_factor_g:g} g)"
    )
    return 0


def _run(args: argparse.Namespace) -> int:
    import asyncio
    import contextlib
    import signal
    from dataclasses import replace

    from companion.service.config import ConfigError, load_config, url_problem
    from companion.service.daemon import Daemon
    from companion.service.logs import setup_logging

    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        print(f"angleshift run: {exc}", file=sys.stderr)
        return 2
    if args.connect:
        if problem := url_problem(args.connect):
            print(f"angleshift run: --connect {args.connect!r}: {problem}", file=sys.stderr)
            return 2
        cfg = replace(cfg, connection=replace(cfg.connection, url=args.connect))
    fmt = args.log_format or cfg.logging.format
    setup_logging(fmt, cfg.logging.level)

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError):
                loop.add_signal_handler(sig, stop.set)
        await Daemon(cfg).run(stop)

    asyncio.run(main())
    return 0


def _replay(args: argparse.Namespace) -> int:
    import json as _json
    from pathlib import Path

    from companion.offline.replay import ReplayError, format_summary, plot, replay, write_csv
    from companion.service.config import ConfigError, load_config
    from companion.service.logs import setup_logging

    setup_logging("kv", "error")  # the summary counts what ingest rejected
    try:
        cfg = load_config(args.config)
        report = replay(args.tlog, cfg, audit=args.audit, progress=sys.stderr.isatty())
    except (ConfigError, ReplayError) as exc:
        print(f"angleshift replay: {exc}", file=sys.stderr)
        return 2
    print(format_summary(report))
    if args.json:
        Path(args.json).write_text(_json.dumps(report.to_json(), indent=2, default=float))
    if args.csv:
        write_csv(report, Path(args.csv))
    if args.plot:
        plot(report, Path(args.plot), cfg.vehicle.radius_m + cfg.avoidance.intruder_radius_m)
    return 0


def _install(args: argparse.Namespace) -> int:
    from pathlib import Path

    from companion.service.install import install

    try:
        lines = install(Path(args.prefix), args.user, args.use_current_venv)
    except (OSError, FileNotFoundError) as exc:
        print(f"angleshift install-service: {exc}", file=sys.stderr)
        return 2
    print("\n".join(lines))
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    import time

    from companion.evaluation.campaign import LOGICS, CampaignError, load_campaign
    from companion.evaluation.encounters import EncounterModelError
    from companion.evaluation.evaluate import (
        ProgressBar,
        format_table,
        rounded,
        run_dask,
        run_local,
    )
    from companion.evaluation.evaluate import summarise as summarise_campaign

    try:
        campaign = load_campaign(args.campaign)
    except CampaignError as exc:
        print(f"angleshift evaluate: {exc}", file=sys.stderr)
        return 2
    logics = LOGICS
    if args.logics:
        logics = tuple(x.strip() for x in args.logics.split(",") if x.strip())
        unknown = [x for x in logics if x not in LOGICS]
        if unknown:
            print(
                f"angleshift evaluate: --logics: unknown logic {unknown[0]!r} "
                f"(known: {', '.join(LOGICS)})",
                file=sys.stderr,
            )
            return 2
    for name, value in (("--encounters", args.encounters), ("--batch", args.batch)):
        if value < 1:
            print(f"angleshift evaluate: {name} = {value}: must be at least 1", file=sys.stderr)
            return 2
    bar = ProgressBar(args.encounters, force=args.progress)
    start = time.perf_counter()
    try:
        if args.dask:
            cols = run_dask(
                campaign,
                args.seed,
                args.encounters,
                args.dask,
                batch=args.batch,
                logics=logics,
                progress=bar,
                local_workers=args.workers,
            )
            where = f"Dask {'LocalCluster' if args.dask == 'local' else args.dask}"
        else:
            cols = run_local(
                campaign,
                args.seed,
                args.encounters,
                workers=args.workers,
                batch=args.batch,
                logics=logics,
                progress=bar,
            )
            where = f"{args.workers or 'all'} local worker(s)"
    except (RuntimeError, OSError, EncounterModelError) as exc:
        print(f"angleshift evaluate: {exc}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - start
    summary = summarise_campaign(cols, campaign, args.seed, args.bootstrap)
    if args.plot:
        from companion.evaluation.campaign_plots import plot_campaign

        for path in plot_campaign(cols, campaign, args.plot):
            print(f"wrote {path}", file=sys.stderr)
    if args.json:
        print(json.dumps(rounded(summary), indent=2))
    else:
        print(format_table(summary))
    print(
        f"{cols.encounters} encounters x {len(logics)} logics in {elapsed:.1f} s "
        f"({cols.encounters / elapsed:.1f} encounters/s, {where})",
        file=sys.stderr,
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="angleshift",
        description="Collision avoidance for drones with the minimum-angle-shift guidance law.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sim = sub.add_parser(
        "simulate",
        help="fly an encounter in the closed-loop simulator",
        description=(
            "Fly an encounter closed-loop. SCENARIO is paper-2d or paper-3d (the paper's cases "
            "with its own law and parameters; angles reported in its frame) or a scenario YAML "
            "(NED; see the README for the format). Exit status 0 when the encounter succeeds "
            "(separation kept, load factor within the limit, aim point reached), 1 when not, "
            "2 on a bad scenario."
        ),
    )
    sim.add_argument("scenario", metavar="SCENARIO", help="paper-2d | paper-3d | FILE.yaml")
    sim.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    sim.add_argument("--plot", metavar="FILE.png", help="write the paper's figures 4-9 to FILE.png")
    sim.set_defaults(func=_simulate)

    run = sub.add_parser(
        "run",
        help="run the avoidance service against an autopilot",
        description="Run the service: connect to the autopilot, watch the traffic, avoid.",
    )
    run.add_argument(
        "--connect",
        metavar="URL",
        help="MAVLink URL (udpin:0.0.0.0:14540, udpout:HOST:PORT, tcp:HOST:PORT, "
        "/dev/ttyAMA0,921600); overrides connection.url",
    )
    run.add_argument(
        "--config",
        metavar="FILE",
        help="YAML configuration (systemd/angleshift.yaml documents every key)",
    )
    run.add_argument(
        "--log-format",
        choices=("kv", "json"),
        help="one line per event, key=value or JSON (default: logging.format)",
    )
    run.set_defaults(func=_run)

    demo = sub.add_parser(
        "demo",
        help="fly a built-in encounter against the mock autopilot",
        description="Start the mock autopilot in-process, run the service against it over UDP "
        "loopback faster than real time, print a summary and write OUT/flight.tlog, "
        "OUT/summary.json and OUT/flight.png.",
    )
    demo.add_argument("--flavour", choices=("px4", "ardupilot"), default="px4")
    demo.add_argument(
        "--scenario",
        metavar="NAME|FILE",
        help="demo (default), demo-multi (three intruders), or a scenario file",
    )
    demo.add_argument("--speedup", type=float, default=10.0, help="sim time per wall second")
    demo.add_argument("--out", default="demo-out", help="output directory (default demo-out)")
    demo.set_defaults(func=_demo)

    rep = sub.add_parser(
        "replay",
        help="run the service's decisions over a recorded tlog",
        description="Feed a .tlog through the same ingest -> world -> avoider code as the live "
        "service and report what it decides (what-if), or, with --audit, compare with what the "
        "service recorded then.",
    )
    rep.add_argument("tlog", metavar="FLIGHT.tlog")
    rep.add_argument("--config", metavar="FILE", help="configuration to decide with")
    rep.add_argument(
        "--audit",
        action="store_true",
        help="compare the recorded setpoints and STATUSTEXT with the decisions now",
    )
    rep.add_argument("--json", metavar="FILE", help="write the report and decision timeline")
    rep.add_argument("--csv", metavar="FILE", help="write one row per decision tick")
    rep.add_argument("--plot", metavar="FILE.png", help="write trajectories and traces")
    rep.set_defaults(func=_replay)

    ins = sub.add_parser(
        "install-service",
        help="install the venv, the systemd unit and the example configuration",
        description="Install angleshift as a systemd service under PREFIX: a venv in "
        "PREFIX/opt/angleshift/venv, the unit in PREFIX/etc/systemd/system and the example "
        "configuration in PREFIX/etc/angleshift (kept if present).",
    )
    ins.add_argument("--prefix", default="/", help="installation root (default /)")
    ins.add_argument("--user", help="run as this user instead of a dynamic one")
    ins.add_argument(
        "--use-current-venv",
        action="store_true",
        help="point the unit at the venv running this command instead of making one",
    )
    ins.set_defaults(func=_install)

    chk = sub.add_parser(
        "check-config",
        help="validate a configuration file",
        description="Validate a configuration file without running.",
    )
    chk.add_argument("file", metavar="FILE")
    chk.set_defaults(func=_check_config)

    ev = sub.add_parser(
        "evaluate",
        help="compare avoidance logics over a Monte Carlo campaign of encounters",
        description="Draw random encounters from a campaign (an encounter model: speeds, "
        "headings, climb rates, miss distances, time to closest approach), fly each one "
        "closed-loop with every logic (unequipped, perpendicular, plain_pn, greedy_vo, paper, "
        "angleshift) and print the comparison: NMAC and loss-of-separation rates with 95 %% "
        "bootstrap intervals, risk ratio, load factor, heading shift, smoothness, alerts and "
        "hand-backs. The same seed gives the same result, locally or on Dask.",
    )
    ev.add_argument(
        "--campaign",
        default="small-uas",
        metavar="NAME|FILE",
        help="small-uas (default), fast-aircraft, or a campaign YAML",
    )
    ev.add_argument("--encounters", type=int, default=1000, help="how many (default 1000)")
    ev.add_argument("--seed", type=int, default=1, help="campaign seed (default 1)")
    ev.add_argument("--workers", type=int, help="local processes (default: every core)")
    ev.add_argument(
        "--dask",
        metavar="SCHEDULER",
        help="run on a Dask cluster at SCHEDULER (tcp://host:8786), or 'local' for a "
        "LocalCluster here",
    )
    ev.add_argument(
        "--batch", type=int, default=20, help="encounters per scheduled task (default 20)"
    )
    ev.add_argument("--logics", metavar="A,B,...", help="compare only these logics")
    ev.add_argument(
        "--bootstrap", type=int, default=1000, help="bootstrap resamples (default 1000)"
    )
    ev.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    ev.add_argument("--plot", metavar="DIR", help="write the campaign's figures into DIR")
    ev.add_argument(
        "--progress", action="store_true", help="show the progress bar even when not on a terminal"
    )
    ev.set_defaults(func=_evaluate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``angleshift`` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
