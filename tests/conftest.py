"""Under pytest-xdist (``python3 dev.py test``), each worker and everything its tests start run on one CPU of
their own: worker ``gwN`` on the N-th allowed CPU (cycling). A lockstep pair (simlink + fc) is fastest on one CPU
(``sitl_common/cpus.py``), so each worker is then a one-CPU machine, and the pairs of two workers never share a
CPU. Tests that need the whole machine (CPU placement, several vehicles flown at once) are marked ``serial`` and
run after the parallel tier in a process with every CPU."""

from __future__ import annotations

import os

import pytest

from sitl_common import cpus


def pytest_configure(config: pytest.Config) -> None:
    # pytest-xdist's own marker, known also where xdist is not loaded (-p no:xdist)
    config.addinivalue_line("markers", "xdist_group(name): tests of one group run on one xdist worker")
    worker = os.environ.get("PYTEST_XDIST_WORKER")  # "gw0", "gw1", ... in an xdist worker; unset otherwise
    if worker is None or not cpus.available():
        return
    pool = sorted(cpus.allowed())
    cpus.move({pool[int(worker.removeprefix("gw")) % len(pool)]})
