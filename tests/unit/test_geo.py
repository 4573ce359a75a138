"""The flat-earth global frame (qball_common.geo) against an independent, exact computation:
WGS84 geodetic -> ECEF -> NED at the origin (the textbook formulas pymap3d implements, worked
here directly), and a known geodesy value: the length of a degree of latitude on WGS84,
111 132.954 - 559.822 cos 2phi + 1.175 cos 4phi m (111 131.78 m at 45 deg)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qball_common.geo import GeoOrigin, geodetic_from_ned, ned_from_geodetic

LAB = GeoOrigin(45.4973, -73.5790, 50.0)  # the emulator's lab origin (sim_vehicle params)
A, F = 6_378_137.0, 1 / 298.257223563
E2 = F * (2 - F)


def ecef(lat_deg: float, lon_deg: float, h_m: float) -> np.ndarray:
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    n = A / math.sqrt(1 - E2 * math.sin(lat) ** 2)
    return np.array([(n + h_m) * math.cos(lat) * math.cos(lon),
                     (n + h_m) * math.cos(lat) * math.sin(lon),
                     (n * (1 - E2) + h_m) * math.sin(lat)])


def exact_ned(o: GeoOrigin, lat_deg: float, lon_deg: float, h_m: float) -> np.ndarray:
    """NED of a geodetic point at origin ``o``: the ECEF difference rotated into NED."""
    d = ecef(lat_deg, lon_deg, h_m) - ecef(o.lat_deg, o.lon_deg, o.alt_m)
    la, lo = math.radians(o.lat_deg), math.radians(o.lon_deg)
    r = np.array([
        [-math.sin(la) * math.cos(lo), -math.sin(la) * math.sin(lo), math.cos(la)],
        [-math.sin(lo), math.cos(lo), 0.0],
        [-math.cos(la) * math.cos(lo), -math.cos(la) * math.sin(lo), -math.sin(la)],
    ])
    return r @ d


@pytest.mark.parametrize("ned", [(10.0, 0.0, 0.0), (0.0, -7.5, 0.0), (3.0, 4.0, -2.5),
                                 (-5.0, 5.0, 0.0), (100.0, -100.0, -20.0)])
def test_flat_earth_matches_the_exact_ellipsoid_at_lab_scale(ned: tuple[float, float, float]
                                                             ) -> None:
    lat, lon, alt = geodetic_from_ned(LAB, *ned)
    err = np.linalg.norm(exact_ned(LAB, lat, lon, alt) - np.array(ned))
    dist = math.hypot(*ned)
    # second order, ~d^2 / R (0.012 mm at 10 m, 1.2 mm at 100 m): never a scale error
    assert err <= 1e-5 + 2.0 * dist**2 / 6.37e6, err


@pytest.mark.parametrize("lat_deg", [0.0, 30.0, 45.0, 45.4973, 60.0])
def test_a_degree_of_latitude_has_its_known_length(lat_deg: float) -> None:
    phi = math.radians(lat_deg)
    known_m = 111_132.954 - 559.822 * math.cos(2 * phi) + 1.175 * math.cos(4 * phi)
    north, east, down = ned_from_geodetic(GeoOrigin(lat_deg, 0.0, 0.0), lat_deg + 0.001, 0.0,
                                          0.0)
    # the series is a whole degree's arc, this the local radius: they differ by < 5e-7
    assert north * 1000.0 == pytest.approx(known_m, abs=0.05)
    assert (east, down) == (0.0, 0.0)


def test_round_trip_and_altitude_sign() -> None:
    for ned in [(1.0, 2.0, -0.8), (-3.2, 0.4, 0.0), (0.0, 0.0, -3.0)]:
        lat, lon, alt = geodetic_from_ned(LAB, *ned)
        assert alt == pytest.approx(50.0 - ned[2])  # down is below the origin's altitude
        back = ned_from_geodetic(LAB, lat, lon, alt)
        assert back == pytest.approx(ned, abs=1e-8)  # float rounding of degrees: ~1 nm
    lat, lon, _ = geodetic_from_ned(LAB, 1.0, 1.0, 0.0)
    assert lat > LAB.lat_deg and lon > LAB.lon_deg  # north is +lat, east is +lon


def test_longitude_wraps_the_short_way_round_the_antimeridian() -> None:
    o = GeoOrigin(0.0, 179.99999, 0.0)
    lat, lon, _ = geodetic_from_ned(o, 0.0, 5.0, 0.0)
    assert -180.0 <= lon < -179.9999
    assert ned_from_geodetic(o, lat, lon, 0.0)[1] == pytest.approx(5.0, abs=1e-6)


def test_origin_is_validated() -> None:
    with pytest.raises(ValueError, match="lat_deg"):
        GeoOrigin(91.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="lon_deg"):
        GeoOrigin(0.0, 200.0, 0.0)
