"""The one exception the scenario loader raises for bad input."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from gcs.config.schema import Issue
from gcs.errors import UserError


class ScenarioError(UserError):
    """Bad scenario input. ``issues`` lists every problem found (dotted path, value, reason).

    ``str()`` is one line: ``FILE: PATH = VALUE: REASON``, several joined by ``; ``.
    """

    def __init__(self, path: Path | str, issues: Sequence[Issue]) -> None:
        self.path = Path(path)
        self.issues = tuple(issues)
        parts = [i.render() for i in self.issues]
        head = f"{self.path}: "
        if len(parts) > 1:
            head += f"{len(parts)} problems: "
        super().__init__(head + "; ".join(parts))
