"""Foxglove channels: in the logs (decoded with the mcap reader and protobuf) and live over the WebSocket."""

from __future__ import annotations

import base64
import itertools
import json
import math
import re
import struct
import threading
from pathlib import Path
from typing import Any

import pymap3d
import pytest
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory

from fc.control.cascade import Setpoint
from fc.geo import DEFAULT_HOME
from sitl_common.frames import quat_from_euler
from sitl_common.mcaplog import read_messages

pytestmark = pytest.mark.sitl

ARM_LENGTH_M = 0.255  # simlink/defaults.yaml and fc/defaults.yaml
TARGET = (0.6, -0.3, 5.5)
YAW = 0.4
GUST = {"kind": "pulse", "channel": "x", "start_s": 1.0, "end_s": 5.0, "amplitude": 1.5}


def _decoded(path: Path) -> dict[str, list[tuple[str, int, Any]]]:
    """Every protobuf message of ``path`` by topic: (schema name, log time, decoded message)."""
    out: dict[str, list[tuple[str, int, Any]]] = {}
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        topics = [c.topic for c in summary.channels.values() if c.message_encoding == "protobuf"]
        for schema, channel, message, decoded in reader.iter_decoded_messages(topics=topics):
            out.setdefault(channel.topic, []).append((schema.name, message.log_time, decoded))
    return out


def _json(path: Path, topic: str) -> dict[int, dict[str, Any]]:
    return {t: r for _, t, r in read_messages(path, topics=[topic])}


def _quat_xyzw(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    w, x, y, z = quat_from_euler(phi, theta, psi)
    return (x, y, z, w)


@pytest.mark.sitl_scenario(initial_position_m=[0.0, 0.0, 5.0], ground=False, disturbance=[GUST])
def test_logs_carry_foxglove_pose_setpoint_scene_and_estimates(sitl_vehicle):
    sitl_vehicle.fly(lambda t: Setpoint(pos=TARGET, yaw_rad=YAW), duration_s=6.0)
    sitl_vehicle.stack.stop()  # the logs are complete
    root = Path(sitl_vehicle.stack.log_dir)
    sim, fc = _decoded(root / "sim.mcap"), _decoded(root / "fc.mcap")
    names = {topic: msgs[0][0] for topic, msgs in {**sim, **fc}.items()}
    assert names == {"/sim/tf": "foxglove.FrameTransform", "/sim/scene": "foxglove.SceneUpdate",
                     "/fc/tf": "foxglove.FrameTransform", "/fc/scene": "foxglove.SceneUpdate",
                     "/fc/setpoint": "foxglove.PoseInFrame", "/sim/location": "foxglove.LocationFix",
                     "/fc/location": "foxglove.LocationFix", "/fc/status_log": "foxglove.Log"}
    # The status log: a line at each change of fc's status records, the first disarmed, then armed in OFFBOARD.
    lines = [m.message for _, _, m in fc["/fc/status_log"]]
    assert lines[0].split()[:2] == ["POSCTL", "disarmed"] or "disarmed" in lines[0]
    assert any(line.startswith("OFFBOARD armed IN_AIR") for line in lines), lines

    # LocationFix: the true position placed from the default home (fc's and simlink's), at the scene rate.
    states_by_t = _json(root / "sim.mcap", "/sim/state")
    for _, t_ns, fix in sim["/sim/location"]:
        s = states_by_t[t_ns]["state"]
        lat, lon, alt = pymap3d.enu2geodetic(s[0], s[1], s[2], *DEFAULT_HOME)
        # sitl_common.geodesy: pymap3d's formulas in scalar math, ~1e-14 deg and ~2e-9 m from pymap3d's numpy
        assert (fix.latitude, fix.longitude) == pytest.approx((lat, lon), abs=1e-9)
        assert fix.altitude == pytest.approx(alt, abs=1e-8)
    assert len(sim["/sim/location"]) >= 50 and len(fc["/fc/location"]) >= 50

    # True pose: every transform is the plant's state at its log time (simulated), at 50 Hz.
    states = {t: r for t, r in _json(root / "sim.mcap", "/sim/state").items()}
    tfs = sim["/sim/tf"]
    span_s = (max(states) - min(states)) * 1e-9
    assert len(tfs) == pytest.approx(50 * span_s, abs=2)
    for _, t_ns, tf in tfs:
        s = states[t_ns]["state"]
        assert (tf.parent_frame_id, tf.child_frame_id) == ("world", "body")
        assert tf.timestamp.ToNanoseconds() == t_ns
        assert (tf.translation.x, tf.translation.y, tf.translation.z) == (s[0], s[1], s[2])
        q = (tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w)
        assert q == pytest.approx(_quat_xyzw(s[3], s[4], s[5]), abs=1e-12)
    last = tfs[-1][2]
    assert (last.translation.x, last.translation.y, last.translation.z) == pytest.approx(TARGET, abs=0.05)
    assert 2 * math.atan2(last.rotation.z, last.rotation.w) == pytest.approx(YAW, abs=0.02)

    # Measured pose (fc.mcap) follows the true one; the setpoint is the one flown.
    ticks = _json(root / "fc.mcap", "/fc/tick")
    for _, t_ns, tf in fc["/fc/tf"]:
        assert tf.child_frame_id == "body_measured"
        m = ticks[t_ns]["meas"]
        # /fc/tick is JSON with 9 significant digits; the transform carries the full double
        assert (tf.translation.x, tf.translation.y, tf.translation.z) == pytest.approx(m[:3], rel=1e-8, abs=1e-12)
        if t_ns in states:
            s = states[t_ns]["state"]
            assert math.dist((m[0], m[1], m[2]), s[:3]) < 0.05
    sp = fc["/fc/setpoint"][-1][2]
    assert (sp.pose.position.x, sp.pose.position.y, sp.pose.position.z) == pytest.approx(TARGET, abs=1e-6)
    assert 2 * math.atan2(sp.pose.orientation.z, sp.pose.orientation.w) == pytest.approx(YAW, abs=1e-6)

    # The scene: a vehicle with four rotors at the arm length, locked to the body frame; its trail ends where
    # the vehicle is; fc's reference path ends at the target. 10 Hz.
    scenes = sim["/sim/scene"]
    assert len(scenes) == pytest.approx(10 * span_s, abs=2)
    entities = {e.id: e for e in scenes[-1][2].entities}
    vehicle = entities["vehicle"]
    assert vehicle.frame_id == "body" and vehicle.frame_locked
    radii = [math.hypot(c.pose.position.x, c.pose.position.y) for c in vehicle.cylinders]
    assert radii == pytest.approx([ARM_LENGTH_M] * 4)
    assert {round(c.size.x, 6) for c in vehicle.cylinders} == {round(0.9 * ARM_LENGTH_M, 6)}
    end = entities["vehicle_trail"].lines[0].points[-1]
    assert (end.x, end.y, end.z) == pytest.approx(TARGET, abs=0.05)
    fc_entities = {e.id: e for e in fc["/fc/scene"][-1][2].entities}
    ref = fc_entities["reference_path"].lines[0].points
    assert (ref[-1].x, ref[-1].y, ref[-1].z) == pytest.approx(TARGET, abs=1e-6)
    assert "vehicle_measured" in fc_entities

    # Plottable: the ESO's estimate of x beside the injected gust; at the end of the gust it has it.
    dist = _json(root / "sim.mcap", "/sim/disturbance")
    eso = _json(root / "fc.mcap", "/fc/eso")
    err = _json(root / "fc.mcap", "/fc/position_error")
    assert set(dist[max(dist)]) == {"x", "y", "z", "roll", "pitch", "yaw"} == set(eso[max(eso)])
    t_arm = min(t for t, r in ticks.items() if r["armed"])
    t_probe = t_arm + 4_900_000_000  # case time 4.9 s: the gust has held 3.9 s
    probe = min(eso, key=lambda t: abs(t - t_probe))
    assert dist[probe]["x"] == GUST["amplitude"]
    assert eso[probe]["x"] == pytest.approx(GUST["amplitude"], abs=0.15)
    assert eso[probe]["x"] == pytest.approx(ticks[probe]["z3"][0], rel=1e-8)
    final = err[max(err)]
    assert final["norm"] == pytest.approx(math.sqrt(final["x"] ** 2 + final["y"] ** 2 + final["z"] ** 2))
    assert final["norm"] < 0.05


class FoxgloveClient:
    """A Foxglove WebSocket client in a thread (protocol foxglove.websocket.v1, which foxglove-sdk 0.30 serves
    only under the subprotocol name foxglove.sdk.v1: asked for foxglove.websocket.v1 alone it answers HTTP 400,
    so the client offers both names, the new one first): collects the advertised
    channels, subscribes to ``topics`` as they are advertised, decodes each message with the advertised
    protobuf schema; ``got[topic]`` is a list of (log time ns, decoded message)."""

    def __init__(self, port: int, topics: list[str]) -> None:
        # Without websockets (a test extra) the test that makes a client is skipped, not timed out in a thread.
        self._connect = pytest.importorskip("websockets.sync.client").connect
        self.port = port
        self.topics = topics
        self.advertised: dict[str, dict[str, Any]] = {}
        self.got: dict[str, list[tuple[int, Any]]] = {t: [] for t in topics}
        self.subprotocol: str | None = None
        self.cond = threading.Condition()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def wait(self, predicate: Any, timeout_s: float) -> bool:
        with self.cond:
            return self.cond.wait_for(predicate, timeout=timeout_s)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def _run(self) -> None:
        connect = self._connect
        decoders: dict[int, tuple[str, Any]] = {}
        with connect(f"ws://127.0.0.1:{self.port}", subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
                     open_timeout=10) as ws:
            self.subprotocol = ws.subprotocol
            while not self._stop.is_set():
                try:
                    frame = ws.recv(timeout=0.2)
                except TimeoutError:
                    continue
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg.get("op") != "advertise":
                        continue
                    subs = []
                    for ch in msg["channels"]:
                        with self.cond:
                            self.advertised[ch["topic"]] = ch
                            self.cond.notify_all()
                        if ch["topic"] in self.topics:
                            schema = Schema(id=1, name=ch["schemaName"], encoding=ch["schemaEncoding"],
                                            data=base64.b64decode(ch["schema"]))
                            sub_id = len(decoders) + 1
                            decoders[sub_id] = (ch["topic"], DecoderFactory().decoder_for(ch["encoding"], schema))
                            subs.append({"id": sub_id, "channelId": ch["id"]})
                    if subs:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                elif frame[0] == 0x01:  # message data: opcode u8, subscription id u32, log time u64, payload
                    sub_id, t_ns = struct.unpack_from("<IQ", frame, 1)
                    topic, decode = decoders[sub_id]
                    with self.cond:
                        self.got[topic].append((t_ns, decode(frame[13:])))
                        self.cond.notify_all()


FRAMES = 30  # poses the live viewer gets at least


def _xyz(tf: Any) -> tuple[float, float, float]:
    return (tf.translation.x, tf.translation.y, tf.translation.z)


@pytest.mark.sitl_scenario(foxglove=True, speed="4")  # paced: a viewer's 50 Hz wall is every 80 ms simulated
def test_live_websocket_pose_follows_the_vehicle(sitl_vehicle):
    client = FoxgloveClient(sitl_vehicle.foxglove.port, ["/sim/tf"])
    got = client.got["/sim/tf"]
    try:
        assert client.wait(lambda: bool(got), 30.0), "no /sim/tf from the live server"
        sitl_vehicle.fly(lambda t: Setpoint(pos=(0.5, 0.0, 2.0)), duration_s=5.0)
        # The live server sends at most 50 Hz of wall time: ~60 poses in the 5 s flown (1.25 s of wall time at
        # 4x), fewer where the machine is too loaded to keep 4x. Hold the target on until FRAMES have come (each
        # further second simulated adds a fourth of a second of wall time for the server to send in).
        for _ in range(60):
            with client.cond:
                if len(got) >= FRAMES:
                    break
            sitl_vehicle.fly(lambda t: Setpoint(pos=(0.5, 0.0, 2.0)), duration_s=1.0)
        pos = sitl_vehicle.last["LOCAL_POSITION_NED"]
        t_pos = pos.time_boot_ms * 1_000_000  # simulated time (fc's clock is simlink's time_usec)
        # the view lags the vehicle by a live period (20 ms wall, up to ~0.4 s simulated at 20x) and a datagram
        assert client.wait(lambda: got[-1][0] >= t_pos - 1_000_000_000, 10.0)
        sitl_vehicle.stack.stop()  # the log is complete: the truth to compare with
        with client.cond:
            seen = list(got)
    finally:
        client.close()
    assert client.subprotocol == "foxglove.sdk.v1"
    times = [t for t, _ in seen]
    assert len(seen) >= FRAMES and times == sorted(times)
    # at most 50 Hz in simulated time (and in wall time: at --speed max far fewer per simulated second)
    assert min(b - a for a, b in itertools.pairwise(times)) >= 20_000_000
    # every pose the viewer got is the plant's true state at its time stamp, bit for bit
    states = _json(Path(sitl_vehicle.stack.log_dir) / "sim.mcap", "/sim/state")
    for t_ns, tf in seen:
        assert _xyz(tf) == tuple(states[t_ns]["state"][:3])
    assert _xyz(seen[0][1])[2] == pytest.approx(0.0, abs=0.01)  # on the ground at first
    assert _xyz(seen[-1][1]) == pytest.approx((pos.y, pos.x, -pos.z), abs=0.05)  # ENU of the vehicle's NED report
    assert _xyz(seen[-1][1]) == pytest.approx((0.5, 0.0, 2.0), abs=0.05)


def test_sitl_up_foxglove_serves_every_vehicle(tmp_path: Path) -> None:
    from test_sitl_up import _ctrl_c, _sitl_up

    with _sitl_up("--instances", "2", "--speed", "max", "--free-ports", "--foxglove", "0", timeout_s=90) as child:
        port = int(re.search(r"Foxglove WebSocket on ws://127\.0\.0\.1:(\d+)", child.text()).group(1))
        client = FoxgloveClient(port, ["/sim/tf", "/vehicle1/sim/tf", "/vehicle1/fc/tf"])
        try:
            wanted = {"/sim/tf", "/sim/scene", "/fc/tf", "/fc/setpoint", "/fc/scene", "/fc/eso",
                      "/vehicle1/sim/tf", "/vehicle1/fc/scene"}
            assert client.wait(lambda: wanted <= set(client.advertised) and all(client.got.values()), 30.0), \
                sorted(client.advertised)
            with client.cond:
                tf0, tf1 = client.got["/sim/tf"][-1][1], client.got["/vehicle1/sim/tf"][-1][1]
                meas1 = client.got["/vehicle1/fc/tf"][-1][1]
        finally:
            client.close()
        assert (tf0.child_frame_id, tf1.child_frame_id, meas1.child_frame_id) == \
            ("body", "vehicle1/body", "vehicle1/body_measured")
        assert client.advertised["/fc/scene"]["schemaName"] == "foxglove.SceneUpdate"
        assert client.advertised["/fc/eso"]["encoding"] == "cdr"  # a binary record (sitl_common.mcaplog)
        assert client.advertised["/fc/eso"]["schemaEncoding"] == "ros2msg"
        assert _xyz(tf1) == pytest.approx((0.0, 0.0, 0.0), abs=0.01)  # landed at the origin
        assert _ctrl_c(child) == 0


def test_sitl_up_foxglove_port_in_use_is_refused() -> None:
    import socket
    import subprocess
    import sys

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        out = subprocess.run([sys.executable, "-m", "gcs_scripts.cli", "up", "--free-ports", "--foxglove", str(port)],
                             capture_output=True, text=True, timeout=60)
    assert out.returncode == 1
    assert f"cannot serve Foxglove on port {port}" in out.stderr and "in use" in out.stderr
