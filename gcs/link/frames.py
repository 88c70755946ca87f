"""Per-vehicle frame offsets into the fleet's common local NED frame.

``offset[sysid]`` is where vehicle ``sysid``'s own local origin lies in the fleet frame:
``pos_fleet = pos_own + offset`` and setpoints go out as ``pos_own = pos_fleet − offset``
(velocities, accelerations and yaw are unchanged: every local NED frame is aligned with
north). Offsets come from one of three sources (:class:`FrameMode`):

- ``SHARED``: vehicles already report in the fleet frame (PX4 vehicles given the same
  SET_GPS_GLOBAL_ORIGIN; the sim by default): every offset is zero.
- ``CONFIGURED``: offsets given per sysid (metres); a vehicle without one has no offset.
- ``FROM_HOME``: from HOME_POSITION (geodetic home + home in the own frame), or, until a home
  arrives, from GLOBAL_POSITION_INT with the latest LOCAL_POSITION_NED. Geodetic points map to
  NED with a flat-earth (equirectangular) approximation around the fleet's reference, which
  is the configured geodetic origin or else the first vehicle's own origin (offset 0).

A vehicle whose offset is unknown gets no setpoints (the stream refuses them) rather than
setpoints in the wrong frame.
"""

from __future__ import annotations

import math
from enum import Enum

import numpy as np

from gcs.link.samples import GeodeticPosition, GlobalPosition, HomePosition

EARTH_RADIUS_M = 6378137.0


class FrameMode(Enum):
    SHARED = "shared"
    CONFIGURED = "configured"
    FROM_HOME = "from_home"


def geodetic_to_ned(geo: GeodeticPosition, ref: GeodeticPosition) -> np.ndarray:
    """NED metres of ``geo`` relative to ``ref`` (flat earth; fine over a few km)."""
    d_lat = math.radians(geo.lat_deg - ref.lat_deg)
    d_lon = math.radians(geo.lon_deg - ref.lon_deg)
    north = d_lat * EARTH_RADIUS_M
    east = d_lon * EARTH_RADIUS_M * math.cos(math.radians(ref.lat_deg))
    return np.array([north, east, -(geo.alt_m - ref.alt_m)])


class FrameOffsets:
    """The offsets of every vehicle; fed by telemetry with HOME_POSITION/GLOBAL_POSITION_INT."""

    def __init__(self, mode: FrameMode = FrameMode.SHARED,
                 configured: dict[int, np.ndarray] | None = None,
                 fleet_origin: GeodeticPosition | None = None) -> None:
        self.mode = mode
        self._offsets: dict[int, np.ndarray] = {}
        self._from_home: set[int] = set()
        for sysid, off in (configured or {}).items():
            arr = np.asarray(off, float).reshape(3)
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"frame offset of vehicle {sysid} is not finite: {off!r}")
            self._offsets[sysid] = arr
        # Fleet frame: ned(geo) = geodetic_to_ned(geo, ref_geo) + ref_ned.
        self._ref_geo = fleet_origin
        self._ref_ned = np.zeros(3)
        self._zero = np.zeros(3)

    def offset(self, sysid: int) -> np.ndarray | None:
        """Offset (m, fleet NED) of ``sysid``'s origin, or None while unknown."""
        if self.mode is FrameMode.SHARED:
            return self._zero
        return self._offsets.get(sysid)

    def set_offset(self, sysid: int, offset_ned_m: np.ndarray) -> None:
        self._offsets[sysid] = np.asarray(offset_ned_m, float).reshape(3)

    def _fleet_ned(self, geo: GeodeticPosition, own_ned_m: np.ndarray) -> np.ndarray:
        if self._ref_geo is None:
            # The first vehicle's own frame becomes the fleet frame.
            self._ref_geo = geo
            self._ref_ned = np.asarray(own_ned_m, float).copy()
        return geodetic_to_ned(geo, self._ref_geo) + self._ref_ned

    def on_home(self, sysid: int, home: HomePosition) -> None:
        """HOME_POSITION: geodetic home and home in the vehicle's own frame."""
        if self.mode is not FrameMode.FROM_HOME:
            return
        self._offsets[sysid] = self._fleet_ned(home.geo, home.pos_own_ned_m) - home.pos_own_ned_m
        self._from_home.add(sysid)

    def on_global(self, sysid: int, glob: GlobalPosition, pos_own_ned_m: np.ndarray) -> None:
        """GLOBAL_POSITION_INT with the vehicle's latest own-frame position (same instant)."""
        if self.mode is not FrameMode.FROM_HOME or sysid in self._offsets:
            return  # the first estimate stays (a home, when it arrives, replaces it)
        self._offsets[sysid] = self._fleet_ned(glob.geo, pos_own_ned_m) - pos_own_ned_m
