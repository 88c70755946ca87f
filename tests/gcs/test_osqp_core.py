"""OsqpCore: the direct extension path (osqp 1.0–1.1's private ``_solver``) and the public
``update``/``warm_start``/``solve`` fallback give the same MPC plans.

Budget: ~2 s.
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp

from gcs.local_planning import osqp_core
from gcs.local_planning.blend import LocalPlanner
from gcs.local_planning.model import DoubleIntegrator
from gcs.local_planning.osqp_core import OsqpCore, OsqpPath
from gcs.local_planning.planes import NeighbourObservation, ObstacleObservation
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory

SPEC = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)

def _closed_loop(planner: LocalPlanner, ticks: int = 40):
    """A vehicle passing a crossing sphere and a neighbour: planes appear, turn (Ax updates)."""
    t_ref = np.linspace(0.0, 10.0, 21)
    pos = np.column_stack([t_ref, 0 * t_ref, -2.0 + 0 * t_ref])
    ref = Trajectory(t_ref, pos, np.tile([1.0, 0, 0], (21, 1)), np.zeros((21, 3)))
    model = DoubleIntegrator(0.05)
    x = np.array([0.0, 0.0, -2.0, 1.0, 0.0, 0.0])
    plans = []
    for i in range(ticks):
        t = 0.05 * i
        obs = [ObstacleObservation(np.array([2.2, -1.5 + 0.8 * t, -2.0]),
                                   np.array([0.0, 0.8, 0.0]), 0.4)]
        nb = [NeighbourObservation(7, np.array([1.0 + t, 0.9, -2.0]), np.array([1.0, 0, 0]))]
        plan = planner.step(t, x[:3], x[3:], ref, obs, nb)
        plans.append(plan)
        x = model.rollout(x, plan.first_acc_ned_m_s2[None])[1]
    return plans


def test_installed_osqp_takes_the_extension_path():
    assert LocalPlanner(SPEC).solver._solver.path is OsqpPath.EXTENSION


def test_public_fallback_gives_the_same_plans(monkeypatch):
    direct = _closed_loop(LocalPlanner(SPEC, vehicle_id=1))
    # An osqp whose extension object lacks a method we call: detection must fall back.
    monkeypatch.setattr(osqp_core, "_EXT_METHODS", (*osqp_core._EXT_METHODS, "no_such_call"))
    planner = LocalPlanner(SPEC, vehicle_id=1)
    assert planner.solver._solver.path is OsqpPath.PUBLIC
    public = _closed_loop(planner)
    assert sum(p.stats.matrix_updated for p in direct) >= 1  # the Ax path was exercised
    assert [p.stats.matrix_updated for p in public] == [p.stats.matrix_updated for p in direct]
    for a, b in zip(direct, public, strict=True):
        assert a.status == b.status
        assert a.stats.iterations == b.stats.iterations
        np.testing.assert_allclose(b.trajectory.pos_ned_m, a.trajectory.pos_ned_m, atol=1e-12)


def test_wrapper_without_extension_object_uses_public_api():
    wrapper = osqp.OSQP()  # not set up: ``_solver`` is None
    assert osqp_core._extension_of(wrapper) is None
    p_mat = sp.csc_matrix(np.eye(2))
    a_mat = sp.csc_matrix(np.eye(2))
    core = OsqpCore(p_mat, np.array([-1.0, -1.0]), a_mat, np.array([-np.inf, -np.inf]),
                    np.array([0.5, np.inf]), prefer_extension=False, verbose=False,
                    eps_abs=1e-9, eps_rel=1e-9, polishing=False)
    assert core.path is OsqpPath.PUBLIC
    status, _, text, z = core.solve()
    assert status == int(osqp.SolverStatus.OSQP_SOLVED)
    assert text == "solved"
    np.testing.assert_allclose(z, [0.5, 1.0], atol=1e-6)  # min ½|z|² − 1ᵀz, z₀ ≤ ½
    core.update(np.array([-2.0, 0.0]), np.array([-np.inf, -np.inf]),
                np.array([np.inf, np.inf]), None)
    _, _, _, z = core.solve()
    np.testing.assert_allclose(z, [2.0, 0.0], atol=1e-6)
