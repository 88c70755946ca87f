"""The simulator's per-vehicle port scheme and light checks of pymavlink connection URLs."""

from __future__ import annotations

import re

PORT_LOW_BASE = 14540  # instance i ≤ 9 → 14540 + i (as PX4 SITL's offboard link)
PORT_HIGH_BASE = 20000  # instance i > 9 → 20000 + i
LOW_INSTANCES = 9

_NET = re.compile(r"^(udpin|udpout|udp|udpbcast|tcp|tcpin):(?P<host>[^:]+):(?P<port>\d+)$")
_SERIAL = re.compile(r"^(/dev/[^:]+|COM\d+)(:(?P<baud>\d+))?$")


def vehicle_port(instance: int) -> int:
    """UDP port the ground station listens on for sim instance ``instance`` (≥ 0)."""
    if instance < 0:
        raise ValueError(f"instance must be ≥ 0, got {instance}")
    return PORT_LOW_BASE + instance if instance <= LOW_INSTANCES else PORT_HIGH_BASE + instance


def per_vehicle_url(instance: int, host: str = "127.0.0.1") -> str:
    """pymavlink URL of sim instance ``instance``: ``udpin:HOST:PORT``."""
    return f"udpin:{host}:{vehicle_port(instance)}"


def url_problem(url: str) -> str | None:
    """Why ``url`` is not a usable pymavlink connection string, or None if it looks fine.

    Accepted: ``udpin|udpout|udp|udpbcast|tcp|tcpin:HOST:PORT`` (port 1–65535) and serial
    devices ``/dev/NAME[:BAUD]`` or ``COMn[:BAUD]``.
    """
    m = _NET.match(url)
    if m:
        port = int(m.group("port"))
        return None if 1 <= port <= 65535 else f"port {port} is outside 1..65535"
    if _SERIAL.match(url):
        return None
    return ("not a pymavlink URL (expected e.g. udpin:127.0.0.1:14540, tcp:HOST:PORT "
            "or /dev/ttyACM0:57600)")
