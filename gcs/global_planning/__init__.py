"""Single-vehicle global planning (seed paper III.A): problem/result types, validity checks,
voxel grids, A*, any-angle smoothing and time parametrisation. Pure: no I/O, seeded RNGs.

Import the submodules directly (``from gcs.global_planning.astar import AStarPlanner``);
this package module re-exports only the OMPL-style foundation types.
"""

from gcs.global_planning.problem import (
    ConfigurablePlanner,
    ParamSpec,
    Planner,
    PlannerStatus,
    PlanningInputError,
    PlanningProblem,
    PlanResult,
    PlanStats,
    path_length_m,
)
from gcs.global_planning.validity import ValidityChecker, check_endpoints

__all__ = [
    "ConfigurablePlanner",
    "ParamSpec",
    "PlanResult",
    "PlanStats",
    "Planner",
    "PlannerStatus",
    "PlanningInputError",
    "PlanningProblem",
    "ValidityChecker",
    "check_endpoints",
    "path_length_m",
]
