"""Micro-benchmark: mavlean vs pymavlink for the lockstep HIL messages.

Run from the repository root::

    python bench/bench_codec.py [--number N] [--repeat R]

Prints microseconds per call (best of R runs of N calls) for encoding and
parsing HIL_ACTUATOR_CONTROLS, ODOMETRY and HIL_SENSOR with both libraries,
and the cost of one lockstep exchange: the plant encodes ODOMETRY+HIL_SENSOR
(sent as one datagram), the controller parses it, encodes
HIL_ACTUATOR_CONTROLS, and the plant parses that.

pymavlink is measured the way it is normally used: ``mav.<msg>_send(...)``
into a no-op file for encoding and ``mav.parse_buffer(datagram)`` for parsing
(fastcrc is used by both libraries when installed).
"""

from __future__ import annotations

import argparse
import sys
import timeit
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pymavlink.dialects.v20 import common as mavlink2

import mavlean
from mavlean.crc import crc16_pure

ODOMETRY_KW: dict[str, Any] = {
    "time_usec": 1_234_567_890,
    "frame_id": mavlink2.MAV_FRAME_LOCAL_NED,
    "child_frame_id": mavlink2.MAV_FRAME_BODY_FRD,
    "x": 1.25,
    "y": -3.5,
    "z": -10.125,
    "q": (0.9981, 0.0123, -0.0456, 0.0389),
    "vx": 0.51,
    "vy": -0.22,
    "vz": 0.03,
    "rollspeed": 0.011,
    "pitchspeed": -0.021,
    "yawspeed": 0.0051,
}
ODOMETRY_PYMAV_KW: dict[str, Any] = {
    **ODOMETRY_KW,
    "pose_covariance": mavlean.UNKNOWN_COVARIANCE,
    "velocity_covariance": mavlean.UNKNOWN_COVARIANCE,
}
HIL_SENSOR_KW: dict[str, Any] = {
    "time_usec": 1_234_567_890,
    "xacc": 0.12,
    "yacc": -0.08,
    "zacc": -9.79,
    "xgyro": 0.011,
    "ygyro": -0.021,
    "zgyro": 0.0051,
    "xmag": 0.21,
    "ymag": 0.02,
    "zmag": 0.43,
    "abs_pressure": 1012.5,
    "diff_pressure": 0.4,
    "pressure_alt": 10.125,
    "temperature": 21.5,
    "fields_updated": 0x1FFF,
}
HIL_ACT_KW: dict[str, Any] = {
    "time_usec": 1_234_567_890,
    "controls": (0.61, 0.62, 0.59, 0.6) + (0.0,) * 12,
    "mode": mavlink2.MAV_MODE_FLAG_SAFETY_ARMED | mavlink2.MAV_MODE_FLAG_HIL_ENABLED,
    "flags": 1,
}


class _NullFile:
    def write(self, _buf: bytes) -> None:
        pass


def best_us(fn: Callable[[], object], number: int, repeat: int) -> float:
    """Best-of-``repeat`` time per call of ``fn`` in microseconds."""
    timer = timeit.Timer(fn)
    return min(timer.repeat(repeat=repeat, number=number)) / number * 1e6


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark and print a table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--number", type=int, default=20000, help="calls per run")
    ap.add_argument("--repeat", type=int, default=5, help="runs (best is reported)")
    args = ap.parse_args(argv)
    number, repeat = args.number, args.repeat

    enc = mavlean.Encoder(1, 1)
    parser = mavlean.Parser()
    mav = mavlink2.MAVLink(_NullFile(), srcSystem=1, srcComponent=1)
    mav_rx = mavlink2.MAVLink(None, srcSystem=255, srcComponent=0)

    odo = enc.odometry(**ODOMETRY_KW)
    sens = enc.hil_sensor(**HIL_SENSOR_KW)
    act = enc.hil_actuator_controls(**HIL_ACT_KW)
    state = odo + sens
    assert [f.msg_id for f in parser.feed(state)] == [331, 107]
    assert len(mav_rx.parse_buffer(state) or []) == 2

    rows: list[tuple[str, float, float]] = []

    def row(name: str, ml: Callable[[], object], pm: Callable[[], object]) -> None:
        rows.append((name, best_us(ml, number, repeat), best_us(pm, number, repeat)))

    row(
        "encode HIL_ACTUATOR_CONTROLS",
        lambda: enc.hil_actuator_controls(**HIL_ACT_KW),
        lambda: mav.hil_actuator_controls_send(**HIL_ACT_KW),
    )
    row(
        "encode ODOMETRY",
        lambda: enc.odometry(**ODOMETRY_KW),
        lambda: mav.odometry_send(**ODOMETRY_PYMAV_KW),
    )
    row(
        "encode HIL_SENSOR",
        lambda: enc.hil_sensor(**HIL_SENSOR_KW),
        lambda: mav.hil_sensor_send(**HIL_SENSOR_KW),
    )
    row("parse HIL_ACTUATOR_CONTROLS", lambda: parser.feed(act), lambda: mav_rx.parse_buffer(act))
    row("parse ODOMETRY", lambda: parser.feed(odo), lambda: mav_rx.parse_buffer(odo))
    row("parse HIL_SENSOR", lambda: parser.feed(sens), lambda: mav_rx.parse_buffer(sens))
    row(
        "parse ODOMETRY+HIL_SENSOR datagram",
        lambda: parser.feed(state),
        lambda: mav_rx.parse_buffer(state),
    )

    def exchange_mavlean() -> object:
        datagram = enc.odometry(**ODOMETRY_KW) + enc.hil_sensor(**HIL_SENSOR_KW)
        parser.feed(datagram)
        return parser.feed(enc.hil_actuator_controls(**HIL_ACT_KW))

    out: list[bytes] = []

    class _Capture:
        write = staticmethod(out.append)

    mav_tx = mavlink2.MAVLink(_Capture(), srcSystem=1, srcComponent=1)

    def exchange_pymavlink() -> object:
        mav_tx.odometry_send(**ODOMETRY_PYMAV_KW)
        mav_tx.hil_sensor_send(**HIL_SENSOR_KW)
        mav_rx.parse_buffer(out[-2] + out[-1])
        mav_tx.hil_actuator_controls_send(**HIL_ACT_KW)
        result = mav_rx.parse_buffer(out[-1])
        out.clear()
        return result

    row("exchange (enc+parse ODO+SENS, enc+parse ACT)", exchange_mavlean, exchange_pymavlink)

    width = max(len(r[0]) for r in rows)
    print(
        f"mavlean {'(fastcrc)' if mavlean.HAVE_FASTCRC else '(pure-Python CRC)'} vs "
        f"pymavlink; best of {repeat} x {number} calls, microseconds per call"
    )
    print(f"{'':{width}}  {'mavlean':>9}  {'pymavlink':>9}  {'speedup':>7}")
    for name, ml, pm in rows:
        print(f"{name:{width}}  {ml:9.2f}  {pm:9.2f}  {pm / ml:6.1f}x")
    crc_fast = best_us(lambda: mavlean.crc16(odo[1:]), number, repeat)
    crc_slow = best_us(lambda: crc16_pure(odo[1:]), max(number // 20, 100), repeat)
    print(
        f"CRC of one ODOMETRY frame ({len(odo) - 1} bytes): "
        f"{crc_fast:.2f} us with crc16 in use, {crc_slow:.2f} us pure Python"
    )


if __name__ == "__main__":
    main()
