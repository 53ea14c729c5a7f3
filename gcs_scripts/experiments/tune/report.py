"""A tune's output: ``DIR/tuned.yaml`` (the best feasible candidate: a complete fc configuration, a named
controller for the case book, ``sitl paper --controller``, campaigns and ``sitl-fc --config``), the hold-out
flights (worlds from ``holdout.seed``, never used in tuning: the result, the start and the compared controllers
on the same worlds) and ``DIR/report.md`` with ``convergence.png``, the params' importances and the margins."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import optuna

from fc.config import load_config as load_fc_config
from gcs_scripts.experiments.campaign.executors import LocalPool
from gcs_scripts.experiments.flown import config_yaml, digest
from gcs_scripts.experiments.tune.spec import TuneSpec
from gcs_scripts.experiments.tune.study import INFEASIBLE, Flown, Margins, best_trial, fly, margins_of

TUNED = "tuned"
STATS = ("median", "p90", "max")


def stats(values: list[float]) -> dict[str, float]:
    if not values:
        return dict.fromkeys(STATS, math.inf)
    a = np.asarray(values, dtype=float)
    return {"median": float(np.median(a)), "p90": float(np.quantile(a, 0.9)), "max": float(a.max())}


def holdout(spec: TuneSpec, tuned: dict[str, Any], out_dir: Path, *, executor: str, workers: int | None,
            scheduler: str | None, pool: LocalPool | None = None) -> dict[str, Any]:
    """The hold-out (``DIR/holdout/<tuned digest>/<case>``): per case, controller and objective metric, median /
    p90 / max and the diverged count."""
    h = spec.data.holdout
    controllers = {TUNED: tuned, **{c: {} for c in dict.fromkeys((spec.data.start, *h.compare)) if c != TUNED}}
    key = digest(load_fc_config(overrides=tuned))  # a resumed tune's new best flies its own hold-out
    flown = fly(spec, controllers, out_dir / "holdout" / key, samples=h.samples, seed=h.seed, executor=executor,
                workers=workers, scheduler=scheduler, pool=pool)
    out: dict[str, Any] = {}
    for case, rows in flown.rows.items():
        metrics = sorted({t.metric for t in spec.data.objective if t.case == case})
        for ctrl in controllers:
            mine = Flown({case: [r for r in rows if r["controller"] == ctrl]})
            out.setdefault(case, {})[ctrl] = {"diverged": mine.diverged, "runs": len(mine.rows[case]),
                                              **{m: stats(mine.metric(case, m)) for m in metrics}}
    return out


def checks(spec: TuneSpec, result: dict[str, Any], margins: Margins) -> list[tuple[str, bool]]:
    """The hold-out targets of the spec, the worst-run comparison and the margins, each with its verdict."""
    d = spec.data
    out = []
    for t in d.targets:
        v = result[t.case][TUNED][t.metric][t.stat]
        out.append((f"{t.case} {t.metric} {t.stat} = {v:.4g} <= {t.max:g}", v <= t.max))
    if d.worst_no_worse_than:
        for case, metric in dict.fromkeys((t.case, t.metric) for t in d.objective):
            mine = result[case][TUNED][metric]["max"]
            theirs = result[case][d.worst_no_worse_than][metric]["max"]
            out.append((f"{case} {metric} worst run {mine:.4g} <= {d.worst_no_worse_than}'s {theirs:.4g}",
                        mine <= theirs))
    for case in result:
        n = result[case][TUNED]["diverged"]
        out.append((f"{case}: {n} diverged run(s) <= {d.constraints.max_diverged}", n <= d.constraints.max_diverged))
    c = d.constraints
    short = margins.violations(phase_deg=c.phase_margin_deg, gain_db=c.gain_margin_db)
    out.append((f"every loop PM >= {c.phase_margin_deg:g} deg and GM >= {c.gain_margin_db:g} dB"
                + (f" (short: {'; '.join(short)})" if short else ""), not short))
    return out


def convergence_plot(study: optuna.Study, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE and t.value is not None]
    feasible = [(t.number, t.value) for t in done if t.value < INFEASIBLE]
    pruned = [t.number for t in study.trials if t.state == optuna.trial.TrialState.PRUNED]
    fig, ax = plt.subplots(figsize=(8, 4))
    if feasible:
        n, v = zip(*feasible)
        ax.plot(n, v, "o", ms=3, alpha=0.6, label="trial (feasible)")
        ax.step(n, np.minimum.accumulate(v), where="post", lw=1.5, label="best so far")
    for i, k in enumerate(pruned):
        ax.axvline(k, color="0.85", lw=0.6, zorder=0, label="pruned (margins)" if i == 0 else None)
    ax.set_xlabel("trial")
    ax.set_ylabel("objective")
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def importances(study: optuna.Study) -> dict[str, float] | str:
    """Each param's importance (PED-ANOVA over the completed trials), or why there is none."""
    try:
        return optuna.importance.get_param_importances(
            study, evaluator=optuna.importance.PedAnovaImportanceEvaluator())
    except (RuntimeError, ValueError) as exc:
        return f"not computed: {exc}"


def _margin_table(margins: dict[str, Margins]) -> list[str]:
    names = list(margins)
    lines = ["| channel | " + " | ".join(f"{n} PM deg / GM dB" for n in names) + " |",
             "|---|" + "---|" * len(names)]
    for i, (ch, *_rest) in enumerate(next(iter(margins.values())).channels):
        cells = []
        for m in margins.values():
            _, stable, pm, gm = m.channels[i]
            cells.append(f"{pm:.1f} / {gm:.1f}" if stable else "**unstable**")
        lines.append(f"| {ch} | " + " | ".join(cells) + " |")
    return lines


def write_outputs(spec: TuneSpec, study: optuna.Study, out_dir: Path, *, executor: str = "local",
                  workers: int | None = None, scheduler: str | None = None, wall_s: float | None = None,
                  pool: LocalPool | None = None) -> dict[str, Any]:
    """tuned.yaml, the hold-out and report.md (with convergence.png) of a finished study."""
    d = spec.data
    best = best_trial(spec, study)
    lines = [f"# sitl tune: {d.name}", "", d.description, "",
             f"Start: `{d.start}`; cases {', '.join(d.cases)}; {d.samples} worlds per case and trial (seed "
             f"{d.seed}: the same worlds for every trial); sampler {d.optimizer.sampler}; "
             f"{len(study.trials)} trials ({sum(t.state == optuna.trial.TrialState.PRUNED for t in study.trials)}"
             " pruned before flying: margins)" + (f"; {wall_s:.0f} s wall" if wall_s is not None else "") + ".", ""]
    if best is None:
        lines += ["**No feasible trial**: every candidate was pruned or had diverged runs; no tuned.yaml.", ""]
        (out_dir / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
        return {"best": None}
    tuned = spec.candidate(best.params)
    header = (f"sitl tune {d.name} (spec digest {spec.digest}): trial {best.number}, objective {best.value:.6g}\n"
              f"a complete fc configuration: sitl-fc --config, sitl paper --controller, a campaign's controllers")
    load_fc_config(overrides=tuned)  # it is one (validated)
    (out_dir / f"{TUNED}.yaml").write_text(config_yaml(load_fc_config(overrides=tuned), header=header),
                                           encoding="utf-8")
    convergence_plot(study, out_dir / "convergence.png")
    margins = {TUNED: margins_of(spec, tuned), d.start: margins_of(spec, spec.start_mapping)}
    result = holdout(spec, tuned, out_dir, executor=executor, workers=workers, scheduler=scheduler, pool=pool)
    verdicts = checks(spec, result, margins[TUNED])
    lines += [f"Best feasible trial: **{best.number}**, objective {best.value:.4g} "
              f"({', '.join(f'{k} {v:.4g}' for k, v in best.user_attrs.get('terms', {}).items())}).", "",
              "| param | start | tuned | bounds |", "|---|---|---|---|"]
    start = spec.start_values()
    for name, p in d.params.items():
        lines.append(f"| {name} (`{', '.join(p.keys)}`) | {start[name]:.4g} | {best.params[name]:.4g} | "
                     f"[{p.low:g}, {p.high:g}]{' log' if p.log else ''} |")
    lines += ["", "![convergence](convergence.png)", "", "## Importance (PED-ANOVA)", ""]
    imp = importances(study)
    lines += [imp] if isinstance(imp, str) else [f"- {k}: {v:.3f}" for k, v in imp.items()]
    lines += ["", f"## Margins at the nominal world (`{d.world if isinstance(d.world, str) else 'spec mapping'}`)",
              "", *_margin_table(margins), "",
              f"## Hold-out: {d.holdout.samples} worlds per case from seed {d.holdout.seed} (never used in tuning)",
              "", "| case | metric | controller | median | p90 | max | diverged |", "|---|---|---|---|---|---|---|"]
    for case, by_ctrl in result.items():
        for ctrl, row in by_ctrl.items():
            for metric in (k for k in row if k not in ("diverged", "runs")):
                s = row[metric]
                lines.append(f"| {case} | {metric} | {ctrl} | {s['median']:.4g} | {s['p90']:.4g} | {s['max']:.4g} "
                             f"| {row['diverged']} of {row['runs']} |")
    lines += ["", "## Checks", ""] + [f"- {'✅' if ok else '❌'} {text}" for text, ok in verdicts]
    (out_dir / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return {"best": best.number, "value": best.value, "holdout": result, "checks": verdicts}
