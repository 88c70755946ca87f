"""Preflight logic with injected values: the serial rate budget and the failsafe policy.
(run_preflight on the link is exercised against sim-vehicle processes in
test_link_integration_fleet.py.) Budget: < 2 s."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.link.mavlink_env import mavlink
from gcs.link.preflight import (
    DEFAULT_NEEDS,
    BudgetError,
    FailsafePolicy,
    PolicyAction,
    PreflightRefused,
    StreamNeed,
    Verdict,
    budget_rates,
    budgets_for,
    evaluate_failsafe,
    frame_bytes,
    link_bytes_per_s,
)

POS = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
ATT = mavlink.MAVLINK_MSG_ID_ATTITUDE


def test_frame_sizes_are_mavlink2_frames_packed_by_pymavlink():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = mavlink.MAVLink_local_position_ned_message(1, 1.5, 2.5, -3.5, 0.1, 0.2, 0.3)
    # pymavlink trims trailing zero bytes of the payload; a message without zeros is full size.
    assert len(msg.pack(mav)) == frame_bytes(POS) == 40
    assert frame_bytes(mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED) == 65


def test_one_vehicle_at_50hz_does_not_fit_57600_baud_and_is_scaled_down():
    needs = (StreamNeed(POS, 50.0, 4.0), StreamNeed(ATT, 50.0, 1.0))
    full = link_bytes_per_s({POS: 50.0, ATT: 50.0}, 50.0, 1)
    assert full > 57600 / 10  # the claim: 50 Hz fills a 57600-baud radio
    budget = budget_rates(needs, 50.0, 1, 57600)
    assert budget.scale < 1.0
    assert budget.bytes_per_s <= budget.capacity_bytes_per_s == pytest.approx(0.8 * 5760)
    assert budget.bytes_per_s > 0.99 * budget.capacity_bytes_per_s  # uses what there is
    assert budget.rates_hz[POS] < 50.0
    assert "scaled" in budget.describe()
    assert "LOCAL_POSITION_NED" in budget.describe()


def test_wanted_rates_kept_on_fast_links_and_udp():
    udp = budget_rates(DEFAULT_NEEDS, 20.0, 100, None)
    assert udp.scale == 1.0
    assert math.isinf(udp.capacity_bytes_per_s)
    assert udp.rates_hz == {n.msg_id: n.rate_hz for n in DEFAULT_NEEDS}
    fast = budget_rates(DEFAULT_NEEDS, 20.0, 1, 921600)
    assert fast.scale == 1.0
    assert fast.setpoint_hz == 20.0


def test_too_many_vehicles_for_the_radio_is_an_error_naming_the_numbers():
    with pytest.raises(BudgetError, match=r"30 vehicle\(s\) on 57600 baud"):
        budget_rates(DEFAULT_NEEDS, 20.0, 30, 57600)


@settings(max_examples=60, deadline=None)
@given(vehicles=st.integers(1, 8), baud=st.sampled_from([19200, 57600, 115200, 460800]),
       sp=st.floats(2.0, 50.0))
def test_budget_fits_and_respects_floors_whenever_it_answers(vehicles, baud, sp):
    try:
        b = budget_rates(DEFAULT_NEEDS, sp, vehicles, baud)
    except BudgetError:
        floors = {n.msg_id: n.floor_hz for n in DEFAULT_NEEDS}
        assert link_bytes_per_s(floors, 2.0, vehicles) > 0.8 * baud / 10
        return
    assert b.bytes_per_s <= b.capacity_bytes_per_s + 1e-6
    for n in DEFAULT_NEEDS:
        assert n.floor_hz <= b.rates_hz[n.msg_id] <= n.rate_hz
    assert 2.0 <= b.setpoint_hz <= sp


def test_px4_defaults_of_the_sim_violate_the_swarm_policy():
    # The sim's (and PX4's) defaults: COM_OBL_RC_ACT 0 (Position, needs RC), NAV_DLL_ACT 0 (off).
    values = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0, "NAV_DLL_ACT": 0, "COM_DL_LOSS_T": 10}
    findings = evaluate_failsafe(3, "px4", values, FailsafePolicy())
    verdicts = {f.param: f.verdict for f in findings}
    assert verdicts == {"COM_OF_LOSS_T": Verdict.OK, "COM_OBL_RC_ACT": Verdict.VIOLATION,
                        "NAV_DLL_ACT": Verdict.VIOLATION, "COM_DL_LOSS_T": Verdict.OK}
    refused = PreflightRefused([f for f in findings if f.verdict is Verdict.VIOLATION])
    assert "vehicle 3: COM_OBL_RC_ACT = 0" in str(refused)
    assert "one of [4, 5] (4 Land, 5 Hold)" in str(refused)


def test_px4_good_values_pass_and_unreadable_is_reported():
    good = {"COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": 5, "NAV_DLL_ACT": 3, "COM_DL_LOSS_T": 5}
    assert {f.verdict for f in evaluate_failsafe(1, "px4", good, FailsafePolicy())} == {
        Verdict.OK}
    slow = dict(good, COM_OF_LOSS_T=2.5, NAV_DLL_ACT=None)
    verdicts = {f.param: f.verdict for f in evaluate_failsafe(1, "px4", slow, FailsafePolicy())}
    assert verdicts["COM_OF_LOSS_T"] is Verdict.VIOLATION
    assert verdicts["NAV_DLL_ACT"] is Verdict.UNREADABLE


@pytest.mark.parametrize(("autopilot", "param", "hover_codes", "land_code"), [
    ("px4", "NAV_DLL_ACT", (0, 1, 2), 3),  # off (hover), Hold, Return
    ("ardupilot", "FS_GCS_ENABLE", (0, 1, 4, 7), 5),  # off, RTL, SmartRTL, Brake-or-Land
])
def test_link_loss_must_end_on_the_ground(autopilot, param, hover_codes, land_code):
    # docs/failsafe.md: a lost ground station ends in Land, never an endless hover or a return.
    policy = FailsafePolicy()
    rule = {r.name: r for r in policy.rules(autopilot)}[param]
    assert rule.wanted == land_code
    assert rule.allowed(land_code)
    for code in hover_codes:
        assert not rule.allowed(code)
    # ... and the offboard (guided) loss keeps a hold, so the ground station can resume.
    if autopilot == "px4":
        assert {r.name: r for r in policy.rules("px4")}["COM_OBL_RC_ACT"].wanted == 5


def test_ardupilot_rules_and_a_custom_policy():
    policy = FailsafePolicy(action=PolicyAction.WARN, offboard_loss_max_s=3.0)
    values = {"FS_GCS_ENABLE": 1, "FS_GCS_TIMEOUT": 5.0, "GUID_TIMEOUT": 3.0}  # 1 = RTL
    verdicts = {f.param: f.verdict for f in evaluate_failsafe(2, "ardupilot", values, policy)}
    assert verdicts == {"FS_GCS_ENABLE": Verdict.VIOLATION, "FS_GCS_TIMEOUT": Verdict.OK,
                        "GUID_TIMEOUT": Verdict.OK}
    wanted = {r.name: r.wanted for r in policy.rules("ardupilot")}
    assert wanted["FS_GCS_ENABLE"] == 5  # land
    with pytest.raises(ValueError, match="no failsafe rules"):
        policy.rules("inav")


def test_budgets_per_link_url_use_the_baud_in_the_url():
    budgets = budgets_for({"/dev/ttyUSB0:57600": 2, "udpin:0.0.0.0:14550": 50}, 20.0)
    radio = budgets["/dev/ttyUSB0:57600"]
    assert radio.scale < 1.0
    assert radio.setpoint_hz < 20.0
    assert budgets["udpin:0.0.0.0:14550"].scale == 1.0
