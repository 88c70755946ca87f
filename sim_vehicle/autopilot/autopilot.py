"""One vehicle's MAVLink behaviour: the dispatch table of received messages and the telemetry.

Transport-free: received messages come in with the sender's address, and everything to send
is queued in ``outbox`` as (frame bytes, address or None = every peer); the endpoint moves the
bytes. Messages addressed to another system are ignored (PX4 would answer a COMMAND for
another system with FAILED; in a swarm that shares ports that would confuse ground stations).

Each message is handled under its own guard: a handler that raises (a value no check foresaw)
is logged in one line and counted (``Counters.handler_errors``), a command gets a FAILED
COMMAND_ACK, and the process flies on — one datagram never ends every vehicle it runs.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sim_vehicle.autopilot import commands
from sim_vehicle.autopilot.battery import BatteryModel
from sim_vehicle.autopilot.commander import CRITICAL, Commander, Control
from sim_vehicle.autopilot.geo import GeoOrigin
from sim_vehicle.autopilot.mav import Codec, mavlink
from sim_vehicle.autopilot.messages import BUILDERS, VehicleView, statustext_chunks
from sim_vehicle.autopilot.parameters import ParamSetStatus, ParamStore, param_specs
from sim_vehicle.autopilot.px4_modes import decode_set_mode_message
from sim_vehicle.autopilot.setpoints import Attitude, SetpointStatus, decode_local_ned
from sim_vehicle.autopilot.telemetry import LinkMode, TelemetryScheduler
from sim_vehicle.core import VehicleSnapshot
from sim_vehicle.params import AirframeParams

M = mavlink
Peer = tuple[str, int]
log = logging.getLogger(__name__)
_COMMANDS = (M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT)


@dataclass(frozen=True)
class VehicleConfig:
    """Identity and frames of one vehicle."""

    instance: int
    home_ned_m: np.ndarray  # spawn point in the fleet frame
    geo: GeoOrigin = field(default_factory=GeoOrigin)
    own_origin: bool = False  # local frame starts at the spawn point (as a booted PX4)
    link_mode: LinkMode = LinkMode.ONBOARD

    @property
    def sysid(self) -> int:
        return self.instance + 1

    @property
    def local_origin_ned_m(self) -> np.ndarray:
        return np.array(self.home_ned_m, float) if self.own_origin else np.zeros(3)


@dataclass
class Counters:
    """What the vehicle received and did with it (for the process stats)."""

    received: Counter = field(default_factory=Counter)  # by message type
    ignored_other_system: int = 0
    setpoints: Counter = field(default_factory=Counter)  # by SetpointStatus name
    handler_errors: int = 0  # messages whose handler raised (logged, dropped)


class Autopilot:
    """PX4-like MAVLink behaviour of one vehicle."""

    def __init__(self, config: VehicleConfig, airframe: AirframeParams,
                 boot: VehicleSnapshot, t0_s: float) -> None:
        self.config = config
        self.codec = Codec(config.sysid)
        self.params = ParamStore(param_specs(airframe.limits))
        self.commander = Commander(self.params, config.home_ned_m, config.geo.alt_amsl_m, boot)
        self.scheduler = TelemetryScheduler(config.link_mode, t0_s)
        self.battery = BatteryModel(airframe.battery)
        self.omega_max_rad_s = airframe.omega_max_rad_s
        self.outbox: list[tuple[bytes, Peer | None]] = []
        self.counters = Counters()
        self.view: VehicleView | None = None
        self._statustext_id = 0
        self._last_reject_text_t: dict[SetpointStatus, float] = {}
        self._dispatch: dict[int, Callable[[M.MAVLink_message, Peer, float], None]] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._on_heartbeat,
            M.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command_long,
            M.MAVLINK_MSG_ID_COMMAND_INT: self._on_command_int,
            M.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode,
            M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: self._on_setpoint,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_param_request_list,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._on_param_request_read,
            M.MAVLINK_MSG_ID_PARAM_SET: self._on_param_set,
            M.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync,
            M.MAVLINK_MSG_ID_PING: self._on_ping,
        }
        self.tick(t0_s, boot)

    # --- output -----------------------------------------------------------------------
    def send(self, msg: M.MAVLink_message, to: Peer | None = None) -> None:
        """Queue ``msg`` for one peer, or for every peer (None)."""
        self.outbox.append((self.codec.pack(msg), to))

    def say(self, severity: int, text: str) -> None:
        """STATUSTEXT to every peer."""
        self._statustext_id = self._statustext_id % 65535 + 1
        for msg in statustext_chunks(self.codec.mav, severity, text, self._statustext_id):
            self.send(msg)

    def _flush_commander_texts(self) -> None:
        texts = self.commander.texts
        while texts:
            self.say(*texts.popleft())

    # --- input ------------------------------------------------------------------------
    def handle(self, msg: M.MAVLink_message, sender: Peer, t_s: float) -> None:
        """React to one received message (at simulated time t_s)."""
        if msg.get_srcSystem() == self.codec.sysid and msg.get_srcComponent() == self.codec.compid:
            return  # our own echo
        kind = msg.get_type()
        self.counters.received[kind] += 1
        handler = self._dispatch.get(msg.get_msgId())
        if handler is None:
            return
        try:
            handler(msg, sender, t_s)
        except Exception as exc:  # one bad message must not end the process
            self._handler_failed(msg, sender, exc)
        self._flush_commander_texts()

    def _handler_failed(self, msg: M.MAVLink_message, sender: Peer, exc: Exception) -> None:
        """Log and count a handler's exception; a command is answered FAILED."""
        self.counters.handler_errors += 1
        log.warning("sysid %d: %s from %s:%d dropped: %s: %s", self.codec.sysid,
                    msg.get_type(), sender[0], sender[1], type(exc).__name__, exc)
        if msg.get_msgId() in _COMMANDS:
            self._ack(msg.command, M.MAV_RESULT_FAILED, msg, sender)

    def _for_us(self, msg: M.MAVLink_message) -> bool:
        ok = (msg.target_system in (0, self.codec.sysid)
              and getattr(msg, "target_component", 0) in (0, self.codec.compid))
        if not ok:
            self.counters.ignored_other_system += 1
        return ok

    def _on_heartbeat(self, msg: M.MAVLink_heartbeat_message, sender: Peer, t_s: float) -> None:
        if msg.type == M.MAV_TYPE_GCS:
            self.commander.on_gcs_heartbeat(t_s)

    def _ack(self, command: int, result: int, msg: M.MAVLink_message, sender: Peer) -> None:
        self.send(self.codec.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(),
                                                    msg.get_srcComponent()), sender)

    def _on_command_long(self, msg: M.MAVLink_command_long_message, sender: Peer,
                         t_s: float) -> None:
        if self._for_us(msg):
            cmd = commands.from_command_long(msg, sender, t_s)
            self._ack(cmd.command, commands.run(self, cmd), msg, sender)

    def _on_command_int(self, msg: M.MAVLink_command_int_message, sender: Peer,
                        t_s: float) -> None:
        if self._for_us(msg):
            cmd = commands.from_command_int(msg, sender, t_s)
            self._ack(cmd.command, commands.run(self, cmd), msg, sender)

    def _on_set_mode(self, msg: M.MAVLink_set_mode_message, sender: Peer, t_s: float) -> None:
        if msg.target_system != self.codec.sysid:
            self.counters.ignored_other_system += 1
            return
        # PX4 turns SET_MODE into DO_SET_MODE and acknowledges that command.
        result = commands.apply_mode_decode(
            self, decode_set_mode_message(msg.base_mode, msg.custom_mode), t_s)
        self._ack(M.MAV_CMD_DO_SET_MODE, result, msg, sender)

    def _on_setpoint(self, msg: M.MAVLink_set_position_target_local_ned_message, sender: Peer,
                     t_s: float) -> None:
        snap = self.view.snap if self.view is not None else None
        att = Attitude(snap.roll_rad, snap.pitch_rad, snap.yaw_rad) if snap else Attitude(0, 0, 0)
        out = decode_local_ned(msg, self.codec.sysid, self.codec.compid, att,
                               self.config.local_origin_ned_m)
        self.counters.setpoints[out.status.name] += 1
        if out.status is SetpointStatus.ACCEPTED:
            self.commander.on_setpoint(out.target, t_s)
            return
        if out.status is SetpointStatus.NOT_FOR_US:
            self.counters.ignored_other_system += 1
            return
        last = self._last_reject_text_t.get(out.status, -math.inf)
        if t_s - last >= 1.0:  # one STATUSTEXT per second and kind; every one is counted
            self._last_reject_text_t[out.status] = t_s
            n = self.counters.setpoints[out.status.name]
            self.say(CRITICAL, f"Setpoint rejected: {_reject_reason(out)} ({n})")

    # --- parameters ---------------------------------------------------------------------
    def _param_value(self, name: str) -> M.MAVLink_param_value_message:
        spec = self.params.spec(name)
        return self.codec.mav.param_value_encode(name.encode(), self.params.wire_value(name),
                                                 int(spec.kind), len(self.params),
                                                 self.params.index_of(name))

    def _on_param_request_list(self, msg: M.MAVLink_param_request_list_message, sender: Peer,
                               t_s: float) -> None:
        if self._for_us(msg):
            for spec in self.params:
                self.send(self._param_value(spec.name), sender)

    def _on_param_request_read(self, msg: M.MAVLink_param_request_read_message, sender: Peer,
                               t_s: float) -> None:
        if not self._for_us(msg):
            return
        name = self.params.name_at(msg.param_index) if msg.param_index >= 0 else _text(
            msg.param_id)
        if name is not None and self.params.spec(name) is not None:
            self.send(self._param_value(name), sender)

    def _on_param_set(self, msg: M.MAVLink_param_set_message, sender: Peer, t_s: float) -> None:
        if not self._for_us(msg):
            return
        name = _text(msg.param_id)
        result = self.params.set_from_wire(name, msg.param_value, msg.param_type)
        if result.status is ParamSetStatus.OK:
            self.send(self._param_value(name))  # PX4 broadcasts the new value
            return
        if result.status is ParamSetStatus.UNKNOWN:
            self.say(CRITICAL, f"[pm] unknown param: {name}")
            return
        self.say(CRITICAL, f"[pm] {result.status.value}: {result.detail}")
        self.send(self._param_value(name), sender)  # the unchanged value

    # --- small services -------------------------------------------------------------------
    def _on_timesync(self, msg: M.MAVLink_timesync_message, sender: Peer, t_s: float) -> None:
        if msg.tc1 == 0:  # a request: answer with our (simulated) time in ns
            self.send(self.codec.mav.timesync_encode(int(t_s * 1e9), msg.ts1), sender)

    def _on_ping(self, msg: M.MAVLink_ping_message, sender: Peer, t_s: float) -> None:
        if msg.target_system == 0:  # a request
            self.send(self.codec.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                                 msg.get_srcComponent()), sender)

    # --- periodic ---------------------------------------------------------------------
    def tick(self, t_s: float, snap: VehicleSnapshot) -> Control:
        """Run the commander on a fresh snapshot and queue the telemetry that is due."""
        battery = self.battery.state(snap.energy_j, snap.rotor_power_w)
        control = self.commander.update(t_s, snap, battery.remaining_frac)
        self.view = VehicleView(self.codec.mav, t_s, snap, self.commander, battery,
                                self.config.local_origin_ned_m, self.config.geo, control.target,
                                self.omega_max_rad_s)
        self._flush_commander_texts()
        for msg_id in self.scheduler.due(t_s):
            self.send(BUILDERS[msg_id](self.view))
        return control


def _reject_reason(out) -> str:
    """Short STATUSTEXT reason for a rejected SET_POSITION_TARGET_LOCAL_NED."""
    if out.status is SetpointStatus.NON_FINITE:
        return f"non-finite {out.detail}"
    if out.status is SetpointStatus.UNSUPPORTED_FRAME:
        return f"{out.detail} unsupported"
    if out.status is SetpointStatus.NOTHING_GIVEN:
        return f"invalid {out.detail}"
    return out.status.value


def _text(value: bytes | str) -> str:
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    return value.split("\x00", 1)[0]
