"""ENU <-> NED and the plant-link encoding: round trips against rotation matrices and pymavlink."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from mavlean import Encoder, Parser
from sitl_common import frames, plantlink


def _rot(phi: float, theta: float, psi: float) -> np.ndarray:
    def rx(a: float) -> np.ndarray:
        return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])

    def ry(a: float) -> np.ndarray:
        return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])

    def rz(a: float) -> np.ndarray:
        return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])

    return rz(psi) @ ry(theta) @ rx(phi)


def test_euler_mapping_matches_the_rotation_matrices() -> None:
    rng = np.random.default_rng(3)
    t = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]])
    tb = np.diag([1.0, -1.0, -1.0])
    for _ in range(200):
        att = tuple(rng.uniform([-1.2, -1.2, -math.pi], [1.2, 1.2, math.pi]))
        r_ned = t @ _rot(*att) @ tb
        roll, pitch, yaw = frames.euler_enu_to_ned(att)
        assert np.allclose(r_ned, _rot(roll, pitch, yaw), atol=1e-12)
        back = frames.euler_ned_to_enu((roll, pitch, yaw))
        assert back[0:2] == pytest.approx(att[0:2], abs=1e-12)
        assert frames.wrap_pi(back[2] - att[2]) == pytest.approx(0.0, abs=1e-12)
        q = frames.quat_from_euler(roll, pitch, yaw)
        assert frames.euler_from_quat(q) == pytest.approx((roll, pitch, yaw), abs=1e-9)


def test_body_rates_round_trip_and_match_the_kinematics() -> None:
    rng = np.random.default_rng(4)
    h = 1e-6
    for _ in range(100):
        att = rng.uniform(-1.0, 1.0, 3)
        rates = rng.uniform(-2.0, 2.0, 3)
        w = frames.body_rates_flu(tuple(att), tuple(rates))
        # Skew of R^T dR/dt is the body rate.
        r0, r1 = _rot(*att), _rot(*(att + h * rates))
        omega = (r0.T @ (r1 - r0)) / h
        assert (omega[2, 1], omega[0, 2], omega[1, 0]) == pytest.approx(w, abs=1e-5)
        assert frames.euler_rates_from_body(tuple(att), w) == pytest.approx(tuple(rates), abs=1e-12)


def test_vectors_and_yaw() -> None:
    assert frames.enu_to_ned((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)
    assert frames.ned_to_enu(frames.enu_to_ned((1.0, 2.0, 3.0))) == (1.0, 2.0, 3.0)
    assert frames.yaw_enu_to_ned(0.0) == pytest.approx(math.pi / 2)  # facing East
    assert frames.yaw_enu_to_ned(math.pi / 2) == pytest.approx(0.0)  # facing North
    assert frames.rotate_world_to_body((0.0, 0.0, math.pi / 2), (0.0, 1.0, 0.0)) == pytest.approx((1.0, 0.0, 0.0))


def test_state_round_trip_through_the_wire() -> None:
    state = (1.5, -2.25, 10.0, 0.2, -0.3, 1.1, 0.5, -0.25, 1.0, 0.1, -0.2, 0.3)
    datagram = plantlink.encode_state(Encoder(1, 1), time_usec=123_456_000, state=state, accel_enu=(0.0, 0.0, 0.0),
                                      gravity_mps2=9.8)
    parser = Parser()
    got = parser.feed(datagram)
    assert [f.msg_id for f in got] == [plantlink.ID_SENSOR, plantlink.ID_STATE]
    decoded = plantlink.decode_state(got[1])
    assert decoded.time_usec == 123_456_000
    flat = (*decoded.pos, *decoded.att, *decoded.vel, *decoded.euler_rates)
    assert flat == pytest.approx(state, abs=2e-6)  # float32 on the wire
    # pymavlink reads the same datagram; the IMU at rest-in-acceleration-free flight shows gravity in body axes.
    mav = mavlink.MAVLink(None)
    msgs = mav.parse_buffer(datagram)
    sensor = msgs[0]
    assert math.sqrt(sensor.xacc**2 + sensor.yacc**2 + sensor.zacc**2) == pytest.approx(9.8, rel=1e-6)
    assert msgs[1].get_type() == "ODOMETRY" and msgs[1].z == pytest.approx(-10.0)


def test_controls_round_trip() -> None:
    frame = Parser().feed(plantlink.encode_controls(Encoder(1, 1), time_usec=42, controls=(0.3, -0.1, 0.2, 1.0),
                                                    armed=True))[0]
    t, controls, armed = plantlink.decode_controls(frame)
    assert t == 42 and armed and controls == pytest.approx((0.3, -0.1, 0.2, 1.0), abs=1e-7)
    frame = Parser().feed(plantlink.encode_controls(Encoder(1, 1), time_usec=44, controls=(0.0,) * 4, armed=False))[0]
    assert plantlink.decode_controls(frame)[2] is False


def test_state_datagram_is_the_codecs_keyword_encoding_byte_for_byte() -> None:
    """encode_state packs in wire order itself; it must equal Encoder.hil_sensor + Encoder.odometry."""
    rng = np.random.default_rng(5)
    fast, ref = Encoder(3, 200, seq=250), Encoder(3, 200, seq=250)  # sequence wrap included
    for _ in range(50):
        state = tuple(float(x) for x in rng.normal(size=12))
        accel = tuple(float(x) for x in rng.normal(size=3))
        f = plantlink.state_fields(state, accel, 9.8)
        expected = ref.hil_sensor(
            time_usec=77_000, xacc=f[0], yacc=f[1], zacc=f[2], xgyro=f[3], ygyro=f[4], zgyro=f[5], xmag=f[6],
            ymag=f[7], zmag=f[8], abs_pressure=f[9], diff_pressure=0.0, pressure_alt=f[10], temperature=15.0,
            fields_updated=plantlink.HIL_SENSOR_ALL_FIELDS, id=0,
        ) + ref.odometry(
            time_usec=77_000, frame_id=plantlink.MAV_FRAME_LOCAL_NED, child_frame_id=plantlink.MAV_FRAME_LOCAL_NED,
            x=f[11], y=f[12], z=f[13], q=f[14:18], vx=f[18], vy=f[19], vz=f[20], rollspeed=f[21], pitchspeed=f[22],
            yawspeed=f[23],
        )
        assert plantlink.encode_state(fast, time_usec=77_000, state=state, accel_enu=accel, gravity_mps2=9.8) \
            == expected


def test_simlinks_compiled_state_fields_equal_the_plain_python_ones() -> None:
    from reference.link import measured_fields

    from simlink.plant import derivative

    rng = np.random.default_rng(9)
    damping = (0.01, 0.01, 0.01, 0.15, 0.15, 0.06)
    for k in range(100):
        state = tuple(float(x) for x in rng.normal(size=12))
        u = tuple(float(x) for x in rng.uniform(0.0, 20.0, size=4))
        d = tuple(float(x) for x in rng.normal(size=6))
        supported = k % 4 == 0
        accel = (0.0, 0.0, 0.0) if supported else derivative(state, u, d, damping=damping, gravity_mps2=9.8)[6:9]
        expected = plantlink.state_fields(state, accel, 9.8)
        got = measured_fields(state, state, u, d, damping=damping, gravity_mps2=9.8, supported=supported)
        assert got == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_controls_datagram_is_the_codecs_keyword_encoding_byte_for_byte() -> None:
    fast, ref = Encoder(1, 1, seq=254), Encoder(1, 1, seq=254)
    for k, controls in enumerate([(0.25, 0.0, -0.0, 1.0), (1.0, -1.0, 0.5, -0.25), (0.0, 0.0, 0.0, 0.0)] * 2):
        armed = k % 2 == 0
        expected = ref.hil_actuator_controls(time_usec=2000 * k, controls=(*controls, *(0.0,) * 12),
                                             mode=plantlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0,
                                             flags=plantlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP)
        assert plantlink.encode_controls(fast, time_usec=2000 * k, controls=controls, armed=armed) == expected


def test_paper_state_from_ned_is_the_composition_of_the_single_conversions() -> None:
    rng = np.random.default_rng(21)
    for _ in range(200):
        x, y, z, vx, vy, vz, p, q, r = (float(v) for v in rng.normal(size=9))
        quat = tuple(float(v) for v in rng.normal(size=4) * rng.uniform(0.5, 2.0))  # not unit: normalised
        n = math.sqrt(sum(c * c for c in quat))
        att = frames.euler_ned_to_enu(frames.euler_from_quat(tuple(c / n for c in quat)))
        expected = (frames.ned_to_enu((x, y, z)), frames.ned_to_enu((vx, vy, vz)), att,
                    frames.euler_rates_from_body(att, frames.frd_to_flu((p, q, r))))
        got = frames.paper_state_from_ned(x, y, z, quat, vx, vy, vz, p, q, r)
        for a, b in zip(got, expected, strict=True):
            assert a == pytest.approx(b, rel=1e-12, abs=1e-12)
