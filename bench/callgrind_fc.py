"""Instructions per exchange of the fc process alone (callgrind), against bench_fc.py's fake plant.

    python bench/callgrind_fc.py [--n 2000] [--offboard] [--out-dir DIR]

Runs fc under ``valgrind --tool=callgrind`` with instrumentation off until the measured window (``callgrind_control
-i on/off`` around ``--n`` exchanges after bench_fc.py's warm-up), for fc disarmed, armed (AUTO.LOITER hold) and
armed with ``--log`` (the log writer child is not counted: it runs outside valgrind).

``--offboard``: only the case bench_stack.py flies (the measuring stick of fc's part of the stack): armed in
OFFBOARD with ``--log``, a 50 Hz SET_POSITION_TARGET_LOCAL_NED stream (position, velocity, acceleration, yaw;
stamped 2 s ahead, as ``gcs_scripts.station.client.Vehicle.fly`` sends it) on the API link, whose peer (the default
remote,
as in the stack) has asked for ATTITUDE and LOCAL_POSITION_NED at 50 Hz; the GCS link at its defaults to a discard
port; fc pinned (``--cpu``: no busy-poll, as ``sitl up`` runs it). The plant answers with a fixed hover state; the
exit line's ``fast_exchanges`` says how many the exchange kernel took. ``--out-dir`` keeps the callgrind files
(``callgrind_annotate`` them).

The load-independent measure of fc's per-exchange work (user-space instructions; the syscalls' kernel time is not
in it). A bare Python UDP echo server is measured the same way as the floor.
"""
from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
from collections.abc import Callable
from typing import Any

from bench_fc import ECHO, HOVER  # bench/ is on sys.path: python bench/callgrind_fc.py
from pymavlink.dialects.v20 import common as mavlink

from mavlean import Encoder
from sitl_common import plantlink


def instructions(path: str) -> int:
    with open(path) as f:
        m = re.search(r"^totals:\s+(\d+)", f.read(), re.M)
    assert m is not None, f"{path}: no totals line"
    return int(m.group(1))


def toggle(pid: int, on: bool) -> None:
    subprocess.run(["callgrind_control", "-i", "on" if on else "off", str(pid)], check=True, capture_output=True)


def run_fc(n: int, armed: bool, log: bool, out: str) -> float:
    return _run(n, out, armed=armed, log=log, offboard=False)[0]


def run_offboard(n: int, out: str) -> tuple[float, dict[str, int]]:
    """The stack's case (module docstring): instructions per exchange and fc's exit counters."""
    return _run(n, out, armed=True, log=True, offboard=True)


def _run(n: int, out: str, *, armed: bool, log: bool, offboard: bool) -> tuple[float, dict[str, int]]:
    plant = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    plant.bind(("127.0.0.1", 0))
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    tmp = tempfile.mkdtemp()
    if offboard:  # the stack's: the GCS link to a discard port, the API link's default remote the script; pinned
        links = ["--gcs-remote", "127.0.0.1:9", "--api-remote", f"127.0.0.1:{gcs.getsockname()[1]}",
                 "--cpu", str(max(os.sched_getaffinity(0)))]
    else:
        links = ["--quiet", "--gcs-remote", f"127.0.0.1:{gcs.getsockname()[1]}", "--api-remote", "127.0.0.1:0"]
    cmd = ["valgrind", "--tool=callgrind", "--instr-atstart=no", f"--callgrind-out-file={out}",
           sys.executable, "-m", "fc", "--sim", f"127.0.0.1:{plant.getsockname()[1]}", "--gcs-bind", "0",
           "--api-bind", "0", *links]
    if log:
        cmd += ["--log", os.path.join(tmp, "fc.mcap")]
    errors = open(os.path.join(tmp, "stderr"), "w+")  # noqa: SIM115 - read back after the process ended
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=errors, text=True)
    counters: dict[str, int] = {}
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        match = re.search(r"gcs udp://[\d.]+:(\d+).* api udp://[\d.]+:(\d+)", line)
        assert match is not None, f"fc did not start: {line!r}"
        gcs_port = int(match.group(1))
        fc_api = ("127.0.0.1", int(match.group(2)))
        plant.settimeout(120.0)
        _, fc_addr = plant.recvfrom(1024)
        enc = Encoder(1, 200)
        warm = 500
        total = warm + n + (1750 if offboard else 0)
        grams = [plantlink.encode_state(enc, time_usec=(k + 1) * 2000, state=HOVER, accel_enu=(0, 0, 0),
                                        gravity_mps2=9.8) for k in range(total)]

        def exchange(k: int, stream: Any = None) -> None:
            t = (k + 1) * 2000
            if stream is not None:
                _drain(stream[0])
                if k % STREAM_EVERY == 0:
                    sock, dest, mav = stream
                    sock.sendto(mav.set_position_target_local_ned_encode(
                        (t // 1000 + LEAD_MS) & 0xFFFFFFFF, 1, 1, 1, 2048, *_SAMPLE_NED, 0.0).pack(mav), dest)
            plant.sendto(grams[k], fc_addr)
            while True:
                data, _ = plant.recvfrom(4096)
                if data[7] == 93 and int.from_bytes(data[10:18], "little") == t:
                    return

        for k in range(warm // 2):
            exchange(k)
        if offboard:
            warm, mav_stream = _offboard_start(exchange, warm, gcs, fc_api)
        elif armed:
            mav = mavlink.MAVLink(None, 255, 190)
            gcs.sendto(mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav), ("127.0.0.1", gcs_port))
            gcs.settimeout(60.0)
            while not any(m.get_type() == "COMMAND_ACK" for m in mav.parse_buffer(gcs.recvfrom(65536)[0]) or []):
                pass
        if offboard:
            stream = (gcs, fc_api, mav_stream)
            for k in range(warm, warm + 100):  # the measured window starts on the stream's grid
                exchange(k, stream)
            warm += 100
        else:
            stream = None
            for k in range(warm // 2, warm):
                exchange(k)
        toggle(proc.pid, True)
        for k in range(warm, warm + n):
            exchange(k, stream)
        toggle(proc.pid, False)
    finally:
        proc.terminate()
        proc.wait()
        errors.seek(0)
        for key, value in re.findall(r"(\w+)=(\d+)", errors.read()):
            counters[key] = int(value)
        errors.close()
        shutil.rmtree(tmp, ignore_errors=True)
    return instructions(out) / n, counters


#: The stream's sample (NED position, velocity, acceleration, yaw): where the fixed hover state is, at rest.
_SAMPLE_NED = (-1.0, 0.5, -2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, math.pi / 2 - 0.3)
STREAM_EVERY = 10  # exchanges (2 ms each) between two samples: 50 Hz
LEAD_MS = 2000


def _offboard_start(exchange: Callable[..., None], warm: int, api: socket.socket,
                    fc_api: tuple[str, int]) -> tuple[int, Any]:
    """The GCS script's start (gcs_scripts.station.client.Vehicle.fly): the two streams at 50 Hz, a pre-arm stream of
    samples, OFFBOARD, arm; then the samples stamped LEAD_MS ahead at 50 Hz from the exchange function (it sends
    one every STREAM_EVERY exchanges). Returns the next exchange and the stream's MAVLink encoder."""
    mav = mavlink.MAVLink(None, 255, 190)
    api.settimeout(60.0)

    def command(cmd: int, *params: float) -> None:
        p = (*params, *(0.0,) * (7 - len(params)))
        api.sendto(mav.command_long_encode(1, 1, cmd, 0, *p).pack(mav), fc_api)
        while True:
            for m in mav.parse_buffer(api.recvfrom(65536)[0]) or []:
                if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                    if m.result != mavlink.MAV_RESULT_ACCEPTED:
                        raise RuntimeError(f"fc refused command {cmd}: MAV_RESULT {m.result}")
                    return

    for msg_id in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE):
        command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 20_000)
    api.setblocking(False)
    k = warm
    for _ in range(150):  # 0.3 s of the pre-arm stream
        exchange(k, stream=(api, fc_api, mav))
        k += 1
    api.settimeout(60.0)
    command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6)  # custom mode: PX4 OFFBOARD
    command(400, 1)  # arm
    api.setblocking(False)
    for _ in range(1500):  # 3 s: the queue ahead filled, the vehicle airborne
        exchange(k, stream=(api, fc_api, mav))
        k += 1
    return k, mav


def _drain(sock: socket.socket) -> None:
    """The telemetry fc sent the script (not read: the script's parsing is not fc's cost)."""
    try:
        while True:
            sock.recv(65536)
    except BlockingIOError:
        pass


def run_echo(n: int, out: str) -> float:
    proc = subprocess.Popen(["valgrind", "--tool=callgrind", "--instr-atstart=no", f"--callgrind-out-file={out}",
                             sys.executable, "-c", ECHO], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert proc.stdout is not None
        port = int(proc.stdout.readline())
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(60.0)
        data = bytes(330)
        for _ in range(200):
            s.sendto(data, ("127.0.0.1", port))
            s.recvfrom(4096)
        toggle(proc.pid, True)
        for _ in range(n):
            s.sendto(data, ("127.0.0.1", port))
            s.recvfrom(4096)
        toggle(proc.pid, False)
    finally:
        proc.terminate()
        proc.wait()
    return instructions(out) / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--offboard", action="store_true", help="only the stack's case: OFFBOARD, the API stream, --log")
    ap.add_argument("--out-dir", help="keep the callgrind output files here")
    args = ap.parse_args()
    if shutil.which("valgrind") is None:
        sys.exit("callgrind_fc: valgrind is not installed")
    tmp = args.out_dir or tempfile.mkdtemp()
    os.makedirs(tmp, exist_ok=True)
    if args.offboard:
        per, counters = run_offboard(args.n, os.path.join(tmp, "offboard.out"))
        fast, states = counters.get("fast_exchanges", 0), counters.get("states", 0)
        print(f"fc OFFBOARD + API stream + --log: {per:,.0f} instructions per exchange "
              f"(kernel took {fast} of {states} states; setpoints accepted {counters.get('setpoints', 0)}, "
              f"refused {counters.get('setpoints_refused', 0)})")
        if not args.out_dir:
            shutil.rmtree(tmp, ignore_errors=True)
        return
    print(f"{'case':<22}{'instructions per exchange':>28}")
    print(f"{'udp echo (floor)':<22}{run_echo(args.n, os.path.join(tmp, 'echo.out')):>28,.0f}", flush=True)
    for name, armed, log in [("fc disarmed", False, False), ("fc armed", True, False),
                             ("fc armed + --log", True, True)]:
        out = os.path.join(tmp, name.replace(" ", "_") + ".out")
        print(f"{name:<22}{run_fc(args.n, armed, log, out):>28,.0f}", flush=True)
    if not args.out_dir:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
