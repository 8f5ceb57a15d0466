"""Reading a YAML file so that every failure is one line naming the file and the fix."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml


def read_yaml(path: str | Path, what: str, error: type[ValueError], missing_hint: str = "") -> Any:
    """The parsed document of ``path``; a missing, unreadable or malformed file raises
    ``error`` with ``what`` (e.g. "config", "scenario") and the file in its message."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{what} {str(p)!r}: no such file{missing_hint}") from None
    except OSError as exc:
        raise error(f"{what} {str(p)!r}: cannot read it: {exc.strerror}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None)
        raise error(
            f"{what} {str(p)!r}: not valid YAML{where}" + (f": {problem}" if problem else "")
        ) from None
