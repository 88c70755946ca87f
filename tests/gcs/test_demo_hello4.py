"""The headline chain on hello4, end to end, as a user runs it: ``gcs fly`` plans the mission
(SIPP), starts real sim processes, the real link, a real Zenoh router on loopback and two
``gcs worker`` processes (real OSQP MPC + APF), flies, lands — checked from its JSON summary
and its tlog.

No-collision criterion asserted (flown telemetry, every pair, every 50 ms sample):
* physical: ``min_contact_ratio ≥ 1`` — horizontally ≥ 2 × vehicle radius (0.5 m, rotors do
  not touch) or, closer than that, ≥ vertical_m (1.5 m) apart (downwash); strict, no tolerance;
* the separation spec: ``min_separation_ratio ≥ 1.0`` — the planner's 0.8 m / 1.5 m rule, no
  tolerance (hello4 flies at about 1.22; test_fly_cli asserts the same on the same path);
* clearance ≥ vehicle radius from every static obstacle, and from every moving obstacle at
  the sample's time on the mission clock.

Budget: < 70 s (the mission's 40 s of real-time flight plus start-up; test_fly_cli's bounds).
"""

import pytest

from tests.gcs.test_fly_cli import (
    MISSION_WALL_S,
    SLOT_TOL_M,
    STARTUP_WALL_S,
    check_hello4_flown,
    fly_with_tlog,
    pid_gone,
    scenario_copy,
)

pytestmark = pytest.mark.integration


def test_hello4_planned_mission_through_workers_end_to_end(tmp_path, instances):
    path = scenario_copy(tmp_path, instances.take(4))
    tlog = tmp_path / "demo.tlog"
    summary, wall = fly_with_tlog(path, tlog, timeout_s=150, stderr_tail=3000)
    assert summary["status"] == "ok"
    assert summary["landed"] is True
    assert summary["setpoints_refused"] == 0
    planned = summary["planned"]
    assert planned["bus_endpoint"].startswith("tcp/127.0.0.1:")  # for a remote worker's bridge
    assert planned["plan"]["min_separation_ratio"] >= 1.0  # verified before flying
    flight = planned["flight"]
    assert flight["samples"] > 400  # 20 Hz over the whole flight
    assert flight["min_contact_ratio"] >= 1.0
    assert flight["min_separation_ratio"] >= 1.0
    radius = 0.25
    assert flight["min_static_clearance_m"] >= radius
    assert flight["min_moving_clearance_m"] >= radius
    # The workers flew it: most setpoints came from their MPC trajectories, few fallbacks.
    assert planned["setpoints_from_workers"] > 0.5
    stats = planned["worker_stats"]
    assert len(stats) == 2
    assert all(s["event"] == "stopped" for s in stats)
    assert sum(s["fallbacks"] for s in stats) <= 0.05 * sum(s["plans"] for s in stats)
    assert all(pid_gone(p) for p in [summary["sim_pid"], *planned["worker_pids"]])
    assert sum(p["wall_s"] for p in summary["phases"]) < MISSION_WALL_S
    assert wall < MISSION_WALL_S + STARTUP_WALL_S

    # Every vehicle reached its slot and its waypoint (fixed assignment: vehicle k → k),
    # landed below the waypoint set and is disarmed — from the tlog's telemetry.
    check_hello4_flown(path, tlog, SLOT_TOL_M)
    errors = {p["name"]: p["max_error_m"] for p in summary["phases"] if p["max_error_m"]}
    assert errors.keys() == {"arch", "beyond"}
    assert max(errors.values()) < SLOT_TOL_M  # the project's slot bar (test_fly_cli)
