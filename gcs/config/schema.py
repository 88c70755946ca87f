"""A small declarative schema for TOML documents: types, ranges, required/optional, no unknown keys.

A schema is a tree of nodes (:class:`Table`, :class:`ListOf`, :class:`Vec`, :class:`Num`,
:class:`Str`, :class:`Bool`, :class:`Tagged`). ``node.check(value, path, issues)`` returns the
value with defaults filled in, or :data:`INVALID`, and appends one :class:`Issue` per problem
(with the dotted path, e.g. ``obstacles.cylinders[3].radius_m``), so that every problem of a
file is reported at once. Nothing is clamped or coerced except int → float for numbers.

The same tree documents itself: :func:`describe` yields one row per field for docs/scenarios.md.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any


class _Invalid:
    """Marker for a value that failed validation (its issue is already recorded)."""

    def __repr__(self) -> str:
        return "INVALID"


INVALID: Any = _Invalid()
_MISSING = object()


@dataclass(frozen=True)
class Issue:
    """One problem in a scenario: where (dotted path), what value, and why."""

    path: str
    message: str
    value: Any = _MISSING

    def render(self) -> str:
        if self.value is _MISSING:
            return f"{self.path}: {self.message}" if self.path else self.message
        return f"{self.path or 'value'} = {show_value(self.value)}: {self.message}"


def show_value(value: Any, limit: int = 60) -> str:
    """A short, TOML-like rendering of a value for error messages."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, str):
        text = '"' + value.replace('"', '\\"') + '"'
    elif isinstance(value, Mapping):
        text = "{" + ", ".join(f"{k} = {show_value(v, limit)}" for k, v in value.items()) + "}"
    elif isinstance(value, list | tuple):
        text = "[" + ", ".join(show_value(v, limit) for v in value) + "]"
    else:
        text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def join(path: str, key: str | int) -> str:
    """Extend a dotted path with a key (``a.b``) or an index (``a[3]``)."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def _type_name(value: Any) -> str:
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "float"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list):
        return "array"
    if isinstance(value, Mapping):
        return "table"
    return type(value).__name__


class Node:
    """Base of all schema nodes."""

    type_doc = "?"

    def check(self, value: Any, path: str, issues: list[Issue]) -> Any:
        raise NotImplementedError


@dataclass(frozen=True)
class Num(Node):
    """A finite number. ``integer=True`` accepts only integers; floats accept integers too."""

    integer: bool = False
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None

    @property
    def type_doc(self) -> str:
        base = "integer" if self.integer else "float"
        parts = []
        if self.gt is not None:
            parts.append(f"> {self.gt:g}")
        if self.ge is not None:
            parts.append(f"≥ {self.ge:g}")
        if self.lt is not None:
            parts.append(f"< {self.lt:g}")
        if self.le is not None:
            parts.append(f"≤ {self.le:g}")
        return f"{base} ({', '.join(parts)})" if parts else base

    def check(self, value: Any, path: str, issues: list[Issue]) -> Any:
        ok_type = isinstance(value, int) if self.integer else isinstance(value, int | float)
        if isinstance(value, bool) or not ok_type:
            want = "an integer" if self.integer else "a number"
            issues.append(Issue(path, f"expected {want}, got {_type_name(value)}", value))
            return INVALID
        if not math.isfinite(value):
            issues.append(Issue(path, "must be a finite number", value))
            return INVALID
        for bound, bad, text in (
            (self.ge, lambda b: value < b, "≥"),
            (self.gt, lambda b: value <= b, ">"),
            (self.le, lambda b: value > b, "≤"),
            (self.lt, lambda b: value >= b, "<"),
        ):
            if bound is not None and bad(bound):
                issues.append(Issue(path, f"must be {text} {bound:g}", value))
                return INVALID
        return value if self.integer else float(value)


@dataclass(frozen=True)
class Str(Node):
    """A string, optionally one of ``choices`` (case-sensitive)."""

    choices: tuple[str, ...] | None = None
    nonempty: bool = True

    @property
    def type_doc(self) -> str:
        if self.choices:
            return "string: " + " | ".join(f'"{c}"' for c in self.choices)
        return "string"

    def check(self, value: Any, path: str, issues: list[Issue]) -> Any:
        if not isinstance(value, str):
            issues.append(Issue(path, f"expected a string, got {_type_name(value)}", value))
            return INVALID
        if self.nonempty and not value.strip():
            issues.append(Issue(path, "must not be empty", value))
            return INVALID
        if self.choices is not None and value not in self.choices:
            issues.append(Issue(path, f"must be one of {', '.join(self.choices)}", value))
            return INVALID
        return value


@dataclass(frozen=True)
class Bool(Node):
    type_doc = "boolean"

    def check(self, value: Any, path: str, issues: list[Issue]) -> Any:
        if not isinstance(value, bool):
            issues.append(Issue(path, f"expected true or false, got {_type_name(value)}", value))
            return INVALID
        return value


@dataclass(frozen=True)
class ListOf(Node):
    """An array of ``item`` with a length range."""

    item: Node
    min_len: int = 0
    max_len: int | None = None

    @property
    def type_doc(self) -> str:
        if self.min_len == self.max_len:
            return f"array of {self.min_len} × {self.item.type_doc}"
        return f"array of {self.item.type_doc}"

    def check(self, value: Any, path: str, issues: list[Issue]) -> Any:
        if not isinstance(value, list):
            issues.append(Issue(path, f"expected an array, got {_type_name(value)}", value))
            return INVALID
        if len(value) < self.min_len or (self.max_len is not None and len(value) > self.max_len):
            span = (
                f"exactly {self.min_len}" if self.max_len == self.min_len
                else f"at least {self.min_len}" if self.max_len is None
                else f"{self.min_len} to {self.max_len}"
            )
            issues.append(Issue(path, f"needs {span} entries, got {len(value)}", value))
            return INVALID
        out = [self.item.check(v, join(path, i), issues) for i, v in enumerate(value)]
        return INVALID if any(v is INVALID for v in out) else out


def Vec(n: int, item: Node | None = None) -> ListOf:  # noqa: N802 (reads like a type)
    """A fixed-length numeric array (e.g. ``[north, east, height]``)."""
    return ListOf(item or Num(), min_len=n, max_len=n)


@dataclass(frozen=True)
class Field:
    """A table entry: its node, whether it is required, its default, unit and meaning."""

    node: Node
    doc: str
    required: bool = False
    default: Any = None
    unit: str = ""


@dataclass(frozen=True)
class Table(Node):
    """A table with named fields; unknown keys are errors (with a spelling hint)."""

    fields: dict[str, Field]
    doc: str = ""
    type_doc = "table"

    def check(self, value: Any, path: str, issues: list[Issue]) -> Any:
        if not isinstance(value, Mapping):
            issues.append(Issue(path, f"expected a table, got {_type_name(value)}", value))
            return INVALID
        out: dict[str, Any] = {}
        for key in value:
            if key not in self.fields:
                hint = difflib.get_close_matches(key, list(self.fields), n=1)
                known = f"did you mean {hint[0]!r}?" if hint else (
                    "known fields: " + ", ".join(self.fields) if self.fields else "no fields here"
                )
                issues.append(Issue(join(path, key), f"unknown field ({known})"))
        bad = False
        for key, spec in self.fields.items():
            if key in value:
                out[key] = spec.node.check(value[key], join(path, key), issues)
                bad = bad or out[key] is INVALID
            elif spec.required:
                issues.append(Issue(join(path, key), "required field is missing"))
                bad = True
            elif isinstance(spec.node, Table) and spec.default is None:
                # An omitted optional table is an empty one: its own defaults apply.
                out[key] = spec.node.check({}, join(path, key), issues)
                bad = bad or out[key] is INVALID
            else:
                out[key] = spec.default
        return INVALID if bad else out


@dataclass(frozen=True)
class Tagged(Node):
    """A table whose ``tag`` field selects which table schema applies (e.g. mission phases)."""

    tag: str
    variants: dict[str, Table]
    type_doc = "table"

    def check(self, value: Any, path: str, issues: list[Issue]) -> Any:
        if not isinstance(value, Mapping):
            issues.append(Issue(path, f"expected a table, got {_type_name(value)}", value))
            return INVALID
        kind = value.get(self.tag, _MISSING)
        if kind is _MISSING:
            issues.append(Issue(join(path, self.tag), "required field is missing"))
            return INVALID
        if kind not in self.variants:
            issues.append(Issue(join(path, self.tag),
                                f"must be one of {', '.join(self.variants)}", kind))
            return INVALID
        rest = {k: v for k, v in value.items() if k != self.tag}
        out = self.variants[kind].check(rest, path, issues)
        return INVALID if out is INVALID else {self.tag: kind, **out}


@dataclass(frozen=True)
class Row:
    """One documented field: dotted path (``[]`` marks array entries), type, unit, default."""

    path: str
    type_doc: str
    unit: str
    required: bool
    default: Any
    doc: str
    extra: dict[str, Any] = field(default_factory=dict)


def describe(node: Node, path: str = "") -> Iterator[Row]:
    """Walk a schema and yield one :class:`Row` per leaf or table field (for the docs)."""
    if isinstance(node, ListOf) and isinstance(node.item, Table | Tagged):
        yield from describe(node.item, path + "[]")
        return
    if isinstance(node, Tagged):
        for kind, table in node.variants.items():
            yield Row(join(path, node.tag), f'"{kind}"', "", True, None, table.doc)
            yield from describe(table, path)
        return
    if not isinstance(node, Table):
        return
    for key, spec in node.fields.items():
        sub = join(path, key)
        if not isinstance(spec.node, Table):
            yield Row(sub, spec.node.type_doc, spec.unit, spec.required, spec.default, spec.doc)
        yield from describe(spec.node, sub)
