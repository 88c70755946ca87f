"""The potential field's fast paths against the plain per-shape evaluation.

* ``apf.evaluate_many`` (a fleet at once) = ``PotentialField.evaluate`` per vehicle, both forms.
* ``moving_term``'s horizontal range gate for observed cylinders changes nothing: it equals
  the closest-point repulsion computed through every cylinder's shape.

Budget: < 1 s.
"""

from __future__ import annotations

import numpy as np
import pytest

from gcs.local_planning.apf import PotentialField, evaluate_many, shape_of
from gcs.local_planning.params import ApfForm, ApfParams
from gcs.local_planning.planes import ObstacleObservation

RNG_SEED = 11


@pytest.mark.parametrize("form", list(ApfForm))
def test_evaluate_many_equals_evaluate_per_vehicle(form):
    rng = np.random.default_rng(RNG_SEED)
    params = ApfParams(form=form)
    field = PotentialField(params)
    pos = rng.uniform(-2.0, 2.0, (12, 3))
    pos[1] = pos[0] + [0.3, 0.0, 0.0]  # a close pair: vehicle repulsion active
    goals = pos + rng.normal(0.0, 0.8, (12, 3))
    goals[2] = pos[2]  # at its slot: no goal term, no cohesion
    spheres = [ObstacleObservation(rng.uniform(-2, 2, 3), rng.normal(0, 1, 3), 0.3)
               for _ in range(3)]
    ids = np.arange(12)
    not_self = ids[None, :] != ids[:, None]
    got = evaluate_many(params, pos, goals, spheres, pos, not_self)
    nonzero = {"obstacle": 0, "vehicle": 0, "cohesion": 0, "goal": 0}
    for v in range(12):
        exp = field.evaluate(pos[v], goals[v], spheres, pos[not_self[v]])
        for name in nonzero:
            np.testing.assert_allclose(getattr(got[v], name), getattr(exp, name),
                                       rtol=1e-12, atol=1e-12)
            nonzero[name] += bool(np.any(getattr(exp, name)))
    assert all(count > 0 for count in nonzero.values())  # every term was exercised


def test_cylinder_range_gate_changes_nothing():
    rng = np.random.default_rng(RNG_SEED)
    params = ApfParams()
    field = PotentialField(params)
    cylinders = [ObstacleObservation(np.array([0.0, 0.0, 0.0]), np.zeros(3), 0.5, 3.0),
                 ObstacleObservation(np.array([1.4, 0.2, -1.0]), np.zeros(3), 0.3, 1.0)]
    shapes = [shape_of(o.pos_ned_m, o.radius_m, o.height_m) for o in cylinders]
    hits = 0
    for pos in rng.uniform([-2.5, -2.5, -4.5], [3.5, 2.5, 1.0], (300, 3)):
        gated = field.moving_term(pos, cylinders)
        plain = field.obstacle_term(pos, shapes)
        np.testing.assert_allclose(gated, plain, rtol=1e-12, atol=1e-12)
        hits += bool(np.any(plain))
    assert 30 < hits < 300  # both near (non-zero) and far (gated) positions were drawn
