"""What was flown: separation and clearance from the recorded telemetry (pure).

* ``min_separation_ratio`` — the separation spec's metric (:meth:`SeparationSpec.ratio`; ≥ 1:
  horizontally ≥ horizontal_m apart, or vertically ≥ vertical_m when closer — downwash) over
  every pair and sample.
* ``min_contact_ratio`` — the physical no-collision criterion: the metric of
  :meth:`SeparationSpec.contact` (horizontal extent shrunk to touching rotors). ≥ 1 means no
  two vehicles touched and none flew in another's downwash column.
* ``min_static_clearance_m`` — distance of airborne vehicle centres (down < −airborne_m) to the
  nearest static obstacle surface; ≥ vehicle_radius_m means no contact.
* ``min_moving_clearance_m`` — distance of vehicle centres to each moving obstacle's solid
  *at the sample's time* on the obstacles' clock (shared time − ``obstacle_offset_s``), for
  samples at or after ``moving_from_s``.
"""

from __future__ import annotations

import math

import numpy as np

from gcs.model.separation import SeparationSpec
from gcs.model.world import World

AIRBORNE_M = 0.3


def _pair_ratio(pos: np.ndarray, spec: SeparationSpec) -> tuple[float, int]:
    """Smallest pairwise ``spec`` metric over (T, N, 3) samples (NaN rows ignored) and its
    sample index."""
    d = pos[:, :, None, :] - pos[:, None, :, :]
    r = spec.offset_ratio(d)
    n = pos.shape[1]
    r[:, np.arange(n), np.arange(n)] = np.inf
    r = np.where(np.isnan(r), np.inf, r)
    flat = r.reshape(len(r), -1).min(axis=1)
    k = int(np.argmin(flat))
    return float(flat[k]), k


def flight_report(t_s: np.ndarray, pos_ned_m: np.ndarray, spec: SeparationSpec, world: World,
                  obstacle_offset_s: float = math.nan, moving_from_s: float = math.inf,
                  chunk: int = 200) -> dict:
    """Separation and clearance of the samples ``pos_ned_m`` (T, N, 3) at ``t_s`` (T,)."""
    t = np.asarray(t_s, float)
    pos = np.asarray(pos_ned_m, float)
    out = {"samples": len(t), "min_separation_ratio": math.inf, "min_contact_ratio": math.inf,
           "worst_separation_t_s": math.nan, "min_static_clearance_m": math.inf,
           "min_moving_clearance_m": math.inf}
    if len(t) == 0:
        return out
    contact = spec.contact()
    for start in range(0, len(t), chunk):
        part = pos[start:start + chunk]
        r, k = _pair_ratio(part, spec)
        if r < out["min_separation_ratio"]:
            out["min_separation_ratio"], out["worst_separation_t_s"] = r, float(t[start + k])
        c, _ = _pair_ratio(part, contact)
        out["min_contact_ratio"] = min(out["min_contact_ratio"], c)
    flat = pos.reshape(-1, 3)
    known = np.all(np.isfinite(flat), axis=1)
    airborne = flat[known & (flat[:, 2] < -AIRBORNE_M)]
    if len(airborne) and world.obstacles:
        out["min_static_clearance_m"] = float(np.min(world.static_distance(airborne)))
    if world.moving and math.isfinite(obstacle_offset_s):
        for i in np.nonzero(t >= moving_from_s)[0]:
            row = pos[i][np.all(np.isfinite(pos[i]), axis=1)]
            if len(row) == 0:
                continue
            for o in world.moving:
                d = float(np.min(o.shape_at(t[i] - obstacle_offset_s).signed_distance(row)))
                out["min_moving_clearance_m"] = min(out["min_moving_clearance_m"], d)
    return out
