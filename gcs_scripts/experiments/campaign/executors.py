"""Executors: who flies the chunks. Both hand ``runner.fly_chunk(record, indices)`` to workers and write each
finished chunk's rows as a part file the moment it comes back (``results.CampaignDir``).

- ``local``: a process pool over this machine's CPUs (``concurrent.futures.ProcessPoolExecutor``). A worker that
  dies takes only its chunk with it: the pool is rebuilt and the missing runs flown again.
- ``dask``: a ``dask.distributed`` cluster (``scheduler`` address; without one a ``LocalCluster`` of ``workers``
  processes), one task per chunk. A worker lost mid-campaign has its tasks rescheduled by the scheduler on the
  others; rows already written stay written.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from gcs_scripts.experiments.campaign import EXECUTORS, THROUGH
from gcs_scripts.experiments.campaign.results import CampaignDir
from gcs_scripts.experiments.campaign.runner import fly_chunk, metric_names
from gcs_scripts.experiments.campaign.spec import Spec, spec_record

CONSOLIDATE_EVERY_S = 10.0


@dataclass(frozen=True)
class Summary:
    total: int
    flown: int
    skipped: int  # already in the directory
    counts: dict[str, int]
    wall_s: float

    @property
    def runs_per_s(self) -> float:
        return self.flown / self.wall_s if self.wall_s > 0 else math.inf


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def chunks_of(indices: Sequence[int], size: int) -> list[list[int]]:
    return [list(indices[i:i + size]) for i in range(0, len(indices), size)]


def chunk_size(n_missing: int, workers: int, requested: int | None) -> int:
    """Runs per task: as asked, else about four tasks per worker, at most 16 runs (what a kill may lose)."""
    if requested:
        return requested
    return max(1, min(16, math.ceil(n_missing / (4 * max(1, workers)))))


class LocalPool:
    """A local process pool kept across campaigns (``sitl tune``: every trial's campaigns), started at the first
    campaign that needs it: its workers keep what they have prepared (``batch``'s worlds, schedules, setpoints)
    from campaign to campaign. ``close()`` (or ``with``) ends it."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None

    def get(self) -> ProcessPoolExecutor:
        if self._pool is None:
            method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context(method))
        return self._pool

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def run_campaign(spec: Spec, out_dir: str | Path, *, executor: str = "local", workers: int | None = None,
                 scheduler: str | None = None, through: str = "inprocess", chunk: int | None = None,
                 progress: bool = True, pool: LocalPool | None = None) -> Summary:
    """Fly every run of ``spec`` that ``out_dir`` does not hold yet; return the counts and the wall time.
    ``pool`` (local executor): fly on it (its workers) instead of a pool of this campaign's own."""
    if executor not in EXECUTORS:
        raise ValueError(f"executor {executor!r}: one of {', '.join(EXECUTORS)}")
    if through not in THROUGH:
        raise ValueError(f"through {through!r}: one of {', '.join(THROUGH)}")
    store = CampaignDir(out_dir)
    store.claim(spec)
    done = store.done()
    missing = [i for i in range(spec.total) if i not in done]
    record = {**spec_record(spec), "metrics": list(metric_names(spec))}
    work_dir = str(store.path / "flights") if through == "sitl" else None
    t0 = time.perf_counter()
    counts = dict.fromkeys(("ok", "diverged", "failed"), 0)
    bar = tqdm(total=spec.total, initial=len(done), unit="run", desc=spec.name, disable=not progress,
               file=sys.stderr, smoothing=0.05, dynamic_ncols=True)
    last = [time.monotonic()]

    def finished(rows: list[dict[str, Any]]) -> None:
        store.write_part(rows)
        for r in rows:
            counts[r["status"]] += 1
        bar.update(len(rows))
        if time.monotonic() - last[0] > CONSOLIDATE_EVERY_S:
            store.consolidate()
            last[0] = time.monotonic()

    try:
        if missing:
            workers = pool.workers if pool is not None and executor == "local" else workers or default_workers()
            if executor == "local":
                _local(record, missing, workers=workers, chunk=chunk, through=through, work_dir=work_dir,
                       store=store, finished=finished, pool=pool)
            else:
                _dask(record, missing, workers=workers, scheduler=scheduler, chunk=chunk, through=through,
                      work_dir=work_dir, finished=finished)
    finally:
        bar.close()
        if store.part_files():
            store.consolidate()
    wall = time.perf_counter() - t0
    return Summary(total=spec.total, flown=sum(counts.values()), skipped=len(done), counts=counts, wall_s=wall)


def _local(record: dict[str, Any], missing: list[int], *, workers: int, chunk: int | None, through: str,
           work_dir: str | None, store: CampaignDir, finished: Callable[[list[dict[str, Any]]], None],
           pool: LocalPool | None = None) -> None:
    """A process pool (``pool``'s, or one of this campaign's own); rebuilt (up to 3 times) if a worker process
    dies, flying what is still missing."""
    for attempt in range(4):
        size = chunk_size(len(missing), workers, chunk)
        active = pool if pool is not None else LocalPool(min(workers, math.ceil(len(missing) / size)))
        try:
            pending = {active.get().submit(fly_chunk, record, c, through=through, work_dir=work_dir)
                       for c in chunks_of(missing, size)}
            while pending:
                ready, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in ready:
                    finished(fut.result())
            return
        except BrokenProcessPool:
            if attempt == 3:
                raise
            active.close()  # a broken pool: the next attempt starts a new one
            done = store.done()
            missing = [i for i in missing if i not in done]
            print(f"campaign: a worker process died; flying the {len(missing)} runs still missing again",
                  file=sys.stderr)
        finally:
            if active is not pool:
                active.close()


def _dask(record: dict[str, Any], missing: list[int], *, workers: int, scheduler: str | None, chunk: int | None,
          through: str, work_dir: str | None, finished: Callable[[list[dict[str, Any]]], None]) -> None:
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler:
        client = Client(scheduler, timeout="30s")
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    try:
        if scheduler:
            threads = sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values())
            workers = max(1, threads)
        size = chunk_size(len(missing), workers, chunk)
        futures = [client.submit(fly_chunk, record, c, through=through, work_dir=work_dir, retries=3,
                                 key=f"campaign-{record['digest']}-{c[0]}-{c[-1]}-{len(c)}")
                   for c in chunks_of(missing, size)]
        for _, rows in _completed(as_completed(futures, with_results=True)):
            finished(rows)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _completed(it: Any) -> Iterator[tuple[Any, list[dict[str, Any]]]]:
    yield from it
