"""Geodetic origin of the fleet's local NED frame (for GLOBAL_POSITION_INT, HOME_POSITION).

Local north/east are mapped to latitude/longitude with the azimuthal equidistant projection
about the origin on a sphere of radius 6 371 km, the projection PX4 uses for its local frame
(``lib/geo``); altitude is AMSL = origin altitude - down. The default origin is PX4 SITL's
default home (PX4_HOME_LAT/LON/ALT: Zurich, 47.397742 N, 8.545594 E, 488 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6_371_000.0


class OriginError(ValueError):
    """A bad --origin value (names the option and the value)."""


@dataclass(frozen=True)
class GeoOrigin:
    """Where local NED (0, 0, 0) is on Earth: degrees, degrees, metres above mean sea level."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_amsl_m: float = 488.0

    def __post_init__(self) -> None:
        ok = (math.isfinite(self.lat_deg) and -90.0 < self.lat_deg < 90.0
              and math.isfinite(self.lon_deg) and -180.0 <= self.lon_deg <= 180.0
              and math.isfinite(self.alt_amsl_m))
        if not ok:
            raise OriginError(f"--origin = {self.lat_deg!r},{self.lon_deg!r},{self.alt_amsl_m!r}:"
                              " need latitude in (-90, 90), longitude in [-180, 180], finite alt")

    def to_geodetic(self, north_m: float, east_m: float, down_m: float
                    ) -> tuple[float, float, float]:
        """Local NED [m] -> (latitude [deg], longitude [deg], altitude AMSL [m])."""
        lat0 = math.radians(self.lat_deg)
        lon0 = math.radians(self.lon_deg)
        x = north_m / EARTH_RADIUS_M
        y = east_m / EARTH_RADIUS_M
        c = math.hypot(x, y)
        if c == 0.0:
            return self.lat_deg, self.lon_deg, self.alt_amsl_m - down_m
        sin_c, cos_c = math.sin(c), math.cos(c)
        lat = math.asin(cos_c * math.sin(lat0) + x * sin_c * math.cos(lat0) / c)
        lon = lon0 + math.atan2(y * sin_c, c * math.cos(lat0) * cos_c - x * math.sin(lat0) * sin_c)
        return math.degrees(lat), math.degrees(lon), self.alt_amsl_m - down_m

    def to_local(self, lat_deg: float, lon_deg: float, alt_amsl_m: float
                 ) -> tuple[float, float, float]:
        """(latitude [deg], longitude [deg], altitude AMSL [m]) -> local NED [m]."""
        lat0 = math.radians(self.lat_deg)
        lat = math.radians(lat_deg)
        dlon = math.radians(lon_deg - self.lon_deg)
        arg = math.sin(lat0) * math.sin(lat) + math.cos(lat0) * math.cos(lat) * math.cos(dlon)
        c = math.acos(max(-1.0, min(1.0, arg)))
        k = c / math.sin(c) if c > 0.0 else 1.0
        north = k * (math.cos(lat0) * math.sin(lat)
                     - math.sin(lat0) * math.cos(lat) * math.cos(dlon)) * EARTH_RADIUS_M
        east = k * math.cos(lat) * math.sin(dlon) * EARTH_RADIUS_M
        return north, east, self.alt_amsl_m - alt_amsl_m
