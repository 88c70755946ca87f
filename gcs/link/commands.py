"""Commands with acknowledgement: COMMAND_LONG ↔ COMMAND_ACK, PARAM_* ↔ PARAM_VALUE.

Each request is a coroutine with a deadline. It sends, waits ``retry.timeout_s`` for the
matching answer and resends (COMMAND_LONG ``confirmation`` counts up) until
``retry.attempts`` sends have gone unanswered, then raises :class:`CommandTimeout`
(default 3 × 0.5 s). An ack matches on (target sysid, command) and must be addressed to us
(or broadcast). MAV_RESULT_IN_PROGRESS extends the deadline without resending; ACCEPTED
returns :class:`CommandAccepted`; any other result raises :class:`CommandRejected`.
Requests to one (vehicle, command) are serialised; requests to many vehicles run
concurrently (``asyncio.gather``). Everything runs on the link's event loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum, IntEnum

from gcs.link import codec
from gcs.link.autopilots.base import AutopilotProfile, CommandSpec
from gcs.link.mavlink_env import mavlink
from gcs.link.network import Network, Route
from gcs.link.samples import CommandAck, ParamValue


class MavResult(IntEnum):
    ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
    TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    DENIED = mavlink.MAV_RESULT_DENIED
    UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
    FAILED = mavlink.MAV_RESULT_FAILED
    IN_PROGRESS = mavlink.MAV_RESULT_IN_PROGRESS
    COMMAND_LONG_ONLY = mavlink.MAV_RESULT_COMMAND_LONG_ONLY
    COMMAND_INT_ONLY = mavlink.MAV_RESULT_COMMAND_INT_ONLY
    UNKNOWN = -1

    @classmethod
    def of(cls, value: int) -> MavResult:
        try:
            return cls(value)
        except ValueError:
            return cls.UNKNOWN


class CommandError(Exception):
    """Base of the typed command failures."""


class CommandRejected(CommandError):  # noqa: N818 (the name the API promises)
    """The vehicle answered with a result other than ACCEPTED."""

    def __init__(self, sysid: int, command: int, result: MavResult) -> None:
        super().__init__(f"vehicle {sysid}: command {command} rejected: {result.name}")
        self.sysid, self.command, self.result = sysid, command, result


class CommandTimeout(CommandError):  # noqa: N818
    """No answer after every attempt. ``request`` is a command id or e.g. "PARAM_SET NAME"."""

    def __init__(self, sysid: int, request: int | str, attempts: int, waited_s: float) -> None:
        super().__init__(f"vehicle {sysid}: {request} unanswered after {attempts} attempts "
                         f"({waited_s:.2f} s)")
        self.sysid, self.request, self.attempts, self.waited_s = sysid, request, attempts, waited_s


class ParamRejected(CommandError):  # noqa: N818
    """PARAM_VALUE confirmed a different value than the one set (refused or clamped)."""

    def __init__(self, sysid: int, name: str, requested: float, actual: float) -> None:
        super().__init__(f"vehicle {sysid}: parameter {name} set to {requested!r} "
                         f"but reads {actual!r}")
        self.sysid, self.name, self.requested, self.actual = sysid, name, requested, actual


@dataclass(frozen=True)
class RetryPolicy:
    attempts: int = 3
    timeout_s: float = 0.5  # per attempt, wall-clock seconds

    def __post_init__(self) -> None:
        if self.attempts < 1 or not self.timeout_s > 0:
            raise ValueError(f"retry policy needs attempts ≥ 1 and timeout_s > 0: {self}")


@dataclass(frozen=True)
class CommandAccepted:
    sysid: int
    command: int
    attempts: int


@dataclass(frozen=True)
class ParamResult:
    name: str
    value: float  # decoded with the vehicle's autopilot profile
    param_type: int


class Step(Enum):
    WAIT = "wait"  # keep waiting until the deadline
    RESEND = "resend"
    DONE = "done"
    TIMEOUT = "timeout"


class PendingRequest:
    """Pure retry/deadline state machine of one request (injected wall-clock seconds, no I/O)."""

    def __init__(self, policy: RetryPolicy, now_s: float) -> None:
        self.policy = policy
        self.attempts = 1
        self.started_wall_s = now_s
        self.deadline_wall_s = now_s + policy.timeout_s
        self.result: int | None = None

    def on_answer(self, result: int, now_s: float) -> Step:
        if result == MavResult.IN_PROGRESS:
            self.deadline_wall_s = now_s + self.policy.timeout_s
            return Step.WAIT
        self.result = result
        return Step.DONE

    def on_wakeup(self, now_s: float) -> Step:
        """Called when the wait ends without an answer."""
        if self.result is not None:
            return Step.DONE
        if now_s < self.deadline_wall_s:
            return Step.WAIT
        if self.attempts >= self.policy.attempts:
            return Step.TIMEOUT
        self.attempts += 1
        self.deadline_wall_s = now_s + self.policy.timeout_s
        return Step.RESEND


class CommandClient:
    """Acked requests over a :class:`Network`. ``profile_of(sysid)`` gives the autopilot."""

    def __init__(self, network: Network, profile_of: Callable[[int], AutopilotProfile],
                 retry: RetryPolicy | None = None) -> None:
        self.network = network
        self.profile_of = profile_of
        self.retry = retry or RetryPolicy()
        self._acks: dict[tuple[int, int], Callable[[CommandAck], None]] = {}
        self._params: dict[tuple[int, str], list[Callable[[ParamValue], None]]] = {}
        self._locks: dict[tuple, asyncio.Lock] = {}
        self._param_types: dict[tuple[int, str], int] = {}
        network.subscribe(codec.MSG_ID_COMMAND_ACK, self._on_ack)
        network.subscribe(codec.MSG_ID_PARAM_VALUE, self._on_param)

    def _lock(self, key: tuple) -> asyncio.Lock:
        lock = self._locks.get(key)
        if lock is None:
            lock = self._locks[key] = asyncio.Lock()
        return lock

    # ------------------------------------------------------------ COMMAND_LONG
    def _compid(self, sysid: int, compid: int | None) -> int:
        """The given compid, else the vehicle's autopilot component (1 before it is heard)."""
        if compid is not None:
            return compid
        route = self.network.route(sysid)
        return route.compid if route is not None else 1

    async def command(self, sysid: int, spec: CommandSpec,
                      compid: int | None = None) -> CommandAccepted:
        """Send ``spec`` to (sysid, compid) until acked; raises CommandRejected/Timeout."""
        compid = self._compid(sysid, compid)
        key = (sysid, spec.command)
        async with self._lock(("cmd", *key)):
            now = self.network.monotonic
            pending = PendingRequest(self.retry, now())
            waiter: asyncio.Future = asyncio.get_running_loop().create_future()

            def on_ack(ack: CommandAck) -> None:
                if pending.on_answer(ack.result, now()) is Step.DONE and not waiter.done():
                    waiter.set_result(ack.result)

            self._acks[key] = on_ack
            try:
                self.network.send(codec.encode_command_long(spec, sysid, compid, 0), sysid)
                while True:
                    step = await self._wait(waiter, pending, now)
                    if step is Step.DONE:
                        break
                    if step is Step.TIMEOUT:
                        raise CommandTimeout(sysid, spec.command, pending.attempts,
                                             now() - pending.started_wall_s)
                    if step is Step.RESEND:
                        msg = codec.encode_command_long(spec, sysid, compid, pending.attempts - 1)
                        self.network.send(msg, sysid)
            finally:
                self._acks.pop(key, None)
        result = MavResult.of(pending.result)
        if result is not MavResult.ACCEPTED:
            raise CommandRejected(sysid, spec.command, result)
        return CommandAccepted(sysid, spec.command, pending.attempts)

    @staticmethod
    async def _wait(waiter: asyncio.Future, pending: PendingRequest,
                    now: Callable[[], float]) -> Step:
        """Wait for the answer until the request's deadline (wall seconds of ``now``, the
        network's clock; asyncio waits the difference on the loop's clock, the same one)."""
        if not waiter.done():
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(asyncio.shield(waiter),
                                       max(0.0, pending.deadline_wall_s - now()))
        return pending.on_wakeup(now())

    def _on_ack(self, route: Route, ack: CommandAck) -> None:
        if ack.target_system not in (0, self.network.config.gcs_sysid):
            return  # an ack for another ground station
        on_ack = self._acks.get((route.sysid, ack.command))
        if on_ack is not None:
            on_ack(ack)

    # ------------------------------------------------------------ parameters
    def _on_param(self, route: Route, value: ParamValue) -> None:
        self._param_types[(route.sysid, value.name)] = value.param_type
        for callback in list(self._params.get((route.sysid, value.name), ())):
            callback(value)

    async def _param_exchange(self, sysid: int, name: str, msg,
                              accept: Callable[[ParamValue], bool], what: str) -> ParamValue:
        now = self.network.monotonic
        pending = PendingRequest(self.retry, now())
        waiter: asyncio.Future = asyncio.get_running_loop().create_future()
        seen: list[ParamValue] = []

        def on_value(value: ParamValue) -> None:
            seen.append(value)
            if accept(value) and not waiter.done():
                pending.on_answer(MavResult.ACCEPTED, now())
                waiter.set_result(value)

        callbacks = self._params.setdefault((sysid, name), [])
        callbacks.append(on_value)
        try:
            self.network.send(msg, sysid)
            while True:
                step = await self._wait(waiter, pending, now)
                if step is Step.DONE:
                    return waiter.result()
                if step is Step.TIMEOUT:
                    if seen:
                        return seen[-1]  # answered, but never with the value we wanted
                    raise CommandTimeout(sysid, f"{what} {name}", pending.attempts,
                                         now() - pending.started_wall_s)
                if step is Step.RESEND:
                    self.network.send(msg, sysid)
        finally:
            callbacks.remove(on_value)

    async def param_read(self, sysid: int, name: str, compid: int | None = None) -> ParamResult:
        """Read parameter ``name`` (PARAM_REQUEST_READ → PARAM_VALUE)."""
        compid = self._compid(sysid, compid)
        async with self._lock(("param", sysid, name)):
            msg = codec.encode_param_request_read(name, sysid, compid)
            value = await self._param_exchange(sysid, name, msg, lambda v: True,
                                               "PARAM_REQUEST_READ")
        decoded = self.profile_of(sysid).decode_param(value.wire_value, value.param_type)
        return ParamResult(name, decoded, value.param_type)

    async def param_set(self, sysid: int, name: str, value: float,
                        param_type: int | None = None, compid: int | None = None) -> ParamResult:
        """Set ``name`` and wait for a PARAM_VALUE confirming it; ParamRejected if it differs.

        ``param_type`` (MAV_PARAM_TYPE) defaults to the type the vehicle last reported; if
        none is known the parameter is read first."""
        if not math.isfinite(value):
            raise codec.NonFiniteError(f"parameter {name}: value {value!r} refused")
        compid = self._compid(sysid, compid)
        if param_type is None:
            param_type = self._param_types.get((sysid, name))
            if param_type is None:
                param_type = (await self.param_read(sysid, name, compid)).param_type
        profile = self.profile_of(sysid)
        wire = profile.encode_param(value, param_type)
        want = _float32_bits(wire)
        async with self._lock(("param", sysid, name)):
            msg = codec.encode_param_set(name, wire, param_type, sysid, compid)
            answer = await self._param_exchange(
                sysid, name, msg, lambda v: _float32_bits(v.wire_value) == want, "PARAM_SET")
        actual = profile.decode_param(answer.wire_value, answer.param_type)
        if _float32_bits(answer.wire_value) != want:
            raise ParamRejected(sysid, name, value, actual)
        return ParamResult(name, actual, answer.param_type)


def _float32_bits(x: float) -> bytes:
    """The float32 bit pattern (compares bytewise-encoded integers exactly, NaN patterns too)."""
    return struct.pack("<f", x)
