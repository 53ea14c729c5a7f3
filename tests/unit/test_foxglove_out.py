"""The Foxglove channels the log writer derives (sitl_common.foxglove_out), the live datagrams, the docs layout."""

from __future__ import annotations

import io
import json
import math
import socket
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from fc.log import TICK_FIELDS, TICK_FORMAT
from gcs_scripts.station import foxglove_layout
from simlink.link.fastlink import STATE_FORMAT
from sitl_common import foxglove_out
from sitl_common.frames import quat_from_euler
from sitl_common.logwriter import AsyncMcapLog
from sitl_common.mcaplog import CDR_HEADER, RecordFormat, read_messages


def test_quaternion_zyx_is_the_frames_modules_quaternion() -> None:
    rng = np.random.default_rng(7)
    for phi, theta, psi in rng.uniform(-3.0, 3.0, size=(50, 3)):
        w, x, y, z = quat_from_euler(phi, theta, psi)
        assert foxglove_out.quaternion_zyx(phi, theta, psi) == pytest.approx((x, y, z, w), abs=1e-12)


def test_rates_are_simulated_time_and_restart_when_time_goes_back() -> None:
    got: list[tuple[int, int]] = []
    d = foxglove_out.Deriver(foxglove_out.SIM_SOURCE, STATE_FORMAT.fields, lambda i, t, b: got.append((i, t)))
    values = (0.0,) * STATE_FORMAT.width
    for k in range(500):  # 1 s of 2 ms exchanges
        d.feed(k * 2_000_000, values)
    tf = [t for i, t in got if i == 0]
    assert len(tf) == 50 and tf[:2] == [0, 20_000_000]
    assert sum(1 for i, _ in got if i == 1) == 10  # scene 10 Hz
    got.clear()
    d.feed(0, values)  # a restarted plant: time back at 0
    assert (0, 0) in got


def test_live_sender_holds_each_topic_to_a_display_rate_of_its_clock() -> None:
    wall = [0]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        sender = foxglove_out.LiveSender(f"127.0.0.1:{rx.getsockname()[1]}", clock=lambda: wall[0])
        d = foxglove_out.Deriver(foxglove_out.SIM_SOURCE, STATE_FORMAT.fields, lambda *a: None)
        tf, scene = d.channels()[0], d.channels()[1]
        allowed = {tf.topic: 0, scene.topic: 0}
        for k in range(1000):  # 1 s of wall time in 1 ms steps: a simulation far faster than real time
            wall[0] = k * 1_000_000
            for spec in (tf, scene):
                allowed[spec.topic] += sender.due(spec)
        sender.close()
    assert allowed == {tf.topic: 50, scene.topic: 10}


def _records(path: Path, home: dict[str, float] | None) -> None:
    log = AsyncMcapLog(path, meta={"arm_length_m": 0.4, **({"home": home} if home else {})})
    ch = log.record_channel(foxglove_out.SIM_SOURCE, STATE_FORMAT)
    for k in range(200):  # 0.4 s; the vehicle at E 100 m, N 200 m, up 10 m, yawed 0.5 rad
        state = (100.0, 200.0, 10.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        head = (k * 2000, k * 2000, 1, 0, *state)
        log.write_record(ch, k * 2_000_000, (*head, *(0.0,) * (STATE_FORMAT.width - len(head))))
    log.close()


def test_location_fix_once_a_geodetic_home_is_given(tmp_path: Path) -> None:
    home = {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0}
    _records(tmp_path / "home.mcap", home)
    _records(tmp_path / "none.mcap", None)
    with open(tmp_path / "home.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        fixes = [(s.name, m) for s, _, _, m in reader.iter_decoded_messages(topics=["/sim/location"])]
        f.seek(0)
        scenes = [m for _, _, _, m in make_reader(f, decoder_factories=[DecoderFactory()])
                  .iter_decoded_messages(topics=["/sim/scene"])]
    assert len(fixes) == 4 and {name for name, _ in fixes} == {"foxglove.LocationFix"}
    fix = fixes[-1][1]
    # 200 m north, 100 m east of 47 N 8 E, 410 m up on WGS84: meridian radius M, prime-vertical radius N there
    a_m, e2, phi = 6_378_137.0, 6.69437999014e-3, math.radians(47.0)
    m_m = a_m * (1 - e2) / (1 - e2 * math.sin(phi) ** 2) ** 1.5
    n_m = a_m / math.sqrt(1 - e2 * math.sin(phi) ** 2)
    assert fix.latitude == pytest.approx(47.0 + math.degrees(200.0 / (m_m + 410.0)), abs=1e-7)  # ~1 cm
    assert fix.longitude == pytest.approx(8.0 + math.degrees(100.0 / ((n_m + 410.0) * math.cos(phi))), abs=1e-7)
    assert fix.altitude == pytest.approx(410.0, abs=0.01)
    assert fix.frame_id == "body"
    # the scene's rotors sit at the configured arm length (0.4 m)
    rotors = next(e for e in scenes[-1].entities if e.id == "vehicle").cylinders
    assert [math.hypot(c.pose.position.x, c.pose.position.y) for c in rotors] == pytest.approx([0.4] * 4)
    with open(tmp_path / "none.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    assert "/sim/location" not in {c.topic for c in summary.channels.values()}
    assert len([r for _, _, r in read_messages(tmp_path / "none.mcap", topics=["/sim/state"])]) == 200


def test_file_channels_off_leaves_the_log_as_it_was(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(foxglove_out.LOGS_ENV, "0")
    _records(tmp_path / "off.mcap", None)
    with open(tmp_path / "off.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    assert {c.topic for c in summary.channels.values()} == {"/sim/state"}


def test_live_server_counts_a_malformed_datagram_and_keeps_serving() -> None:
    from gcs_scripts.station.foxglove_live import LiveServer

    with LiveServer(port=0) as live, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        host, port = live.ingest_address.split(":")
        tx.sendto(b"\x01\x02", (host, int(port)))  # too short
        tx.sendto(foxglove_out.pack_live("/x", "NoSuchSchema", 5, b"{}"), (host, int(port)))  # unknown schema
        plot = foxglove_out.PLOT_FORMATS["quad_eso_sitl/msg/Disturbance"]
        message = CDR_HEADER + plot.pack((1.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        tx.sendto(foxglove_out.pack_live("/sim/disturbance", plot.schema_name, 5, message), (host, int(port)))
        assert live.wait_for(lambda: live.received + live.malformed >= 3, timeout_s=10.0)
        assert (live.malformed, live.received) == (2, 1)


def _topics(layout: dict) -> set[str]:
    out = set()
    for panel_id, config in layout["configById"].items():
        out |= set(config.get("topics", {}))
        out |= {p["value"].split(".", 1)[0] for p in config.get("paths", [])}
        if panel_id.startswith("map!"):
            out.add(config["followTopic"])
        if panel_id.startswith("RosOut!"):  # the app's Log panel
            out.add(config["topicToRender"])
    return out


def _leaves(node: str | dict) -> list[str]:
    return [node] if isinstance(node, str) else _leaves(node["first"]) + _leaves(node["second"])


def test_docs_layout_is_the_generated_one_and_shows_only_channels_that_exist() -> None:
    shipped = foxglove_layout.LAYOUT_PATH.read_text(encoding="utf-8")
    assert shipped == foxglove_layout.layout_json(), "regenerate: python -m gcs_scripts.station.foxglove_layout"
    layout = json.loads(shipped)
    home = foxglove_out.GeodeticHome(lat_deg=0.0, lon_deg=0.0)
    sim = foxglove_out.Deriver(foxglove_out.SIM_SOURCE, STATE_FORMAT.fields, lambda *a: None, home=home)
    fc = foxglove_out.Deriver(foxglove_out.FC_SOURCE, TICK_FIELDS, lambda *a: None, home=home)
    channels = {c.topic: c for c in sim.channels() + fc.channels()}
    channels.update((c.topic, c) for c in foxglove_out.StatusDeriver(lambda *a: None).channels())
    channels[foxglove_out.PLAN_TOPIC] = foxglove_out.ChannelSpec(foxglove_out.PLAN_TOPIC, "foxglove.SceneUpdate",
                                                                 "protobuf", b"", "protobuf")
    assert _topics(layout) <= set(channels)
    assert sorted(_leaves(layout["layout"])) == sorted(layout["configById"])
    (three_d,) = [c for k, c in layout["configById"].items() if k.startswith("3D!")]
    assert three_d["followTf"] == sim.frame and three_d["fixedFrame"] == foxglove_out.WORLD
    plotted = {p["value"] for c in layout["configById"].values() for p in c.get("paths", [])}
    for value in plotted:  # each plotted field is a field of its channel's schema (a binary record's ros2msg)
        topic, field = value.split(".", 1)
        spec = channels[topic]
        assert (spec.schema_encoding, spec.message_encoding) == ("ros2msg", "cdr")
        fields = RecordFormat.from_msgdef(spec.schema_name, spec.schema_data.decode()).fields
        assert field in {name for name, kind in fields if kind == "float"}


def test_plan_file_holds_the_whole_planned_path_from_the_start(tmp_path: Path) -> None:
    from gcs_scripts.experiments.cases import load_cases

    case = load_cases().cases["helix"]
    positions = [tuple(case.trajectory(k * 0.02).pos) for k in range(round(case.duration_s / 0.02) + 1)]
    foxglove_out.write_plan(tmp_path / "plan.mcap", positions)
    with open(tmp_path / "plan.mcap", "rb") as f:
        msgs = [(s.name, m.log_time, d) for s, _, m, d in
                make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    assert len(msgs) == 1 and msgs[0][:2] == ("foxglove.SceneUpdate", 0)
    (entity,) = msgs[0][2].entities
    assert entity.frame_id == "world" and entity.id == "planned_path"
    points = [(p.x, p.y, p.z) for p in entity.lines[0].points]
    assert points[0] == positions[0] and points[-1] == pytest.approx(positions[-1], abs=0.01)
    # points 1 cm apart or more: every planned position is within 1 cm of the line's points
    for x, y, z in positions[::25]:
        assert min(math.dist((x, y, z), p) for p in points) < 0.01


def test_status_records_become_foxglove_log_lines_at_each_change(tmp_path: Path) -> None:
    from fc.log import STATUS_SCHEMA, STATUS_TOPIC
    from sitl_common.mcaplog import number_schema

    path = tmp_path / "status.mcap"
    log = AsyncMcapLog(path)
    ch = log.channel(STATUS_TOPIC, number_schema("fc_status", STATUS_SCHEMA))
    base = {"armed": True, "landed_state": "IN_AIR", "task": "HoldTask", "mission_seq": 0, "mission_state": 0,
            "battery_remaining": 0.8, "battery_voltage_v": 16.0}
    recs = [(1_000, {**base, "mode": "AUTO.LOITER", "failsafe": "", "changed": True}),
            (2_000, {**base, "mode": "AUTO.LOITER", "failsafe": "", "changed": False}),  # periodic: no line
            (3_000, {**base, "mode": "AUTO.RTL", "failsafe": "gcs_link", "task": "RtlTask", "changed": True})]
    for t_us, rec in recs:
        log.write(ch, t_us * 1000, {"t_us": t_us, **rec})
    log.close()
    with open(path, "rb") as f:
        lines = [(s.name, m.log_time, d) for s, _, m, d in make_reader(f, decoder_factories=[DecoderFactory()])
                 .iter_decoded_messages(topics=[foxglove_out.STATUS_LOG_TOPIC])]
    assert [(name, t) for name, t, _ in lines] == [("foxglove.Log", 1_000_000), ("foxglove.Log", 3_000_000)]
    first, second = lines[0][2], lines[1][2]
    assert first.message == "AUTO.LOITER armed IN_AIR task HoldTask item 0 battery 80%" and first.level == 2  # INFO
    assert second.message.startswith("AUTO.RTL armed") and second.message.endswith("failsafe: gcs_link")
    assert second.level == 3 and second.timestamp.ToNanoseconds() == 3_000_000  # WARNING, at its simulated time
    assert len(list(read_messages(path, topics=[STATUS_TOPIC]))) == 3  # the records themselves, all kept


def test_the_childs_derived_messages_are_the_derivers_own_from_every_record(tmp_path: Path) -> None:
    """The writer child decodes a binary record only when a deriver's rate gate lets it through (due, then
    derive): what it writes is byte for byte what a Deriver fed every record emits."""
    from sitl_common import logwriter

    rng = np.random.default_rng(4)
    records = []
    for k in range(1200):  # 2.4 s of 2 ms exchanges: 120 gated records, 24 scenes
        body = rng.standard_normal(TICK_FORMAT.width - 3) * 0.1 + k * 1e-3
        records.append((k * 2000, k * 2000 - 400_000, int(k >= 200), *body.tolist()))
    data = bytearray(logwriter.channel_bytes(0, foxglove_out.FC_SOURCE, TICK_FORMAT.schema, TICK_FORMAT))
    for k, values in enumerate(records):
        data += logwriter.record_bytes(0, k * 2_000_000, TICK_FORMAT, values)
    path = tmp_path / "fc.mcap"
    assert logwriter.serve(str(path), io.BufferedReader(io.BytesIO(bytes(data))), meta={"arm_length_m": 0.3}) == 0
    expected: dict[str, list[tuple[int, bytes]]] = {}
    deriver = foxglove_out.Deriver(foxglove_out.FC_SOURCE, TICK_FORMAT.fields,
                                   lambda i, t, b: expected.setdefault(topics[i], []).append((t, b)),
                                   arm_length_m=0.3)
    topics = [c.topic for c in deriver.channels()]
    for k, values in enumerate(records):
        deriver.feed(k * 2_000_000, values)
    got: dict[str, list[tuple[int, bytes]]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            got.setdefault(channel.topic, []).append((message.log_time, message.data))
    assert set(got) == set(topics) | {foxglove_out.FC_SOURCE}
    for topic in topics:
        assert got[topic] == expected[topic], topic
    assert len(got["/fc/tf"]) == 120 and len(got["/fc/scene"]) == 24
    assert [rec for _, rec in got[foxglove_out.FC_SOURCE]] == [CDR_HEADER + TICK_FORMAT.pack(v) for v in records]


def test_the_child_builds_its_geodetic_origin_before_it_reads_a_record(tmp_path: Path,
                                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """pymap3d (and numpy with it) costs the writer ~0.15-0.3 s of CPU to import: the child builds the home's
    origin before its first read from the pipe, not at its first LocationFix in the middle of a flight."""
    from sitl_common import logwriter

    events: list[str] = []
    real_origin = foxglove_out.GeodeticHome.origin

    def origin(self: foxglove_out.GeodeticHome) -> object:
        events.append("origin")
        return real_origin(self)

    class Stream(io.BufferedReader):
        def readinto1(self, buffer: memoryview) -> int:  # type: ignore[override]
            events.append("read")
            return super().readinto1(buffer)

    monkeypatch.setattr(foxglove_out.GeodeticHome, "origin", origin)
    data = bytearray(logwriter.channel_bytes(0, foxglove_out.SIM_SOURCE, STATE_FORMAT.schema, STATE_FORMAT))
    for k in range(30):
        data += logwriter.record_bytes(0, k * 2_000_000, STATE_FORMAT, (k * 2000, k * 2000, 1, 0,
                                                                        *(0.0,) * (STATE_FORMAT.width - 4)))
    meta = {"home": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0}}
    assert logwriter.serve(str(tmp_path / "sim.mcap"), Stream(io.BytesIO(bytes(data))), meta=meta) == 0
    assert events[0] == "origin" and "read" in events
    with open(tmp_path / "sim.mcap", "rb") as f:
        fixes = list(make_reader(f).iter_messages(topics=["/sim/location"]))
    assert len(fixes) == 1  # 30 records, 60 ms: one scene-rate fix at t = 0
