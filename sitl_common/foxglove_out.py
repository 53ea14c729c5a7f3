"""Foxglove well-known-schema messages derived from the log records, in the log-writer child.

The lockstep processes log what they always logged (``/sim/state`` every exchange, ``/fc/tick`` every tick); the
log-writer child (``sitl_common.logwriter``, niced, on the other CPU) hands each record of those two channels to
a :class:`Deriver` (``due`` then ``derive``: the child decodes a binary record only when the rate gate lets it
through), which at its own rates builds Foxglove messages with foxglove-sdk (``foxglove.messages``: protobuf, the
SDK's own ``encode()`` and schema bytes) and plot channels (binary records: ros2msg + CDR,
``sitl_common.mcaplog``). The child writes them into the same MCAP file beside the existing channels, through the
``mcap`` library's writer: foxglove-sdk's own MCAP writer (``foxglove.open_mcap``) owns the file it writes, so it
cannot share one with the record channels the report reads, and a sibling file would split one flight over more
files on more timelines. Log time and
every message's ``timestamp`` are the record's simulated time.

Frames: ``world`` is the paper's frame (ENU, z up: Foxglove's own convention); ``body`` (sim.mcap: the true
pose) and ``body_measured`` (fc.mcap: the pose fc measured) are the body frames (x forward, z up), ZYX Euler
``(phi, theta, psi)`` as the plant integrates them. Topics (``PREFIX`` is empty in the log files):

- sim.mcap: ``/sim/tf`` (FrameTransform world -> body), ``/sim/scene`` (SceneUpdate: the vehicle, arms and
  rotors sized from the configuration's arm length, and its trail), ``/sim/disturbance`` (the injected
  disturbance, a binary record ``x y z roll pitch yaw``).
- fc.mcap: ``/fc/tf`` (world -> body_measured), ``/fc/setpoint`` (PoseInFrame: setpoint position and yaw),
  ``/fc/scene`` (the vehicle as measured, its trail and the reference path flown so far), ``/fc/eso`` (the
  ESO disturbance estimates z3, same fields and units as ``/sim/disturbance``), ``/fc/position_error``
  (measured position minus setpoint, ``x y z norm``), ``/fc/status_log`` (``foxglove.Log``, for the Log
  panel: one line at each change of the vehicle's status, from fc's ``/fc/status`` JSON records, which Foxglove
  also shows as they are: mode, armed, failsafe, landed state, task, mission item, battery).
- With a geodetic home in the writer's configuration values (``{"home": {"lat_deg", "lon_deg", "alt_m"}}``,
  the origin of the local ENU frame): ``/sim/location`` and ``/fc/location`` (``foxglove.LocationFix``, pymap3d's
  ENU -> geodetic) at the scene rate. The processes pass their home: fc its ``--home`` (the frame HOME_POSITION
  and GLOBAL_POSITION_INT are placed in), simlink its own ``--home`` / scenario ``home`` (where its GPS fixes
  are placed; ``Stack(home=...)`` gives both the same).

A scripted flight (``sitl paper``) also writes ``plan.mcap`` beside them: ``/plan/scene``, the whole planned
path, known before the flight (``write_plan``). The same derivers feed the live WebSocket
(``gcs_scripts.station.foxglove_live``) at the live rates.
"""

from __future__ import annotations

import json
import math
import socket
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from foxglove import messages as fm

from sitl_common.mcaplog import CDR, CDR_HEADER, ROS2MSG, McapLog, RecordFormat

SIM_SOURCE = "/sim/state"
FC_SOURCE = "/fc/tick"
STATUS_SOURCE = "/fc/status"  # fc's JSON status records (fc.log): a foxglove.Log line at each change
STATUS_LOG_TOPIC = "/fc/status_log"
WORLD = "world"
LOCATION_TOPIC = "/sim/location"  # foxglove.LocationFix of the true position, when a geodetic home is given
DEFAULT_ARM_LENGTH_M = 0.255  # only for a writer given no configuration (the processes pass theirs)

PLOT_FIELDS = ("x", "y", "z", "roll", "pitch", "yaw")


# The plot channels: binary records like /sim/state and /fc/tick (ros2msg schema, CDR: sitl_common.mcaplog).
_DISTURBANCE = RecordFormat("Disturbance", [(f, "float") for f in PLOT_FIELDS], encoding="cdr",
                            description="additive disturbance of the paper's model: x y z in m/s^2, roll pitch yaw "
                                        "in rad/s^2 (paper frame, ENU / body FLU)")
_POSITION_ERROR = RecordFormat("PositionError", [(f, "float") for f in ("x", "y", "z", "norm")], encoding="cdr",
                               description="measured position minus setpoint, m (ENU)")
PLOT_FORMATS: dict[str, RecordFormat] = {f.schema_name: f for f in (_DISTURBANCE, _POSITION_ERROR)}
_PACK_DISTURBANCE = _DISTURBANCE.struct.pack
_PACK_POSITION_ERROR = _POSITION_ERROR.struct.pack


@dataclass(frozen=True)
class ChannelSpec:
    """A channel a deriver writes: topic, schema (name, encoding, bytes), message encoding."""

    topic: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str


def _protobuf(topic: str, cls: Any) -> ChannelSpec:
    schema = cls.get_schema()
    return ChannelSpec(topic, schema.name, schema.encoding, bytes(schema.data), "protobuf")


def _plot(topic: str, fmt: RecordFormat) -> ChannelSpec:
    return ChannelSpec(topic, fmt.schema_name, ROS2MSG, fmt.msgdef.encode(), CDR)


def schema_for(name: str) -> tuple[str, bytes, str]:
    """(schema encoding, schema bytes, message encoding) of a schema name a deriver uses (the live server's
    lookup: datagrams carry the name only)."""
    if name in PLOT_FORMATS:
        return ROS2MSG, PLOT_FORMATS[name].msgdef.encode(), CDR
    if name.startswith("foxglove."):
        schema = getattr(fm, name.removeprefix("foxglove.")).get_schema()
        return schema.encoding, bytes(schema.data), "protobuf"
    raise KeyError(name)


@dataclass(frozen=True)
class Rates:
    """Simulated-time rates (Hz) of the derived messages: what a view needs (the full-rate numbers stay in
    /sim/state and /fc/tick); all of them together cost the writer ~1.2 us per /sim/state and ~2.1 us per
    /fc/tick record at these rates (bench/bench_logwriter.py), about proportional to the rates."""

    pose_hz: float = 50.0
    setpoint_hz: float = 50.0
    scene_hz: float = 10.0
    plot_hz: float = 50.0


FILE_RATES = Rates()
LIVE_RATES = Rates()
LIVE_MAX_HZ = 50.0  # live, per channel, when the file's messages are forwarded as they are


def quaternion_zyx(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """ZYX Euler (roll phi, pitch theta, yaw psi) -> unit quaternion (x, y, z, w) of body in world."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def _stamp(t_ns: int) -> fm.Timestamp:
    return fm.Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


def _quat(q: tuple[float, float, float, float]) -> fm.Quaternion:
    return fm.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])


@dataclass(frozen=True)
class GeodeticHome:
    """The geodetic position of the local frame's origin (WGS84): latitude, longitude deg, ellipsoid height m.
    ``fix(...)``: a ``foxglove.LocationFix`` of an ENU position (m from the origin), pymap3d's conversion
    (``sitl_common.geodesy``)."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0
    _origin: Any = field(default=None, init=False, repr=False, compare=False)

    def origin(self) -> Any:
        """The ``sitl_common.geodesy.EnuOrigin`` of this home, built on the first call: pymap3d brings numpy,
        ~0.15-0.3 s of CPU, so the writer child builds it before it reads its first record (``logwriter.serve``),
        not at its first LocationFix in the middle of a flight."""
        origin = self._origin
        if origin is None:
            from sitl_common.geodesy import EnuOrigin

            origin = EnuOrigin(self.lat_deg, self.lon_deg, self.alt_m)
            object.__setattr__(self, "_origin", origin)
        return origin

    def fix(self, t_ns: int, east_m: float, north_m: float, up_m: float, *, frame: str) -> fm.LocationFix:
        origin = self._origin if self._origin is not None else self.origin()
        lat, lon, alt = origin.to_geodetic(east_m, north_m, up_m)  # pymap3d.enu2geodetic's, in scalar math
        return fm.LocationFix(timestamp=_stamp(t_ns), frame_id=frame, latitude=float(lat), longitude=float(lon),
                              altitude=float(alt))

    @classmethod
    def from_meta(cls, meta: dict[str, Any]) -> GeodeticHome | None:
        """The ``home`` of a writer's configuration values (``{"lat_deg", "lon_deg", "alt_m"}``), if any."""
        home = meta.get("home")
        if home is None:
            return None
        return cls(lat_deg=float(home["lat_deg"]), lon_deg=float(home["lon_deg"]),
                   alt_m=float(home.get("alt_m", 0.0)))


class Polyline:
    """Points at least ``spacing_m`` apart, the newest ``max_points`` (kept as Foxglove points: a scene update
    builds none)."""

    def __init__(self, *, spacing_m: float, max_points: int) -> None:
        self.spacing2 = spacing_m * spacing_m
        self.max_points = max_points
        self.points: list[fm.Point3] = []
        self._last: tuple[float, float, float] | None = None

    def add(self, x: float, y: float, z: float) -> None:
        if self._last is not None:
            lx, ly, lz = self._last
            if (x - lx) ** 2 + (y - ly) ** 2 + (z - lz) ** 2 < self.spacing2:
                return
        self._last = (x, y, z)
        pts = self.points
        pts.append(fm.Point3(x=x, y=y, z=z))
        if len(pts) > self.max_points:
            del pts[: len(pts) - self.max_points]

    def primitive(self, *, color: fm.Color, thickness_px: float) -> fm.LinePrimitive:
        return fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, pose=_IDENTITY, thickness=thickness_px,
                                scale_invariant=True, points=self.points, color=color)


_NO_ROTATION = fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
_IDENTITY = fm.Pose(position=fm.Vector3(x=0.0, y=0.0, z=0.0), orientation=_NO_ROTATION)


def vehicle_model(*, arm_length_m: float, color: fm.Color) -> dict[str, list[Any]]:
    """A quadrotor in X configuration in its body frame: two crossed arms of 2 l, a rotor disc at each arm's
    end (diameter 0.9 l), a body block and an arrow along body x (forward)."""
    l_m = arm_length_m
    arm_w = max(0.08 * l_m, 0.005)
    cubes, cylinders = [], []
    for angle in (math.pi / 4, -math.pi / 4):
        q = quaternion_zyx(0.0, 0.0, angle)
        cubes.append(fm.CubePrimitive(pose=fm.Pose(position=fm.Vector3(x=0.0, y=0.0, z=0.0), orientation=_quat(q)),
                                      size=fm.Vector3(x=2 * l_m, y=arm_w, z=arm_w / 2), color=color))
    cubes.append(fm.CubePrimitive(pose=_IDENTITY, size=fm.Vector3(x=0.5 * l_m, y=0.35 * l_m, z=0.15 * l_m),
                                  color=color))
    for k in range(4):
        angle = math.pi / 4 + k * math.pi / 2
        front = k in (0, 3)
        pos = fm.Vector3(x=l_m * math.cos(angle), y=l_m * math.sin(angle), z=arm_w)
        cylinders.append(fm.CylinderPrimitive(
            pose=fm.Pose(position=pos, orientation=_NO_ROTATION),
            size=fm.Vector3(x=0.9 * l_m, y=0.9 * l_m, z=0.02 * l_m + 0.002), bottom_scale=1.0, top_scale=1.0,
            color=_FRONT_ROTOR if front else _REAR_ROTOR))
    arrows = [fm.ArrowPrimitive(pose=_IDENTITY, shaft_length=0.9 * l_m, shaft_diameter=0.06 * l_m,
                                head_length=0.3 * l_m, head_diameter=0.15 * l_m, color=_FRONT_ROTOR)]
    return {"cubes": cubes, "cylinders": cylinders, "arrows": arrows}


_FRONT_ROTOR = fm.Color(r=0.9, g=0.2, b=0.2, a=0.8)
_REAR_ROTOR = fm.Color(r=0.3, g=0.3, b=0.3, a=0.8)
_TRUE_COLOR = fm.Color(r=0.15, g=0.35, b=0.9, a=1.0)
_MEAS_COLOR = fm.Color(r=0.2, g=0.75, b=0.3, a=0.6)
_REF_COLOR = fm.Color(r=0.95, g=0.6, b=0.1, a=1.0)
_PLAN_COLOR = fm.Color(r=0.6, g=0.6, b=0.6, a=0.8)

Emit = Callable[[int, int, bytes], None]  # (index into channels(), log time ns, message bytes)


class Every:
    """A rate limiter on a nanosecond clock (simulated time, or the live sender's wall clock): ``due(t_ns)`` is
    true at most once per period, and again at once if the clock went back (a restarted plant)."""

    __slots__ = ("next_ns", "period_ns")

    def __init__(self, hz: float) -> None:
        self.period_ns = round(1e9 / hz)
        self.next_ns = -1

    def due(self, t_ns: int) -> bool:
        if t_ns < self.next_ns and t_ns >= self.next_ns - self.period_ns:
            return False
        self.next_ns = t_ns + self.period_ns
        return True


class Deriver:
    """Foxglove messages from the records of one source channel (``/sim/state`` or ``/fc/tick``).

    ``fields`` is the source's record layout (``RecordFormat.fields``); ``feed(t_ns, values)`` takes one record
    and calls ``emit`` for each message due. ``prefix`` goes in front of every topic (``/PREFIX/sim/tf``) and
    frame but ``world`` (``PREFIX/body``): the live server's per-vehicle names.
    """

    def __init__(self, source: str, fields: Sequence[tuple[str, int | str]], emit: Emit, *,
                 arm_length_m: float = DEFAULT_ARM_LENGTH_M, rates: Rates = FILE_RATES, prefix: str = "",
                 home: GeodeticHome | None = None) -> None:
        if source not in (SIM_SOURCE, FC_SOURCE):
            raise ValueError(f"no Foxglove messages derive from {source!r}")
        offsets, k = {}, 0
        for name, kind in fields:
            offsets[name] = k
            k += kind if isinstance(kind, int) else 1
        self.sim = source == SIM_SOURCE
        role = "sim" if self.sim else "fc"
        top = f"/{prefix}" if prefix else ""
        frame_pre = f"{prefix}/" if prefix else ""
        self.frame = frame_pre + ("body" if self.sim else "body_measured")
        self.emit = emit
        if self.sim:
            self._pos = offsets["state"]
            self._att = offsets["state"] + 3
            self._dist = offsets["d"]
        else:
            self._pos = offsets["meas"]
            self._att = offsets["meas"] + 6
            self._sp = offsets["sp"]
            self._dist = offsets["z3"]
        specs = [_protobuf(f"{top}/{role}/tf", fm.FrameTransform), _protobuf(f"{top}/{role}/scene", fm.SceneUpdate),
                 _plot(f"{top}/{role}/{'disturbance' if self.sim else 'eso'}", _DISTURBANCE)]
        if not self.sim:
            specs += [_protobuf(f"{top}/fc/setpoint", fm.PoseInFrame),
                      _plot(f"{top}/fc/position_error", _POSITION_ERROR)]
        self.home = home
        if home is not None:
            specs.append(_protobuf(f"{top}/{role}/location", fm.LocationFix))
        self._specs = specs
        self._gate = Every(max(rates.pose_hz, rates.scene_hz, rates.plot_hz, rates.setpoint_hz))
        #: ``due(t_ns)``: the rate gate (the fastest of the rates), whether a record at ``t_ns`` is to be handed to
        #: ``derive`` (the writer child decodes a binary record only then); each true answer starts the next
        #: period. The gate's own method: one call per record.
        self.due = self._gate.due
        self._pose = Every(rates.pose_hz)
        self._scene = Every(rates.scene_hz)
        self._plot = Every(rates.plot_hz)
        self._setpoint = Every(rates.setpoint_hz)
        color = _TRUE_COLOR if self.sim else _MEAS_COLOR
        self._model = vehicle_model(arm_length_m=arm_length_m, color=color)
        self._color = color
        self._trail = Polyline(spacing_m=0.05, max_points=300)
        self._ref = Polyline(spacing_m=0.05, max_points=600)
        self._entity_pre = frame_pre

    def channels(self) -> list[ChannelSpec]:
        return list(self._specs)

    def feed(self, t_ns: int, values: Sequence[float]) -> None:
        """One record: ``derive`` if the rate gate lets it through."""
        if self._gate.due(t_ns):  # most records: nothing is due
            self.derive(t_ns, values)


    def derive(self, t_ns: int, values: Sequence[float]) -> None:
        """The messages due at ``t_ns`` from one record that passed ``due``."""
        p = self._pos
        x, y, z = values[p], values[p + 1], values[p + 2]
        if self._pose.due(t_ns):
            a = self._att
            q = quaternion_zyx(values[a], values[a + 1], values[a + 2])
            self.emit(0, t_ns, fm.FrameTransform(
                timestamp=_stamp(t_ns), parent_frame_id=WORLD, child_frame_id=self.frame,
                translation=fm.Vector3(x=x, y=y, z=z), rotation=_quat(q)).encode())
            self._trail.add(x, y, z)
            if not self.sim:
                s = self._sp
                self._ref.add(values[s], values[s + 1], values[s + 2])
        if self._plot.due(t_ns):
            d = self._dist
            self.emit(2, t_ns, CDR_HEADER + _PACK_DISTURBANCE(*values[d:d + 6]))
            if not self.sim:
                s = self._sp
                ex, ey, ez = x - values[s], y - values[s + 1], z - values[s + 2]
                norm = math.sqrt(ex * ex + ey * ey + ez * ez)
                self.emit(4, t_ns, CDR_HEADER + _PACK_POSITION_ERROR(ex, ey, ez, norm))
        if not self.sim and self._setpoint.due(t_ns):
            s = self._sp
            q = quaternion_zyx(0.0, 0.0, values[s + 9])
            self.emit(3, t_ns, fm.PoseInFrame(
                timestamp=_stamp(t_ns), frame_id=WORLD,
                pose=fm.Pose(position=fm.Vector3(x=values[s], y=values[s + 1], z=values[s + 2]),
                             orientation=_quat(q))).encode())
        if self._scene.due(t_ns):
            self.emit(1, t_ns, self._scene_update(t_ns).encode())
            if self.home is not None:
                self.emit(len(self._specs) - 1, t_ns, self.home.fix(t_ns, x, y, z, frame=self.frame).encode())

    def _scene_update(self, t_ns: int) -> fm.SceneUpdate:
        stamp = _stamp(t_ns)
        name = "vehicle" if self.sim else "vehicle_measured"
        pre = self._entity_pre
        entities = [
            fm.SceneEntity(timestamp=stamp, frame_id=self.frame, id=pre + name, frame_locked=True, **self._model),
            fm.SceneEntity(timestamp=stamp, frame_id=WORLD, id=pre + name + "_trail",
                           lines=[self._trail.primitive(color=self._color, thickness_px=2.0)]),
        ]
        if not self.sim:
            entities.append(fm.SceneEntity(timestamp=stamp, frame_id=WORLD, id=pre + "reference_path",
                                           lines=[self._ref.primitive(color=_REF_COLOR, thickness_px=2.0)]))
        return fm.SceneUpdate(entities=entities)


class StatusDeriver:
    """``foxglove.Log`` lines on ``/fc/status_log`` from fc's ``/fc/status`` JSON records (``feed_json``): one
    per record that reports a change (``"changed": true``), the periodic ones skipped; a failsafe in force
    makes the line a warning. ``prefix`` as for :class:`Deriver`."""

    def __init__(self, emit: Emit, *, prefix: str = "") -> None:
        top = f"/{prefix}" if prefix else ""
        self.emit = emit
        self._specs = [_protobuf(top + STATUS_LOG_TOPIC, fm.Log)]

    def channels(self) -> list[ChannelSpec]:
        return list(self._specs)

    def feed_json(self, t_ns: int, body: bytes) -> None:
        try:
            rec = json.loads(body)
        except ValueError:
            return
        if not isinstance(rec, dict) or not rec.get("changed", True):
            return
        self.emit(0, t_ns, status_log(t_ns, rec).encode())


def status_log(t_ns: int, rec: dict[str, Any]) -> fm.Log:
    """The Log line of one status record: ``MODE armed|disarmed LANDED_STATE task ... [failsafe: CAUSE]``."""
    failsafe = rec.get("failsafe") or ""
    text = (f"{rec.get('mode', '?')} {'armed' if rec.get('armed') else 'disarmed'} {rec.get('landed_state', '?')}"
            f" task {rec.get('task', '?')} item {rec.get('mission_seq', '?')}"
            f" battery {100.0 * float(rec.get('battery_remaining', 0.0)):.0f}%")
    if failsafe:
        text += f" failsafe: {failsafe}"
    return fm.Log(timestamp=_stamp(t_ns), level=fm.LogLevel.Warning if failsafe else fm.LogLevel.Info,
                  message=text, name="fc", file="", line=0)


# --- the planned path of a scripted flight ---------------------------------------------------------------------

PLAN_TOPIC = "/plan/scene"


def write_plan(path: str | Path, positions: Sequence[tuple[float, float, float]], *, t_ns: int = 0) -> None:
    """``path`` (e.g. a flight's ``plan.mcap``): one ``foxglove.SceneUpdate`` on ``/plan/scene`` at log time
    ``t_ns`` holding the whole planned path (``positions``, world frame, ENU m) as one line, kept for ever, so
    it is there from the start of the timeline when opened beside ``sim.mcap`` and ``fc.mcap``."""
    line = Polyline(spacing_m=0.01, max_points=max(2, len(positions)))
    for x, y, z in positions:
        line.add(x, y, z)
    update = fm.SceneUpdate(entities=[fm.SceneEntity(
        timestamp=_stamp(t_ns), frame_id=WORLD, id="planned_path",
        lines=[line.primitive(color=_PLAN_COLOR, thickness_px=1.5)])])
    spec = _protobuf(PLAN_TOPIC, fm.SceneUpdate)
    log = McapLog(path)
    try:
        ch = log.schema_channel(spec.topic, schema_name=spec.schema_name, schema_encoding=spec.schema_encoding,
                                schema_data=spec.schema_data, message_encoding=spec.message_encoding)
        log.write_raw(ch, t_ns, update.encode())
    finally:
        log.close()


# --- live: datagrams to the WebSocket server ------------------------------------------------------------------

_LIVE_HEAD = struct.Struct("<qHH")  # log time ns, topic length, schema name length; then topic, name, data
LOGS_ENV = "SITL_FOXGLOVE_LOGS"  # "0": no Foxglove channels in the log files (bench/bench_stack.py's baseline)
LIVE_ENV = "SITL_FOXGLOVE_LIVE"  # HOST:PORT of the live server's ingest socket (gcs_scripts.station.foxglove_live)
LIVE_PREFIX_ENV = "SITL_FOXGLOVE_PREFIX"  # the vehicle's topic/frame prefix ("" for vehicle 0)


def pack_live(topic: str, schema_name: str, t_ns: int, data: bytes) -> bytes:
    t, s = topic.encode(), schema_name.encode()
    return _LIVE_HEAD.pack(t_ns, len(t), len(s)) + t + s + data


def unpack_live(datagram: bytes) -> tuple[str, str, int, bytes]:
    """(topic, schema name, log time ns, message) of a live datagram; ValueError if it is not one."""
    if len(datagram) < _LIVE_HEAD.size:
        raise ValueError("short datagram")
    t_ns, nt, ns = _LIVE_HEAD.unpack_from(datagram)
    a = _LIVE_HEAD.size
    if len(datagram) < a + nt + ns:
        raise ValueError("truncated datagram")
    return datagram[a:a + nt].decode(), datagram[a + nt:a + nt + ns].decode(), t_ns, datagram[a + nt + ns:]


class LiveSender:
    """Sends a deriver's messages as datagrams to the live server; never blocks (a full buffer drops).

    The view needs frames at a display's pace, not the simulation's: besides the derivers' simulated-time
    rates, each topic is also held to ``LIVE_MAX_HZ`` (scenes ``LIVE_RATES.scene_hz``) of ``clock`` (wall,
    monotonic ns), so at 20x real time the viewer still gets ~50 poses a second, each stamped with its
    simulated time, and the writer does not encode for nothing."""

    def __init__(self, address: str, *, clock: Callable[[], int] = time.monotonic_ns) -> None:
        host, _, port = address.rpartition(":")
        self.addr = (host or "127.0.0.1", int(port))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.clock = clock
        self._wall: dict[str, Every] = {}
        self.dropped = 0
        self.sent = 0

    def due(self, spec: ChannelSpec) -> bool:
        """Whether ``spec``'s topic may send now (wall-clock rate)."""
        limit = self._wall.get(spec.topic)
        if limit is None:
            hz = LIVE_RATES.scene_hz if spec.schema_name == "foxglove.SceneUpdate" else LIVE_MAX_HZ
            limit = self._wall[spec.topic] = Every(hz)
        return limit.due(self.clock())

    def send(self, spec: ChannelSpec, t_ns: int, data: bytes) -> None:
        try:
            self.sock.sendto(pack_live(spec.topic, spec.schema_name, t_ns, data), self.addr)
            self.sent += 1
        except OSError:
            self.dropped += 1

    def close(self) -> None:
        self.sock.close()
