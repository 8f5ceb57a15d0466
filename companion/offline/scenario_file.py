"""Scenario files: YAML on disk -> guidance.scenario.Scenario, with errors that name the fix."""

from __future__ import annotations

from pathlib import Path

from companion.schema.scenario import ScenarioError, parse_scenario
from companion.schema.yamlfile import file_label, read_yaml
from guidance.paper import PAPER_CASES
from guidance.scenario import Scenario

BUILTIN_DIR = Path(__file__).with_name("scenarios")

__all__ = ["BUILTIN_DIR", "ScenarioError", "builtin_scenarios", "load_scenario"]


def builtin_scenarios() -> dict[str, Path]:
    """Scenario files shipped with the package, by name (file stem)."""
    return {p.stem: p for p in sorted(BUILTIN_DIR.glob("*.yaml"))}


def load_scenario(target: str) -> Scenario:
    """A paper case (``paper-2d``, ``paper-3d``), a built-in scenario name, or a YAML path.

    Raises ScenarioError with a one-line message for anything that cannot be flown.
    """
    if target in PAPER_CASES:
        return PAPER_CASES[target]()
    path = Path(target)
    if target in builtin_scenarios() and not path.exists():
        path = builtin_scenarios()[target]
    known = ", ".join([*PAPER_CASES, *builtin_scenarios()])
    data = read_yaml(path, ScenarioError, f" (or use a built-in one: {known})")
    return parse_scenario(data, where=file_label(path), default_name=path.stem)
