"""The tune itself: an Optuna study on disk (its journal file, ``DIR/study.journal``, so a killed tune resumes),
each trial a candidate configuration that is first checked against the margin constraints (pruned, not flown, if
short of them) and then flown over the distribution through the campaign engine (one campaign per case, local
pool or Dask; the same worlds for every candidate), scored by the spec's objective."""

from __future__ import annotations

import json
import math
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import optuna

from fc.config import load_config as load_fc_config
from gcs_scripts.experiments.campaign.executors import LocalPool, default_workers, run_campaign
from gcs_scripts.experiments.campaign.results import CampaignDir
from gcs_scripts.experiments.campaign.spec import SpecError
from gcs_scripts.experiments.flown import digest
from gcs_scripts.experiments.tune.spec import CANDIDATE, TuneSpec

#: A trial with more diverged runs than allowed scores this plus its count of diverged runs (worse than any
#: feasible candidate, and ordered among the infeasible ones).
INFEASIBLE = 1000.0
JOURNAL = "study.journal"
RECORD = "tune.json"


@dataclass(frozen=True)
class Margins:
    """Each loop's stability and margins at the world's nominal point (``sitl analyze``'s code)."""

    channels: tuple[tuple[str, bool, float, float], ...]  # channel, stable, phase margin deg, gain margin dB

    @property
    def worst_phase_deg(self) -> float:
        return min(pm if stable else -math.inf for _, stable, pm, _ in self.channels)

    @property
    def worst_gain_db(self) -> float:
        return min(gm if stable else -math.inf for _, stable, _, gm in self.channels)

    def deficits(self, *, phase_deg: float, gain_db: float) -> tuple[float, float]:
        """How far the worst loop is short of each margin (<= 0: met); an unstable loop counts as -90 deg and
        -60 dB."""
        worst_pm = max(self.worst_phase_deg, -90.0)
        worst_gm = max(self.worst_gain_db, -60.0)
        return phase_deg - worst_pm, gain_db - worst_gm

    def violations(self, *, phase_deg: float, gain_db: float) -> list[str]:
        out = []
        for ch, stable, pm, gm in self.channels:
            if not stable:
                out.append(f"{ch} unstable")
            elif pm < phase_deg or gm < gain_db:
                out.append(f"{ch} PM {pm:.1f} deg / GM {gm:.1f} dB")
        return out


_MARGINS: dict[tuple[str, str], Margins] = {}


def margins_of(spec: TuneSpec, fc: dict[str, Any]) -> Margins:
    """The margins of the complete fc configuration ``fc`` in every channel at the spec's nominal world (once per
    configuration and world in this process)."""
    from gcs_scripts.experiments.analyze import CHANNELS, analyze_channel, from_world_config

    campaign = spec.campaign(spec.data.cases[0], {CANDIDATE: fc}, samples=1, seed=spec.data.seed)
    config = load_fc_config(overrides=fc)
    key = (digest(config), repr(campaign.world))
    if key not in _MARGINS:
        world = from_world_config(campaign.world, name="nominal")
        results = [analyze_channel(config, world, c, circle=False, noise=False) for c in range(6)]
        _MARGINS[key] = Margins(tuple((CHANNELS[c], r.stable, float(r.phase_margin_deg), float(r.gain_margin_db))
                                      for c, r in enumerate(results)))
    return _MARGINS[key]


def quantile(values: list[float], q: float) -> float:
    return float(np.quantile(np.asarray(values, dtype=float), q)) if values else math.inf


@dataclass
class Flown:
    """One candidate's flights: per case, the campaign's rows."""

    rows: dict[str, list[dict[str, Any]]]

    def metric(self, case: str, name: str) -> list[float]:
        return [float(r[name]) for r in self.rows[case] if r["status"] == "ok" and r.get(name) is not None]

    @property
    def diverged(self) -> int:
        return sum(r["status"] != "ok" for rows in self.rows.values() for r in rows)


def fly(spec: TuneSpec, controllers: dict[str, dict[str, Any]], directory: Path, *, samples: int, seed: int,
        executor: str, workers: int | None, scheduler: str | None, pool: LocalPool | None = None) -> Flown:
    """Fly every case of the spec over the distribution (``samples`` worlds from ``seed``) with ``controllers``
    (name -> complete fc configuration, or ``{}`` for a case-book controller), one campaign per case in
    ``directory/<case>`` (runs it already holds are not flown again), on ``pool`` if given (local)."""
    rows = {}
    for case in spec.data.cases:
        campaign = spec.campaign(case, controllers, samples=samples, seed=seed)
        run_campaign(campaign, directory / case, executor=executor, workers=workers, scheduler=scheduler,
                     progress=False, pool=pool)
        rows[case] = CampaignDir(directory / case).table().to_pylist()
    return Flown(rows)


def score(spec: TuneSpec, flown: Flown) -> tuple[float, dict[str, float]]:
    """The objective (the weighted quantiles) and each term's value; past ``max_diverged``, ``INFEASIBLE`` plus
    the diverged count."""
    terms = {f"{t.case}.{t.metric}.q{t.quantile:g}": quantile(flown.metric(t.case, t.metric), t.quantile)
             for t in spec.data.objective}
    value = sum(t.weight * v for t, v in zip(spec.data.objective, terms.values()))
    if flown.diverged > spec.data.constraints.max_diverged or not math.isfinite(value):
        value = INFEASIBLE + flown.diverged
    return value, terms


@dataclass(frozen=True)
class Objective:
    """Optuna's objective: a trial's params -> candidate -> margins (pruned if short) -> flights -> score."""

    spec: TuneSpec
    out_dir: Path
    executor: str
    workers: int | None
    scheduler: str | None
    progress: bool
    pool: LocalPool | None = None

    def __call__(self, trial: optuna.Trial) -> float:
        t0 = time.perf_counter()
        d = self.spec.data
        values = {name: trial.suggest_float(name, p.low, p.high, log=p.log) for name, p in d.params.items()}
        fc = self.spec.candidate(values)
        key = digest(load_fc_config(overrides=fc))
        trial.set_user_attr("fc_digest", key)
        margins = margins_of(self.spec, fc)
        trial.set_user_attr("margins", [list(m) for m in margins.channels])
        c = d.constraints
        short = margins.violations(phase_deg=c.phase_margin_deg, gain_db=c.gain_margin_db)
        phase, gain = margins.deficits(phase_deg=c.phase_margin_deg, gain_db=c.gain_margin_db)
        trial.set_constraint("phase_margin_deficit_deg", phase)  # <= 0: met; TPE learns from the pruned too
        trial.set_constraint("gain_margin_deficit_db", gain)
        if short:
            trial.set_constraint("diverged_beyond", 0.0)
            trial.set_user_attr("pruned", "; ".join(short))
            self._say(trial, "pruned (margins: " + "; ".join(short) + ")", t0)
            raise optuna.TrialPruned("; ".join(short))
        flown = fly(self.spec, {CANDIDATE: fc}, self.out_dir / "flights" / key, samples=d.samples, seed=d.seed,
                    executor=self.executor, workers=self.workers, scheduler=self.scheduler, pool=self.pool)
        value, terms = score(self.spec, flown)
        trial.set_constraint("diverged_beyond", float(flown.diverged - c.max_diverged))
        trial.set_user_attr("terms", terms)
        trial.set_user_attr("diverged", flown.diverged)
        self._say(trial, f"{value:.4g} (" + ", ".join(f"{k} {v:.4g}" for k, v in terms.items())
                  + f", diverged {flown.diverged})", t0)
        return value

    def _say(self, trial: optuna.Trial, what: str, t0: float) -> None:
        if self.progress:
            print(f"trial {trial.number}: {what} [{time.perf_counter() - t0:.1f} s]", file=sys.stderr, flush=True)


def sampler_of(spec: TuneSpec) -> optuna.samplers.BaseSampler:
    """TPE (it takes the trials' constraints: the margin deficits of the pruned candidates too), or CMA-ES (from
    the centre of the bounds; it learns from completed trials only). Trial 0 is the start either way."""
    opt = spec.data.optimizer
    if opt.sampler == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=opt.seed)
    with warnings.catch_warnings():  # multivariate TPE is marked experimental by Optuna
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.samplers.TPESampler(seed=opt.seed, multivariate=opt.multivariate)


def open_study(spec: TuneSpec, out_dir: Path) -> optuna.Study:
    """The study in ``out_dir`` (created, or resumed: a trial a killed tune left running is failed and its
    params enqueued again, so the same candidate flies, and its campaigns fly only the runs they miss)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    record = out_dir / RECORD
    if record.exists():
        old = json.loads(record.read_text(encoding="utf-8"))
        if old.get("digest") != spec.digest:
            raise SpecError(f"{out_dir}: made by a different tune spec ({old.get('name')!r}, digest "
                            f"{old.get('digest')}; this spec: {spec.digest}): use another --out")
    else:
        record.write_text(json.dumps({"name": spec.data.name, "digest": spec.digest, "source": spec.source,
                                      "spec": spec.raw}, indent=2) + "\n", encoding="utf-8")
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(out_dir / JOURNAL)))
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(study_name=spec.data.name, storage=storage, direction="minimize",
                                sampler=sampler_of(spec), load_if_exists=True)
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)
        study.enqueue_trial(t.params, skip_if_exists=False)
    if not study.trials:
        study.enqueue_trial(spec.start_values())  # trial 0: the start controller (its params, in bounds)
    return study


def finished(study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
    states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    return study.get_trials(deepcopy=False, states=states)


def run_study(spec: TuneSpec, out_dir: str | Path, *, executor: str = "local", workers: int | None = None,
              scheduler: str | None = None, trials: int | None = None, progress: bool = True,
              pool: LocalPool | None = None) -> optuna.Study:
    """Run the tune's trials until ``trials`` (default the spec's) have finished (completed or pruned). Local:
    every trial's campaigns fly on one process pool (``pool``, or one of the tune's own), whose workers keep the
    worlds they have prepared (the same worlds every trial)."""
    out = Path(out_dir)
    study = open_study(spec, out)
    target = trials if trials is not None else spec.data.optimizer.trials
    cluster = None
    own = LocalPool(workers or default_workers()) if executor == "local" and pool is None else None
    if executor == "dask" and scheduler is None:  # one cluster for every trial's campaigns
        from distributed import LocalCluster

        cluster = LocalCluster(n_workers=workers or 2, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        scheduler = cluster.scheduler_address
    try:
        objective = Objective(spec, out, executor=executor, workers=workers, scheduler=scheduler,
                              progress=progress, pool=pool or own)
        remaining = target - len(finished(study))
        if remaining > 0:
            study.optimize(objective, n_trials=remaining)
    finally:
        if cluster is not None:
            cluster.close()
        if own is not None:
            own.close()
    return study


def best_trial(spec: TuneSpec, study: optuna.Study) -> optuna.trial.FrozenTrial | None:
    """The feasible completed trial with the lowest objective (``None`` if no trial is feasible)."""
    done = [t for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
            if t.value is not None and t.value < INFEASIBLE]
    return min(done, key=lambda t: (t.value, t.number)) if done else None
