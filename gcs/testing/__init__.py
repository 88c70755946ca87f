"""Deterministic test kit (like ``trio.testing``; production code never imports it).

- :mod:`gcs.testing.virtual_loop`: an asyncio event loop on virtual time that jumps to the
  next timer when idle (``asyncio.sleep(1000)`` returns at once, the loop reads +1000 s).
- :mod:`gcs.testing.memnet`: an in-memory datagram network with latency and loss injection;
  its ``transport_factory`` opens the link's UDP URLs on it instead of on sockets.
- :mod:`gcs.testing.mavpeer`: a scripted MAVLink peer on that network (bare pymavlink).

See docs/testing.md for how to write a timing test with them.
"""

from gcs.testing.mavpeer import MemoryPeer, Received
from gcs.testing.memnet import (
    Datagram,
    MemoryEndpoint,
    MemoryNetwork,
    MemoryUdpTransport,
    random_loss,
)
from gcs.testing.virtual_loop import (
    VirtualDeadlockError,
    VirtualTimeLoop,
    new_virtual_loop,
    run,
    virtual_clock,
)

__all__ = [
    "Datagram",
    "MemoryEndpoint",
    "MemoryNetwork",
    "MemoryPeer",
    "MemoryUdpTransport",
    "Received",
    "VirtualDeadlockError",
    "VirtualTimeLoop",
    "new_virtual_loop",
    "random_loss",
    "run",
    "virtual_clock",
]
