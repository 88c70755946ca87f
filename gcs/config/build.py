"""Schema-checked dictionaries → frozen scenario types (heights converted to NED here).

Every builder appends :class:`Issue` s for problems the schema cannot express (fields that
depend on each other) and returns None for a part it could not build.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from gcs.config.connections import per_vehicle_url, url_problem
from gcs.config.placement import (
    AXIS_NED,
    PatternError,
    grid_ne,
    height_to_down,
    neh_to_ned,
    place_pattern,
    read_pattern,
)
from gcs.config.schema import Issue, join
from gcs.config.types import (
    Autopilot,
    FleetSpec,
    FormationSpec,
    LinkScheme,
    MissionSpec,
    OnVehicleLost,
    Phase,
    PhaseKind,
    WaypointSet,
    frozen_array,
)
from gcs.model.geometry import Box, Cylinder, Sphere
from gcs.model.world import Bounds, MovingObstacle, PathMode

DEFAULT_HOST = "127.0.0.1"
DEFAULT_SHARED_URL = "udpin:0.0.0.0:14550"
GRID_KEYS = ("rows", "cols", "spacing_m", "spacing_n_m", "spacing_e_m", "origin_ne_m")


def _only_with(table: dict[str, Any], keys: tuple[str, ...], path: str, when: str,
               issues: list[Issue]) -> None:
    """Report fields that are set although they apply only ``when``."""
    for key in keys:
        if table.get(key) is not None:
            issues.append(Issue(join(path, key), f"only allowed {when}", table[key]))


def _grid(table: dict[str, Any], count: int, path: str, issues: list[Issue]) -> np.ndarray | None:
    """(count, 2) [north, east] cells of a grid table, or None with issues recorded."""
    missing = [k for k in ("rows", "cols") if table.get(k) is None]
    for key in missing:
        issues.append(Issue(join(path, key), "required for a grid"))
    spacing_n = table.get("spacing_n_m") or table.get("spacing_m")
    spacing_e = table.get("spacing_e_m") or table.get("spacing_m")
    if spacing_n is None or spacing_e is None:
        issues.append(Issue(join(path, "spacing_m"),
                            "required for a grid (or both spacing_n_m and spacing_e_m)"))
        return None
    if missing:
        return None
    rows, cols = table["rows"], table["cols"]
    if rows * cols < count:
        issues.append(Issue(join(path, "rows"), f"a {rows} × {cols} grid has {rows * cols} "
                            f"cells, fewer than the fleet's {count} vehicles", rows))
        return None
    origin = table.get("origin_ne_m") or [0.0, 0.0]
    return grid_ne(rows, cols, spacing_n, spacing_e, np.array(origin), count)


def _per_vehicle_list(value: list | None, count: int, path: str, what: str,
                      issues: list[Issue]) -> bool:
    """True when ``value`` is given and has one entry per vehicle (issue otherwise)."""
    if value is None:
        return False
    if len(value) != count:
        issues.append(Issue(path, f"needs one {what} per vehicle ({count}), got {len(value)}",
                            value))
        return False
    return True


def _spawn(spawn: dict[str, Any], count: int, issues: list[Issue]) -> np.ndarray | None:
    """(count, 3) NED spawn points of ``[fleet.spawn]``."""
    if spawn["layout"] == "grid":
        _only_with(spawn, ("points_neh_m",), "fleet.spawn", 'with layout = "list"', issues)
        ne = _grid(spawn, count, "fleet.spawn", issues)
        if ne is None:
            return None
        down = height_to_down(spawn.get("height_m") or 0.0)
        return np.column_stack([ne, np.full(count, down)])
    _only_with(spawn, (*GRID_KEYS, "height_m"), "fleet.spawn", 'with layout = "grid"', issues)
    pts = spawn.get("points_neh_m")
    if pts is None:
        issues.append(Issue("fleet.spawn.points_neh_m", 'required with layout = "list"'))
    elif _per_vehicle_list(pts, count, "fleet.spawn.points_neh_m", "point", issues):
        return neh_to_ned(pts)
    return None


def _urls(link: dict[str, Any], instances: tuple[int, ...], issues: list[Issue]) -> tuple[str, ...]:
    """Per-vehicle pymavlink URLs of ``[fleet.link]``."""
    scheme = LinkScheme(link["scheme"])
    for key, allowed in (("host", LinkScheme.PER_VEHICLE), ("shared_url", LinkScheme.SHARED),
                         ("urls", LinkScheme.EXPLICIT)):
        if scheme is not allowed:
            _only_with(link, (key,), "fleet.link", f'with scheme = "{allowed.value}"', issues)
    if scheme is LinkScheme.PER_VEHICLE:
        host = link.get("host") or DEFAULT_HOST
        problem = url_problem(per_vehicle_url(instances[-1], host))
        if problem:
            issues.append(Issue("fleet.link.host", problem, host))
        return tuple(per_vehicle_url(i, host) for i in instances)
    if scheme is LinkScheme.SHARED:
        url = link.get("shared_url") or DEFAULT_SHARED_URL
        problem = url_problem(url)
        if problem:
            issues.append(Issue("fleet.link.shared_url", problem, url))
        return (url,) * len(instances)
    urls = link.get("urls")
    if urls is None:
        issues.append(Issue("fleet.link.urls", 'required with scheme = "explicit"'))
        return ()
    if not _per_vehicle_list(urls, len(instances), "fleet.link.urls", "URL", issues):
        return ()
    for k, url in enumerate(urls):
        problem = url_problem(url)
        if problem:
            issues.append(Issue(join("fleet.link.urls", k), problem, url))
    dup = [u for u in urls if urls.count(u) > 1]
    if dup:
        issues.append(Issue("fleet.link.urls", "duplicate URL (one link per vehicle; use "
                            'scheme = "shared" for one port carrying many vehicles)', dup[0]))
    return tuple(urls)


def _sysids(d: dict[str, Any], instances: tuple[int, ...], issues: list[Issue]) -> tuple[int, ...]:
    """Per-vehicle sysids: ``fleet.sysids`` or instance + 1; unique, 1..254, ≠ the GCS's."""
    given = _per_vehicle_list(d.get("sysids"), len(instances), "fleet.sysids", "sysid", issues)
    sysids = tuple(d["sysids"]) if given else tuple(i + 1 for i in instances)
    gcs = d["link"]["gcs_sysid"]
    seen: dict[int, int] = {}
    for k, s in enumerate(sysids):
        path = join("fleet.sysids", k) if given else "fleet.link.first_instance"
        if s in seen:
            issues.append(Issue(path, f"sysid {s} of vehicle {k} repeats vehicle {seen[s]}'s", s))
        elif not 1 <= s <= 254:
            issues.append(Issue(path, f"vehicle {k} gets sysid {s}, outside 1..254", s))
        elif s == gcs:
            issues.append(Issue(path, f"sysid {s} of vehicle {k} is the ground station's "
                                "(fleet.link.gcs_sysid)", s))
        seen.setdefault(s, k)
    return sysids


def build_fleet(d: dict[str, Any], issues: list[Issue]) -> FleetSpec | None:
    """The ``[fleet]`` table → :class:`FleetSpec` (None, with issues, if it has problems)."""
    n_before = len(issues)
    count, link = d["count"], d["link"]
    spawn_ned = _spawn(d["spawn"], count, issues)
    instances = tuple(link["first_instance"] + k for k in range(count))
    urls = _urls(link, instances, issues)
    sysids = _sysids(d, instances, issues)
    if len(issues) > n_before or spawn_ned is None:
        return None
    return FleetSpec(count=count, spawn_ned_m=frozen_array(spawn_ned, (3,)), urls=urls,
                     sysids=sysids, instances=instances, autopilot=Autopilot(d["autopilot"]),
                     scheme=LinkScheme(link["scheme"]), gcs_sysid=link["gcs_sysid"])


def build_bounds(d: dict[str, Any], issues: list[Issue]) -> Bounds | None:
    """``[world]`` → :class:`Bounds` (min z = −ceiling, max z = 0, the ground)."""
    ok = True
    for key in ("north_m", "east_m"):
        lo, hi = d[key]
        if not hi > lo:
            issues.append(Issue(join("world", key), "max must exceed min", d[key]))
            ok = False
    if not ok:
        return None
    return Bounds([d["north_m"][0], d["east_m"][0], height_to_down(d["ceiling_m"])],
                  [d["north_m"][1], d["east_m"][1], 0.0])


def build_obstacles(d: dict[str, Any], issues: list[Issue]) -> list[tuple[str, Any]]:
    """``[obstacles]`` → [(path, Box | Cylinder | Sphere)]."""
    out: list[tuple[str, Any]] = []
    for k, b in enumerate(d["boxes"]):
        path = join("obstacles.boxes", k)
        bad = False
        for key in ("north_m", "east_m", "height_m"):
            if not b[key][1] > b[key][0]:
                issues.append(Issue(join(path, key), "second value must exceed the first",
                                    b[key]))
                bad = True
        if not bad:
            lo = [b["north_m"][0], b["east_m"][0], height_to_down(b["height_m"][1])]
            hi = [b["north_m"][1], b["east_m"][1], height_to_down(b["height_m"][0])]
            out.append((path, Box(lo, hi)))
    for k, c in enumerate(d["cylinders"]):
        path = join("obstacles.cylinders", k)
        if not c["height_m"] > c["base_m"]:
            issues.append(Issue(join(path, "height_m"), f"top must be above base_m "
                                f"{c['base_m']:g}", c["height_m"]))
            continue
        out.append((path, Cylinder(c["centre_ne_m"], c["radius_m"],
                                   z_top_ned_m=height_to_down(c["height_m"]),
                                   z_bottom_ned_m=height_to_down(c["base_m"]))))
    for k, s in enumerate(d["spheres"]):
        out.append((join("obstacles.spheres", k), Sphere(neh_to_ned(s["centre_neh_m"]),
                                                          s["radius_m"])))
    return out


def build_moving(items: list[dict[str, Any]], issues: list[Issue]) -> list[MovingObstacle]:
    out = []
    names: set[str] = set()
    for k, m in enumerate(items):
        path = join("moving_obstacles", k)
        if m["name"] in names:
            issues.append(Issue(join(path, "name"), "duplicate moving obstacle name", m["name"]))
        names.add(m["name"])
        if m["shape"] == "cylinder" and m.get("height_m") is None:
            issues.append(Issue(join(path, "height_m"), 'required with shape = "cylinder"'))
            continue
        if m["shape"] == "sphere":
            _only_with(m, ("height_m",), path, 'with shape = "cylinder"', issues)
        out.append(MovingObstacle(name=m["name"], radius_m=m["radius_m"],
                                  waypoints_ned_m=neh_to_ned(m["waypoints_neh_m"]),
                                  speed_m_s=m["speed_m_s"], mode=PathMode(m["mode"]),
                                  height_m=m.get("height_m"), start_time_s=m["start_time_s"]))
    return out


def build_formations(items: list[dict[str, Any]], base_dir: Path,
                     issues: list[Issue]) -> list[FormationSpec]:
    out = []
    for k, f in enumerate(items):
        path = join("formations", k)
        pattern_path = (base_dir / f["pattern"]).resolve()
        try:
            xz = read_pattern(pattern_path)
        except PatternError as exc:
            issues.append(Issue(join(path, "pattern"), str(exc), f["pattern"]))
            continue
        origin = neh_to_ned(f["origin_neh_m"])
        out.append(FormationSpec(
            name=f["name"], pattern_path=pattern_path, pattern_xz_m=frozen_array(xz),
            x_axis=f["x_axis"], x_axis_ned=frozen_array(AXIS_NED[f["x_axis"]]),
            origin_ned_m=frozen_array(origin),
            slots_ned_m=frozen_array(place_pattern(xz, f["x_axis"], origin))))
    return out


def build_waypoints(items: list[dict[str, Any]], count: int,
                    issues: list[Issue]) -> list[WaypointSet]:
    out = []
    for k, w in enumerate(items):
        path = join(join("waypoints", k), "positions_neh_m")
        if _per_vehicle_list(w["positions_neh_m"], count, path, "position", issues):
            out.append(WaypointSet(w["name"], frozen_array(neh_to_ned(w["positions_neh_m"]))))
    return out


def _landing_spots(p: dict[str, Any], fleet: FleetSpec, path: str,
                   issues: list[Issue]) -> np.ndarray | None:
    spots = p["spots"]
    if spots != "grid":
        _only_with(p, GRID_KEYS, path, 'with spots = "grid"', issues)
    if spots != "list":
        _only_with(p, ("points_ne_m",), path, 'with spots = "list"', issues)
    ne = None
    if spots == "spawn":
        ne = fleet.spawn_ned_m[:, :2]
    elif spots == "grid":
        ne = _grid(p, fleet.count, path, issues)
    elif spots == "list":
        if p.get("points_ne_m") is None:
            issues.append(Issue(join(path, "points_ne_m"), 'required with spots = "list"'))
        elif _per_vehicle_list(p["points_ne_m"], fleet.count, join(path, "points_ne_m"),
                               "spot", issues):
            ne = np.asarray(p["points_ne_m"], float)
    return None if ne is None else frozen_array(np.column_stack([ne, np.zeros(len(ne))]))


def build_mission(d: dict[str, Any], fleet: FleetSpec, issues: list[Issue]) -> MissionSpec:
    phases = []
    for k, p in enumerate(d["phases"]):
        path = join("mission.phases", k)
        kind = PhaseKind(p["kind"])
        if kind is PhaseKind.TAKEOFF:
            spawn = fleet.spawn_ned_m
            targets = np.column_stack([spawn[:, :2],
                                       np.full(len(spawn), height_to_down(p["height_m"]))])
            phases.append(Phase(kind, p["hold_s"], height_m=p["height_m"],
                                targets_ned_m=frozen_array(targets)))
        elif kind in (PhaseKind.FORMATION, PhaseKind.WAYPOINTS):
            phases.append(Phase(kind, p["hold_s"], target=p["name"]))
        elif kind is PhaseKind.HOLD:
            phases.append(Phase(kind, p["hold_s"]))
        else:
            spots = _landing_spots(p, fleet, path, issues)
            phases.append(Phase(kind, 0.0, targets_ned_m=spots, spots=p["spots"]))
    return MissionSpec(tuple(phases), OnVehicleLost(d["on_vehicle_lost"]))
