"""Reading a YAML file for the mock: whatever is wrong with it is one line, never a traceback."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from sitl_mock.schema import MockConfigError

MAX_FILE_BYTES = 1 << 20
"""A scenario is a few kilobytes; anything past a megabyte is not one."""


def read_yaml(path: str | Path, what: str = "scenario") -> Any:
    """The parsed document at ``path`` (UTF-8 YAML, at most :data:`MAX_FILE_BYTES`); a missing,
    unreadable, oversized, undecodable or malformed file raises :class:`MockConfigError` naming
    ``what`` and the file."""
    name = repr(str(path))
    try:
        with Path(path).open("rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise MockConfigError(f"{what} {name}: no such file") from None
    except IsADirectoryError:
        raise MockConfigError(f"{what} {name}: is a directory, not a file") from None
    except OSError as exc:
        raise MockConfigError(f"{what} {name}: cannot read it: {exc.strerror}") from None
    except ValueError:  # a NUL byte in the path
        raise MockConfigError(f"{what} {name}: not a usable file name") from None
    if len(raw) > MAX_FILE_BYTES:
        raise MockConfigError(f"{what} {name}: larger than {MAX_FILE_BYTES} bytes")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MockConfigError(f"{what} {name}: not UTF-8 text (byte {exc.start})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None)
        raise MockConfigError(
            f"{what} {name}: not valid YAML{where}" + (f": {problem}" if problem else "")
        ) from None
    except RecursionError:
        raise MockConfigError(f"{what} {name}: nested too deeply") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        reason = str(exc).split(":", 1)[0]
        raise MockConfigError(f"{what} {name}: a value cannot be read: {reason}") from None
