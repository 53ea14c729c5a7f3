"""The Foxglove layout shipped in ``docs/foxglove-layout.json``: its panels built with foxglove-sdk's
``foxglove.layouts``, written in the format the Foxglove app exports and imports (Layouts > Import from file:
``configById`` with one configuration per panel id ``TYPE!ID``, and the ``layout`` tree of splits). The SDK's own
``Layout.to_json`` is the format of its notebook viewer, which the app does not import.

    python -m gcs_scripts.station.foxglove_layout [docs/foxglove-layout.json]

It opens any flight (``sim.mcap`` and ``fc.mcap`` of a ``sitl paper`` flight directory, or ``sitl up
--foxglove``'s vehicle 0 live): a 3D panel following the true body frame (the vehicle as simulated, the
vehicle as fc measured it, their trails, the reference path and the setpoint arrow), a plot of the position
error, a plot of the ESO's disturbance estimates beside the injected disturbance, a map of
``/sim/location`` (``foxglove.LocationFix`` of the true position, placed from the vehicle's geodetic home:
simlink's ``--home``, the same as fc's) and a Log panel of fc's status changes (``/fc/status_log``). The topics
are those of ``sitl_common.foxglove_out`` (a test keeps the two in step).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import foxglove.layouts as fl

from sitl_common.foxglove_out import LOCATION_TOPIC, PLAN_TOPIC, STATUS_LOG_TOPIC

LAYOUT_PATH = Path(__file__).resolve().parents[2] / "docs" / "foxglove-layout.json"
_XYZ_COLORS = {"x": "#e6194b", "y": "#3cb44b", "z": "#4363d8"}


def layout() -> fl.Layout:
    """The layout: 3D view on the left; position error, ESO estimates and map on the right."""
    three_d = fl.ThreeDeePanel(
        title="vehicle (blue: true, green: measured; orange: reference flown, grey: plan, arrow: setpoint)",
        config=fl.ThreeDeeConfig(
            follow_tf="body",
            fixed_frame="world",
            follow_mode="follow-position",
            camera_state=fl.ThreeDeeCameraState(distance=4.0, phi=60.0, theta_offset=45.0, perspective=True,
                                                 target=(0.0, 0.0, 0.0), target_offset=(0.0, 0.0, 0.0),
                                                 target_orientation=(0.0, 0.0, 0.0, 1.0), fovy=45.0, near=0.01,
                                                 far=5000.0),
            topics={
                "/sim/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                "/fc/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                "/fc/setpoint": fl.BaseRendererPoseTopicSettings(visible=True, type="arrow", color="#f59a23"),
                PLAN_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
            },
            layers={"grid": fl.BaseRendererGridLayerSettings(visible=True, frame_id="world", size=20.0,
                                                               divisions=20)},
        ),
    )
    error = fl.PlotPanel(
        title="position error (measured - setpoint), m",
        config=fl.PlotConfig(paths=[
            *(_series(f"/fc/position_error.{a}", f"error {a}", c) for a, c in _XYZ_COLORS.items()),
            _series("/fc/position_error.norm", "|error|", "#000000"),
        ], show_legend=True),
    )
    eso = fl.PlotPanel(
        title="disturbance: ESO estimate (solid) and injected (dashed), m/s^2",
        config=fl.PlotConfig(paths=[
            *(s for a, c in _XYZ_COLORS.items() for s in (
                _series(f"/fc/eso.{a}", f"ESO {a}", c),
                _series(f"/sim/disturbance.{a}", f"injected {a}", c, line_style="dashed"),
            )),
        ], show_legend=True),
    )
    geo = fl.MapPanel(title="map (/sim/location)", config=fl.MapConfig(follow_topic=LOCATION_TOPIC, zoom_level=19))
    status = fl.LogPanel(title="fc status (mode, armed, landed state, task, item, battery)",
                         config=fl.LogConfig(topic_to_render=STATUS_LOG_TOPIC))
    right = fl.SplitContainer(direction="column", items=[fl.SplitItem(content=error), fl.SplitItem(content=eso),
                                                         fl.SplitItem(content=geo), fl.SplitItem(content=status)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=three_d), fl.SplitItem(proportion=2, content=right)]))


def _series(value: str, label: str, color: str, *, line_style: str = "solid") -> fl.PlotSeries:
    return fl.PlotSeries(value=value, label=label, color=color, line_style=line_style, enabled=True,
                         timestamp_method="receiveTime")


# SDK panelType -> the app's panel id prefix (the app's Log panel is "RosOut", its old name)
_APP_PANEL_TYPES = {"ThreeDee": "3D", "Plot": "Plot", "Map": "map", "Log": "RosOut"}


def app_layout(sdk_layout: fl.Layout) -> dict[str, Any]:
    """``sdk_layout`` in the app's export format: ``configById`` (panel id -> its configuration, the title as
    ``foxglovePanelTitle``) and ``layout``, a binary tree of ``{first, second, direction, splitPercentage}``."""
    tree = json.loads(sdk_layout.to_json())["content"]
    configs: dict[str, dict[str, Any]] = {}

    def node(item: dict[str, Any]) -> str | dict[str, Any]:
        if item["type"] == "panel":
            kind = _APP_PANEL_TYPES[item["panelType"]]
            panel_id = f"{kind}!sitl{len(configs) + 1}"
            config = dict(item.get("config", {}))
            if "title" in item:
                config["foxglovePanelTitle"] = item["title"]
            configs[panel_id] = config
            return panel_id
        if item["type"] != "split":
            raise ValueError(f"container {item['type']!r} has no place in the app's layout tree here")
        items = item["items"]
        total = sum(i["proportion"] for i in items)
        first, rest = items[0], items[1:]
        head = node(first["content"])
        if not rest:
            return head
        second = node({"type": "split", "direction": item["direction"], "items": rest}) if len(rest) > 1 \
            else node(rest[0]["content"])
        return {"first": head, "second": second, "direction": item["direction"],
                "splitPercentage": round(100.0 * first["proportion"] / total, 2)}

    root = node(tree)
    return {"configById": configs, "globalVariables": {}, "userNodes": {}, "playbackConfig": {"speed": 1.0},
            "layout": root}


def layout_json() -> str:
    """The text of ``docs/foxglove-layout.json``."""
    return json.dumps(app_layout(layout()), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0]) if args else LAYOUT_PATH
    out.write_text(layout_json(), encoding="utf-8")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
