"""Coalesced datagrams between a real sim Endpoint and a real gcs Network, over loopback UDP.

The vehicle side queues frames of varied sizes (STATUSTEXT of random lengths between
PARAM_VALUEs), flushes once, and sends to two peers: a raw socket, where each datagram is
checked (size, whole frames, greedy packing), and a gcs ``Network`` on ``udpin``, which must
hand every message to its subscribers in the order sent. Budget ~3 s.
"""

from __future__ import annotations

import asyncio
import itertools
import socket
import time

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from gcs.link.codec import MSG_ID_PARAM_VALUE, MSG_ID_STATUSTEXT
from gcs.link.network import Network
from sim_vehicle.autopilot.autopilot import Autopilot, VehicleConfig
from sim_vehicle.autopilot.endpoint import MTU_BYTES, Endpoint
from sim_vehicle.core import VehicleBank
from sim_vehicle.params import load_airframe

AIRFRAME = load_airframe()
SNAPSHOT = VehicleBank(AIRFRAME, np.zeros((1, 3))).snapshot(0)
# Per message: 0 = PARAM_VALUE, 1..50 = a STATUSTEXT of that many characters.
messages = st.lists(st.integers(0, 50), min_size=1, max_size=120)


def _queue(ap: Autopilot, kinds: list[int]) -> list[tuple[str, object]]:
    """Queue one frame per kind; return what the receiver should see, in order."""
    mav = ap.codec.mav
    want = []
    for i, n in enumerate(kinds):
        if n == 0:
            ap.send(mav.param_value_encode(f"P{i}".encode(), float(i), 9, 1000, i))
            want.append(("param", i))
        else:
            text = (f"{i}:" + "x" * n)[:50]
            ap.send(mav.statustext_encode(6, text.encode()))
            want.append(("text", text))
    return want


def _datagrams(sock: socket.socket) -> list[bytes]:
    out = []
    sock.settimeout(0.05)  # loopback: the datagrams were queued before the gcs got them
    while True:
        try:
            out.append(sock.recv(65535))
        except TimeoutError:
            return out


async def _exchange(kinds: list[int]) -> tuple[list, list, list[bytes]]:
    net = Network()
    transport = await net.add("udpin:127.0.0.1:0")
    got: list[tuple[str, object]] = []
    net.subscribe(MSG_ID_PARAM_VALUE, lambda _route, s: got.append(("param", s.index)))
    net.subscribe(MSG_ID_STATUSTEXT, lambda _route, s: got.append(("text", s.text)))
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", 0))
    ap = Autopilot(VehicleConfig(2, np.zeros(3)), AIRFRAME, SNAPSHOT, 0.0)
    ap.outbox.clear()  # only the frames of this test
    ep = Endpoint(ap, ("127.0.0.1", 0), [transport.local_address, raw.getsockname()])
    try:
        want = _queue(ap, kinds)
        ep.flush()
        deadline = time.monotonic() + 2.0
        while len(got) < len(want) and time.monotonic() < deadline:
            await asyncio.sleep(0.005)
        return want, got, await asyncio.to_thread(_datagrams, raw)
    finally:
        ep.close()
        raw.close()
        transport.close()
        await net.close()


@settings(max_examples=25, deadline=None)
@given(messages)
@example([50] * 120)  # ~8.5 kB: seven full datagrams
@example([0, 50, 7] * 40)
def test_gcs_network_receives_every_message_of_coalesced_datagrams_in_order(kinds):
    want, got, datagrams = asyncio.run(_exchange(kinds))
    assert got == want  # every message, in the order queued
    frames = []
    for data in datagrams:
        assert len(data) <= MTU_BYTES
        parser = mavlink.MAVLink(None)
        found = parser.parse_buffer(data) or []
        assert parser.buf_len() == 0  # whole frames only: none split across datagrams
        assert all(m.get_type() != "BAD_DATA" for m in found)
        frames.append([len(m.get_msgbuf()) for m in found])
    assert sum(len(f) for f in frames) == len(kinds)
    # Greedy: a datagram ends only where the next frame would not have fitted.
    for this, nxt in itertools.pairwise(frames):
        assert sum(this) + nxt[0] > MTU_BYTES
    if len(kinds) >= 40:  # 40 frames of >= 25 bytes cannot fit one datagram, and do not
        assert 1 < len(datagrams) < len(kinds) / 4  # leave one by one
