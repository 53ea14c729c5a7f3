"""fc.geo.GeoFrame.to_geodetic (scalar float math on the telemetry path) against pymap3d.enu2geodetic."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest

from fc.geo import DEFAULT_HOME, GeoFrame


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
