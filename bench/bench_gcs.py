"""CPU cost of the GCS script's side of a flight, per exchange: receiving the API link's telemetry and streaming
setpoints, through the client's receive path and, as the baseline in the same run, through mavutil.recv_match.

    python bench/bench_gcs.py [--seconds 20] [--repeat 3]

The telemetry is what fc sends on the API link while ``Vehicle.fly`` streams (``API_RATES_HZ``, ATTITUDE and
LOCAL_POSITION_NED at 50 Hz, CASE_T0 at 1 Hz), scheduled by fc's own ``Streams`` and encoded by its ``Outbox``,
the streams due at one tick in one datagram. Per 20 ms of simulated time this process sends that time's
datagrams to the client's socket, then runs the loop of ``fly()`` on them (``Vehicle.recv_all`` until they are
handled, the vehicle clock from ATTITUDE/LOCAL_POSITION_NED, a SET_POSITION_TARGET_LOCAL_NED per 20 ms of it). CPU time
(``time.process_time``) per simulated second / 500 exchanges; best of ``--repeat``. The wake-ups of a real
flight (one per datagram) are not in it: bench_stack's ``gcs (this)`` line has them.
"""

from __future__ import annotations

import argparse
import socket
import time
from collections.abc import Callable

from fc.control.cascade import Setpoint
from fc.health import sys_status_sensors
from fc.mavlink import telemetry as tm
from fc.mavlink.telemetry import API_RATES_HZ, Outbox, Streams
from gcs_scripts.station.client import Vehicle

# SYS_STATUS's masks of a healthy armed vehicle (fc.health).
HEALTHY = sys_status_sensors(state_seen=True, plant_up=True, gps_present=True, gps_ok=True, battery_ok=True,
                             can_arm=True)

EXCHANGE_US = 2000
V3 = (0.25, -1.5, 3.0)


def builders(ob: Outbox) -> dict[int, Callable[[int], bytes]]:
    """msg_id -> frame(s) at ``t_us``, one per API stream (representative values)."""
    return {
        tm.HEARTBEAT: lambda t: ob.heartbeat(base_mode=157, custom_mode=6 << 16, system_status=4),
        tm.SYS_STATUS: lambda t: ob.sys_status(HEALTHY, errors_comm=0,
                                               battery=(16.5, 3.2, 0.8)),
        tm.EXTENDED_SYS_STATE: lambda t: ob.extended_sys_state(2),
        tm.ATTITUDE: lambda t: ob.attitude(t // 1000, (0.1, -0.2, 0.3), (0.01, 0.02, -0.03)),
        tm.ATTITUDE_QUATERNION: lambda t: ob.attitude_quaternion(t // 1000, (0.9, 0.1, 0.2, 0.3), V3),
        tm.LOCAL_POSITION_NED: lambda t: ob.local_position_ned(t // 1000, (1.0, 2.0, -3.0), V3),
        tm.POSITION_TARGET_LOCAL_NED: lambda t: ob.position_target_local_ned(t // 1000, V3, V3, V3, 0.4, 0.0),
        tm.ATTITUDE_TARGET: lambda t: ob.attitude_target(t // 1000, (1.0, 0.0, 0.0, 0.0), 0.45),
        tm.HOME_POSITION: lambda t: ob.home_position(t, (0.0, 0.0, 0.0), (47.39, 8.54, 488.0)),
        tm.ESTIMATOR_STATUS: lambda t: ob.estimator_status(t, True),
        tm.SYSTEM_TIME: lambda t: ob.system_time(1_700_000_000_000_000 + t, t // 1000),
        tm.DEBUG_VECT: lambda t: ob.debug_vect(tm.ESO_DXYZ, t, V3) + ob.debug_vect(tm.ESO_DRPY, t, V3),
        tm.GLOBAL_POSITION_INT: lambda t: ob.global_position_int(t // 1000, (47.39, 8.54, 490.0), 2.0, V3, 0.7),
        tm.GPS_RAW_INT: lambda t: ob.gps_raw_int(t, (47.39, 8.54, 490.0), V3),
        tm.GPS_GLOBAL_ORIGIN: lambda t: ob.gps_global_origin(t, (47.39, 8.54, 488.0)),
        tm.VFR_HUD: lambda t: ob.vfr_hud(V3, 0.7, 0.5, 490.0),
        tm.BATTERY_STATUS: lambda t: ob.battery_status(voltage_v=16.4, current_a=3.0, used_mah=120.0,
                                                       remaining=0.8, n_cells=4, charge_state=1),
        tm.MISSION_CURRENT: lambda t: ob.message("MISSION_CURRENT", {"seq": 0, "total": 0, "mission_state": 1,
                                                                    "mission_mode": 0}),
    }


def telemetry(seconds: float, t0_us: int = 1_000_000) -> tuple[list[list[bytes]], list[int]]:
    """Datagrams per 20 ms of simulated time, and the number of messages in them."""
    ob = Outbox(1)
    build = builders(ob)
    streams = Streams(API_RATES_HZ)
    streams.due(t0_us)  # started before the flight
    for msg_id in (tm.LOCAL_POSITION_NED, tm.ATTITUDE):  # fly(): SET_MESSAGE_INTERVAL, one tick apart
        streams.set_interval(msg_id, 20_000)
        streams.due(t0_us + EXCHANGE_US)
    chunks: list[list[bytes]] = []
    counts: list[int] = []
    t = t0_us + 2 * EXCHANGE_US
    for _ in range(round(seconds * 50)):
        chunk = []
        messages = 0
        for _k in range(10):
            data = b""
            if t % 1_000_000 == 0:
                data += ob.named_value_int(t // 1000, "CASE_T0", t0_us // 1000)
                messages += 1
            if t >= streams.next_us:
                due = streams.due(t)
                data += b"".join(build[m](t) for m in due)
                messages += len(due) + (tm.DEBUG_VECT in due)
            if data:
                chunk.append(data)
            t += EXCHANGE_US
        chunks.append(chunk)
        counts.append(messages)
    return chunks, counts


def fly_on(vehicle: Vehicle, chunks: list[list[bytes]], counts: list[int]) -> float:
    """fly()'s loop over the chunks (``counts``: their messages); CPU seconds."""
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
    dest = ("127.0.0.1", vehicle.local_port)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the setpoints' destination (fc)
    sink.bind(("127.0.0.1", 0))
    vehicle.conn.clients.add(sink.getsockname())
    sp = Setpoint(pos=(1.0, 2.0, 3.0), vel=(0.1, 0.2, 0.3), acc=(0.0, 0.0, 0.0), yaw_rad=0.5)
    for data in chunks[0]:  # mavutil's first datagram (the wire protocol), outside the measurement
        tx.sendto(data, dest)
    for _ in range(counts[0]):
        vehicle.recv(1.0)
    period_ms = 20.0
    k = 0
    t0_ms = vehicle.time_boot_ms
    cpu = 0.0
    for chunk, count in zip(chunks[1:], counts[1:], strict=True):
        for data in chunk:
            tx.sendto(data, dest)
        c0 = time.process_time()
        mav = vehicle.conn.mav
        goal = mav.total_packets_received + count
        while mav.total_packets_received < goal:  # stream.fly_leg's loop
            vehicle.pose_seen = False
            if not vehicle.recv_all(1.0) or not vehicle.pose_seen:
                continue
            t_ms = vehicle.time_boot_ms - t0_ms
            while k * period_ms <= t_ms:
                vehicle.send_setpoint(sp, stamp_ms=t0_ms + round(k * period_ms))
                k += 1
        cpu += time.process_time() - c0
        while True:  # the setpoints, as fc would read them (outside the measurement)
            try:
                sink.recvfrom(4096, socket.MSG_DONTWAIT)
            except BlockingIOError:
                break
    tx.close()
    sink.close()
    return cpu


def measure(lean: bool, chunks: list[list[bytes]], counts: list[int]) -> float:
    vehicle = Vehicle("udpin:127.0.0.1:0")
    if not lean:
        vehicle.receiver = None  # mavutil.recv_match, as before the lean path
    try:
        return fly_on(vehicle, chunks, counts)
    finally:
        vehicle.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds of telemetry")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--path", choices=("both", "lean", "recv_match", "none"), default="both",
                    help="one path only (e.g. under valgrind --tool=callgrind: instructions per exchange from the "
                         "difference of two --seconds)")
    args = ap.parse_args()
    chunks, counts = telemetry(args.seconds)
    messages = sum(counts)
    exchanges = args.seconds * 500
    grams = sum(len(c) for c in chunks)
    print(f"{args.seconds:g} s of API telemetry: {grams} datagrams, {messages} messages "
          f"({grams / args.seconds:.0f} datagrams and {messages / args.seconds:.0f} messages per simulated second)")
    paths = {"both": (False, True), "lean": (True,), "recv_match": (False,), "none": ()}[args.path]
    best: dict[bool, float] = {}
    for _ in range(max(1, args.repeat)):
        for lean in paths:
            cpu = measure(lean, chunks, counts)
            best[lean] = min(best.get(lean, cpu), cpu)
    for lean, name in ((False, "mavutil.recv_match"), (True, "client (lean receive)")):
        if lean in best:
            print(f"  {name:<24} {best[lean] / exchanges * 1e6:6.2f} us CPU per exchange "
                  f"({best[lean] / messages * 1e6:.2f} us per message)")
    if len(best) == 2:
        print(f"ratio recv_match / lean: {best[False] / best[True]:.1f}")


if __name__ == "__main__":
    main()
