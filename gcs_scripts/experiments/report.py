"""Metrics -> report: the targets of the flight-core issue beside the paper's claims, and the figures.

``markdown(metrics)`` and ``write_figures(out_dir, traces)`` write ``report.md`` and PNG figures in the spirit of
the paper's Figures 6-14. ``metrics`` is the ``metrics.json`` document; ``traces`` maps (case, controller) to a
``Trace`` (figures are skipped for cases without one). The controllers are whichever were flown
(``metrics["controllers"]``, labels from ``metrics["labels"]``, i.e. the case book): in the ideal world the
paper's targets (``TARGETS``, ``RATIOS``) apply; in any other world the realistic-world targets
(``WORLD_TARGETS``, ``WORLD_RATIOS``, ``WORLD_NO_WORSE``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gcs_scripts.experiments.cases import PAPER_CONTROLLERS
from gcs_scripts.experiments.trace import Trace

CONTROLLERS = PAPER_CONTROLLERS  # what the ideal world flies (and the default when metrics do not say)
LABELS = {"pd": "PD", "pd_lag": "PD lag-tuned", "pd_eso": "PD+ESO", "pd_eso_robust": "PD+ESO robust"}
NO_OBSERVER = ("pd", "pd_lag")  # the controllers without an ESO (no estimate to draw)


def controllers_of(metrics: dict[str, Any]) -> tuple[str, ...]:
    """The controllers a metrics document holds, in the order flown."""
    listed = metrics.get("controllers")
    if listed:
        return tuple(listed)
    seen: list[str] = []
    for by_ctrl in metrics["cases"].values():
        seen += [c for c in by_ctrl if c not in seen]
    return tuple(seen) or CONTROLLERS


def label_of(metrics: dict[str, Any], controller: str) -> str:
    return metrics.get("labels", {}).get(controller) or LABELS.get(controller, controller)


@dataclass(frozen=True)
class Target:
    """One row of the acceptance table. ``check`` maps the value to pass/fail; None means "no target"."""

    case: str
    metric: str
    paper: str
    pd: tuple[str, Callable[[float], bool]] | None
    pd_eso: tuple[str, Callable[[float], bool]] | None


def _le(limit: float) -> tuple[str, Callable[[float], bool]]:
    return (f"<= {limit:g}", lambda v: v <= limit)


def _ge(limit: float) -> tuple[str, Callable[[float], bool]]:
    return (f">= {limit:g}", lambda v: v >= limit)


def _within(center: float, tol: float) -> tuple[str, Callable[[float], bool]]:
    return (f"{center:g} +- {tol:g}", lambda v: abs(v - center) <= tol)


TARGETS: tuple[Target, ...] = (
    Target("step", "settle_5pct_s", "tracks within 3 s", _le(3.0), _le(3.0)),
    Target("step", "settle_2pct_s", "-", None, None),
    Target("step", "overshoot_pct", "no overshoot", _le(0.5), _le(0.5)),
    Target("step", "steady_error_m", "-", None, _le(0.005)),
    Target("step", "path_deviation_m", "similar to the straight line", _le(0.10), _le(0.10)),
    Target("helix", "error_at_1s_m", "tracks within 1 s", _le(0.20), _le(0.20)),
    Target("helix", "last_error_above_5cm_s", "-", None, None),
    Target("helix", "rms_error_5_10s_m", "high tracking precision", _le(0.025), _le(0.020)),
    Target("helix", "steady_tilt_deg", "(geometry: atan(9/9.8) = 42.6)", _within(42.6, 1.5), _within(42.6, 1.5)),
    Target("helix", "steady_thrust_mps2", "-", None, None),
    Target("yaw_gust", "peak_yaw_deg", "PD: peak over 80 deg", _ge(80.0), None),
    Target("yaw_gust", "peak_deviation_deg", "PD+ESO: smaller changes", None, _le(2.0)),
    Target("yaw_gust", "eso_max_error_ratio", "estimation error is small", None, _le(0.10)),
    Target("z_gust", "peak_z_m", "PD: peak over 10.5 m", _ge(10.5), None),
    Target("z_gust", "peak_deviation_m", "PD+ESO: smaller changes", None, _le(0.03)),
    Target("z_gust", "eso_90pct_s", "small delay", None, _le(0.15)),
    Target("z_gust", "eso_error_at_6s", "zero estimation error in steady state", None, None),
    Target("helix_z_gust", "peak_z_deviation_m", "PD alone: bigger tracking error", None, _le(0.01)),
    Target("helix_z_gust", "rms_error_5_9s_m", "PD+ESO tracks well", None, None),
    # issue 22: a rotor fault; "holding" is within 0.5 m all along (a diverged run holds nothing)
    Target("rotor_loe", "peak_deviation_m", "(issue 22: holds the hover within 0.5 m)", _le(0.5), _le(0.5)),
    Target("rotor_loe_helix", "peak_deviation_m", "(issue 22: holds the helix within 0.5 m)", _le(0.5), _le(0.5)),
    *(Target(case, "late_error_max_m", "-", None, None) for case in
      ("step", "helix", "yaw_gust", "z_gust", "helix_z_gust")),
)

# PD+ESO must cut the disturbance-caused peak by at least this factor against PD.
RATIOS = (
    ("yaw_gust", "peak_deviation_deg", 10.0),
    ("z_gust", "peak_deviation_m", 10.0),
    ("helix_z_gust", "peak_z_deviation_m", 5.0),
)


# Targets in any world other than the paper's ideal one (issue 8), for PD tuned for lag and delay and PD+ESO
# robust: (case, metric, controller, spec).
_HELIX_RMS = _le(0.10)
WORLD_TARGETS: tuple[tuple[str, str, str, tuple[str, Callable[[float], bool]]], ...] = tuple(
    (case, metric, ctrl, _HELIX_RMS)
    for case, metric in (("helix", "rms_error_5_10s_m"),)
    for ctrl in ("pd_lag", "pd_eso_robust")
)
# ... nothing diverges for these controllers: every metric finite and the tracking error over the flight's second
# half (late_error_max_m, gcs_scripts.experiments.paper.bounded) under this bound ...
WORLD_FINITE = ("pd_lag", "pd_eso_robust")
LATE_ERROR_MAX_M = 1.0
# ... the robust observer cuts the disturbance-caused peak against PD ...
WORLD_RATIOS = (
    ("yaw_gust", "peak_deviation_deg", "pd_lag", "pd_eso_robust", 5.0),
    ("z_gust", "peak_deviation_m", "pd_lag", "pd_eso_robust", 5.0),
)
# ... and tracks the helix no worse than PD.
WORLD_NO_WORSE = (("helix", "rms_error_5_10s_m", "pd_eso_robust", "pd_lag"),)

# In SITL mode the flight-core targets hold too, except this one, which is relaxed to the PD target.
SITL_OVERRIDES = {("helix", "rms_error_5_10s_m", "pd_eso"): _le(0.025)}


def agreement_tolerance(metric: str, reference: float) -> float:
    """How far a SITL metric may sit from its in-process value: 10 % or a floor in the metric's unit
    (5 mm for lengths; 10 ms, 0.1 deg, 0.1 %, 0.05 m/s^2, 0.01 otherwise), whichever is larger."""
    floors = (("_m", 0.005), ("_s", 0.01), ("_deg", 0.1), ("_pct", 0.1), ("_mps2", 0.05))
    floor = next((f for suffix, f in floors if metric.endswith(suffix)), 0.01)
    return max(0.1 * abs(reference), floor)


def evaluate(metrics: dict[str, Any]) -> list[dict[str, Any]]:
    """Every target and ratio as rows: case, metric, controller, target text, value, passed. In SITL mode
    also one row per metric comparing it with the in-process reference."""
    paper_world = metrics.get("world", "ideal") == "ideal"
    rows = _evaluate_paper(metrics) if paper_world else _evaluate_world(metrics)
    reference = metrics.get("in_process_reference")
    if reference:
        for case, by_ctrl in metrics["cases"].items():
            for ctrl, values in by_ctrl.items():
                late = reference[case][ctrl].get("late_error_max_m", 0.0)
                if not late <= LATE_ERROR_MAX_M:
                    continue  # a diverged flight is chaotic: two runs of it need not agree (reported, not held)
                for metric, value in values.items():
                    ref = reference[case][ctrl][metric]
                    tol = agreement_tolerance(metric, ref)
                    both_inf = not math.isfinite(ref) and not math.isfinite(value)
                    rows.append({"case": case, "metric": metric, "controller": f"agree_{ctrl}",
                                 "target": f"{_fmt(ref)} +- {_fmt(tol)}", "value": value,
                                 "passed": bool(abs(value - ref) <= tol) or both_inf})
    return rows


def _evaluate_paper(metrics: dict[str, Any]) -> list[dict[str, Any]]:
    rows = []
    cases = metrics["cases"]
    sitl = metrics.get("mode") == "sitl"
    for t in TARGETS:
        for ctrl in CONTROLLERS:
            spec = getattr(t, ctrl)
            if sitl:
                spec = SITL_OVERRIDES.get((t.case, t.metric, ctrl), spec)
            if spec is None or t.case not in cases or ctrl not in cases[t.case]:
                continue
            value = cases[t.case][ctrl][t.metric]
            rows.append({"case": t.case, "metric": t.metric, "controller": ctrl, "target": spec[0],
                         "value": value, "passed": bool(spec[1](value))})
    for case, metric, factor in RATIOS:
        if case not in cases or not {"pd", "pd_eso"} <= set(cases[case]):
            continue
        pd, eso = cases[case]["pd"][metric], cases[case]["pd_eso"][metric]
        ratio = pd / eso if eso > 0 else math.inf
        rows.append({"case": case, "metric": f"{metric} PD / PD+ESO", "controller": "ratio",
                     "target": f">= {factor:g}", "value": ratio, "passed": ratio >= factor})
    return rows


def _evaluate_world(metrics: dict[str, Any]) -> list[dict[str, Any]]:
    rows = []
    cases = metrics["cases"]
    for case, metric, ctrl, spec in WORLD_TARGETS:
        if case in cases and ctrl in cases[case]:
            value = cases[case][ctrl][metric]
            rows.append({"case": case, "metric": metric, "controller": ctrl, "target": spec[0], "value": value,
                         "passed": bool(math.isfinite(value) and spec[1](value))})
    for case, by_ctrl in cases.items():
        for ctrl in WORLD_FINITE:
            if ctrl in by_ctrl:
                values = by_ctrl[ctrl]
                bad = [m for m, v in values.items() if not math.isfinite(v)]
                late = values.get("late_error_max_m", 0.0)
                if math.isfinite(late) and late > LATE_ERROR_MAX_M:
                    bad.append(f"late_error_max_m = {_fmt(late)} m")
                rows.append({"case": case, "metric": "nothing diverges", "controller": ctrl,
                             "target": f"finite, late error <= {LATE_ERROR_MAX_M:g} m", "value": float(len(bad)),
                             "passed": not bad, "detail": ", ".join(bad)})
    for case, metric, num, den, factor in WORLD_RATIOS:
        if case in cases and {num, den} <= set(cases[case]):
            a, b = cases[case][num][metric], cases[case][den][metric]
            ratio = a / b if b > 0 else math.inf
            rows.append({"case": case, "metric": f"{metric} {label_of(metrics, num)} / {label_of(metrics, den)}",
                         "controller": "ratio", "target": f">= {factor:g}", "value": ratio,
                         "passed": bool(math.isfinite(a) and ratio >= factor)})
    for case, metric, ctrl, than in WORLD_NO_WORSE:
        if case in cases and {ctrl, than} <= set(cases[case]):
            a, b = cases[case][ctrl][metric], cases[case][than][metric]
            rows.append({"case": case, "metric": f"{metric} {label_of(metrics, ctrl)} <= {label_of(metrics, than)}",
                         "controller": "ratio", "target": f"<= {_fmt(b)}", "value": a,
                         "passed": bool(math.isfinite(a) and a <= b)})
    return rows


def _fmt(v: float) -> str:
    if v is None:
        return "-"
    if math.isinf(v):
        return "inf"
    return f"{v:.4g}" if abs(v) < 1000 else f"{v:.0f}"


def markdown(metrics: dict[str, Any], *, notes: list[str] | None = None) -> str:
    """The report: one table row per metric, each controller flown beside the paper and its target."""
    rows = evaluate(metrics)
    verdict = {(r["case"], r["metric"], r["controller"]): r for r in rows}
    ctrls = controllers_of(metrics)
    labels = [label_of(metrics, c) for c in ctrls]
    world = metrics.get("world", "ideal")
    title = " vs ".join(labels)
    lines = [
        f"# The paper's five cases: {title}",
        "",
        f"Mode: **{metrics['mode']}**. World: **{world}**. Metrics from the plant's true state (SI units, degrees "
        "where named).",
        "",
        "| case | metric | paper | " + " | ".join(f"target {lab} | {lab}" for lab in labels) + " |",
        "|---|---|---|" + "---|---|" * len(ctrls),
    ]
    cases = metrics["cases"]
    reference = metrics.get("in_process_reference")
    for t in TARGETS:
        if t.case not in cases:
            continue
        cells = []
        for ctrl in ctrls:
            value = cases[t.case].get(ctrl, {}).get(t.metric)
            row = verdict.get((t.case, t.metric, ctrl))
            mark = "" if row is None else (" ✅" if row["passed"] else " ❌")
            text = _fmt(value) + mark
            if reference is not None and t.case in reference and ctrl in reference[t.case]:
                text += f" (ref {_fmt(reference[t.case][ctrl][t.metric])})"
            cells.append(f"{'-' if row is None else row['target']} | {text}")
        lines.append(f"| {t.case} | {t.metric} | {t.paper} | " + " | ".join(cells) + " |")
    finite = [r for r in rows if r["metric"] == "nothing diverges"]
    if finite:
        lines += ["", f"| case | controller | nothing diverges (every metric finite, largest error over the second "
                  f"half <= {LATE_ERROR_MAX_M:g} m) |", "|---|---|---|"]
        for r in finite:
            text = "yes ✅" if r["passed"] else f"no ❌ ({r['detail']})"
            lines.append(f"| {r['case']} | {label_of(metrics, r['controller'])} | {text} |")
    ratio_rows = [r for r in rows if r["controller"] == "ratio"]
    if ratio_rows:
        lines += ["", "| case | comparison | target | value |", "|---|---|---|---|"]
        for r in ratio_rows:
            lines.append(f"| {r['case']} | {r['metric']} | {r['target']} | {_fmt(r['value'])}"
                         f"{' ✅' if r['passed'] else ' ❌'} |")
    agree = [r for r in rows if r["controller"].startswith("agree_")]
    if agree:
        lines += ["", "SITL against the in-process reference (within 10 % or the unit's floor, see "
                  "`agreement_tolerance`):", "",
                  "| case | controller | metric | in-process +- tolerance | SITL |", "|---|---|---|---|---|"]
        for r in agree:
            lines.append(f"| {r['case']} | {label_of(metrics, r['controller'][6:])} | {r['metric']} | {r['target']} | "
                         f"{_fmt(r['value'])}{' ✅' if r['passed'] else ' ❌'} |")
    failed = [r for r in rows if not r["passed"]]
    lines += ["", f"**{len(rows) - len(failed)} of {len(rows)} targets met.**", ""]
    if failed:
        lines.append("Targets not met with the documented defaults:")
        lines += [f"- {r['case']} {r['metric']} ({label_of(metrics, r['controller'])}): "
                  f"{_fmt(r['value'])}, target {r['target']}" for r in failed]
        lines.append("")
    for note in notes or []:
        lines += [note, ""]
    return "\n".join(lines)


def load_figures() -> Any:
    """matplotlib's pyplot on the Agg backend (imported on first use: ~0.4 s a process), as ``write_figures``
    draws with it; a run may call it early, while it waits for its flights."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_figures(out_dir: Path, traces: dict[tuple[str, str], Trace], *,
                  labels: dict[str, str] | None = None, only: Collection[str] | None = None) -> list[Path]:
    """PNG figures after the paper's Figures 6-14, for whichever cases have traces (``only``: of these file
    names alone)."""
    plt = load_figures()

    written: list[Path] = []
    flown: list[str] = []
    for _case, ctrl in traces:
        if ctrl not in flown:
            flown.append(ctrl)
    order = [c for c in (*CONTROLLERS, *LABELS) if c in flown] + [c for c in flown if c not in LABELS]
    CONTROLLERS_FLOWN = tuple(dict.fromkeys(order))
    labels = labels or {}

    def name_of(ctrl: str) -> str:
        return labels.get(ctrl) or LABELS.get(ctrl, ctrl)

    def limit(ax: Any, series: list[np.ndarray], reference: np.ndarray) -> None:
        """Keep the axes on the flights that stay near the reference: a diverged flight would flatten the rest."""
        span = float(np.nanmax(reference) - np.nanmin(reference)) if reference.size else 0.0
        pad = max(1.0, span)
        bound = float(np.nanmax(np.abs(reference))) + 10 * pad if reference.size else 10 * pad
        kept = [s for s in series if np.all(np.isfinite(s)) and float(np.nanmax(np.abs(s))) < bound]
        if len(kept) < len(series):
            values = np.concatenate([reference, *kept])
            lo, hi = float(np.nanmin(values)), float(np.nanmax(values))
            margin = 0.1 * max(hi - lo, 1e-3)
            ax.set_ylim(lo - margin, hi + margin)

    def save(fig: Any, name: str) -> None:
        path = out_dir / name
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    def both(case: str, fig_name: str) -> bool:
        return (only is None or fig_name in only) and all((case, c) in traces for c in CONTROLLERS_FLOWN)

    for case, fig_name, title in (("step", "fig06_step_response.png", "Step response (Fig. 6)"),
                                  ("helix", "fig08_helix_tracking.png", "Helix tracking (Fig. 8)")):
        if not both(case, fig_name):
            continue
        fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        ref = traces[(case, CONTROLLERS_FLOWN[0])]
        for i, axis in enumerate("xyz"):
            ax = axes[i]
            ax.plot(ref.t_s, ref.ref_pos[:, i], "k--", lw=1, label="reference")
            for ctrl in CONTROLLERS_FLOWN:
                tr = traces[(case, ctrl)]
                ax.plot(tr.t_s, tr.pos[:, i], lw=1.2, label=name_of(ctrl))
            limit(ax, [traces[(case, c)].pos[:, i] for c in CONTROLLERS_FLOWN], ref.ref_pos[:, i])
            ax.set_ylabel(f"{axis} [m]")
            ax.grid(alpha=0.3)
        axes[0].legend(loc="best")
        axes[0].set_title(title)
        axes[-1].set_xlabel("t [s]")
        save(fig, fig_name)
    for case, fig_name, title in (("step", "fig07_step_3d.png", "3-D path, step (Fig. 7)"),
                                  ("helix", "fig09_helix_3d.png", "3-D path, helix (Fig. 9)")):
        if not both(case, fig_name):
            continue
        fig = plt.figure(figsize=(7, 6))
        ax = fig.add_subplot(projection="3d")
        ref = traces[(case, CONTROLLERS_FLOWN[0])]
        if case == "step":
            ax.plot(*np.stack([ref.pos[0], ref.ref_pos[-1]]).T, "k--", lw=1, label="straight line")
        else:
            ax.plot(*ref.ref_pos.T, "k--", lw=1, label="reference")
        for ctrl in CONTROLLERS_FLOWN:
            tr = traces[(case, ctrl)]
            if not np.all(np.isfinite(tr.pos)) or np.nanmax(np.abs(tr.pos - tr.ref_pos)) > 20.0:
                ax.plot([], [], lw=1.2, label=f"{name_of(ctrl)} (diverged: not drawn)")
                continue
            ax.plot(*tr.pos.T, lw=1.2, label=name_of(ctrl))
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.legend()
        ax.set_title(title)
        save(fig, fig_name)
    for case, ch, unit, fig_name, title in (
        ("yaw_gust", 5, "rad/s^2", "fig10_yaw_eso_estimate.png", "ESO estimate, yaw disturbance (Fig. 10)"),
        ("z_gust", 2, "m/s^2", "fig12_z_eso_estimate.png", "ESO estimate, z disturbance (Fig. 12)"),
    ):
        observed = [c for c in CONTROLLERS_FLOWN if c not in NO_OBSERVER and (case, c) in traces]
        if not observed or (only is not None and fig_name not in only):
            continue
        tr = traces[(case, observed[0])]
        fig, ax = plt.subplots(figsize=(8, 4))
        ax.plot(tr.t_s, tr.d_inj[:, ch], "k--", lw=1, label="injected d")
        ax.plot(tr.t_s, tr.d_true[:, ch], "k", lw=0.8, alpha=0.6,
                label=f"true lumped d (incl. tanh shortfall; {name_of(observed[0])})")
        for ctrl in observed:
            ax.plot(traces[(case, ctrl)].t_s, traces[(case, ctrl)].d_hat[:, ch], lw=1.2,
                    label=f"ESO estimate z3, {name_of(ctrl)}")
        limit(ax, [traces[(case, c)].d_hat[:, ch] for c in observed], tr.d_inj[:, ch])
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"d [{unit}]")
        ax.grid(alpha=0.3)
        ax.legend()
        ax.set_title(title)
        save(fig, fig_name)
    comparisons = (
        ("yaw_gust", "fig11_yaw_response.png", "Yaw under disturbance (Fig. 11)", "yaw [deg]",
         lambda tr: np.degrees(tr.att[:, 2]), lambda tr: np.degrees(tr.ref_yaw)),
        ("z_gust", "fig13_z_response.png", "z under disturbance (Fig. 13)", "z [m]",
         lambda tr: tr.pos[:, 2], lambda tr: tr.ref_pos[:, 2]),
        ("helix_z_gust", "fig14_helix_z_gust.png", "Helix z error under disturbance (Fig. 14)",
         "z - z_ref [m]", lambda tr: tr.pos[:, 2] - tr.ref_pos[:, 2], lambda tr: 0.0 * tr.t_s),
    )
    for case, fig_name, title, ylabel, series, ref_series in comparisons:
        if not both(case, fig_name):
            continue
        fig, ax = plt.subplots(figsize=(8, 4))
        ref = traces[(case, CONTROLLERS_FLOWN[0])]
        ax.plot(ref.t_s, ref_series(ref), "k--", lw=1, label="reference")
        for ctrl in CONTROLLERS_FLOWN:
            tr = traces[(case, ctrl)]
            ax.plot(tr.t_s, series(tr), lw=1.2, label=name_of(ctrl))
        limit(ax, [series(traces[(case, c)]) for c in CONTROLLERS_FLOWN], np.asarray(ref_series(ref)))
        ax.axvspan(5.0, 7.0, color="0.9", label="disturbance")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend()
        ax.set_title(title)
        save(fig, fig_name)
    return written


#: The figures ``write_figures`` can draw, as two halves that split every case's pair (each of the 2-D and 3-D
#: figures of the step and the helix, each of the ESO estimate and the response of the gust cases).
FIGURE_HALVES = (("fig06_step_response.png", "fig08_helix_tracking.png", "fig10_yaw_eso_estimate.png",
                  "fig12_z_eso_estimate.png"),
                 ("fig07_step_3d.png", "fig09_helix_3d.png", "fig11_yaw_response.png", "fig13_z_response.png",
                  "fig14_helix_z_gust.png"))


def write_figures_split(out_dir: Path, traces: dict[tuple[str, str], Trace], *,
                        labels: dict[str, str] | None = None) -> list[Path]:
    """``write_figures``, the figures drawn in two processes at once (this one and a fork of it, after
    ``load_figures``: neither imports matplotlib again), each one half (:data:`FIGURE_HALVES`). Where this
    process runs other threads (a fork copies none of them, and perhaps a lock one holds), in this one alone."""
    import multiprocessing
    import threading

    if threading.active_count() != 1:
        return write_figures(out_dir, traces, labels=labels)
    load_figures()
    context = multiprocessing.get_context("fork")
    answer = context.SimpleQueue()
    child = context.Process(target=_write_half, args=(answer, out_dir, traces, labels, FIGURE_HALVES[1]))
    child.start()
    try:
        written = write_figures(out_dir, traces, labels=labels, only=FIGURE_HALVES[0])
    finally:
        child.join()
    if child.exitcode != 0:
        raise RuntimeError(f"drawing the figures {', '.join(FIGURE_HALVES[1])} failed (exit {child.exitcode})")
    theirs = answer.get()
    return sorted([*written, *theirs])


def _write_half(answer: Any, out_dir: Path, traces: dict[tuple[str, str], Trace], labels: dict[str, str] | None,
                names: tuple[str, ...]) -> None:
    answer.put(write_figures(out_dir, traces, labels=labels, only=names))
