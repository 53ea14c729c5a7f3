"""sitl_common.jit: numba's cache holds today's code (refresh_cache drops it when a kernel source changed, or
points numba at a private cache where it cannot), and a warm start loads every kernel without compiling."""

from __future__ import annotations

import os
from pathlib import Path

import numba
import pytest

from sitl_common import jit

_WARM_UP = """
from fc import exchange as fx
from fc.control import kernel as ck
from gcs_scripts.experiments.campaign import batch
from simlink import app as sim_app
from simlink.config import load_config as sim_config
from simlink.link import fastlink, hotpath
from simlink.world import kernel as wk
ck.warm_up(); fx.warm_up(); wk.warm_up(); sim_app.warm_up(sim_config(None)); batch.warm_up()
# production calls of some of them: the warm-ups' signatures are the ones these use (no second signature)
from fc.config import load_config as fc_config
from fc.control.cascade import Cascade, Measurement, Setpoint
from simlink.world.pipeline import World
zero = (0.0, 0.0, 0.0)
cascade = Cascade(fc_config(None))
cascade.load(Measurement((0.0, 0.0, 1.0), zero, zero, zero), Setpoint((1.0, 0.0, 1.0)))
fx.control_step(cascade.record[0], cascade.arrays, 0, 0)
fx.exchange(fx.new_arena(), fx.CORE_TICK)
World(params=sim_config(None).vehicle).exchange((0.25, 0.0, 0.0, 0.0), True)
kernels = (ck.tick, fx.exchange, wk.exchange, fastlink.write_datagram, hotpath.step, batch.KERNELS[False])
print(sum(sum(k.stats.cache_misses.values()) for k in kernels), sum(len(k.signatures) for k in kernels))
"""


@pytest.mark.skipif(numba.config.DISABLE_JIT, reason="nothing is compiled or cached with NUMBA_DISABLE_JIT")
def test_a_warm_start_loads_every_kernel_and_compiles_nothing() -> None:
    """Start-up cost: once the cache holds today's kernels, the processes' warm-ups (fc's, simlink's, the batch
    engine's) load them (one signature each, the one production calls) and compile none (no cache miss)."""
    import subprocess
    import sys

    def run() -> tuple[int, int]:
        out = subprocess.run([sys.executable, "-c", _WARM_UP], capture_output=True, text=True, timeout=600,
                             check=True).stdout
        misses, signatures = (int(v) for v in out.split())
        return misses, signatures

    got = run()
    if got[0]:  # the cache was cold (or stale): that process filled it, so the next one starts warm
        got = run()
    assert got == (0, 6)


def _fake_project(root: Path) -> tuple[Path, Path]:
    """A project tree with one kernel source and a cached kernel of it beside it."""
    (root / "fc" / "__pycache__").mkdir(parents=True)
    source = root / "fc" / "kern.py"
    source.write_text("X = 1\n", encoding="utf-8")
    cached = root / "fc" / "__pycache__" / "kern.tick-10.py311.nbi"
    cached.write_bytes(b"index")
    return source, cached


def test_refresh_cache_drops_the_cached_kernels_when_any_source_changed(tmp_path: Path) -> None:
    source, cached = _fake_project(tmp_path)
    assert jit.refresh_cache(tmp_path, cache_dir="") is True and not cached.exists()  # no stamp yet: dropped
    cached.write_bytes(b"index")
    assert jit.refresh_cache(tmp_path, cache_dir="") is False and cached.exists()  # the sources it was built from
    source.write_text("X = 2\n", encoding="utf-8")
    assert jit.refresh_cache(tmp_path, cache_dir="") is True and not cached.exists()  # an edited source


def test_refresh_cache_follows_numba_cache_dir(tmp_path: Path) -> None:
    """With NUMBA_CACHE_DIR, numba keeps a module's kernels in ``<dir name>_<sha1 of the dir>`` there."""
    import hashlib

    _fake_project(tmp_path / "repo")
    package = (tmp_path / "repo" / "fc").resolve()
    where = tmp_path / "cache" / f"fc_{hashlib.sha1(str(package).encode()).hexdigest()}"
    where.mkdir(parents=True)
    (where / "kern.tick-10.py311.1.nbc").write_bytes(b"code")
    assert jit.refresh_cache(tmp_path / "repo", cache_dir=str(tmp_path / "cache")) is True
    assert list(where.iterdir()) == [] and (tmp_path / "cache" / jit.STAMP).exists()


def test_a_cache_it_cannot_refresh_is_replaced_by_one_named_after_the_sources(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A cache directory refresh_cache cannot write (here below a regular file): numba is pointed at a directory
    of the sources' digest under $XDG_CACHE_HOME (its configuration reloaded), and an edited source gets another."""
    repo = tmp_path / "repo"
    (repo / "fc").mkdir(parents=True)
    source = repo / "fc" / "kern.py"
    source.write_text("X = 1\n", encoding="utf-8")
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("", encoding="utf-8")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(blocker / "cache"))
    try:
        seen = []
        for text in ("X = 1\n", "X = 2\n"):
            source.write_text(text, encoding="utf-8")
            assert jit.refresh_cache(repo, cache_dir=str(blocker / "cache")) is False
            stamp = jit.source_stamp(repo, jit.sources(repo))
            where = tmp_path / "xdg" / "quad_eso_sitl" / "numba" / stamp
            assert os.environ["NUMBA_CACHE_DIR"] == str(where)
            assert str(where) == numba.config.CACHE_DIR
            seen.append(where)
        assert seen[0] != seen[1]
    finally:
        monkeypatch.undo()
        numba.core.config.reload_config()
    assert os.environ.get("NUMBA_CACHE_DIR", "") == numba.config.CACHE_DIR
