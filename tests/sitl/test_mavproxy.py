"""Real MAVProxy against fc + simlink: it tries MAVLink FTP for the parameters, gets a NAK, falls back to the
parameter protocol and loads the whole list; ``ftp list`` lists the served root, the metadata and the logs and
``ftp get`` downloads a file;
``param show`` / ``param set`` / ``param fetch`` work, INT32 values round-trip bytewise (MAVProxy decodes them
PX4-style because fc's HEARTBEAT says MAV_AUTOPILOT_PX4), a refused value comes back as the old value with a
STATUSTEXT, and ``arm throttle`` arms the vehicle.

MAVProxy runs as a subprocess with commands on its standard input (interactive mode reads them line by line;
end of input quits it). fc's GCS link gets MAVProxy as a peer (``--master=udpout:`` to fc's GCS port); a
pymavlink listener on the API link checks what fc broadcasts. simlink runs at real time, as with a real GCS.
Every wait is on a line or a message with a timeout.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import pytest
from pymavlink.dialects.v20 import common as mavlink
from stack_helpers import bound_udp_port

from fc.commander import MainMode, px4_custom_mode
from fc.mavlink.component_metadata import MetadataFiles
from fc.params import ALL_PARAMS, MAV_PARAM_TYPE_INT32, value_from_wire
from gcs_scripts.station.launch import Stack
from gcs_scripts.station.zygote import Zygote

pytestmark = pytest.mark.sitl

TIMEOUT_S = 30.0
COUNT = len(ALL_PARAMS)


class MavProxy:
    """``python -m MAVProxy.mavproxy`` with its output collected line by line."""

    def __init__(self, fc_gcs_port: int, cwd: Path, modules: str = "ftp,param,arm,mode,cmdlong",
                 master: str | None = None) -> None:
        master = master or f"udpout:127.0.0.1:{fc_gcs_port}"
        argv = [sys.executable, "-m", "MAVProxy.mavproxy", f"--master={master}",
                "--no-state", f"--default-modules={modules}", "--source-system=255"]
        self.proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, bufsize=1, cwd=cwd, start_new_session=True,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self._scanned = 0
        threading.Thread(target=self._pump, args=(self.proc.stdout,), daemon=True).start()

    def _pump(self, stream: IO[str] | None) -> None:
        assert stream is not None
        for line in stream:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def command(self, text: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout: float = TIMEOUT_S) -> re.Match[str]:
        """The next output line (after the last one matched) with ``pattern`` in it."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout

        def found() -> re.Match[str] | None:
            while self._scanned < len(self.lines):
                m = regex.search(self.lines[self._scanned])
                self._scanned += 1
                if m:
                    return m
            return None

        with self._cond:
            while True:
                m = found()
                if m:
                    return m
                remaining = deadline - time.monotonic()
                if remaining <= 0 or (self.proc.poll() is not None and self._scanned >= len(self.lines)):
                    raise AssertionError(f"MAVProxy printed no line matching {pattern!r}:\n" + "\n".join(self.lines))
                self._cond.wait(min(remaining, 0.5))

    def quit(self) -> None:
        """End of input stops MAVProxy; a signal if it does not go."""
        try:
            if self.proc.stdin is not None:
                self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()


class Listener:
    """A pymavlink endpoint on fc's API link, read by a thread (so nothing queues up unread in the kernel)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, 255, 191)
        self.mav.robust_parsing = True
        self.seen: list[Any] = []
        self._scanned = 0
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._pump, daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except (TimeoutError, OSError):
                continue
            msgs = self.mav.parse_buffer(data) or []
            with self._cond:
                self.seen.extend(msgs)
                self._cond.notify_all()

    def expect_type(self, name: str, pred: Callable[[Any], Any] = lambda m: True, timeout: float = TIMEOUT_S) -> Any:
        """The next ``name`` message (after the last one returned) for which ``pred`` holds."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                while self._scanned < len(self.seen):
                    msg = self.seen[self._scanned]
                    self._scanned += 1
                    if msg.get_type() == name and pred(msg):
                        return msg
                remaining = deadline - time.monotonic()
                assert remaining > 0, f"timed out waiting for {name}"
                self._cond.wait(min(remaining, 0.5))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.sock.close()


@contextmanager
def landed_vehicle(tmp_path: Path, *, speed: str = "1", zygote: Zygote | None = None,
                   **mavproxy_options: Any) -> Iterator[tuple[Stack, Listener, MavProxy]]:
    """A stack on the ground at the origin (free ports), a listener on its API link and MAVProxy on its GCS link;
    all three stopped on the way out."""
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text("initial_position_m: [0.0, 0.0, 0.0]\nground: true\n", encoding="utf-8")
    listener = Listener()  # on the API link: sees fc's broadcasts
    stack = Stack(speed=speed, scenario=scenario, log_dir=tmp_path / "sitl", sim_port=0, gcs_bind=0, api_bind=0,
                  gcs_remote="127.0.0.1:9", api_remote=f"127.0.0.1:{listener.port}", zygote=zygote)
    proxy: MavProxy | None = None
    try:
        stack.start()
        m = re.search(r"gcs udp://[\d.]+:(\d+)->", stack.fc_banner)
        assert m, stack.fc_banner
        proxy = MavProxy(int(m.group(1)), tmp_path, **mavproxy_options)
        yield stack, listener, proxy
    finally:
        if proxy is not None:
            proxy.quit()
        stack.stop()
        listener.close()


@pytest.fixture
def vehicle(tmp_path: Path, sitl_zygote: Zygote | None) -> Iterator[tuple[Stack, Listener, MavProxy]]:
    with landed_vehicle(tmp_path, zygote=sitl_zygote) as parts:
        yield parts


def test_mavproxy_loads_lists_ftp_sets_and_arms(vehicle: tuple[Stack, Listener, MavProxy], tmp_path: Path) -> None:
    stack, listener, proxy = vehicle
    # The whole list by the parameter protocol (FTP has no @PARAM/param.pck: FileNotFound; "(ftp)" would mean it
    # was read that way).
    m = proxy.expect(r"Received (\d+) parameters( \(ftp\))?")
    assert int(m.group(1)) == COUNT and m.group(2) is None

    # ``ftp list``: the served root, the metadata files with their sizes, the onboard logs directory (MAVProxy
    # asks ListDirectoryWithTime first, gets UnknownCommand as from PX4, and lists without times). Its output is
    # asynchronous: a prompt may come first on a line.
    proxy.command("ftp list /")
    proxy.expect(r" D etc$")
    proxy.expect(r" D log$")
    proxy.expect(r"Total size")
    files = MetadataFiles()
    proxy.command("ftp list /etc/extras")
    proxy.expect(rf"   component_general\.json\.xz\t{len(files.general)}$")
    proxy.expect(rf"   parameters\.json\.xz\t{len(files.parameters)}$")
    # ``ftp get`` (burst reads), then the logs directory: by its listing MAVProxy has closed the file it wrote.
    got = tmp_path / "general.json.xz"
    proxy.command(f"ftp get /etc/extras/component_general.json.xz {got}")
    proxy.expect(rf"Wrote {len(files.general)} bytes to ")
    proxy.command("ftp list /log")
    proxy.expect(r"   fc\.mcap\t\d+$")
    proxy.expect(r"Total size")
    assert got.read_bytes() == files.general

    proxy.command("param show POS_KP_Z")
    proxy.expect(r"POS_KP_Z\s+5\.0(?!\d)")  # MAVProxy's prompt may follow on the same line
    proxy.command("param show RATE_POS")
    proxy.expect(r"RATE_POS\s+100(?!\d)")  # INT32, decoded bytewise by MAVProxy

    # A REAL32 set: applied in fc, broadcast on the other link too, read back by MAVProxy.
    proxy.command("param set POS_KP_Z 6.5")
    assert listener.expect_type("PARAM_VALUE", lambda p: p.param_id == "POS_KP_Z").param_value == 6.5
    proxy.command("param fetch POS_KP_Z")
    proxy.expect(r"POS_KP_Z = 6\.5000000")

    # An INT32 set: MAVProxy encodes it bytewise, fc decodes it by the declared type.
    proxy.command("param set RATE_POS 200")
    p = listener.expect_type("PARAM_VALUE", lambda p: p.param_id == "RATE_POS")
    assert p.param_type == MAV_PARAM_TYPE_INT32 and value_from_wire(p.param_value, p.param_type) == 200

    # Out of range: refused; MAVProxy shows fc's STATUSTEXT and the value stays.
    proxy.command("param set POS_KP_Z 99999")
    proxy.expect(r"POS_KP_Z 99999: out of range \[0, 10000\]")
    assert listener.expect_type("PARAM_VALUE", lambda p: p.param_id == "POS_KP_Z").param_value == 6.5

    # A position target needs OFFBOARD, which (as on PX4) wants a setpoint stream; MAVProxy sends single
    # messages, so give the one sample a long life and keep the landed vehicle armed until it climbs.
    for name, value in (("COM_OF_LOSS_T", 60.0), ("COM_DISARM_LAND", -1.0)):
        proxy.command(f"param set {name} {value}")
        assert listener.expect_type("PARAM_VALUE", lambda p, n=name: p.param_id == n).param_value == value
    proxy.command("module load message")

    # Arm, then POSCTL (MAVProxy's "mode POSCTL" passes PX4's mode tuple where pymavlink wants numbers, so the
    # mode goes as a plain DO_SET_MODE: custom mode enabled, main mode 3).
    proxy.command("arm throttle")
    proxy.expect(r"COMPONENT_ARM_DISARM: ACCEPTED")
    armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    listener.expect_type("HEARTBEAT", lambda h: h.base_mode & armed)
    proxy.command(f"long DO_SET_MODE 1 {int(MainMode.POSCTL)} 0")
    posctl = px4_custom_mode(MainMode.POSCTL)
    hb = listener.expect_type("HEARTBEAT", lambda h: h.custom_mode == posctl)
    assert hb.base_mode & armed

    # Position target: SET_POSITION_TARGET_LOCAL_NED (position only, LOCAL_NED: 1 m north, 2 m up), then OFFBOARD.
    proxy.command("message SET_POSITION_TARGET_LOCAL_NED 0 1 1 1 3576 1.0 0.0 -2.0 0 0 0 0 0 0 0 0")
    proxy.command(f"long DO_SET_MODE 1 {int(MainMode.OFFBOARD)} 0")
    offboard = px4_custom_mode(MainMode.OFFBOARD)
    listener.expect_type("HEARTBEAT", lambda h: h.custom_mode == offboard and h.base_mode & armed)
    there = listener.expect_type(
        "LOCAL_POSITION_NED", lambda m: abs(m.x - 1.0) < 0.05 and abs(m.y) < 0.05 and abs(m.z + 2.0) < 0.05,
        timeout=30.0)
    assert abs(there.vz) < 0.2

    assert stack.fc is not None
    fc_log = stack.fc.text()
    assert "fc: param POS_KP_Z=6.5" in fc_log and "fc: param RATE_POS=200" in fc_log
    assert stack.alive()


def test_mavproxy_with_signing_arms_flies_offboard_and_lands(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    """fc with ``--signing-passphrase``; MAVProxy's ``signing key`` derives the same key (SHA-256 of the text).
    Signed, MAVProxy loads the parameters, sets two, arms, flies OFFBOARD to a target and lands; every frame of
    its fc accepted was correctly signed."""
    passphrase = "quad-eso-sitl-test"
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text("initial_position_m: [0.0, 0.0, 0.0]\nground: true\n", encoding="utf-8")
    listener = Listener()
    # MAVProxy listens where fc sends (as README says: --master=udpin:...:14550): a link that hears signed
    # MAVLink 2 first, which MAVProxy's "signing key" wants; fc adds no unsigned sender as a peer. It binds a
    # port of the kernel's choice (udpin port 0) before fc starts, and fc is told that port.
    proxy: MavProxy | None = MavProxy(0, tmp_path, modules="signing,arm,mode,cmdlong,param,message",
                                      master="udpin:127.0.0.1:0")
    stack = Stack(speed="1", scenario=scenario, log_dir=tmp_path / "sitl", sim_port=0, gcs_bind=0, api_bind=0,
                  api_remote=f"127.0.0.1:{listener.port}", extra_fc_args=["--signing-passphrase", passphrase],
                  zygote=sitl_zygote)
    try:
        stack.gcs_remote = f"127.0.0.1:{bound_udp_port(proxy.proc.pid)}"
        stack.start()
        assert "signing on" in stack.fc_banner, stack.fc_banner
        proxy.expect(r"PX4|Detected vehicle|online system 1")
        proxy.command(f"signing key {passphrase}")
        proxy.expect(r"Setup signing key")
        proxy.expect(r"Received \d+ parameters")  # fetched once MAVProxy's requests are signed
        armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        for name, value in (("COM_OF_LOSS_T", 60.0), ("COM_DISARM_LAND", -1.0)):
            proxy.command(f"param set {name} {value}")
            assert listener.expect_type("PARAM_VALUE", lambda p, n=name: p.param_id == n).param_value == value
        proxy.command("arm throttle")
        proxy.expect(r"COMPONENT_ARM_DISARM: ACCEPTED")
        listener.expect_type("HEARTBEAT", lambda h: h.base_mode & armed)
        proxy.command("message SET_POSITION_TARGET_LOCAL_NED 0 1 1 1 3576 0.0 0.0 -1.0 0 0 0 0 0 0 0 0")
        proxy.command(f"long DO_SET_MODE 1 {int(MainMode.OFFBOARD)} 0")
        offboard = px4_custom_mode(MainMode.OFFBOARD)
        listener.expect_type("HEARTBEAT", lambda h: h.custom_mode == offboard and h.base_mode & armed)
        listener.expect_type("LOCAL_POSITION_NED", lambda p: abs(p.z + 1.0) < 0.05, timeout=30.0)
        proxy.command("long NAV_LAND 0 0 0 0 0 0 0")
        proxy.expect(r"NAV_LAND: ACCEPTED")
        listener.expect_type("EXTENDED_SYS_STATE",
                             lambda e: e.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND, timeout=30.0)
        proxy.command("disarm")
        listener.expect_type("HEARTBEAT", lambda h: not h.base_mode & armed)
    finally:
        if proxy is not None:
            proxy.quit()
        stack.stop()
        listener.close()
    assert stack.fc is not None
    exit_line = stack.fc.text().split("fc: stopped; ")[-1].splitlines()[0]
    counters = {k: int(v) for k, v in (kv.split("=") for kv in exit_line.split())}
    assert counters["gcs_signed_ok"] > 10 and counters["gcs_bad_signature"] == 0
    assert passphrase not in stack.fc.text()


def test_mavproxy_wp_load_list_and_fly_the_mission(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    """``wp load`` of a QGC WPL 110 file (home item, takeoff, two waypoints, land), ``wp list`` reads it back,
    DO_SET_MODE AUTO.MISSION flies it (at 4x real time): each item reached, landed and disarmed at the end."""
    import pymap3d

    home = (47.397742, 8.545594, 488.0)
    lat1, lon1, _ = pymap3d.enu2geodetic(0.0, 3.0, 0.0, *home)  # 3 m north
    lat2, lon2, _ = pymap3d.enu2geodetic(3.0, 3.0, 0.0, *home)  # and 3 m east
    rows = [(0, 1, 0, 16, home[0], home[1], home[2]), (1, 0, 3, 22, 0.0, 0.0, 2.0),
            (2, 0, 3, 16, lat1, lon1, 2.0), (3, 0, 3, 16, lat2, lon2, 2.5), (4, 0, 3, 21, lat2, lon2, 0.0)]
    wpl = tmp_path / "square.waypoints"
    wpl.write_text("QGC WPL 110\n" + "".join(
        f"{i}\t{cur}\t{frame}\t{cmd}\t0\t0\t0\t0\t{lat:.8f}\t{lon:.8f}\t{alt}\t1\n"
        for i, cur, frame, cmd, lat, lon, alt in rows), encoding="utf-8")
    with landed_vehicle(tmp_path, speed="4", modules="wp,arm,mode,cmdlong",
                        zygote=sitl_zygote) as (_stack, listener, proxy):
        proxy.expect(r"PX4|Detected vehicle|online system 1")
        proxy.command(f"wp load {wpl}")
        proxy.expect(r"Sent all 5 waypoints")
        proxy.command("wp list")
        proxy.expect(r"Requesting 5 waypoints")
        listed = [proxy.expect(rf"^{cmd} {frame} ") for _, _, frame, cmd, *_ in rows]
        _, _, lat, lon, alt = listed[3].string.split()[:5]
        assert abs(float(lat) - lat2) < 1e-7 and abs(float(lon) - lon2) < 1e-7 and float(alt) == 2.5  # 1e-7: int32
        proxy.command("arm throttle")
        proxy.expect(r"COMPONENT_ARM_DISARM: ACCEPTED")
        proxy.command(f"long DO_SET_MODE 1 {int(MainMode.AUTO)} 4")
        mission = px4_custom_mode(MainMode.AUTO, 4)
        armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        listener.expect_type("HEARTBEAT", lambda h: h.custom_mode == mission and h.base_mode & armed)
        for seq in (0, 1, 2, 3):
            listener.expect_type("MISSION_ITEM_REACHED", lambda r, s=seq: r.seq == s, timeout=60.0)
        corner = listener.expect_type("GLOBAL_POSITION_INT", lambda p: p.relative_alt < 2400)  # descending
        assert abs(corner.lat * 1e-7 - lat2) < 5e-6 and abs(corner.lon * 1e-7 - lon2) < 5e-6  # < 0.5 m
        listener.expect_type("HEARTBEAT", lambda h: not h.base_mode & armed, timeout=60.0)
        done = listener.expect_type("MISSION_CURRENT", lambda c: c.mission_state == 5)  # COMPLETE
        assert done.total == 5

