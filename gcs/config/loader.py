"""``load_scenario(path)``: read a TOML scenario, validate it, convert it to NED, check it.

Three stages, each reporting every problem it finds before giving up:
1. syntax and schema (types, ranges, required fields, unknown keys);
2. building (fields that depend on each other; pattern files; heights → NED);
3. semantic checks (separation of every pattern, spawn layout, waypoint set and landing
   layout; counts; obstacles in bounds; points clear of obstacles and below the ceiling).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import NamedTuple

import numpy as np

from gcs.config import build, checks
from gcs.config.errors import ScenarioError
from gcs.config.schema import INVALID, Issue, join
from gcs.config.spec import ROOT, SEPARATION
from gcs.config.types import ClockSpec, PhaseKind, PlanningSpec, Scenario
from gcs.model.separation import SeparationSpec
from gcs.model.world import World


def _read(path: Path) -> dict:
    try:
        data = path.read_bytes()
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise ScenarioError(path, [Issue("", f"cannot read the file: {reason}")]) from None
    try:
        return tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ScenarioError(path, [Issue("", f"not UTF-8 text: {exc.reason}")]) from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, [Issue("", f"TOML syntax error: {exc}")]) from None


def default_separation() -> SeparationSpec:
    """The separation spec of a scenario whose TOML omits ``[separation]``: the schema's
    defaults (``gcs/config/spec.py``: radius 0.25 m, horizontal 0.8 m, vertical 1.5 m; see
    docs/scenarios.md). The only default spec in the code: planners and runtime take one."""
    return SeparationSpec(**SEPARATION.check({}, "separation", []))


def _separation(d: dict, issues: list[Issue]) -> SeparationSpec | None:
    try:
        return SeparationSpec(**d)
    except ValueError as exc:
        issues.append(Issue("separation.horizontal_m", str(exc), d["horizontal_m"]))
        return None


def _unique_names(items: list[dict], section: str, issues: list[Issue]) -> None:
    seen: set[str] = set()
    for k, item in enumerate(items):
        if item["name"] in seen:
            issues.append(Issue(join(join(section, k), "name"), f"duplicate {section} name",
                                item["name"]))
        seen.add(item["name"])


def load_scenario(path: str | Path) -> Scenario:
    """Load and check a scenario file. Raises :class:`ScenarioError` listing every problem."""
    path = Path(path)
    doc = ROOT.check(_read(path), "", issues := [])
    if doc is INVALID or issues:
        raise ScenarioError(path, issues)

    fleet = build.build_fleet(doc["fleet"], issues)
    bounds = build.build_bounds(doc["world"], issues)
    obstacles = build.build_obstacles(doc["obstacles"], issues)
    moving = build.build_moving(doc["moving_obstacles"], issues)
    sep = _separation(doc["separation"], issues)
    formations = build.build_formations(doc["formations"], path.parent, issues)
    _unique_names(doc["formations"], "formations", issues)
    _unique_names(doc["waypoints"], "waypoints", issues)
    if fleet is None or bounds is None or sep is None:
        raise ScenarioError(path, issues)
    waypoints = build.build_waypoints(doc["waypoints"], fleet.count, issues)
    mission = build.build_mission(doc["mission"], fleet, issues)
    if issues:
        raise ScenarioError(path, issues)

    _check(fleet, bounds, obstacles, moving, sep, formations, waypoints, mission, issues)
    if issues:
        raise ScenarioError(path, issues)
    world = World(bounds, tuple(shape for _, shape in obstacles), tuple(moving))
    return Scenario(
        name=doc["scenario"]["name"], version=doc["scenario"]["version"], path=path.resolve(),
        description=doc["scenario"]["description"], fleet=fleet, world=world, separation=sep,
        planning=PlanningSpec(**doc["planning"]), formations=tuple(formations),
        waypoints=tuple(waypoints), mission=mission, clock=ClockSpec(**doc["clock"]))


class _PointSet(NamedTuple):
    """Points that vehicles occupy, checked for separation, volume and clearance."""

    path: str  # where problems are reported
    points_ned_m: np.ndarray
    noun: str  # "slot 3 (N …)" in messages
    airborne: bool  # must be above the ground by the vehicle radius
    separation_path: str  # formations report pairs at their pattern file, with pattern labels
    separation_label: checks.Label


def _pattern_label(xz: np.ndarray) -> checks.Label:
    return lambda i: f"point {i} (x_m {xz[i, 0]:g}, z_m {xz[i, 1]:g})"


def _point_sets(fleet, formations, waypoints, mission) -> list[_PointSet]:
    def plain(path: str, pts: np.ndarray, noun: str, airborne: bool) -> _PointSet:
        return _PointSet(path, pts, noun, airborne, path, checks.ned_label(pts, noun))

    sets = [plain("fleet.spawn", fleet.spawn_ned_m, "spawn point", False)]
    for k, f in enumerate(formations):
        sets.append(_PointSet(join("formations", k), f.slots_ned_m, "slot", True,
                              join(join("formations", k), "pattern"),
                              _pattern_label(f.pattern_xz_m)))
    for k, w in enumerate(waypoints):
        sets.append(plain(join(join("waypoints", k), "positions_neh_m"), w.positions_ned_m,
                          "vehicle", True))
    for k, phase in enumerate(mission.phases):
        if phase.kind is PhaseKind.LAND and phase.targets_ned_m is not None:
            sets.append(plain(join("mission.phases", k), phase.targets_ned_m, "landing spot",
                              False))
    return sets


def _check(fleet, bounds, obstacles, moving, sep, formations, waypoints, mission,
           issues: list[Issue]) -> None:
    """Stage 3: the geometric and mission checks (see the module docstring)."""
    r = sep.vehicle_radius_m
    checks.check_obstacles_in_bounds(obstacles, bounds, issues)
    checks.check_moving(moving, bounds, issues)
    for k, f in enumerate(formations):
        if len(f.slots_ned_m) != fleet.count:
            issues.append(Issue(join(join("formations", k), "pattern"),
                                f"has {len(f.slots_ned_m)} points but fleet.count is "
                                f"{fleet.count}", str(f.pattern_path)))
    for k, phase in enumerate(mission.phases):
        if phase.kind is PhaseKind.TAKEOFF:
            checks.check_vertical_climb(fleet.spawn_ned_m, phase.height_m, obstacles, r,
                                        join(join("mission.phases", k), "height_m"), issues)
    for ps in _point_sets(fleet, formations, waypoints, mission):
        label = checks.ned_label(ps.points_ned_m, ps.noun)
        checks.check_separation(ps.points_ned_m, sep, ps.separation_path, ps.separation_label,
                                issues)
        checks.check_in_volume(ps.points_ned_m, bounds, r, ps.airborne, ps.path, label, issues)
        checks.check_clear(ps.points_ned_m, obstacles, r, ps.path, label, issues)
    checks.check_mission(mission, fleet, formations, waypoints, bounds, issues)
