"""One campaign run through the real stack (``--through sitl``): simlink + fc processes on their own free
ports, this process as the ground station, the trace rebuilt from the logs (``gcs_scripts.experiments.sitl_flight``).

The run's values reach the processes as files: the case with its scenario overrides and the controller with
its fc overrides make a one-run case book (fc.yaml and scenario.yaml are written from it, the scenario with the
run's world: the spec's, the ``scenario.world`` overrides over it, the run's seed); the plant's overrides become
``--config sim.yaml``. Several runs fly at once when the executor has several workers: each worker
process starts its own stack on its own ports (CPU placement left to the kernel).
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import yaml
from pydantic import TypeAdapter

from gcs_scripts.experiments.campaign.batch import resolve_world
from gcs_scripts.experiments.campaign.spec import Run, Spec
from gcs_scripts.experiments.cases import Case, CaseBook, Controller
from gcs_scripts.experiments.sitl_flight import fly_case_sitl
from gcs_scripts.experiments.trace import Trace
from gcs_scripts.station.zygote import process_zygote
from sitl_common.config import merge, validate

_CASE = TypeAdapter(Case)


def run_book(spec: Spec, run: Run) -> CaseBook:
    """The case book in which flying ``spec.case`` with ``run.controller`` is this run (fc and scenario)."""
    book = spec.book
    case = book.cases[spec.case]
    scenario = {k: v for k, v in run.scenario_overrides.items() if k != "world"}
    if scenario:
        case = validate(_CASE, merge(_CASE.dump_python(case), scenario), source="scenario overrides")
    ctrl = book.controllers[run.controller]
    controller = Controller(label=ctrl.label, fc=merge(ctrl.fc, run.fc_overrides), gain_sets=ctrl.gain_sets)
    return dataclasses.replace(book, cases={**book.cases, spec.case: case},
                               controllers={**book.controllers, run.controller: controller})


def fly_run_sitl(spec: Spec, run: Run, *, flight_dir: Path | None = None, speed: str = "max") -> Trace:
    """Fly ``run`` through simlink + fc (forked from this process's zygote: ``process_zygote``); its logs go to
    ``flight_dir`` (a scratch directory if None)."""
    scratch = None
    if flight_dir is None:
        scratch = tempfile.TemporaryDirectory(prefix=f"campaign-{run.run_id}-")
        flight_dir = Path(scratch.name)
    try:
        flight_dir.mkdir(parents=True, exist_ok=True)
        sim_config = None
        if run.sim_overrides:
            sim_config = flight_dir / "sim.yaml"
            sim_config.write_text(yaml.safe_dump(run.sim_overrides), encoding="utf-8")
        world = resolve_world(spec.world, overrides=run.scenario_overrides.get("world"), seed=run.seed)
        return fly_case_sitl(run_book(spec, run), spec.case, controller=run.controller, flight_dir=flight_dir,
                             speed=speed, sim_config=sim_config, pin=False, world=world, zygote=process_zygote())
    finally:
        if scratch is not None:
            scratch.cleanup()
