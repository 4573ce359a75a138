"""The global frame: the lab's local NED (mocap) frame <-> WGS84 latitude/longitude/altitude.

A local tangent plane at a fixed origin, flat-earth: north and east scale by the WGS84
meridian and prime-vertical radii of curvature at the origin's latitude, down is altitude
below the origin. At lab scale (metres to a few hundred metres) the error of the flat-earth
step against the exact ellipsoid is second order, ~d^2 / R: 0.012 mm at 10 m, 1.2 mm at 100 m
(``tests/unit/test_geo.py`` checks it against an exact geodetic -> ECEF -> NED computation).
Pure: no I/O, no MAVLink.
"""

from __future__ import annotations

import dataclasses
import math

WGS84_A_M = 6_378_137.0  # semi-major axis
WGS84_F = 1.0 / 298.257223563  # flattening
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared

__all__ = ["GeoOrigin", "WGS84_A_M", "WGS84_E2", "geodetic_from_ned", "ned_from_geodetic",
           "radii_m"]


@dataclasses.dataclass(frozen=True, slots=True)
class GeoOrigin:
    """Where local NED (0, 0, 0) is: latitude and longitude (deg, WGS84), altitude (m AMSL)."""

    lat_deg: float
    lon_deg: float
    alt_m: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and -89.0 <= self.lat_deg <= 89.0):
            raise ValueError(f"lat_deg: {self.lat_deg!r} outside -89..89 (a tangent plane "
                             "at the pole has no east)")
        if not (math.isfinite(self.lon_deg) and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"lon_deg: {self.lon_deg!r} outside -180..180")
        if not math.isfinite(self.alt_m):
            raise ValueError(f"alt_m: {self.alt_m!r} not finite")


def radii_m(lat_deg: float) -> tuple[float, float]:
    """(meridian M, prime vertical N) radii of curvature of WGS84 at ``lat_deg`` (m)."""
    s = math.sin(math.radians(lat_deg))
    w = 1.0 - WGS84_E2 * s * s
    return WGS84_A_M * (1.0 - WGS84_E2) / (w * math.sqrt(w)), WGS84_A_M / math.sqrt(w)


def geodetic_from_ned(origin: GeoOrigin, north_m: float, east_m: float,
                      down_m: float) -> tuple[float, float, float]:
    """(lat deg, lon deg, alt m AMSL) of a local NED point (m) from ``origin``."""
    m, n = radii_m(origin.lat_deg)
    h = origin.alt_m
    lat = origin.lat_deg + math.degrees(north_m / (m + h))
    lon = origin.lon_deg + math.degrees(east_m / ((n + h) * math.cos(math.radians(origin.lat_deg))))
    lon = (lon + 180.0) % 360.0 - 180.0
    return lat, lon, h - down_m


def ned_from_geodetic(origin: GeoOrigin, lat_deg: float, lon_deg: float,
                      alt_m: float) -> tuple[float, float, float]:
    """Local NED (m) of (lat deg, lon deg, alt m AMSL): the inverse of
    :func:`geodetic_from_ned`; the longitude difference is taken the short way round."""
    m, n = radii_m(origin.lat_deg)
    h = origin.alt_m
    dlon = (lon_deg - origin.lon_deg + 180.0) % 360.0 - 180.0
    north = math.radians(lat_deg - origin.lat_deg) * (m + h)
    east = math.radians(dlon) * (n + h) * math.cos(math.radians(origin.lat_deg))
    return north, east, h - alt_m
