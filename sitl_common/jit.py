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

A probe covers the paths it takes, not every path of a kernel, so the cache is also dropped as a whole when any
source it could hold changed (:func:`refresh_cache`, run when ``sitl_common`` is imported: before any kernel
loads): a stamp of the sources beside the cache, and on a mismatch every cached kernel of the project is removed
and compiles afresh (announced: ``sitl_common.startup.notice``).
"""

from __future__ import annotations

import hashlib
import os
import sys
from collections.abc import Callable
from numbers import Number
from pathlib import Path
from typing import Any

#: Kernels verified in this process (or being verified), by identity.
_VERIFIED: set[int] = set()


def same(a: Any, b: Any) -> bool:
    """``a`` and ``b`` (numbers, bytes, arrays, nested lists / tuples of them) hold equal values; NaN equals NaN."""
    import numpy as np  # here, not at import: the processes that only stamp the cache (the log writers, the
    # launcher: sitl_common's import runs refresh_cache) start without numpy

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


ROOT = Path(__file__).resolve().parents[1]
#: Where the compiled kernels and everything they compile in live (gcs_scripts/experiments: the batch engine).
KERNEL_SOURCES = ("fc", "simlink", "sitl_common", "mavlean", "gcs_scripts/experiments")
STAMP = "quad_eso_sitl_sources.stamp"


def sources(root: Path = ROOT) -> list[Path]:
    """Every Python source under :data:`KERNEL_SOURCES`, in a fixed order."""
    return [path for top in KERNEL_SOURCES for path in sorted((root / top).rglob("*.py"))]


def source_stamp(root: Path, files: list[Path]) -> str:
    """A digest of ``files`` (their paths below ``root`` and their bytes)."""
    digest = hashlib.blake2b(digest_size=16)
    for path in files:
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _cache_dirs(files: list[Path], cache_dir: str | None) -> list[Path]:
    """The directories numba caches the kernels of ``files`` in: each one's ``__pycache__``, or with
    ``NUMBA_CACHE_DIR`` numba's ``<dir name>_<sha1 of its path>`` there."""
    dirs = sorted({p.parent for p in files})
    if not cache_dir:
        return [d / "__pycache__" for d in dirs]
    return [Path(cache_dir) / f"{d.name}_{hashlib.sha1(str(d).encode()).hexdigest()}" for d in dirs]


def refresh_cache(root: Path = ROOT, *, cache_dir: str | None = None) -> bool:
    """Remove the project's cached kernels (``*.nbi``, ``*.nbc``) if the sources changed since they were
    written (the stamp differs or is missing); returns whether it did. ``cache_dir``: numba's
    ``NUMBA_CACHE_DIR`` (default: the environment's). A cache it cannot write is left alone."""
    cache_dir = os.environ.get("NUMBA_CACHE_DIR") if cache_dir is None else cache_dir
    stamp_dir = Path(cache_dir) if cache_dir else root / "sitl_common" / "__pycache__"
    stamp_file = stamp_dir / STAMP
    files = sources(root)
    stamp = source_stamp(root, files)
    try:
        if stamp_file.read_text(encoding="ascii") == stamp:
            return False
    except OSError:
        pass
    try:
        for d in _cache_dirs(files, cache_dir):
            for cached in [*d.glob("*.nbi"), *d.glob("*.nbc")]:
                cached.unlink(missing_ok=True)
        stamp_dir.mkdir(parents=True, exist_ok=True)
        partial = stamp_file.with_name(f"{STAMP}.{os.getpid()}")
        partial.write_text(stamp, encoding="ascii")
        partial.replace(stamp_file)  # atomic: a process starting beside this one reads the old or the new stamp
    except OSError:
        use_private_cache(stamp)
        return False
    return True


def use_private_cache(stamp: str) -> Path:
    """Point numba's cache (``NUMBA_CACHE_DIR``) at a directory of its own for the sources of digest ``stamp``
    (under ``$XDG_CACHE_HOME``, default ``~/.cache``): where the project's cache cannot be refreshed (a read-only
    install), numba would otherwise fall back to a user-wide cache that nothing drops when a source changes."""
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    where = base / "quad_eso_sitl" / "numba" / stamp
    os.environ["NUMBA_CACHE_DIR"] = str(where)
    numba = sys.modules.get("numba")
    if numba is not None:  # already imported: its configuration is read at import
        numba.core.config.reload_config()
    return where
