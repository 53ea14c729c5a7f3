"""fc's steady run loop as one compiled call: wait on the plant socket, run the exchange kernel, reply, log, again.

While the exchange kernel (``fc.exchange``) flies steady exchanges, ``FlightController.run`` hands its loop over
to :meth:`PlantLoop.step`: one numba call (``nogil``) that does what the Python loop and ``_on_plant_received``
do per exchange, with the syscalls made through libc (``sitl_common.fastio``: function addresses passed in an
array, so numba caches the code):

- the wait, as ``run``'s: while the plant was the one ready, up to ``PLANT_BURST`` datagrams read without a
  poll (``MSG_DONTWAIT``; ``plant_early_reads``), else the bounded busy-poll of the spin window when not pinned
  (``ppoll`` with a zero timeout, ``sched_yield``), then ``ppoll`` on the plant, GCS, API and wake-up sockets
  until the housekeeping deadline (``clock_gettime(CLOCK_MONOTONIC)``: ``time.monotonic``, fc's ``_wall``);
- a datagram from simlink's address (its ``sockaddr_in`` compared byte for byte) goes to the kernel
  (``fc.exchange._exchange_compiled``, called from the compiled code: no dispatch), and for an exchange it took:
  ``_last_state_wall``, ``sendto`` of the reply (``send_errors``), the ``/fc/tick`` record appended to a
  preallocated buffer as the log writer's pipe carries it (handed over with ``write_packed`` when the call
  returns, before anything else is logged), the spin window's ``_fast_plant`` / ``_spin_until`` /
  ``_replied_wall``;

and returns to Python, everything it changed written back, whenever anything else is to be done: a datagram the
kernel declines or from another address (``R_PLANT``: Python's ``_on_plant_datagram`` takes it), an exchange
whose code asks for Python (``DUE``, ``LANDED_NOW``: ``R_PLANT``, ``_fx_events``), a GCS, API or wake-up socket
readable (``R_FDS``), the housekeeping deadline (``R_HOUSEKEEPING``), and, after ``BUDGET`` exchanges or once
the log's room is reached, at the end of an iteration (``R_YIELD``: the stop flag, the log's flush). The order
of everything (what is read, sent and logged, and when the wall clock is read) is the Python loop's;
``tests/unit/test_fastloop.py`` holds a controller on this loop to one on the Python loop over real sockets.

The loop runs only where it can be the Python loop: Linux's libc, little-endian, the fast path on, the wall clock
``time.monotonic`` (tests that inject a clock keep the Python loop), an IPv4 simlink address, a log that flushes
by size (no live view), no parameter list being streamed (``ParamServer.pump`` is wall-paced).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numba
import numpy as np

from fc import exchange as fx
from sitl_common import fastio as fio

if TYPE_CHECKING:
    import socket

#: Return codes of ``_loop``.
R_YIELD = 0  # an iteration finished after BUDGET exchanges or with the log's room reached: Python's loop goes on
R_PLANT = 1  # a plant datagram for Python: st[I_RET] < 0 the general path's, else _fx_events(st[I_RET])
R_FDS = 2  # GCS / API / wake-up sockets readable (st[I_EVENTS]: bit 0 GCS, 1 API, 2 wake-up)
R_HOUSEKEEPING = 3  # the wall clock (sf[F_NOW]) reached the housekeeping deadline
#: Exchanges per call before the loop returns (R_YIELD): a stop flag is seen within this many.
BUDGET = 128
#: ``fc.app``'s (both loops'): the plant datagrams read in a row without a poll, the busy-poll window (wall, s).
PLANT_BURST = 4
SPIN_S = 0.0005

# The loop's integers (st, int64).
I_PLANT_FD = 0
I_UNPOLLED = 1  # run's ``unpolled`` (in / out)
I_MAY_SPIN = 2  # not pinned: the spin window's bookkeeping
I_FAST_PLANT = 3  # _fast_plant (in / out)
I_LOG = 4  # 1: append the /fc/tick records
I_LOG_USED = 5  # bytes appended in this call
I_LOG_ROOM = 6  # the log's room (return once reached)
I_RECORDS = 7  # records appended in this call
I_EARLY_READS = 8  # plant datagrams read without a poll in this call
I_SEND_ERRORS = 9
I_NBYTES = 10  # R_PLANT: the datagram's length (in u8[:U8_DATA_BYTES])
I_RET = 11  # R_PLANT: the kernel's code (-1: declined or not simlink's)
I_SRC_LEN = 12  # the last datagram's sockaddr length
I_EVENTS = 13  # R_PLANT / R_FDS: the other sockets readable at the poll (bit 0 GCS, 1 API, 2 wake-up)
I_TAKEN = 14  # exchanges the kernel took in this call (_fx_dirty)
I_BUDGET = 15  # exchanges before R_YIELD
I_SIZE = 16  # (st[I_SIZE] is recvfrom's socklen_t)
# Its floats (sf, float64): wall-clock readings and deadlines, time.monotonic's seconds.
F_NOW = 0  # run's ``now`` (in / out)
F_NEXT_HK = 1  # _next_housekeeping
F_SPIN_UNTIL = 2  # (in / out)
F_REPLIED = 3  # _replied_wall (in / out)
F_LAST_STATE = 4  # _last_state_wall (in / out)
F_RX_NOW = 5  # R_PLANT with a code: the wall reading at the exchange (_on_plant_received's ``now``)
F_SIZE = 6
#: The records' buffer: a call appends while less than its room is used (the log's room, at most
#: LOG_BUFFER - one record: a call ending at a full buffer only hands the records over, the writer flushes later).
LOG_BUFFER = 32 * 1024

_kernel = fx._exchange_compiled
_OUT = fx.U8_OUT
_LOG = fx.U8_LOG
_REC = fx.LOG_RECORD_BYTES
_ASKS = fx.LANDED_NOW | fx.DUE


@numba.njit(cache=True, nogil=True)
def _take(u8, c, st, sf, fns, n, src, peer, logbuf, ts):
    """``_on_plant_received`` of the datagram ``u8[:n]`` from ``src``: True when Python is to finish it."""
    st[I_NBYTES] = n
    st[I_RET] = -1
    if not fio.same_inet(src, st[I_SRC_LEN], peer):
        return True
    ret = _kernel(u8, n, c)
    st[I_RET] = ret
    if ret < 0:
        return True
    st[I_TAKEN] += 1
    now = fio.now(fns, ts)
    sf[F_LAST_STATE] = now
    sf[F_RX_NOW] = now
    if fio.sendto(fns, st[I_PLANT_FD], u8[_OUT:], (ret >> 4) & 0xFF, peer, 16) < 0:
        st[I_SEND_ERRORS] += 1
    if ret & fx.LOGGED and st[I_LOG] != 0:
        pos = st[I_LOG_USED]
        for k in range(_REC):
            logbuf[pos + k] = u8[_LOG + k]
        st[I_LOG_USED] = pos + _REC
        st[I_RECORDS] += 1
    if ret & _ASKS:
        return True
    if st[I_MAY_SPIN] != 0:
        fast = now - sf[F_REPLIED] < SPIN_S
        st[I_FAST_PLANT] = 1 if fast else 0
        now = fio.now(fns, ts)
        sf[F_SPIN_UNTIL] = now + SPIN_S if fast else 0.0
        sf[F_REPLIED] = now
    return False


@numba.njit(cache=True, nogil=True)
def _loop(u8, c, st, sf, fns, pfd, src, peer, logbuf, ts):
    """``run``'s loop from its iteration's start until something is Python's (module docstring); ``R_*``.
    ``u8`` / ``c``: the kernel's arrays; ``st`` / ``sf``: the loop's state (``I_*``, ``F_*``); ``pfd``: the
    plant, GCS, API (and wake-up) pollfds; ``src`` / ``peer``: sockaddr buffers; ``logbuf``: records; ``ts``:
    timespec scratch."""
    fd = st[I_PLANT_FD]
    rx = u8[:fx.U8_DATA_BYTES]
    src_len = st[I_SIZE:I_SIZE + 1]
    exchanges = 0
    while True:
        unpolled = st[I_UNPOLLED]
        if unpolled != 0 and unpolled < PLANT_BURST:
            n = fio.recvfrom(fns, fd, rx, src, src_len)
            if n < 0:  # nothing queued (or an error): the poll below tells
                st[I_UNPOLLED] = 0
            else:
                st[I_UNPOLLED] = unpolled + 1
                st[I_EARLY_READS] += 1
                st[I_SRC_LEN] = src_len[0]
                st[I_EVENTS] = 0
                if _take(u8, c, st, sf, fns, n, src, peer, logbuf, ts):
                    return R_PLANT
                exchanges += 1
                now = fio.now(fns, ts)
                sf[F_NOW] = now
                if now >= sf[F_NEXT_HK]:
                    return R_HOUSEKEEPING
                if exchanges >= st[I_BUDGET] or (st[I_LOG] != 0 and st[I_LOG_USED] >= st[I_LOG_ROOM]):
                    return R_YIELD
                continue
        st[I_UNPOLLED] = 0
        now = sf[F_NOW]
        timeout = sf[F_NEXT_HK] - now
        mask = 0
        spin_until = sf[F_SPIN_UNTIL]
        if spin_until > now:
            # The plant has been answering within the spin window: poll without sleeping for a moment (bounded,
            # yielding the core).
            mask = fio.ppoll(fns, pfd, ts, 0.0)
            while mask == 0 and fio.now(fns, ts) < spin_until:
                fio.sched_yield(fns)
                mask = fio.ppoll(fns, pfd, ts, 0.0)
            sf[F_SPIN_UNTIL] = 0.0
        if mask == 0:
            mask = fio.ppoll(fns, pfd, ts, timeout if timeout > 0.0 else 0.0)
        took = False
        if mask & 1:
            st[I_UNPOLLED] = 1
            n = fio.recvfrom(fns, fd, rx, src, src_len)
            if n >= 0:
                st[I_SRC_LEN] = src_len[0]
                st[I_EVENTS] = mask >> 1
                if _take(u8, c, st, sf, fns, n, src, peer, logbuf, ts):
                    return R_PLANT
                took = True
                exchanges += 1
        if mask >> 1:
            st[I_EVENTS] = mask >> 1
            return R_FDS
        now = fio.now(fns, ts)
        sf[F_NOW] = now
        if now >= sf[F_NEXT_HK]:
            return R_HOUSEKEEPING
        if took and (exchanges >= st[I_BUDGET] or (st[I_LOG] != 0 and st[I_LOG_USED] >= st[I_LOG_ROOM])):
            return R_YIELD


class PlantLoop:
    """The compiled loop's buffers for one FlightController (its plant, GCS, API and wake-up sockets)."""

    __slots__ = ("_fns", "_handlers", "_logbuf", "_pfd", "_src", "_ts", "calls", "peer", "sf", "st")

    def __init__(self, *, plant: socket.socket, others: list[socket.socket], sim: tuple[str, int],
                 fns: np.ndarray, handlers: Sequence[Callable[[], None]] = ()) -> None:
        """``others``: the GCS, API (and wake-up) sockets, in ``run``'s order, ``handlers`` what serves each when
        it is readable; ``sim``: simlink's address. :func:`warm_up` first."""
        self._fns = fns
        self._handlers = tuple(handlers)
        self.st = np.zeros(I_SIZE + 1, dtype=np.int64)
        self.st[I_PLANT_FD] = plant.fileno()
        self.st[I_BUDGET] = BUDGET
        self.sf = np.zeros(F_SIZE)
        self._pfd = fio.pollfds([plant.fileno()] + [s.fileno() for s in others])
        self._src = np.zeros(fio.SOCKADDR_BYTES, dtype=np.uint8)
        self.peer = fio.inet_sockaddr(sim)
        self._logbuf = np.zeros(LOG_BUFFER, dtype=np.uint8)
        self._ts = np.zeros(fio.TS_SIZE, dtype=np.int64)
        self.calls = 0  # compiled calls made (tests: the loop ran)

    def source(self) -> tuple[str, int]:
        """The sender of the datagram ``R_PLANT`` left in the receive buffer, as ``recvfrom`` gives it."""
        return fio.inet_address(self._src, int(self.st[I_SRC_LEN]))

    def step(self, fcn: Any, now: float, unpolled: int) -> tuple[float, int] | None:
        """One compiled call for ``FlightController`` ``fcn`` from the start of a ``run`` iteration (``now``,
        ``unpolled``: run's), then what Python is to do before the next iteration; returns run's
        ``(now, unpolled)``, or None when the loop cannot run now (the log's buffer is full: a Python iteration
        flushes it)."""
        st, sf = self.st, self.sf
        log = fcn.log
        if log is not None:
            room = log.packed_room()
            if room <= 0:
                return None
            st[I_LOG] = 1
            st[I_LOG_ROOM] = room if room <= LOG_BUFFER - _REC else LOG_BUFFER - _REC
        else:
            st[I_LOG] = 0
        st[I_LOG_USED] = st[I_RECORDS] = st[I_EARLY_READS] = st[I_SEND_ERRORS] = st[I_TAKEN] = 0
        st[I_UNPOLLED] = unpolled
        st[I_MAY_SPIN] = fcn._may_spin
        st[I_FAST_PLANT] = fcn._fast_plant
        sf[F_NOW] = now
        sf[F_NEXT_HK] = fcn._next_housekeeping
        sf[F_SPIN_UNTIL] = fcn._spin_until
        sf[F_REPLIED] = fcn._replied_wall
        sf[F_LAST_STATE] = fcn._last_state_wall
        self.calls += 1
        try:
            ret = _loop(fcn._fx_u8, fcn._fx_c, st, sf, self._fns, self._pfd, self._src, self.peer, self._logbuf,
                        self._ts)
        except ArithmeticError:  # the kernel's frame conversion divided by zero: the general path counts it
            ret = R_PLANT
            st[I_RET] = -1
        fcn._spin_until = float(sf[F_SPIN_UNTIL])
        fcn._replied_wall = float(sf[F_REPLIED])
        fcn._last_state_wall = float(sf[F_LAST_STATE])
        fcn._fast_plant = bool(st[I_FAST_PLANT])
        fcn.plant_early_reads += int(st[I_EARLY_READS])
        fcn.plant.send_errors += int(st[I_SEND_ERRORS])
        if st[I_TAKEN]:
            fcn._fx_dirty = True  # (fast_exchanges: the kernel's count, added up at _fx_sync)
        records = int(st[I_RECORDS])
        if records:
            log.tick_packed(memoryview(self._logbuf)[:int(st[I_LOG_USED])], records)
        unpolled = int(st[I_UNPOLLED])
        now = float(sf[F_NOW])
        if ret == R_YIELD:
            return now, unpolled
        if ret == R_HOUSEKEEPING:
            fcn._housekeeping(now)
            return now, unpolled
        if ret == R_PLANT:
            try:
                self._finish(fcn)
            except Exception:  # a bug must not take the vehicle down with it: report, count, go on
                fcn.out.internal_error()
        events = int(st[I_EVENTS])
        for k, handler in enumerate(self._handlers):
            if events >> k & 1:
                try:
                    handler()
                except Exception:  # as run's loop: report, count, go on
                    fcn.out.internal_error()
        now = fcn._wall()
        if now >= fcn._next_housekeeping:
            fcn._housekeeping(now)
        return now, unpolled

    def _finish(self, fcn: Any) -> None:
        """``_on_plant_received``'s part of the datagram ``R_PLANT`` returned that is Python's."""
        ret = int(self.st[I_RET])
        if ret < 0:
            n = int(self.st[I_NBYTES])
            fcn._on_plant_datagram(fcn._fx_data[:n].tobytes(), self.source())
            return
        fcn._fx_events(ret)
        if fcn._may_spin:
            fcn._fast_plant = float(self.sf[F_RX_NOW]) - fcn._replied_wall < SPIN_S
            now = fcn._wall()
            fcn._spin_until = now + SPIN_S if fcn._fast_plant else 0.0
            fcn._replied_wall = now


_verified = False


def available() -> np.ndarray | None:
    """libc's functions for the loop where it can run (``fastio.libc_functions``), else None."""
    return fio.libc_functions()


def warm_up() -> None:
    """``verify`` once per process (compiles the loop, or loads it from numba's cache, before the first
    exchange)."""
    if not _verified:
        verify()


def verify() -> None:
    """``_loop`` compiles the exchange kernel in, but numba keys its cache on this module only: the compiled
    loop must agree, over real loopback sockets, with the verified kernel (``fc.exchange.warm_up``) on a
    probe, or it is compiled afresh; if still not, refuse."""
    global _verified
    _verified = True
    fns = fio.libc_functions()
    if fns is None:
        return
    fx.warm_up()
    for attempt in range(2):
        if _probe(fns):
            return
        if attempt == 0:
            _loop.recompile()
            _take.recompile()
    raise RuntimeError("fc.fastloop: the compiled loop disagrees with the exchange kernel it runs")


def _probe_buffers() -> tuple[np.ndarray, np.ndarray]:
    """Kernel arrays of an armed OFFBOARD flight (positions streamed, interpolated; all loops due at times)."""
    from fc.control import kernel as ck

    b = fx.Buffers()
    c = np.zeros(fx.C_SIZE)
    c[fx.C_S:fx.C_P] = np.linspace(-0.2, 0.3, ck.S_SIZE)
    p = c[fx.C_P:fx.C_IO]
    p[:] = np.linspace(0.5, 2.0, ck.P_SIZE)
    p[ck.P_FEEDFORWARD] = p[ck.P_ESO_ON] = 1.0
    p[ck.P_FILTERED] = 0.0
    p[ck.P_DELTA:ck.P_DELTA + 6] = 0.01
    fi, f64 = b.fi, b.f64
    fi[fx.FI_MODE] = fx.MODE_OFFBOARD
    fi[fx.FI_LAST_T] = 1000
    fi[fx.FI_DUE] = 7000
    fi[fx.FI_SEQ] = 254
    fi[fx.FI_SYSID], fi[fx.FI_COMPID] = 1, 1
    fi[fx.FI_T_ARM] = 1000
    fi[fx.FI_POS_PERIOD], fi[fx.FI_ATT_PERIOD], fi[fx.FI_OBS_PERIOD] = 10000, 4000, 2000
    fi[fx.FI_LAND_SINCE] = -1
    fi[fx.FI_LAND_STATE] = fx.AIRBORNE
    fi[fx.FI_HORIZON] = 500_000
    fi[fx.FI_NSLOT], fi[fx.FI_PENDING] = 2, 1
    for k in range(2):
        fi[fx.FI_SLOT + 3 * k:fx.FI_SLOT + 3 * k + 3] = (1000 + 20000 * k, 900, fx.SLOT_FULL | fx.SLOT_HAS_YAW)
        f64[fx.FF_SLOT + 11 * k:fx.FF_SLOT + 11 * k + 11] = np.linspace(0.1 * k, -0.4, 11)
    f64[fx.FF_HOVER] = 9.81
    f64[fx.FF_LOW_THRUST], f64[fx.FF_MAX_VZ], f64[fx.FF_MAX_VXY] = 5.0, 0.25, 0.5
    f64[fx.FF_CONTACT_S], f64[fx.FF_LANDED_S] = 0.014, 1.0
    return b.u8, c


def _probe(fns: np.ndarray) -> bool:
    """Four exchanges through the compiled loop over loopback sockets (the last one DUE) == the kernel's."""
    import socket

    from mavlean import Encoder
    from sitl_common import plantlink

    u8, c = _probe_buffers()
    ref_u8, ref_c = u8.copy(), c.copy()
    fcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sim = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for s in (fcs, sim):
            s.bind(("127.0.0.1", 0))
        fcs.setblocking(False)
        sim.settimeout(5.0)
        loop = PlantLoop(plant=fcs, others=[], sim=sim.getsockname(), fns=fns)
        st, sf = loop.st, loop.sf
        st[I_LOG], st[I_LOG_ROOM], st[I_BUDGET] = 1, LOG_BUFFER - _REC, 1
        sf[F_NEXT_HK] = 1e12
        enc = Encoder(1, 200)
        for k in range(4):
            t = 2000 * (k + 1)
            state = (0.1 * k, -0.2, 1.0 + 0.01 * k, 0.05, -0.03, 0.4, 0.01, 0.002 * k, -0.01, 0.02, 0.0, -0.1)
            gram = plantlink.encode_state(enc, time_usec=t, state=state, accel_enu=(0.1, 0.0, 0.2),
                                          gravity_mps2=9.81)
            sim.sendto(gram, fcs.getsockname())
            st[I_LOG_USED] = st[I_RECORDS] = st[I_TAKEN] = st[I_UNPOLLED] = 0
            ret = _loop(u8, c, st, sf, fns, loop._pfd, loop._src, loop.peer, loop._logbuf, loop._ts)
            ref_u8[:len(gram)] = np.frombuffer(gram, dtype=np.uint8)
            code = fx.exchange(ref_u8, len(gram), ref_c)
            want = R_PLANT if code & _ASKS else R_YIELD
            if ret != want or st[I_TAKEN] != 1 or (ret == R_PLANT and st[I_RET] != code):
                return False
            if sim.recv(4096) != ref_u8[_OUT:_OUT + ((code >> 4) & 0xFF)].tobytes():
                return False
            if st[I_RECORDS] != 1 or loop._logbuf[:_REC].tobytes() != ref_u8[_LOG:_LOG + _REC].tobytes():
                return False
            if not (np.array_equal(u8, ref_u8) and np.array_equal(c, ref_c)):
                return False
        return True
    finally:
        fcs.close()
        sim.close()

