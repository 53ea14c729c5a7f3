"""Local ENU -> geodetic, on a hot path: pymap3d's formulas in scalar float math.

``pymap3d.enu2geodetic`` costs ~60 us a call (numpy arithmetic on scalars); the telemetry (fc's
GLOBAL_POSITION_INT / GPS_RAW_INT at up to 50 Hz of simulated time) and the log writers' ``foxglove.LocationFix``
call it many times a wall second. :class:`EnuOrigin` takes the origin's ECEF position from pymap3d once and then
runs pymap3d's own steps (``enu2uvw`` + the origin's ECEF, then You 2000's closed-form ``ecef2geodetic``, eqns.
4a-4c, 7, 13, on pymap3d's WGS-84 ellipsoid) in ~1 us. Most results are pymap3d's to the last bit; the rest
differ by an ULP or two of the ECEF coordinates (math.hypot is not libm's hypot that numpy calls): ~1e-14 deg,
~2e-9 m of height. The unit tests hold it to pymap3d to 1e-9 deg and 1e-6 m.
"""

from __future__ import annotations

import math


class EnuOrigin:
    """A local ENU frame's geodetic origin (lat deg, lon deg, ellipsoid height m); ``to_geodetic(e, n, u)``."""

    __slots__ = ("_a", "_b", "_e", "_ecef0")

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        import pymap3d  # the origin, once: numpy comes with it

        ell = pymap3d.Ellipsoid.from_name("wgs84")  # pymap3d's default ellipsoid
        self._a, self._b = float(ell.semimajor_axis), float(ell.semiminor_axis)
        self._e = math.sqrt(self._a ** 2 - self._b ** 2)
        x0, y0, z0 = (float(v) for v in pymap3d.geodetic2ecef(lat_deg, lon_deg, alt_m))
        la, lo = math.radians(lat_deg), math.radians(lon_deg)
        self._ecef0 = (x0, y0, z0, math.sin(la), math.cos(la), math.sin(lo), math.cos(lo))

    def to_geodetic(self, east: float, north: float, up: float) -> tuple[float, float, float]:
        """ENU (m) -> (lat deg, lon deg, height m): ``pymap3d.enu2geodetic``'s result."""
        x0, y0, z0, slat, clat, slon, clon = self._ecef0
        t = clat * up - slat * north  # pymap3d.enu2uvw, then plus the origin (enu2ecef), in its order
        x = x0 + (clon * t - slon * east)
        y = y0 + (slon * t + clon * east)
        z = z0 + (slat * up + clat * north)
        return self._ecef2geodetic(x, y, z)

    def _ecef2geodetic(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        a, b, e = self._a, self._b, self._e
        r = math.sqrt(x * x + y * y + z * z)
        u = math.sqrt(0.5 * (r * r - e * e) + 0.5 * math.hypot(r * r - e * e, 2.0 * e * z))  # eqn. 4a
        hxy = math.hypot(x, y)
        hue = math.hypot(u, e)
        # the axis or the centre (pymap3d's ``isclose(., 0, abs_tol=1e-8)``, which is ``abs(.) <= 1e-8`` against 0)
        if abs(u) <= 1e-8 or abs(hxy) <= 1e-8:
            beta = 0.0 if abs(z) <= 1e-8 else (math.pi / 2 if z > 0 else -math.pi / 2)
        else:
            beta = math.atan(hue / u * z / hxy)  # eqn. 4b, then 13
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
