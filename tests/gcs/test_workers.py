"""gcs.workers pure logic: the guided reference's fallbacks, the local worker (reference span,
staleness, ownership, static planes, braking fallbacks withheld, the batched tick against the
per-vehicle one, static shapes repelling once, a head-on pair kept apart in closed loop over an
in-memory swarm bus), plan files and windows, the flight report against
brute force, the obstacles' clock, id splitting.

Budget: < 10 s.
"""

from __future__ import annotations

import io
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gcs.bus import MemoryBus, MemoryNetwork
from gcs.commands.worker import parse_ids
from gcs.errors import UserError
from gcs.local_planning.apf import PotentialField
from gcs.local_planning.model import DoubleIntegrator
from gcs.local_planning.params import ApfParams, MpcParams
from gcs.model.geometry import Box, Cylinder, Sphere
from gcs.model.obstacle import ObstacleState
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory
from gcs.model.vehicle import VehicleState
from gcs.model.world import Bounds, MovingObstacle, PathMode, World
from gcs.workers.local_worker import LocalWorker
from gcs.workers.obstacles import observe
from gcs.workers.plan_file import PlanFileError, load_references, save_references, shifted, window
from gcs.workers.processes import split_ids
from gcs.workers.report import flight_report

SPEC = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)


def _line(start, end, t0, duration, samples=41):
    t = np.linspace(t0, t0 + duration, samples)
    a, b = np.asarray(start, float), np.asarray(end, float)
    pos = a + (b - a) * ((t - t0) / duration)[:, None]
    vel = np.tile((b - a) / duration, (samples, 1))
    return Trajectory(t, pos, vel, np.zeros((samples, 3)))


# ------------------------------------------------------------ plan files
def test_plan_file_round_trip_and_window(tmp_path):
    ref = _line([0, 0, -2], [10, 0, -2], 0.0, 10.0, samples=11)
    path = tmp_path / "plan.npz"
    save_references(path, {3: ref})
    back = load_references(path, [3])[3]
    np.testing.assert_array_equal(back.t_s, ref.t_s)
    np.testing.assert_array_equal(back.pos_ned_m, ref.pos_ned_m)
    with pytest.raises(PlanFileError, match="no reference for vehicle 4"):
        load_references(path, [4])
    cut = window(ref, 2.5, 7.25)
    assert (cut.t_start_s, cut.t_end_s) == (2.5, 7.25)
    for t in (2.5, 3.0, 5.1, 7.25):  # a straight line: the window is the same curve
        np.testing.assert_allclose(cut.sample(t).pos_ned_m, ref.sample(t).pos_ned_m, atol=1e-12)
    later = shifted(cut, 100.0)
    np.testing.assert_allclose(later.sample(105.1).pos_ned_m, ref.sample(5.1).pos_ned_m)
    with pytest.raises(ValueError, match="empty window"):
        window(ref, 11.0)


# ------------------------------------------------------------ the worker
def _state(vid, t, pos, vel):
    return VehicleState(vid, t, np.asarray(pos, float), np.asarray(vel, float))


def test_worker_plans_its_vehicles_inside_their_reference_span_from_fresh_states():
    w = LocalWorker({1: _line([0, 0, -2], [10, 0, -2], 2.0, 6.0)}, SPEC)
    w.on_state(_state(1, 1.0, [1, 0, -2], [1, 0, 0]))
    w.on_state(_state(2, 1.0, [5, 5, -2], [0, 0, 0]))
    assert w.tick() == {}  # t = 1.0 is before the reference starts
    w.on_state(_state(2, 3.0, [5, 5, -2], [0, 0, 0]))  # tick time 3.0; vehicle 1 is 2 s old
    assert w.tick() == {}
    w.on_state(_state(1, 3.0, [3, 0, -2], [1, 0, 0]))
    plans = w.tick()
    assert list(plans) == [1]  # never vehicle 2: not ours
    assert plans[1].trajectory.t_start_s == 3.0
    w.on_state(_state(1, 8.5, [8, 0, -2], [1, 0, 0]))
    assert w.tick() == {}  # past the reference's end: idle


def test_a_plan_continues_from_the_previous_plan_while_the_vehicle_tracks_it():
    """Plan continuity: a measured state within 0.5 m / 1 m/s of the vehicle's own previous
    plan (at the tick time) starts the next plan from that plan's state, so a vehicle that lags
    its setpoint (a stalled telemetry sample, a process that fell behind) does not pull its
    setpoints back; a state further off re-initialises from the measurement."""
    ref = _line([0, 0, -2], [10, 0, -2], 0.0, 10.0)
    w = LocalWorker({1: ref}, SPEC)
    w.on_state(_state(1, 3.0, [3.0, 0, -2], [1.0, 0, 0]))
    first = w.tick()[1].trajectory
    assert (w.stats.continued, w.stats.reinitialised) == (0, 1)  # no plan yet: measured
    np.testing.assert_allclose(first.pos_ned_m[0], [3.0, 0, -2], atol=1e-9)
    prev = first.sample(3.5)
    lagging = prev.pos_ned_m - [0.3, 0.0, 0.0]  # 0.3 m behind, slower: within the bounds
    w.on_state(_state(1, 3.5, lagging, prev.vel_ned_m_s * 0.3))
    second = w.tick()[1].trajectory
    assert (w.stats.continued, w.stats.reinitialised) == (1, 1)
    np.testing.assert_allclose(second.pos_ned_m[0], prev.pos_ned_m, atol=1e-9)
    np.testing.assert_allclose(second.vel_ned_m_s[0], prev.vel_ned_m_s, atol=1e-9)
    far = second.sample(4.0).pos_ned_m + np.array([0.0, 0.6, 0.0])  # 0.6 m aside
    w.on_state(_state(1, 4.0, far, second.sample(4.0).vel_ned_m_s))
    third = w.tick()[1].trajectory
    assert (w.stats.continued, w.stats.reinitialised) == (1, 2)
    np.testing.assert_allclose(third.pos_ned_m[0], far, atol=1e-9)
    fast = third.sample(4.5)  # on position but 1.5 m/s off in velocity: re-initialise
    w.on_state(_state(1, 4.5, fast.pos_ned_m, fast.vel_ned_m_s + np.array([0.0, 1.5, 0.0])))
    fourth = w.tick()[1].trajectory
    assert w.stats.reinitialised == 3
    np.testing.assert_allclose(fourth.vel_ned_m_s[0], fast.vel_ned_m_s + np.array([0, 1.5, 0]),
                               atol=1e-9)


def test_static_cylinders_get_planes_and_braking_fallbacks_are_withheld():
    tree = Cylinder(np.array([5.0, 0.0]), 0.5, z_top_ned_m=-10.0, z_bottom_ned_m=0.0)
    ref = _line([0, 1.2, -2], [10, 1.2, -2], 0.0, 10.0)  # 0.7 m beside the tree
    drifting = _state(1, 4.0, [4.2, 1.0, -2], [1.0, -1.5, 0])  # pushed off, towards it
    clearance = {}
    for shapes in ((tree,), ()):
        w = LocalWorker({1: ref}, SPEC, shapes)
        w.on_state(drifting)
        plan = w.tick()[1]
        clearance[len(shapes)] = float(np.min(tree.signed_distance(plan.trajectory.pos_ned_m)))
    safe = SPEC.vehicle_radius_m + MpcParams().obstacle_margin_m
    assert clearance[0] < safe - 0.2  # without its plane the MPC would cut the corner
    assert clearance[1] >= safe - 0.03
    w.on_state(_state(1, 4.1, [np.nan, 0, -2], [1, 0, 0]))  # a state the MPC cannot use
    assert w.tick() == {}  # the braking fallback is not published
    assert w.stats.fallbacks == 1


def test_batched_tick_publishes_the_per_vehicle_trajectories():
    """Four vehicles in two close rows past a tree, a sphere, a box and a moving ball, in
    closed loop: every tick the batched worker publishes, for the same vehicles, the
    trajectories the per-vehicle worker (``LocalPlanner.step`` each) does."""
    refs = {v: _line([0, 1.1 * v, -3 - 0.3 * (v % 2)], [8, 1.1 * v, -3 - 0.3 * (v % 2)], 0.0, 8.0)
            for v in range(4)}
    shapes = (Cylinder(np.array([3.0, 0.6]), 0.4, z_top_ned_m=-8.0, z_bottom_ned_m=0.0),
              Sphere(np.array([5.0, 2.7, -3.2]), 0.5),
              Box(np.array([6.5, -1.5, -5.0]), np.array([7.5, -0.4, 0.0])))
    workers = [LocalWorker(refs, SPEC, shapes, batched=b) for b in (True, False)]
    model = DoubleIntegrator(0.1)
    x = {v: np.r_[ref.pos_ned_m[0] + [0, 0.05 * v, 0], ref.vel_ned_m_s[0]]
         for v, ref in refs.items()}
    x[4] = np.r_[3.0, 6.0, -3.0, 0.0, 0.0, 0.0]  # another worker's vehicle: a neighbour only
    planned = 0
    for i in range(50):
        t = round(i * 0.1, 10)
        ball = ObstacleState("ball", t, np.array([6.0 - 0.6 * t, 1.6, -3.0]),
                             np.array([-0.6, 0.0, 0.0]), 0.35)
        plans = []
        for w in workers:
            for v, xv in x.items():
                w.on_state(_state(v, t, xv[:3], xv[3:]))
            w.on_obstacle(ball)
            plans.append(w.tick())
        batched, single = plans
        assert list(batched) == list(single)
        for v in single:
            for field in ("t_s", "pos_ned_m", "vel_ned_m_s", "acc_ned_m_s2"):
                np.testing.assert_allclose(getattr(batched[v].trajectory, field),
                                           getattr(single[v].trajectory, field), atol=1e-6)
            x[v] = model.rollout(x[v], single[v].trajectory.acc_ned_m_s2[:1])[1]
        planned += len(single)
    assert planned == 4 * 50
    assert workers[0].stats.plans == workers[1].stats.plans == 200
    assert workers[0].stats.fallbacks == workers[1].stats.fallbacks == 0


@pytest.mark.parametrize("batched", [True, False])
@pytest.mark.parametrize("shape", [
    Cylinder(np.array([5.0, 0.0]), 0.5, z_top_ned_m=-10.0, z_bottom_ned_m=0.0),
    Sphere(np.array([5.0, 0.0, -2.0]), 0.5),
    Box(np.array([4.5, -0.5, -10.0]), np.array([5.5, 0.5, 0.0])),
], ids=["cylinder", "sphere", "box"])
def test_a_static_shape_repels_once(shape, batched):
    """The field's obstacle term at the vehicle equals one shape's repulsion (oracle: the
    field of that shape alone), not twice it (the shape as field + as observation)."""
    pos = np.array([5.0, 1.1, -2.0])  # 0.6 m from each shape's surface, inside the 1 m range
    w = LocalWorker({1: _line([0, 1.1, -2], [10, 1.1, -2], 0.0, 10.0)}, SPEC, (shape,),
                    batched=batched)
    w.on_state(_state(1, 5.0, pos, [1.0, 0, 0]))
    assert 1 in w.tick()
    once = PotentialField(ApfParams()).obstacle_term(pos, [shape])
    assert once[1] > 0.1  # the oracle pushes away (+y), so twice it would differ
    np.testing.assert_allclose(w.planners[1].last_field.obstacle, once, rtol=1e-9, atol=1e-12)


def test_two_workers_keep_a_head_on_pair_separated_in_closed_loop():
    """Each vehicle's reference flies straight through the other's (oracle: they would meet
    at ratio ~0); two workers on their own buses, seeing each other's trajectories and the
    states over the shared in-memory network, keep ratio ≥ 1."""
    refs = {1: _line([-6, 0.05, -3], [6, 0.05, -3], 0.0, 12.0),
            2: _line([6, -0.05, -3], [-6, -0.05, -3], 0.0, 12.0)}
    ref_gap = min(float(SPEC.ratio(refs[1].sample(t).pos_ned_m, refs[2].sample(t).pos_ned_m))
                  for t in np.arange(0, 12, 0.05))
    assert ref_gap < 0.2
    net = MemoryNetwork()
    ground = MemoryBus(net, "f")
    ground.subscribe_trajectories()
    workers = []
    for v in refs:
        bus = MemoryBus(net, "f")
        for sub in (bus.subscribe_states, bus.subscribe_obstacles, bus.subscribe_trajectories):
            sub()
        workers.append((LocalWorker({v: refs[v]}, SPEC), bus))
    dt = 0.1
    model = DoubleIntegrator(dt)
    x = {v: np.r_[ref.pos_ned_m[0], ref.vel_ned_m_s[0]] for v, ref in refs.items()}
    worst = math.inf
    for i in range(int(13 / dt)):
        t = i * dt
        for v in refs:
            ground.publish_state(_state(v, t, x[v][:3], x[v][3:]))
        for w, bus in workers:
            w.update(bus.latest_states(), bus.latest_obstacles(), bus.latest_trajectories())
            for v, plan in w.tick().items():
                bus.publish_trajectory(v, plan.trajectory)
        trajs = ground.latest_trajectories()
        for v in refs:
            traj = trajs[v] if trajs[v].t_start_s == t else refs[v]
            x[v] = model.rollout(x[v], traj.acc_ned_m_s2[:1])[1]
        worst = min(worst, float(SPEC.ratio(x[1][:3], x[2][:3])))
    assert worst >= 1.0  # the spec's bar (measured 1.12)
    # 1 s after the references stop (13 s vs 12 s) on a 10 Hz double integrator, each is still
    # settling onto its end point from the swerve: measured 0.173 m (deterministic, 3 runs,
    # 2026-12-18); the 0.3 m bar is under 2x that, so it stays.
    np.testing.assert_allclose(x[1][:3], [6, 0.05, -3], atol=0.3)
    np.testing.assert_allclose(x[2][:3], [-6, -0.05, -3], atol=0.3)
    assert all(w.stats.fallbacks == 0 for w, _ in workers)


# ------------------------------------------------------------ the report
def test_flight_report_matches_brute_force():
    rng = np.random.default_rng(4)
    t = np.arange(30) * 0.1
    pos = rng.uniform([-3, -3, -4], [3, 3, -0.5], size=(30, 5, 3))
    pos[7, 2] = np.nan  # an unknown position is skipped
    tree = Cylinder(np.array([0.0, 0.0]), 0.5, z_top_ned_m=-10.0, z_bottom_ned_m=0.0)
    ball = MovingObstacle("ball", 0.5, np.array([[-3.0, 0, -2], [3.0, 0, -2]]), 2.0,
                          PathMode.PINGPONG)
    world = World(Bounds(np.array([-5.0, -5, -10]), np.array([5.0, 5, 0])), (tree,), (ball,))
    rep = flight_report(t, pos, SPEC, world, obstacle_offset_s=1.0, moving_from_s=0.5, chunk=7)
    sep = contact = static = moving = math.inf
    for i in range(len(t)):
        for a in range(5):
            pa = pos[i, a]
            if np.any(np.isnan(pa)):
                continue
            static = min(static, float(tree.signed_distance(pa[None])[0]))
            if t[i] >= 0.5:
                c = ball.position_at(t[i] - 1.0)
                moving = min(moving, float(np.linalg.norm(pa - c)) - 0.5)
            for b in range(a + 1, 5):
                pb = pos[i, b]
                if np.any(np.isnan(pb)):
                    continue
                dh, dz = np.hypot(*(pa - pb)[:2]), abs(pa[2] - pb[2])
                sep = min(sep, max(dh / 0.8, dz / 1.5))
                contact = min(contact, max(dh / 0.5, dz / 1.5))
    assert rep["min_separation_ratio"] == pytest.approx(sep)
    assert rep["min_contact_ratio"] == pytest.approx(contact)
    assert rep["min_static_clearance_m"] == pytest.approx(static)
    assert rep["min_moving_clearance_m"] == pytest.approx(moving)


def test_obstacles_run_on_the_mission_clock():
    ball = MovingObstacle("ball", 0.5, np.array([[0.0, 0, -2], [10.0, 0, -2]]), 1.0,
                          PathMode.STOP)
    o = observe(ball, 12.0, offset_s=10.0)
    assert o.t_s == 12.0
    np.testing.assert_allclose(o.pos_ned_m, [2.0, 0, -2])
    np.testing.assert_allclose(o.vel_ned_m_s, [1.0, 0, 0], atol=1e-6)


# ------------------------------------------------------------ ids
@given(st.lists(st.integers(1, 200), min_size=1, max_size=60, unique=True), st.integers(1, 8))
def test_split_ids_covers_every_id_once_in_balanced_groups(ids, count):
    groups = split_ids(ids, count)
    assert sorted(v for g in groups for v in g) == sorted(ids)
    assert len(groups) == min(count, len(ids))
    sizes = [len(g) for g in groups]
    assert max(sizes) - min(sizes) <= 1


def test_parse_ids():
    assert parse_ids("1-3,7") == [1, 2, 3, 7]
    for bad in ("", "a", "0-2", "1,1", "3-x"):
        with pytest.raises(UserError, match="--vehicles"):
            parse_ids(bad)


@pytest.mark.parametrize(("extra", "message"), [
    (["--plan", "/nonexistent.npz", "--vehicles", "1-2"], "not a readable plan file"),
    (["--vehicles", "1-9"], r"\[5, 6, 7, 8, 9\] are not sysids"),
    (["--vehicles", "1", "--rate", "0"], r"--rate 0.0: must be in \(0, 100\] Hz"),
    (["--vehicles", "1", "--connect", "tcp/bad"], "connect endpoint 'tcp/bad' is not"),
])
def test_gcs_worker_bad_input_is_one_line(tmp_path, capsys, monkeypatch, extra, message):
    from gcs.cli import main

    plan = tmp_path / "plan.npz"
    save_references(plan, {1: Trajectory.hold(0.0, np.zeros(3), 10.0)})
    monkeypatch.setattr("sys.stdin", io.StringIO('{"offset_s": 0}\n'))
    scenario = str(Path(__file__).resolve().parents[2] / "scenarios" / "hello4.toml")
    args = ["worker", scenario, "--plan", str(plan), *extra]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert re.search(message, err)
