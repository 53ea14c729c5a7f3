"""sitl_common.geodesy (pymap3d's ENU -> geodetic in scalar float math) against pymap3d.enu2geodetic: fc's GeoFrame
(telemetry) and the log writers' LocationFix."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest
from foxglove import messages as fm

from fc.geo import DEFAULT_HOME, GeoFrame
from sitl_common.foxglove_out import GeodeticHome
from sitl_common.geodesy import EnuOrigin


@pytest.mark.parametrize("origin", [DEFAULT_HOME, (0.0, 0.0, 0.0), (-33.9, 151.2, 50.0), (89.99, -179.9, 3000.0),
                                    (-89.5, 120.0, -200.0)])
def test_to_geodetic_is_pymap3d_enu2geodetic(origin: tuple[float, float, float]) -> None:
    frame = GeoFrame(origin)
    rng = np.random.default_rng(7)
    for scale in (1e-3, 1.0, 100.0, 1e4, 1e6):
        for enu in rng.normal(0.0, scale, (60, 3)):
            e, n, u = (float(v) for v in enu)
            lat, lon, alt = frame.to_geodetic((e, n, u))
            ref = [float(v) for v in pymap3d.enu2geodetic(e, n, u, *origin)]
            assert lat == pytest.approx(ref[0], abs=1e-9)
            # longitude wraps at +-180 deg: compare on the circle
            assert (lon - ref[1] + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-9)
            assert alt == pytest.approx(ref[2], abs=1e-6)


def test_to_geodetic_round_trips_through_to_local() -> None:
    frame = GeoFrame()
    for enu in ((0.0, 0.0, 0.0), (12.5, -3.0, 40.0), (-2500.0, 800.0, -100.0)):
        back = frame.to_local(*frame.to_geodetic(enu))
        assert back == pytest.approx(enu, abs=1e-6)


def test_the_log_writers_location_fix_is_pymap3d_enu2geodetic() -> None:
    home = GeodeticHome(lat_deg=-33.9, lon_deg=151.2, alt_m=50.0)
    origin = EnuOrigin(-33.9, 151.2, 50.0)
    for enu in ((0.0, 0.0, 0.0), (3.0, -4.0, 12.0), (-1500.0, 2500.0, 300.0)):
        lat, lon, alt = origin.to_geodetic(*enu)
        ref = [float(v) for v in pymap3d.enu2geodetic(*enu, -33.9, 151.2, 50.0)]
        assert (lat, lon) == pytest.approx(ref[:2], abs=1e-9)
        assert alt == pytest.approx(ref[2], abs=1e-6)
        expected = fm.LocationFix(timestamp=fm.Timestamp(sec=1, nsec=0), frame_id="body", latitude=lat, longitude=lon,
                                  altitude=alt)
        assert home.fix(1_000_000_000, *enu, frame="body").encode() == expected.encode()
