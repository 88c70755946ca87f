"""``--failsafe set`` against a scripted PX4-like MAVLink peer over loopback UDP that accepts,
refuses, clamps or ignores a PARAM_SET: preflight refuses to fly (PreflightSetFailed naming the
parameter, the wanted and the read-back value) unless every failsafe ends within the policy.

The peer is bare pymavlink on a socket (tests/gcs/link_testing.py) with its own parameter
store; PX4 INT32 values travel bytewise in PARAM_VALUE's float, encoded here with struct.
The policy is spelled out (not the defaults, which are the mission's choice).
"""

from __future__ import annotations

import asyncio
import logging
import struct

from link_testing import RawPeer, run

from gcs.errors import UserError
from gcs.link import GroundLink, LinkConfig
from gcs.link.commands import RetryPolicy
from gcs.link.mavlink_env import mavlink
from gcs.link.preflight import (
    FailsafePolicy,
    PolicyAction,
    PreflightSetFailed,
    Verdict,
    run_preflight,
)

INT32, REAL32 = mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_REAL32
FAST = RetryPolicy(attempts=2, timeout_s=0.15)
POLICY = FailsafePolicy(action=PolicyAction.SET, offboard_loss_max_s=1.0, link_loss_max_s=10.0,
                        px4_offboard_loss_actions=(5, 4), px4_link_loss_actions=(1, 3))
# Every value breaks POLICY: COM_OF_LOSS_T > 1 s, RC action 0 (Position), NAV_DLL_ACT 0 (off),
# COM_DL_LOSS_T > 10 s.
START = {"COM_OF_LOSS_T": (5.0, REAL32), "COM_OBL_RC_ACT": (0, INT32),
         "NAV_DLL_ACT": (0, INT32), "COM_DL_LOSS_T": (30, INT32)}


def _wire(value: float, kind: int) -> float:
    """PX4's PARAM_VALUE float: INT32 copied bytewise, REAL32 as float32."""
    if kind == INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return value


def _unwire(wire: float, kind: int) -> float:
    if kind == INT32:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return struct.unpack("<f", struct.pack("<f", wire))[0]


class ParamPeer:
    """A PX4-like vehicle (sysid 1): HEARTBEATs, ACKs every command, serves PARAM_REQUEST_READ;
    PARAM_SET per ``on_set[name]``: "accept", "refuse" (answers the old value), a number
    (clamps to it) or "silent" (never answers)."""

    def __init__(self, on_set: dict[str, object]) -> None:
        self.peer = RawPeer(1)
        self.values = {k: v for k, (v, _) in START.items()}
        self.kinds = {k: t for k, (_, t) in START.items()}
        self.on_set = on_set
        self.sets: list[tuple[str, float]] = []

    def _value(self, name: str) -> mavlink.MAVLink_message:
        kind = self.kinds[name]
        return mavlink.MAVLink_param_value_message(name.encode(), _wire(self.values[name], kind),
                                                   kind, len(self.values),
                                                   list(self.values).index(name))

    def answer(self, msg) -> list:
        kind = msg.get_type()
        if kind == "COMMAND_LONG":
            return [mavlink.MAVLink_command_ack_message(msg.command, 0, 0, 0, 255, 190)]
        if kind == "PARAM_REQUEST_READ" and msg.param_id in self.values:
            return [self._value(msg.param_id)]
        if kind != "PARAM_SET" or msg.param_id not in self.values:
            return []
        name = msg.param_id
        wanted = _unwire(msg.param_value, msg.param_type)
        self.sets.append((name, wanted))
        rule = self.on_set.get(name, "accept")
        if rule == "silent":
            return []
        if rule == "accept":
            self.values[name] = wanted
        elif rule != "refuse":
            self.values[name] = float(rule)  # clamped
        return [self._value(name)]

    async def serve(self, to) -> None:
        n = 0
        while True:
            if n % 20 == 0:
                self.peer.heartbeat(to)
            for msg in self.peer.drain():
                for reply in self.answer(msg):
                    self.peer.send(reply, to)
            n += 1
            await asyncio.sleep(0.005)


def preflight(on_set: dict[str, object], policy: FailsafePolicy = POLICY):
    """(report or exception, peer) of run_preflight(policy) against a ParamPeer."""

    async def scenario():
        link = GroundLink(LinkConfig(connections=("udpin:127.0.0.1:0",), retry=FAST,
                                     autopilot="px4"))
        await link.start()
        peer = ParamPeer(on_set)
        task = asyncio.create_task(peer.serve(link.network.transports[0].local_address))
        try:
            await link.wait_for_vehicles(sysids=[1], timeout_s=5)
            try:
                return await run_preflight(link, [1], policy), peer
            except UserError as exc:
                return exc, peer
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            await link.close()
            peer.peer.close()

    return run(scenario(), timeout_s=20)


def test_accepted_sets_are_corrected_and_confirmed_on_the_vehicle():
    report, peer = preflight({})
    assert not isinstance(report, Exception), report
    assert not report.set_failures
    assert {f.param: (f.verdict, f.value) for f in report.findings} == {
        "COM_OF_LOSS_T": (Verdict.CORRECTED, 1.0), "COM_OBL_RC_ACT": (Verdict.CORRECTED, 5),
        "NAV_DLL_ACT": (Verdict.CORRECTED, 1), "COM_DL_LOSS_T": (Verdict.CORRECTED, 10)}
    assert peer.values == {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 5, "NAV_DLL_ACT": 1,
                           "COM_DL_LOSS_T": 10}


def test_a_refused_set_stops_preflight_naming_wanted_and_read_back():
    err, peer = preflight({"COM_OBL_RC_ACT": "refuse"})
    assert isinstance(err, PreflightSetFailed), err
    assert [(f.sysid, f.param, f.wanted, f.read_back) for f in err.failures] \
        == [(1, "COM_OBL_RC_ACT", 5, 0)]
    assert "vehicle 1: COM_OBL_RC_ACT wanted 5, reads 0" in str(err)
    assert "\n" not in str(err)
    assert peer.values["NAV_DLL_ACT"] == 1  # the other parameters were still set


def test_a_clamp_outside_the_policy_stops_preflight():
    err, _ = preflight({"COM_DL_LOSS_T": 15})  # wanted 10 s, the vehicle keeps 15 s
    assert isinstance(err, PreflightSetFailed), err
    assert [(f.param, f.wanted, f.read_back) for f in err.failures] == [("COM_DL_LOSS_T", 10, 15)]
    assert "COM_DL_LOSS_T wanted 10, reads 15" in str(err)


def test_a_clamp_within_the_policy_is_kept_with_a_warning(caplog):
    with caplog.at_level(logging.WARNING, logger="gcs.link.preflight"):
        report, _ = preflight({"COM_OF_LOSS_T": 0.5})  # wanted 1 s, 0.5 s is within (0, 1]
    assert not isinstance(report, Exception), report
    found = {f.param: (f.verdict, f.value) for f in report.findings}
    assert found["COM_OF_LOSS_T"] == (Verdict.CORRECTED, 0.5)
    assert any("COM_OF_LOSS_T set to 1 reads 0.5" in r.getMessage() for r in caplog.records)


def test_an_unanswered_set_stops_preflight():
    err, peer = preflight({"NAV_DLL_ACT": "silent"})
    assert isinstance(err, PreflightSetFailed), err
    assert [(f.param, f.wanted, f.read_back) for f in err.failures] == [("NAV_DLL_ACT", 1, None)]
    assert "NAV_DLL_ACT wanted 1, no confirmed value" in str(err)
    assert peer.sets.count(("NAV_DLL_ACT", 1.0)) == FAST.attempts  # it was tried again


def test_warn_never_sets():
    """Control: under WARN no PARAM_SET goes out, so nothing above is a side effect."""
    warn = FailsafePolicy(action=PolicyAction.WARN, offboard_loss_max_s=1.0,
                          link_loss_max_s=10.0)
    report, peer = preflight({}, warn)
    assert peer.sets == []
    assert {f.verdict for f in report.findings} == {Verdict.VIOLATION}
