"""Fly a small square in OFFBOARD mode with SET_POSITION_TARGET_LOCAL_NED (plain pymavlink).

Start a vehicle first (``sim-vehicle --instance 0``, or a PX4 SITL instance 0), then run:

    python examples/offboard_position_ned.py [--connect udpin:127.0.0.1:14540] [--side 4]

The vehicle sends to UDP 14540 (PX4's API link for instance 0); we listen there and answer to
whoever spoke. Steps: wait for a heartbeat, arm, take off, stream setpoints, switch to OFFBOARD,
fly the square at 3 m, land, wait for the automatic disarm. Frames: local NED (x north, y east,
z down), metres. Exit code 0 when every corner was reached within 0.2 m.
"""

import argparse
import math
import os
import sys
import time

os.environ["MAVLINK20"] = "1"  # before importing mavutil: MAVLink 2 ...
os.environ["MAVLINK_DIALECT"] = "common"  # ... and the common dialect
from pymavlink import mavutil

mavlink = mavutil.mavlink
POSITION_ONLY = 3576  # type_mask: use x, y, z; ignore velocity, acceleration, yaw, yaw rate
OFFBOARD = 6 << 16  # PX4 custom_mode: main mode 6
HOLD = (4 << 16) | (3 << 24)  # AUTO.LOITER

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--connect", default="udpin:127.0.0.1:14540")
parser.add_argument("--side", type=float, default=4.0, help="square side [m]")
parser.add_argument("--altitude", type=float, default=3.0, help="flight altitude [m]")
args = parser.parse_args()

link = mavutil.mavlink_connection(args.connect, source_system=255)
heartbeat = link.wait_heartbeat(timeout=10)
if heartbeat is None:
    sys.exit(f"no heartbeat on {args.connect}: is sim-vehicle running?")
sysid = heartbeat.get_srcSystem()
print(f"connected to system {sysid} (autopilot {heartbeat.autopilot}, type {heartbeat.type})")


def command(cmd, *params):
    """Send COMMAND_LONG (up to 3 tries, as MAVSDK does) and return its ACK's MAV_RESULT."""
    values = list(params) + [0.0] * (7 - len(params))
    for confirmation in range(3):
        link.mav.command_long_send(sysid, 1, cmd, confirmation, *values)
        ack = link.recv_match(type="COMMAND_ACK", blocking=True, timeout=2,
                              condition=f"COMMAND_ACK.command=={cmd}")
        if ack is not None:
            return ack.result
    return None


def send_setpoint(x, y, z):
    link.mav.set_position_target_local_ned_send(0, sysid, 1, mavlink.MAV_FRAME_LOCAL_NED,
                                                POSITION_ONLY, x, y, z, 0, 0, 0, 0, 0, 0, 0, 0)


def wait_mode(custom_mode, timeout, keep_alive=None):
    """Wait for a HEARTBEAT showing ``custom_mode``; call ``keep_alive`` every 50 ms meanwhile."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if keep_alive is not None:
            keep_alive()
        hb = link.recv_match(type="HEARTBEAT", blocking=True, timeout=0.05)
        if hb is not None and hb.get_srcSystem() == sysid and hb.custom_mode == custom_mode:
            return True
    return False


def latest_position():
    """The newest LOCAL_POSITION_NED among the messages waiting (None if there is none)."""
    newest = None
    while (msg := link.recv_match(type="LOCAL_POSITION_NED", blocking=False)) is not None:
        newest = msg
    return newest


def fly_to(x, y, z, tolerance=0.2, timeout=20.0):
    """Stream the setpoint at 20 Hz until LOCAL_POSITION_NED is within tolerance."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        send_setpoint(x, y, z)
        pos = latest_position()
        if pos is not None and math.dist((pos.x, pos.y, pos.z), (x, y, z)) < tolerance:
            return pos
        time.sleep(0.05)
    return None


print("arm:", command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
print("takeoff:", command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                          math.nan))
if not wait_mode(HOLD, timeout=15):
    sys.exit("takeoff did not finish")
print("takeoff done, holding")

z = -args.altitude
send_setpoint(0.0, 0.0, z)  # PX4 needs a fresh setpoint before it accepts OFFBOARD
print("offboard:", command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0))  # param2 = main mode 6
# Keep streaming while waiting: PX4 leaves OFFBOARD after COM_OF_LOSS_T without setpoints.
if not wait_mode(OFFBOARD, timeout=3, keep_alive=lambda: send_setpoint(0.0, 0.0, z)):
    sys.exit("vehicle did not switch to OFFBOARD")

ok = True
for x, y in ((0, 0), (args.side, 0), (args.side, args.side), (0, args.side), (0, 0)):
    pos = fly_to(x, y, z)
    if pos is None:
        print(f"corner ({x}, {y}, {z}) not reached")
        ok = False
        break
    print(f"corner ({x:.1f}, {y:.1f}, {z:.1f}) reached: x={pos.x:.2f} y={pos.y:.2f} z={pos.z:.2f}")

print("land:", command(mavlink.MAV_CMD_NAV_LAND))
deadline = time.monotonic() + 30
while time.monotonic() < deadline:
    hb = link.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
    if hb is not None and not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
        print("landed and disarmed")
        break
else:
    print("vehicle did not disarm after landing")
    ok = False
sys.exit(0 if ok else 1)
