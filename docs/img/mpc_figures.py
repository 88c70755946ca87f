"""Make docs/img/mpc_planes.png (plane construction, Fig 4) and docs/img/mpc_fig7.png (Fig 7).

Run: /work/venv/bin/python docs/img/mpc_figures.py   (about 5 s; deterministic)
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from gcs.local_planning.blend import LocalPlanner
from gcs.local_planning.model import DoubleIntegrator
from gcs.local_planning.planes import (
    NeighbourObservation,
    ObstacleObservation,
    neighbour_planes,
    obstacle_planes,
)
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory
from gcs.model.world import MovingObstacle, PathMode

OUT = Path(__file__).resolve().parent
SPEC = SeparationSpec()
DT = 0.05


def _line(start, end, duration_s):
    t = np.linspace(0.0, duration_s, 41)
    start, end = np.asarray(start, float), np.asarray(end, float)
    pos = start + (end - start) * (t / duration_s)[:, None]
    vel = np.tile((end - start) / duration_s, (len(t), 1))
    return Trajectory(t, pos, vel, np.zeros_like(pos))


def _draw_plane(ax, normal, offset, colour, label=None, half_len=1.6):
    """The line n·p = b in the north–east plane (plotted east right, north up)."""
    n = normal[:2] / np.linalg.norm(normal[:2])
    foot = n * offset
    tangent = np.array([-n[1], n[0]])
    a, b = foot - half_len * tangent, foot + half_len * tangent
    ax.plot([a[1], b[1]], [a[0], b[0]], color=colour, lw=1.2, label=label)
    ax.annotate("", xy=(foot[1] + 0.35 * n[1], foot[0] + 0.35 * n[0]), xytext=(foot[1], foot[0]),
                arrowprops={"arrowstyle": "->", "color": colour})


def planes_figure() -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    # (a) Moving obstacle: vehicle predicted along its plan, obstacle at constant velocity.
    ax = axes[0]
    steps = np.arange(1, 21)
    t = 0.1 * steps
    p_veh = np.column_stack([-1.0 + 1.0 * t, 0.0 * t, -2 + 0 * t])
    obs0, obs_v, r_obs = np.array([0.8, -2.2, -2.0]), np.array([0.0, 1.0, 0.0]), 0.5
    centre = (obs0 + obs_v * t[:, None])[None]
    clearance = SPEC.vehicle_radius_m + 0.3
    n, b = obstacle_planes(p_veh, centre, np.array([r_obs]), np.array([np.nan]), clearance)
    cmap = plt.get_cmap("viridis")
    for k in (0, 7, 14):
        colour = cmap(k / 20)
        c = centre[0, k]
        ax.add_patch(plt.Circle((c[1], c[0]), r_obs, color=colour, alpha=0.35))
        ax.add_patch(plt.Circle((c[1], c[0]), r_obs + clearance, color=colour, fill=False, ls=":"))
        ax.plot(p_veh[k, 1], p_veh[k, 0], "o", color=colour)
        _draw_plane(ax, n[0, k], b[0, k], colour, label=f"step k={k + 1} (t+{t[k]:.1f} s)")
    ax.plot(p_veh[:, 1], p_veh[:, 0], "k.", ms=3, label="vehicle prediction p̂_k")
    ax.plot(centre[0, :, 1], centre[0, :, 0], "r.", ms=3, label="obstacle o_k (constant velocity)")
    ax.set_title("Fig 4: n_k = unit(p̂_k − o_k),  n_kᵀp_k ≥ n_kᵀo_k + r_obs + r_veh + margin",
                 fontsize=9)
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal")
    ax.set_xlim(-2.5, 2.5)
    ax.set_ylim(-1.5, 2.5)
    ax.legend(fontsize=7, loc="upper left")
    # (b) Two vehicles: reciprocal halves at the midpoint.
    ax = axes[1]
    p = np.array([[0.0, -0.3, -2.0]])
    q = np.array([[[0.5, 0.4, -2.0]]])
    n_p, b_p = neighbour_planes(p, q, SPEC, 0.1, np.array([1.0]))
    n_q, b_q = neighbour_planes(q[0], p[None], SPEC, 0.1, np.array([-1.0]))
    for pos, nn, bb, colour, name in ((p[0], n_p[0, 0], b_p[0, 0], "tab:blue", "vehicle i"),
                                      (q[0, 0], n_q[0, 0], b_q[0, 0], "tab:orange",
                                       "vehicle j")):
        ax.add_patch(plt.Circle((pos[1], pos[0]), SPEC.vehicle_radius_m, color=colour, alpha=0.5))
        ax.plot(pos[1], pos[0], "o", color=colour, label=name)
        _draw_plane(ax, nn, bb, colour, label=f"{name}'s half-plane")
    mid = 0.5 * (p[0] + q[0, 0])
    ax.plot(mid[1], mid[0], "kx", label="midpoint")
    ax.set_title("Reciprocal: each plane (s/2) beyond the midpoint; s = 0.8 + 0.1 m\n"
                 "(stacked pairs: horizontal plane, s = 1.5 + 0.1 m — downwash)", fontsize=9)
    ax.set_xlabel("east [m]")
    ax.set_aspect("equal")
    ax.set_xlim(-1.5, 1.5)
    ax.set_ylim(-1.0, 1.5)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(OUT / "mpc_planes.png", dpi=110)
    plt.close(fig)


def fig7_figure() -> dict:
    """A crossing obstacle (MPC planes) and a neighbour 1 m away (APF), linear model, 20 Hz."""
    ref_a = _line([-5, 0.0, -2], [9, 0.0, -2], 14.0)
    ref_b = _line([-5, -1.0, -2], [9, -1.0, -2], 14.0)
    crosser = MovingObstacle("crosser", 0.5, np.array([[5.0, -10.0, -2.0], [5.0, 10.0, -2.0]]),
                             1.0, PathMode.STOP, start_time_s=-0.5)
    pa, pb = LocalPlanner(vehicle_id=1), LocalPlanner(vehicle_id=2)
    model = DoubleIntegrator(DT)
    xa = np.r_[ref_a.pos_ned_m[0], ref_a.vel_ned_m_s[0]]
    xb = np.r_[ref_b.pos_ned_m[0], ref_b.vel_ned_m_s[0]]
    ta = tb = None
    log = {"t": [], "a": [], "b": [], "obs": []}
    for i in range(int(14.0 / DT)):
        t = i * DT
        obs = [ObstacleObservation.of(crosser, t)]
        plan_a = pa.step(t, xa[:3], xa[3:], ref_a, obs, [NeighbourObservation(2, xb[:3], xb[3:],
                                                                              tb)])
        plan_b = pb.step(t, xb[:3], xb[3:], ref_b, obs, [NeighbourObservation(1, xa[:3], xa[3:],
                                                                              ta)])
        ta, tb = plan_a.trajectory, plan_b.trajectory
        xa = model.rollout(xa, plan_a.first_acc_ned_m_s2[None])[1]
        xb = model.rollout(xb, plan_b.first_acc_ned_m_s2[None])[1]
        log["t"].append(t + DT)
        log["a"].append(xa[:3].copy())
        log["b"].append(xb[:3].copy())
        log["obs"].append(crosser.position_at(t + DT))
    t = np.array(log["t"])
    a, b, o = (np.array(log[k]) for k in ("a", "b", "obs"))
    d_safe = 0.5 + SPEC.vehicle_radius_m + 0.3
    d_ao, d_bo = np.linalg.norm(a - o, axis=1), np.linalg.norm(b - o, axis=1)
    d_ab = np.linalg.norm(a - b, axis=1)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    ax = axes[0]
    ax.plot(a[:, 1], a[:, 0], label="vehicle 1")
    ax.plot(b[:, 1], b[:, 0], label="vehicle 2")
    ax.plot(ref_a.pos_ned_m[:, 1], ref_a.pos_ned_m[:, 0], "k:", lw=0.8, label="references")
    ax.plot(ref_b.pos_ned_m[:, 1], ref_b.pos_ned_m[:, 0], "k:", lw=0.8)
    for k in range(0, len(t), 40):
        ax.add_patch(plt.Circle((o[k, 1], o[k, 0]), 0.5, color="r", alpha=0.15))
        ax.plot([a[k, 1], o[k, 1]], [a[k, 0], o[k, 0]], color="0.8", lw=0.5)
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal")
    ax.set_xlim(-4, 4)
    ax.legend(fontsize=8)
    ax.set_title("Fig 7 reproduction: crossing obstacle (red, every 2 s)", fontsize=9)
    ax = axes[1]
    ax.plot(t, d_ao, label="vehicle 1 – obstacle")
    ax.plot(t, d_bo, label="vehicle 2 – obstacle")
    ax.plot(t, d_ab, label="vehicle 1 – vehicle 2")
    ax.axhline(d_safe, color="r", ls="--", lw=0.8, label=f"safety distance {d_safe:.2f} m")
    ax.axhline(SPEC.horizontal_m, color="k", ls=":", lw=0.8, label="separation 0.8 m")
    ax.set_ylim(0, 4)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance [m]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / "mpc_fig7.png", dpi=110)
    plt.close(fig)
    return {"min_vehicle_obstacle_m": float(min(d_ao.min(), d_bo.min())),
            "min_vehicle_vehicle_m": float(d_ab.min()), "safety_m": d_safe}


if __name__ == "__main__":
    planes_figure()
    print(fig7_figure())
