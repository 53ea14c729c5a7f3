"""MAVSDK's ``telemetry.health()`` on fc as on PX4: a script waits for a global and local position estimate, home
and the pre-arm checks before it arms (as MAVSDK's examples do), then takes off to the altitude it set
(``Action.set_takeoff_altitude``, PX4's MIS_TAKEOFF_ALT). The plant link stopped (simlink SIGSTOPped) turns the
position flags and ``is_armable`` false; back, true again.

MAVSDK derives the flags from SYS_STATUS (``telemetry_impl.cpp``: GPS present and healthy for global, that or
VISION_POSITION / OPTICAL_FLOW for local, the PREARM_CHECK health bit for armable) and HOME_POSITION (home).
"""

from __future__ import annotations

import signal
import threading
from pathlib import Path
from typing import Any

import pytest

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.telemetry import FlightMode, Telemetry  # noqa: E402
from test_mavsdk import FLY_SPEED, TIMEOUT_S, _session  # noqa: E402

from gcs_scripts.station.zygote import Zygote  # noqa: E402

pytestmark = pytest.mark.sitl

TAKEOFF_ALT_M = 4.0


class HealthWatch:
    """``subscribe_health`` and ``subscribe_position`` (relative altitude) under one condition variable."""

    def __init__(self, telemetry: Telemetry) -> None:
        self.telemetry = telemetry  # held: the binding keeps plugins weakly
        self.cond = threading.Condition()
        self.health: Any = None
        self.rel_alt_m: float | None = None
        telemetry.subscribe_health(self._on_health)
        telemetry.subscribe_position(self._on_position)

    def _on_health(self, health: Any, _ud: Any) -> None:
        with self.cond:
            self.health = health
            self.cond.notify_all()

    def _on_position(self, pos: Any, _ud: Any) -> None:
        with self.cond:
            self.rel_alt_m = float(pos.relative_altitude_m)
            self.cond.notify_all()

    def wait(self, pred: Any, what: str) -> None:
        with self.cond:
            ok = self.cond.wait_for(lambda: self.health is not None and pred(self.health), timeout=TIMEOUT_S)
            assert ok, f"timed out waiting for {what}: {self.health}"

    def wait_alt(self, lo: float, hi: float) -> float:
        with self.cond:
            ok = self.cond.wait_for(lambda: self.rel_alt_m is not None and lo <= self.rel_alt_m <= hi,
                                    timeout=TIMEOUT_S)
            assert ok, f"timed out waiting for a relative altitude in [{lo}, {hi}]: {self.rel_alt_m}"
            return float(self.rel_alt_m)  # type: ignore[arg-type]


def _ready(h: Any) -> bool:
    return bool(h.is_global_position_ok and h.is_local_position_ok and h.is_home_position_ok and h.is_armable)


def test_health_flags_gate_arming_and_clear_while_the_plant_link_is_lost(tmp_path: Path,
                                                                         sitl_zygote: Zygote | None) -> None:
    with _session(tmp_path, FLY_SPEED, zygote=sitl_zygote) as s:
        hw = HealthWatch(s.watch.telemetry)
        hw.wait(_ready, "global and local position, home and armable")
        h = hw.health
        assert h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok
        assert h.is_magnetometer_calibration_ok
        # The plant stops answering: no estimate, no arming (home stays known, as in MAVSDK).
        sim = s.stack.sim
        assert sim is not None
        sim.proc.send_signal(signal.SIGSTOP)
        try:
            hw.wait(lambda h: not (h.is_global_position_ok or h.is_local_position_ok or h.is_armable),
                    "position and armable false while the plant is stopped")
            assert hw.health.is_home_position_ok
            assert not hw.health.is_gyrometer_calibration_ok
        finally:
            sim.proc.send_signal(signal.SIGCONT)
        hw.wait(_ready, "healthy again once the plant answers")
        # As MAVSDK's takeoff example: healthy, arm, take off to the altitude set.
        s.action.set_takeoff_altitude(TAKEOFF_ALT_M)
        assert s.action.get_takeoff_altitude() == pytest.approx(TAKEOFF_ALT_M)
        s.action.arm()
        s.action.takeoff()
        w = s.watch
        w.wait(lambda: w.mode == FlightMode.HOLD and w.armed, "HOLD after the takeoff")
        alt = hw.wait_alt(TAKEOFF_ALT_M - 0.1, TAKEOFF_ALT_M + 0.1)
        assert abs(alt - TAKEOFF_ALT_M) <= 0.1, alt
        assert hw.health.is_armable  # armed and still able to (PX4's can_arm for the current mode)
