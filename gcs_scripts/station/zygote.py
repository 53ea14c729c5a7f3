"""A fork server for the SITL processes: their interpreter, imports and compiled kernels paid once, not per start.

A stack started many times (the ``sitl_vehicle`` fixture: every SITL test; ``sitl paper``: ten flights) would
otherwise pay, per process, the interpreter, the imports of ``fc.app`` or ``simlink.app`` and the load and check
of their numba kernels. The zygote (``python -m gcs_scripts.station.zygote``, as multiprocessing's forkserver or
Android's zygote) is one process with one Python thread (numpy's OpenBLAS pool aside: idle native threads that
pthread_atfork makes fork-safe) that imports both apps by module name, loads their kernels (each app's
``warm_up``: numba's cache, which ``sitl_common.jit.refresh_cache`` keeps to today's sources), then serves a
Unix socket: each request names the app (``fc`` or
``simlink``), its argv, environment, working directory, CPUs and file descriptors (stdin, stdout, stderr and the
ones it passes, ``socket.send_fds``); the zygote forks a child that becomes that process (a new session, the
CPUs, the descriptors at their numbers, the environment, ``sys.argv``) and runs the app's ``main`` as
``python -m APP`` would, then ends with ``os._exit`` (the interpreter's finalization would only decref, and so
copy, every page it shares with the zygote; numba's, llvmlite's and foxglove's exit hooks are skipped). The
socket is bound by the starter and handed over, so a request made while the zygote warms up waits in its
backlog. The zygote answers with the child's pid and a pidfd
(signals reach that process, never a reused pid), reaps the child and reports its exit status on the request's
connection. The child's state is a fresh process's in all but its imports and compiled code: the zygote creates
nothing else before it forks (no flight state, no sockets of its own left open in the child).

The zygote lives as long as its starter: it exits when its stdin (a pipe from the starter) reaches EOF, so a
killed pytest worker or ``sitl paper`` leaves no zygote behind. ``Zygote`` is the starter's side; ``Stack``
(``gcs_scripts.station.launch``) spawns through it when given one, and falls back to exec'd processes (with a
warning) when the zygote cannot serve: it died, failed to start, or the environment asked for differs from its
own in what is read at import (``PYTHON*``, ``NUMBA_*``). ``SITL_ZYGOTE=0`` turns it off where it is the default.

Exit status when the zygote dies while a child runs: the child runs on (as an exec'd one would after its
launcher's death), its exit is seen on the pidfd, and its status, which only its parent could read, is reported
as ``STATUS_LOST``.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import io
import json
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from sitl_common.startup import mark

#: The environment switch: ``0`` (or ``off``, ``no``, ``false``) starts the processes by exec instead.
ENV = "SITL_ZYGOTE"
#: The apps the zygote can become, by the module ``python -m`` runs.
APPS = ("fc", "simlink")
#: Environment variables read while importing (interpreter, numba): a request whose values differ is not served.
IMPORT_TIME_PREFIXES = ("PYTHON", "NUMBA_")
#: Variables not compared: the zygote sets PYTHONUNBUFFERED for itself (its children get the requested
#: environment); PYTHONHASHSEED only seeds str hashing, which nothing fc or simlink computes depends on (the flights
#: are bit for bit at any seed), and dask's multiprocessing sets it in the process that imports it, after which
#: every stack of that process would be exec'd.
OWN_ENV = ("PYTHONUNBUFFERED", "PYTHONHASHSEED")
#: The returncode reported for a child whose zygote died before it did (its status is its parent's to read).
STATUS_LOST = -255
_LEN = struct.Struct("<I")
_MAX_FDS = 16
_MAX_REQUEST = 1 << 20


class ZygoteError(RuntimeError):
    """The zygote cannot serve this request (it died, refused, or never started)."""


def enabled(environ: Mapping[str, str] | None = None) -> bool:
    """Whether ``SITL_ZYGOTE`` leaves the zygote on (unset: on)."""
    value = (os.environ if environ is None else environ).get(ENV, "1").strip().lower()
    return value not in ("0", "off", "no", "false")


def import_env(environ: Mapping[str, str]) -> dict[str, str]:
    """The part of ``environ`` that the zygote's imports already read (``IMPORT_TIME_PREFIXES``)."""
    return {k: v for k, v in environ.items() if k.startswith(IMPORT_TIME_PREFIXES) and k not in OWN_ENV}


# --- the zygote process ------------------------------------------------------------------------------------------


def warm_up() -> None:
    """Import both apps and load every kernel they run: each app's own ``warm_up``, what its process does before
    it answers."""
    for app in APPS:
        importlib.import_module(f"{app}.app")
    importlib.import_module("sitl_common.logwriter")
    from fc import app as fc_app
    from simlink import app as sim_app
    from simlink.config import load_config

    fc_app.warm_up()
    sim_app.warm_up(load_config(None))


def _send_message(sock: socket.socket, message: dict[str, Any], fds: list[int] | None = None) -> None:
    data = json.dumps(message).encode()
    payload = _LEN.pack(len(data)) + data
    if fds:
        socket.send_fds(sock, [payload], fds)
    else:
        sock.sendall(payload)


def _recv_message(sock: socket.socket) -> tuple[dict[str, Any] | None, list[int]]:
    """One length-prefixed JSON message and the descriptors that came with it; ``(None, [])`` at EOF."""
    data, fds, _flags, _addr = socket.recv_fds(sock, _MAX_REQUEST + _LEN.size, _MAX_FDS)
    if not data:
        for fd in fds:
            os.close(fd)
        return None, []
    while len(data) < _LEN.size or len(data) < _LEN.size + _LEN.unpack_from(data)[0]:
        more = sock.recv(_MAX_REQUEST)
        if not more:
            for fd in fds:
                os.close(fd)
            return None, []
        data += more
    (n,) = _LEN.unpack_from(data)
    return json.loads(data[_LEN.size:_LEN.size + n]), fds


@dataclass
class Job:
    """What a forked child becomes: ``python -m APP ARGV...`` (run by :func:`serve`'s caller, at top level)."""

    app: str
    argv: list[str]

    def run(self) -> int:
        """The app's ``main`` as ``python -m APP`` runs it: its return value or ``SystemExit`` is the exit code."""
        mark(f"{'sim' if self.app == 'simlink' else self.app}:start")
        mark(f"{'sim' if self.app == 'simlink' else self.app}:imported")
        main: Callable[[list[str]], int] = importlib.import_module(f"{self.app}.app").main
        return main(self.argv)


class Server:
    """The zygote's loop: accept requests, fork, reap, report exit statuses. One thread."""

    def __init__(self, path: str, listener_fd: int) -> None:
        self.path = path
        self.listener = socket.socket(fileno=listener_fd)  # bound and listening: the starter's (Zygote.start)
        self.wake_r, self.wake_w = socket.socketpair()
        for s in (self.wake_r, self.wake_w):
            s.setblocking(False)
        self.clients: dict[int, socket.socket] = {}
        self.children: dict[int, socket.socket] = {}  # pid -> the connection its status goes to
        self.pid = os.getpid()

    def serve(self) -> Job | None:
        """Serve until stdin reaches EOF; in a forked child, return the :class:`Job` it is to run."""
        signal.signal(signal.SIGCHLD, lambda *_: None)
        old_wakeup = signal.set_wakeup_fd(self.wake_w.fileno(), warn_on_full_buffer=False)
        poller = select.poll()
        poller.register(self.listener, select.POLLIN)
        poller.register(self.wake_r, select.POLLIN)
        poller.register(sys.stdin.fileno(), select.POLLIN)
        try:
            while True:
                for fd, _events in poller.poll():
                    if fd == sys.stdin.fileno():
                        if not os.read(fd, 4096):
                            return None
                    elif fd == self.wake_r.fileno():
                        with contextlib.suppress(BlockingIOError):
                            self.wake_r.recv(4096)
                    elif fd == self.listener.fileno():
                        conn, _ = self.listener.accept()
                        self.clients[conn.fileno()] = conn
                        poller.register(conn, select.POLLIN)
                    elif fd in self.clients:
                        poller.unregister(fd)
                        conn = self.clients.pop(fd)
                        job = self._request(conn)
                        if job is not None:
                            return job
                self._reap()
        finally:
            if os.getpid() == self.pid:
                signal.set_wakeup_fd(old_wakeup)
                self.close()

    def _request(self, conn: socket.socket) -> Job | None:
        try:
            request, fds = _recv_message(conn)
        except (OSError, ValueError) as exc:
            print(f"zygote: bad request: {exc}", file=sys.stderr, flush=True)
            conn.close()
            return None
        if request is None:
            conn.close()
            return None
        try:
            app, argv, targets = request["app"], list(request["argv"]), list(request["fds"])
            if app not in APPS or len(targets) != len(fds) or not all(isinstance(a, str) for a in argv):
                raise ValueError(f"app {app!r} (one of {APPS}), {len(fds)} descriptors for {targets}")
            if threading.active_count() != 1:  # (numpy's OpenBLAS pool: native, idle, fork-safe by pthread_atfork)
                raise ValueError("the zygote runs a second Python thread: it cannot fork safely")
        except (KeyError, TypeError, ValueError) as exc:
            with contextlib.suppress(OSError):
                _send_message(conn, {"error": f"refused: {exc}"})
            for fd in fds:
                os.close(fd)
            conn.close()
            return None
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            conn.close()
            return self._become(request, fds, targets)
        for fd in fds:
            os.close(fd)
        try:
            pidfd = os.pidfd_open(pid)
            try:
                _send_message(conn, {"pid": pid}, [pidfd])
            finally:
                os.close(pidfd)
        except OSError:  # the requester went away: its child runs on (as an exec'd one would), and is reaped
            pass
        self.children[pid] = conn
        return None

    def _become(self, request: dict[str, Any], fds: list[int], targets: list[int]) -> Job:
        """In the forked child: drop the zygote's sockets and handlers (before the descriptors take their numbers:
        a socket object left open would close its number, perhaps a target's, when collected), take the request's
        process set-up."""
        signal.set_wakeup_fd(-1)
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        for s in (self.listener, self.wake_r, self.wake_w, *self.clients.values(), *self.children.values()):
            s.close()
        self.clients.clear()
        self.children.clear()
        os.setsid()
        # Each descriptor to its number: first all above every target, so that no dup2 overwrites one still due.
        floor = max([*targets, *fds, 2]) + 1
        high = [fcntl_dup(fd, floor) for fd in fds]
        for fd in fds:
            os.close(fd)
        for fd, target in zip(high, targets):
            os.dup2(fd, target, inheritable=target > 2)
        for fd in high:
            os.close(fd)
        os.chdir(request["cwd"])
        os.environ.clear()
        os.environ.update(request["env"])
        cpus = request.get("cpus")
        if cpus:
            with contextlib.suppress(OSError):
                os.sched_setaffinity(0, cpus)
        spec = importlib.util.find_spec(f"{request['app']}.__main__")
        sys.argv = [spec.origin if spec is not None and spec.origin else request["app"], *request["argv"]]
        sys.stdin = _reopen(sys.stdin, 0, "r")
        sys.stdout = _reopen(sys.stdout, 1, "w")
        sys.stderr = _reopen(sys.stderr, 2, "w")
        return Job(request["app"], list(request["argv"]))

    def _reap(self) -> None:
        while self.children:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                return
            if pid == 0:
                return
            conn = self.children.pop(pid, None)
            if conn is not None:
                with contextlib.suppress(OSError):
                    _send_message(conn, {"exit": os.waitstatus_to_exitcode(status)})
                conn.close()

    def close(self) -> None:
        for s in (self.listener, self.wake_r, self.wake_w, *self.clients.values(), *self.children.values()):
            s.close()
        with contextlib.suppress(OSError):
            os.unlink(self.path)


def fcntl_dup(fd: int, floor: int) -> int:
    """A duplicate of ``fd`` numbered ``floor`` or above (``F_DUPFD``)."""
    import fcntl

    return fcntl.fcntl(fd, fcntl.F_DUPFD, floor)


def _reopen(stream: IO[str], fd: int, mode: str) -> IO[str]:
    """A text stream on descriptor ``fd`` configured as the interpreter configures its standard streams (line
    buffered where interactive, write-through under ``PYTHONUNBUFFERED``)."""
    with contextlib.suppress(Exception):
        stream.flush()
    unbuffered = bool(os.environ.get("PYTHONUNBUFFERED"))
    raw = io.FileIO(fd, mode, closefd=False)
    interactive = raw.isatty()
    buffered: Any = raw if (unbuffered and mode == "w") else (
        io.BufferedWriter(raw) if mode == "w" else io.BufferedReader(raw))
    errors = "backslashreplace" if fd == 2 else "strict"
    return io.TextIOWrapper(buffered, encoding=getattr(stream, "encoding", None) or "utf-8", errors=errors,
                            line_buffering=interactive or fd == 2, write_through=unbuffered or fd == 2)


def zygote_main(argv: list[str] | None = None) -> int:
    """``python -m gcs_scripts.station.zygote PATH FD``: warm up, then serve the Unix socket
    ``PATH`` listening on the inherited descriptor ``FD`` (requests made while it warms up wait in its backlog)."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2 or not args[1].isdigit():
        print("usage: python -m gcs_scripts.station.zygote SOCKET_PATH LISTENING_FD", file=sys.stderr)
        return 2
    mark("zygote:start")
    server = Server(args[0], int(args[1]))
    warm_up()
    mark("zygote:warm")
    import gc

    # What the children share stays shared: their collections do not touch (copy) these pages. No collection
    # first: after the warm-up it finds ~100 objects to free and costs ~70 ms before the first fork.
    gc.freeze()
    job = server.serve()
    if job is None:
        return 0
    code = job.run()
    # The app is done (its logs finished, its last line written): end here, as a forked multiprocessing child
    # does, instead of the interpreter's finalization, whose decrefs of every inherited object would copy each
    # page shared with the zygote (~0.5 s a process on a loaded machine). What is left to skip: numba's,
    # llvmlite's and foxglove's exit hooks (shutdown flags, no output).
    if threading.active_count() == 1:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


# --- the starter's side -------------------------------------------------------------------------------------------


class ForkedProcess:
    """A process forked by the zygote, with ``subprocess.Popen``'s calls the launcher and tests use: ``pid``,
    ``poll``, ``wait``, ``send_signal``, ``terminate``, ``kill``, ``returncode``, ``stdout``, ``stderr``."""

    def __init__(self, pid: int, pidfd: int, conn: socket.socket, stdout: IO[str] | None,
                 stderr: IO[str] | None) -> None:
        self.pid = pid
        self.args: list[str] = []
        self.returncode: int | None = None
        self.stdout = stdout
        self.stderr = stderr
        self._pidfd = pidfd
        self._conn = conn
        self._lock = threading.Lock()
        self._zygote_lost = False

    def _settle(self, timeout_s: float | None) -> bool:
        """Read the exit status if it comes within ``timeout_s`` (``None``: wait); whether it is known. The
        blocking wait holds no lock (another thread may signal meanwhile) and re-checks in slices."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            with self._lock:
                if self.returncode is not None:
                    return True
                watched = self._pidfd if self._zygote_lost else self._conn.fileno()
                if select.select([watched], [], [], 0.0)[0]:
                    self._take(watched)
                    continue
            remaining = 0.05 if deadline is None else min(0.05, deadline - time.monotonic())
            if remaining <= 0:
                return False
            with contextlib.suppress(OSError, ValueError):  # (closed meanwhile by another thread: re-check)
                select.select([watched], [], [], remaining)

    def _take(self, watched: int) -> None:
        """``watched`` is readable: the status (or the zygote's EOF, or with the zygote lost, the exit)."""
        if self._zygote_lost:  # the pidfd is readable: the process has exited
            self._finish(STATUS_LOST)
            return
        try:
            message, fds = _recv_message(self._conn)
        except (OSError, ValueError):
            message, fds = None, []
        for fd in fds:
            os.close(fd)
        if message is not None and "exit" in message:
            self._finish(int(message["exit"]))
            return
        self._zygote_lost = True  # EOF without a status: the zygote died; the pidfd tells the exit
        print(f"launch: the zygote died while pid {self.pid} ran: its exit status is lost", file=sys.stderr,
              flush=True)

    def _finish(self, code: int) -> None:
        self.returncode = code
        self._conn.close()
        os.close(self._pidfd)

    def poll(self) -> int | None:
        self._settle(0.0)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if not self._settle(timeout):
            raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
        assert self.returncode is not None
        return self.returncode

    def send_signal(self, sig: int) -> None:
        with self._lock:
            if self.returncode is None:
                with contextlib.suppress(ProcessLookupError):
                    signal.pidfd_send_signal(self._pidfd, sig)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class PendingFork:
    """A request sent to the zygote: :meth:`result` is the forked process once the zygote has forked it."""

    def __init__(self, zygote: Zygote, conn: socket.socket, out_r: int, err_r: int, args: list[str]) -> None:
        self.zygote, self.conn, self.out_r, self.err_r, self.args = zygote, conn, out_r, err_r, args

    def result(self, timeout_s: float) -> ForkedProcess:
        """The forked process (its pid and pidfd from the zygote's answer, within ``timeout_s``); ``ZygoteError``
        if the zygote refused, died or did not answer."""
        self.conn.settimeout(timeout_s)
        try:
            reply, fds = _recv_message(self.conn)
        except (OSError, ValueError) as exc:
            reply, fds = {"error": f"does not answer: {exc}"}, []
        if reply is None or "pid" not in reply or len(fds) != 1:
            for fd in (*fds, self.out_r, self.err_r):
                os.close(fd)
            self.conn.close()
            why = "closed the connection" if reply is None else reply.get("error", "answered without a pid")
            if reply is None or why.startswith("does not answer"):
                self.zygote.failed = f"the zygote {why}"
            raise ZygoteError(f"the zygote {why}")
        stdout = open(self.out_r, encoding="utf-8", errors="replace", buffering=1)  # noqa: SIM115 (its stream)
        stderr = open(self.err_r, encoding="utf-8", errors="replace", buffering=1)  # noqa: SIM115
        self.conn.settimeout(None)
        proc = ForkedProcess(int(reply["pid"]), fds[0], self.conn, stdout, stderr)
        proc.args = self.args
        return proc


class Zygote:
    """The starter's handle on one zygote process: ``start`` it (it warms up meanwhile), ``spawn`` through it,
    ``close`` it. Usable from any thread; one per pytest worker or ``sitl paper`` run (its pool's workers reach it
    by ``path``, :meth:`attach`)."""

    def __init__(self) -> None:
        self.proc: subprocess.Popen[str] | None = None
        self.path: str | None = None
        self.env: dict[str, str] = {}
        self.failed: str | None = None
        self._dir: tempfile.TemporaryDirectory[str] | None = None
        self._lock = threading.Lock()
        self._warned = False

    def warn(self, text: str) -> None:
        """Say ``text`` on stderr, the first time only (a fallback to exec is announced once per zygote)."""
        if not self._warned:
            self._warned = True
            print(text, file=sys.stderr, flush=True)

    def start(self) -> Zygote:
        """Start the zygote process (not waiting for it: it imports and loads kernels while the caller works)."""
        with self._lock:
            if self.proc is not None or self.path is not None:
                return self
            self._dir = tempfile.TemporaryDirectory(prefix="sitl-zygote-")  # mode 0700: this user's only
            path = str(Path(self._dir.name) / "socket")
            self.env = {**os.environ, "PYTHONUNBUFFERED": "1"}
            # Bound and listening here, so that the path is there from now on: a request (from this process or
            # one it attached) waits in the backlog while the zygote warms up, and fails once it has died.
            listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                listener.bind(path)
                listener.listen(64)
                mark("zygote:spawn")
                self.proc = subprocess.Popen(
                    [sys.executable, "-m", "gcs_scripts.station.zygote", path, str(listener.fileno())],
                    stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=None, text=True, env=self.env,
                    start_new_session=True, pass_fds=(listener.fileno(),))
            finally:
                listener.close()  # the zygote's copy is the one that serves
            self.path = path
        return self

    def shared(self) -> tuple[str, dict[str, str]]:
        """What another process needs to :meth:`attach` to this zygote."""
        assert self.path is not None
        return self.path, self.env

    @classmethod
    def attach(cls, path: str, env: Mapping[str, str]) -> Zygote:
        """A handle on the zygote another process started (``shared``): its requests go to the same socket."""
        z = cls()
        z.path, z.env = path, dict(env)
        return z

    def serves(self, env: Mapping[str, str]) -> bool:
        """Whether a child with environment ``env`` would import as the zygote did (``IMPORT_TIME_PREFIXES``)."""
        return self.failed is None and import_env(env) == import_env(self.env)

    def request(self, app: str, argv: list[str], *, env: Mapping[str, str], pass_fds: tuple[int, ...] = (),
                timeout_s: float = 300.0) -> PendingFork:
        """Ask for ``python -m APP ARGV`` forked with ``env``, this process's working directory, CPUs and stdin,
        stdout and stderr to new pipes (text, line by line, as ``Popen(stdout=PIPE, stderr=PIPE, text=True)``),
        and ``pass_fds`` at their numbers; the fork itself is :meth:`PendingFork.result`'s (a zygote still warming
        up serves the request once warm: the caller works meanwhile). ``ZygoteError`` if the zygote cannot (the
        caller then execs)."""
        if not self.serves(env):
            raise ZygoteError(self.failed or "the environment differs from the zygote's in what imports read")
        if self.proc is not None and self.proc.poll() is not None:
            self.failed = f"the zygote exited with {self.proc.returncode}"
            raise ZygoteError(self.failed)
        assert self.path is not None
        try:
            os.fstat(0)
            stdin = 0
        except OSError:  # no stdin here: the child's reads /dev/null
            stdin = os.open(os.devnull, os.O_RDONLY)
        out_r, out_w = os.pipe()
        err_r, err_w = os.pipe()
        conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        conn.settimeout(timeout_s)
        try:
            conn.connect(self.path)
            request = {"app": app, "argv": argv, "env": dict(env), "cwd": os.getcwd(),
                       "cpus": sorted(os.sched_getaffinity(0)), "fds": [0, 1, 2, *pass_fds]}
            _send_message(conn, request, [stdin, out_w, err_w, *pass_fds])
        except (OSError, ValueError) as exc:
            conn.close()
            for fd in (out_r, err_r):
                os.close(fd)
            self.failed = f"the zygote does not answer: {exc}"
            raise ZygoteError(self.failed) from None
        finally:
            for fd in (out_w, err_w, *([stdin] if stdin else [])):
                with contextlib.suppress(OSError):
                    os.close(fd)
        return PendingFork(self, conn, out_r, err_r, [sys.executable, "-m", app, *argv])

    def _stop_proc(self) -> None:
        if self.proc is None:
            return
        if self.proc.stdin is not None:
            with contextlib.suppress(OSError):
                self.proc.stdin.close()  # EOF: the zygote returns from its loop
        try:
            self.proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=5.0)

    def close(self) -> None:
        """Stop the zygote (its running children run on: each belongs to its Stack) and remove its socket."""
        with self._lock:
            self._stop_proc()
            self.proc = None
            if self._dir is not None:
                self._dir.cleanup()
                self._dir = None
            self.failed = self.failed or "closed"


_PROCESS: list[Zygote] = []  # this process's own, once process_zygote has started it


def process_zygote() -> Zygote | None:
    """This process's zygote, started on the first call (it lives until this process exits: its lifeline is
    this process's end of its stdin), or ``None`` with ``SITL_ZYGOTE=0``: for runners that fly many stacks
    without a session of their own (a campaign's workers)."""
    if not enabled():
        return None
    if not _PROCESS:
        _PROCESS.append(Zygote().start())
    return _PROCESS[0]


if __name__ == "__main__":
    raise SystemExit(zygote_main())
