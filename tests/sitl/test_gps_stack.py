"""The world's GPS receiver through the real processes: simlink sends HIL_GPS (10 Hz of simulated time) placed
from a non-default ``--home``, fc's GPS_RAW_INT reports it (fix, satellites, eph/epv, the measured lat/lon/alt),
and a configured outage drops the fix and it comes back; both logs' Foxglove LocationFix are placed from that
home."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pymap3d
import pytest
import yaml
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from pymavlink import mavutil

from fc.control.cascade import Setpoint
from gcs_scripts.station.client import Vehicle
from gcs_scripts.station.launch import Stack
from gcs_scripts.station.zygote import Zygote
from sitl_common.mcaplog import read_messages

pytestmark = pytest.mark.sitl
mavlink = mavutil.mavlink

HOME = (-33.8568, 151.2153, 20.0)  # not fc's default: both processes take it from Stack(home=...)
SIGMA_H, SIGMA_V = 0.5, 0.8
OUTAGE = (2.0, 3.0)  # case time, s


def test_gps_raw_int_reports_the_receivers_noisy_fix_and_its_outage(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(yaml.safe_dump({
        "initial_position_m": [0.0, 0.0, 0.0], "ground": True,
        "world": {"seed": 5, "gps": {"enabled": True, "horizontal_sigma_m": SIGMA_H, "vertical_sigma_m": SIGMA_V,
                                     "outages": [{"start_s": OUTAGE[0], "end_s": OUTAGE[1]}]}}}), encoding="utf-8")
    got: list[tuple[int, int, int, int, int, int, int]] = []

    gps_bits: list[tuple[int, int, int]] = []  # SYS_STATUS's GPS present, enabled, health bits

    def on_message(m) -> None:
        if m.get_type() == "GPS_RAW_INT":
            got.append((m.fix_type, m.satellites_visible, m.eph, m.epv, m.lat, m.lon, m.alt))
        elif m.get_type() == "SYS_STATUS":
            bit = mavlink.MAV_SYS_STATUS_SENSOR_GPS
            gps_bits.append((m.onboard_control_sensors_present & bit, m.onboard_control_sensors_enabled & bit,
                             m.onboard_control_sensors_health & bit))

    vehicle = Vehicle("udpin:127.0.0.1:0", sync=True, on_message=on_message)
    stack = Stack(speed="max", scenario=scenario, log_dir=tmp_path, sim_port=0, gcs_bind=0, api_bind=0,
                  api_remote=f"127.0.0.1:{vehicle.local_port}", gcs_remote="127.0.0.1:9", home=HOME, zygote=sitl_zygote)
    try:
        stack.start()
        vehicle.wait_heartbeat(timeout_s=30.0)
        origin = vehicle.wait_for(lambda m: m.get_type() == "GPS_GLOBAL_ORIGIN", timeout_s=30.0, what="origin")
        assert (origin.latitude, origin.longitude) == (round(HOME[0] * 1e7), round(HOME[1] * 1e7))
        vehicle.set_message_rate(mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 20.0)  # every 10 Hz fix at least once
        vehicle.set_message_rate(mavlink.MAVLINK_MSG_ID_SYS_STATUS, 20.0)
        vehicle.fly(lambda t: Setpoint(pos=(0.0, 0.0, 1.5)), duration_s=8.0)
    finally:
        stack.stop()
        vehicle.close()
    rows = [r for _, _, r in read_messages(tmp_path / "sim.mcap", topics=["/sim/gps"])]
    by_latlon = {(round(r["lat_deg"] * 1e7), round(r["lon_deg"] * 1e7)): r for r in rows if r["fix_type"] == 3}
    # Until simlink's first fix reaches fc (it comes with the plant's first states), fc reports its own GPS_RAW_INT
    # made of the state (eph 80 cm, as without a receiver); from then on, the receiver's.
    first = next(i for i, g in enumerate(got) if g[2:4] == (50, 80))
    assert all(g[2:4] == (80, 120) for g in got[:first])
    got = got[first:]
    fixed = [g for g in got if g[0] == 3]
    assert len(fixed) > 40 and {g[1:4] for g in fixed} == {(10, 50, 80)}  # satellites, eph/epv = 100 sigma (cm)
    # Every GPS_RAW_INT with a fix is one of simlink's fixes (logged beside the truth it measured) ...
    seen = {(g[4], g[5]): g for g in fixed}
    assert set(seen) <= set(by_latlon)
    truth = np.array([by_latlon[k]["true_pos"] for k in seen])
    enu = np.array([pymap3d.geodetic2enu(g[4] * 1e-7, g[5] * 1e-7, g[6] * 1e-3, *HOME) for g in seen.values()])
    err = enu - truth
    # ... scattered about the true position with the world's sigma. How many fixes come before the release (the
    # held vehicle's) depends on the wall clock, so which draws the flight sees varies: the bounds are statistical,
    # 3.5 standard errors of a sample standard deviation (sigma / sqrt(2 m) for m samples; m = 2 n pooled east and
    # north): ~14 % horizontally and ~20 % vertically for n ~ 75 distinct fixes; quantisation (degE7, mm) < 1.2 cm.
    n = len(err)
    assert n > 50
    assert err[:, :2].std() == pytest.approx(SIGMA_H, rel=3.5 / np.sqrt(4.0 * n))
    assert err[:, 2].std() == pytest.approx(SIGMA_V, rel=3.5 / np.sqrt(2.0 * n))
    assert np.abs(err[:, :2].mean(axis=0)).max() < 3.5 * SIGMA_H / np.sqrt(n)
    # The log's own scatter (every fix): the same sigma.
    log_err = np.array([np.subtract(r["pos"], r["true_pos"]) for r in rows if r["fix_type"] == 3])
    assert log_err[:, :2].std() == pytest.approx(SIGMA_H, rel=0.2)
    # The outage: fix type NO_FIX and no satellites in its window of case time, then the fix comes back.
    out = [r for r in rows if r["fix_type"] == 1]
    assert out and all(OUTAGE[0] <= r["case_t_us"] * 1e-6 < OUTAGE[1] and r["satellites"] == 0 for r in out)
    assert len(out) == pytest.approx((OUTAGE[1] - OUTAGE[0]) * 10, abs=1)
    kinds = [g[0] for g in got]
    first_out = kinds.index(1)
    assert all(g[1] == 0 and g[2] == 0xFFFF for g in got if g[0] == 1)
    assert 3 in kinds[first_out:] and kinds[:first_out].count(3) > 10  # a fix before, none during, a fix after
    assert sum(k == 1 for k in kinds) >= 10  # ~1 s of NO_FIX at 20 Hz
    # SYS_STATUS's GPS bit (fc.health, as PX4): absent before the first plant state (no global position yet), then
    # present and enabled throughout, healthy but for the outage.
    bit = mavlink.MAV_SYS_STATUS_SENSOR_GPS
    start = next(i for i, b in enumerate(gps_bits) if b[0])
    assert all(b == (0, 0, bit) for b in gps_bits[:start])
    gps_bits = gps_bits[start:]
    assert all(b[:2] == (bit, bit) for b in gps_bits)
    healthy = [b[2] == bit for b in gps_bits]
    lost = healthy.index(False)
    assert all(healthy[:lost]) and lost > 10 and True in healthy[lost:]
    back = healthy.index(True, lost)
    assert not any(healthy[lost:back]) and all(healthy[back:])
    assert back - lost == pytest.approx(sum(k == 1 for k in kinds), abs=3)  # as long as GPS_RAW_INT's NO_FIX


def _fixes(path: Path, topic: str) -> list[tuple[int, float, float, float]]:
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(m.log_time, d.latitude, d.longitude, d.altitude) for _, _, m, d in
                reader.iter_decoded_messages(topics=[topic])]


def test_foxglove_location_fix_is_placed_from_the_vehicles_home(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    """Landed at the origin, both logs' LocationFix (``/sim/location`` the truth, ``/fc/location`` what fc
    measured) are the non-default home given to the stack, to 1e-7 deg."""
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(yaml.safe_dump({"initial_position_m": [0.0, 0.0, 0.0], "ground": True}), encoding="utf-8")
    vehicle = Vehicle("udpin:127.0.0.1:0")
    stack = Stack(speed="max", scenario=scenario, log_dir=tmp_path, sim_port=0, gcs_bind=0, api_bind=0,
                  api_remote=f"127.0.0.1:{vehicle.local_port}", gcs_remote="127.0.0.1:9", home=HOME, zygote=sitl_zygote)
    try:
        stack.start()
        vehicle.wait_heartbeat(timeout_s=30.0)
        home = vehicle.wait_for(lambda m: m.get_type() == "HOME_POSITION", timeout_s=30.0, what="HOME_POSITION")
        # Wait until the vehicle's clock has run over a few scene periods (10 Hz) of both logs.
        vehicle.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms > 1000, timeout_s=30.0,
                         what="1 s of simulated time")
    finally:
        stack.stop()
        vehicle.close()
    assert (home.latitude, home.longitude) == (round(HOME[0] * 1e7), round(HOME[1] * 1e7))
    for name, topic in (("sim.mcap", "/sim/location"), ("fc.mcap", "/fc/location")):
        fixes = _fixes(tmp_path / name, topic)
        assert len(fixes) >= 5, (name, len(fixes))
        for _, lat, lon, alt in fixes:
            assert abs(lat - HOME[0]) < 1e-7 and abs(lon - HOME[1]) < 1e-7 and alt == pytest.approx(HOME[2], abs=1e-3)
