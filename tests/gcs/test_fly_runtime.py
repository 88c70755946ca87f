"""Pure parts of gcs fly's runtime: minimum-jerk straight legs in step (limits, endpoints,
Hermite sampling vs the analytic curve, the in-step property), the leg checker, landing-spot
planning (hypothesis: every pair separated, preferred spots kept when free) and the Ctrl-C
latch. Budget: < 5 s."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.mission.launch import balanced_per_process
from gcs.model.geometry import Box
from gcs.model.separation import SeparationSpec
from gcs.model.world import Bounds, World
from gcs.runtime.legs import StraightLinePlanner, check_leg, leg_duration_s, min_jerk
from gcs.runtime.operator import (
    SPOT_MARGIN_M,
    InterruptLatch,
    Press,
    plan_landing_spots,
)

SEP = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)


def test_min_jerk_derivatives_match_finite_differences():
    tau = np.linspace(0.0, 1.0, 2001)
    s, ds, dds = min_jerk(tau)
    assert s[0] == 0.0
    assert s[-1] == pytest.approx(1.0)
    np.testing.assert_allclose(np.gradient(s, tau)[5:-5], ds[5:-5], atol=1e-5)
    np.testing.assert_allclose(np.gradient(ds, tau)[5:-5], dds[5:-5], atol=1e-4)
    assert ds.max() == pytest.approx(1.875, rel=1e-4)
    assert np.abs(dds).max() == pytest.approx(10 / np.sqrt(3), rel=1e-3)


def test_legs_keep_limits_end_together_and_hold_the_goal():
    planner = StraightLinePlanner(vmax_m_s=2.0, amax_m_s2=1.5, knot_s=0.1)
    starts = {1: np.zeros(3), 2: np.array([0.0, 2.0, -1.0]), 3: np.array([5.0, 5.0, -2.0])}
    goals = {1: np.array([8.0, 0.0, -3.0]), 2: np.array([0.0, 2.0, -1.0]),
             3: np.array([5.0, 7.0, -2.0])}
    refs = planner.plan(100.0, starts, goals)
    ends = {float(r.t_s[-2]) for r in refs.values()}
    assert len(ends) == 1  # every vehicle arrives at the same time
    end = ends.pop()
    assert end - 100.0 == pytest.approx(leg_duration_s(np.array([np.sqrt(73), 0, 2]), 2.0, 1.5))
    t = np.linspace(100.0, end, 1500)
    for s, ref in refs.items():
        np.testing.assert_allclose(ref.sample(100.0).pos_ned_m, starts[s], atol=1e-12)
        np.testing.assert_allclose(ref.sample(end).pos_ned_m, goals[s], atol=1e-12)
        late = ref.sample(end + 600.0)
        np.testing.assert_allclose(late.pos_ned_m, goals[s], atol=1e-12)
        np.testing.assert_allclose(late.vel_ned_m_s, 0.0, atol=1e-12)
        assert not ref.expired(end + 600.0)
        speeds = np.linalg.norm([ref.sample(x).vel_ned_m_s for x in t], axis=1)
        accs = np.linalg.norm([ref.sample(x).acc_ned_m_s2 for x in t], axis=1)
        assert speeds.max() <= 2.0 + 1e-9
        assert accs.max() <= 1.5 + 1e-6
    # Hermite sampling between knots follows the analytic minimum-jerk curve (< 1 mm).
    s_exact, _, _ = min_jerk((t - 100.0) / (end - 100.0))
    exact = starts[1] + s_exact[:, None] * (goals[1] - starts[1])
    sampled = refs[1].positions_at(t)
    assert np.abs(sampled - exact).max() < 1e-3


@settings(max_examples=40)
@given(st.lists(st.tuples(*[st.floats(-10, 10)] * 6), min_size=2, max_size=5))
def test_in_step_legs_differences_move_on_straight_segments(pairs):
    starts = {k: np.array(p[:3]) for k, p in enumerate(pairs)}
    goals = {k: np.array(p[3:]) for k, p in enumerate(pairs)}
    refs = StraightLinePlanner(3.0, 3.0).plan(0.0, starts, goals)
    t_end = float(refs[0].t_s[-2])
    for t in np.linspace(0.0, t_end, 7):
        p = {k: r.sample(t).pos_ned_m for k, r in refs.items()}
        sigma = None
        for k in p:
            span = goals[k] - starts[k]
            if np.linalg.norm(span) > 1e-6:  # every mover is at the same fraction σ
                here = float(np.dot(p[k] - starts[k], span) / np.dot(span, span))
                sigma = here if sigma is None else sigma
                assert here == pytest.approx(sigma, abs=1e-3)
                np.testing.assert_allclose(p[k], starts[k] + here * span, atol=1e-3)


def test_check_leg_catches_a_swap_and_an_obstacle_and_passes_parallel_legs():
    a = {1: np.array([0.0, 0.0, -3.0]), 2: np.array([0.0, 4.0, -3.0])}
    swap = {1: a[2], 2: a[1]}
    bad = check_leg(a, swap, SEP)
    assert bad.min_ratio < 0.1
    assert bad.pair == (1, 2)
    assert "vehicles 1 and 2" in bad.problem(SEP)
    parallel = {s: p + np.array([6.0, 0.0, 0.0]) for s, p in a.items()}
    assert check_leg(a, parallel, SEP).min_ratio == pytest.approx(4.0 / 0.8)
    world = World(Bounds([-10, -10, -8], [10, 10, 0]), (Box([2.5, -1, -5], [3.5, 1, 0]),))
    blocked = check_leg(a, parallel, SEP, world)
    assert blocked.min_clearance_m < 0
    assert "obstacle" in blocked.problem(SEP)


def test_landing_spots_below_when_free_and_stacked_vehicles_spread():
    # Vehicle 0 hovers 1.6 m above vehicle 1 (vertically separated, horizontally together).
    pos = np.array([[0.0, 0.0, -4.6], [0.0, 0.0, -3.0], [5.0, 5.0, -3.0]])
    spots = plan_landing_spots(pos, SEP)
    np.testing.assert_allclose(spots[1], [0, 0, 0])  # the lower one lands straight below
    np.testing.assert_allclose(spots[2], [5, 5, 0])
    assert np.hypot(*spots[0][:2]) == pytest.approx(SEP.horizontal_m + SPOT_MARGIN_M)


@settings(max_examples=60)
@given(st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-6, -1)),
                min_size=1, max_size=12))
def test_landing_spots_are_pairwise_separated_and_move_only_when_needed(points):
    pos = np.array(points, float)
    spots = plan_landing_spots(pos, SEP)
    gap = SEP.horizontal_m + SPOT_MARGIN_M
    assert np.all(spots[:, 2] == 0.0)
    for i in range(len(pos)):
        for j in range(i + 1, len(pos)):
            assert np.hypot(*(spots[i, :2] - spots[j, :2])) >= gap - 1e-9
    lowest = int(np.argmax(pos[:, 2]))
    np.testing.assert_allclose(spots[lowest, :2], pos[lowest, :2])  # first choice is free


def test_preferred_spots_are_used_when_free():
    pos = np.array([[0.0, 0.0, -3.0], [0.0, 0.5, -3.0]])
    preferred = np.array([[2.0, 2.0], [4.0, 2.0]])
    np.testing.assert_allclose(plan_landing_spots(pos, SEP, preferred)[:, :2], preferred)


def test_ctrl_c_latch_holds_then_lands_then_ignores():
    latch = InterruptLatch()
    assert [latch.press() for _ in range(4)] == [Press.HOLD, Press.LAND, Press.IGNORED,
                                                 Press.IGNORED]


@pytest.mark.integration
def test_supervisor_reports_a_fleet_that_cannot_start_in_one_line_and_leaves_nothing(
        instances):
    import socket

    from gcs.clock import SharedClock
    from gcs.runtime.supervisor import FleetLaunch, SimStartError, SimSupervisor

    first = instances.take(2)
    taken = 30000 + first + 1  # the second vehicle's bind port (docs/sim_vehicle.md, i > 9)
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", taken))
    sup = SimSupervisor(FleetLaunch(2, first, np.array([[0.0, 0, 0], [0, 2, 0]]), 2),
                        SharedClock())
    try:
        with pytest.raises(SimStartError, match=rf"{taken} .* already in use") as err:
            sup.start(timeout_s=20)
        assert "\n" not in str(err.value)
        assert not sup.alive()  # stopped, nothing left running
    finally:
        sup.stop()
        blocker.close()


@settings(max_examples=200)
@given(st.integers(1, 2000), st.integers(1, 60))
def test_sim_processes_are_the_fewest_that_fit_and_evenly_filled(count, most):
    per = balanced_per_process(count, most)
    processes = -(-count // per)
    assert per <= most
    assert processes == -(-count // most)  # no more processes than needed
    # Evenly filled: ``per`` is the least that fits count into that many processes, so every
    # process but the last is full and the last one is short by fewer than `processes`.
    assert per * processes >= count > (per - 1) * processes
    sizes = [min(per, count - k * per) for k in range(processes)]
    assert sum(sizes) == count
    assert min(sizes) >= 1
    assert max(sizes) - min(sizes) < processes  # 27 → 14 + 13, not 25 + 2


def test_sim_processes_balanced_examples():
    assert [balanced_per_process(n) for n in (1, 25, 26, 27, 50, 51, 100)] == [
        1, 25, 13, 14, 25, 17, 25]
    assert balanced_per_process(10, 4) == 4  # 4 + 4 + 2: three processes either way


def test_own_origin_converts_frames_with_and_without_our_simulator():
    """--own-origin means the vehicles report in the frame they booted in: the link converts
    with per-vehicle offsets whether or not gcs fly started them (with --no-sim it used to be
    dropped, and real vehicles' positions went unconverted)."""
    from pathlib import Path

    from gcs.config import load_scenario
    from gcs.link import FrameMode
    from gcs.mission.launch import SIM_ORIGIN, FlightOptions, link_config, rate_budgets

    sc = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "hello4.toml")
    for no_sim in (False, True):
        opts = FlightOptions(no_sim=no_sim, own_origin=True)
        cfg = link_config(sc, opts, rate_budgets(sc, opts))
        assert cfg.frame_mode is FrameMode.FROM_HOME
        assert cfg.fleet_origin == (None if no_sim else SIM_ORIGIN)
    opts = FlightOptions(no_sim=True)
    assert link_config(sc, opts, rate_budgets(sc, opts)).frame_mode is FrameMode.SHARED
