"""UDP port plan of a vehicle instance, and peer URLs.

Instances 0-9 use PX4 SITL's API/offboard link scheme (``px4-rc.mavlink``): bind 14580+i and
send to 127.0.0.1:14540+i. PX4 sends every instance above 9 to 14549, which a swarm cannot use,
and 14540+i would collide with 14550 (a GCS) and, from i = 40, with 14580+j of other vehicles; so
instances >= 10 bind 30000+i and send to 20000+i. All four bases are options.
"""

from __future__ import annotations

from dataclasses import dataclass

Peer = tuple[str, int]


class PortError(Exception):
    """A port that cannot be used: out of range, or already bound by another process."""


@dataclass(frozen=True)
class PortBases:
    api_bind: int = 14580
    api_peer: int = 14540
    swarm_bind: int = 30000
    swarm_peer: int = 20000
    api_instances: int = 10  # instances below this use the PX4 API-link bases


def _checked(port: int, what: str, instance: int) -> int:
    if not 1 <= port <= 65535:
        raise PortError(f"instance {instance}: {what} port {port} is outside 1..65535 "
                        "(lower the instance or the port base)")
    return port


def default_ports(instance: int, bases: PortBases = PortBases()) -> tuple[int, int]:
    """(bind port, peer port) of ``instance``."""
    if instance < 0:
        raise PortError(f"--instance {instance}: must be >= 0")
    if instance < bases.api_instances:
        bind, peer = bases.api_bind + instance, bases.api_peer + instance
    else:
        bind, peer = bases.swarm_bind + instance, bases.swarm_peer + instance
    return _checked(bind, "bind", instance), _checked(peer, "peer", instance)


def parse_peer_url(url: str) -> Peer:
    """``udpout:HOST:PORT``, ``udp:HOST:PORT`` or ``HOST:PORT`` -> (host, port)."""
    text = url
    for prefix in ("udpout:", "udp:", "udp://"):
        if text.startswith(prefix):
            text = text[len(prefix):]
            break
    host, sep, port_text = text.rpartition(":")
    if not sep or not host or not port_text.isdigit():
        raise PortError(f"--gcs {url!r}: expected udpout:HOST:PORT")
    port = int(port_text)
    if not 1 <= port <= 65535:
        raise PortError(f"--gcs {url!r}: port {port} is outside 1..65535")
    return host, port
