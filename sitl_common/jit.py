"""numba's on-disk cache holds today's code: :func:`refresh_cache`.

numba keys a kernel's cache (``cache=True``) on the file that compiles it only. A kernel compiles in the functions
it calls from other modules (``register_jitable`` math, the frame conversions, the wire framing), so after an edit
of one of those a cached kernel would still run yesterday's code. :func:`refresh_cache`, run when ``sitl_common``
is imported (before any kernel loads), keeps a stamp of every kernel source beside the cache; on a mismatch every
cached kernel of the project is removed and compiles afresh (announced: ``sitl_common.startup.notice``). Where it
cannot write the cache (a read-only install), it points numba at a private cache directory named after the
sources' digest (:func:`use_private_cache`), so a cache of other sources is never loaded.

With ``NUMBA_DISABLE_JIT=1`` a kernel is its plain Python source, and nothing is cached.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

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
