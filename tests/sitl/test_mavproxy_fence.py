"""Real MAVProxy's ``fence`` and ``rally`` modules against fc (mission types 1 and 2 over the mission protocol, as
against PX4): ``fence load`` of a QGC WPL 110 file (an inclusion polygon and an exclusion circle), ``fence list``
reads it back, ``fence clear`` empties it; ``rally load`` / ``rally list`` likewise, the fence's clear leaving the
rally points alone. MAVProxy runs as in tests/sitl/test_mavproxy.py (commands on its standard input)."""

from __future__ import annotations

from pathlib import Path

import pymap3d
import pytest
from test_mavproxy import landed_vehicle

from gcs_scripts.station.zygote import Zygote

pytestmark = pytest.mark.sitl

HOME = (47.397742, 8.545594, 488.0)


def _wpl(path: Path, rows: list[tuple[int, int, float, float, float, float]]) -> Path:
    """QGC WPL 110: per row frame, command, param1, ENU east, north (m from home), z."""
    lines = ["QGC WPL 110"]
    for seq, (frame, cmd, p1, e, n, z) in enumerate(rows):
        lat, lon, _ = pymap3d.enu2geodetic(e, n, 0.0, *HOME)
        lines.append(f"{seq}\t0\t{frame}\t{cmd}\t{p1}\t0\t0\t0\t{lat:.8f}\t{lon:.8f}\t{z}\t1")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_mavproxy_fence_and_rally_load_list_and_clear(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    square = [(0, 5001, 4.0, e, n, 0.0) for e, n in ((-30, -30), (30, -30), (30, 30), (-30, 30))]
    fence = _wpl(tmp_path / "fence.txt", [*square, (0, 5004, 5.0, 10.0, 10.0, 0.0)])
    rally = _wpl(tmp_path / "rally.txt", [(3, 5100, 0.0, 12.0, 0.0, 0.0), (3, 5100, 0.0, -8.0, 6.0, 2.0)])
    with landed_vehicle(tmp_path, modules="fence,rally", zygote=sitl_zygote) as (_stack, _listener, proxy):
        proxy.expect(r"PX4|Detected vehicle|online system 1")
        proxy.command(f"fence load {fence}")
        proxy.expect(r"Sent all 5 fence items")
        proxy.command(f"rally load {rally}")
        proxy.expect(r"Sent all 2 rally items")
        proxy.command("fence list")
        proxy.expect(r"Requesting 5 fence items")
        listed = [proxy.expect(r"^500[14] 0 ").string.split() for _ in range(5)]
        assert [row[0] for row in listed] == ["5001"] * 4 + ["5004"]
        lat, lon, _ = pymap3d.enu2geodetic(10.0, 10.0, 0.0, *HOME)
        circle = listed[4]
        assert abs(float(circle[2]) - lat) < 1e-7 and abs(float(circle[3]) - lon) < 1e-7  # 1e-7: int32 degE7
        assert circle[5] == "p1=5.0" and listed[0][5] == "p1=4.0"
        proxy.command("fence clear")
        proxy.command("fence list")
        proxy.expect(r"Requesting 0 fence items")
        proxy.command("rally list")
        proxy.expect(r"Requesting 2 rally items")
        points = [proxy.expect(r"^5100 3 ").string.split() for _ in range(2)]
        assert [float(p[4]) for p in points] == [0.0, 2.0]
