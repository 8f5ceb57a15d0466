"""The ``angleshift`` command line: parses arguments, calls one room, prints.

Every mistake a user can make (a bad argument, a bad path, a bad file, a busy port) is one
line on stderr and exit status 2; Ctrl-C is one line and 130; ``--json [FILE]`` means the same
in every command (stdout without a FILE). ``--debug`` shows the traceback of an unexpected
error instead of its one line.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any, NoReturn

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


class Fail(Exception):
    """A one-line error for the user (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line that says where the help is."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: {message} (see {self.prog} --help)\n")


def _version() -> str:
    try:
        return metadata.version("angleshift")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def emit_json(obj: Any, dest: str) -> None:
    """Write ``obj`` as JSON to stdout (``dest`` "-") or to the file ``dest``."""
    text = json.dumps(obj, indent=2, default=float)
    if dest == "-":
        print(text)
        return
    _write_text(Path(dest), text + "\n", "--json")


def _write_text(path: Path, text: str, what: str) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    except OSError as exc:
        raise Fail(f"{what} {str(path)!r}: cannot write it: {exc.strerror}") from None


PLOT_SUFFIXES = (".png", ".svg", ".pdf")


def _check_output(option: str, value: str | None, *, directory: bool = False) -> None:
    """Fail in one line, before any work, when ``value`` cannot be written: a file where a
    directory is wanted or the other way round, a parent that is a file, a parent not
    writable, or (``--plot FILE``) a format that is not drawn."""
    if value is None or value == "-":
        return
    path = Path(value)
    if directory:
        if path.exists() and not path.is_dir():
            raise Fail(f"{option} {value!r}: is a file; give a directory")
    else:
        if path.is_dir():
            raise Fail(f"{option} {value!r}: is a directory; give a file name in it")
        if option == "--plot" and path.suffix.lower() not in PLOT_SUFFIXES:
            raise Fail(f"{option} {value!r}: give a file ending in .png, .svg or .pdf")
    above = path if directory else path.parent
    while not above.exists() and above != above.parent:
        above = above.parent
    if not above.is_dir():
        raise Fail(f"{option} {value!r}: {str(above)!r} is not a directory")
    if not os.access(above, os.W_OK | os.X_OK):
        raise Fail(f"{option} {value!r}: cannot write in {str(above)!r}: permission denied")


def _plotting(module: str) -> Any:
    """The plotting module, or a one-line error when matplotlib is not installed."""
    import importlib

    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name == "matplotlib":
            raise Fail("--plot needs matplotlib: pip install 'angleshift[plots]'") from None
        raise


def _positive(name: str, value: float | int | None) -> None:
    if value is not None and not value > 0:
        raise Fail(f"{name} = {value}: must be greater than 0")


# ----- commands ------------------------------------------------------------------------------


def _simulate(args: argparse.Namespace) -> int:
    from companion.evaluation.closed_loop import fly
    from companion.offline.scenario_file import load_scenario
    from companion.offline.simreport import format_table, summarise
    from companion.schema.scenario import ScenarioError
    from guidance.paper import PAPER_CASES

    _check_output("--plot", args.plot)
    _check_output("--json", args.json)
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        raise Fail(str(exc)) from None
    paper = args.scenario in PAPER_CASES
    result = fly(scenario)
    summary = summarise(result, paper_frame=paper)
    if args.plot:
        plots = _plotting("companion.offline.plots")
        try:
            summary["plot"] = str(plots.plot_simulation(result, args.plot, paper_frame=paper))
        except OSError as exc:
            raise Fail(f"--plot {args.plot!r}: cannot write it: {exc.strerror}") from None
    if args.json:
        emit_json(summary, args.json)
    if args.json != "-":
        print(format_table(summary))
        if args.plot:
            print(f"plot written to {summary['plot']}")
    return 0 if summary["success"] else 1


def _demo(args: argparse.Namespace) -> int:
    import asyncio

    from companion.offline.demo import DemoError, run_demo, table

    _positive("--speedup", args.speedup)
    out = Path(args.out)
    _check_output("--out", args.out, directory=True)
    _check_output("--json", args.json)
    try:
        s = asyncio.run(run_demo(args.flavour, args.scenario, args.speedup, out))
    except DemoError as exc:
        raise Fail(str(exc)) from None
    except KeyboardInterrupt:
        print(
            f"angleshift demo: interrupted; {out / 'flight.tlog'} holds the flight so far",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    if args.json != "-":
        print(table(s))
        files = ", ".join(str(out / f) for f in s["files"])
        print(f"wrote {files}")
    if args.json:
        emit_json(s, args.json)
    ok = s["separation_kept"] and s["max_load_factor_g"] <= s["load_factor_limit_g"] + 1e-9
    return 0 if ok and (s["mission_resumed"] or not s["took_over"]) else 1


def _check_config(args: argparse.Namespace) -> int:
    from companion.service.config import ConfigError, check_config

    try:
        cfg = check_config(args.file)
    except ConfigError as exc:
        raise Fail(str(exc)) from None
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
    from companion.service.logs import setup_logging
    from companion.service.preflight import link_problem

    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        raise Fail(str(exc)) from None
    if args.connect:
        if problem := url_problem(args.connect):
            raise Fail(f"--connect {args.connect!r}: {problem}")
        cfg = replace(cfg, connection=replace(cfg.connection, url=args.connect))
    if problem := link_problem(cfg.connection.url):
        raise Fail(f"connection {cfg.connection.url!r}: {problem}")
    setup_logging(args.log_format or cfg.logging.format, cfg.logging.level)
    from companion.service.daemon import Daemon

    try:
        daemon = Daemon(cfg)
    except (OSError, ValueError) as exc:
        raise Fail(str(exc)) from None
    got: list[int] = []

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError):
                loop.add_signal_handler(sig, lambda sig=sig: (got.append(sig), stop.set()))
        await daemon.run(stop)

    asyncio.run(main())
    return EXIT_INTERRUPTED if got and got[0] == signal.SIGINT else 0


def _replay(args: argparse.Namespace) -> int:
    from companion.offline.replay import ReplayError, format_summary, replay, write_csv
    from companion.service.config import ConfigError, load_config
    from companion.service.logs import setup_logging

    setup_logging("kv", "error")  # the summary counts what ingest rejected
    for option in ("--json", "--csv", "--plot"):
        _check_output(option, getattr(args, option[2:]))
    try:
        cfg = load_config(args.config)
        report = replay(args.tlog, cfg, audit=args.audit, progress=sys.stderr.isatty())
    except (ConfigError, ReplayError) as exc:
        raise Fail(str(exc)) from None
    if args.json != "-":
        print(format_summary(report))
    if args.json:
        emit_json(report.to_json(), args.json)
    if args.csv:
        try:
            write_csv(report, Path(args.csv))
        except OSError as exc:
            raise Fail(f"--csv {args.csv!r}: cannot write it: {exc.strerror}") from None
    if args.plot:
        _plotting("matplotlib")
        from companion.offline.replay import plot

        try:
            plot(
                report,
                Path(args.plot),
                cfg.vehicle.radius_m + cfg.avoidance.intruder_radius_m,
                cfg.limits.max_load_factor_g,
            )
        except OSError as exc:
            raise Fail(f"--plot {args.plot!r}: cannot write it: {exc.strerror}") from None
    return 0


def _install(args: argparse.Namespace) -> int:
    from companion.service.install import InstallError, install

    _check_output("--prefix", args.prefix, directory=True)
    try:
        lines = install(Path(args.prefix), args.user, args.use_current_venv)
    except InstallError as exc:
        raise Fail(str(exc)) from None
    except OSError as exc:
        raise Fail(f"{exc.filename or args.prefix}: {exc.strerror}") from None
    print("\n".join(lines))
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    import time

    from companion.evaluation.campaign import LOGICS, CampaignError, load_campaign
    from companion.evaluation.encounters import EncounterModelError
    from companion.evaluation.evaluate import (
        Progress,
        format_table,
        rounded,
        run_dask,
        run_local,
    )
    from companion.evaluation.evaluate import summarise as summarise_campaign

    _check_output("--plot", args.plot, directory=True)
    _check_output("--json", args.json)
    try:
        campaign = load_campaign(args.campaign)
    except CampaignError as exc:
        raise Fail(str(exc)) from None
    logics = LOGICS
    if args.logics:
        logics = tuple(x.strip() for x in args.logics.split(",") if x.strip())
        unknown = [x for x in logics if x not in LOGICS]
        if unknown:
            raise Fail(f"--logics: unknown logic {unknown[0]!r} (known: {', '.join(LOGICS)})")
    for name, value in (
        ("--encounters", args.encounters),
        ("--batch", args.batch),
        ("--workers", args.workers),
        ("--bootstrap", args.bootstrap),
    ):
        if value is not None and value < 1:
            raise Fail(f"{name} = {value}: must be at least 1")
    progress = Progress(args.encounters, bar=args.progress or sys.stderr.isatty())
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
                progress=progress,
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
                progress=progress,
            )
            n = args.workers or os.cpu_count() or 1
            where = f"{n} local worker{'s' if n > 1 else ''}"
    except (RuntimeError, OSError, EncounterModelError) as exc:
        raise Fail(str(exc)) from None
    elapsed = time.perf_counter() - start
    summary = summarise_campaign(cols, campaign, args.seed, args.bootstrap)
    if args.plot:
        plots = _plotting("companion.evaluation.campaign_plots")
        try:
            for path in plots.plot_campaign(cols, campaign, args.plot):
                print(f"wrote {path}", file=sys.stderr)
        except OSError as exc:
            raise Fail(f"--plot {args.plot!r}: cannot write it: {exc.strerror}") from None
    if args.json:
        emit_json(rounded(summary), args.json)
    if args.json != "-":
        print(format_table(summary))
    print(
        f"{cols.encounters} encounters x {len(logics)} logics in {elapsed:.1f} s "
        f"({cols.encounters / elapsed:.1f} encounters/s, {where})",
        file=sys.stderr,
    )
    return 0


# ----- the parser ----------------------------------------------------------------------------


def _json_option(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--json",
        nargs="?",
        const="-",
        metavar="FILE",
        help=f"write {what} as JSON to FILE, or to stdout without one (then nothing else there)",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="angleshift",
        description="Collision avoidance for drones with the minimum-angle-shift guidance law.",
    )
    parser.add_argument("--version", action="version", version=f"angleshift {_version()}")
    parser.add_argument(
        "--debug", action="store_true", help="show the traceback of an unexpected error"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sub._parser_class = _Parser  # type: ignore[attr-defined]

    sim = sub.add_parser(
        "simulate",
        help="fly an encounter in the closed-loop simulator",
        description=(
            "Fly an encounter closed-loop. SCENARIO is paper-2d or paper-3d (the paper's cases "
            "with its own law and parameters; angles reported in its frame), a built-in "
            "scenario name, or a scenario YAML (NED; see docs/scenarios.md). Exit status 0 when "
            "the encounter succeeds (separation kept, load factor within the limit while "
            "avoiding, aim point reached), 1 when not, 2 on a bad scenario."
        ),
    )
    sim.add_argument("scenario", metavar="SCENARIO", help="paper-2d | paper-3d | NAME | FILE.yaml")
    _json_option(sim, "the summary")
    sim.add_argument("--plot", metavar="FILE.png", help="write the encounter's figures to FILE.png")
    sim.set_defaults(func=_simulate)

    run = sub.add_parser(
        "run",
        help="run the avoidance service against an autopilot",
        description="Run the service: connect to the autopilot, watch the traffic, avoid. "
        "SIGTERM or Ctrl-C hands the vehicle back and stops.",
    )
    run.add_argument(
        "--connect",
        metavar="URL",
        help="MAVLink URL (udpin:127.0.0.1:14540, udpout:HOST:PORT, tcp:HOST:PORT, "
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
        "OUT/summary.json and OUT/flight.png (with matplotlib).",
    )
    demo.add_argument("--flavour", choices=("px4", "ardupilot"), default="px4")
    demo.add_argument(
        "--scenario",
        metavar="NAME|FILE",
        help=(
            "demo (default), demo-multi (three intruders), demo-fixed-wing, demo-noisy (the "
            "intruder through NACp 10 ADS-B), or a scenario file"
        ),
    )
    demo.add_argument("--speedup", type=float, default=10.0, help="sim time per wall second")
    demo.add_argument("--out", default="demo-out", help="output directory (default demo-out)")
    _json_option(demo, "the summary")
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
    _json_option(rep, "the report and its decision timeline")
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
    ins.add_argument("--user", help="run as this existing user instead of a dynamic one")
    ins.add_argument(
        "--use-current-venv",
        action="store_true",
        help="point the unit at the venv running this command instead of making one",
    )
    ins.set_defaults(func=_install)

    chk = sub.add_parser(
        "check-config",
        help="validate a configuration file",
        description="Validate a configuration file (and what it points at) without running.",
    )
    chk.add_argument("file", metavar="FILE")
    chk.set_defaults(func=_check_config)

    ev = sub.add_parser(
        "evaluate",
        help="compare avoidance logics over a Monte Carlo campaign of encounters",
        description="Draw random encounters from a campaign (an encounter model: speeds, "
        "headings, climb rates, miss distances, time to closest approach), fly each one "
        "closed-loop with every logic (unequipped, perpendicular, plain_pn, greedy_vo, paper, "
        "angleshift) and print the comparison: NMAC and loss-of-separation rates with 95 % "
        "bootstrap intervals, risk ratio, load factor, heading shift, smoothness, alerts and "
        "hand-backs. The same seed gives the same result, locally or on Dask.",
    )
    ev.add_argument(
        "--campaign",
        default="small-uas",
        metavar="NAME|FILE",
        help=(
            "small-uas (default: perfect tracks, straight intruders), small-uas-noisy, "
            "small-uas-manoeuvring, small-uas-equipped, small-uas-all, fast-aircraft, or a "
            "campaign YAML"
        ),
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
    _json_option(ev, "the comparison")
    ev.add_argument("--plot", metavar="DIR", help="write the campaign's figures into DIR")
    ev.add_argument(
        "--progress",
        action="store_true",
        help="draw the progress bar even when stderr is not a terminal (else progress lines)",
    )
    ev.set_defaults(func=_evaluate)
    for command in sub.choices.values():
        command.set_defaults(parser=command)  # a stray argument is named by its command
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``angleshift`` console script; returns the exit status."""
    parser = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
        if extra:
            args.parser.error(f"unrecognized arguments: {' '.join(extra)}")
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    func: Callable[[argparse.Namespace], int] = args.func
    where = f"angleshift {args.command}"
    try:
        return int(func(args))
    except Fail as exc:
        print(f"{where}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{where}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # The reader went away (angleshift ... | head): nothing left to say, and nothing to
        # flush at exit either.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:
        if args.debug:
            raise
        print(
            f"{where}: internal error: {type(exc).__name__}: {exc} (run with --debug for the "
            "traceback, and please report it)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
