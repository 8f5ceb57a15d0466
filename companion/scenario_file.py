"""Scenario files: YAML on disk -> guidance.scenario.Scenario, with errors that name the fix."""

from __future__ import annotations

from pathlib import Path

import yaml

from guidance.paper import PAPER_CASES
from guidance.scenario import Scenario, ScenarioError, scenario_from_dict

BUILTIN_DIR = Path(__file__).with_name("scenarios")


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
    if not path.exists() and target in builtin_scenarios():
        path = builtin_scenarios()[target]
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        known = ", ".join([*PAPER_CASES, *builtin_scenarios()])
        raise ScenarioError(
            f"scenario {target!r}: no such file (or use a built-in one: {known})"
        ) from None
    except OSError as exc:
        raise ScenarioError(f"scenario {target!r}: cannot read it: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ScenarioError(f"scenario {target!r}: not valid YAML{where}: {problem}") from None
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario {target!r}: must be a YAML mapping of scenario keys")
    try:
        return scenario_from_dict(data, default_name=path.stem)
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
