"""OMPL's RRT* (pip ``ompl`` 2.x, nanobind bindings) as a peer on the same problem.

Same bounds, start, goal, steering range, goal bias and iteration count as ours; radius-based
near sets (``setKNearest(False)``) with OMPL's default rewire factor 1.1. Its state validity
is our exact point check (``ValidityChecker.is_valid``); OMPL checks motions by discrete
samples at ``resolution_m`` spacing, not continuously, so every returned path is re-verified
with our continuous segment check and counted as a success only when it passes. OMPL's goal
is a region of radius ``goal_connect_m`` around the goal; the last segment to the goal itself
is appended (and verified), as our planners join the goal from a node within that radius.
"""

from __future__ import annotations

import time

import numpy as np

from gcs.global_planning.problem import PlannerStatus, PlanningProblem, PlanResult, PlanStats
from gcs.global_planning.validity import ValidityChecker


def ompl_available() -> str | None:
    """None if OMPL's Python bindings import, else the reason."""
    try:
        import ompl.base
        import ompl.geometric  # noqa: F401
    except ImportError as exc:
        return f"ompl not importable: {exc}"
    return None


def seed_ompl(seed: int) -> None:
    """Seed OMPL's process-wide RNG. OMPL accepts this only before its first random number,
    so one seed covers all runs of a process: runs differ, but the sequence is repeatable."""
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_WARN)
    ou.RNG.setSeed(max(1, int(seed)))


def solve_ompl_rrtstar(problem: PlanningProblem, iterations: int, step_m: float,
                       goal_bias: float, goal_connect_m: float, seed: int,
                       resolution_m: float = 0.02) -> PlanResult:
    """One OMPL RRT* run; the result's stats.time_s covers setup and solve. ``seed`` is not
    used by OMPL (see :func:`seed_ompl`); it is kept for a uniform call."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_WARN)
    t0 = time.perf_counter()
    checker = ValidityChecker(problem.world, problem.clearance_m)
    space = ob.RealVectorStateSpace()
    lo, hi = problem.world.bounds.min_ned_m, problem.world.bounds.max_ned_m
    for a, b in zip(lo, hi, strict=True):
        space.addDimension(float(a), float(b))
    ss = og.SimpleSetup(space)

    def valid(state) -> bool:
        return bool(checker.is_valid(np.array([[state[0], state[1], state[2]]]))[0])

    ss.setStateValidityChecker(valid)
    space.setup()
    ss.getSpaceInformation().setStateValidityCheckingResolution(
        resolution_m / space.getMaximumExtent())
    start, goal = space.allocState(), space.allocState()
    for k in range(3):
        start[k] = float(problem.start_ned_m[k])
        goal[k] = float(problem.goal_ned_m[k])
    ss.setStartAndGoalStates(start, goal, float(goal_connect_m))
    planner = og.RRTstar(ss.getSpaceInformation())
    planner.setRange(float(step_m))
    planner.setGoalBias(float(goal_bias))
    planner.setKNearest(False)
    ss.setPlanner(planner)
    ss.setup()
    status = ss.solve(ob.PlannerTerminationCondition(
        lambda: planner.numIterations() >= iterations))
    elapsed = time.perf_counter() - t0
    stats = PlanStats(elapsed, iterations=int(planner.numIterations()),
                      extra={"ompl_status": str(status)})
    if not ss.haveExactSolutionPath():
        return PlanResult.failure(PlannerStatus.TIMEOUT, f"OMPL RRT*: {status}", stats)
    path = ss.getSolutionPath()
    pts = np.array([[path.getState(i)[k] for k in range(3)]
                    for i in range(path.getStateCount())])
    if np.linalg.norm(pts[-1] - problem.goal_ned_m) > 1e-9:
        pts = np.vstack([pts, problem.goal_ned_m])
    if not checker.path_valid(pts):
        return PlanResult.failure(PlannerStatus.NO_PATH,
                                  "OMPL RRT* path fails the continuous segment check", stats)
    return PlanResult.success(PlannerStatus.EXACT, pts, stats)


__all__ = ["ompl_available", "seed_ompl", "solve_ompl_rrtstar"]
