"""Fly one case through the real SITL stack: simlink + fc processes, this script as the GCS over MAVLink."""

from __future__ import annotations

import json
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

import yaml
from pydantic import TypeAdapter

from gcs_scripts.experiments.cases import CaseBook
from gcs_scripts.experiments.logs import trace_from_logs
from gcs_scripts.experiments.trace import Trace
from gcs_scripts.station.client import Vehicle
from gcs_scripts.station.launch import Stack
from gcs_scripts.station.record import GcsRecorder
from simlink.config import load_config as load_sim_config
from simlink.disturbance import Component
from simlink.world.config import WorldConfig, world_params
from sitl_common import cpus
from sitl_common.config import merge, read_yaml
from sitl_common.cpus import plan_cpus
from sitl_common.foxglove_out import write_plan
from sitl_common.startup import mark

if TYPE_CHECKING:
    from gcs_scripts.station.zygote import Zygote

_COMPONENT = TypeAdapter(Component)


def write_flight_files(book: CaseBook, name: str, *, controller: str, flight_dir: Path,
                       fc_config: str | Path | None = None, world: WorldConfig | None = None,
                       fc_overrides: dict | None = None) -> tuple[Path, Path]:
    """The fc configuration (the case's gains under the named controller's configuration, then
    ``fc_overrides``) and the simlink scenario (with its world: the ideal one unless ``world``) for one flight."""
    flight_dir.mkdir(parents=True, exist_ok=True)
    case = book.cases[name]
    user = read_yaml(fc_config) if fc_config else {}
    fc_path = flight_dir / "fc.yaml"
    overrides = book.controller_overrides(name, controller=controller)
    if fc_overrides:
        overrides = merge(overrides, fc_overrides)
    fc_path.write_text(yaml.safe_dump(merge(user, overrides)), encoding="utf-8")
    scenario = {
        "initial_position_m": list(case.initial_position_m),
        "disturbance": [_COMPONENT.dump_python(c) for c in case.disturbance],
        "ground": False,
        "world": world_params(world if world is not None else WorldConfig()),
    }
    scenario_path = flight_dir / "scenario.yaml"
    scenario_path.write_text(yaml.safe_dump(scenario), encoding="utf-8")
    return fc_path, scenario_path


def fly_case_sitl(book: CaseBook, name: str, *, controller: str, flight_dir: Path, speed: str = "max",
                  fc_config: str | Path | None = None, sim_config: str | Path | None = None,
                  timeout_s: float = 600.0, pin: bool = True, world: WorldConfig | None = None,
                  fc_overrides: dict | None = None, cpu: int | None = None, zygote: Zygote | None = None) -> Trace:
    """Start the stack for case ``name``, fly it from this process as a GCS would, stop, rebuild the trace.

    ``pin``: simlink + fc on one CPU (``cpu``, else the highest: ``plan_cpus``) and this process (the GCS) on
    the others for the flight (``sitl_common.cpus``); a no-op on a one-CPU machine. ``zygote``: fork the
    processes from it (``Stack.zygote``)."""
    mark("flight:begin")
    fc_path, scenario_path = write_flight_files(book, name, controller=controller, flight_dir=flight_dir,
                                                fc_config=fc_config, world=world, fc_overrides=fc_overrides)
    case = book.cases[name]
    # The planned path for Foxglove (plan.mcap beside sim.mcap and fc.mcap), sampled at 50 Hz of case time.
    steps = max(1, round(case.duration_s * 50))
    write_plan(flight_dir / "plan.mcap", [tuple(case.trajectory(k * case.duration_s / steps).pos)
                                          for k in range(steps + 1)])
    mark("flight:files")
    recorder = GcsRecorder(flight_dir / "gcs.mcap", deferred=True, writer="foxglove")  # written after the flight
    vehicle = Vehicle("udpin:127.0.0.1:0", on_message=recorder, sync=True)  # deterministic: SIM_OF_WAIT
    stack = Stack(speed=speed, fc_config=fc_path, sim_config=Path(sim_config) if sim_config else None,
                  scenario=scenario_path, log_dir=flight_dir, sim_port=0, gcs_bind=0, api_bind=0,
                  api_remote=f"127.0.0.1:{vehicle.local_port}", gcs_remote="127.0.0.1:9",
                  cpu=(plan_cpus(1)[0] if cpu is None else cpu) if pin else None, zygote=zygote)
    mine = cpus.allowed()
    started_s = time.time()
    try:
        stack.spawn()
        mark("flight:spawned")
        stack.wait_ready()
        if stack.cpu is not None:
            cpus.move(cpus.others(stack.cpu))
        vehicle.wait_heartbeat(timeout_s=30.0)
        mark("flight:heartbeat")
        vehicle.fly(case.trajectory, duration_s=case.duration_s, timeout_s=timeout_s)
        mark("flight:flown")
    finally:
        if stack.cpu is not None:
            cpus.move(mine)
        with ThreadPoolExecutor(1) as io:  # gcs.mcap written while the processes stop (their waits hold no GIL)
            written = io.submit(recorder.close)
            codes = stack.stop()
            written.result()
        vehicle.close()
        (flight_dir / "run.json").write_text(json.dumps(
            {"case": name, "controller": controller, "speed": speed, "exit_codes": codes,
             "wall_unix_s": [started_s, time.time()],
             "world_params": world_params(world if world is not None else WorldConfig())}, indent=2))
        for child in (stack.sim, stack.fc):
            if child is not None:
                (flight_dir / f"{child.name}.out").write_text(child.text() + "\n", encoding="utf-8")
    mark("flight:stopped")
    bounds = load_sim_config(sim_config).vehicle.input_bounds
    trace = trace_from_logs(flight_dir, book=book, bounds=bounds)
    mark("flight:trace")
    return trace
