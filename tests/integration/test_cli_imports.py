"""``sitl``'s parser, ``sitl up`` and the log writers start without the machinery they do not use: the case book
and the configuration schemas (pydantic), the compiled kernels (numba), numpy, the campaign tables (pyarrow), the tuner
(optuna), the plots. Checked in a fresh interpreter, by what it has imported."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("numba", "pydantic", "pyarrow", "matplotlib", "scipy", "dask", "distributed", "control", "foxglove",
         "optuna")
#: What the log writer child needs of these: the Foxglove schemas of the channels it derives.
LOG_WRITER = ("foxglove",)


def imported_after(code: str) -> set[str]:
    """The top-level packages a fresh interpreter holds after running ``code``."""
    script = code + "\nimport json, sys\nprint(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))"
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True)
    return set(json.loads(done.stdout.splitlines()[-1]))


def test_building_the_parser_imports_nothing_heavy() -> None:
    code = ("import contextlib, io\nfrom gcs_scripts import cli\n"
            "with contextlib.suppress(SystemExit), contextlib.redirect_stdout(io.StringIO()):\n"
            "    cli.main(['--help'])")
    assert imported_after(code).isdisjoint(HEAVY), imported_after(code) & set(HEAVY)


def test_sitl_up_imports_nothing_heavy_before_it_starts_the_stack() -> None:
    code = ("from gcs_scripts import cli\nfrom gcs_scripts.station import launch  # what `sitl up` runs before it "
            "spawns the processes")
    held = imported_after(code)
    assert held.isdisjoint((*HEAVY, "numpy")), held & {*HEAVY, "numpy"}


def test_the_log_writer_child_starts_without_numpy_or_the_kernels() -> None:
    """``python -m sitl_common.logwriter`` starts beside fc and simlink on the same CPUs: its imports are theirs
    to wait for (numpy comes later, with the first location fix: ``sitl_common.geodesy``)."""
    held = imported_after("import sitl_common.logwriter")
    unwanted = {*HEAVY, "numpy"} - set(LOG_WRITER)
    assert "foxglove" in held and held.isdisjoint(unwanted), held & unwanted


def test_sitl_has_the_processes_it_starts_cache_their_bytecode() -> None:
    """With PYTHONDONTWRITEBYTECODE set (this project's machine sets it), ``sitl`` clears it for itself and what it
    starts: fc, simlink and their log writers would otherwise compile every module from source at every start."""
    import os

    code = ("import contextlib, io, os, sys\nfrom gcs_scripts import cli\n"
            "with contextlib.suppress(SystemExit), contextlib.redirect_stdout(io.StringIO()):\n"
            "    cli.main(['up', '--help'])\n"
            "print(os.environ.get('PYTHONDONTWRITEBYTECODE'), sys.dont_write_bytecode)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True,
                          env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"})
    assert done.stdout.split() == ["None", "False"]
