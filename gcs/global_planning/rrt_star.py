"""RRT* as the seed paper's *baseline*: choose the best parent once, never rewire.

Method: Karaman & Frazzoli, "Sampling-based algorithms for optimal motion planning",
IJRR 30(7), 2011, Algorithm 6 (RRT*), and the seed paper (Two-Stage Multi-UAV Planning,
section III.A.1): "the RRT* algorithm we used before selects the parent node only one time
after inserting the new node". So the baseline runs Algorithm 6 lines 1–11 (Sample, Nearest,
Steer, ObstacleFree, Near, ChooseParent) and *omits* lines 12–15 (Rewire). The paper's
modified RRT* (``mrrt_star.MRRTStar``) adds the rewiring back; it shares everything here.

One iteration = one sample (the paper's "500 iterations"):

- Sample: the goal with probability ``goal_bias``, else uniform in the world bounds.
- Nearest / Steer: ``x_new`` is at most ``step_m`` from the nearest tree node towards the sample.
- ObstacleFree: ``x_new`` keeps ``clearance_m`` from every primitive and bound face and the
  segment nearest→x_new is clear (continuous check of the :class:`ValidityChecker`);
  otherwise the sample is dropped (it still counts as an iteration).
- Near: nodes within r_n = min(γ·(log n / n)^(1/d), step_m), d = 3, n = tree size, with
  γ = gamma_factor · γ*, γ* = 2(1 + 1/d)^(1/d) (μ(X)/ζ_d)^(1/d) (K&F Thm 38; μ(X) is the
  bounds' volume, an upper bound of the free volume, ζ_3 = 4π/3). The nearest node is
  always a candidate.
- ChooseParent: the candidate minimising cost(parent) + ‖parent − x_new‖ whose segment is clear.

A tree node within ``goal_connect_m`` of the goal with a clear segment to it is a goal
parent; the returned path goes through the goal parent of least cost-to-goal (EXACT, ending
exactly at the goal). All iterations run (anytime planner, as in the paper). Without a goal
parent the tree node nearest the goal is returned as APPROXIMATE when it is within the
problem's ``goal_tolerance_m``; otherwise the status is TIMEOUT ("the budget ran out", OMPL's
meaning: the iteration budget or ``time_limit_s``, the message says which). A sampling planner
never proves disconnection, so it never answers NO_PATH.

Nearest-neighbour queries use a scipy cKDTree over the older nodes, rebuilt every
``kd_batch`` insertions, plus a brute-force scan of the newest nodes. Units: metres, seconds.
"""

from __future__ import annotations

import math
import time
from typing import ClassVar

import numpy as np
from scipy.spatial import cKDTree

from gcs.global_planning.problem import (
    ConfigurablePlanner,
    ParamSpec,
    PlannerStatus,
    PlanningProblem,
    PlanResult,
    PlanStats,
)
from gcs.global_planning.validity import ValidityChecker, check_endpoints

DIM = 3
UNIT_BALL_VOLUME_3D = 4.0 * math.pi / 3.0
COST_EPS_M = 1e-9  # a rewire must shorten the path by more than this (avoids float churn)


def gamma_star(volume_m3: float, dim: int = DIM) -> float:
    """Karaman & Frazzoli's lower bound γ*_RRT* for a free volume ``volume_m3`` (m^dim)."""
    zeta = UNIT_BALL_VOLUME_3D if dim == 3 else math.pi ** (dim / 2) / math.gamma(dim / 2 + 1)
    return 2.0 * (1.0 + 1.0 / dim) ** (1.0 / dim) * (volume_m3 / zeta) ** (1.0 / dim)


def near_radius_m(n_nodes: int, gamma: float, step_m: float, dim: int = DIM) -> float:
    """r_n = min(γ·(log n / n)^(1/d), step_m) for a tree of ``n_nodes`` nodes (0 for n ≤ 1)."""
    if n_nodes <= 1:
        return 0.0
    return min(gamma * (math.log(n_nodes) / n_nodes) ** (1.0 / dim), step_m)


class PointIndex:
    """Nearest / radius queries over a growing (N, 3) point set.

    A cKDTree covers the first ``kd_n`` points; the newer ones (fewer than ``batch``) are
    scanned by brute force; the tree is rebuilt once ``batch`` points are pending.
    """

    def __init__(self, capacity: int, batch: int) -> None:
        self.points = np.empty((capacity, DIM))
        self.size = 0
        self.batch = batch
        self._kd: cKDTree | None = None
        self._kd_n = 0
        self.rebuilds = 0

    def add(self, p: np.ndarray) -> int:
        i = self.size
        self.points[i] = p
        self.size += 1
        if self.size - self._kd_n >= self.batch:
            self._kd = cKDTree(self.points[: self.size])
            self._kd_n = self.size
            self.rebuilds += 1
        return i

    def nearest(self, x: np.ndarray) -> tuple[int, float]:
        """Index and distance (m) of the point nearest ``x`` (the index must be non-empty)."""
        best_i, best_d = -1, math.inf
        if self._kd is not None:
            d, i = self._kd.query(x)
            best_i, best_d = int(i), float(d)
        if self.size > self._kd_n:
            tail = self.points[self._kd_n : self.size]
            dt = np.linalg.norm(tail - x, axis=1)
            k = int(np.argmin(dt))
            if dt[k] < best_d:
                best_i, best_d = self._kd_n + k, float(dt[k])
        return best_i, best_d

    def within(self, x: np.ndarray, r: float) -> np.ndarray:
        """Indices (sorted) of the points at distance ≤ ``r`` (m) from ``x``."""
        parts = []
        if self._kd is not None and r > 0:
            parts.append(np.asarray(self._kd.query_ball_point(x, r), dtype=int))
        if self.size > self._kd_n:
            tail = self.points[self._kd_n : self.size]
            hit = np.flatnonzero(np.linalg.norm(tail - x, axis=1) <= r)
            parts.append(hit + self._kd_n)
        if not parts:
            return np.empty(0, dtype=int)
        return np.sort(np.concatenate(parts))


class Tree:
    """The search tree: positions (NED m), parent index (-1 for the root), edge length to the
    parent (m), cost-to-root (m) and child lists. Node 0 is the start."""

    def __init__(self, root_ned_m: np.ndarray, capacity: int, kd_batch: int) -> None:
        self.index = PointIndex(capacity, kd_batch)
        self.parent = np.full(capacity, -1, dtype=np.int64)
        self.edge_m = np.zeros(capacity)
        self.cost_m = np.zeros(capacity)
        self.children: list[list[int]] = []
        self.index.add(np.asarray(root_ned_m, float))
        self.children.append([])

    @property
    def size(self) -> int:
        return self.index.size

    @property
    def points(self) -> np.ndarray:
        """(size, 3) node positions (a view)."""
        return self.index.points[: self.size]

    def add(self, p: np.ndarray, parent: int, edge_m: float) -> int:
        k = self.index.add(p)
        self.parent[k] = parent
        self.edge_m[k] = edge_m
        self.cost_m[k] = self.cost_m[parent] + edge_m
        self.children.append([])
        self.children[parent].append(k)
        return k

    def reparent(self, node: int, new_parent: int, edge_m: float) -> int:
        """Hang ``node`` under ``new_parent`` and recompute the costs of its whole subtree as
        parent cost + edge length. Returns how many descendants were updated."""
        old = int(self.parent[node])
        self.children[old].remove(node)
        self.children[new_parent].append(node)
        self.parent[node] = new_parent
        self.edge_m[node] = edge_m
        self.cost_m[node] = self.cost_m[new_parent] + edge_m
        updated = 0
        stack = list(self.children[node])
        while stack:
            c = stack.pop()
            self.cost_m[c] = self.cost_m[self.parent[c]] + self.edge_m[c]
            updated += 1
            stack.extend(self.children[c])
        return updated

    def edges_ned_m(self) -> np.ndarray:
        """(size − 1, 2, 3) every edge as (parent position, child position)."""
        kids = np.arange(1, self.size)
        return np.stack([self.points[self.parent[kids]], self.points[kids]], axis=1)

    def path_to(self, node: int) -> np.ndarray:
        """(K, 3) positions from the root to ``node``."""
        chain = []
        i = node
        while i >= 0:
            chain.append(i)
            i = int(self.parent[i])
        return self.points[chain[::-1]].copy()


class TreeSearch:
    """The state of one solve, advanced one iteration at a time (tests inspect the tree in
    between). ``rewire`` selects M-RRT* (True) or the paper's baseline (False)."""

    def __init__(self, problem: PlanningProblem, config: dict, seed: int, rewire: bool,
                 checker: ValidityChecker) -> None:
        self.problem = problem
        self.checker = checker
        self.rewire_enabled = rewire
        self.rng = np.random.default_rng(seed)
        self.step_m = float(config["step_m"])
        self.goal_bias = float(config["goal_bias"])
        self.goal_connect_m = float(config["goal_connect_m"]) or self.step_m
        bounds = problem.world.bounds
        self.lo, self.hi = bounds.min_ned_m, bounds.max_ned_m
        volume = float(np.prod(self.hi - self.lo))
        self.gamma = float(config["gamma_factor"]) * gamma_star(volume)
        self.goal = problem.goal_ned_m
        self.tree = Tree(problem.start_ned_m, int(config["iterations"]) + 1,
                         int(config["kd_batch"]))
        self.goal_parents: list[int] = []
        self.iterations = 0
        self.rewires = 0
        self.propagated = 0
        self.segment_checks = 0
        self._consider_goal_parent(0)

    def _segment_free(self, a: np.ndarray, b: np.ndarray) -> bool:
        self.segment_checks += 1
        return bool(self.checker.segment_valid(a, b))

    def _consider_goal_parent(self, k: int) -> None:
        p = self.tree.points[k]
        if np.linalg.norm(p - self.goal) <= self.goal_connect_m and self._segment_free(p,
                                                                                   self.goal):
            self.goal_parents.append(k)

    def sample(self) -> np.ndarray:
        """Draw one sample. Always consumes the same random numbers, so the baseline and
        M-RRT* see the same sample sequence for the same seed."""
        u_goal = self.rng.random()
        x = self.rng.uniform(self.lo, self.hi)
        return self.goal.copy() if u_goal < self.goal_bias else x

    def iterate(self) -> int:
        """Run one iteration; return the new node's index or -1 if the sample was dropped."""
        self.iterations += 1
        x_rand = self.sample()
        tree = self.tree
        i_near, d_near = tree.index.nearest(x_rand)
        if d_near <= 1e-12:
            return -1
        x_near = tree.points[i_near]
        x_new = x_near + (x_rand - x_near) * min(1.0, self.step_m / d_near)
        if not bool(self.checker.is_valid(x_new[None, :])[0]):
            return -1
        if not self._segment_free(x_near, x_new):
            return -1
        r = near_radius_m(tree.size, self.gamma, self.step_m)
        near = tree.index.within(x_new, r)
        near = near[near != i_near]
        d = np.linalg.norm(tree.points[near] - x_new, axis=1)
        keep = d > 1e-12
        near, d = near[keep], d[keep]
        # ChooseParent: the nearest node is known to be reachable; only cheaper candidates
        # need a segment check, tried in increasing cost order.
        best_edge = float(np.linalg.norm(x_near - x_new))
        best, best_cost = i_near, tree.cost_m[i_near] + best_edge
        via = tree.cost_m[near] + d
        for j in np.argsort(via, kind="stable"):
            if via[j] >= best_cost:
                break
            if self._segment_free(tree.points[near[j]], x_new):
                best, best_edge, best_cost = int(near[j]), float(d[j]), float(via[j])
                break
        k = tree.add(x_new, best, best_edge)
        if self.rewire_enabled:
            self._rewire(k, near, d)
        self._consider_goal_parent(k)
        return k

    def _rewire(self, k: int, near: np.ndarray, d: np.ndarray) -> None:
        """K&F Algorithm 6 lines 12–15 (the paper's modification): re-parent every near node
        through ``k`` when that shortens its path to the start, and propagate."""
        tree = self.tree
        x_new = tree.points[k]
        for j, dj in zip(near.tolist(), d.tolist(), strict=True):
            if j == tree.parent[k]:
                continue
            if tree.cost_m[k] + dj < tree.cost_m[j] - COST_EPS_M and self._segment_free(
                    x_new, tree.points[j]):
                self.propagated += tree.reparent(j, k, dj)
                self.rewires += 1

    def best_goal_parent(self) -> int:
        """The goal parent of least cost-to-goal, or -1."""
        if not self.goal_parents:
            return -1
        gp = np.asarray(self.goal_parents)
        total = self.tree.cost_m[gp] + np.linalg.norm(self.tree.points[gp] - self.goal, axis=1)
        return int(gp[int(np.argmin(total))])

    def result(self, time_s: float, stop_reason: str) -> PlanResult:
        tree = self.tree
        stats = PlanStats(
            time_s=time_s, iterations=self.iterations, nodes=tree.size,
            extra={"rewires": self.rewires, "propagated_nodes": self.propagated,
                   "segment_checks": self.segment_checks, "kd_rebuilds": tree.index.rebuilds,
                   "goal_parents": len(self.goal_parents), "gamma": self.gamma,
                   "final_radius_m": near_radius_m(tree.size, self.gamma, self.step_m),
                   "stop_reason": stop_reason})
        g = self.best_goal_parent()
        if g >= 0:
            path = tree.path_to(g)
            if np.linalg.norm(path[-1] - self.goal) > 0.0:  # a goal sample may sit on it
                path = np.vstack([path, self.goal[None, :]])
            return PlanResult.success(PlannerStatus.EXACT, path, stats)
        i, dist = tree.index.nearest(self.goal)
        tol = self.problem.goal_tolerance_m
        if tol > 0 and dist <= tol:
            return PlanResult.success(
                PlannerStatus.APPROXIMATE, tree.path_to(i), stats,
                f"goal not reached; nearest tree node {dist:.3f} m from it (tolerance {tol} m)")
        budget = ("time_limit_s" if stop_reason == "time_limit"
                  else f"iteration budget ({self.iterations})")
        return PlanResult.failure(
            PlannerStatus.TIMEOUT,
            f"{budget} ran out before the tree reached the goal (nearest node {dist:.3f} m "
            f"away, goal_tolerance_m {tol})", stats)


class RRTStar(ConfigurablePlanner):
    """The paper's baseline RRT*: ChooseParent once per new node, no rewiring."""

    name: ClassVar[str] = "rrt_star"
    REWIRE: ClassVar[bool] = False
    PARAMS: ClassVar[tuple[ParamSpec, ...]] = (
        ParamSpec("iterations", int, 500, (1, 10_000_000), "samples drawn (the paper: 500)"),
        ParamSpec("step_m", float, 1.0, (1e-3, None), "steering step η: longest edge (m)"),
        ParamSpec("goal_bias", float, 0.05, (0.0, 1.0), "probability of sampling the goal"),
        ParamSpec("gamma_factor", float, 1.1, (0.0, None),
                  "γ = gamma_factor·γ*_RRT* (K&F Thm 38; OMPL's rewire_factor)"),
        ParamSpec("goal_connect_m", float, 0.0, (0.0, None),
                  "a node this close (m) with a clear segment joins the goal; 0 = step_m"),
        ParamSpec("kd_batch", int, 64, (1, None), "cKDTree rebuilt every this many nodes"),
    )

    def start(self, problem: PlanningProblem, seed: int = 0,
              checker: ValidityChecker | None = None) -> TreeSearch | PlanResult:
        """Validate start and goal; return the search, or the INVALID_* result."""
        t0 = time.perf_counter()
        checker = checker or ValidityChecker(problem.world, problem.clearance_m)
        invalid = check_endpoints(problem, checker, t0)
        if invalid is not None:
            return invalid
        return TreeSearch(problem, self.config, seed, self.REWIRE, checker)

    def solve(self, problem: PlanningProblem, seed: int = 0) -> PlanResult:
        return self.solve_with_tree(problem, seed)[0]

    def solve_with_tree(self, problem: PlanningProblem,
                        seed: int = 0) -> tuple[PlanResult, Tree | None]:
        """Like :meth:`solve`, and also the final tree (None for INVALID_START/GOAL)."""
        t0 = time.perf_counter()
        search = self.start(problem, seed)
        if isinstance(search, PlanResult):
            return search, None
        deadline = t0 + problem.time_limit_s
        stop = "iterations"
        for _ in range(self.config["iterations"]):
            if time.perf_counter() > deadline:
                stop = "time_limit"
                break
            search.iterate()
        return search.result(time.perf_counter() - t0, stop), search.tree


__all__ = ["PointIndex", "RRTStar", "Tree", "TreeSearch", "gamma_star", "near_radius_m"]
