"""The documentation's key tables, written from the schemas so that they never drift.

A document holds one generated part per file kind, between ``<!-- keys: KIND -->`` and
``<!-- end keys -->`` (KIND: service, scenario or campaign); ``python -m
companion.schema.reference FILE...`` rewrites those parts in place, ``--check`` says whether
they are current (a test runs it).
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from companion.schema.campaign import campaign_schema
from companion.schema.errors import SchemaWalker, allowed
from companion.schema.scenario import scenario_schema
from companion.schema.service import config_schema

KINDS: dict[str, Callable[[], dict[str, Any]]] = {
    "service": config_schema,
    "scenario": scenario_schema,
    "campaign": campaign_schema,
}
_PART = re.compile(r"(<!-- keys: (\w+) -->\n)(.*?)(<!-- end keys -->)", re.DOTALL)


def _yaml(value: Any) -> str:
    if value is None or isinstance(value, bool):
        return {None: "null", True: "true", False: "false"}[value]
    if isinstance(value, str):
        return value if value else '""'
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e16:
        return f"{value:.1f}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_yaml(v) for v in value) + "]"
    return str(value)


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _is_section(node: Mapping[str, Any], walker: SchemaWalker) -> Mapping[str, Any] | None:
    """The object schema of a section, or of a list of sections' items, else None."""
    node = walker.resolve(node)
    if "properties" in node:
        return node
    items = node.get("items")
    if node.get("type") == "array" and isinstance(items, Mapping):
        inner = walker.resolve(items)
        if "properties" in inner:
            return inner
    return None


def _sections(
    node: Mapping[str, Any], path: str, walker: SchemaWalker, out: list[tuple[str, Mapping]]
) -> None:
    out.append((path, node))
    for key, child in node.get("properties", {}).items():
        inner = _is_section(child, walker)
        if inner is not None:
            is_list = walker.resolve(child).get("type") == "array"
            name = f"{path}.{key}" if path else key
            _sections(inner, name + ("[]" if is_list else ""), walker, out)


def key_tables(kind: str) -> str:
    """Markdown tables of every key of file kind ``kind``: unit, default, allowed values and
    meaning, one table per section."""
    schema = KINDS[kind]()
    walker = SchemaWalker(schema)
    found: list[tuple[str, Mapping]] = []
    _sections(walker.resolve(schema), "", walker, found)
    # A section type used at several places (ownship and each intruder) gets one table.
    by_title: dict[str, list[str]] = {}
    nodes: dict[str, Mapping] = {}
    for path, node in found:
        title = str(node.get("title", path))
        by_title.setdefault(title, []).append(path)
        nodes.setdefault(title, node)
    parts = []
    for title, paths in by_title.items():
        node = nodes[title]
        rows = []
        required = set(node.get("required", []))
        for key, raw in node.get("properties", {}).items():
            if _is_section(raw, walker) is not None:
                continue
            child = walker.resolve(raw)
            unit = child.get("unit", "")
            default = "required" if key in required else f"`{_yaml(child.get('default'))}`"
            what = allowed({k: v for k, v in child.items() if k != "unit"}, walker)
            rows.append(
                f"| `{key}` | {unit} | {default} | {_cell(what)} | "
                f"{_cell(child.get('description', ''))} |"
            )
        if not rows:
            continue
        heading = ", ".join(f"`{p}:`" for p in paths if p) or "The file's top level"
        parts.append(
            f"**{heading}**\n\n| key | unit | default | allowed | meaning |\n"
            "|---|---|---|---|---|\n" + "\n".join(rows) + "\n"
        )
    return "\n".join(parts)


def rewrite(text: str) -> str:
    """``text`` with each generated part written afresh."""

    def part(m: re.Match[str]) -> str:
        return f"{m.group(1)}\n{key_tables(m.group(2))}\n{m.group(4)}"

    return _PART.sub(part, text)


def main(argv: Sequence[str] | None = None) -> int:
    """Rewrite (or with --check, compare) the generated parts of the documents given."""
    parser = argparse.ArgumentParser(prog="python -m companion.schema.reference")
    parser.add_argument("files", nargs="+", type=Path)
    parser.add_argument("--check", action="store_true", help="only say whether they are current")
    args = parser.parse_args(argv)
    stale = []
    for path in args.files:
        text = path.read_text(encoding="utf-8")
        fresh = rewrite(text)
        if fresh != text:
            stale.append(str(path))
            if not args.check:
                path.write_text(fresh, encoding="utf-8")
    if args.check and stale:
        print(f"stale key tables in {', '.join(stale)}: run {parser.prog}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
