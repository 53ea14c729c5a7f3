"""Under pytest-xdist (``python3 dev.py test``), each worker and everything its tests start run on one CPU of
their own: worker ``gwN`` on the N-th allowed CPU (cycling). A lockstep pair (simlink + fc) is fastest on one CPU
(``sitl_common/cpus.py``), so each worker is then a one-CPU machine, and the pairs of two workers never share a
CPU. A test that needs the whole machine (CPU placement, several vehicles flown at once) is marked ``serial``: it
runs with its worker's CPUs widened to every CPU the run had, and narrowed again after it (the processes it
starts inherit the wider set; the other workers' tests go on beside it)."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from sitl_common import cpus

_MACHINE: set[int] = set()  # the CPUs of the run before a worker was narrowed to one (empty: not narrowed)


def pytest_configure(config: pytest.Config) -> None:
    # pytest-xdist's own marker, known also where xdist is not loaded (-p no:xdist)
    config.addinivalue_line("markers", "xdist_group(name): tests of one group run on one xdist worker")
    worker = os.environ.get("PYTEST_XDIST_WORKER")  # "gw0", "gw1", ... in an xdist worker; unset otherwise
    if worker is None or not cpus.available():
        return
    _MACHINE.update(cpus.allowed())
    pool = sorted(_MACHINE)
    cpus.move({pool[int(worker.removeprefix("gw")) % len(pool)]})


@pytest.fixture(autouse=True)
def _whole_machine_for_serial_tests(request: pytest.FixtureRequest) -> Iterator[None]:
    if not _MACHINE or request.node.get_closest_marker("serial") is None:
        yield
        return
    own = cpus.allowed()
    cpus.move(_MACHINE)
    try:
        yield
    finally:
        cpus.move(own)
