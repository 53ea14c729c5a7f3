"""The world's GPS receiver (simlink.world.gps) and its HIL_GPS contract (sitl_common.plantlink): noise that
follows its sigma, eph/epv = 100 sigma, outages, seeding, the configuration's refusals, the wire round trip."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pymap3d
import pytest
import yaml
from pymavlink.dialects.v20 import common as mavlink2

from mavlean import Encoder, Parser
from simlink.config import load_scenario
from simlink.world.config import GpsConfig, SensorsConfig, validate_world
from simlink.world.gps import GPS_FIX_TYPE_NO_FIX, UNKNOWN_U16, GpsModel, accuracy_cm, gps_seed, gps_sigmas
from sitl_common import plantlink
from sitl_common.config import ConfigError

HOME = (47.397742, 8.545594, 488.0)


def _model(gps: dict, sensors: SensorsConfig | None = None, seed: int = 3, home=HOME) -> GpsModel:
    return GpsModel(GpsConfig(**gps), sensors=sensors or SensorsConfig(), home=home, seed=seed, exchange_hz=500)


def test_sigmas_come_from_the_gps_section_else_from_the_position_and_velocity_sensors() -> None:
    sensors = validate_world({"sensors": {"position": {"noise_sigma": [0.3, 0.4, 0.9]},
                                          "velocity": {"noise_sigma": [0.1, 0.2, 0.2]}}}).sensors
    h, v, vel = gps_sigmas(GpsConfig(enabled=True), sensors)
    assert h == pytest.approx(math.sqrt((0.09 + 0.16) / 2.0)) and v == 0.9 and vel == pytest.approx(math.sqrt(0.03))
    assert gps_sigmas(GpsConfig(enabled=True, horizontal_sigma_m=2.0, vertical_sigma_m=3.0, velocity_sigma_mps=0.5),
                      sensors) == (2.0, 3.0, 0.5)
    # eph / epv: the 1-sigma error in cm, at least 1 (PX4 SITL's convention)
    assert (accuracy_cm(0.5), accuracy_cm(0.0085), accuracy_cm(0.0), accuracy_cm(1e6)) == (50, 1, 1, 0xFFFE)


def test_fixes_scatter_about_the_truth_with_their_sigma_and_place_it_from_home() -> None:
    m = _model({"enabled": True, "horizontal_sigma_m": 0.5, "vertical_sigma_m": 0.8, "velocity_sigma_mps": 0.1,
                "satellites": 12}, home=(-33.8568, 151.2153, 20.0))
    truth = (30.0, -40.0, 12.0)
    n = 5000
    fixes = [m.sample(1.0, truth, (2.0, 0.0, 0.0)) for _ in range(n)]
    assert {(f.fix_type, f.satellites, f.eph_cm, f.epv_cm) for f in fixes} == {(3, 12, 50, 80)}
    lat, lon, alt = (np.array(x) for x in zip(*((f.lat_deg, f.lon_deg, f.alt_m) for f in fixes)))
    enu = np.column_stack(pymap3d.geodetic2enu(lat, lon, alt, -33.8568, 151.2153, 20.0))
    err = enu - np.array(truth)
    # The standard deviation of n = 5000 normal samples is within 3 / sqrt(2 n) = 3 % of sigma (3 sigma), the
    # mean within 3 sigma / sqrt(n).
    assert err.std(axis=0) == pytest.approx((0.5, 0.5, 0.8), rel=0.03)
    assert np.abs(err.mean(axis=0)) == pytest.approx((0.0, 0.0, 0.0), abs=3.0 * 0.8 / math.sqrt(n))
    assert np.max(np.abs(enu - np.array([f.pos_enu_m for f in fixes]))) < 1e-6  # lat/lon/alt encode pos_enu_m
    vel = np.array([f.vel_enu_mps for f in fixes])
    assert vel.std(axis=0) == pytest.approx((0.1, 0.1, 0.1), rel=0.03)
    # Course over ground: 2 m/s east is 90 deg from north (centidegrees), within the noise.
    cog = np.array([f.cog_cdeg for f in fixes])
    assert np.median(cog) == pytest.approx(9000, abs=30)
    assert m.fixes == n and m.next_us == n * 100_000  # 10 Hz: the next fix is due 100 ms later


def test_an_outage_drops_the_fix_and_it_comes_back() -> None:
    m = _model({"enabled": True, "horizontal_sigma_m": 0.5, "outages": [{"start_s": 2.0, "end_s": 3.0}]})
    ts = np.arange(0.0, 5.0, 0.1)
    fixes = [m.sample(float(t), (1.0, 2.0, 3.0), (0.0, 0.0, 0.0)) for t in ts]
    kinds = [(f.fix_type, f.satellites) for f in fixes]
    out = (ts >= 2.0 - 1e-9) & (ts < 3.0 - 1e-9)
    assert all(k == (GPS_FIX_TYPE_NO_FIX, 0) for k, o in zip(kinds, out) if o)
    assert all(k == (3, 10) for k, o in zip(kinds, out) if not o)
    first_out = int(np.argmax(out))
    held = fixes[first_out]
    assert (held.eph_cm, held.epv_cm, held.cog_cdeg) == (UNKNOWN_U16,) * 3 and held.vel_enu_mps == (0.0, 0.0, 0.0)
    assert held.lat_deg == fixes[first_out - 1].lat_deg  # the last fix's position is kept
    with pytest.raises(ConfigError, match=r"end_s = 1\.0 must be after start_s = 2\.0"):
        validate_world({"gps": {"outages": [{"start_s": 2.0, "end_s": 1.0}]}})


def test_fixes_depend_only_on_the_seed_and_leave_the_other_generators_alone() -> None:
    a = [_model({"enabled": True, "horizontal_sigma_m": 1.0}, seed=7).sample(0.0, (0, 0, 0), (0, 0, 0))
         for _ in range(2)]
    b = _model({"enabled": True, "horizontal_sigma_m": 1.0}, seed=7)
    c = _model({"enabled": True, "horizontal_sigma_m": 1.0}, seed=8)
    fb = [b.sample(0.0, (0, 0, 0), (0, 0, 0)) for _ in range(5)]
    assert a[0] == a[1] == fb[0] and fb[1] != fb[0]
    assert c.sample(0.0, (0, 0, 0), (0, 0, 0)) != fb[0]
    b.reset()
    assert [b.sample(0.0, (0, 0, 0), (0, 0, 0)) for _ in range(5)] == fb
    # The world's wind and sensor generators are the seed's first two children whether or not GPS takes a third.
    first_two = np.random.SeedSequence(7).spawn(2)
    three = np.random.SeedSequence(7).spawn(3)
    assert [s.spawn_key for s in first_two] == [s.spawn_key for s in three[:2]]
    assert gps_seed(7).spawn_key == three[2].spawn_key
    draws = [np.random.default_rng(s).standard_normal(3).tolist() for s in (first_two[0], three[0])]
    assert draws[0] == draws[1]


def test_the_configuration_refuses_what_it_cannot_fly() -> None:
    with pytest.raises(ConfigError, match="fix_type"):
        validate_world({"gps": {"fix_type": 2}})
    with pytest.raises(ConfigError, match="rate_hz"):
        validate_world({"gps": {"rate_hz": 100}})
    with pytest.raises(ValueError, match="must divide the exchange rate 500"):
        GpsModel(GpsConfig(enabled=True, rate_hz=3), sensors=SensorsConfig(), home=HOME, seed=0, exchange_hz=500)
    with pytest.raises(ConfigError, match="home"):
        load_scenario(overrides={"home": [95.0, 0.0, 0.0]})
    assert load_scenario().home == HOME and load_scenario(overrides={"home": [1, 2, 3]}).home == (1.0, 2.0, 3.0)


def test_hil_gps_round_trips_through_the_lean_parser_and_pymavlink() -> None:
    enc = Encoder(1, 200)
    data = plantlink.encode_gps(enc, time_usec=123_456, fix_type=3, lat_deg=47.3977421, lon_deg=-8.5455941,
                                alt_m=488.25, vel_ned_mps=(1.0, -2.0, 0.5), eph_cm=50, epv_cm=80, cog_cdeg=29657,
                                satellites=11)
    frames = Parser(hot_ids=(plantlink.ID_STATE,)).feed(data)
    assert [f.msg_id for f in frames] == [plantlink.ID_GPS] and frames[0].fields is None
    g = plantlink.decode_gps(frames[0])
    assert g == plantlink.GpsReport(123_456, 3, 473977421, -85455941, 488250, 50, 80, 224, 100, -200, 50, 29657, 11)
    m = mavlink2.MAVLink(None).decode(bytearray(data))
    assert (m.get_type(), m.lat, m.lon, m.alt, m.eph, m.satellites_visible, m.vn) == \
        ("HIL_GPS", 473977421, -85455941, 488250, 50, 11, 100)


def test_sitl_sim_home_and_gps_rate_are_validated_before_anything_starts(capsys: pytest.CaptureFixture[str],
                                                                        tmp_path: Path) -> None:
    from simlink.app import main

    assert main(["--home=1,2", "--bind", "127.0.0.1:0"]) == 2
    assert "--home = '1,2': expected LAT,LON,ALT" in capsys.readouterr().err
    assert main(["--home=95,0,0", "--bind", "127.0.0.1:0"]) == 2
    assert "home.0 = 95.0: Input should be less than or equal to 90" in capsys.readouterr().err
    assert main(["--scenario", str(_gps_scenario(tmp_path, rate_hz=3)), "--bind", "127.0.0.1:0"]) == 2
    assert "world.gps.rate_hz = 3: must divide the exchange rate (link.exchange_hz = 500)" in capsys.readouterr().err


def _gps_scenario(tmp_path: Path, **gps: object) -> Path:
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump({"world": {"gps": {"enabled": True, **gps}}}), encoding="utf-8")
    return path


def test_a_diverged_plant_gets_no_fix_and_a_far_altitude_saturates_instead_of_crashing_the_encoder() -> None:
    m = _model({"enabled": True})
    good = m.sample(0.0, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0))
    bad = m.sample(0.1, (math.nan, 0.0, math.inf), (0.0, 0.0, 0.0))
    assert bad.fix_type == GPS_FIX_TYPE_NO_FIX and bad.satellites == 0 and bad.lat_deg == good.lat_deg
    data = plantlink.encode_gps(Encoder(1, 200), time_usec=1, fix_type=3, lat_deg=0.0, lon_deg=0.0, alt_m=1e9,
                                vel_ned_mps=(0.0, 0.0, 0.0), eph_cm=1, epv_cm=1, cog_cdeg=0, satellites=10)
    (frame,) = Parser(hot_ids=(plantlink.ID_STATE,)).feed(data)
    assert plantlink.decode_gps(frame).alt == 2**31 - 1  # int32 mm: saturated at 2147 km


@pytest.mark.parametrize(("rate_hz", "fix_type"), [(1, 3), (10, 4), (25, 5), (50, 6)])
def test_the_plant_process_sends_one_hil_gps_per_period_with_the_configured_fix_type(rate_hz: int,
                                                                                     fix_type: int) -> None:
    """simlink's exchange path (``LinkServer.exchange``, no peer): over 2 s of simulated time at the 500 Hz
    exchange rate, HIL_GPS rides in every ``500 / rate_hz``-th state datagram, stamped with that datagram's time,
    with the world's ``fix_type`` (the documented rates' ends 1 and 50 and two between; every type 3..6)."""
    datagrams = _exchanges({"world": {"gps": {"enabled": True, "rate_hz": rate_hz, "fix_type": fix_type}}}, 1000)
    stamps = [(f, t) for t, frames in datagrams for f in frames if f.msg_id == plantlink.ID_GPS]
    reports = [(plantlink.decode_gps(f), t) for f, t in stamps]
    step_us = 1_000_000 // rate_hz
    assert [g.time_usec for g, _ in reports] == [t for _, t in reports]  # stamped with the datagram's time
    # The first fix (due at t = 0) rides in the first exchange's datagram (t = 2 ms: the one of t = 0 is encoded
    # before the receiver exists), then one per period on its grid: 2 s x rate in all.
    assert [t for _, t in reports] == [2000, *range(step_us, 2_000_001, step_us)]
    assert {g.fix_type for g, _ in reports} == {fix_type}


def test_a_receiver_leaves_the_worlds_other_draws_alone() -> None:
    """The realistic world (noise on every sensor, turbulent wind) with and without its receiver: every HIL_SENSOR
    and ODOMETRY payload simlink sends is the same to the byte (the GPS generator is the seed's own third child)."""
    on = _exchanges({"world": {"seed": 4}}, 300, world="realistic")
    off = _exchanges({"world": {"seed": 4, "gps": {"enabled": False}}}, 300, world="realistic")
    assert any(f.msg_id == plantlink.ID_GPS for _, frames in on for f in frames)
    assert not any(f.msg_id == plantlink.ID_GPS for _, frames in off for f in frames)
    def payload(f: object) -> bytes:  # the frames' sequence numbers differ (HIL_GPS takes some): compare payloads
        raw = f.raw  # type: ignore[attr-defined]
        return bytes(raw[10:10 + raw[1]])

    state = [[payload(f) for f in frames if f.msg_id != plantlink.ID_GPS] for _, frames in on]
    assert state == [[payload(f) for f in frames] for _, frames in off]
    assert len({tuple(d) for d in state}) == len(state)  # the noise and the wind move: a real comparison


def _exchanges(overrides: dict, n: int, *, world: str | None = None) -> list[tuple[int, list]]:
    """simlink's exchange path (``LinkServer.exchange``, no peer) for ``n`` exchanges of a hovering vehicle: each
    state datagram's time and its frames."""
    import socket

    from simlink.app import LinkServer
    from simlink.config import load_config

    config = load_config()
    scenario = load_scenario(world=world, overrides={**overrides, "initial_position_m": [0.0, 0.0, 2.0]})
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    try:
        server = LinkServer(config=config, scenario=scenario, sock=sock, quiet=True)
        parser = Parser(hot_ids=(plantlink.ID_STATE,))
        hover = config.vehicle.gravity_mps2 / config.vehicle.input_bounds[0]
        period = server.period_us
        out = []
        for k in range(n):
            server.exchange(k * period, (hover, 0.0, 0.0, 0.0), True)
            out.append(((k + 1) * period, parser.feed(bytes(server.state_bytes))))
    finally:
        sock.close()
    return out
