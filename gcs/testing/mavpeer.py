"""A scripted MAVLink peer on the in-memory network: bare pymavlink framing, nothing of
gcs.link's routing or codec (it is the independent side of a link test).

The peer answers synchronously: a reply rule registered with :meth:`MemoryPeer.reply`
runs when a datagram arrives, so a reply leaves at the same virtual instant the request
arrived (plus the network's latency). Everything the peer receives is kept with its arrival
time in :attr:`MemoryPeer.inbox`.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from gcs.link.mavlink_env import mavlink
from gcs.testing.memnet import Addr, MemoryEndpoint, MemoryNetwork

Rule = Callable[[mavlink.MAVLink_message], Iterable[mavlink.MAVLink_message]]


@dataclass(frozen=True)
class Received:
    """One message the peer received: loop time of arrival (s), the message, its source."""

    t_s: float
    msg: mavlink.MAVLink_message
    src: Addr


class MemoryPeer(asyncio.DatagramProtocol):
    """A MAVLink endpoint speaking as ``sysid``/``compid`` on a :class:`MemoryNetwork`."""

    def __init__(self, network: MemoryNetwork, sysid: int, compid: int = 1,
                 address: Addr = ("127.0.0.1", 0)) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self.inbox: list[Received] = []
        self._rules: list[tuple[Rule, Addr | None]] = []
        self._waiters: list[tuple[Callable[[], bool], asyncio.Future]] = []
        self._tasks: list[asyncio.Task] = []
        self.endpoint: MemoryEndpoint = network.bind(self, address)

    @property
    def sysid(self) -> int:
        return self.mav.srcSystem

    @property
    def address(self) -> Addr:
        return self.endpoint.address

    # ------------------------------------------------------------ sending
    def pack(self, msg: mavlink.MAVLink_message) -> bytes:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return bytes(buf)

    def send(self, msg: mavlink.MAVLink_message, to: Addr) -> None:
        self.endpoint.sendto(self.pack(msg), to)

    def heartbeat(self, to: Addr, autopilot: int = mavlink.MAV_AUTOPILOT_PX4,
                  base_mode: int = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                  custom_mode: int = 0) -> None:
        self.send(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, autopilot, base_mode, custom_mode,
            mavlink.MAV_STATE_STANDBY, 3), to)

    def every(self, period_s: float, send: Callable[[], None]) -> asyncio.Task:
        """Call ``send()`` now and every ``period_s`` loop seconds (absolute grid) until
        :meth:`close` or :meth:`stop`; the task is returned."""

        async def loop_body() -> None:
            loop = asyncio.get_running_loop()
            next_s = loop.time()
            while True:
                send()
                next_s += period_s
                await asyncio.sleep(max(0.0, next_s - loop.time()))

        task = asyncio.get_running_loop().create_task(loop_body())
        self._tasks.append(task)
        return task

    def stop(self) -> None:
        """Stop every periodic sender (the peer goes silent; it still receives)."""
        for task in self._tasks:
            task.cancel()
        self._tasks.clear()

    # ------------------------------------------------------------ receiving
    def reply(self, rule: Rule, to: Addr | None = None) -> None:
        """On each message received, send every message ``rule(msg)`` returns (to ``to``,
        default: back to the sender)."""
        self._rules.append((rule, to))

    def datagram_received(self, data: bytes, addr: Any) -> None:
        now = asyncio.get_running_loop().time()
        src = (addr[0], addr[1])
        for msg in self._parser.parse_buffer(data) or []:
            self.inbox.append(Received(now, msg, src))
            for rule, to in self._rules:
                for answer in rule(msg):
                    self.send(answer, to or src)
        for check, future in list(self._waiters):
            if not future.done() and check():
                future.set_result(None)

    def of_type(self, msg_type: str) -> list[Received]:
        """Everything received of ``msg_type`` (e.g. "COMMAND_LONG"), in arrival order."""
        return [r for r in self.inbox if r.msg.get_type() == msg_type]

    async def wait_for(self, msg_type: str, count: int = 1,
                       timeout_s: float = 5.0) -> list[Received]:
        """Wait (loop time) until ``count`` messages of ``msg_type`` have arrived."""

        def enough() -> bool:
            return len(self.of_type(msg_type)) >= count

        if not enough():
            future = asyncio.get_running_loop().create_future()
            entry = (enough, future)
            self._waiters.append(entry)
            try:
                await asyncio.wait_for(future, timeout_s)
            except TimeoutError:
                raise TimeoutError(f"peer {self.sysid}: {msg_type} x{count} not received "
                                   f"in {timeout_s} s") from None
            finally:
                self._waiters.remove(entry)
        return self.of_type(msg_type)

    def close(self) -> None:
        self.stop()
        self.endpoint.close()
