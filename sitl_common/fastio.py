"""libc's socket calls from compiled (numba) loops: the lockstep processes' steady loops as one compiled call.

A compiled loop (``fc.fastloop``; simlink's serve loop takes the same design) waits, receives and sends through
libc itself: the function addresses are passed in an array (:func:`libc_functions`, ``F_*``) and called by the
small llvmlite intrinsics below, so the compiled code holds no address and numba caches it. The helpers
(``njit(nogil)``) are what such a loop needs around them: ``time.monotonic``'s clock read as CPython reads it,
``errno``, ``ppoll`` on a few descriptors with a float timeout, ``recvfrom`` / ``sendto`` retried on EINTR as
CPython retries them (PEP 475), ``sched_yield``, and an IPv4 ``sockaddr_in`` built and compared as bytes.

Math and models do not import this module; it is the process shells' (sockets are theirs).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math
import socket
import struct
import sys

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

EAGAIN = 11
EINTR = 4
MSG_DONTWAIT = 0x40
CLOCK_MONOTONIC = 1
POLLIN = 1
#: The libc functions (addresses in the array ``libc_functions`` returns).
F_RECVFROM, F_SENDTO, F_PPOLL, F_CLOCK, F_YIELD, F_ERRNO, F_SIZE = range(7)
_NAMES = ("recvfrom", "sendto", "ppoll", "clock_gettime", "sched_yield", "__errno_location")
#: A sockaddr buffer's bytes (sockaddr_storage).
SOCKADDR_BYTES = 128
#: ``ts``: the timespec scratch the helpers take (``now``: [0:2], ``ppoll``'s timeout: [2:4]).
TS_SIZE = 4


def _ccall(nargs: int, ret_bits: int):  # type: ignore[no-untyped-def]
    """An intrinsic ``f(addr, a0, ..., a{nargs-1})``: the C function at ``addr`` with integer (or pointer)
    arguments passed as 64-bit integers, its ``ret_bits``-bit integer result sign-extended to int64."""

    def typer(typingctx, addr, *args):  # type: ignore[no-untyped-def]
        if len(args) != nargs or not all(isinstance(a, types.Integer) for a in (addr, *args)):
            return None
        sig = types.int64(types.int64, *([types.int64] * nargs))

        def codegen(context, builder, signature, llargs):  # type: ignore[no-untyped-def]
            i64 = ir.IntType(64)
            vals = [context.cast(builder, v, t, types.int64) for v, t in zip(llargs, (addr, *args))]
            fnty = ir.FunctionType(ir.IntType(ret_bits), [i64] * nargs)
            fn = builder.inttoptr(vals[0], fnty.as_pointer())
            res = builder.call(fn, vals[1:])
            return builder.sext(res, i64) if ret_bits < 64 else res

        return sig, codegen

    params = ", ".join(["addr"] + [f"a{k}" for k in range(nargs)])
    ns: dict = {"typer": typer}
    exec(f"def call(typingctx, {params}):\n    return typer(typingctx, {params})", ns)  # fixed arity for numba
    return intrinsic(ns["call"])


call0_32 = _ccall(0, 32)  # sched_yield
call0_64 = _ccall(0, 64)  # __errno_location
call2_32 = _ccall(2, 32)  # clock_gettime
call4_32 = _ccall(4, 32)  # ppoll
call6_64 = _ccall(6, 64)  # recvfrom, sendto


@intrinsic
def load_i32(typingctx, addr):  # type: ignore[no-untyped-def]
    """The int32 at address ``addr`` (errno), sign-extended."""
    if not isinstance(addr, types.Integer):
        return None

    def codegen(context, builder, signature, llargs):  # type: ignore[no-untyped-def]
        v = context.cast(builder, llargs[0], addr, types.int64)
        ptr = builder.inttoptr(v, ir.IntType(32).as_pointer())
        return builder.sext(builder.load(ptr), ir.IntType(64))

    return types.int64(addr), codegen


def libc_functions() -> np.ndarray | None:
    """The libc addresses the helpers call (``F_*``), or None where there is no such libc (not Linux)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return np.array([ctypes.cast(getattr(libc, n), ctypes.c_void_p).value for n in _NAMES], dtype=np.int64)
    except (OSError, AttributeError, TypeError):
        return None


@numba.njit(cache=True, nogil=True)
def now(fns, ts):
    """``time.monotonic()``: the same clock, converted to seconds as CPython converts it
    (``_PyTime_AsSecondsDouble``), so compiled and Python loops read the same instants."""
    call2_32(fns[F_CLOCK], CLOCK_MONOTONIC, ts.ctypes.data)
    ns = ts[0] * 1_000_000_000 + ts[1]
    if ns % 1_000_000_000 == 0:
        return float(ns // 1_000_000_000)
    return float(ns) / 1e9


@numba.njit(cache=True, nogil=True)
def errno(fns):
    return load_i32(call0_64(fns[F_ERRNO]))


@numba.njit(cache=True, nogil=True)
def sched_yield(fns):
    call0_32(fns[F_YIELD])


@numba.njit(cache=True, nogil=True)
def ppoll(fns, pfd, ts, wait_s):
    """``ppoll`` on the ``pfd.shape[0]`` descriptors of ``pfd`` (one ``struct pollfd`` per int64: fd, events;
    revents cleared first) for ``wait_s`` seconds (>= 0, at most 1e9); returns a bit mask of the descriptors
    with revents (bit k: ``pfd[k]``), 0 on a timeout, a signal or an error."""
    nfds = pfd.shape[0]
    for k in range(nfds):
        pfd[k] &= 0xFFFFFFFFFFFF  # the revents are the upper 16 bits of each 8-byte pollfd
    if wait_s > 1e9:  # (a timespec's seconds in an int64; ppoll refuses a negative one)
        wait_s = 1e9
    sec = math.floor(wait_s)
    ts[2] = np.int64(sec)
    ts[3] = np.int64((wait_s - sec) * 1e9)
    if ts[3] > 999_999_999:
        ts[3] = 999_999_999
    r = call4_32(fns[F_PPOLL], pfd.ctypes.data, nfds, ts[2:].ctypes.data, 0)
    if r <= 0:
        return 0
    mask = 0
    for k in range(nfds):
        if (pfd[k] >> 48) & 0xFFFF:
            mask |= 1 << k
    return mask


@numba.njit(cache=True, nogil=True)
def recvfrom(fns, fd, buf, src, src_len):
    """A non-blocking ``recvfrom`` into ``buf`` (uint8), the sender's sockaddr into ``src`` (its length in
    ``src_len[0]``), retried on EINTR; the datagram's length, or ``-errno``."""
    while True:
        src_len[0] = SOCKADDR_BYTES
        n = call6_64(fns[F_RECVFROM], fd, buf.ctypes.data, buf.shape[0], MSG_DONTWAIT, src.ctypes.data,
                     src_len.ctypes.data)
        if n >= 0:
            return n
        e = errno(fns)
        if e != EINTR:
            return -e


@numba.njit(cache=True, nogil=True)
def sendto(fns, fd, buf, n, dest, dest_len):
    """``sendto`` of ``buf[:n]`` to the sockaddr ``dest[:dest_len]``, retried on EINTR; n, or ``-errno``."""
    while True:
        r = call6_64(fns[F_SENDTO], fd, buf.ctypes.data, n, 0, dest.ctypes.data, dest_len)
        if r >= 0:
            return r
        e = errno(fns)
        if e != EINTR:
            return -e


@numba.njit(cache=True, nogil=True)
def same_inet(src, src_len, peer):
    """Whether the sockaddr ``src[:src_len]`` is the IPv4 address ``peer`` (family, port, address)."""
    if src_len != 16:
        return False
    for k in range(8):  # noqa: SIM110 - compiled: a loop, no generator
        if src[k] != peer[k]:
            return False
    return True


def inet_sockaddr(addr: tuple[str, int]) -> np.ndarray:
    """``(host, port)`` (a dotted IPv4 address) as the 16 bytes of a ``sockaddr_in``; raises ``OSError``."""
    raw = struct.pack("=H", socket.AF_INET) + struct.pack(">H", addr[1]) + socket.inet_aton(addr[0]) + bytes(8)
    out = np.zeros(SOCKADDR_BYTES, dtype=np.uint8)
    out[:16] = np.frombuffer(raw, dtype=np.uint8)
    return out


def inet_address(src: np.ndarray, src_len: int) -> tuple[str, int]:
    """A ``sockaddr_in``'s ``(host, port)``, as Python's ``recvfrom`` gives it."""
    raw = src[:src_len].tobytes()
    return socket.inet_ntoa(raw[4:8]), int.from_bytes(raw[2:4], "big")


def pollfds(fds: list[int]) -> np.ndarray:
    """``struct pollfd`` for each fd (POLLIN), one per int64, for :func:`ppoll`."""
    pfd = np.zeros(len(fds), dtype=np.int64)
    pfd.view(np.int32)[0::2] = fds
    pfd.view(np.int16)[2::4] = POLLIN
    return pfd
