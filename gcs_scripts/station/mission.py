"""``sitl mission FILE --out DIR``: fly a mission file through the SITL stack and report how it was flown.

Also the pymavlink mission example: :func:`fly_mission` is what a mission script does against PX4 (connect,
upload with the mission protocol, arm, AUTO.MISSION, follow MISSION_CURRENT / MISSION_ITEM_REACHED to the end,
wait for the landing's disarm if the mission lands), with the project's client (``gcs_scripts.station.client``,
pymavlink
underneath). The stack's onboard logs (``fc.mcap``, ``sim.mcap``) are written to DIR beside the report.

Files: a QGroundControl plan (``.plan``, JSON: ``mission.items`` of ``SimpleItem``; complex items such as surveys
are refused, naming the item) or a QGC WPL 110 waypoint file (MAVProxy's and QGC's text format; its item 0 is
uploaded as it is, PX4 flies it as a waypoint). The report (``report.md``, ``legs.json``, ``track.csv``,
``path.png``): per leg between consecutive position items, the planned leg, the time flown, the largest and RMS
distance of the flown path from the leg's straight line (for RTL: the line home, which its climb and descent
leave on purpose), and the tracking error (distance between the vehicle
and the navigator's reference, from POSITION_TARGET_LOCAL_NED) RMS and largest; and the reference's own largest
acceleration and jerk (horizontal and vertical, from the acceleration it feeds forward, differenced between
its 50 Hz samples), to hold against MPC_ACC_HOR / MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX and MPC_JERK_AUTO.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
from pathlib import Path
from typing import Any

import pymap3d
import yaml
from pymavlink import mavutil

from gcs_scripts.station.client import ClientError, MissionItem, Vehicle
from gcs_scripts.station.launch import Stack

mavlink = mavutil.mavlink

NAV_POSITION = {mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_TAKEOFF,
                mavlink.MAV_CMD_NAV_LAND}


class PlanError(ValueError):
    """A mission file that cannot be flown; the message names the file and the item."""


def load_plan(path: Path) -> list[MissionItem]:
    """A ``.plan`` (JSON) or QGC WPL 110 file -> mission items."""
    text = Path(path).read_text(encoding="utf-8")
    if text.startswith("QGC WPL 110"):
        return _load_wpl(path, text)
    try:
        plan = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanError(f"{path}: neither a QGC WPL 110 file nor a .plan (JSON): {exc}") from None
    items = plan.get("mission", {}).get("items") if isinstance(plan, dict) else None
    if not isinstance(items, list):
        raise PlanError(f"{path}: no mission.items list")
    out = []
    for i, it in enumerate(items):
        if it.get("type") != "SimpleItem":
            raise PlanError(f"{path}: item {i}: type {it.get('type')!r} not supported (only SimpleItem)")
        p = [math.nan if v is None else float(v) for v in it.get("params", [])]
        if len(p) != 7:
            raise PlanError(f"{path}: item {i}: params must be 7 numbers")
        out.append(MissionItem(int(it["command"]), p[4], p[5], p[6], (p[0], p[1], p[2], p[3]), int(it["frame"])))
    return out


def _load_wpl(path: Path, text: str) -> list[MissionItem]:
    out = []
    for n, line in enumerate(text.splitlines()[1:], start=2):
        if not line.strip():
            continue
        f = line.split()
        if len(f) != 12:
            raise PlanError(f"{path}: line {n}: expected 12 fields, found {len(f)}")
        try:
            frame, cmd = int(f[2]), int(f[3])
            p1, p2, p3, p4, lat, lon, alt = (float(x) for x in f[4:11])
        except ValueError:
            raise PlanError(f"{path}: line {n}: not numbers") from None
        out.append(MissionItem(cmd, lat, lon, alt, (p1, p2, p3, p4), frame))
    return out


def _local(item: MissionItem, origin: tuple[float, float, float], here: tuple[float, float, float]
           ) -> tuple[float, float, float]:
    """The ENU point an item asks for (home = the origin; NaN or 0, 0: here)."""
    if not math.isfinite(item.lat) or (item.lat == 0.0 and item.lon == 0.0):
        e, n = here[0], here[1]
    else:
        e, n, _ = pymap3d.geodetic2enu(item.lat, item.lon, origin[2], *origin)
    if item.command == mavlink.MAV_CMD_NAV_LAND:
        return (float(e), float(n), 0.0)
    relative = item.frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    u = item.alt if relative else item.alt - origin[2]
    return (float(e), float(n), float(u))


def fly_mission(items: list[MissionItem], out: Path, *, speed: str = "max", timeout_s: float = 300.0,
                params: dict[str, float] | None = None) -> dict[str, Any]:
    """Fly ``items`` through a fresh stack (logs in ``out``); write and return the report."""
    out.mkdir(parents=True, exist_ok=True)
    scenario = out / "scenario.yaml"
    scenario.write_text(yaml.safe_dump({"initial_position_m": [0.0, 0.0, 0.0], "ground": True}), encoding="utf-8")
    raw: list[tuple[int, int, tuple[float, float, float]]] = []  # (time_boot_ms, current item, ENU position)
    refs: dict[int, tuple[float, float, float]] = {}  # time_boot_ms -> the reference flown then (ENU)
    ref_acc: list[tuple[int, int, tuple[float, float, float]]] = []  # (time_boot_ms, item, ENU acceleration)
    state: dict[str, Any] = {"seq": 0}

    def on_message(m: Any) -> None:
        kind = m.get_type()
        if kind == "MISSION_CURRENT":
            state["seq"] = int(m.seq)
        elif kind == "POSITION_TARGET_LOCAL_NED":
            refs[int(m.time_boot_ms)] = (m.y, m.x, -m.z)
            ref_acc.append((int(m.time_boot_ms), state["seq"], (m.afy, m.afx, -m.afz)))
        elif kind == "LOCAL_POSITION_NED":
            raw.append((int(m.time_boot_ms), state["seq"], (m.y, m.x, -m.z)))

    vehicle = Vehicle("udpin:127.0.0.1:0", on_message=on_message)
    stack = Stack(speed=speed, scenario=scenario, log_dir=out, sim_port=0, gcs_bind=0, api_bind=0,
                  api_remote=f"127.0.0.1:{vehicle.local_port}", gcs_remote="127.0.0.1:9")
    try:
        stack.start()
        vehicle.wait_heartbeat(timeout_s=30.0)
        origin_msg = vehicle.wait_for(lambda m: m.get_type() == "GPS_GLOBAL_ORIGIN", timeout_s=30.0,
                                      what="GPS_GLOBAL_ORIGIN")
        origin = (origin_msg.latitude * 1e-7, origin_msg.longitude * 1e-7, origin_msg.altitude * 1e-3)
        for name, value in (params or {}).items():
            vehicle.set_param(name, value)
        vehicle.set_message_rate(mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, 50.0)
        vehicle.set_message_rate(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0)
        vehicle.upload_mission(items)
        vehicle.start_mission()
        reached = vehicle.wait_mission_done(timeout_s=timeout_s)
        lands = any(i.command in (mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) for i in items)
        if lands and vehicle.armed:
            vehicle.wait_disarmed(timeout_s=timeout_s)
    finally:
        stack.stop()
        vehicle.close()
    samples = _paired(raw, refs)
    report = _report(items, origin, samples, reached, ref_acc)
    _write(out, report, samples)
    return report


def _paired(raw: list[Any], refs: dict[int, tuple[float, float, float]]) -> list[Any]:
    """Each position sample with the reference at its time, interpolated between the reference's own samples
    (both streams 50 Hz, on the vehicle's clock, in different phases); None outside the reference's span."""
    import numpy as np

    if not refs:
        return [(ms, seq, p, None) for ms, seq, p in raw]
    t_ref = np.array(sorted(refs), dtype=float)
    r = np.array([refs[int(t)] for t in t_ref])
    out = []
    for ms, seq, p in raw:
        if not t_ref[0] <= ms <= t_ref[-1]:
            out.append((ms, seq, p, None))
            continue
        out.append((ms, seq, p, tuple(float(np.interp(ms, t_ref, r[:, i])) for i in range(3))))
    return out


def _reference_peaks(acc: list[tuple[int, int, tuple[float, float, float]]], seq: int) -> dict[str, float | None]:
    """The largest acceleration and jerk (horizontal norm, vertical) of the reference while ``seq`` was current."""
    pts = sorted({ms: a for ms, s, a in acc if s == seq}.items())
    out: dict[str, float | None] = {"ref_acc_h_max_mps2": None, "ref_acc_v_max_mps2": None,
                                    "ref_jerk_h_max_mps3": None, "ref_jerk_v_max_mps3": None}
    if not pts:
        return out
    out["ref_acc_h_max_mps2"] = round(max(math.hypot(a[0], a[1]) for _, a in pts), 4)
    out["ref_acc_v_max_mps2"] = round(max(abs(a[2]) for _, a in pts), 4)
    jerks = [((a1[0] - a0[0]) / dt, (a1[1] - a0[1]) / dt, (a1[2] - a0[2]) / dt)
             for (t0, a0), (t1, a1) in itertools.pairwise(pts) if (dt := (t1 - t0) * 1e-3) > 0.0]
    if jerks:
        out["ref_jerk_h_max_mps3"] = round(max(math.hypot(j[0], j[1]) for j in jerks), 4)
        out["ref_jerk_v_max_mps3"] = round(max(abs(j[2]) for j in jerks), 4)
    return out


def _report(items: list[MissionItem], origin: tuple[float, float, float], samples: list[Any],
            reached: list[int], ref_acc: list[tuple[int, int, tuple[float, float, float]]] | None = None
            ) -> dict[str, Any]:
    legs = []
    here = (0.0, 0.0, 0.0)
    prev: tuple[float, float, float] | None = here
    for seq, it in enumerate(items):
        rtl = it.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
        if it.command not in NAV_POSITION and not rtl:
            continue
        start = prev if prev is not None else here
        end = here if rtl else _local(it, origin, start)  # RTL: its planned leg is the straight line home
        if it.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            end = (start[0], start[1], end[2])
        pts = [(ms, p, r) for ms, s, p, r in samples if s == seq]
        dev = [_dist_to_segment(p, start, end) for _, p, _ in pts]
        err = [math.dist(p, r) for _, p, r in pts if r is not None]
        legs.append({
            "seq": seq, "command": it.command, "from_enu_m": [round(x, 3) for x in start],
            "to_enu_m": [round(x, 3) for x in end], "planned_m": round(math.dist(start, end), 3),
            "duration_s": round((pts[-1][0] - pts[0][0]) * 1e-3, 3) if pts else 0.0,
            "path_deviation_max_m": round(max(dev), 4) if dev else None,
            "path_deviation_rms_m": round(math.sqrt(sum(d * d for d in dev) / len(dev)), 4) if dev else None,
            "tracking_error_max_m": round(max(err), 4) if err else None,
            "tracking_error_rms_m": round(math.sqrt(sum(e * e for e in err) / len(err)), 4) if err else None,
            "reached": seq in reached,
            **_reference_peaks(ref_acc or [], seq),
        })
        prev = end
    return {"origin": list(origin), "items": len(items), "reached": reached, "legs": legs}


def _dist_to_segment(p: tuple[float, float, float], a: tuple[float, float, float],
                     b: tuple[float, float, float]) -> float:
    ab = [b[i] - a[i] for i in range(3)]
    ap = [p[i] - a[i] for i in range(3)]
    den = sum(x * x for x in ab)
    u = 0.0 if den == 0.0 else max(0.0, min(1.0, sum(ab[i] * ap[i] for i in range(3)) / den))
    return math.dist(p, [a[i] + u * ab[i] for i in range(3)])


def _write(out: Path, report: dict[str, Any], samples: list[Any]) -> None:
    (out / "legs.json").write_text(json.dumps(report, indent=2), encoding="utf-8")
    with (out / "track.csv").open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["time_boot_ms", "seq", "e_m", "n_m", "u_m", "ref_e_m", "ref_n_m", "ref_u_m"])
        for ms, seq, p, r in samples:
            w.writerow([ms, seq, *(f"{x:.4f}" for x in p), *(f"{x:.4f}" for x in (r or (math.nan,) * 3))])
    lines = ["# Mission flight", "", f"{report['items']} items; reached: {report['reached']}", "",
             "| item | command | planned (m) | time (s) | path dev. max / RMS (m) | tracking err. max / RMS (m) "
             "| ref. acc. h / v (m/s^2) | ref. jerk h / v (m/s^3) |",
             "|---|---|---|---|---|---|---|---|"]
    for leg in report["legs"]:
        lines.append(f"| {leg['seq']} | {leg['command']} | {leg['planned_m']} | {leg['duration_s']} | "
                     f"{leg['path_deviation_max_m']} / {leg['path_deviation_rms_m']} | "
                     f"{leg['tracking_error_max_m']} / {leg['tracking_error_rms_m']} | "
                     f"{leg['ref_acc_h_max_mps2']} / {leg['ref_acc_v_max_mps2']} | "
                     f"{leg['ref_jerk_h_max_mps3']} / {leg['ref_jerk_v_max_mps3']} |")
    (out / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot([p[0] for _, _, p, _ in samples], [p[1] for _, _, p, _ in samples], lw=1, label="flown")
    for leg in report["legs"]:
        a, b = leg["from_enu_m"], leg["to_enu_m"]
        ax.plot([a[0], b[0]], [a[1], b[1]], "k--", lw=0.8)
        ax.annotate(str(leg["seq"]), (b[0], b[1]))
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal")
    ax.legend()
    fig.savefig(out / "path.png", dpi=100)
    plt.close(fig)


def main(path: str, out: str, *, speed: str = "max", params: dict[str, float] | None = None) -> int:
    try:
        items = load_plan(Path(path))
        report = fly_mission(items, Path(out), speed=speed, params=params)
    except (PlanError, OSError) as exc:
        print(f"sitl mission: {exc}")
        return 2
    except ClientError as exc:
        print(f"sitl mission: the vehicle did not fly it: {exc}")
        return 1
    print(f"{len(report['reached'])} of {report['items']} items reached; see {Path(out) / 'report.md'}")
    return 0
