"""The mission plan as the workers get it: one ``.npz`` file of per-vehicle global references.

The runner writes each vehicle's reference *on the shared clock* (the plan shifted by the
mission offset and cut to the part the workers fly, see ``planned_mission``) before it starts
the workers; ``gcs worker --plan FILE`` reads it. Arrays per sysid ``S``: ``t_S`` (K,) seconds,
``pos_S`` / ``vel_S`` / ``acc_S`` (K, 3) NED. A worker on another machine needs a copy of the
file (it is small: ~10 kB per vehicle for tud27).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gcs.errors import UserError
from gcs.model.trajectory import Trajectory


class PlanFileError(UserError):
    """A plan file that cannot be read (names the file and what is wrong)."""


def save_references(path: Path, references: dict[int, Trajectory]) -> None:
    arrays = {}
    for sysid, ref in references.items():
        arrays[f"t_{sysid}"] = ref.t_s
        arrays[f"pos_{sysid}"] = ref.pos_ned_m
        arrays[f"vel_{sysid}"] = ref.vel_ned_m_s
        arrays[f"acc_{sysid}"] = ref.acc_ned_m_s2
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def load_references(path: Path, sysids: list[int]) -> dict[int, Trajectory]:
    """The references of ``sysids`` from ``path`` (PlanFileError if one is missing or bad)."""
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise PlanFileError(f"{path}: not a readable plan file ({exc})") from None
    out = {}
    with data:
        for s in sysids:
            try:
                out[s] = Trajectory(data[f"t_{s}"], data[f"pos_{s}"], data[f"vel_{s}"],
                                    data[f"acc_{s}"])
            except KeyError:
                raise PlanFileError(f"{path}: no reference for vehicle {s}") from None
            except ValueError as exc:
                raise PlanFileError(f"{path}: reference of vehicle {s}: {exc}") from None
    return out


def shifted(traj: Trajectory, offset_s: float) -> Trajectory:
    """The same trajectory ``offset_s`` seconds later (plan time → shared clock)."""
    return Trajectory(traj.t_s + offset_s, traj.pos_ned_m, traj.vel_ned_m_s, traj.acc_ned_m_s2,
                      traj.yaw_rad)


def window(traj: Trajectory, t0_s: float, t1_s: float = float("inf")) -> Trajectory:
    """The part of ``traj`` in [t0_s, t1_s]: its samples strictly inside plus the samples at
    the two ends (Hermite position, linear velocity/acceleration there)."""
    t1 = min(t1_s, traj.t_end_s)
    if not t1 > t0_s:
        raise ValueError(f"empty window [{t0_s}, {t1_s}] of a trajectory on "
                         f"[{traj.t_start_s}, {traj.t_end_s}]")
    inside = (traj.t_s > t0_s) & (traj.t_s < t1)
    ends = [traj.sample(t0_s), traj.sample(t1)]
    t = np.concatenate([[t0_s], traj.t_s[inside], [t1]])

    def column(name: str, attr: str) -> np.ndarray:
        return np.vstack([getattr(ends[0], attr), getattr(traj, name)[inside],
                          getattr(ends[1], attr)])

    return Trajectory(t, column("pos_ned_m", "pos_ned_m"), column("vel_ned_m_s", "vel_ned_m_s"),
                      column("acc_ned_m_s2", "acc_ned_m_s2"))
