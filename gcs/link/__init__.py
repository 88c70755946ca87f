"""The ground station's MAVLink link layer (see docs/link.md).

Import from here::

    from gcs.link import GroundLink, LinkConfig, sitl_api_url, CommandRejected, CommandTimeout
"""

from gcs.link.commands import (
    CommandAccepted,
    CommandError,
    CommandRejected,
    CommandTimeout,
    MavResult,
    ParamRejected,
    ParamResult,
    RetryPolicy,
)
from gcs.link.frames import FrameMode, FrameOffsets
from gcs.link.link import GroundLink, LinkConfig, sitl_api_url
from gcs.link.network import (
    DuplicateSysid,
    LinkEvent,
    NetworkConfig,
    VehicleBack,
    VehicleDiscovered,
    VehicleLost,
)
from gcs.link.stream import (
    PointReference,
    SetpointRefused,
    SetpointRejectedError,
    StreamRateError,
)
from gcs.link.telemetry import VehicleTelemetry
from gcs.link.vehicle import Fleet, FleetResult, Vehicle, WaitTimeout

__all__ = [
    "CommandAccepted",
    "CommandError",
    "CommandRejected",
    "CommandTimeout",
    "DuplicateSysid",
    "Fleet",
    "FleetResult",
    "FrameMode",
    "FrameOffsets",
    "GroundLink",
    "LinkConfig",
    "LinkEvent",
    "MavResult",
    "NetworkConfig",
    "ParamRejected",
    "ParamResult",
    "PointReference",
    "RetryPolicy",
    "SetpointRefused",
    "SetpointRejectedError",
    "StreamRateError",
    "Vehicle",
    "VehicleBack",
    "VehicleDiscovered",
    "VehicleLost",
    "VehicleTelemetry",
    "WaitTimeout",
    "sitl_api_url",
]
