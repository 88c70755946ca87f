"""Whole missions: hello4 and the 27-vehicle tud27 plan verified end to end, within the
scenario's vmax / amax, and the `gcs plan-mission` command (budget: ~25 s of CPU, most of it
tud27, which is planned twice: at the first tick and at the one its limits ask for)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from gcs.cli import main
from gcs.config import PhaseKind, load_scenario
from gcs.global_planning.multi import mission
from gcs.global_planning.multi.mission import MissionStatus, fast_tick_s, plan_mission
from gcs.global_planning.multi.timing import ROUNDING_PASSES, tick_for

ROOT = Path(__file__).resolve().parents[2]


def _speeds(trajs, dt_s=0.05):
    out = []
    for t in trajs:
        p = t.positions_at(np.arange(t.t_start_s, t.t_end_s, dt_s))
        out.append(np.linalg.norm(np.diff(p, axis=0), axis=1) / dt_s)
    return np.concatenate(out)


def test_hello4_mission_is_verified_and_flies_from_spawn_to_ground():
    sc = load_scenario(ROOT / "scenarios/hello4.toml")
    plan = plan_mission(sc)
    assert plan.status is MissionStatus.VERIFIED
    v = plan.verification
    assert not v.conflicts
    assert v.min_ratio >= 1.0
    assert v.min_clearance_m >= sc.separation.vehicle_radius_m
    assert len(plan.trajectories) == sc.fleet.count
    for k, t in enumerate(plan.trajectories):
        assert np.allclose(t.pos_ned_m[0], sc.fleet.spawn_ned_m[k])
        assert t.pos_ned_m[-1][2] == pytest.approx(0.0)  # landed
    assert _speeds(plan.trajectories).max() <= sc.planning.vmax_m_s * 1.01
    _assert_within_limits(plan, sc)
    assert plan.trajectories[0].t_end_s < 40.0  # hello4 is the CI scenario


def _assert_within_limits(plan, sc):
    """The verifier's per-vehicle maxima respect vmax / amax, and agree with finite
    differences of the flown curve (an independent oracle, sampled at 5 ms)."""
    lim = plan.verification.limits
    assert lim is not None
    assert lim.violations == ()
    assert lim.vmax_m_s == sc.planning.vmax_m_s
    assert lim.amax_m_s2 == sc.planning.amax_m_s2
    assert len(lim.max_acc_m_s2) == sc.fleet.count
    assert max(lim.max_speed_m_s) <= sc.planning.vmax_m_s
    assert max(lim.max_acc_m_s2) <= sc.planning.amax_m_s2
    assert max(lim.max_acc_feedforward_m_s2) <= sc.planning.amax_m_s2
    dt = 0.005
    for k, t in enumerate(plan.trajectories):
        p = t.positions_at(np.arange(t.t_start_s, t.t_end_s, dt))
        v = np.diff(p, axis=0) / dt
        a = np.diff(v, axis=0) / dt
        assert np.linalg.norm(v, axis=1).max() <= lim.max_speed_m_s[k] + 1e-6
        # Second differences straddling a knot average the two sides' accelerations.
        assert np.linalg.norm(a, axis=1).max() <= lim.max_acc_m_s2[k] + 1e-6
        assert np.linalg.norm(a, axis=1).max() >= 0.5 * lim.max_acc_m_s2[k]


def _low_amax(amax_m_s2: float):
    sc = load_scenario(ROOT / "scenarios/hello4.toml")
    return dataclasses.replace(sc, planning=dataclasses.replace(sc.planning,
                                                                amax_m_s2=amax_m_s2))


def test_a_low_amax_is_met_by_re_planning_on_the_predicted_longer_tick():
    sc = _low_amax(0.8)  # hello4's ROUNDED peaks at ~1.2 m/s² on the first tick
    plan = plan_mission(sc)
    first = fast_tick_s(mission.DEFAULT_RESOLUTION_M, sc.planning.vmax_m_s)
    assert plan.status is MissionStatus.VERIFIED
    assert first < plan.tick_s < tick_for(mission.DEFAULT_RESOLUTION_M, sc.planning.vmax_m_s,
                                          sc.planning.amax_m_s2)
    assert any(n.startswith(f"tick {first:.3f} s: rounded exceeds") for n in plan.notes)
    _assert_within_limits(plan, sc)


def test_the_last_tick_is_tick_for_and_keeps_the_limits(monkeypatch):
    monkeypatch.setattr(mission, "TICK_MARGIN", 1e6)  # no predicted tick: straight to the last
    sc = _low_amax(0.5)
    plan = plan_mission(sc)
    assert plan.tick_s == tick_for(mission.DEFAULT_RESOLUTION_M, sc.planning.vmax_m_s, 0.5)
    assert plan.status is MissionStatus.VERIFIED
    _assert_within_limits(plan, sc)


def test_tud27_mission_is_verified_and_forms_the_patterns():
    sc = load_scenario(ROOT / "scenarios/tud27.toml")
    # Sampled every 10 ms the Lipschitz bound between samples proves the spec in continuous
    # time (lower bound 1.048 measured; at 50 ms it was 1.0004, too close to the edge).
    plan = plan_mission(sc, sample_dt_s=0.01)
    assert plan.status is MissionStatus.VERIFIED
    v = plan.verification
    assert len(v.conflicts) == 0
    assert v.min_ratio >= 1.0
    assert v.min_ratio_lower_bound >= 1.0  # the metric cannot dip below 1 between samples
    assert v.min_static_clearance_m >= sc.separation.vehicle_radius_m
    assert v.min_moving_clearance_m >= sc.separation.vehicle_radius_m
    assert not v.out_of_bounds
    _assert_within_limits(plan, sc)
    # During each formation's hold every slot is taken by exactly one vehicle (ROUNDED knots
    # reach the slots ROUNDING_PASSES ticks after the leg's end).
    legs = {leg.target: leg for leg in plan.legs if leg.kind == PhaseKind.FORMATION.value}
    assert set(legs) == {"18", "TUD"}
    for name, leg in legs.items():
        slots = sc.formation(name).slots_ned_m
        t_hold = leg.t_end_s + ROUNDING_PASSES * plan.tick_s
        at = np.array([t.positions_at(np.array([t_hold]))[0] for t in plan.trajectories])
        assert not leg.failed
        assert sorted(leg.slot_of) == list(range(27))
        assert np.allclose(at, slots[list(leg.slot_of)], atol=1e-6)
        assert leg.sum_of_costs >= leg.lower_bound_sum
    # Distinct landing spots on the ground.
    ends = np.array([t.pos_ned_m[-1] for t in plan.trajectories])
    assert np.allclose(ends[:, 2], 0.0)
    gaps = np.linalg.norm(ends[:, None, :2] - ends[None, :, :2], axis=2) + np.eye(27) * 99
    assert gaps.min() >= sc.separation.horizontal_m


def test_plan_mission_cli_writes_plans_verification_and_plot(tmp_path, capsys):
    rc = main(["plan-mission", str(ROOT / "scenarios/hello4.toml"), "--out", str(tmp_path)])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "verified"
    assert summary["verification"]["conflicts"] == 0
    plans = json.loads((tmp_path / "plans.json").read_text())
    assert len(plans["vehicles"]) == 4
    assert len(plans["vehicles"][0]["t_s"]) == len(plans["vehicles"][0]["pos_ned_m"])
    ver = json.loads((tmp_path / "verification.json").read_text())
    assert ver["chosen"]["ok"] is True
    assert (tmp_path / "mission.png").stat().st_size > 10_000


def test_plan_mission_cli_bad_resolution_is_one_line(tmp_path, capsys):
    rc = main(["plan-mission", str(ROOT / "scenarios/hello4.toml"), "--out", str(tmp_path),
               "--resolution", "-1"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "--resolution" in err[0]
    assert "-1" in err[0]
