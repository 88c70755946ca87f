"""`gcs check SCENARIO...`: load and validate scenario files, print a short summary of each.

Exit 0 when every file is valid; a bad file raises ScenarioError, which the CLI prints as one
line (file, field, value) with exit status 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from gcs.config.loader import load_scenario
from gcs.config.types import Scenario


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenarios", type=Path, nargs="+", help="scenario TOML file(s)")


def summary(s: Scenario) -> list[str]:
    """Human-readable lines describing a loaded scenario (NED metres, heights noted)."""
    sep = s.separation
    f = s.fleet
    lines = [
        f"{s.path}: scenario {s.name!r} v{s.version}: {f.count} vehicles "
        f"({f.autopilot.value}, {f.scheme.value}: {f.urls[0]}"
        f"{' …' if f.count > 1 and f.urls[-1] != f.urls[0] else ''}; sysids "
        f"{f.sysids[0]}–{f.sysids[-1]})",
        f"  world: N {s.world.bounds.min_ned_m[0]:g}..{s.world.bounds.max_ned_m[0]:g} m, "
        f"E {s.world.bounds.min_ned_m[1]:g}..{s.world.bounds.max_ned_m[1]:g} m, "
        f"ceiling {-s.ceiling_ned_m:g} m; {len(s.world.obstacles)} static obstacles, "
        f"{len(s.world.moving)} moving",
        f"  separation: radius {sep.vehicle_radius_m:g} m, horizontal {sep.horizontal_m:g} m, "
        f"vertical {sep.vertical_m:g} m; spawn min ratio "
        f"{sep.pairwise_min_ratio(f.spawn_ned_m)[0]:.3f}",
    ]
    for form in s.formations:
        ratio = sep.pairwise_min_ratio(form.slots_ned_m)[0]
        lines.append(f"  formation {form.name!r}: {len(form.slots_ned_m)} slots, x along "
                     f"{form.x_axis}, min separation ratio {ratio:.3f}")
    phases = ", ".join(p.kind.value + (f" {p.target!r}" if p.target else "")
                       for p in s.mission.phases)
    lines.append(f"  mission: {phases}")
    return lines


def run(args: argparse.Namespace) -> int:
    for path in args.scenarios:
        print("\n".join(summary(load_scenario(path))))
    return 0
