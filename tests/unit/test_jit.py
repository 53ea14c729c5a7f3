"""sitl_common.jit.verify: a compiled kernel is checked against its interpreted source before it runs."""

from __future__ import annotations

import types
from pathlib import Path

import numba
import numpy as np
import pytest

from sitl_common import jit


def _kernel_module() -> types.ModuleType:
    """A module whose kernel calls a helper from "another module" (a global), as the production kernels call the
    math modules they compile in: rebinding the helper is an edit numba's per-file cache would not notice."""
    mod = types.ModuleType("stale_probe")
    exec(
        "import numba\n"
        "@numba.njit\n"
        "def helper(x):\n"
        "    return 2.0 * x\n"
        "def kernel(a):\n"
        "    for i in range(a.shape[0]):\n"
        "        a[i] = helper(a[i]) + 1.0\n"
        "    return a.shape[0]\n"
        "compiled = numba.njit(kernel)\n",
        mod.__dict__,
    )
    return mod


def _probe(fn) -> list:  # type: ignore[no-untyped-def]
    a = np.linspace(-1.0, 1.0, 5)
    return [fn(a), a]


def _counting_recompile(kernel, monkeypatch: pytest.MonkeyPatch) -> list[int]:  # type: ignore[no-untyped-def]
    calls: list[int] = []
    real = kernel.recompile

    def recompile() -> None:
        calls.append(1)
        real()

    monkeypatch.setattr(kernel, "recompile", recompile)
    return calls


def test_a_kernel_that_is_todays_source_passes_without_recompiling(monkeypatch: pytest.MonkeyPatch) -> None:
    mod = _kernel_module()
    calls = _counting_recompile(mod.compiled, monkeypatch)
    jit.verify(mod.compiled, _probe, name="good")
    assert calls == []
    a = np.array([1.0, 2.0])
    mod.compiled(a)
    assert a.tolist() == [3.0, 5.0]


def test_a_stale_compiled_kernel_is_recompiled_to_todays_source(monkeypatch: pytest.MonkeyPatch) -> None:
    mod = _kernel_module()
    mod.compiled(np.zeros(1))  # compiled with helper = 2 x
    mod.helper = numba.njit(lambda x: 3.0 * x)  # the helper's source changes; the compiled kernel still doubles
    stale = np.array([1.0])
    mod.compiled(stale)
    assert stale[0] == 3.0  # the stale kernel: 2 * 1 + 1
    calls = _counting_recompile(mod.compiled, monkeypatch)
    jit.verify(mod.compiled, _probe, name="stale")
    assert calls == [1]
    a = np.array([1.0, 2.0])
    mod.compiled(a)
    assert a.tolist() == [4.0, 7.0]  # today's: 3 x + 1


def test_a_kernel_that_disagrees_with_its_source_after_recompiling_is_refused(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # int64 wraps when compiled, Python's int does not: no recompilation makes the two agree.
    kernel = numba.njit(lambda n: n * 4_611_686_018_427_387_904 * 4)
    calls = _counting_recompile(kernel, monkeypatch)
    with pytest.raises(RuntimeError, match="wrapping: the compiled <lambda> disagrees with its Python source"):
        jit.verify(kernel, lambda fn: fn(3), name="wrapping")
    assert calls == [1]
    with pytest.raises(RuntimeError):  # refused again: a refused kernel does not count as verified
        jit.verify(kernel, lambda fn: fn(3), name="wrapping")


def test_a_kernel_is_verified_once_per_process() -> None:
    mod = _kernel_module()
    probes: list[object] = []

    def probe(fn):  # type: ignore[no-untyped-def]
        probes.append(fn)
        return _probe(fn)

    jit.verify(mod.compiled, probe, name="once")
    jit.verify(mod.compiled, probe, name="once")
    assert probes == [mod.compiled, mod.kernel]
    jit.forget(mod.compiled)
    jit.verify(mod.compiled, probe, name="once")
    assert len(probes) == 4


def test_same_compares_values_exactly_with_nan_equal_to_nan() -> None:
    assert jit.same([1, 2.5, b"ab", np.array([np.nan, 1.0])], (1, 2.5, b"ab", np.array([np.nan, 1.0])))
    assert not jit.same([np.array([1.0, 2.0])], [np.array([1.0, 2.0 + 1e-15])])
    assert not jit.same(np.zeros(3), np.zeros(3, dtype=np.float32))
    assert not jit.same([1.0, 2.0], [1.0])
    assert not jit.same(b"ab", b"ac")
    assert jit.same(float("nan"), np.float64("nan"))
    assert jit.same(np.float32("nan"), np.float32("nan")) and not jit.same(np.float32("nan"), np.float32(1.0))
    assert not jit.same(1.0, float("nan")) and jit.same(3, 3.0)


def _production_kernels() -> list[tuple[str, object, object]]:
    from fc import exchange as fx
    from fc.control import kernel as ck

    return [("fc.control.kernel", ck.tick, ck.warm_up), ("fc.exchange", fx._exchange_compiled, fx.warm_up)]


@pytest.mark.parametrize("index", range(2), ids=["fc.control.kernel", "fc.exchange"])
def test_each_production_kernel_is_todays_source_and_its_probe_exercises_it(
        index: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Each process's verify: today's kernel passes without recompiling; its probe, run compiled and
    interpreted, gives the same non-trivial output (the probe reaches the kernel's code, not only zeros)."""
    name, kernel, verify = _production_kernels()[index]
    calls = _counting_recompile(kernel, monkeypatch)
    jit.forget(kernel)
    verify()
    assert calls == []
    real_verify = jit.verify
    probes: list[object] = []

    def recording(k, probe, *, name: str) -> None:  # type: ignore[no-untyped-def]
        if k is kernel:
            probes.append(probe)
        real_verify(k, probe, name=name)

    monkeypatch.setattr(jit, "verify", recording)
    jit.forget(kernel)
    verify()
    assert probes  # (a probe that builds the kernel's owner verifies again: already verified, no-op)
    compiled, interpreted = probes[0](kernel), probes[0](kernel.py_func)  # type: ignore[operator]
    assert jit.same(compiled, interpreted), name
    assert np.count_nonzero(_flat(compiled)) > 10, name


def _flat(x: object) -> np.ndarray:
    if isinstance(x, bytes):
        return np.frombuffer(x, dtype=np.uint8).astype(float)
    if isinstance(x, np.ndarray):
        return x.astype(float).ravel()
    if isinstance(x, (list, tuple)):
        return np.concatenate([_flat(v) for v in x] or [np.zeros(0)])
    return np.array([float(x)])  # type: ignore[arg-type]


_WARM_UP = """
from fc import exchange as fx
from fc.control import kernel as ck
from simlink import app as sim_app
from simlink.link import fastlink, hotpath
from simlink.world import kernel as wk
from simlink.config import load_config as sim_config
ck.warm_up(); fx.warm_up(); wk.warm_up(); sim_app.warm_up(sim_config(None))
# production calls of two of them: the probes' signatures are the ones these use (no second signature)
from fc.config import load_config as fc_config
from fc.control.cascade import Cascade, Measurement, Setpoint
from simlink.config import load_config as sim_config
from simlink.world.pipeline import World
zero = (0.0, 0.0, 0.0)
cascade = Cascade(fc_config(None))
cascade.load(Measurement((0.0, 0.0, 1.0), zero, zero, zero), Setpoint((1.0, 0.0, 1.0)))
fx.control_tick(cascade.record, cascade.arrays, 0, 0, False, 0.0, 0.0, 0.0)
World(params=sim_config(None).vehicle).exchange((0.25, 0.0, 0.0, 0.0), True)
kernels = (ck.tick, fx._exchange_compiled, fx.control_tick, wk.exchange, fastlink.write_datagram, hotpath.step)
print(sum(sum(k.stats.cache_misses.values()) for k in kernels), sum(len(k.signatures) for k in kernels))
"""


@pytest.mark.skipif(numba.config.DISABLE_JIT, reason="nothing is compiled or cached with NUMBA_DISABLE_JIT")
def test_verify_on_a_warm_cache_compiles_nothing() -> None:
    """Start-up cost: once the cache holds today's kernels, a process's warm-up and verification load them (one
    signature each, the one production calls) and compile none (no cache miss)."""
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
