"""The geodetic frame: a home in latitude, longitude and altitude (AMSL, m) and the local frame anchored there.

fc flies in a local ENU frame (x east, y north, z up, metres) whose origin is the geodetic home
(:data:`DEFAULT_HOME`, PX4 SITL's default, unless ``--home`` says otherwise). The conversions are pymap3d's
(WGS-84 ellipsoid, local tangent plane at the origin); altitudes are treated as heights above the ellipsoid,
which is what a flat-earth SITL needs (the geoid separation is a constant offset that cancels).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pymap3d

#: PX4 SITL's default home: latitude, longitude (deg), altitude AMSL (m).
DEFAULT_HOME: tuple[float, float, float] = (47.397742, 8.545594, 488.0)


class GeoError(ValueError):
    """A latitude, longitude or altitude out of range."""


def check_geodetic(lat_deg: float, lon_deg: float, alt_m: float) -> None:
    if not (math.isfinite(lat_deg) and -90.0 <= lat_deg <= 90.0):
        raise GeoError(f"latitude {lat_deg!r}: must be in -90..90 deg")
    if not (math.isfinite(lon_deg) and -180.0 <= lon_deg <= 180.0):
        raise GeoError(f"longitude {lon_deg!r}: must be in -180..180 deg")
    if not (math.isfinite(alt_m) and -1000.0 <= alt_m <= 20000.0):
        raise GeoError(f"altitude {alt_m!r}: must be in -1000..20000 m")


def parse_home(text: str) -> tuple[float, float, float]:
    """``LAT,LON,ALT`` (deg, deg, m AMSL) -> a checked tuple; :class:`GeoError` names what is wrong."""
    parts = text.split(",")
    if len(parts) != 3:
        raise GeoError(f"home {text!r}: expected LAT,LON,ALT")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise GeoError(f"home {text!r}: LAT,LON,ALT must be numbers") from None
    check_geodetic(lat, lon, alt)
    return (lat, lon, alt)


@dataclass(frozen=True)
class GeoFrame:
    """The local ENU frame whose origin (local 0, 0, 0) is ``origin`` = (lat deg, lon deg, alt m AMSL)."""

    origin: tuple[float, float, float] = DEFAULT_HOME
    # The origin's ECEF position and sin/cos of its latitude and longitude (computed once, by pymap3d).
    _ecef0: tuple[float, float, float, float, float, float, float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_geodetic(*self.origin)
        lat0, lon0, h0 = self.origin
        x0, y0, z0 = (float(v) for v in pymap3d.geodetic2ecef(lat0, lon0, h0))
        la, lo = math.radians(lat0), math.radians(lon0)
        object.__setattr__(self, "_ecef0", (x0, y0, z0, math.sin(la), math.cos(la), math.sin(lo), math.cos(lo)))

    def to_geodetic(self, enu: tuple[float, float, float]) -> tuple[float, float, float]:
        """Local ENU (m) -> (lat deg, lon deg, alt m AMSL): ``pymap3d.enu2geodetic``'s result (module docstring)."""
        x0, y0, z0, slat, clat, slon, clon = self._ecef0
        east, north, up = enu
        # pymap3d.enu2uvw + the origin's ECEF (enu2ecef)
        t = clat * up - slat * north
        x = x0 + clon * t - slon * east
        y = y0 + slon * t + clon * east
        z = z0 + slat * up + clat * north
        return _ecef2geodetic(x, y, z)

    def to_local(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m AMSL) -> local ENU (m)."""
        lat0, lon0, h0 = self.origin
        e, n, u = pymap3d.geodetic2enu(lat_deg, lon_deg, alt_m, lat0, lon0, h0)
        return (float(e), float(n), float(u))


_WGS84 = pymap3d.Ellipsoid.from_name("wgs84")  # pymap3d's default ellipsoid
_WGS84_A = float(_WGS84.semimajor_axis)
_WGS84_B = float(_WGS84.semiminor_axis)
_E = math.sqrt(_WGS84_A ** 2 - _WGS84_B ** 2)


def _ecef2geodetic(x: float, y: float, z: float) -> tuple[float, float, float]:
    """WGS-84 ECEF (m) -> (lat deg, lon deg, h m): pymap3d.ecef2geodetic's algorithm (You 2000), scalar floats."""
    a, b, e = _WGS84_A, _WGS84_B, _E
    r = math.sqrt(x * x + y * y + z * z)
    u = math.sqrt(0.5 * (r * r - e * e) + 0.5 * math.hypot(r * r - e * e, 2.0 * e * z))  # eqn. 4a
    hxy = math.hypot(x, y)
    hue = math.hypot(u, e)
    if math.isclose(u, 0.0, abs_tol=1e-8) or math.isclose(hxy, 0.0, abs_tol=1e-8):  # on the axis or the centre
        beta = 0.0 if math.isclose(z, 0.0, abs_tol=1e-8) else (math.pi / 2 if z > 0 else -math.pi / 2)
    else:
        beta = math.atan(hue / u * z / hxy)  # eqn. 4b
        beta += ((b * u - a * hue + e * e) * math.sin(beta)) / (a * hue / math.cos(beta) - e * e * math.cos(beta))
    lim = math.pi / 2 - 2.220446049250313e-16
    if beta >= lim:
        lat, cos_beta = math.pi / 2, 0.0
    elif beta <= -lim:
        lat, cos_beta = -math.pi / 2, 0.0
    else:
        lat, cos_beta = math.atan(a / b * math.tan(beta)), math.cos(beta)  # eqn. 4c
    lon = math.atan2(y, x)
    alt = math.hypot(z - b * math.sin(beta), hxy - a * cos_beta)  # eqn. 7
    if x * x / (a * a) + y * y / (a * a) + z * z / (b * b) < 1.0:  # inside the ellipsoid
        alt = -alt
    return (math.degrees(lat), math.degrees(lon), alt)
