"""Ground contact: a flat ground plane per vehicle at NWU height ``ground_z_m``.

Applied after every integrator step (a projection, not a spring):
- a vehicle at or below the ground never goes below it (z is lifted back to the plane and a
  downward vertical speed is removed);
- if its thrust cannot lift it (vertical thrust component <= weight), it *rests*: the landing
  gear holds it level and still (velocity, roll, pitch and all Euler rates set to zero; yaw
  kept). A touchdown therefore stops the vehicle at once (infinite friction, no bounce).
Resting is what the bank reports as landed.
"""

from __future__ import annotations

import numpy as np

from sim_vehicle.dynamics.model import QuadModel
from sim_vehicle.dynamics.state import StateIndex as S

CONTACT_TOLERANCE_M = 1e-6


def apply_ground_contact(x: np.ndarray, x_before: np.ndarray, ground_z_m: np.ndarray,
                         model: QuadModel) -> np.ndarray:
    """Project states x (K, SIZE) in place onto the half-space above the ground.

    ``x_before`` is the state at the start of the step: a resting vehicle keeps its horizontal
    position and yaw from it exactly (no creep from round-off). Returns the resting mask (K,).
    """
    z = x[:, S.POS][:, S.Z]
    touching = z <= ground_z_m + CONTACT_TOLERANCE_M
    if not touching.any():
        return touching
    att = x[:, S.ATT]
    thrust_n = model.inputs(x[:, S.OMEGA])[:, 0]
    lift_n = thrust_n * np.cos(att[:, 0]) * np.cos(att[:, 1])
    resting = touching & (lift_n <= model.mass_kg * model.g_m_s2)
    idx = np.flatnonzero(touching)
    x[idx, S.POS.start + S.Z] = np.maximum(z[idx], ground_z_m[idx])
    vz = x[idx, S.VEL.start + S.Z]
    x[idx, S.VEL.start + S.Z] = np.maximum(vz, 0.0)
    rest = np.flatnonzero(resting)
    if rest.size:
        x[rest, S.POS.start + S.X] = x_before[rest, S.POS.start + S.X]
        x[rest, S.POS.start + S.Y] = x_before[rest, S.POS.start + S.Y]
        x[rest, S.ATT.start + S.YAW] = x_before[rest, S.ATT.start + S.YAW]
        x[rest, S.VEL] = 0.0
        x[rest, S.ATT.start + S.ROLL] = 0.0
        x[rest, S.ATT.start + S.PITCH] = 0.0
        x[rest, S.ATT_RATE] = 0.0
    return resting
