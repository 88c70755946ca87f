"""Semantic checks of a built scenario, before anything flies.

Each check appends :class:`Issue` s naming the field path, the offending point(s) and the
numbers, so that a user can fix the file without reading code.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from gcs.config.schema import Issue, join
from gcs.config.types import FleetSpec, FormationSpec, MissionSpec, PhaseKind, WaypointSet
from gcs.model.geometry import Shape
from gcs.model.separation import SeparationSpec
from gcs.model.world import Bounds, MovingObstacle, PathMode

MAX_REPORTED = 3  # per check, so that a wholly wrong pattern does not produce 300 lines
_EPS = 1e-9

Label = Callable[[int], str]


def ned_label(points_ned_m: np.ndarray, noun: str) -> Label:
    """Label point i as ``noun i at N …, E …, height …`` (heights above ground)."""
    def label(i: int) -> str:
        n, e, d = points_ned_m[i]
        return f"{noun} {i} (N {n:.3f}, E {e:.3f}, height {-d + 0.0:.3f} m)"
    return label


def check_separation(points_ned_m: np.ndarray, spec: SeparationSpec, path: str, label: Label,
                     issues: list[Issue]) -> None:
    """Every pair of points must satisfy the separation spec (ratio ≥ 1)."""
    p = np.asarray(points_ned_m, float)
    m = len(p)
    if m < 2:
        return
    r = spec.ratio(p[:, None, :], p[None, :, :])
    i_idx, j_idx = np.nonzero(np.triu(r < 1.0 - _EPS, k=1))
    order = np.argsort(r[i_idx, j_idx], kind="stable")
    for i, j in zip(i_idx[order][:MAX_REPORTED], j_idx[order][:MAX_REPORTED], strict=True):
        d = p[j] - p[i]
        issues.append(Issue(path, (
            f"{label(i)} and {label(j)} are {np.hypot(d[0], d[1]):.3f} m apart horizontally "
            f"and {abs(d[2]):.3f} m vertically; the separation spec needs ≥ "
            f"{spec.horizontal_m:g} m horizontally or ≥ {spec.vertical_m:g} m vertically "
            f"(ratio {r[i, j]:.3f} < 1)")))
    _more(len(i_idx), path, "pairs violate the separation spec", issues)


def _more(total: int, path: str, what: str, issues: list[Issue]) -> None:
    if total > MAX_REPORTED:
        issues.append(Issue(path, f"... {total - MAX_REPORTED} more {what}"))


def check_clear(points_ned_m: np.ndarray, obstacles: Sequence[tuple[str, Shape]],
                radius_m: float, path: str, label: Label, issues: list[Issue]) -> None:
    """Every point must be at least ``radius_m`` from every static obstacle."""
    bad = []
    for opath, shape in obstacles:
        dist = shape.signed_distance(points_ned_m)
        bad += [(float(dist[i]), int(i), opath) for i in np.nonzero(dist < radius_m - _EPS)[0]]
    bad.sort()
    for dist, i, opath in bad[:MAX_REPORTED]:
        inside = "inside or touching" if dist <= 0 else f"{dist:.3f} m from"
        issues.append(Issue(path, f"{label(i)} is {inside} {opath} (needs ≥ the vehicle "
                                  f"radius {radius_m:g} m of clearance)"))
    _more(len(bad), path, "points too close to obstacles", issues)


def check_in_volume(points_ned_m: np.ndarray, bounds: Bounds, radius_m: float, airborne: bool,
                    path: str, label: Label, issues: list[Issue]) -> None:
    """Points inside the N/E bounds by ``radius_m`` and below the ceiling by ``radius_m``.

    Airborne points (slots, waypoints) must also be at least ``radius_m`` above the ground.
    """
    p = np.asarray(points_ned_m, float)
    lo, hi = bounds.min_ned_m, bounds.max_ned_m
    reasons: list[tuple[int, str]] = []
    for i, (n, e, d) in enumerate(p):
        if not (lo[0] + radius_m <= n <= hi[0] - radius_m and
                lo[1] + radius_m <= e <= hi[1] - radius_m):
            reasons.append((i, f"is outside world.north_m/east_m shrunk by the vehicle radius "
                               f"{radius_m:g} m"))
        elif d - radius_m < lo[2] - _EPS:
            reasons.append((i, f"is less than the vehicle radius {radius_m:g} m below the "
                               f"ceiling ({-lo[2]:g} m)"))
        elif airborne and d > -radius_m + _EPS:
            reasons.append((i, f"is less than the vehicle radius {radius_m:g} m above ground"))
        elif not airborne and d > _EPS:
            reasons.append((i, "is below the ground"))
    for i, why in reasons[:MAX_REPORTED]:
        issues.append(Issue(path, f"{label(i)} {why}"))
    _more(len(reasons), path, "points outside the flight volume", issues)


def check_obstacles_in_bounds(obstacles: Sequence[tuple[str, Shape]], bounds: Bounds,
                              issues: list[Issue]) -> None:
    """Each obstacle's footprint inside the N/E bounds, and some part of it below the ceiling.

    Obstacles may reach above the ceiling (trees the swarm must fly through, not over).
    """
    lo, hi = bounds.min_ned_m, bounds.max_ned_m
    for path, shape in obstacles:
        a, b = shape.aabb()
        if np.any(a[:2] < lo[:2] - _EPS) or np.any(b[:2] > hi[:2] + _EPS):
            issues.append(Issue(path, f"footprint N {a[0]:g}..{b[0]:g}, E {a[1]:g}..{b[1]:g} "
                                      f"is not inside world.north_m {lo[0]:g}..{hi[0]:g}, "
                                      f"world.east_m {lo[1]:g}..{hi[1]:g}"))
        elif b[2] <= lo[2] or a[2] >= hi[2]:
            issues.append(Issue(path, f"lies wholly above the ceiling or below the ground "
                                      f"(heights {-b[2]:g}..{-a[2]:g} m)"))


def check_moving(moving: Sequence[MovingObstacle], bounds: Bounds, issues: list[Issue]) -> None:
    """Moving-obstacle waypoints inside the bounds (N/E, and 0 ≤ height ≤ ceiling)."""
    for k, m in enumerate(moving):
        path = join(join("moving_obstacles", k), "waypoints_neh_m")
        w = m.waypoints_ned_m
        if m.mode is PathMode.LOOP and len(w) > 2:
            w = w[:-1]  # MovingObstacle closes a loop by repeating the first waypoint
        outside = np.nonzero(~bounds.contains(w))[0]
        for i in outside[:MAX_REPORTED]:
            issues.append(Issue(join(path, int(i)), "outside the world bounds",
                                [float(w[i, 0]), float(w[i, 1]), float(-w[i, 2] + 0.0)]))
        _more(len(outside), path, "waypoints outside the bounds", issues)


def check_vertical_climb(starts_ned_m: np.ndarray, height_m: float,
                         obstacles: Sequence[tuple[str, Shape]], radius_m: float, path: str,
                         issues: list[Issue], step_m: float = 0.02) -> None:
    """The vertical climb from each spawn point to ``height_m`` keeps ``radius_m`` clearance.

    Each climb is sampled every ≤ ``step_m``; since a signed distance is 1-Lipschitz, the
    minimum over the samples minus half the spacing is a lower bound on the true minimum
    (as ``segment_min_distance``, batched over all vehicles per obstacle).
    """
    starts = np.asarray(starts_ned_m, float)
    length = np.abs(starts[:, 2] + height_m)  # climb lengths (m)
    n = max(2, int(np.ceil(length.max() / step_m)) + 1)
    u = np.linspace(0.0, 1.0, n)
    pts = np.repeat(starts[:, None, :], n, axis=1)
    pts[:, :, 2] = starts[:, None, 2] + u[None, :] * (-height_m - starts[:, None, 2])
    half_spacing = 0.5 * length / (n - 1)
    label = ned_label(starts, "vehicle")
    blocked: dict[int, str] = {}
    for opath, shape in obstacles:
        d = shape.signed_distance(pts.reshape(-1, 3)).reshape(len(starts), n).min(axis=1)
        for k in np.nonzero(d - half_spacing < radius_m)[0]:
            blocked.setdefault(int(k), opath)
    for k, opath in sorted(blocked.items())[:MAX_REPORTED]:
        issues.append(Issue(path, f"{label(k)} climbing to {height_m:g} m passes within the "
                                  f"vehicle radius of {opath}"))
    _more(len(blocked), path, "climbs pass too close to obstacles", issues)


def check_mission(mission: MissionSpec, fleet: FleetSpec, formations: Sequence[FormationSpec],
                  waypoints: Sequence[WaypointSet], bounds: Bounds, issues: list[Issue]) -> None:
    """Phase order (on the ground → takeoff → … → land) and references to named targets."""
    known = {PhaseKind.FORMATION: {f.name for f in formations},
             PhaseKind.WAYPOINTS: {w.name for w in waypoints}}
    airborne = False
    for k, phase in enumerate(mission.phases):
        path = join("mission.phases", k)
        if phase.kind in known and phase.target not in known[phase.kind]:
            have = ", ".join(sorted(known[phase.kind])) or "none defined"
            issues.append(Issue(join(path, "name"), f"no {phase.kind.value} of this name "
                                                    f"(have: {have})", phase.target))
        if phase.kind is PhaseKind.TAKEOFF:
            if airborne:
                issues.append(Issue(join(path, "kind"), "the fleet is already airborne",
                                    "takeoff"))
            top = float(-bounds.min_ned_m[2])
            if phase.height_m is not None and phase.height_m >= top:
                issues.append(Issue(join(path, "height_m"), f"must be below the ceiling "
                                                            f"{top:g} m", phase.height_m))
            low = float(-fleet.spawn_ned_m[:, 2].min())
            if phase.height_m is not None and phase.height_m <= low:
                issues.append(Issue(join(path, "height_m"), f"must be above the highest spawn "
                                                            f"point ({low:g} m)", phase.height_m))
            airborne = True
        elif not airborne:
            issues.append(Issue(join(path, "kind"), "the fleet is on the ground here: add a "
                                                    "takeoff phase before", phase.kind.value))
        elif phase.kind is PhaseKind.LAND:
            airborne = False
