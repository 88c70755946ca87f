"""Figures of a whole multi-vehicle mission, like the seed paper's Fig 8 (matplotlib, Agg).

A 3D view (east, north, height) and a top view (east right, north up) of every vehicle's
trajectory, with the static obstacles and the moving obstacles' scripted paths.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from gcs.global_planning.plot import OBSTACLE_COLOUR, draw_obstacles_top
from gcs.model.geometry import Cylinder, Sphere
from gcs.model.trajectory import Trajectory
from gcs.model.world import World

MOVING_COLOUR = "#b22222"


def _sampled(trajs: Sequence[Trajectory], dt_s: float) -> list[np.ndarray]:
    return [t.positions_at(np.arange(t.t_start_s, t.t_end_s + dt_s, dt_s)) for t in trajs]


def plot_mission(out_png: Path, world: World, trajs: Sequence[Trajectory],
                 marks_ned_m: Sequence[np.ndarray] = (), title: str = "",
                 dt_s: float = 0.2) -> Path:
    """Write a PNG with a 3D view and a top view of ``trajs``; ``marks_ned_m`` are (M, 3)
    point sets drawn as markers (e.g. formation slots)."""
    paths = _sampled(trajs, dt_s)
    cmap = plt.get_cmap("viridis")
    fig = plt.figure(figsize=(14, 6.5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    for shape in world.obstacles:
        if isinstance(shape, Cylinder):
            e, n = shape.centre_ne_m[1], shape.centre_ne_m[0]
            ax3.plot([e, e], [n, n], [-shape.z_bottom_ned_m, -shape.z_top_ned_m],
                     color=OBSTACLE_COLOUR, lw=2.5, alpha=0.6)
        elif isinstance(shape, Sphere):
            c = shape.centre_ned_m
            ax3.scatter([c[1]], [c[0]], [-c[2]], color=OBSTACLE_COLOUR, s=60)
    draw_obstacles_top(ax2, world)
    for ob in world.moving:
        w = ob.waypoints_ned_m
        ax3.plot(w[:, 1], w[:, 0], -w[:, 2], "--", color=MOVING_COLOUR, lw=1)
        ax2.plot(w[:, 1], w[:, 0], "--", color=MOVING_COLOUR, lw=1, label=f"moving: {ob.name}")
    for k, p in enumerate(paths):
        colour = cmap(k / max(len(paths) - 1, 1))
        ax3.plot(p[:, 1], p[:, 0], -p[:, 2], color=colour, lw=0.9)
        ax2.plot(p[:, 1], p[:, 0], color=colour, lw=0.7)
    for m in marks_ned_m:
        m = np.asarray(m, float)
        ax3.scatter(m[:, 1], m[:, 0], -m[:, 2], color="k", s=6)
        ax2.scatter(m[:, 1], m[:, 0], color="k", s=6)
    lo, hi = world.bounds.min_ned_m, world.bounds.max_ned_m
    ax3.set_xlim(lo[1], hi[1])
    ax3.set_ylim(lo[0], hi[0])
    ax3.set_zlim(-hi[2], -lo[2])
    ax3.set_xlabel("east (m)")
    ax3.set_ylabel("north (m)")
    ax3.set_zlabel("height (m)")
    ax2.set_xlim(lo[1], hi[1])
    ax2.set_ylim(lo[0], hi[0])
    ax2.set_aspect("equal")
    ax2.set_xlabel("east (m)")
    ax2.set_ylabel("north (m)")
    ax2.set_title("top view")
    if world.moving:
        ax2.legend(loc="upper right", fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png
