"""The barrier row of one distance (docs/safety.md): the formula the pair rows
(gcs/safety/barrier.py) and the obstacle rows (gcs/safety/obstacles.py) share.

For a distance d with depth D_eff (slack = d − D_eff), range rate ḋ and delay margin c:

    h = √(2A·slack) + ḋ − c             outside (slack ≥ 0),
    h = −√(2A·|slack|) + min(ḋ, 0) − c  inside (h stays negative whatever ḋ is),

and the row nᵀ(…) ≥ b = min(−γh − A·ḋ/√(2A·slack) − turn, A), or b = A inside (brake apart
at A). ``turn`` is what the normal's own turn adds to ḋ̇ (‖Δv_⊥‖²/d for a pair; 0 for a flat
surface). Pure numpy.
"""

from __future__ import annotations

import numpy as np

_SLACK_MIN_M = 1e-12  # slack floor inside the derivative's square root (no 1/0)


def distance_row(slack_m: np.ndarray, rdot_m_s: np.ndarray, c_m_s: np.ndarray | float,
                 a_brake_m_s2: float, gamma_1_s: float,
                 turn_m_s2: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(h [m/s], bound [m/s²]) of each distance, as above."""
    a = a_brake_m_s2
    root = np.sign(slack_m) * np.sqrt(2.0 * a * np.abs(slack_m))
    h = root + np.where(slack_m >= 0.0, rdot_m_s, np.minimum(rdot_m_s, 0.0)) - c_m_s
    drift = a * rdot_m_s / np.sqrt(2.0 * a * np.maximum(slack_m, _SLACK_MIN_M)) + turn_m_s2
    bound = np.where(slack_m > 0.0, np.minimum(-gamma_1_s * h - drift, a), a)
    return h, bound
