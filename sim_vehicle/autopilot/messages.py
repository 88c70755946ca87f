"""Builders of the messages the vehicle sends, from one :class:`VehicleView`.

Frames: LOCAL_POSITION_NED / POSITION_TARGET_LOCAL_NED / HOME_POSITION x,y,z are in the
vehicle's local NED frame (the fleet frame, or the spawn point with ``--own-origin``);
GLOBAL_POSITION_INT, HOME_POSITION lat/lon and GPS_GLOBAL_ORIGIN come from the geodetic origin
of the fleet frame. time_boot_ms is simulated time (the fleet clock) in milliseconds.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sim_vehicle.autopilot.battery import BatteryState
from sim_vehicle.autopilot.commander import Commander
from sim_vehicle.autopilot.geo import GeoOrigin
from sim_vehicle.autopilot.mav import mavlink
from sim_vehicle.autopilot.navigator import LandedPhase
from sim_vehicle.core import Target, VehicleSnapshot

Msg = mavlink.MAVLink_message

# PX4 v1.14.0 release, FIRMWARE_VERSION_TYPE_OFFICIAL.
FLIGHT_SW_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
           | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_AHRS
           | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
# MAV_CMD_INJECT_FAILURE units the sim knows -> SYS_STATUS bit and a name.
FAILURE_UNITS = {
    mavlink.FAILURE_UNIT_SENSOR_GYRO: (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO, "gyro"),
    mavlink.FAILURE_UNIT_SENSOR_ACCEL: (mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL, "accel"),
    mavlink.FAILURE_UNIT_SENSOR_MAG: (mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG, "mag"),
    mavlink.FAILURE_UNIT_SENSOR_BARO: (mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE, "baro"),
    mavlink.FAILURE_UNIT_SENSOR_GPS: (mavlink.MAV_SYS_STATUS_SENSOR_GPS, "GPS"),
}


@dataclass
class VehicleView:
    """Everything a message builder may read, for one vehicle at one instant."""

    mav: mavlink.MAVLink
    t_s: float
    snap: VehicleSnapshot
    commander: Commander
    battery: BatteryState
    local_origin_ned_m: np.ndarray  # where local (0,0,0) is in the fleet frame
    geo: GeoOrigin
    target: Target | None
    omega_max_rad_s: float

    @property
    def time_boot_ms(self) -> int:
        return max(0, int(self.t_s * 1000.0)) & 0xFFFFFFFF

    def local(self, fleet_ned_m: np.ndarray) -> np.ndarray:
        return np.asarray(fleet_ned_m, float) - self.local_origin_ned_m


def heartbeat(v: VehicleView) -> Msg:
    c = v.commander
    if not c.armed:
        status = mavlink.MAV_STATE_STANDBY
    elif c.failsafe.value != "none":
        status = mavlink.MAV_STATE_CRITICAL
    else:
        status = mavlink.MAV_STATE_ACTIVE
    return v.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                  c.nav_state.base_mode(c.armed), c.nav_state.custom_mode, status)


def sys_status(v: VehicleView) -> Msg:
    health = SENSORS
    for bit, name in FAILURE_UNITS.values():
        if name in v.commander.failures:
            health &= ~bit
    if v.commander.failures or v.battery.remaining_frac <= v.commander.params.get("BAT_CRIT_THR"):
        health &= ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
    b = v.battery
    return v.mav.sys_status_encode(SENSORS, SENSORS, health, 0, int(b.voltage_v * 1000),
                                   int(b.current_a * 100), round(100 * b.remaining_frac),
                                   0, 0, 0, 0, 0, 0)


def system_time(v: VehicleView) -> Msg:
    return v.mav.system_time_encode(int(time.time() * 1e6), v.time_boot_ms)


def attitude(v: VehicleView) -> Msg:
    s = v.snap
    p, q, r = s.rates_frd_rad_s.tolist()  # Python floats, as float() gives
    return v.mav.attitude_encode(v.time_boot_ms, s.roll_rad, s.pitch_rad, s.yaw_rad, p, q, r)


def quaternion_wxyz(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def attitude_quaternion(v: VehicleView) -> Msg:
    s = v.snap
    w, x, y, z = quaternion_wxyz(s.roll_rad, s.pitch_rad, s.yaw_rad)
    p, q, r = s.rates_frd_rad_s.tolist()
    return v.mav.attitude_quaternion_encode(v.time_boot_ms, w, x, y, z, p, q, r)


def local_position_ned(v: VehicleView) -> Msg:
    x, y, z = v.local(v.snap.pos_ned_m).tolist()
    vx, vy, vz = v.snap.vel_ned_m_s.tolist()
    return v.mav.local_position_ned_encode(v.time_boot_ms, x, y, z, vx, vy, vz)


def _heading_cdeg(yaw_rad: float) -> int:
    return round(math.degrees(yaw_rad) * 100.0) % 36000


def global_position_int(v: VehicleView) -> Msg:
    n, e, d = v.snap.pos_ned_m.tolist()
    lat, lon, alt = v.geo.to_geodetic(n, e, d)
    rel = v.commander.home_ned_m[2] - d
    vn, ve, vd = (round(100.0 * c) for c in v.snap.vel_ned_m_s.tolist())
    return v.mav.global_position_int_encode(v.time_boot_ms, round(lat * 1e7),
                                            round(lon * 1e7), round(alt * 1000),
                                            round(rel * 1000), vn, ve, vd,
                                            _heading_cdeg(v.snap.yaw_rad))


def position_target_local_ned(v: VehicleView) -> Msg:
    t = v.target
    nan3 = np.full(3, np.nan)
    pos = v.local(t.pos_ned_m) if t is not None else nan3
    vel = np.asarray(t.vel_ned_m_s, float) if t is not None else nan3
    acc = np.asarray(t.acc_ned_m_s2, float) if t is not None else nan3
    yaw = float(t.yaw_rad) if t is not None else math.nan
    yaw_rate = float(t.yaw_rate_rad_s) if t is not None else math.nan
    mask = 0
    for k, bit in enumerate((1, 2, 4)):
        mask |= bit if math.isnan(pos[k]) else 0
        mask |= bit << 3 if math.isnan(vel[k]) else 0
        mask |= bit << 6 if math.isnan(acc[k]) else 0
    mask |= mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE if math.isnan(yaw) else 0
    mask |= mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE if math.isnan(yaw_rate) else 0
    vals = [0.0 if math.isnan(x) else float(x) for x in (*pos, *vel, *acc, yaw, yaw_rate)]
    return v.mav.position_target_local_ned_encode(v.time_boot_ms, mavlink.MAV_FRAME_LOCAL_NED,
                                                  mask, *vals)


def altitude(v: VehicleView) -> Msg:
    d = float(v.snap.pos_ned_m[2])
    amsl = v.geo.alt_amsl_m - d
    local = -float(v.local(v.snap.pos_ned_m)[2])
    rel = float(v.commander.home_ned_m[2]) - d
    clearance = v.commander.ground_down_m - d
    return v.mav.altitude_encode(int(v.t_s * 1e6), amsl, amsl, local, rel, clearance, clearance)


def battery_status(v: VehicleView) -> Msg:
    b = v.battery
    cells = [min(65534, int(b.voltage_v * 1000))] + [65535] * 9
    return v.mav.battery_status_encode(0, mavlink.MAV_BATTERY_FUNCTION_ALL,
                                       mavlink.MAV_BATTERY_TYPE_LIPO, 32767, cells,
                                       int(b.current_a * 100), int(b.consumed_mah),
                                       int(b.consumed_j / 100.0),
                                       round(100 * b.remaining_frac))


def extended_sys_state(v: VehicleView) -> Msg:
    if v.snap.landed:
        state = mavlink.MAV_LANDED_STATE_ON_GROUND
    elif v.commander.armed and v.commander.landed_phase is LandedPhase.TAKEOFF:
        state = mavlink.MAV_LANDED_STATE_TAKEOFF
    elif v.commander.armed and v.commander.landed_phase is LandedPhase.LANDING:
        state = mavlink.MAV_LANDED_STATE_LANDING
    else:
        state = mavlink.MAV_LANDED_STATE_IN_AIR
    return v.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_MC, state)


def home_position(v: VehicleView) -> Msg:
    home = v.commander.home_ned_m
    lat, lon, alt = v.geo.to_geodetic(*(float(c) for c in home))
    x, y, z = (float(c) for c in v.local(home))
    return v.mav.home_position_encode(round(lat * 1e7), round(lon * 1e7),
                                      round(alt * 1000), x, y, z, [1.0, 0.0, 0.0, 0.0],
                                      0.0, 0.0, 0.0, int(v.t_s * 1e6))


def gps_global_origin(v: VehicleView) -> Msg:
    lat, lon, alt = v.geo.to_geodetic(*(float(c) for c in v.local_origin_ned_m))
    return v.mav.gps_global_origin_encode(round(lat * 1e7), round(lon * 1e7),
                                          round(alt * 1000), int(v.t_s * 1e6))


def vfr_hud(v: VehicleView) -> Msg:
    vel = v.snap.vel_ned_m_s
    speed = float(math.hypot(vel[0], vel[1]))
    # Throttle: mean motor speed as a share of the maximum speed, in percent.
    throttle = round(100.0 * float(np.mean(v.snap.motor_omega_rad_s)) / v.omega_max_rad_s)
    return v.mav.vfr_hud_encode(speed, speed, _heading_cdeg(v.snap.yaw_rad) // 100,
                                throttle if v.commander.armed else 0,
                                v.geo.alt_amsl_m - float(v.snap.pos_ned_m[2]), -float(vel[2]))


def autopilot_version(v: VehicleView) -> Msg:
    return v.mav.autopilot_version_encode(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8,
                                          [0] * 8, [0] * 8, 0, 0, v.mav.srcSystem)


Builder = Callable[[VehicleView], Msg]
# Message id -> builder. Everything here may be streamed (SET_MESSAGE_INTERVAL) or requested
# once (REQUEST_MESSAGE).
BUILDERS: dict[int, Builder] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: attitude,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: position_target_local_ned,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: altitude,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: gps_global_origin,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
}


def statustext_chunks(mav: mavlink.MAVLink, severity: int, text: str, chunk_id: int
                      ) -> list[Msg]:
    """STATUSTEXT, split into 50-byte chunks (MAVLink 2 id / chunk_seq) when longer."""
    data = text.encode("utf-8", "replace")[:50 * 8]
    if len(data) <= 50:
        return [mav.statustext_encode(severity, data)]
    parts = [data[i:i + 50] for i in range(0, len(data), 50)]
    if len(parts[-1]) == 50:
        parts.append(b"")  # the text must end in a NUL, so a full last chunk needs another
    return [mav.statustext_encode(severity, p, chunk_id, k) for k, p in enumerate(parts)]
