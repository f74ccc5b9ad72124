"""YAML input with limits: file size, UTF-8, nesting depth, aliases and expanded size.

``yaml.safe_load`` accepts a "billion laughs" document (a few lines of nested aliases that
expand to 10^9 nodes) and any nesting depth; dartmpc's scenario, campaign and track files
are read with :func:`load_yaml_file` instead, which refuses them in milliseconds.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from dartmpc.errors import DartError

MAX_BYTES = 16 * 2**20
"""Largest YAML file read (bytes)."""
MAX_DEPTH = 64
"""Deepest nesting of mappings and sequences."""
MAX_ALIASES = 256
"""Most alias references (``*name``) in one document."""
MAX_NODES = 2_000_000
"""Most nodes of the document with every alias expanded."""


class _Limited(Exception):
    pass


class LimitedLoader(yaml.SafeLoader):
    """A SafeLoader that stops at :data:`MAX_DEPTH`, :data:`MAX_ALIASES` and
    :data:`MAX_NODES` (expanded size, counted on the node graph before construction)."""

    def __init__(self, stream: Any) -> None:
        super().__init__(stream)
        self._depth = 0
        self._aliases = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                raise _Limited(f"more than {MAX_ALIASES} aliases")
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise _Limited(f"nested deeper than {MAX_DEPTH} levels")
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def get_single_node(self) -> Any:
        node = super().get_single_node()
        if node is not None and self._aliases:
            _expanded_size(node)
        return node


def _expanded_size(root: yaml.Node) -> int:
    """Node count with aliases expanded (memoised per node: linear in the graph)."""
    sizes: dict[int, int] = {}

    def size(node: yaml.Node) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        total = 1
        if isinstance(node, yaml.SequenceNode):
            total += sum(size(c) for c in node.value)
        elif isinstance(node, yaml.MappingNode):
            total += sum(size(k) + size(v) for k, v in node.value)
        if total > MAX_NODES:
            raise _Limited(f"expands to more than {MAX_NODES} nodes (alias bomb)")
        sizes[key] = total
        return total

    return size(root)


def loads(text: str) -> Any:
    """Parse YAML text with the limits of :class:`LimitedLoader` (raises its errors)."""
    loader = LimitedLoader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def load_yaml_file(path: str | Path, error: type[DartError], what: str) -> Any:
    """Parse the YAML file ``path``; every problem raises ``error`` with one line starting
    with ``what`` and the path: unreadable, larger than :data:`MAX_BYTES`, not UTF-8, invalid
    YAML, too deep, too many aliases, too large once expanded."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_BYTES:
            raise error(f"{what} {p}: {size} bytes, more than the {MAX_BYTES} allowed")
        raw = p.read_bytes()
    except OSError as exc:
        raise error(f"{what} {p}: cannot read ({exc.strerror or type(exc).__name__})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what} {p}: not UTF-8 text (byte {raw[exc.start]:#04x} at offset "
                    f"{exc.start})") from None
    try:
        return loads(text)
    except _Limited as exc:
        raise error(f"{what} {p}: {exc}") from None
    except (yaml.YAMLError, RecursionError, ValueError, TypeError, OverflowError) as exc:
        first = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise error(f"{what} {p}: invalid YAML ({first})") from None
