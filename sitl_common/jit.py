"""A compiled kernel checked against its own source before it runs: :func:`verify`.

numba keys a kernel's on-disk cache (``cache=True``) on the file that compiles it only. A kernel compiles in the
functions it calls from other modules (``register_jitable`` math, the frame conversions, the wire framing), so
after an edit of one of those a cached kernel would still run yesterday's code. :func:`verify` runs a probe
(fixed, non-trivial inputs in the types the process calls the kernel with, so the cached signature is the one
loaded) once through the compiled kernel and once through its Python source (``kernel.py_func``, interpreted:
nothing compiles); they must agree exactly. If they do not (or the compiled probe raises: a stale cache of other
array layouts), the kernel is compiled afresh (which rewrites its cache) and probed again; if they still
disagree, it raises. On a warm cache of today's source it compiles
nothing: it loads the cached code (what the first call would do anyway) and interprets the probe once.

With ``NUMBA_DISABLE_JIT=1`` a kernel is its plain Python source, and there is nothing to verify.

Each kernel is verified once per process; a probe may build objects that verify the same kernel again (it then
counts as verified while its probe runs).
"""

from __future__ import annotations

import math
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
    return isinstance(x, (float, np.floating)) and math.isnan(x)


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
