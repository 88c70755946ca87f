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

Packing is done here rather than by pymavlink's ``MAVLink_message.pack``: the same payload
``struct`` and CRC-16/MCRF4XX with the message's CRC_EXTRA, the same MAVLink 2 trailing-zero
truncation, but without pymavlink's per-message header object and buffer copies (about 5x
cheaper; tests check every streamed message byte for byte against pymavlink). Signed links
fall back to pymavlink.
"""

from __future__ import annotations

import operator
import os
import struct

os.environ["MAVLINK20"] = "1"
os.environ["MAVLINK_DIALECT"] = "common"

from pymavlink.dialects.v20 import common as mavlink  # (must follow the env)
from pymavlink.generator import mavcrc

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


_HEADER_V2 = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, id
_CRC = struct.Struct("<H")


def _crc16_slow(data: bytes) -> int:
    return mavcrc.x25crc(data).crc


# CRC-16/MCRF4XX of the frame: fastcrc's C function when pymavlink found it, else pymavlink's.
_crc16 = ((lambda data: mavcrc.mcrf4xx(data, 0xFFFF)) if mavcrc.mcrf4xx is not None
          else _crc16_slow)


class _Layout:
    """How to serialise one message class: its payload fields in wire order."""

    __slots__ = ("crc_extra", "msg_id", "payload", "unpacker")

    def __init__(self, cls: type[mavlink.MAVLink_message]) -> None:
        self.msg_id = cls.id
        self.crc_extra = bytes([cls.crc_extra])
        self.unpacker = cls.unpacker
        attrs, arrays = [], []
        for k, name in enumerate(cls.ordered_fieldnames):
            is_char = cls.fieldtypes[cls.fieldnames.index(name)] == "char"
            attrs.append(f"_{name}_raw" if is_char else name)  # pymavlink keeps text raw
            arrays.append(bool(cls.array_lengths[k]) and not is_char)
        pack, names = self.unpacker.pack, tuple(attrs)
        if not any(arrays) and len(names) > 1:
            fields_of = operator.attrgetter(*names)  # C-speed: a tuple in wire order
            self.payload = lambda m: pack(*fields_of(m))
        elif not any(arrays):
            self.payload = lambda m: pack(*[getattr(m, a) for a in names])
        else:
            fields = tuple(zip(names, arrays, strict=True))
            self.payload = lambda m: pack(*[v for a, arr in fields
                                            for v in (getattr(m, a) if arr else (getattr(m, a),))])


_LAYOUTS: dict[type, _Layout] = {}


def pack_v2(msg: mavlink.MAVLink_message, seq: int, sysid: int, compid: int) -> bytes:
    """One unsigned MAVLink 2 frame of ``msg`` (what ``msg.pack(mav)`` gives with that
    sequence number, system and component id)."""
    cls = type(msg)
    layout = _LAYOUTS.get(cls)
    if layout is None:
        layout = _LAYOUTS[cls] = _Layout(cls)
    payload = layout.payload(msg)
    n = len(payload)
    while n > 1 and payload[n - 1] == 0:  # MAVLink 2 payload truncation
        n -= 1
    mid = layout.msg_id
    body = _HEADER_V2.pack(253, n, 0, 0, seq, sysid, compid, mid & 0xFFFF, mid >> 16)[1:]
    body += payload[:n]
    return b"\xfd" + body + _CRC.pack(_crc16(body + layout.crc_extra))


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
        mav = self._mav
        if mav.signing.sign_outgoing:
            buf = bytes(msg.pack(mav))
        else:
            buf = pack_v2(msg, mav.seq, self.sysid, self.compid)
        mav.seq = (mav.seq + 1) % 256
        return buf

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
