"""Moving obstacles' known paths are reserved: a vehicle whose straight path crosses a scripted
obstacle's path at the wrong time waits or detours instead (budget: ~2 s)."""

from __future__ import annotations

import numpy as np

from gcs.global_planning.multi.prioritized import MultiStatus, plan_prioritized
from gcs.global_planning.multi.reservations import ObstacleLayer
from gcs.global_planning.multi.timing import Parametrisation, path_knots, trajectories
from gcs.global_planning.multi.verify import verify
from gcs.model.world import MovingObstacle, PathMode, World
from tests.gcs.multi_helpers import SPEC, TICK_S, open_grid, sep, world_of


def test_vehicle_avoids_a_scripted_obstacle_crossing_its_path():
    grid = open_grid(25, 25, 4)
    centre = grid.centre((12, 12, 2))
    # A ball (r 0.5 m) crossing the vehicle's line east→west, through its path's middle exactly
    # when the vehicle would be there (tick 12).
    east = np.array([0.0, 6.0, 0.0])
    ball = MovingObstacle("ball", 0.5, np.array([centre + east, centre - east]),
                          speed_m_s=6.0 / (12 * TICK_S), mode=PathMode.STOP)
    world = World(world_of(grid).bounds, (), (ball,))
    starts, goals = [(0, 12, 2)], [(24, 12, 2)]
    blind = plan_prioritized(grid, sep(), starts, goals)
    hit = verify(trajectories(0.0, TICK_S, path_knots(grid, [blind.paths[0].cells]),
                              Parametrisation.EXACT), SPEC, world)
    assert [c.obstacle for c in hit.clearance_violations] == ["ball"]
    layer = ObstacleLayer.build(grid, world.moving, SPEC.clearance_m(0.0), 0.0, TICK_S, 80)
    seeing = plan_prioritized(grid, sep(), starts, goals, obstacles=layer)
    assert seeing.status is MultiStatus.SOLVED
    trajs = trajectories(0.0, TICK_S, path_knots(grid, [seeing.paths[0].cells]),
                         Parametrisation.EXACT)
    v = verify(trajs, SPEC, world, sample_dt_s=0.01)
    assert v.ok
    assert v.min_moving_clearance_m >= SPEC.vehicle_radius_m
    assert seeing.paths[0].arrival >= blind.paths[0].arrival
