"""Per-vehicle and fleet-wide operations on top of commands, telemetry and the stream.

:class:`Vehicle` is a cheap handle (``link.vehicle(sysid)``): every method is a coroutine
that runs on the link's event loop and raises the typed errors of
:mod:`gcs.link.commands` (``CommandRejected``, ``CommandTimeout``, ``ParamRejected``) or
:class:`WaitTimeout`. :class:`Fleet` runs one operation on many vehicles concurrently
(``asyncio.gather``) and returns a :class:`FleetResult` per sysid instead of stopping at the
first failure.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from gcs.link.autopilots.base import AutopilotProfile, CommandSpec, Intent, ParamSpec, Step
from gcs.link.commands import CommandAccepted, CommandRejected, MavResult, ParamResult
from gcs.link.mavlink_env import mavlink
from gcs.link.stream import Reference
from gcs.link.telemetry import VehicleTelemetry

if TYPE_CHECKING:
    from gcs.link.link import GroundLink

FORCE_DISARM_MAGIC = 21196  # COMPONENT_ARM_DISARM param2: disarm even in flight
OFFBOARD_ATTEMPTS = 4  # switches to offboard tried while the answer is TEMPORARILY_REJECTED


class WaitTimeout(TimeoutError):  # noqa: N818
    """A telemetry condition did not come true in time."""


class Vehicle:
    """Operations on one vehicle (by sysid)."""

    def __init__(self, link: GroundLink, sysid: int) -> None:
        self.link = link
        self.sysid = sysid

    @property
    def profile(self) -> AutopilotProfile:
        return self.link.profile(self.sysid)

    def telemetry(self) -> VehicleTelemetry | None:
        """The latest snapshot (None before the vehicle sent anything)."""
        return self.link.telemetry.snapshot(self.sysid)

    # ------------------------------------------------------------ commands
    async def command(self, spec: CommandSpec) -> CommandAccepted:
        return await self.link.commands.command(self.sysid, spec)

    async def run_steps(self, steps: list[Step]) -> None:
        """Run a profile recipe: parameter sets and commands, in order."""
        for step in steps:
            if isinstance(step, ParamSpec):
                await self.param_set(step.name, step.value, step.param_type)
            else:
                await self.command(step)

    async def arm(self) -> CommandAccepted:
        return await self.command(CommandSpec.of(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))

    async def disarm(self, force: bool = False) -> CommandAccepted:
        """Disarm; ``force`` also in flight (motors stop: the vehicle falls)."""
        magic = FORCE_DISARM_MAGIC if force else 0
        return await self.command(CommandSpec.of(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, magic))

    async def set_mode(self, mode: str) -> CommandAccepted:
        """Switch to a mode by the profile's name ("OFFBOARD", "AUTO.LOITER", "GUIDED")."""
        return await self.command(self.profile.set_mode_command(mode))

    async def takeoff(self, height_m: float) -> None:
        """Take off to ``height_m`` metres above home with the autopilot's own recipe (given
        the home altitude, position and heading from telemetry when known)."""
        telemetry = self.link.telemetry
        site = telemetry.takeoff_site(self.sysid)
        if site is None and telemetry.home(self.sysid) is None:
            await self.request_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
            loop = asyncio.get_running_loop()
            deadline = loop.time() + self.link.commands.retry.timeout_s * 2
            while site is None and loop.time() < deadline:
                await asyncio.sleep(0.02)
                site = telemetry.takeoff_site(self.sysid)
        await self.run_steps(self.profile.takeoff_steps(height_m, site))

    async def land(self) -> None:
        await self.run_steps(self.profile.land_steps())

    async def hold(self) -> None:
        """Autopilot hold (PX4 AUTO.LOITER, ArduCopter BRAKE)."""
        await self.run_steps(self.profile.hold_steps())

    async def start_offboard(self) -> CommandAccepted:
        """Stream first (a hold where it is until a reference arrives), then switch to the
        profile's offboard mode: PX4 accepts OFFBOARD only with a fresh setpoint.

        MAV_RESULT_TEMPORARILY_REJECTED ("valid, but not now: retry later") is what PX4 answers
        while its last setpoint is older than COM_OF_LOSS_T — a vehicle that has just missed
        a few setpoints, e.g. on a lossy link. The switch is tried up to
        :data:`OFFBOARD_ATTEMPTS` times, 3 stream periods apart, while the stream keeps
        sending; any other rejection, or the last one, raises :class:`CommandRejected`."""
        stream = self.link.stream
        if not stream.streaming(self.sysid):
            stream.enable(self.sysid)
            await asyncio.sleep(1.5 * stream.period_s)
        mode = self.profile.mode_name(Intent.OFFBOARD)
        attempt = 1
        while True:
            try:
                return await self.set_mode(mode)
            except CommandRejected as exc:
                if exc.result is not MavResult.TEMPORARILY_REJECTED or \
                        attempt >= OFFBOARD_ATTEMPTS:
                    raise
            attempt += 1
            await asyncio.sleep(3.0 * stream.period_s)

    async def set_message_interval(self, msg_id: int, rate_hz: float) -> CommandAccepted:
        """Ask for ``msg_id`` at ``rate_hz`` (0 = stop it)."""
        if not (math.isfinite(rate_hz) and rate_hz >= 0):
            raise ValueError(f"message rate {rate_hz!r} Hz must be ≥ 0")
        interval_us = -1 if rate_hz == 0 else 1e6 / rate_hz
        return await self.command(
            CommandSpec.of(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us))

    async def request_message(self, msg_id: int) -> CommandAccepted:
        """Ask for one ``msg_id`` (e.g. HOME_POSITION) with REQUEST_MESSAGE."""
        return await self.command(CommandSpec.of(mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id))

    async def param_read(self, name: str) -> ParamResult:
        return await self.link.commands.param_read(self.sysid, name)

    async def param_set(self, name: str, value: float,
                        param_type: int | None = None) -> ParamResult:
        return await self.link.commands.param_set(self.sysid, name, value, param_type)

    # ------------------------------------------------------------ stream
    def set_reference(self, reference: Reference) -> None:
        """Newest reference (fleet frame) for the setpoint stream."""
        self.link.stream.set_reference(self.sysid, reference)

    def set_point(self, pos_ned_m: np.ndarray, yaw_rad: float = math.nan,
                  valid_for_s: float = math.inf) -> None:
        self.link.stream.set_point(self.sysid, pos_ned_m, yaw_rad, valid_for_s)

    # ------------------------------------------------------------ waiting
    async def wait_for(self, condition: Callable[[VehicleTelemetry], bool], timeout_s: float,
                       what: str = "condition", poll_s: float = 0.05) -> VehicleTelemetry:
        """Poll telemetry until ``condition(snapshot)``; :class:`WaitTimeout` otherwise."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            snap = self.telemetry()
            if snap is not None and condition(snap):
                return snap
            if loop.time() >= deadline:
                raise WaitTimeout(f"vehicle {self.sysid}: {what} not met within {timeout_s} s")
            await asyncio.sleep(poll_s)


@dataclass
class FleetResult:
    """Per-sysid outcome of a fleet operation: a value or the exception it raised."""

    outcomes: dict[int, Any] = field(default_factory=dict)

    @property
    def failed(self) -> dict[int, BaseException]:
        return {s: o for s, o in self.outcomes.items() if isinstance(o, BaseException)}

    @property
    def ok(self) -> bool:
        return not self.failed

    def raise_first(self) -> None:
        """Raise the first failure (by sysid), if any."""
        for sysid in sorted(self.failed):
            raise self.failed[sysid]


class Fleet:
    """Many vehicles; each operation runs on all of them at once."""

    def __init__(self, link: GroundLink, sysids: list[int]) -> None:
        self.link = link
        self.sysids = list(sysids)
        self.vehicles = [link.vehicle(s) for s in self.sysids]

    async def run(self, op: Callable[[Vehicle], Awaitable[Any]]) -> FleetResult:
        outcomes = await asyncio.gather(*(op(v) for v in self.vehicles), return_exceptions=True)
        return FleetResult(dict(zip(self.sysids, outcomes, strict=True)))

    async def arm(self) -> FleetResult:
        return await self.run(lambda v: v.arm())

    async def disarm(self, force: bool = False) -> FleetResult:
        return await self.run(lambda v: v.disarm(force))

    async def takeoff(self, height_m: float) -> FleetResult:
        return await self.run(lambda v: v.takeoff(height_m))

    async def land(self) -> FleetResult:
        return await self.run(lambda v: v.land())

    async def hold(self) -> FleetResult:
        return await self.run(lambda v: v.hold())

    async def start_offboard(self) -> FleetResult:
        return await self.run(lambda v: v.start_offboard())

    async def wait_for(self, condition: Callable[[VehicleTelemetry], bool], timeout_s: float,
                       what: str = "condition") -> FleetResult:
        return await self.run(lambda v: v.wait_for(condition, timeout_s, what))
