"""The one module of sim_vehicle that chooses MAVLink 2 and the ``common`` dialect.

pymavlink's choice is process-global and happens at import time: ``MAVLINK20`` must be in the
environment before ``pymavlink.mavutil`` is imported, and its default dialect is ``all``. The
vehicle does not use mavutil at all (it owns its sockets), but anything else in the process
that does (a test client, MAVProxy modules) sees the same choice. Every other module of
sim_vehicle imports ``mavlink`` from here, never pymavlink directly.

``Codec`` wraps one ``MAVLink`` object per vehicle: it packs messages with the vehicle's
sysid/compid and a running sequence number, and parses one UDP datagram at a time (a datagram
holds whole frames, so bytes left over from a truncated frame are dropped instead of being
glued to the next datagram).
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
os.environ["MAVLINK_DIALECT"] = "common"

from pymavlink.dialects.v20 import common as mavlink  # (must follow the env)

__all__ = ["COMPONENT_ID", "Codec", "ParseCounters", "mavlink"]

COMPONENT_ID = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1, as PX4's autopilot component


class ParseCounters:
    """What the parser met: good messages, bad frames (CRC, length, prefix), unknown ids."""

    __slots__ = ("bad_frames", "dropped_partial_bytes", "messages", "unknown_ids")

    def __init__(self) -> None:
        self.messages = 0
        self.bad_frames = 0
        self.unknown_ids = 0
        self.dropped_partial_bytes = 0


class Codec:
    """Pack and parse MAVLink 2 frames for one system id (compid 1)."""

    def __init__(self, sysid: int, compid: int = COMPONENT_ID) -> None:
        if not 1 <= sysid <= 255:
            raise ValueError(f"MAVLink system id {sysid!r}: must be in 1..255")
        self.sysid = sysid
        self.compid = compid
        self._mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._mav.robust_parsing = True
        self.counters = ParseCounters()

    @property
    def mav(self) -> mavlink.MAVLink:
        """The pymavlink object, for its ``*_encode`` message constructors."""
        return self._mav

    def pack(self, msg: mavlink.MAVLink_message) -> bytes:
        """Serialise ``msg`` as a MAVLink 2 frame with the next sequence number."""
        buf = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        return bytes(buf)

    def parse_datagram(self, data: bytes) -> list[mavlink.MAVLink_message]:
        """Every valid message in one datagram; garbage, bad CRCs and unknown ids are counted."""
        found = self._mav.parse_buffer(data) or []
        good = []
        for msg in found:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                self.counters.bad_frames += 1
            elif msg.get_msgId() < 0:  # MAVLINK_MSG_ID_UNKNOWN: an id the dialect lacks
                self.counters.unknown_ids += 1
            else:
                self.counters.messages += 1
                good.append(msg)
        leftover = self._mav.buf_len()
        if leftover:
            # A truncated frame: forget it, so it cannot swallow the start of the next datagram.
            self.counters.dropped_partial_bytes += leftover
            self._mav.buf = bytearray()
            self._mav.buf_index = 0
            self._mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        return good
