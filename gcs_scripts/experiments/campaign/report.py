"""``sitl campaign report DIR``: report.md + PNG figures from a campaign's results.

Per controller: how many runs were ok / diverged / failed, the distribution of each metric (box plots), the
share of runs meeting each of the case's targets (``gcs_scripts.experiments.report.TARGETS``), a heat map of the
headline
metric over two dimensions (default: the first two), a ranking of which dimension moves which metric most
(Spearman rank correlation over the ok runs, ``scipy.stats.spearmanr``) and the worst runs with their ids and
the command that replays each.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from gcs_scripts.experiments.campaign.results import FIRST, LAST, CampaignDir
from gcs_scripts.experiments.campaign.spec import Dimension, Spec, spec_from_record
from gcs_scripts.experiments.report import TARGETS
from sitl_common.config import ConfigError

# The metric the heat maps and the worst-runs list rank by (larger is worse), per case.
HEADLINE = {"step": "path_deviation_m", "helix": "rms_error_5_10s_m", "yaw_gust": "peak_deviation_deg",
            "z_gust": "peak_deviation_m", "helix_z_gust": "peak_z_deviation_m", "rotor_loe": "peak_deviation_m",
            "rotor_loe_helix": "peak_deviation_m"}
WORST_N = 10
HEATMAP_BINS = 6


def targets_for(spec: Spec, controller: str) -> list[tuple[str, str, Callable[[float], bool]]]:
    """The case's targets that apply to ``controller``: (metric, text, check). A controller other than the
    paper's two is held to PD+ESO's targets if its observer is on, else to PD's."""
    if controller in ("pd", "pd_eso"):
        which = controller
    else:
        enabled = spec.base("fc", controller)["observer"]["enabled"]
        which = "pd_eso" if enabled else "pd"
    out = []
    for t in TARGETS:
        target = getattr(t, which)
        if t.case == spec.case and target is not None:
            out.append((t.metric, target[0], target[1]))
    return out


def _column(table: Any, name: str) -> np.ndarray:
    return np.asarray(table.column(name).to_pylist(), dtype=object)


def _numeric(dim: Dimension, values: np.ndarray) -> np.ndarray:
    """A dimension's values as numbers: the value itself, or the option's position in the spec (categorical)."""
    if dim.numeric:
        return values.astype(float)
    options = [json.dumps(v) for v in dim.values]
    return np.array([options.index(v) if v in options else np.nan for v in values], dtype=float)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "-"
        if math.isinf(v):
            return "inf"
        return f"{v:.4g}"
    return str(v)


def write_report(campaign_dir: Path, out_dir: Path | None = None, *, heatmap: tuple[str, ...] | None = None,
                 metric: str | None = None) -> Path:
    """Write ``report.md`` and the figures for the campaign in ``campaign_dir``; return the report's path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.stats import spearmanr

    store = CampaignDir(campaign_dir)
    spec = spec_from_record(store.record(), check_runs=False)
    table = store.table()
    out_dir = out_dir or campaign_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    dims = {d.key: d for d in spec.dimensions}
    metrics = [n for n in table.column_names if n not in FIRST and n not in LAST and n not in dims]
    headline = metric or HEADLINE.get(spec.case, metrics[0] if metrics else "")
    if metric is not None and metric not in metrics:
        raise ConfigError(f"--metric {metric!r}: not a metric of this campaign ({', '.join(metrics)})")
    status = _column(table, "status")
    controller = _column(table, "controller")
    values = {m: np.array([np.nan if v is None else v for v in _column(table, m)], dtype=float) for m in metrics}
    dim_values = {k: _numeric(d, _column(table, k)) for k, d in dims.items()}
    run_ids = _column(table, "run_id")
    figures: list[str] = []
    lines = [f"# Campaign `{spec.name}`: case `{spec.case}`", "",
             f"{len(table)} of {spec.total} runs in the table; controllers "
             f"{', '.join(f'`{c}` ({spec.book.controllers[c].label})' for c in spec.controllers)}; "
             f"{spec.samples} random samples x {spec.n_grid} grid point(s) each; root seed {spec.seed}. "
             f"Dimensions:", ""]
    for d in spec.dimensions:
        detail = (f"{len(d.values)} values" if d.kind in ("grid", "choice")
                  else f"[{d.a:g}, {d.b:g}]" if d.kind != "normal"
                  else f"mean {d.a:g}, sd {d.b:g}" + (f", in [{d.low}, {d.high}]" if d.low is not None else ""))
        lines.append(f"- `{d.key}`: {d.kind} {detail}")
    if spec.fixed:
        lines += ["", "Fixed for every run: " + ", ".join(f"`{k}` = {v}" for k, v in spec.fixed.items())]

    # Outcome and targets per controller.
    lines += ["", "## Outcomes and targets", "",
              "| controller | runs | ok | diverged | failed | " + " | ".join(
                  f"{m} {txt}" for m, txt, _ in targets_for(spec, spec.controllers[0])) + " |"]
    headlines = []
    share_rows = []
    for c in spec.controllers:
        mine = controller == c
        n = int(mine.sum())
        counts = [int((mine & (status == s)).sum()) for s in ("ok", "diverged", "failed")]
        cells = []
        met_all = status[mine] == "ok"  # a diverged or failed run meets nothing, even without targets
        for m, txt, check in targets_for(spec, c):
            col = values.get(m, np.full(len(table), np.nan))[mine]
            ok = status[mine] == "ok"
            met = np.array([bool(o and not math.isnan(v) and check(v)) for v, o in zip(col, ok)])
            met_all &= met
            cells.append(f"{txt}: {100.0 * met.mean():.0f} %" if n else "-")
        share_rows.append((c, n, counts, cells))
        if n:
            hv = values.get(headline, np.full(len(table), np.nan))[mine & (status == "ok")]
            hv = hv[np.isfinite(hv)]
            stats = (f"{headline} median {_fmt(float(np.median(hv)))}, 95th percentile "
                     f"{_fmt(float(np.percentile(hv, 95)))}") if hv.size else f"no finite {headline}"
            headlines.append(f"- **{spec.book.controllers[c].label}**: meets every target in "
                             f"{100.0 * met_all.mean():.0f} % of {n} runs ({counts[1]} diverged, {counts[2]} "
                             f"failed); {stats}.")
    if len({len(targets_for(spec, c)) for c in spec.controllers}) > 1 or any(
            [t[1] for t in targets_for(spec, c)] != [t[1] for t in targets_for(spec, spec.controllers[0])]
            for c in spec.controllers):
        lines[-1] = "| controller | runs | ok | diverged | failed | share meeting each target |"
        lines.append("|---|---|---|---|---|---|")
        for c, n, counts, cells in share_rows:
            lines.append(f"| {c} | {n} | {counts[0]} | {counts[1]} | {counts[2]} | "
                         f"{'; '.join(cells) or '-'} |")
    else:
        lines.append("|---|---|---|---|---|" + "---|" * len(targets_for(spec, spec.controllers[0])))
        for c, n, counts, cells in share_rows:
            lines.append(f"| {c} | {n} | {counts[0]} | {counts[1]} | {counts[2]} | "
                         + " | ".join(x.split(": ")[-1] for x in cells) + " |")
    common = next(((t.metric, t.pd_eso) for t in TARGETS if t.case == spec.case and t.metric == headline
                   and t.pd_eso is not None), None)
    if common is not None:
        shares = []
        for c in spec.controllers:
            mine = controller == c
            v = values.get(headline, np.full(len(table), np.nan))[mine]
            ok = status[mine] == "ok"
            met = [bool(o and not math.isnan(x) and common[1][1](x)) for x, o in zip(v, ok)]
            shares.append(f"{spec.book.controllers[c].label} {100.0 * np.mean(met):.0f} %" if met else f"{c} -")
        headlines.append(f"- Every controller against PD+ESO's target `{headline} {common[1][0]}`: "
                         + ", ".join(shares) + ".")
    lines[lines.index("## Outcomes and targets") + 1:lines.index("## Outcomes and targets") + 1] = [
        "", "Headline:", "", *headlines, "",
        "Targets are the paper's (`gcs_scripts/experiments/report.py`); PD's `>=` targets restate the paper's claim "
        "that PD "
        "alone is pushed off by the disturbance, so meeting them means being disturbed. Diverged and failed runs "
        "count as missing every target."]

    # Distributions.
    if metrics:
        cols = min(3, len(metrics))
        rows_n = math.ceil(len(metrics) / cols)
        fig, axes = plt.subplots(rows_n, cols, figsize=(4.2 * cols, 3.4 * rows_n), squeeze=False)
        for ax, m in zip(axes.flat, metrics):
            data = []
            for c in spec.controllers:
                v = values[m][(controller == c) & (status == "ok")]
                data.append(v[np.isfinite(v)])
            ax.boxplot(data, tick_labels=[spec.book.controllers[c].label for c in spec.controllers])
            ax.set_title(m, fontsize=9)
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[len(metrics):]:
            ax.axis("off")
        fig.suptitle(f"{spec.name}: metric distributions per controller (ok runs)")
        fig.tight_layout()
        fig.savefig(out_dir / "distributions.png", dpi=100)
        plt.close(fig)
        figures.append("distributions.png")
        lines += ["", "## Distributions", "", "![metric distributions](distributions.png)", "",
                  "| controller | metric | min | median | 95th pct | max |", "|---|---|---|---|---|---|"]
        for c in spec.controllers:
            for m in metrics:
                v = values[m][(controller == c) & (status == "ok")]
                v = v[np.isfinite(v)]
                if v.size:
                    lines.append(f"| {c} | {m} | {_fmt(float(v.min()))} | {_fmt(float(np.median(v)))} | "
                                 f"{_fmt(float(np.percentile(v, 95)))} | {_fmt(float(v.max()))} |")

    # Heat map over two dimensions.
    keys = list(heatmap) if heatmap else [d.key for d in spec.dimensions][:2]
    if heatmap and len(keys) != 2:
        raise ConfigError(f"--heatmap {','.join(keys)}: two dimension keys, comma-separated")
    for k in keys:
        if k not in dims:
            raise ConfigError(f"--heatmap {k!r}: not a dimension of this campaign ({', '.join(dims)})")
    if len(keys) == 2 and headline in values:
        fig, axes = plt.subplots(1, len(spec.controllers), figsize=(5.0 * len(spec.controllers), 4.2),
                                 squeeze=False)
        edges = [_edges(dims[k], dim_values[k]) for k in keys]
        for ax, c in zip(axes[0], spec.controllers):
            sel = (controller == c) & (status == "ok") & np.isfinite(values[headline])
            grid = np.full((len(edges[1]) - 1, len(edges[0]) - 1), np.nan)
            ix = np.clip(np.searchsorted(edges[0], dim_values[keys[0]][sel], side="right") - 1, 0, grid.shape[1] - 1)
            iy = np.clip(np.searchsorted(edges[1], dim_values[keys[1]][sel], side="right") - 1, 0, grid.shape[0] - 1)
            v = values[headline][sel]
            for j in range(grid.shape[0]):
                for i in range(grid.shape[1]):
                    cell = v[(ix == i) & (iy == j)]
                    if cell.size:
                        grid[j, i] = cell.mean()
            mesh = ax.pcolormesh(edges[0], edges[1], grid, cmap="viridis")  # each controller its own scale
            if grid.size <= 64:
                for j in range(grid.shape[0]):
                    for i in range(grid.shape[1]):
                        if np.isfinite(grid[j, i]):
                            ax.text((edges[0][i] + edges[0][i + 1]) / 2, (edges[1][j] + edges[1][j + 1]) / 2,
                                    f"{grid[j, i]:.3g}", ha="center", va="center", fontsize=6, color="w")
            ax.set_xlabel(keys[0])
            ax.set_ylabel(keys[1])
            for k, set_ticks in ((keys[0], ax.set_xticks), (keys[1], ax.set_yticks)):
                if not dims[k].numeric:  # categorical: one cell per option, labelled with the option
                    set_ticks(range(len(dims[k].values)), [_short(v) for v in dims[k].values], fontsize=6,
                              rotation=20 if set_ticks == ax.set_xticks else 0)
            ax.set_title(f"{spec.book.controllers[c].label}: mean {headline}", fontsize=9)
            fig.colorbar(mesh, ax=ax)
        fig.tight_layout()
        fig.savefig(out_dir / "heatmap.png", dpi=100)
        plt.close(fig)
        figures.append("heatmap.png")
        lines += ["", f"## Heat map: mean `{headline}` over `{keys[0]}` x `{keys[1]}`", "",
                  "Each controller on its own colour scale; cells give the mean over the ok runs in them.", "",
                  "![heat map](heatmap.png)"]

    # Sensitivity: Spearman rank correlation of each dimension with each metric.
    if dims and metrics:
        lines += ["", "## What moves what (Spearman rank correlation over the ok runs)", "",
                  "Per controller and metric, the dimensions ordered by |rho| (p-value in brackets; "
                  "- where a dimension or metric does not vary).", "",
                  "| controller | metric | dimensions, strongest first |", "|---|---|---|"]
        rho_maps = {}
        for c in spec.controllers:
            rho = np.full((len(dims), len(metrics)), np.nan)
            for j, m in enumerate(metrics):
                ranked = []
                for i, k in enumerate(dims):
                    sel = (controller == c) & (status == "ok") & np.isfinite(values[m]) & np.isfinite(dim_values[k])
                    x, y = dim_values[k][sel], values[m][sel]
                    if x.size >= 3 and np.ptp(x) > 0 and np.ptp(y) > 0:
                        r = spearmanr(x, y)
                        rho[i, j] = float(r.statistic)
                        ranked.append((abs(rho[i, j]), k, rho[i, j], float(r.pvalue)))
                ranked.sort(reverse=True)
                text = ", ".join(f"`{k}` {r:+.2f} ({p:.2g})" for _, k, r, p in ranked) or "-"
                lines.append(f"| {c} | {m} | {text} |")
            rho_maps[c] = rho
        fig, axes = plt.subplots(1, len(spec.controllers),
                                 figsize=(1.2 + 1.1 * len(metrics) * len(spec.controllers), 1.5 + 0.5 * len(dims)),
                                 squeeze=False)
        for ax, c in zip(axes[0], spec.controllers):
            mesh = ax.imshow(rho_maps[c], vmin=-1, vmax=1, cmap="coolwarm", aspect="auto")
            ax.set_xticks(range(len(metrics)), metrics, rotation=45, ha="right", fontsize=7)
            ax.set_yticks(range(len(dims)), list(dims), fontsize=7)
            ax.set_title(f"{spec.book.controllers[c].label}: Spearman rho", fontsize=9)
        fig.colorbar(mesh, ax=list(axes[0]))
        fig.savefig(out_dir / "sensitivity.png", dpi=100, bbox_inches="tight")
        plt.close(fig)
        figures.append("sensitivity.png")
        lines += ["", "![sensitivity](sensitivity.png)"]

    # Worst runs.
    lines += ["", f"## Worst runs (diverged and failed first, then by `{headline}`, largest first)", ""]
    order = sorted(range(len(table)), key=lambda i: (
        {"failed": 0, "diverged": 1}.get(status[i], 2),
        -(values[headline][i] if headline in values and np.isfinite(values[headline][i]) else -np.inf)))
    header = "| run id | controller | status | " + headline + " | " + " | ".join(dims) + " | replay |"
    lines += [header, "|" + "---|" * (5 + len(dims))]
    err = _column(table, "error")
    for i in order[:WORST_N]:
        dv = " | ".join(_fmt(v) for v in (table.column(k)[i].as_py() for k in dims))
        status_text = status[i] + (f" ({err[i][:60]})" if err[i] else "")
        hv = _fmt(float(values[headline][i])) if headline in values else "-"
        lines.append(f"| `{run_ids[i]}` | {controller[i]} | {status_text} | {hv} | {dv} | "
                     f"`sitl campaign replay {campaign_dir} {run_ids[i]} --out {campaign_dir}/replay/{run_ids[i]}` |")
    lines.append("")
    path = out_dir / "report.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def _edges(dim: Dimension, v: np.ndarray) -> np.ndarray:
    """Cell edges of a heat-map axis: one cell per option of a grid/choice, equal-width bins otherwise."""
    if dim.kind in ("grid", "choice"):
        if dim.numeric:
            levels = np.unique(np.asarray(dim.values, dtype=float))
            mids = (levels[1:] + levels[:-1]) / 2 if levels.size > 1 else np.array([])
            span = (levels[-1] - levels[0]) or 1.0
            pad = span / max(1, 2 * (levels.size - 1)) if levels.size > 1 else 0.5
            return np.concatenate([[levels[0] - pad], mids, [levels[-1] + pad]])
        return np.arange(len(dim.values) + 1) - 0.5
    finite = v[np.isfinite(v)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    if hi <= lo:
        hi = lo + 1.0
    return np.linspace(lo, hi, HEATMAP_BINS + 1)


def _short(value: Any, width: int = 22) -> str:
    text = json.dumps(value).replace(" ", "")
    return text if len(text) <= width else text[: width - 3] + "..."
