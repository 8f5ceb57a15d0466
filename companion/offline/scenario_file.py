"""Scenario files: YAML on disk -> guidance.scenario.Scenario, with errors that name the fix."""

from __future__ import annotations

from pathlib import Path

from companion.schema.yamlfile import read_yaml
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
    known = ", ".join([*PAPER_CASES, *builtin_scenarios()])
    data = read_yaml(path, ScenarioError, f" (or use a built-in one: {known})")
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario {target!r}: must be a YAML mapping of scenario keys")
    try:
        return scenario_from_dict(data, default_name=path.stem)
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
