"""Start-up timestamps for ``bench/bench_startup.py``, and the cold-cache notice.

With ``SITL_STARTUP_TRACE`` naming a file, ``mark(event)`` appends one line ``PID EVENT UNIX_NS CPU_NS`` to it
(``CPU_NS``: the CPU time, user and system, the process has used so far; one ``write`` of an ``O_APPEND``
descriptor: the lines of concurrent processes do not interleave); without it,
``mark`` returns at once. The processes mark their start (before their imports), their imports, each kernel
loaded and the moment they answer; the launcher and the GCS side mark spawn, connect, arm, flight and stop.
Only start-up and stop are marked, never the lockstep loop.
"""

from __future__ import annotations

import os
import sys
import time

TRACE_ENV = "SITL_STARTUP_TRACE"


def mark(event: str) -> None:
    """Append ``PID EVENT UNIX_NS CPU_NS`` to ``$SITL_STARTUP_TRACE`` (nothing without it). ``event``: no
    whitespace."""
    path = os.environ.get(TRACE_ENV)
    if not path:
        return
    line = f"{os.getpid()} {event} {time.time_ns()} {time.process_time_ns()}\n".encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, line)
    finally:
        os.close(fd)


def cache_missing(*modules: object) -> bool:
    """Whether numba's cache lacks a current entry for one of the cached kernels (``njit(cache=True)``) that
    ``modules`` define: a cold start (fresh clone, empty ``NUMBA_CACHE_DIR``) or an edited source, whose kernels
    compile on first use. Reads each kernel's cache index only (numba's own check of its source stamp)."""
    from numba.core.dispatcher import Dispatcher

    for module in modules:
        for value in vars(module).values():
            cache = getattr(value, "_cache", None) if isinstance(value, Dispatcher) else None
            index = getattr(getattr(cache, "_cache_file", None), "_load_index", None)
            if index is not None and not index():
                return True
    return False


def notice(process: str, *modules: object) -> None:
    """On a cold numba cache for ``modules``, say on stderr that the kernels compile now (once)."""
    if cache_missing(*modules):
        print(f"{process}: compiling the flight kernels (numba), once: ~40 s on a 2-core machine; later starts "
              "load them from the cache", file=sys.stderr, flush=True)
