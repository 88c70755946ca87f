"""A minimal TOML writer for scenario documents (tomllib reads, the stdlib has no writer).

Handles what scenarios use: nested tables, arrays of tables, strings, booleans, integers,
floats and arrays. Tables inside array-of-table entries are written inline. Used by tests
and by tools that generate scenarios (e.g. seeded random forests for benchmarks).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from typing import Any

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(key: str) -> str:
    return key if _BARE_KEY.match(key) else json.dumps(key)


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items()) + " }"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def _is_table_array(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, Mapping) for v in value)


def _write_table(table: Mapping[str, Any], prefix: str, out: list[str]) -> None:
    nested = {k: v for k, v in table.items() if isinstance(v, Mapping) or _is_table_array(v)}
    for k, v in table.items():
        if k not in nested:
            out.append(f"{_key(k)} = {_value(v)}")
    for k, v in nested.items():
        name = f"{prefix}.{_key(k)}" if prefix else _key(k)
        if isinstance(v, Mapping):
            out += ["", f"[{name}]"]
            _write_table(v, name, out)
        else:
            for item in v:
                out += ["", f"[[{name}]]"]
                out += [f"{_key(ik)} = {_value(iv)}" for ik, iv in item.items()]


def dumps(doc: Mapping[str, Any]) -> str:
    """TOML text of ``doc`` such that ``tomllib.loads(dumps(doc)) == doc`` (for scenario data)."""
    out: list[str] = []
    _write_table(doc, "", out)
    return "\n".join(out).lstrip("\n") + "\n"
