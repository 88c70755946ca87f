"""The Table I figure of `gcs bench global`: our medians next to the seed paper's numbers."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def plot_table1(out_png: Path, rows: list[dict], paper: dict[str, dict]) -> Path:
    """Three panels (planning time, log; path length; energy / RRT*), ours vs the paper's.

    Our bars carry p99 whiskers (CPU time) and min–max whiskers (length) over the
    seeds."""
    labels = [r["label"] for r in rows]
    x = np.arange(len(rows))
    w = 0.38
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.5))
    panels = (("cpu_s", "time_s", "planning time (s, log; ours: CPU)"),
              ("path_length_m", "path_length_m", "path length (m)"),
              ("energy_norm", "energy_norm", "energy (RRT* = 1)"))
    for ax, (ours_key, paper_key, title) in zip(axes, panels, strict=True):
        ours, lo_err, hi_err, theirs = [], [], [], []
        for r in rows:
            v = r.get(ours_key)
            if isinstance(v, dict):
                med = v["median"]
                top = v["p99"] if ours_key == "cpu_s" else v["max"]
                bottom = med if ours_key == "cpu_s" else v["min"]
            else:
                med, top, bottom = v, v, v
            ours.append(np.nan if med is None else med)
            lo_err.append(0.0 if med is None else med - bottom)
            hi_err.append(0.0 if med is None else top - med)
            p = paper.get(r["planner"], {}).get(paper_key)
            theirs.append(np.nan if p is None else p)
        ax.bar(x - w / 2, ours, w, yerr=[lo_err, hi_err], capsize=3, label="measured (median)",
               color="#1f77b4")
        ax.bar(x + w / 2, theirs, w, label="paper, Table I", color="#ff7f0e")
        for xi, v in zip(x, ours, strict=True):
            if np.isfinite(v):
                ax.annotate(f"{v:.3g}", (xi - w / 2, v), ha="center", va="bottom", fontsize=7)
        for xi, v in zip(x, theirs, strict=True):
            if np.isfinite(v):
                ax.annotate(f"{v:.3g}", (xi + w / 2, v), ha="center", va="bottom", fontsize=7)
        if ours_key == "cpu_s":
            ax.set_yscale("log")
        ax.set_xticks(x, labels, rotation=20, fontsize=8)
        ax.set_title(title)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Table I side by side (same map for every planner; the paper's map differs)")
    fig.tight_layout()
    out_png = Path(out_png)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


__all__ = ["plot_table1", "plot_trees"]


def plot_trees(out_png: Path, world, start_ned_m: np.ndarray, goal_ned_m: np.ndarray,
               panels: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]) -> Path:
    """Fig 3-style top views: per panel (title, node points (N, 3), parent index (N,),
    path (K, 3)); tree edges thin grey, the path thick."""
    from gcs.global_planning.plot import draw_obstacles_top

    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 5.5))
    lo, hi = world.bounds.min_ned_m, world.bounds.max_ned_m
    for ax, (title, pts, parent, path) in zip(np.atleast_1d(axes), panels, strict=True):
        draw_obstacles_top(ax, world)
        kids = np.flatnonzero(parent >= 0)
        for k in kids:
            a, b = pts[parent[k]], pts[k]
            ax.plot([a[1], b[1]], [a[0], b[0]], color="0.6", lw=0.5)
        if len(path):
            ax.plot(path[:, 1], path[:, 0], color="#d62728", lw=2.2)
        ax.scatter([start_ned_m[1]], [start_ned_m[0]], c="k", s=60, zorder=4)
        ax.scatter([goal_ned_m[1]], [goal_ned_m[0]], c="gold", marker="*", s=150,
                   edgecolors="k", zorder=4)
        ax.set(xlim=(lo[1], hi[1]), ylim=(lo[0], hi[0]), aspect="equal", title=title,
               xlabel="east (m)", ylabel="north (m)")
    fig.tight_layout()
    out_png = Path(out_png)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png
