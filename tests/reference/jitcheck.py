"""Test-side checks of compiled kernels: :func:`same` (exact comparison of a probe's outputs) and :func:`verify`
(the tests' reference kernels under tests/, which ``sitl_common.jit.refresh_cache`` does not stamp).

:func:`verify` runs a probe (fixed, non-trivial inputs) once through the compiled kernel and once through its
Python source (``kernel.py_func``, interpreted); they must agree exactly. If they do not (or the compiled probe
raises: a stale cache of other array layouts), the kernel is compiled afresh (which rewrites its cache) and
probed again; if they still disagree, it raises. Each kernel is verified once per process; with
``NUMBA_DISABLE_JIT=1`` a kernel is its plain Python source, and there is nothing to verify.
"""

from __future__ import annotations

from collections.abc import Callable
from numbers import Number
from typing import Any

import numpy as np

#: Kernels verified in this process (or being verified), by identity.
_VERIFIED: set[int] = set()


def same(a: Any, b: Any) -> bool:
    """``a`` and ``b`` (numbers, bytes, arrays, nested lists / tuples of them) hold equal values; NaN equals NaN."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        if a.shape != b.shape or a.dtype != b.dtype:
            return False
        return bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, Number) and isinstance(b, Number):
        return bool(a == b) or (_nan(a) and _nan(b))
    return bool(a == b)


def _nan(x: Number) -> bool:
    return bool(x != x)  # NaN is the one number unequal to itself (Python's and numpy's floats alike)


def verify(kernel: Any, probe: Callable[[Callable[..., Any]], Any], *, name: str) -> None:
    """Make sure the compiled ``kernel`` (a numba dispatcher) is today's source: ``probe(kernel)`` must equal
    (:func:`same`) ``probe(kernel.py_func)``; if not, recompile once and probe again; if still not, raise
    ``RuntimeError`` naming ``name``. Once per process per kernel."""
    key = id(kernel)
    if key in _VERIFIED or not hasattr(kernel, "py_func"):  # (NUMBA_DISABLE_JIT=1: the kernel is its source)
        return
    _VERIFIED.add(key)
    try:
        for attempt in range(2):
            try:
                compiled = probe(kernel)
            except Exception:  # a stale cache can fail where today's code does not (other array layouts)
                if attempt == 1:
                    raise
                kernel.recompile()
                continue
            if same(compiled, probe(kernel.py_func)):
                return
            if attempt == 0:
                kernel.recompile()
    except BaseException:
        _VERIFIED.discard(key)
        raise
    _VERIFIED.discard(key)
    raise RuntimeError(f"{name}: the compiled {kernel.py_func.__name__} disagrees with its Python source")


def forget(kernel: Any) -> None:
    """Verify ``kernel`` again at its next :func:`verify` (the tests' way to check a kernel afresh)."""
    _VERIFIED.discard(id(kernel))
