"""``sitl campaign replay DIR RUN_ID --out OUT [--through sitl]``: fly one run of a campaign again, in full.

The run is rebuilt from the campaign's spec and its index (a run is a pure function of both), flown with its
trace recorded (through SITL: with the processes' logs), and its metrics are compared with the table's row:
in-process they must be equal exactly; through SITL within ``gcs_scripts.experiments.report.agreement_tolerance``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gcs_scripts.experiments.campaign.results import FIRST, LAST, CampaignDir
from gcs_scripts.experiments.campaign.runner import fly_run, metric_names
from gcs_scripts.experiments.campaign.spec import spec_from_record
from gcs_scripts.experiments.report import agreement_tolerance
from gcs_scripts.experiments.trace import Trace


@dataclass
class Replay:
    row: dict[str, Any]
    table_row: dict[str, Any]
    agrees: bool
    lines: list[str] = field(default_factory=list)
    trace: Trace | None = None


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def replay(campaign_dir: Path, run_id: str, out_dir: Path, *, through: str = "inprocess") -> Replay:
    """Fly run ``run_id`` again into ``out_dir`` (trace.npz, row.json, figures; SITL: logs/) and compare."""
    store = CampaignDir(campaign_dir)
    spec = spec_from_record(store.record(), check_runs=False)
    index = spec.index_of(run_id)
    table = store.table()
    hits = [r for r in table.to_pylist() if r["run_id"] == run_id]
    if not hits:
        raise KeyError(f"run {run_id!r} has not been flown in {campaign_dir} yet")
    table_row = hits[0]
    out_dir.mkdir(parents=True, exist_ok=True)
    row, trace = fly_run(spec, spec.run(index), through=through, record=True, metrics_of_case=metric_names(spec),
                         flight_dir=out_dir / "logs" if through == "sitl" else None)
    metrics = [k for k in table_row if k not in FIRST and k not in LAST and not k.startswith(("fc.", "sim.",
                                                                                              "scenario."))]
    lines = [f"replay of {run_id} ({through}): status {row['status']} (table: {table_row['status']})"]
    agrees = row["status"] == table_row["status"] or through == "sitl"
    if "fc_digest" in table_row:  # the controller's configuration as flown: the same file
        same = row["fc_digest"] == table_row["fc_digest"]
        lines.append(f"  fc configuration: {row['fc_digest']} (table {table_row['fc_digest']})"
                     + ("" if same else "  MISMATCH"))
        agrees &= same
    for m in metrics:
        ref, now = table_row.get(m), row.get(m)
        if ref is None or now is None:
            ok = ref is None and now is None
            lines.append(f"  {m}: {now} (table {ref}){'' if ok else '  MISMATCH'}")
        elif through == "sitl":
            tol = agreement_tolerance(m, ref)
            ok = (math.isinf(ref) and ref == now) or abs(now - ref) <= tol
            lines.append(f"  {m}: {now:.6g} (table {ref:.6g}, tolerance {tol:.3g}){'' if ok else '  MISMATCH'}")
        else:
            ok = _same(now, ref)
            lines.append(f"  {m}: {now!r} (table {ref!r}){'' if ok else '  MISMATCH'}")
        agrees &= ok
    if row["status"] != "ok":
        lines.append(f"  error: {row['error']}")
    if trace is not None:
        trace.save(str(out_dir / "trace.npz"))
        lines += [f"  {p}" for p in _figures(trace, out_dir, title=f"{spec.name} {run_id}")]
    (out_dir / "row.json").write_text(json.dumps({"replay": row, "table": table_row, "through": through,
                                                  "agrees": agrees}, indent=2, default=str) + "\n")
    lines.append(f"  wrote {out_dir / 'row.json'}" + (f", {out_dir / 'trace.npz'}" if trace is not None else ""))
    lines.append("metrics agree with the table" if agrees else "metrics DIFFER from the table")
    return Replay(row=row, table_row=table_row, agrees=agrees, lines=lines, trace=trace)


def _figures(trace: Trace, out_dir: Path, *, title: str) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    fig, axes = plt.subplots(4, 1, figsize=(8, 8.5), sharex=True)
    for i, axis in enumerate("xyz"):
        axes[i].plot(trace.t_s, trace.ref_pos[:, i], "k--", lw=1, label="reference")
        axes[i].plot(trace.t_s, trace.pos[:, i], lw=1.2, label="flown")
        axes[i].set_ylabel(f"{axis} [m]")
        axes[i].grid(alpha=0.3)
    axes[3].plot(trace.t_s, np.degrees(trace.att[:, 2]), lw=1.2, label="yaw")
    axes[3].plot(trace.t_s, np.degrees(trace.ref_yaw), "k--", lw=1)
    axes[3].set_ylabel("yaw [deg]")
    axes[3].set_xlabel("t [s]")
    axes[3].grid(alpha=0.3)
    axes[0].legend(loc="best")
    axes[0].set_title(title)
    fig.tight_layout()
    paths.append(out_dir / "position.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    fig, axes = plt.subplots(6, 1, figsize=(8, 10), sharex=True)
    for ch, name in enumerate(("x", "y", "z", "roll", "pitch", "yaw")):
        axes[ch].plot(trace.t_s, trace.d_inj[:, ch], "k--", lw=1, label="injected")
        axes[ch].plot(trace.t_s, trace.d_true[:, ch], "k", lw=0.7, alpha=0.6, label="true lumped")
        axes[ch].plot(trace.t_s, trace.d_hat[:, ch], lw=1.1, label="ESO z3")
        axes[ch].set_ylabel(name, fontsize=8)
        axes[ch].grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=7)
    axes[0].set_title(f"{title}: disturbance and its estimate")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    paths.append(out_dir / "disturbance.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    fig, axes = plt.subplots(4, 1, figsize=(8, 7), sharex=True)
    for ch, name in enumerate(("U1 [m/s^2]", "U2 [rad/s^2]", "U3 [rad/s^2]", "U4 [rad/s^2]")):
        axes[ch].plot(trace.t_s, trace.u_cmd[:, ch], lw=1)
        axes[ch].set_ylabel(name, fontsize=8)
        axes[ch].grid(alpha=0.3)
    axes[0].set_title(f"{title}: commands")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    paths.append(out_dir / "controls.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    return paths
