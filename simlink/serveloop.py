"""simlink's steady serve loop as one compiled call: wait for fc's reply, step, log, send, wait again.

``LinkServer._serve`` (``simlink.app``) hands the loop over to :meth:`ServeLoop.run` while it awaits the reply
to a state it has sent. One numba call (``nogil``: a thread of the process still runs while it blocks) then does
what the Python loop does per exchange, with the syscalls made through libc (function addresses passed in an
array; ``sitl_common.fastio``'s intrinsics call them, so the compiled code holds no address and numba caches it):

- the reply's wait: a non-blocking ``recvfrom`` before waiting (``early``: the reply is often queued already;
  after a miss the next ``EARLY_PROBE`` exchanges wait first), the bounded busy-poll after a send when
  ``spin_s`` (``ppoll`` with a zero timeout, ``sched_yield``), then ``ppoll`` on the socket and the wake-up
  socket until the resend deadline (nanosecond timeout, ``clock_gettime(CLOCK_MONOTONIC)``: ``time.monotonic``'s
  clock),
- the reply from the peer (its ``sockaddr`` compared byte for byte) taken by ``simlink.hotpath._step`` (the hot
  path's step itself, on the World's arrays),
- the lockstep's bookkeeping of an accepted reply (``Lockstep.accept``, ``heard``, ``sent_state``; the RTT sample
  by ``simlink.lockstep.rtt_sample``, the one implementation both use), the parser's frame count,
- the ``/sim/state`` record packed as the log writer's pipe carries it (``AsyncMcapLog.write_record_bytes``'s
  bytes) into a preallocated buffer,
- ``sendto`` of the next state datagram (``hotpath``'s buffer) and the send/recv error counters,

and returns to Python, with everything it changed written back (``Lockstep``, encoder sequence, counters,
records handed to the log), for anything else: a datagram the step does not take (another sender, damaged,
duplicate, ... ``R_DATAGRAM``: Python's ``_on_datagram`` takes it as before), an accepted exchange that needs
Python to finish it (a landed event, the reference encoding, a GPS fix, ``--duration``, a full log buffer:
``R_ACCEPTED``), the resend deadline (``R_TIMEOUT``), the wake-up socket (a signal: ``R_WAKE``) and, every
``BUDGET`` exchanges, to let Python see a stop flag (``R_YIELD``). ``LinkServer`` takes this loop only at
``--speed max`` (no pacing), on an IPv4 socket, on Linux, with the hot path, and not feeding a live view (its
log flushes by wall time); otherwise its Python loop runs as before. ``tests/unit/test_serveloop.py`` holds a
LinkServer on this loop to one on the Python loop over real sockets (bytes on the wire, world state, records,
counters; loss and resends, duplicates, foreign and damaged datagrams, the wake-up and stop).
"""

from __future__ import annotations

import contextlib
import socket
import struct

import numba
import numpy as np

from simlink import hotpath
from simlink.hotpath import _A_LI, _A_OUT, _A_REC, _A_RX, GENERAL, LANDED_CHANGED, _step
from simlink.lockstep import (
    LF_HEARD,
    LF_HI,
    LF_INTERVAL,
    LF_LO,
    LF_LOST_AT,
    LF_PEER_TIMEOUT,
    LF_RESEND_AT,
    LF_RTO,
    LF_RTTVAR,
    LF_SENT,
    LF_SIZE,
    LF_SPIN,
    LF_SRTT,
    LI_AWAITING,
    LI_EXCHANGES,
    LI_PERIOD,
    LI_RESENT,
    LI_SIZE,
    LI_T,
    rtt_sample,
)
from simlink.world import kernel as wk
from sitl_common import fastio
from sitl_common.fastio import (  # the libc calls, shared with fc.fastloop
    SOCKADDR_BYTES,
    libc_functions,
)
from sitl_common.fastio import now as _now
from sitl_common.logwriter import FLUSH_BYTES

#: Return codes of ``_serve`` (``ServeLoop.run``).
R_YIELD = 0  # BUDGET exchanges done: Python's loop looks at its stop flag, then calls again
R_TIMEOUT = 1  # the resend / peer-lost deadline passed: Python's on_timeout
R_WAKE = 2  # the wake-up socket is readable (a signal): Python drains it
R_DATAGRAM = 3  # a datagram in rx[:nbytes] from the sockaddr in ``src`` the step did not take: _on_datagram
R_ACCEPTED = 4  # the step accepted the reply (counted, logged); Python finishes it (_finish_hot) and sends
#: Accepted exchanges per call before the loop returns to Python (R_YIELD): a stop flag is seen within this many.
BUDGET = 128
#: After a reply was not queued yet when looked for, this many exchanges wait for it first before looking again
#: (both loops: ``simlink.app.EARLY_PROBE`` is this).
EARLY_PROBE = 32

# The loop's integers (``st``).
I_SOCK = 0  # the UDP socket's fd
I_WAKE = 1  # the wake-up socket's fd
I_SEQ = 2  # the encoder's sequence number (the next state's first frame)
I_EARLY = 3  # _serve's early-read state (> 0: look before waiting)
I_GPS_DUE = 4  # t_us of the next GPS fix (2**62: none)
I_DURATION = 5  # --duration in us (2**62: none)
I_LANDED = 6  # LinkServer.landed (the record's head)
I_LOG = 7  # 1: pack /sim/state records
I_CHANNEL = 8  # their pipe channel
I_LOG_USED = 9  # bytes packed so far in this call
I_LOG_ROOM = 10  # bytes the log takes before it flushes (return once reached)
I_RECORDS = 11  # records packed in this call
I_FRAMES = 12  # parser frames counted (as if the parser had seen them)
I_EARLY_READS = 13
I_SEND_ERRORS = 14
I_RECV_ERRORS = 15
I_NBYTES = 16  # R_DATAGRAM / R_ACCEPTED: the datagram's length; R_ACCEPTED: the step's code
I_CODE = 17
I_SRC_LEN = 18  # the sender's sockaddr length
I_T_ACCEPTED = 19  # R_ACCEPTED: the t_us the reply answered
I_SEQ_ACCEPTED = 20  # R_ACCEPTED: the sequence number the step numbered the next state with
I_PEER_LEN = 21  # the peer's sockaddr length
I_JUST_SENT = 22  # 1: the caller sent the state (at Lockstep's sent time) just before this call
I_SENT_LEN = 23  # the length of the last state datagram this call sent (0: none): the caller's state bytes
I_SIZE = 24
#: One /sim/state record as the pipe carries it: ``<cHqH`` head, 4 integers and 42 doubles (logwriter's ``_R``).
_R_HEAD = 13
RECORD_VALUES = 4 + hotpath.fastlink.RECORD_BODY
RECORD_BYTES = _R_HEAD + 8 * RECORD_VALUES
#: The records' buffer: the log's FLUSH_BYTES and the record that crosses it (``ServeLoop.log_room`` clamps the room
#: a call is given to this, whatever the log says).
LOG_BUFFER = FLUSH_BYTES + RECORD_BYTES


# --- the loop -----------------------------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True)
def _put_f64(buf, pos, v, scratch):
    scratch[0] = v
    b = scratch.view(np.uint8)
    for k in range(8):
        buf[pos + k] = b[k]


@numba.njit(cache=True, nogil=True)
def _serve(link, f, iv, wind_block, noise_block, lf, li, st, fns, src, peer, logbuf, pfd, ts, scratch):
    """Serve exchanges from "state ``li[LI_T]`` sent, its reply awaited" until something is Python's (module
    docstring); returns ``R_*``. ``lf`` / ``li``: the Lockstep (``Lockstep.pack``); ``st``: the loop's integers
    (``I_*``); ``src`` / ``peer``: sockaddr buffers; ``logbuf``: records; ``pfd``: two pollfd; ``ts``: two
    timespec; ``scratch``: float64 scratch."""
    rx = link[_A_RX:_A_OUT]
    out = link[_A_OUT:]
    src_len = st[I_SIZE:I_SIZE + 1]  # socklen_t slot (st is sized I_SIZE + 1)
    sock = st[I_SOCK]
    period = li[LI_PERIOD]
    peer_len = st[I_PEER_LEN]
    spin_s = lf[LF_SPIN]
    early = st[I_EARLY]
    accepted = 0
    just_sent = st[I_JUST_SENT] != 0
    sent_now = lf[LF_SENT]
    while True:
        # Awaiting the reply to state t (as _serve: the deadline, the early read, the spin, the wait).
        resend, lost = lf[LF_RESEND_AT], lf[LF_LOST_AT]
        deadline = resend if resend <= lost else lost  # the peer is not lost here
        if just_sent:  # the iteration of the send: its clock reading, the spin, no deadline check
            now = sent_now
            wait = deadline - now
            spin = spin_s
            just_sent = False
        else:
            now = _now(fns, ts)
            wait = deadline - now
            spin = 0.0
            if wait <= 0.0:
                st[I_EARLY] = early
                return R_TIMEOUT
        got = -1
        if early <= 0:
            early += 1
        else:
            n = fastio.recvfrom(fns, sock, rx, src, src_len)
            if n >= 0:
                st[I_EARLY_READS] += 1
                got = n
            else:
                if n == -fastio.EAGAIN:
                    early = -EARLY_PROBE
                else:
                    st[I_RECV_ERRORS] += 1
                    continue
        if got < 0:
            ready = 0  # fastio.ppoll's mask: 1 the socket, 2 the wake-up socket
            if spin > 0.0:
                end = now + (spin if spin < wait else wait)
                ready = fastio.ppoll(fns, pfd, ts, 0.0)
                while ready == 0 and _now(fns, ts) < end:
                    fastio.sched_yield(fns)
                    ready = fastio.ppoll(fns, pfd, ts, 0.0)
                if ready == 0:
                    wait = now + wait - _now(fns, ts)
                    if wait <= 0.0:
                        continue
            if ready == 0:
                ready = fastio.ppoll(fns, pfd, ts, wait)
                if ready == 0:
                    continue
            if ready & 2:
                st[I_EARLY] = early
                return R_WAKE
            n = fastio.recvfrom(fns, sock, rx, src, src_len)
            if n < 0:
                if n != -fastio.EAGAIN:
                    st[I_RECV_ERRORS] += 1
                continue
            got = n
        # A datagram: the peer's awaited reply on the hot path, or Python's.
        st[I_NBYTES] = got
        st[I_SRC_LEN] = src_len[0]
        if not fastio.same_inet(src, src_len[0], peer):
            st[I_EARLY] = early
            return R_DATAGRAM
        now = _now(fns, ts)  # _on_datagram's clock reading
        t_us = li[LI_T]
        seq = st[I_SEQ]
        case_t, released, landed = iv[wk.I_T], iv[wk.I_RELEASED], st[I_LANDED]
        code = _step(link, got, t_us, seq, f, iv, wind_block, noise_block)
        if code == GENERAL:
            st[I_EARLY] = early
            return R_DATAGRAM
        # Accepted: the parser's count, heard, Lockstep.accept (the RTT sample of a state sent once).
        st[I_FRAMES] += 1
        lf[LF_HEARD] = now
        if li[LI_RESENT] == 0:
            rtt = now - lf[LF_SENT]
            if rtt >= 0.0:
                scratch[1] = rtt  # the last sample (verify's witness)
                lf[LF_SRTT], lf[LF_RTTVAR], lf[LF_RTO] = rtt_sample(lf[LF_SRTT], lf[LF_RTTVAR], rtt, lf[LF_LO],
                                                                     lf[LF_HI])
        li[LI_T] = t_us + period
        li[LI_AWAITING] = 0
        li[LI_EXCHANGES] += 1
        lf[LF_RESEND_AT] = np.inf
        lf[LF_LOST_AT] = np.inf
        room = False
        if st[I_LOG] != 0:
            # write_record_bytes(channel, t_us * 1000, (t_us, case_t, released, landed), body): "<cHqH" + doubles.
            pos = st[I_LOG_USED]
            logbuf[pos] = 0x52  # b"R"
            ch = st[I_CHANNEL]
            logbuf[pos + 1] = ch & 0xFF
            logbuf[pos + 2] = (ch >> 8) & 0xFF
            t_ns = t_us * 1000
            for k in range(8):
                logbuf[pos + 3 + k] = (t_ns >> (8 * k)) & 0xFF
            logbuf[pos + 11] = RECORD_VALUES & 0xFF
            logbuf[pos + 12] = (RECORD_VALUES >> 8) & 0xFF
            p = pos + _R_HEAD
            _put_f64(logbuf, p, float(t_us), scratch)
            _put_f64(logbuf, p + 8, float(case_t), scratch)
            _put_f64(logbuf, p + 16, 1.0 if released != 0 else 0.0, scratch)
            _put_f64(logbuf, p + 24, 1.0 if landed != 0 else 0.0, scratch)
            body = link[_A_REC:_A_LI]
            p += 32
            for k in range(body.shape[0]):
                logbuf[p + k] = body[k]
            st[I_LOG_USED] = pos + RECORD_BYTES
            st[I_RECORDS] += 1
            room = st[I_LOG_USED] < st[I_LOG_ROOM]
        else:
            room = True
        t_next = t_us + period
        if (code >= LANDED_CHANGED or code == 0 or not room or t_next >= st[I_GPS_DUE]
                or t_next >= st[I_DURATION]):
            st[I_CODE] = code
            st[I_T_ACCEPTED] = t_us
            st[I_SEQ_ACCEPTED] = seq
            st[I_EARLY] = early
            return R_ACCEPTED
        st[I_SEQ] = (seq + 2) & 0xFF
        # _serve's next iteration: send the state (not paced), then Lockstep.sent_state.
        now = _now(fns, ts)
        if fastio.sendto(fns, sock, out, code, peer, peer_len) < 0:
            st[I_SEND_ERRORS] += 1
        st[I_SENT_LEN] = code
        li[LI_AWAITING] = 1
        lf[LF_SENT] = now
        li[LI_RESENT] = 0
        lf[LF_INTERVAL] = lf[LF_RTO]
        lf[LF_RESEND_AT] = now + lf[LF_RTO]
        lf[LF_LOST_AT] = now + lf[LF_PEER_TIMEOUT]
        accepted += 1
        if accepted >= BUDGET:
            st[I_EARLY] = early
            return R_YIELD
        just_sent = True
        sent_now = now


class ServeLoop:
    """The compiled loop's buffers for one LinkServer (its socket, wake-up socket and hot path)."""

    __slots__ = ("_fns", "_hot", "_lf", "_li", "_logbuf", "_peer_key", "_pfd", "_scratch", "_src", "_ts",
                 "peer", "st")

    def __init__(self, *, hot: hotpath.HotPath, sock: socket.socket, wake: socket.socket, fns: np.ndarray) -> None:
        warm_up()
        self._hot = hot
        self._fns = fns
        self._lf = np.zeros(LF_SIZE)
        self._li = np.zeros(LI_SIZE, dtype=np.int64)
        self.st = np.zeros(I_SIZE + 1, dtype=np.int64)
        self.st[I_SOCK] = sock.fileno()
        self.st[I_WAKE] = wake.fileno()
        self._src = np.zeros(SOCKADDR_BYTES, dtype=np.uint8)
        self.peer = np.zeros(SOCKADDR_BYTES, dtype=np.uint8)
        self._peer_key: object = None
        self._logbuf = np.zeros(LOG_BUFFER, dtype=np.uint8)
        self._pfd = fastio.pollfds([sock.fileno(), wake.fileno()])
        self._ts = np.zeros(4, dtype=np.int64)
        self._scratch = np.zeros(2)

    def set_peer(self, addr: tuple) -> None:
        """The peer's sockaddr_in (what recvfrom reports for it, and sendto's destination)."""
        if addr != self._peer_key:
            self.peer[:] = fastio.inet_sockaddr(addr)
            self.st[I_PEER_LEN] = 16
            self._peer_key = addr

    def source(self) -> tuple[str, int]:
        """The sender of the datagram ``R_DATAGRAM`` left in the receive buffer, as ``recvfrom`` gives it."""
        return fastio.inet_address(self._src, self.st[I_SRC_LEN])

    def run(self, lf: np.ndarray, li: np.ndarray) -> int:
        """One call of the compiled loop with the Lockstep packed in ``lf`` / ``li`` (the caller's arrays)."""
        w = self._hot.world
        return _serve(self._hot._link, w._f, w._iv, w._wind_block, w.noise.block, lf, li, self.st, self._fns,
                      self._src, self.peer, self._logbuf, self._pfd, self._ts, self._scratch)

    @staticmethod
    def log_room(room: int) -> int:
        """The bytes of records a call may pack for a log that takes ``room`` before it flushes: at most what the
        buffer holds with the record that crosses the limit."""
        return min(room, LOG_BUFFER - RECORD_BYTES)

    def records(self) -> memoryview:
        """The records packed by the last call (``st[I_RECORDS]`` of them)."""
        return memoryview(self._logbuf)[:self.st[I_LOG_USED]]


_verified = False


def warm_up() -> None:
    """``verify`` once per process (compiles the loop, or loads it from numba's cache, before the first
    exchange)."""
    if not _verified:
        verify()


def verify() -> None:
    """``_serve`` compiles the hot path's step (the world's exchange, the datagram, the record) and the resend
    timer's ``rtt_sample`` in, but numba keys its cache on this module only: the compiled loop must agree, over
    real loopback sockets, with the verified step (``hotpath.verify``) and with ``rtt_sample`` in Python on a
    probe, or it is compiled afresh; if still not, refuse. Where the loop cannot run (no libc functions) there is
    nothing to check."""
    global _verified
    _verified = True
    fns = libc_functions()
    if fns is None:
        return
    hotpath.warm_up()
    for attempt in range(2):
        if _probe(fns):
            return
        if attempt == 0:
            _serve.recompile()
    raise RuntimeError("simlink.serveloop: the compiled loop disagrees with the hot path's step it runs")


def _probe(fns: np.ndarray) -> bool:
    from mavlean import Encoder
    from simlink.config import load_config
    from simlink.lockstep import Lockstep
    from simlink.world.config import validate_world
    from simlink.world.pipeline import World
    from sitl_common import plantlink

    def world() -> World:
        config = validate_world({
            "seed": 5, "sensors": {"position": {"noise_sigma": [0.01, 0.01, 0.02]}, "delay_steps": 2,
                                   "dropout_prob": 0.2},
            "wind": {"mean_mps": [2.0, -1.0, 0.0], "turbulence": "light"}})
        w = World(params=load_config(None).vehicle, world=config, initial_state=(0.0,) * 12, ground=True)
        w.exchange((0.0, 0.0, 0.0, 0.0), True)
        return w

    w_loop, w_ref = world(), world()
    hot = hotpath.HotPath(world=w_loop, period_us=w_loop.period_us, system_id=3, component_id=200, log=True)
    ref = hotpath.HotPath(world=w_ref, period_us=w_ref.period_us, system_id=3, component_id=200, log=True)
    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    wake_r, wake_w = socket.socketpair()
    try:
        for s in (server, peer, wake_r):
            s.setblocking(False)
        server.bind(("127.0.0.1", 0))
        peer.bind(("127.0.0.1", 0))
        loop = ServeLoop(hot=hot, sock=server, wake=wake_r, fns=fns)
        loop.set_peer(peer.getsockname())
        ls = Lockstep(period_us=w_loop.period_us, resend_timeout_s=5.0, resend_timeout_min_s=1e-6)
        ls.srtt_s, ls.rttvar_s = 0.001, 0.0005  # the smoothing's general case
        lf, li = np.zeros(LF_SIZE), np.zeros(LI_SIZE, dtype=np.int64)
        enc = Encoder(1, 1)
        st = loop.st
        for k in range(3):  # on the ground, a hop: lift-off
            ls.sent_state(1e12)  # a deadline far ahead (no clock of Python's: a test may have replaced it) ...
            ls._sent_s = 0.0  # ... and a round trip of the loop's clock reading: >= 0, a sample
            data = plantlink.encode_controls(enc, time_usec=ls.t_us, controls=(0.9 if k == 1 else 0.0, 0.01, -0.02,
                                                                                0.0), armed=True)
            peer.sendto(data, server.getsockname())
            wake_w.send(b"w")  # ends the call once the reply is taken
            st[I_EARLY], st[I_JUST_SENT], st[I_SEQ], st[I_LOG], st[I_CHANNEL] = 1, 0, k, 1, 0
            st[I_LOG_USED] = st[I_RECORDS] = 0
            st[I_GPS_DUE] = st[I_DURATION] = 1 << 62
            st[I_LOG_ROOM] = LOG_BUFFER
            st[I_LANDED] = w_loop.landed
            srtt, rttvar = ls.srtt_s, ls.rttvar_s
            ls.pack(lf, li)
            t_us = ls.t_us
            head = (t_us, w_ref.t_us, w_ref.released, w_ref.landed)
            ret = R_WAKE
            for _ in range(3):  # the reply and the wake-up byte are queued: the first call takes both
                if ret != R_WAKE or st[I_RECORDS] != 0:
                    break
                ret = loop.run(lf, li)
                if ret == R_WAKE:
                    with contextlib.suppress(OSError):
                        wake_r.recv(64)
            ls.unpack(lf, li)
            ref.rx[:len(data)] = np.frombuffer(data, dtype=np.uint8)
            code = ref.step(len(data), t_us, k)
            if code < 0 or st[I_RECORDS] != 1 or ls.t_us != t_us + w_loop.period_us:
                return False
            record = struct.pack("<cHqH", b"R", 0, t_us * 1000, RECORD_VALUES) + struct.pack("<4d", *head)
            if loop.records().tobytes() != record + ref.record.body_bytes():
                return False
            if not (np.array_equal(w_loop._f, w_ref._f) and np.array_equal(w_loop._iv, w_ref._iv)):
                return False
            want = rtt_sample(srtt, rttvar, float(loop._scratch[1]), ls.resend_timeout_min_s, ls.resend_timeout_s)
            if (ls.srtt_s, ls.rttvar_s, ls.rto_s) != want:
                return False
            if ret == R_ACCEPTED:  # the lift-off: Python's to finish (nothing sent)
                if st[I_CODE] != code:
                    return False
                continue
            n = code if code < LANDED_CHANGED else code - LANDED_CHANGED
            sent = peer.recv(4096)
            if sent != ref.datagram.out[:n].tobytes() or st[I_SEQ] != (k + 2) & 0xFF:
                return False
        return True
    finally:
        for s in (server, peer, wake_r, wake_w):
            s.close()
