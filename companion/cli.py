"""The ``angleshift`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from guidance.paper import PAPER_CASES


def _simulate(args: argparse.Namespace) -> int:
    from companion.scenario_file import load_scenario
    from companion.simreport import format_table, summarise
    from companion.simulation import fly
    from guidance.scenario import ScenarioError

    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f"angleshift simulate: {exc}", file=sys.stderr)
        return 2
    paper = args.scenario in PAPER_CASES
    result = fly(scenario)
    summary = summarise(result, paper_frame=paper)
    if args.plot:
        from companion.plots import plot_simulation

        written = plot_simulation(result, args.plot, paper_frame=paper)
        summary["plot"] = str(written)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_table(summary))
        if args.plot:
            print(f"plot written to {summary['plot']}")
    return 0 if summary["success"] else 1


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
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``angleshift`` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
