"""COMMAND_LONG / COMMAND_INT handlers: one function per MAV_CMD, each returns a MAV_RESULT.

COMMAND_INT is mapped as PX4's MavlinkReceiver does: x, y (1e7 degrees) -> param5, param6 in
degrees, z -> param7 (the frame field is not looked at, as in PX4). Results follow PX4's
Commander and MavlinkReceiver (see docs/sim_vehicle.md for the table); anything not listed is
UNSUPPORTED.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from sim_vehicle.autopilot.commander import CRITICAL, INFO
from sim_vehicle.autopilot.mav import mavlink
from sim_vehicle.autopilot.messages import BUILDERS, FAILURE_UNITS
from sim_vehicle.autopilot.px4_modes import (
    ModeDecodeStatus,
    NavState,
    decode_do_set_mode,
)

if TYPE_CHECKING:
    from sim_vehicle.autopilot.autopilot import Autopilot, Peer

M = mavlink
ARM_FORCE_CODE = 21196


@dataclass(frozen=True)
class Command:
    """A command with PX4's vehicle_command layout (param5/6 as degrees for COMMAND_INT)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    sender: Peer
    t_s: float

    def p(self, k: int) -> float:
        """param k (1-based)."""
        return float(self.params[k - 1])


Handler = Callable[["Autopilot", Command], int]


def _arm_disarm(ap: Autopilot, cmd: Command) -> int:
    action = cmd.p(1)
    if not math.isfinite(action) or round(action) not in (0, 1):
        ap.say(CRITICAL, f"Unsupported ARM_DISARM param: {action:.3f}")
        return M.MAV_RESULT_UNSUPPORTED
    forced = math.isfinite(cmd.p(2)) and round(cmd.p(2)) == ARM_FORCE_CODE
    if round(action) == 1:
        return ap.commander.request_arm(cmd.t_s)  # PX4 runs the checks even when forced
    return ap.commander.request_disarm(forced, cmd.t_s)


def _takeoff(ap: Autopilot, cmd: Command) -> int:
    return ap.commander.request_takeoff(cmd.p(7), cmd.t_s)


def _land(ap: Autopilot, cmd: Command) -> int:
    result = ap.commander.request_mode(NavState.AUTO_LAND, cmd.t_s)
    if result == M.MAV_RESULT_ACCEPTED:
        ap.say(INFO, "Landing at current position")
    return result


def _return_to_launch(ap: Autopilot, cmd: Command) -> int:
    result = ap.commander.request_mode(NavState.AUTO_RTL, cmd.t_s)
    if result == M.MAV_RESULT_ACCEPTED:
        ap.say(INFO, "Returning to launch")
    return result


def _set_mode(ap: Autopilot, cmd: Command) -> int:
    return apply_mode_decode(ap, decode_do_set_mode(cmd.p(1), cmd.p(2), cmd.p(3)), cmd.t_s)


def apply_mode_decode(ap: Autopilot, decoded, t_s: float) -> int:
    """Shared by DO_SET_MODE and the SET_MODE message."""
    if decoded.status is ModeDecodeStatus.NO_CHANGE:
        return M.MAV_RESULT_ACCEPTED  # PX4: nothing to change is not an error
    if decoded.status is ModeDecodeStatus.UNKNOWN_AUTO_SUB:
        ap.say(CRITICAL, "Unsupported auto mode")
        return M.MAV_RESULT_TEMPORARILY_REJECTED
    if decoded.status is ModeDecodeStatus.UNKNOWN_MAIN:
        ap.say(CRITICAL, "Unsupported mode")
        return M.MAV_RESULT_DENIED
    return ap.commander.request_mode(decoded.nav_state, t_s)


MAX_MESSAGE_ID = 0xFFFFFF  # MAVLink 2 message ids are 24-bit
MAX_INTERVAL_MSG_ID = 0xFFFF  # MESSAGE_INTERVAL.message_id is a uint16


def _message_id(value: float) -> int:
    """PX4's ``(int)(param + 0.5f)``; -1 for NaN, infinities and ids MAVLink cannot carry."""
    if not math.isfinite(value) or not -0.5 <= value < MAX_MESSAGE_ID + 0.5:
        return -1
    return int(value + 0.5)


def _set_message_interval(ap: Autopilot, cmd: Command) -> int:
    ok = ap.scheduler.set_interval_us(_message_id(cmd.p(1)), cmd.p(2), cmd.t_s)
    return M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_FAILED


def _get_message_interval(ap: Autopilot, cmd: Command) -> int:
    msg_id = _message_id(cmd.p(1))
    if not 0 <= msg_id <= MAX_INTERVAL_MSG_ID:
        return M.MAV_RESULT_DENIED  # no MESSAGE_INTERVAL can name it: nothing is sent
    if not ap.scheduler.can_stream(msg_id):
        interval_us = 0  # MESSAGE_INTERVAL: 0 = not available
    else:
        interval = ap.scheduler.interval_s(msg_id)
        interval_us = -1 if interval is None else round(interval * 1e6)
    ap.send(ap.codec.mav.message_interval_encode(msg_id, interval_us), cmd.sender)
    return M.MAV_RESULT_ACCEPTED


def _request_message(ap: Autopilot, cmd: Command) -> int:
    return _send_once(ap, _message_id(cmd.p(1)), cmd.sender)


def _send_once(ap: Autopilot, msg_id: int, to: Peer) -> int:
    if msg_id not in BUILDERS or ap.view is None:
        return M.MAV_RESULT_DENIED  # PX4 handle_request_message_command: not sent -> DENIED
    ap.send(BUILDERS[msg_id](ap.view), to)
    return M.MAV_RESULT_ACCEPTED


def _request_autopilot_capabilities(ap: Autopilot, cmd: Command) -> int:
    return _send_once(ap, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, cmd.sender)


def _get_home_position(ap: Autopilot, cmd: Command) -> int:
    return _send_once(ap, M.MAVLINK_MSG_ID_HOME_POSITION, cmd.sender)


def _inject_failure(ap: Autopilot, cmd: Command) -> int:
    if int(ap.params.get("SYS_FAILURE_EN")) != 1:
        ap.say(CRITICAL, "Failure injection disabled (SYS_FAILURE_EN)")
        return M.MAV_RESULT_DENIED
    unit = _message_id(cmd.p(1))
    kind = _message_id(cmd.p(2))
    if unit not in FAILURE_UNITS or kind not in (M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF):
        return M.MAV_RESULT_UNSUPPORTED
    name = FAILURE_UNITS[unit][1]
    if kind == M.FAILURE_TYPE_OFF:
        ap.commander.failures.add(name)
        ap.say(CRITICAL, f"Failure injected: {name} off")
    else:
        ap.commander.failures.discard(name)
        ap.say(INFO, f"Failure cleared: {name}")
    return M.MAV_RESULT_ACCEPTED


HANDLERS: dict[int, Handler] = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: _arm_disarm,
    M.MAV_CMD_NAV_TAKEOFF: _takeoff,
    M.MAV_CMD_NAV_LAND: _land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: _return_to_launch,
    M.MAV_CMD_DO_SET_MODE: _set_mode,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: _set_message_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: _get_message_interval,
    M.MAV_CMD_REQUEST_MESSAGE: _request_message,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _request_autopilot_capabilities,
    M.MAV_CMD_GET_HOME_POSITION: _get_home_position,
    M.MAV_CMD_INJECT_FAILURE: _inject_failure,
}


def from_command_long(msg: M.MAVLink_command_long_message, sender: Peer, t_s: float) -> Command:
    return Command(int(msg.command), (msg.param1, msg.param2, msg.param3, msg.param4,
                                      msg.param5, msg.param6, msg.param7), sender, t_s)


def from_command_int(msg: M.MAVLink_command_int_message, sender: Peer, t_s: float) -> Command:
    return Command(int(msg.command), (msg.param1, msg.param2, msg.param3, msg.param4,
                                      msg.x / 1e7, msg.y / 1e7, msg.z), sender, t_s)


def run(ap: Autopilot, cmd: Command) -> int:
    """The MAV_RESULT for ``cmd`` (UNSUPPORTED for commands without a handler)."""
    handler = HANDLERS.get(cmd.command)
    if handler is None:
        return M.MAV_RESULT_UNSUPPORTED
    return handler(ap, cmd)
