"""A campaign directory: ``campaign.json`` (the spec that made it), ``parts/`` (one parquet file per finished
chunk, each written whole then renamed into place), ``controllers/`` (each fc configuration as flown, named by its
digest: a row's ``fc_file``) and ``results.parquet`` (the parts consolidated, one row per run, sorted by run
index).

A killed campaign loses only the chunks in flight; ``run`` again on the same directory flies only the runs no
part holds, and refuses a directory made by a different spec.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from gcs_scripts.experiments.campaign.spec import Spec, SpecError, spec_record

#: The row key carrying a run's flown fc configuration as YAML to ``write_part`` (written as the row's
#: ``fc_file``, once; kept out of the table).
FC_YAML = "fc_config_yaml"

FIRST = ("run_id", "index", "controller", "grid", "sample", "seed", "fc_digest", "fc_file")
LAST = ("status", "error", "wall_s")


class CampaignDir:
    """The files of one campaign."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.parts = self.path / "parts"
        self.record_path = self.path / "campaign.json"
        self.results_path = self.path / "results.parquet"

    def record(self) -> dict[str, Any]:
        if not self.record_path.exists():
            raise FileNotFoundError(f"{self.path}: not a campaign directory (no campaign.json)")
        return json.loads(self.record_path.read_text(encoding="utf-8"))

    def claim(self, spec: Spec) -> None:
        """Make this the directory of ``spec``, or check that it already is."""
        record = spec_record(spec)
        if self.record_path.exists():
            old = self.record()
            if old.get("digest") != record["digest"]:
                raise SpecError(f"{self.path}: made by a different campaign spec ({old.get('name')!r}, digest "
                                f"{old.get('digest')}; this spec: {record['digest']}): use another --out")
            return
        self.parts.mkdir(parents=True, exist_ok=True)
        _write_atomic(self.record_path, (json.dumps(record, indent=2) + "\n").encode())

    def part_files(self) -> list[Path]:
        return sorted(self.parts.glob("part-*.parquet")) if self.parts.exists() else []

    def done(self) -> set[int]:
        """Indices of the runs some part holds."""
        out: set[int] = set()
        for f in self.part_files():
            out.update(pq.read_table(f, columns=["index"]).column("index").to_pylist())
        return out

    def write_part(self, rows: Sequence[dict[str, Any]]) -> Path:
        """Rows of one finished chunk -> ``parts/part-FIRST-LAST.parquet`` (whole or not at all); each row's
        configuration as flown -> its ``fc_file`` (once)."""
        kept = []
        for r in rows:
            r = dict(r)
            text = r.pop(FC_YAML, None)
            if text is not None and not (self.path / r["fc_file"]).exists():
                target = self.path / r["fc_file"]
                target.parent.mkdir(parents=True, exist_ok=True)
                _write_atomic(target, text.encode())
            kept.append(r)
        rows = kept
        table = rows_to_table(rows)
        idx = sorted(r["index"] for r in rows)
        path = self.parts / f"part-{idx[0]:07d}-{idx[-1]:07d}-{len(idx)}.parquet"
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        pq.write_table(table, tmp)
        os.replace(tmp, path)
        return path

    def table(self) -> pa.Table:
        """Every run's row, one per index (sorted), from the parts (the parts are the truth)."""
        files = self.part_files()
        if not files:
            if self.results_path.exists():
                return pq.read_table(self.results_path)
            raise FileNotFoundError(f"{self.path}: no results yet")
        table = pa.concat_tables([pq.read_table(f) for f in files], promote_options="permissive")
        table = table.sort_by("index")
        idx = table.column("index").to_pylist()
        keep = [i for i in range(len(idx)) if i == 0 or idx[i] != idx[i - 1]]
        if len(keep) != len(idx):
            table = table.take(keep)
        return order_columns(table)

    def consolidate(self) -> pa.Table:
        """Write ``results.parquet`` from the parts."""
        table = self.table()
        tmp = self.results_path.with_suffix(f".tmp{os.getpid()}")
        pq.write_table(table, tmp)
        os.replace(tmp, self.results_path)
        return table


def order_columns(table: pa.Table) -> pa.Table:
    names = table.column_names
    mid = [n for n in names if n not in FIRST and n not in LAST]
    return table.select([n for n in FIRST if n in names] + mid + [n for n in LAST if n in names])


def rows_to_table(rows: Sequence[dict[str, Any]]) -> pa.Table:
    keys: dict[str, None] = {}
    for r in rows:
        keys.update(dict.fromkeys(r))
    return order_columns(pa.table({k: [r.get(k) for r in rows] for k in keys}))


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)
