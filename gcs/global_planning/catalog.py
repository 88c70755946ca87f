"""The single-vehicle global planners by name (for ``gcs plan`` and the benchmarks).

Names: ``astar`` (grid A*), ``astar-smooth`` (grid A* then any-angle shortcuts), ``rrt``
(the paper's baseline RRT*), ``mrrt`` (the paper's M-RRT*). The scenario file's
``planning.planner`` spellings (``astar_smooth``, ``rrt_star``, ``m_rrt_star``) are accepted.
Planner modules are imported when asked for, so a missing optional one only breaks its name.
"""

from __future__ import annotations

import importlib
from typing import Any

from gcs.global_planning.problem import ConfigurablePlanner, PlanningInputError

PLANNER_NAMES = ("astar", "astar-smooth", "rrt", "mrrt")
SCENARIO_ALIASES = {"astar_smooth": "astar-smooth", "rrt_star": "rrt", "m_rrt_star": "mrrt"}
LABELS = {"astar": "A*", "astar-smooth": "A*+smoothing", "rrt": "RRT*", "mrrt": "M-RRT*"}
_CLASSES = {
    "astar": ("gcs.global_planning.astar", "AStarPlanner"),
    "astar-smooth": ("gcs.global_planning.smoothing", "SmoothedAStarPlanner"),
    "rrt": ("gcs.global_planning.rrt_star", "RRTStar"),
    "mrrt": ("gcs.global_planning.mrrt_star", "MRRTStar"),
}


def canonical_name(name: str) -> str:
    """The catalog name for ``name`` (either spelling); PlanningInputError if unknown."""
    n = SCENARIO_ALIASES.get(name, name)
    if n not in PLANNER_NAMES:
        raise PlanningInputError(f"unknown planner {name!r}; known: {', '.join(PLANNER_NAMES)}")
    return n


def planner_class(name: str) -> type[ConfigurablePlanner]:
    """The planner class for ``name`` (either spelling)."""
    module, cls = _CLASSES[canonical_name(name)]
    return getattr(importlib.import_module(module), cls)


def make_planner(name: str, **overrides: Any) -> ConfigurablePlanner:
    """A fresh planner for ``name`` with validated parameter overrides."""
    return planner_class(name)(**overrides)


__all__ = ["LABELS", "PLANNER_NAMES", "canonical_name", "make_planner", "planner_class"]
