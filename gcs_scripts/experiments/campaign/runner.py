"""Flying a campaign's runs: ``fly_run`` (one run -> one result row) and ``fly_chunk`` (a chunk of runs -> rows).

``fly_chunk`` is the unit an executor hands to a worker (a process of the local pool, a Dask task). In-process,
a chunk's runs go through the closed loop in one call (``gcs_scripts.experiments.campaign.batch.fly_batch``, each run
being
the keyword arguments ``run_case_args`` gives); ``fly_run`` flies one run through ``run_case`` (the same loop
with one run), or through SITL.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from gcs_scripts.experiments.campaign.batch import BatchRun, fly_batch, supported
from gcs_scripts.experiments.campaign.results import FC_YAML
from gcs_scripts.experiments.campaign.spec import Run, Spec, spec_from_record
from gcs_scripts.experiments.flown import config_yaml, digest, flown_config
from gcs_scripts.experiments.inprocess import DivergedError, run_case
from gcs_scripts.experiments.metrics import METRICS
from gcs_scripts.experiments.trace import Trace

STATUSES = ("ok", "diverged", "failed")
_FLOWN: dict[tuple[str, str, str], tuple[str, str]] = {}
_FLOWN_MAX = 256


def run_case_args(spec: Spec, run: Run) -> dict[str, Any]:
    """The keyword arguments of the ``run_case`` call (and the ``BatchRun``) that flies ``run``."""
    return {"name": spec.case, "controller": run.controller, "fc_overrides": run.fc_overrides,
            "sim_overrides": run.sim_overrides, "scenario_overrides": run.scenario_overrides, "world": spec.world,
            "seed": run.seed, "divergence_m": spec.divergence_m}


def column_value(spec: Spec, key: str, value: Any) -> Any:
    """A dimension's value as stored in the table: a float if the dimension is numeric, else JSON text."""
    dim = next(d for d in spec.dimensions if d.key == key)
    return float(value) if dim.numeric else json.dumps(value)


def flown(spec: Spec, run: Run) -> tuple[str, str]:
    """The digest and the YAML of the fc configuration ``run`` flies (``gcs_scripts.experiments.flown``)."""
    key = (spec.digest, run.controller, json.dumps(run.fc_overrides, sort_keys=True))
    got = _FLOWN.get(key)
    if got is None:
        if len(_FLOWN) >= _FLOWN_MAX:
            del _FLOWN[next(iter(_FLOWN))]
        config = flown_config(spec.book, spec.case, controller=run.controller, fc_overrides=run.fc_overrides)
        d = digest(config)
        got = _FLOWN[key] = (d, config_yaml(config, header=f"fc configuration as flown, digest {d}"))
    return got


def base_row(spec: Spec, run: Run) -> dict[str, Any]:
    """The run's identity, its dimension values and its controller's configuration as flown (``fc_digest``,
    ``fc_file`` in the campaign directory)."""
    d, text = flown(spec, run)
    row: dict[str, Any] = {"run_id": run.run_id, "index": run.index, "controller": run.controller,
                           "grid": run.grid, "sample": run.sample, "seed": run.seed,
                           "fc_digest": d, "fc_file": f"controllers/{d}.yaml", FC_YAML: text}
    for key, value in run.values.items():
        row[key] = column_value(spec, key, value)
    return row


def diverged_reason(trace: Trace, *, limit_m: float) -> str | None:
    """After the fact (flights that could not stop early, e.g. through SITL): why ``trace`` counts as diverged."""
    if not np.all(np.isfinite(trace.state)):
        return "state not finite"
    err = np.linalg.norm(trace.pos - trace.ref_pos, axis=1)
    worst = float(err.max())
    if worst > limit_m + float(err[0]):
        return f"position {worst:.3g} m off the reference (limit {limit_m:g} m + {float(err[0]):.3g} m at release)"
    return None


@lru_cache(maxsize=8)
def _metric_names(record_json: str) -> tuple[str, ...]:
    spec = _spec(record_json)
    trace = run_case(spec.book, spec.case, controller=spec.controllers[0])
    assert trace is not None
    return tuple(METRICS[spec.case](trace))


def metric_names(spec: Spec) -> tuple[str, ...]:
    """The metric keys of the campaign's case (from one flight of the case as shipped), so that every row has
    every metric column, ``None`` where a run has none (diverged, failed)."""
    from gcs_scripts.experiments.campaign.spec import spec_record

    return _metric_names(json.dumps(spec_record(spec)))


def fly_run(spec: Spec, run: Run, *, through: str = "inprocess", record: bool = False,
            flight_dir: Path | None = None, metrics_of_case: Sequence[str] = ()) -> tuple[dict[str, Any],
                                                                                         Trace | None]:
    """Fly one run; return its table row (status ok / diverged / failed, its metrics, wall time) and, if
    ``record``, its trace. A run never raises: an exception becomes a ``failed`` row with its text.
    ``metrics_of_case``: metric columns every row gets (``None`` where this run has no value)."""
    row = base_row(spec, run)
    row.update(dict.fromkeys(metrics_of_case))
    t0 = time.perf_counter()
    trace: Trace | None = None
    status, error = "ok", ""
    metrics: dict[str, float] = {}
    try:
        if through == "sitl":
            from gcs_scripts.experiments.campaign.sitl import fly_run_sitl

            trace = fly_run_sitl(spec, run, flight_dir=flight_dir)
            reason = diverged_reason(trace, limit_m=spec.divergence_m)
            if reason:
                status, error = "diverged", reason
        else:
            trace = run_case(spec.book, **run_case_args(spec, run), record=True)
        if status == "ok" and trace is not None:
            metrics = METRICS[spec.case](trace)
    except DivergedError as exc:
        status, error = "diverged", str(exc)
    except Exception as exc:  # a run that raises is a row, never the end of the campaign
        status, error = "failed", f"{type(exc).__name__}: {exc}"
    row.update({k: float(v) for k, v in metrics.items()})
    row.update({"status": status, "error": error, "wall_s": time.perf_counter() - t0})
    return row, (trace if record else None)


@lru_cache(maxsize=4)
def _spec(record_json: str) -> Spec:
    return spec_from_record(json.loads(record_json), check_runs=False)


def fly_chunk(record: dict[str, Any], indices: Sequence[int], *, through: str = "inprocess",
              work_dir: str | None = None) -> list[dict[str, Any]]:
    """Fly runs ``indices`` of the campaign ``record`` (``spec_record``) and return their rows, in order.

    One call per chunk: the executors' task. ``work_dir`` (SITL) receives each flight's logs."""
    # (keys in the record's order: the order of the spec's dimensions numbers its grid)
    spec = _spec(json.dumps({k: v for k, v in record.items() if k != "metrics"}))
    names = tuple(record.get("metrics", ()))
    runs = [spec.run(int(i)) for i in indices]
    if through == "sitl":
        return [fly_run(spec, r, through="sitl", metrics_of_case=names,
                        flight_dir=None if work_dir is None else Path(work_dir) / r.run_id)[0] for r in runs]
    return _fly_inprocess(spec, runs, names)


def _fly_inprocess(spec: Spec, runs: list[Run], names: tuple[str, ...]) -> list[dict[str, Any]]:
    """The chunk flyer of the in-process path: the runs the closed loop can fly go through it in one call
    (``batch.fly_batch``); the rest, and every run of a chunk refused as a whole (a bad override: ``fly_run``
    makes that a ``failed`` row), fly one by one through ``fly_run``. Each batched row's wall time is its share of
    the call."""
    batch_runs = {r.index: BatchRun(**run_case_args(spec, r)) for r in runs}
    batched = [r for r in runs if supported(spec.book, batch_runs[r.index]) is None]
    rows: dict[int, dict[str, Any]] = {}
    if batched:
        t0 = time.perf_counter()
        try:
            outcomes = fly_batch(spec.book, [batch_runs[r.index] for r in batched], record=True)
        except Exception:  # refused before flying: each run's own error comes from run_case below
            outcomes = None
        if outcomes is not None:
            share = (time.perf_counter() - t0) / len(batched)
            for r, outcome in zip(batched, outcomes):
                rows[r.index] = _row_from_outcome(spec, r, outcome, names=names, wall_s=share)
    return [rows[r.index] if r.index in rows else fly_run(spec, r, metrics_of_case=names)[0] for r in runs]


def _row_from_outcome(spec: Spec, run: Run, outcome: Any, *, names: Sequence[str], wall_s: float) -> dict[str, Any]:
    """The row ``fly_run`` writes for a run whose flight (a ``Trace``) or exception is ``outcome``."""
    row = base_row(spec, run)
    row.update(dict.fromkeys(names))
    status, error = "ok", ""
    try:
        if isinstance(outcome, BaseException):
            raise outcome
        row.update({k: float(v) for k, v in METRICS[spec.case](outcome).items()})
    except DivergedError as exc:
        status, error = "diverged", str(exc)
    except Exception as exc:  # as fly_run: a run that raises is a row
        status, error = "failed", f"{type(exc).__name__}: {exc}"
    row.update({"status": status, "error": error, "wall_s": wall_s})
    return row

