"""The one-line error of every file kind: ``FILE: 'section.key' = VALUE: what is allowed (unit)``.

pydantic's first error is turned into that line here, with what is allowed read off the file
kind's JSON schema (the declarations themselves), so that a message cannot drift from the key
it names. Checks that pydantic cannot express (one key against another, a file on the disk)
raise :class:`KeyProblem` inside a validator, or :func:`problem` outside one, and come out in
the same form.
"""

from __future__ import annotations

import difflib
import reprlib
from collections.abc import Mapping, Sequence
from typing import Any

from pydantic import ValidationError


class FileError(ValueError):
    """A file that cannot be used; the message is one line naming the file, the key at fault,
    its value and what is allowed there."""

    def __init__(self, message: str) -> None:
        # One line whatever went into it (an OS error's text, a path): it is printed as one.
        super().__init__(" ".join(str(message).split()))


class KeyProblem(ValueError):
    """A key's value that a validator refuses: ``key`` (dotted, relative to where the validator
    runs; empty for there itself), the value, and ``allowed``, the phrase that says what to
    write instead ("must be ...")."""

    def __init__(self, key: str, value: Any, allowed: str) -> None:
        super().__init__(allowed)
        self.key = key
        self.value = value
        self.allowed = allowed


# ----- values as a message quotes them --------------------------------------------------------


class _YamlRepr(reprlib.Repr):
    """Python's repr, but true, false and null as a YAML file writes them."""

    def repr_bool(self, x: bool, level: int) -> str:
        return "true" if x else "false"

    def repr_NoneType(self, x: None, level: int) -> str:
        return "null"


_REPR = _YamlRepr()
_REPR.maxstring = 200  # a path in full; a runaway string cut
_REPR.maxother = 60
_REPR.maxlong = 30
_REPR.maxlist = _REPR.maxtuple = _REPR.maxset = 5
_REPR.maxdict = 4
_REPR.maxlevel = 3

_MAX_INT_BITS = 200
"""Integers wider than this are described, not printed (printing one of 5,000 digits fails)."""


def show(value: Any) -> str:
    """A value as a message quotes it: short whatever its size or depth, never failing; true,
    false and null as YAML writes them."""
    if isinstance(value, int) and value.bit_length() > _MAX_INT_BITS:
        return f"an integer of about {int(value.bit_length() * 0.30103)} digits"
    try:
        return _REPR.repr(value)
    except (ValueError, RecursionError):
        return f"a {type(value).__name__}"


def key_path(loc: Sequence[str | int]) -> str:
    """``('intruders', 1, 'velocity_m_s')`` as ``intruders[1].velocity_m_s``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            # A key as written, unless it would break the line or run on: then escaped, cut.
            text = str(part)
            if not text.isprintable():
                text = repr(text)[1:-1]
            if len(text) > 60:
                text = text[:40] + "..."
            out += f".{text}" if out else text
    return out


def problem(where: str, key: str, value: Any, allowed: str) -> str:
    """The one line for ``key`` holding ``value`` in file ``where``; ``allowed`` says what
    may be written instead ("must be ...")."""
    return f"{where}: '{key}' = {show(value)}: {allowed}"


# ----- reading the schema ---------------------------------------------------------------------


class SchemaWalker:
    """A JSON schema walked by the location of an error."""

    def __init__(self, schema: Mapping[str, Any]) -> None:
        self.root = schema
        self.defs = schema.get("$defs", {})

    def resolve(self, node: Mapping[str, Any]) -> Mapping[str, Any]:
        """Follow ``$ref``s, and look through ``X | None`` to X (keeping that null is allowed)."""
        while True:
            if "$ref" in node:
                target = self.defs[node["$ref"].rsplit("/", 1)[-1]]
                node = {**target, **{k: v for k, v in node.items() if k != "$ref"}}
            elif "anyOf" in node:
                options = [o for o in node["anyOf"] if o.get("type") != "null"]
                if len(options) != 1:
                    return node
                rest = {k: v for k, v in node.items() if k not in ("anyOf", "default")}
                nullable = len(options) < len(node["anyOf"])
                node = {**self.resolve(options[0]), **rest, "nullable": nullable}
            else:
                return node

    def child(self, node: Mapping[str, Any], part: str | int) -> Mapping[str, Any] | None:
        """The schema of key or index ``part`` of ``node``, or None if it has none."""
        node = self.resolve(node)
        if isinstance(part, int):
            items = node.get("items") or (node.get("prefixItems") or [None])[0]
            return self.resolve(items) if isinstance(items, Mapping) else None
        props = node.get("properties", {})
        return self.resolve(props[part]) if part in props else None

    def at(self, loc: Sequence[str | int]) -> Mapping[str, Any]:
        """The schema of the value at ``loc`` from the top ({} if the schema has none)."""
        node: Mapping[str, Any] | None = self.resolve(self.root)
        for part in loc:
            node = self.child(node, part) if node is not None else None
        return node or {}


def _num(x: float) -> str:
    if float(x).is_integer() and abs(x) < 1e16:
        return str(int(x))
    return f"{x:.10g}"


def allowed(node: Mapping[str, Any], schema: SchemaWalker) -> str:
    """What the schema ``node`` allows, in words (the unit in brackets)."""
    node = schema.resolve(node)
    unit = f" ({node['unit']})" if node.get("unit") else ""
    tail = ", or null" if node.get("nullable") else ""
    if "allowed" in node:
        return str(node["allowed"]) + tail
    if "enum" in node or "const" in node:
        return "one of " + ", ".join(str(c) for c in node.get("enum", [node.get("const")])) + tail
    kind = node.get("type")
    if kind in ("number", "integer"):
        what = "a whole number" if kind == "integer" else "a number"
        lo = node.get("minimum", node.get("exclusiveMinimum"))
        hi = node.get("maximum")
        if lo is not None and hi is not None:
            if "exclusiveMinimum" in node:
                what += f" above {_num(lo)} and at most {_num(hi)}"
            else:
                what += f" from {_num(lo)} to {_num(hi)}"
        return what + unit + tail
    if kind == "boolean":
        return "true or false" + tail
    if kind == "string":
        lo, hi = node.get("minLength", 0), node.get("maxLength")
        if hi is None:
            return "text" + tail
        most = f"text of {lo} to {hi} characters" if lo else f"text of at most {hi} characters"
        return most + tail
    if kind == "array":
        lo, hi = node.get("minItems"), node.get("maxItems")
        if lo is not None and lo == hi:
            count = f"{lo} "
        elif lo and hi is not None:
            count = f"{lo} to {hi} "
        elif hi is not None:
            count = f"at most {hi} "
        else:
            count = ""
        item = node.get("items")
        each = f", each {allowed(item, schema)}" if isinstance(item, Mapping) else ""
        return f"a list of {count}items{each}" + tail
    if kind == "object" and "properties" in node:
        return "a mapping (keys: " + ", ".join(node["properties"]) + ")" + tail
    return "something else" + tail


# ----- the one line ---------------------------------------------------------------------------

_MISSING = object()


def _raw_at(data: Any, loc: Sequence[str | int]) -> Any:
    """The value at ``loc`` in the document as parsed, or _MISSING."""
    for part in loc:
        in_list = (
            isinstance(part, int) and isinstance(data, list) and -len(data) <= part < len(data)
        )
        if not (in_list or (isinstance(data, Mapping) and part in data)):
            return _MISSING
        data = data[part]
    return data


def _where_to_report(
    loc: list[str | int], data: Any, schema: SchemaWalker
) -> tuple[list[str | int], Mapping[str, Any]]:
    """The location the message names: the error's, cut short where a value is described as a
    whole (a vector: [north, east, down]), or where a range was given as one number."""
    node: Mapping[str, Any] | None = schema.resolve(schema.root)
    for i, part in enumerate(loc):
        if isinstance(part, int) and not isinstance(_raw_at(data, loc[:i]), list):
            return loc[:i], schema.at(loc[:i])
        node = schema.child(node, part) if node is not None else None
        if node is None:
            return loc, {}
        if "allowed" in node and i < len(loc) - 1:
            return loc[: i + 1], node
    return loc, node or {}


def _unknown_key(where: str, loc: list[str | int], schema: SchemaWalker) -> str:
    parent = schema.at(loc[:-1])
    keys = list(parent.get("properties", {}))
    name = str(loc[-1])
    near = difflib.get_close_matches(name, keys, n=1)
    hint = f"did you mean '{key_path([*loc[:-1], near[0]])}'? " if near else ""
    root_sections = not loc[:-1] and all(
        schema.resolve(p).get("type") == "object" for p in parent.get("properties", {}).values()
    )
    kind = "section" if root_sections else "key"
    return f"{where}: unknown {kind} '{key_path(loc)}' ({hint}allowed: {', '.join(keys)})"


def one_line(exc: ValidationError, schema: Mapping[str, Any], data: Any, where: str) -> str:
    """The first error of validating ``data`` (the parsed document of file ``where``) against
    ``schema`` (its file kind's JSON schema), as one line."""
    walker = SchemaWalker(schema)
    err = exc.errors(include_url=False)[0]
    loc = list(err["loc"])
    kind = err["type"]
    value = err.get("input")
    if kind in ("unexpected_keyword_argument", "extra_forbidden"):
        return _unknown_key(where, loc, walker)
    if kind == "invalid_key":
        parent = f"'{key_path(loc[:-1])}'" if loc[:-1] else "the file"
        return f"{where}: key {show(loc[-1])} in {parent}: keys are names (text)"
    if kind in ("missing", "missing_argument"):
        return f"{where}: missing key '{key_path(loc)}': must be {allowed(walker.at(loc), walker)}"
    cause = (err.get("ctx") or {}).get("error")
    if isinstance(cause, KeyProblem):
        sub = [int(p) if p.isdigit() else p for p in cause.key.split(".") if p] if cause.key else []
        raw = _raw_at(data, [*loc, *sub])
        shown = cause.value if raw is _MISSING else raw  # as written, not as converted
        return problem(where, key_path([*loc, *sub]), shown, cause.allowed)
    if not loc:
        keys = ", ".join(walker.resolve(walker.root).get("properties", {}))
        return f"{where}: must be a mapping (keys: {keys}), not {show(data)}"
    loc, node = _where_to_report(loc, data, walker)
    raw = _raw_at(data, loc)
    shown = value if raw is _MISSING else raw
    if isinstance(cause, ValueError):
        return problem(where, key_path(loc), shown, str(cause))
    return problem(where, key_path(loc), shown, "must be " + allowed(node, walker))
