"""The planning problem, result types and declared planner parameters (OMPL-style split).

A :class:`PlanningProblem` says *what* to solve (world, start, goal, clearance, tolerance,
time limit; local NED, metres, seconds). A planner says *how*: it declares its tunable
parameters as :class:`ParamSpec` entries so a benchmark can list and sweep them, is built with
``Planner(**overrides)`` (validated against the specs), and answers ``solve(problem, seed)``
with a :class:`PlanResult` carrying a :class:`PlannerStatus`, never a tuple of ``None``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from gcs.errors import UserError
from gcs.model.world import World


class PlanningInputError(UserError, ValueError):
    """A problem field or planner parameter is malformed (names the field and the value)."""


class PlannerStatus(Enum):
    """Outcome of one ``solve`` call."""

    EXACT = "exact"  # the path ends at the goal
    APPROXIMATE = "approximate"  # the path ends within goal_tolerance_m of the goal
    TIMEOUT = "timeout"  # time_limit_s ran out before any acceptable path was found
    INVALID_START = "invalid_start"  # start outside bounds or closer than clearance_m
    INVALID_GOAL = "invalid_goal"  # goal outside bounds or closer than clearance_m
    NO_PATH = "no_path"  # the search space was exhausted: start and goal are not connected

    @property
    def solved(self) -> bool:
        return self in (PlannerStatus.EXACT, PlannerStatus.APPROXIMATE)


def _point3(name: str, value: Any) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,):
        raise PlanningInputError(
            f"planning problem {name} must be 3 numbers (NED m), got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise PlanningInputError(f"planning problem {name} must be finite, got {arr.tolist()}")
    return arr


def _nonneg(name: str, value: float, strictly: bool = False) -> float:
    v = float(value)
    ok = math.isfinite(v) and (v > 0 if strictly else v >= 0)
    if not ok:
        need = "> 0" if strictly else "≥ 0"
        raise PlanningInputError(f"planning problem {name} must be a finite number {need}, "
                                 f"got {value!r}")
    return v


@dataclass(frozen=True)
class PlanningProblem:
    """One single-vehicle query in local NED.

    ``clearance_m`` is the minimum distance (m) from every static primitive that the vehicle
    centre must keep (vehicle radius + safety margin). ``goal_tolerance_m`` is how close (m) a
    path end must come to the goal to count as APPROXIMATE (0: only EXACT counts).
    ``time_limit_s`` bounds the wall-clock time of ``solve``.
    """

    world: World
    start_ned_m: np.ndarray
    goal_ned_m: np.ndarray
    clearance_m: float = 0.25
    goal_tolerance_m: float = 0.0
    time_limit_s: float = 10.0

    def __post_init__(self) -> None:
        if not isinstance(self.world, World):
            raise PlanningInputError(f"planning problem world must be a World, got "
                                     f"{type(self.world).__name__}")
        object.__setattr__(self, "start_ned_m", _point3("start_ned_m", self.start_ned_m))
        object.__setattr__(self, "goal_ned_m", _point3("goal_ned_m", self.goal_ned_m))
        object.__setattr__(self, "clearance_m", _nonneg("clearance_m", self.clearance_m))
        object.__setattr__(self, "goal_tolerance_m",
                           _nonneg("goal_tolerance_m", self.goal_tolerance_m))
        object.__setattr__(self, "time_limit_s",
                           _nonneg("time_limit_s", self.time_limit_s, strictly=True))

    @property
    def straight_line_m(self) -> float:
        """Euclidean start–goal distance (m): a lower bound on any path's length."""
        return float(np.linalg.norm(self.goal_ned_m - self.start_ned_m))


@dataclass(frozen=True)
class PlanStats:
    """What a solve cost: wall time (s), A* expansions or RRT iterations, nodes created."""

    time_s: float
    expansions: int = 0
    iterations: int = 0
    nodes: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


def path_length_m(path_ned_m: np.ndarray) -> float:
    """Length (m) of a (K, 3) polyline (0 for fewer than two points)."""
    p = np.asarray(path_ned_m, float)
    if len(p) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def drop_collinear(path_ned_m: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """The path without repeated points and without vertices where the direction is unchanged."""
    p = np.asarray(path_ned_m, float).reshape(-1, 3)
    keep = np.ones(len(p), bool)
    keep[1:] = np.linalg.norm(np.diff(p, axis=0), axis=1) > tol
    p = p[keep]
    if len(p) < 3:
        return p
    d = np.diff(p, axis=0)
    u = d / np.linalg.norm(d, axis=1)[:, None]
    turn = np.linalg.norm(np.cross(u[:-1], u[1:]), axis=1) > tol
    turn |= np.einsum("ij,ij->i", u[:-1], u[1:]) < 0  # a reversal is a corner too
    return np.vstack([p[:1], p[1:-1][turn], p[-1:]])


@dataclass(frozen=True)
class PlanResult:
    """A planner's answer. ``path_ned_m`` is (K, 3), empty (0, 3) unless ``status.solved``;
    ``cost_m`` is its length (m), ``inf`` when there is no path."""

    status: PlannerStatus
    path_ned_m: np.ndarray
    cost_m: float
    stats: PlanStats
    message: str = ""

    def __post_init__(self) -> None:
        p = np.asarray(self.path_ned_m, float).reshape(-1, 3)
        object.__setattr__(self, "path_ned_m", p)
        if self.status.solved and len(p) < 2:
            raise ValueError(f"a {self.status.name} result needs a path of ≥ 2 points")

    @property
    def solved(self) -> bool:
        return self.status.solved

    @classmethod
    def failure(cls, status: PlannerStatus, message: str, stats: PlanStats) -> PlanResult:
        """A result without a path (any non-solved status)."""
        if status.solved:
            raise ValueError(f"failure() needs a non-solved status, got {status.name}")
        return cls(status, np.empty((0, 3)), float("inf"), stats, message)

    @classmethod
    def success(cls, status: PlannerStatus, path_ned_m: np.ndarray, stats: PlanStats,
                message: str = "") -> PlanResult:
        """A result with a path; the cost is the polyline length."""
        p = np.asarray(path_ned_m, float).reshape(-1, 3)
        return cls(status, p, path_length_m(p), stats, message)


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class ParamSpec:
    """One declared planner parameter: ``type`` is int, float, bool or str; ``range`` is an
    inclusive (lo, hi) for numbers (None = unbounded) or the allowed values for str."""

    name: str
    type: type
    default: Any
    range: tuple[Any, ...] | None = None
    help: str = ""

    def validate(self, value: Any, owner: str = "planner") -> Any:
        """Return ``value`` converted to ``type`` or raise :class:`PlanningInputError`."""
        where = f"{owner} parameter {self.name}"
        if self.type is bool:
            if not isinstance(value, bool | np.bool_):
                raise PlanningInputError(f"{where} must be true/false, got {value!r}")
            return bool(value)
        if self.type is int:
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise PlanningInputError(f"{where} must be an integer, got {value!r}")
            v: Any = int(value)
        elif self.type is float:
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise PlanningInputError(f"{where} must be a number, got {value!r}")
            v = float(value)
            if not math.isfinite(v):
                raise PlanningInputError(f"{where} must be finite, got {value!r}")
        elif self.type is str:
            if not isinstance(value, str):
                raise PlanningInputError(f"{where} must be a string, got {value!r}")
            if self.range is not None and value not in self.range:
                raise PlanningInputError(f"{where} must be one of {list(self.range)}, "
                                         f"got {value!r}")
            return value
        else:
            raise TypeError(f"ParamSpec {self.name}: unsupported type {self.type!r}")
        if self.range is not None:
            lo, hi = self.range
            if (lo is not None and v < lo) or (hi is not None and v > hi):
                raise PlanningInputError(f"{where} must be in [{lo}, {hi}], got {value!r}")
        return v


@runtime_checkable
class Planner(Protocol):
    """What every planner offers."""

    name: str

    @classmethod
    def params(cls) -> tuple[ParamSpec, ...]: ...

    def solve(self, problem: PlanningProblem, seed: int = 0) -> PlanResult: ...


class ConfigurablePlanner:
    """Base class: declare ``PARAMS`` and get validated ``__init__(**overrides)``.

    Values are read with ``self.config[name]``; ``describe()`` gives name → value for reports.
    """

    name: ClassVar[str] = "planner"
    PARAMS: ClassVar[tuple[ParamSpec, ...]] = ()

    def __init__(self, **overrides: Any) -> None:
        specs = {s.name: s for s in self.PARAMS}
        unknown = sorted(set(overrides) - set(specs))
        if unknown:
            raise PlanningInputError(f"{self.name}: unknown parameter(s) {unknown}; "
                                     f"known: {sorted(specs)}")
        self.config: dict[str, Any] = {}
        for spec in self.PARAMS:
            value = overrides.get(spec.name, spec.default)
            self.config[spec.name] = spec.validate(value, owner=self.name)

    @classmethod
    def params(cls) -> tuple[ParamSpec, ...]:
        return cls.PARAMS

    def describe(self) -> dict[str, Any]:
        return dict(self.config)

    def solve(self, problem: PlanningProblem, seed: int = 0) -> PlanResult:  # pragma: no cover
        raise NotImplementedError

