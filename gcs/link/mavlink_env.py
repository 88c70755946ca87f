"""The one place in gcs that configures pymavlink (MAVLink 2, ``common`` dialect).

pymavlink reads ``MAVLINK20`` and ``MAVLINK_DIALECT`` from the environment when
``mavutil`` is first imported, and both are process-global. This module sets them before the
import, so every other module in gcs imports pymavlink only through here::

    from gcs.link.mavlink_env import mavlink, mavutil

``mavlink`` is the generated ``common`` dialect module (message classes, ``MAVLink`` parser,
enums as constants); ``mavutil`` is used only for tlog reading and serial helpers.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
os.environ["MAVLINK_DIALECT"] = "common"

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

mavutil.set_dialect("common")

#: Our default component id: a ground station (MAV_COMP_ID_MISSIONPLANNER).
GCS_COMPONENT_ID = mavlink.MAV_COMP_ID_MISSIONPLANNER


def new_parser(src_system: int = 0, src_component: int = 0) -> mavlink.MAVLink:
    """A fresh MAVLink 2 parser/packer with robust parsing (bad frames become BAD_DATA)."""
    mav = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    mav.robust_parsing = True
    return mav


__all__ = ["GCS_COMPONENT_ID", "mavlink", "mavutil", "new_parser"]
