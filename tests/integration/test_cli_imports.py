"""``sitl``'s parser and ``sitl up`` start without the machinery they do not use: the case book and the
configuration schemas (pydantic), the compiled kernels (numba), the campaign tables (pyarrow), the plots.
Checked in a fresh interpreter, by what it has imported."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("numba", "pydantic", "pyarrow", "matplotlib", "scipy", "dask", "distributed", "control", "foxglove")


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
    assert imported_after(code).isdisjoint(HEAVY), imported_after(code) & set(HEAVY)
