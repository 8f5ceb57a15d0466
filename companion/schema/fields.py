"""The building blocks every file's keys are declared with: a bounded number with its unit, a
whole number, a flag, a piece of text, a file path.

Each returns a pydantic ``Field`` to put in ``Annotated[type, ...]`` beside the key's default.
They are strict: a string is not a number, true is not 1, a number is not text; and numbers are
finite (``allow_inf_nan=False`` in :data:`SECTION`). The unit goes into the schema (``unit``),
where the one-line error and the documentation read it.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import AfterValidator, BeforeValidator, ConfigDict, Field

from companion.schema.errors import KeyProblem

SECTION = ConfigDict(extra="forbid", allow_inf_nan=False)
"""The pydantic configuration of every section: no unknown key, no NaN or infinity."""

MAX_PATH_CHARS = 4096
"""PATH_MAX on Linux: a longer path cannot be opened."""


def _extra(unit: str, allowed: str) -> dict[str, Any] | None:
    extra = {}
    if unit:
        extra["unit"] = unit
    if allowed:
        extra["allowed"] = allowed
    return extra or None


def number(low: float, high: float, unit: str, doc: str, *, above: bool = False) -> Any:
    """A finite number in [low, high] (or (low, high] with ``above``), in ``unit``."""
    bound = {"gt": low} if above else {"ge": low}
    return Field(strict=True, le=high, description=doc, json_schema_extra=_extra(unit, ""), **bound)


def whole(low: int, high: int, doc: str, unit: str = "") -> Any:
    """An integer in [low, high] (true and false are not integers here)."""
    return Field(strict=True, ge=low, le=high, description=doc, json_schema_extra=_extra(unit, ""))


def flag(doc: str) -> Any:
    """true or false, nothing else (not 1, not "yes")."""
    return Field(strict=True, description=doc)


def choice(doc: str) -> Any:
    """One of a ``Literal``'s values."""
    return Field(description=doc)


def text(doc: str, max_length: int = 64, *, allowed: str = "") -> Any:
    """Non-empty text of at most ``max_length`` characters."""
    return Field(
        strict=True,
        min_length=1,
        max_length=max_length,
        description=doc,
        json_schema_extra=_extra("", allowed),
    )


def _no_control_characters(value: str) -> str:
    if any(ord(c) < 0x20 or c == "\x7f" for c in value):
        raise KeyProblem("", value, "must be a file path without NUL or control characters")
    return value


PathText = Annotated[
    str,
    Field(
        strict=True,
        max_length=MAX_PATH_CHARS,
        json_schema_extra={"allowed": f"a file path (at most {MAX_PATH_CHARS} characters)"},
    ),
    AfterValidator(_no_control_characters),
]
"""A file path, possibly empty (the key's meaning says what empty stands for)."""


def _null_as_empty(value: Any) -> Any:
    # `key_file:` with nothing after it is YAML's null: the same as "" (not set).
    return "" if value is None else value


OptionalPath = Annotated[PathText, BeforeValidator(_null_as_empty)]
"""A file path where null (the key written with no value) means empty: not set."""


def _number_as_text(value: Any) -> Any:
    # A name or id written as a bare number (`id: 42`) is text to the reader.
    if isinstance(value, int | float) and not isinstance(value, bool):
        return str(value)
    return value


def label(doc: str) -> Any:
    """Text of 1 to 64 characters; a bare number is taken as its text."""
    return Field(strict=True, min_length=1, max_length=64, description=doc)


NameText = Annotated[str, BeforeValidator(_number_as_text)]
"""The type of a name or id: text, or a number read as text (use with :func:`label`)."""
