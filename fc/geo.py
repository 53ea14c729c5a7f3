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

from sitl_common.geodesy import EnuOrigin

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
    _enu: EnuOrigin = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_geodetic(*self.origin)
        object.__setattr__(self, "_enu", EnuOrigin(*self.origin))

    def to_geodetic(self, enu: tuple[float, float, float]) -> tuple[float, float, float]:
        """Local ENU (m) -> (lat deg, lon deg, alt m AMSL): ``pymap3d.enu2geodetic``'s result (module docstring)."""
        return self._enu.to_geodetic(enu[0], enu[1], enu[2])

    def to_local(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m AMSL) -> local ENU (m)."""
        lat0, lon0, h0 = self.origin
        e, n, u = pymap3d.geodetic2enu(lat_deg, lon_deg, alt_m, lat0, lon0, h0)
        return (float(e), float(n), float(u))

