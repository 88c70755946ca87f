"""The scenario format v1 as a declarative schema (see docs/scenarios.md).

Conventions in the file: ``*_neh_m`` arrays are ``[north, east, height above ground]`` in
metres; ``*_ne_m`` are ``[north, east]``. The loader converts heights to NED down (−height).
"""

from __future__ import annotations

from gcs.config.schema import Field, ListOf, Num, Str, Table, Tagged, Vec

FORMAT_VERSION = 1
AXES = ("+N", "-N", "+E", "-E")
AUTOPILOTS = ("px4", "ardupilot", "auto")
LINK_SCHEMES = ("per_vehicle", "shared", "explicit")
PLANNERS = ("astar", "astar_smooth", "rrt_star", "m_rrt_star")
MULTI_PLANNERS = ("sipp", "prioritized_astar")
ASSIGNMENTS = ("hungarian", "fixed")
PATH_MODES = ("loop", "pingpong", "stop")
SPOT_MODES = ("spawn", "below", "grid", "list")

_pos = Num(ge=0)
_height = Num(ge=0)
_NEH = Vec(3)
_NE = Vec(2)
_name = Str()

SCENARIO = Table({
    "name": Field(_name, "scenario name (used in logs and output folders)", required=True),
    "version": Field(Num(integer=True, ge=1, le=1), "format version; must be 1", required=True),
    "description": Field(Str(nonempty=False), "free text", default=""),
}, doc="identity of the scenario")

_GRID = {
    "rows": Field(Num(integer=True, ge=1), "grid rows (along north)"),
    "cols": Field(Num(integer=True, ge=1), "grid columns (along east)"),
    "spacing_m": Field(Num(gt=0), "spacing of rows and columns", unit="m"),
    "spacing_n_m": Field(Num(gt=0), "row spacing (overrides spacing_m)", unit="m"),
    "spacing_e_m": Field(Num(gt=0), "column spacing (overrides spacing_m)", unit="m"),
    "origin_ne_m": Field(_NE, "[north, east] of the first cell (row 0, col 0)", unit="m"),
}

SPAWN = Table({
    "layout": Field(Str(choices=("grid", "list")), "grid or explicit list", default="grid"),
    **_GRID,
    "height_m": Field(_height, "spawn height above ground (grid; default 0)", unit="m"),
    "points_neh_m": Field(ListOf(_NEH, min_len=1),
                          "explicit spawn points [north, east, height], one per vehicle",
                          unit="m"),
}, doc="where vehicles start; vehicle k is grid cell k in row-major order")

LINK = Table({
    "scheme": Field(Str(choices=LINK_SCHEMES),
                    "per_vehicle: instance i on udpin:127.0.0.1:(14540+i if i ≤ 9 else 20000+i); "
                    "shared: every vehicle on shared_url; explicit: urls", default="per_vehicle"),
    "host": Field(Str(), "listen address of per-vehicle links (default 127.0.0.1)"),
    "first_instance": Field(Num(integer=True, ge=0, le=9999),
                            "sim instance number of vehicle 0", default=0),
    "shared_url": Field(Str(), "pymavlink URL of the shared link (default "
                        "udpin:0.0.0.0:14550)"),
    "urls": Field(ListOf(Str(), min_len=1), "pymavlink URL per vehicle (explicit scheme)"),
    "gcs_sysid": Field(Num(integer=True, ge=1, le=255), "ground-station sysid", default=255),
}, doc="how the ground station reaches the vehicles")

FLEET = Table({
    "count": Field(Num(integer=True, ge=1, le=1000), "number of vehicles", required=True),
    "autopilot": Field(Str(choices=AUTOPILOTS), "autopilot profile (auto = from HEARTBEAT)",
                       default="auto"),
    "sysids": Field(ListOf(Num(integer=True, ge=1, le=254), min_len=1),
                    "MAVLink sysid per vehicle (default: instance + 1)"),
    "spawn": Field(SPAWN, "spawn layout", required=True),
    "link": Field(LINK, "connections"),
}, doc="the vehicles")

WORLD = Table({
    "north_m": Field(Vec(2), "[min, max] north extent of the flight volume", required=True,
                     unit="m"),
    "east_m": Field(Vec(2), "[min, max] east extent of the flight volume", required=True,
                    unit="m"),
    "ceiling_m": Field(Num(gt=0), "ceiling height above ground", required=True, unit="m"),
    "ground": Field(Str(choices=("flat",)), "ground model: the plane height 0 (NED z = 0)",
                    default="flat"),
}, doc="flight volume")

BOX = Table({
    "name": Field(Str(), "label", default=""),
    "north_m": Field(Vec(2), "[min, max] north", required=True, unit="m"),
    "east_m": Field(Vec(2), "[min, max] east", required=True, unit="m"),
    "height_m": Field(Vec(2, _height), "[bottom, top] height above ground", required=True,
                      unit="m"),
}, doc="axis-aligned box")

CYLINDER = Table({
    "name": Field(Str(), "label", default=""),
    "centre_ne_m": Field(_NE, "[north, east] of the axis", required=True, unit="m"),
    "radius_m": Field(Num(gt=0), "radius", required=True, unit="m"),
    "height_m": Field(Num(gt=0), "top height above ground", required=True, unit="m"),
    "base_m": Field(_height, "bottom height above ground", default=0.0, unit="m"),
}, doc="vertical cylinder (a tree, a pole)")

SPHERE = Table({
    "name": Field(Str(), "label", default=""),
    "centre_neh_m": Field(_NEH, "[north, east, height] of the centre", required=True, unit="m"),
    "radius_m": Field(Num(gt=0), "radius", required=True, unit="m"),
}, doc="sphere")

OBSTACLES = Table({
    "boxes": Field(ListOf(BOX), "static boxes", default=[]),
    "cylinders": Field(ListOf(CYLINDER), "static vertical cylinders", default=[]),
    "spheres": Field(ListOf(SPHERE), "static spheres", default=[]),
}, doc="static obstacles")

MOVING = Table({
    "name": Field(_name, "unique name", required=True),
    "shape": Field(Str(choices=("sphere", "cylinder")), "solid", required=True),
    "radius_m": Field(Num(gt=0), "radius", required=True, unit="m"),
    "height_m": Field(Num(gt=0), "cylinder only: its height", unit="m"),
    "waypoints_neh_m": Field(ListOf(_NEH, min_len=1),
                             "path: sphere centres or cylinder base centres [north, east, height]",
                             required=True, unit="m"),
    "speed_m_s": Field(Num(ge=0), "constant speed along the path", required=True, unit="m/s"),
    "mode": Field(Str(choices=PATH_MODES), "what happens at the end of the path",
                  default="pingpong"),
    "start_time_s": Field(Num(ge=0), "mission time at which it starts moving", default=0.0,
                          unit="s"),
}, doc="obstacle moving on a scripted path")

SEPARATION = Table({
    "vehicle_radius_m": Field(Num(gt=0), "vehicle radius", default=0.25, unit="m"),
    "horizontal_m": Field(Num(gt=0), "minimum horizontal distance between vehicles",
                          default=0.8, unit="m"),
    "vertical_m": Field(Num(gt=0),
                        "minimum vertical distance when horizontally closer (downwash)",
                        default=1.5, unit="m"),
}, doc="the one separation rule used by the loader, planners, MPC and verifier (its geometry: "
       "gcs/model/separation.py); these defaults apply where the TOML omits a field and are "
       "the only default spec in the code (gcs.config.loader.default_separation)")

PLANNING = Table({
    "voxel_m": Field(Num(gt=0, le=0.5), "occupancy voxel edge", default=0.25, unit="m"),
    "margin_m": Field(Num(ge=0), "clearance beyond the vehicle radius", default=0.15, unit="m"),
    "vmax_m_s": Field(Num(gt=0), "speed limit of reference trajectories", default=2.0,
                      unit="m/s"),
    "amax_m_s2": Field(Num(gt=0), "acceleration limit of reference trajectories",
                       default=2.0, unit="m/s²"),
    "planner": Field(Str(choices=PLANNERS), "single-vehicle global planner", default="astar"),
    "multi": Field(Str(choices=MULTI_PLANNERS), "multi-vehicle planner", default="sipp"),
    "assignment": Field(Str(choices=ASSIGNMENTS),
                        "slot assignment: hungarian (min total squared distance) or fixed "
                        "(vehicle k → slot k)", default="hungarian"),
    "seed": Field(Num(integer=True, ge=0), "RNG seed for sampling planners", default=0),
    "time_budget_s": Field(Num(gt=0), "planning time budget", default=30.0, unit="s"),
}, doc="global planning parameters")

FORMATION = Table({
    "name": Field(_name, "unique name (mission phases refer to it)", required=True),
    "pattern": Field(Str(), "CSV file (x_m,z_m), relative to the scenario file", required=True),
    "x_axis": Field(Str(choices=AXES), "NED axis the pattern's x_m runs along", required=True),
    "origin_neh_m": Field(_NEH,
                          "[north, east, height offset] where the pattern's (x=0, z=0) goes",
                          required=True, unit="m"),
}, doc="a pattern placed in a vertical plane")

WAYPOINTS = Table({
    "name": Field(_name, "unique name (mission phases refer to it)", required=True),
    "positions_neh_m": Field(ListOf(_NEH, min_len=1),
                             "one target per vehicle: vehicle k flies to row k", required=True,
                             unit="m"),
}, doc="a set of fixed per-vehicle targets")

_hold = Field(Num(ge=0), "time to hold once reached", default=0.0, unit="s")
_SPOTS = {
    "spots": Field(Str(choices=SPOT_MODES),
                   "landing spots: spawn points, straight below, a grid or a list",
                   default="spawn"),
    **_GRID,
    "points_ne_m": Field(ListOf(_NE, min_len=1), "explicit landing spots [north, east]",
                         unit="m"),
}
PHASE = Tagged("kind", {
    "takeoff": Table({
        "height_m": Field(Num(gt=0), "climb to this height above ground", required=True,
                          unit="m"),
        "hold_s": _hold,
    }, doc="arm and climb vertically above the spawn points"),
    "formation": Table({"name": Field(_name, "formation to fly to", required=True),
                        "hold_s": _hold}, doc="fly to a formation's slots"),
    "waypoints": Table({"name": Field(_name, "waypoint set to fly to", required=True),
                        "hold_s": _hold}, doc="fly to a waypoint set"),
    "hold": Table({"hold_s": Field(Num(gt=0), "how long", required=True, unit="s")},
                  doc="hold position"),
    "land": Table(_SPOTS, doc="land on distinct spots and disarm"),
})

ON_VEHICLE_LOST = ("continue", "land_all")

MISSION = Table({
    "phases": Field(ListOf(PHASE, min_len=1), "ordered phases", required=True),
    "on_vehicle_lost": Field(Str(choices=ON_VEHICLE_LOST),
                             "a vehicle silent past the liveness timeout: continue (the others "
                             "fly on around its last position) or land_all", default="continue"),
}, doc="what the fleet does, in order")

CLOCK = Table({
    "speedup": Field(Num(gt=0, le=100), "simulated seconds per wall-clock second",
                     default=1.0),
}, doc="shared clock")

ROOT = Table({
    "scenario": Field(SCENARIO, "identity", required=True),
    "clock": Field(CLOCK, "shared clock"),
    "fleet": Field(FLEET, "vehicles", required=True),
    "world": Field(WORLD, "flight volume", required=True),
    "obstacles": Field(OBSTACLES, "static obstacles"),
    "moving_obstacles": Field(ListOf(MOVING), "moving obstacles", default=[]),
    "separation": Field(SEPARATION, "separation spec"),
    "planning": Field(PLANNING, "planning parameters"),
    "formations": Field(ListOf(FORMATION), "formations", default=[]),
    "waypoints": Field(ListOf(WAYPOINTS), "waypoint sets", default=[]),
    "mission": Field(MISSION, "mission", required=True),
})
