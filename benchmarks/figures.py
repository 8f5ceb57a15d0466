"""The figures ``make bench`` checks, beside their targets and the previous release's figures.

Each benchmark records what it measured (:func:`record`, into ``.bench/figures.json``, or where
``BENCH_FIGURES`` says); the last step of ``make bench`` (``python benchmarks/figures.py``)
prints every figure with its target, whether it is met, and its ratio to the previous
release's figure, read from the table of ``docs/performance.md`` (the row whose first cell is
the figure's name). A figure not measured in this run is shown as such.

    .venv/bin/python benchmarks/figures.py            # the table of the last make bench
    .venv/bin/python benchmarks/figures.py --reset    # forget the recorded figures
"""

from __future__ import annotations

import json
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIGURES = Path(os.environ.get("BENCH_FIGURES", ROOT / ".bench" / "figures.json"))
TABLE = ROOT / "docs" / "performance.md"


@dataclass(frozen=True)
class Target:
    """A figure's bound: ``at_most`` (times, CPU) or ``at_least`` (rates, ratios), and the
    floor below which the work is not done at all (None: the target is the floor)."""

    unit: str
    at_most: float | None = None
    at_least: float | None = None
    floor: float | None = None

    def met(self, value: float) -> bool:
        if self.at_most is not None:
            return value <= self.at_most
        assert self.at_least is not None
        return value >= self.at_least

    def text(self) -> str:
        if self.at_most is not None:
            return f"<= {self.at_most:g}"
        floor = f" (>= {self.floor:g} at least)" if self.floor is not None else ""
        return f">= {self.at_least:g}{floor}"


TARGETS: dict[str, Target] = {
    "watching tick, 50 tracks": Target("us", at_most=20),
    "avoiding tick, 1 track": Target("us", at_most=50),
    "avoiding tick, 200 tracks": Target("us", at_most=50),
    "avoiding tick, 1000 tracks": Target("us", at_most=1000),
    "take-over tick p99, 200 tracks": Target("ms", at_most=2),
    "reaction latency p99, 200 tracks": Target("ms", at_most=5),
    "longest callback, 200 tracks": Target("ms", at_most=5),
    "daemon CPU, 200 tracks": Target("%", at_most=5),
    "daemon CPU, 1000 tracks": Target("%", at_most=5),
    "evaluate, every core": Target("enc/s", at_least=1000, floor=200),
    "replay / bare read, SITL log": Target("x", at_least=1.0),
    "replay / bare read, avoidance log": Target("x", at_least=0.8),
}
"""Every figure a benchmark records, by the name its row in the table carries."""


def record(name: str, value: float) -> None:
    """Keep one measured figure (in the target's unit) for the summary."""
    if name not in TARGETS:
        raise KeyError(f"no target named {name!r}: add it to TARGETS and to the table")
    figures = _load()
    figures[name] = float(value)
    FIGURES.parent.mkdir(parents=True, exist_ok=True)
    FIGURES.write_text(json.dumps(figures, indent=1, sort_keys=True) + "\n")


def _load() -> dict[str, float]:
    try:
        return json.loads(FIGURES.read_text())
    except (FileNotFoundError, ValueError):
        return {}


_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")


def previous_figures(table: Path = TABLE) -> dict[str, float]:
    """The previous release's figure of each target, from the table in ``docs/performance.md``:
    the first row whose first cell is the name (the targets' table comes first; later
    sections' tables may name a figure too), its third cell (the first number in it; none:
    unknown)."""
    out: dict[str, float] = {}
    for line in table.read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 3 and cells[0] in TARGETS and cells[0] not in out:
            found = _NUMBER.search(cells[2])
            if found:
                out[cells[0]] = float(found.group())
    return out


def main() -> int:
    if "--reset" in sys.argv[1:]:
        FIGURES.unlink(missing_ok=True)
        return 0
    figures, previous = _load(), previous_figures()
    print("Targets (docs/performance.md): this run against the previous release")
    print(
        f"{'figure':<36} {'unit':>5} {'target':>22} {'previous':>9} {'now':>9} "
        f"{'now/previous':>12}  met"
    )
    met = 0
    for name, target in TARGETS.items():
        now = figures.get(name)
        before = previous.get(name)
        ratio = f"{now / before:.3g}x" if now is not None and before else "-"
        verdict = "-" if now is None else "yes" if target.met(now) else "NO"
        met += verdict == "yes"
        print(
            f"{name:<36} {target.unit:>5} {target.text():>22} "
            f"{'-' if before is None else f'{before:g}':>9} "
            f"{'not run' if now is None else f'{now:.3g}':>9} {ratio:>12}  {verdict}"
        )
    print(f"{met} of {len(TARGETS)} targets met")
    return 0


if __name__ == "__main__":
    sys.exit(main())
