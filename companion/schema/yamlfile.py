"""Reading a YAML file so that every failure is one line naming the file and the fix.

What is refused before any schema sees the document: a path that cannot name a file (a NUL
byte), something that is not a regular file (a directory, a FIFO, ``/dev/zero``), a file over
:data:`MAX_FILE_BYTES`, text that is not UTF-8, malformed YAML, a key given twice in one
mapping, nesting deeper than :data:`MAX_DEPTH`, and integers too long for any key.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any

import yaml
from yaml.constructor import ConstructorError
from yaml.nodes import MappingNode, Node, ScalarNode

MAX_FILE_BYTES = 1 << 20
"""A configuration, scenario or campaign is a few kilobytes; past a megabyte it is not one."""
MAX_DEPTH = 32
"""Deepest nesting of mappings and lists: a scenario needs four levels."""
MAX_INT_DIGITS = 30
"""An integer literal longer than this is no key's value (the largest are byte counts)."""

_BOMS = (
    (b"\xff\xfe\x00\x00", "UTF-32"),
    (b"\x00\x00\xfe\xff", "UTF-32"),
    (b"\xff\xfe", "UTF-16"),
    (b"\xfe\xff", "UTF-16"),
)
_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


class _Refused(ConstructorError):
    """Well-formed YAML that no file of ours holds (a key twice, deep nesting, a huge number)."""


class _Loader(yaml.SafeLoader):
    """yaml's safe loader, refusing duplicate keys, deep nesting and huge integers."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise _Refused(
                    None,
                    None,
                    f"nested deeper than {MAX_DEPTH} levels",
                    self.peek_event().start_mark,
                )
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, MappingNode):
            seen: dict[Any, Any] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue  # `<<: *defaults` may be overridden by the keys beside it
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.setdefault(key, key_node.start_mark)
                except TypeError:
                    continue  # an unhashable key: the base class says so
                if first is not key_node.start_mark:
                    raise _Refused(
                        None,
                        None,
                        f"key {key!r} given twice (first at line {first.line + 1})",
                        key_node.start_mark,
                    )
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node: ScalarNode) -> int:
        digits = sum(c.isdigit() for c in str(node.value))
        if digits > MAX_INT_DIGITS:
            raise _Refused(
                None,
                None,
                f"an integer of {digits} digits is larger than any key takes",
                node.start_mark,
            )
        return super().construct_yaml_int(node)


_Loader.add_constructor("tag:yaml.org,2002:int", _Loader.construct_yaml_int)


def _read_bytes(p: Path, name: str, error: type[ValueError], missing_hint: str) -> bytes:
    try:
        # O_NONBLOCK: opening a FIFO must not wait for a writer; the type is checked next.
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    except FileNotFoundError:
        raise error(f"{name}: no such file{missing_hint}") from None
    except ValueError:  # a NUL byte in the path
        raise error(f"{name}: not a usable file name (it holds a NUL byte)") from None
    except OSError as exc:
        raise error(f"{name}: cannot read it: {exc.strerror}") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = next((k for test, k in _KINDS if test(mode)), "not a regular file")
            raise error(f"{name}: is {kind}, not a regular file")
        with os.fdopen(fd, "rb", closefd=False) as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise error(f"{name}: cannot read it: {exc.strerror}") from None
    finally:
        os.close(fd)
    if len(raw) > MAX_FILE_BYTES:
        raise error(f"{name}: larger than {MAX_FILE_BYTES} bytes: not a file of this kind")
    return raw


def _decode(raw: bytes, name: str, error: type[ValueError]) -> str:
    for bom, encoding in _BOMS:
        if raw.startswith(bom):
            raise error(f"{name}: is {encoding} text: save it as UTF-8")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise error(
            f"{name}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at line {line}): save it as UTF-8"
        ) from None


def parse_yaml(text: str, name: str, error: type[ValueError]) -> Any:
    """The document in ``text`` (from file ``name``); malformed YAML raises ``error``."""
    try:
        return yaml.load(text, Loader=_Loader)  # a SafeLoader: no arbitrary objects
    except _Refused as exc:
        mark = exc.problem_mark
        raise error(
            f"{name}: line {mark.line + 1}, column {mark.column + 1}: {exc.problem}"
        ) from None
    except yaml.reader.ReaderError as exc:
        line = text.count("\n", 0, exc.position) + 1
        code = exc.character if isinstance(exc.character, int) else ord(exc.character)
        raise error(
            f"{name}: line {line}: character U+{code:04X} is not allowed in YAML: remove it"
        ) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        why = getattr(exc, "problem", None)
        raise error(f"{name}: not valid YAML{where}" + (f": {why}" if why else "")) from None
    except RecursionError:
        raise error(f"{name}: nested too deeply") from None
    except ValueError as exc:  # a value yaml cannot convert (a timestamp out of range, ...)
        raise error(f"{name}: a value cannot be read: {str(exc).split(':', 1)[0]}") from None


def file_label(path: str | Path) -> str:
    """How a message names the file: as given, or quoted if it holds unprintable characters
    (so that the message stays one line)."""
    name = str(path)
    return name if name.isprintable() else repr(name)


def read_yaml(path: str | Path, error: type[ValueError], missing_hint: str = "") -> Any:
    """The parsed document of ``path``; a missing, unusable or malformed file raises ``error``
    with a one-line message that starts with the file's name (:func:`file_label`)."""
    p = Path(path)
    name = file_label(p)
    text = _decode(_read_bytes(p, name, error, missing_hint), name, error)
    return parse_yaml(text, name, error)
