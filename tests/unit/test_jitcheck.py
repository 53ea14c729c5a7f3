"""tests/reference/jitcheck: a compiled kernel checked against its interpreted source (verify), probe outputs compared
exactly (same)."""

from __future__ import annotations

import types

import numba
import numpy as np
import pytest
from reference import jitcheck as jit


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
