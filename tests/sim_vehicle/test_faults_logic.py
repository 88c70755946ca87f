"""Pure logic of the fault inputs (sim_vehicle/faults.py) and of the orphan exit rule
(sim_vehicle/lifetime.py): no sockets, simulated times given. Budget < 3 s."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim_vehicle.faults import FaultRequestError, VehicleFaults, parse_request
from sim_vehicle.lifetime import DONE_LINGER_SIM_S, OrphanError, OrphanRule

PEER = ("127.0.0.1", 20000)


def faults() -> VehicleFaults:
    return VehicleFaults(3, np.random.default_rng([0, 3]))


def req(**fields) -> bytes:
    return json.dumps(fields).encode()


@settings(max_examples=60, deadline=None)
@given(delay_s=st.floats(0.01, 2.0), gaps=st.lists(st.floats(0.0, 0.3), min_size=1,
                                                    max_size=40))
def test_delay_never_releases_early_and_keeps_the_order(delay_s, gaps):
    f = faults()
    f.apply({"op": "delay", "instance": 3, "delay_s": delay_s, "duration_s": 1e9}, 0.0)
    sent, out, t = [], [], 0.0
    for k, gap in enumerate(gaps):
        t += gap
        sent.append((t, k))
        out += [(t, d) for d, _ in f.outbound(t, bytes([k]), PEER)]
        out += [(t, d) for d, _ in f.release_out(t)]
    out += [(t + delay_s, d) for d, _ in f.release_out(t + delay_s)]
    assert [d[0] for _, d in out] == list(range(len(gaps)))  # all, in order
    for (t_sent, _), (t_out, _) in zip(sent, out, strict=True):
        assert t_out >= t_sent + delay_s - 1e-9  # never early


def test_silence_blocks_both_ways_until_its_end_and_clear_ends_it():
    f = faults()
    f.apply({"op": "silence", "instance": 3, "duration_s": 3.0}, 10.0)
    assert f.outbound(12.9, b"x", PEER) == []
    assert f.inbound(12.9, b"x", PEER) == []
    assert f.outbound(13.0, b"y", PEER) == [(b"y", PEER)]
    f.apply({"op": "silence", "instance": 3, "duration_s": 3.0}, 20.0)
    f.apply({"op": "clear", "instance": 3}, 21.0)
    assert f.inbound(21.0, b"z", PEER) == [(b"z", PEER)]
    assert (f.dropped_out, f.dropped_in) == (1, 1)


def test_kill_is_final():
    f = faults()
    f.apply({"op": "kill", "instance": 3}, 0.0)
    assert f.outbound(1e6, b"x", PEER) == []
    with pytest.raises(FaultRequestError, match="instance 3: was killed"):
        f.apply({"op": "clear", "instance": 3}, 1.0)


def test_drop_share_is_seeded_and_near_its_share():
    # 20000 draws at 0.3: sd = sqrt(0.3 * 0.7 / 20000) = 0.0032; bound 4 sd.
    a, b = faults(), faults()
    for f in (a, b):
        f.apply({"op": "drop", "instance": 3, "share": 0.3, "duration_s": 100.0}, 0.0)
    kept_a = [bool(a.outbound(1.0, b"x", PEER)) for _ in range(20000)]
    kept_b = [bool(b.outbound(1.0, b"x", PEER)) for _ in range(20000)]
    assert kept_a == kept_b  # same seed, same draws
    assert abs(kept_a.count(False) / 20000 - 0.3) <= 4 * math.sqrt(0.3 * 0.7 / 20000)
    assert a.outbound(100.0, b"x", PEER) == [(b"x", PEER)]  # the duration is over


def _outcome(data: bytes) -> tuple[dict | None, str]:
    try:
        return parse_request(data, {3}), ""
    except FaultRequestError as exc:
        return None, str(exc)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(st.binary(max_size=64), st.dictionaries(
    st.sampled_from(["op", "instance", "duration_s", "share", "delay_s", "x"]),
    st.one_of(st.none(), st.booleans(), st.integers(-5, 5), st.floats(allow_nan=True),
              st.text(max_size=5), st.sampled_from(["silence", "kill", "drop", "delay",
                                                    "clear"])), max_size=5).map(
    lambda d: json.dumps(d).encode())))
def test_any_datagram_is_either_a_valid_request_or_a_named_error(data):
    out, error = _outcome(data)
    if out is None:
        assert " = " in error or error.startswith("not a JSON object"), error
        return
    assert out["instance"] == 3
    for name in ("duration_s", "delay_s", "share"):
        if name in out:
            assert math.isfinite(out[name])
            assert out[name] >= 0


def test_request_errors_name_the_field_and_value():
    with pytest.raises(FaultRequestError, match=r"share = 1\.5"):
        parse_request(req(op="drop", instance=3, share=1.5, duration_s=1), {3})
    with pytest.raises(FaultRequestError, match=r"instance = True"):
        parse_request(req(op="kill", instance=True), {3})
    with pytest.raises(FaultRequestError, match=r"delay_s = 31"):
        parse_request(req(op="delay", instance=3, delay_s=31, duration_s=1), {3})


class Host:
    """A stand-in for VehicleHost's three queries."""

    def __init__(self) -> None:
        self.t, self.done, self.gcs = 0.0, False, -math.inf

    def sim_time_s(self) -> float:
        return self.t

    def vehicles_done(self) -> bool:
        return self.done

    def last_gcs_heartbeat_s(self) -> float:
        return max(0.0, self.gcs)  # the start counts as heard


def step(rule: OrphanRule, host: Host, t: float) -> bool:
    host.t = t
    rule._next_check_wall_s = -math.inf  # the wall-time rate limit is not under test here
    return rule.done(host)


def test_orphan_rule_waits_for_silence_and_disarmed_vehicles_then_lingers():
    rule, host = OrphanRule.from_options(10.0, 300.0), Host()
    host.gcs = 5.0
    assert not step(rule, host, 14.0)
    assert not step(rule, host, 16.0)  # silent 11 s but still flying
    host.done = True
    assert not step(rule, host, 17.0)  # disarmed, not yet for DONE_LINGER_SIM_S
    assert step(rule, host, 17.0 + DONE_LINGER_SIM_S)
    assert "every vehicle disarmed" in rule.reason


def test_orphan_rule_exits_at_the_bound_while_armed_and_never_when_off():
    rule, host = OrphanRule.from_options(10.0, 300.0), Host()
    assert not step(rule, host, 300.0)
    assert step(rule, host, 300.1)
    assert "--exit-without-gcs-max 300" in rule.reason
    off = OrphanRule.from_options(None, 300.0)
    assert not step(off, Host(), 1e9)
    with pytest.raises(OrphanError, match="--exit-without-gcs-max 5"):
        OrphanRule.from_options(10.0, 5.0)
    with pytest.raises(OrphanError, match="--exit-without-gcs -1"):
        OrphanRule.from_options(-1.0, 300.0)
