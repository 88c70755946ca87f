"""Figures of single-vehicle global plans (matplotlib, Agg backend; files only, no windows).

``plot_plan`` draws the world's static obstacles, the start, the goal and one or more paths in
a 3D view and a top view (north up, east right), like the seed paper's Figs 2, 3 and 6. Axes
are metres; the 3D view shows height above ground (−down) so "up" is up on the page.
``plot_tradeoff`` draws the Fig 9-style planning-time vs path-length scatter.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle, Rectangle

from gcs.model.geometry import Box, Cylinder, Sphere
from gcs.model.world import World

OBSTACLE_COLOUR = "#6b8e23"
PATH_COLOURS = ("#d62728", "#1f77b4", "#ff7f0e", "#9467bd", "#2ca02c", "#8c564b")


def _draw_obstacles_3d(ax, world: World) -> None:
    for shape in world.obstacles:
        if isinstance(shape, Cylinder):
            th = np.linspace(0, 2 * np.pi, 24)
            h = np.array([-shape.z_bottom_ned_m, -shape.z_top_ned_m])
            tt, hh = np.meshgrid(th, h)
            ax.plot_surface(shape.centre_ne_m[1] + shape.radius_m * np.sin(tt),
                            shape.centre_ne_m[0] + shape.radius_m * np.cos(tt), hh,
                            color=OBSTACLE_COLOUR, alpha=0.45, linewidth=0)
        elif isinstance(shape, Sphere):
            u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 20), np.linspace(0, np.pi, 10))
            c, r = shape.centre_ned_m, shape.radius_m
            ax.plot_surface(c[1] + r * np.cos(u) * np.sin(v), c[0] + r * np.sin(u) * np.sin(v),
                            -c[2] + r * np.cos(v), color=OBSTACLE_COLOUR, alpha=0.45,
                            linewidth=0)
        elif isinstance(shape, Box):
            lo, hi = shape.min_ned_m, shape.max_ned_m
            for n0, e0, d0, n1, e1, d1 in _box_edges(lo, hi):
                ax.plot([e0, e1], [n0, n1], [-d0, -d1], color=OBSTACLE_COLOUR, lw=1)


def _box_edges(lo: np.ndarray, hi: np.ndarray) -> list[tuple[float, ...]]:
    corners = [(a, b, c) for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])]
    edges = []
    for i, p in enumerate(corners):
        for q in corners[i + 1:]:
            if sum(x != y for x, y in zip(p, q, strict=True)) == 1:
                edges.append((*p, *q))
    return edges


def draw_obstacles_top(ax, world: World) -> None:
    """Top view (x east, y north) of the static obstacles on a matplotlib axis."""
    for shape in world.obstacles:
        if isinstance(shape, Cylinder):
            ax.add_patch(Circle((shape.centre_ne_m[1], shape.centre_ne_m[0]), shape.radius_m,
                                color=OBSTACLE_COLOUR, alpha=0.6))
        elif isinstance(shape, Sphere):
            ax.add_patch(Circle((shape.centre_ned_m[1], shape.centre_ned_m[0]), shape.radius_m,
                                color=OBSTACLE_COLOUR, alpha=0.4))
        elif isinstance(shape, Box):
            lo, hi = shape.min_ned_m, shape.max_ned_m
            ax.add_patch(Rectangle((lo[1], lo[0]), hi[1] - lo[1], hi[0] - lo[0],
                                   color=OBSTACLE_COLOUR, alpha=0.4))


def plot_plan(out_png: Path, world: World, start_ned_m: np.ndarray, goal_ned_m: np.ndarray,
              paths: Mapping[str, np.ndarray], title: str = "",
              tree_edges_ned_m: np.ndarray | None = None) -> Path:
    """Write a PNG with a 3D view and a top view of ``paths`` (label → (K, 3) NED m).

    ``tree_edges_ned_m`` (E, 2, 3), optional, is drawn thinly (an RRT tree, as in Fig 3).
    """
    fig = plt.figure(figsize=(12, 5.5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    _draw_obstacles_3d(ax3, world)
    draw_obstacles_top(ax2, world)
    if tree_edges_ned_m is not None and len(tree_edges_ned_m):
        for seg in tree_edges_ned_m:
            ax2.plot(seg[:, 1], seg[:, 0], color="0.75", lw=0.4, zorder=1)
    for k, (label, path) in enumerate(paths.items()):
        p = np.asarray(path, float).reshape(-1, 3)
        if len(p) == 0:
            continue
        col = PATH_COLOURS[k % len(PATH_COLOURS)]
        # Later paths thinner and dashed, so paths that coincide stay visible.
        lw, ls = max(3.5 - 0.8 * k, 1.0), ("-", "--", "-.", ":")[k % 4]
        ax3.plot(p[:, 1], p[:, 0], -p[:, 2], color=col, lw=lw, ls=ls, label=label)
        ax2.plot(p[:, 1], p[:, 0], color=col, lw=lw, ls=ls, label=label, zorder=3)
    s, g = np.asarray(start_ned_m, float), np.asarray(goal_ned_m, float)
    for ax_pts, marker, col, name in ((s, "o", "k", "start"), (g, "*", "gold", "goal")):
        ax3.scatter([ax_pts[1]], [ax_pts[0]], [-ax_pts[2]], marker=marker, c=col, s=80,
                    edgecolors="k", depthshade=False)
        ax2.scatter([ax_pts[1]], [ax_pts[0]], marker=marker, c=col, s=120, edgecolors="k",
                    zorder=4, label=name)
    lo, hi = world.bounds.min_ned_m, world.bounds.max_ned_m
    ax3.set(xlim=(lo[1], hi[1]), ylim=(lo[0], hi[0]), zlim=(-hi[2], -lo[2]),
            xlabel="east (m)", ylabel="north (m)", zlabel="height (m)")
    ax3.set_box_aspect((hi[1] - lo[1], hi[0] - lo[0], hi[2] - lo[2]))
    ax2.set(xlim=(lo[1], hi[1]), ylim=(lo[0], hi[0]), xlabel="east (m)", ylabel="north (m)",
            aspect="equal", title="top view")
    ax2.legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out_png = Path(out_png)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


def plot_tradeoff(out_png: Path, series: Mapping[str, Sequence[tuple[float, float, str]]],
                  title: str = "", straight_line_m: float | None = None,
                  xlabel: str = "planning time, median (s, log)") -> Path:
    """Fig 9-style plot: per planner, points (planning time s, path length m, label).

    Points of one planner are joined in the given order (e.g. increasing iterations).
    """
    fig, ax = plt.subplots(figsize=(7, 5))
    for k, (name, pts) in enumerate(series.items()):
        if not pts:
            continue
        t = [p[0] for p in pts]
        length = [p[1] for p in pts]
        col = PATH_COLOURS[k % len(PATH_COLOURS)]
        ax.plot(t, length, "o-", color=col, label=name, ms=5)
        for ti, li, lab in pts:
            if lab:
                ax.annotate(lab, (ti, li), textcoords="offset points", xytext=(4, 4),
                            fontsize=7, color=col)
    if straight_line_m is not None:
        ax.axhline(straight_line_m, color="0.5", ls="--", lw=1, label="straight line")
    ax.set_xscale("log")
    ax.set(xlabel=xlabel, ylabel="path length, median (m)",
           title=title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out_png = Path(out_png)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


__all__ = ["draw_obstacles_top", "plot_plan", "plot_tradeoff"]
