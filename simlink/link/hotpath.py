"""simlink's one exchange: fc's controls datagram in, the lockstep's bookkeeping, the world step, the next state
datagram and the ``/sim/state`` record out, in one compiled call over the link's state.

The link's per-exchange state lives once, in one record of ``LINK`` (a structured dtype naming every field: the
lockstep's ``simlink.link.lockstep.FIELDS``, the frames' sequence number, the counters, the log buffer's fill, the GPS
and duration marks). ``Lockstep`` and ``LinkServer.seq`` are typed views of that record; the compiled step
reads and writes the same memory. The record and the buffers live in one uint8 arena (the record, receive
buffer, state datagram, float32 scratch, the ``/sim/state`` values, the log area) whose offsets are derived from
the sizes, so the step unboxes one array for all of them.

Per exchange ``LinkServer`` (``simlink.app``) receives fc's reply into :attr:`HotPath.rx` and, when it comes from
the peer, calls :func:`step` over the arena (:attr:`HotPath.link`) and the World's arrays, which

- takes only the awaited reply while the peer is not reported lost: one plain HIL_ACTUATOR_CONTROLS frame
  (``fastlink.controls_frame``, CRC included) for ``t_us``, finite controls, no release (the first armed
  controls), no compute delay, no disturbance over this exchange or the last one, no wind or noise block to
  refill (Python draws those); anything else returns ``GENERAL`` *before it changes anything*: the general path
  (``simlink.link.general``: the parser, ``Lockstep.on_controls``, ``World.exchange``) takes it,
- runs the world's exchange (``simlink.world.kernel.exchange``, the compiled step ``World.exchange`` calls, on the
  World's own arrays) and advances case time and the blocks' row counts as ``World.exchange`` does,
- writes the state datagram of ``t_us + period`` (``fastlink.write_datagram``, sequence numbers and CRCs included),
- does the lockstep's accept (``lockstep.accept``: the RTT sample, t, the counters; the same function
  ``Lockstep.on_controls`` runs on the awaited reply),
- appends the ``/sim/state`` record, framed as ``sitl_common.logwriter`` frames it (``put_record_head``), to the
  log area (``put_state_record``, which the general path calls too),

and returns the datagram's length (0: a value beyond float32, the caller raises as the reference encoding does)
plus the flags of the rare events Python handles (``rare_events``, which the general path calls too):
``LANDED_CHANGED``, ``GPS_DUE``, ``LOG_FULL`` (hand the log area to the log writer), ``DONE`` (``--duration``
reached).
"""

from __future__ import annotations

import sys

import numba
import numpy as np
from numba.extending import register_jitable

from simlink.link import fastlink, lockstep
from simlink.link.fastlink import controls_frame, record_after, record_before, write_datagram
from simlink.world import kernel as wk
from simlink.world.pipeline import World, regions
from simlink.world.sensors import BLOCK, ROW
from sitl_common import plantlink
from sitl_common.logwriter import RECORD_HEAD_BYTES, put_record_head

register_jitable(put_record_head)  # plain Python from Python; compiled into put_state_record

if sys.byteorder != "little":  # the log area's float64 and the datagram's float32 are written in native order
    raise ImportError("simlink.link.hotpath writes the little-endian wire and log formats natively")

#: ``step`` could not take this reply: nothing changed, the general path (parser, lockstep, World) takes it.
GENERAL = -1
#: The state datagram's length is the code's low bits; the flags of the rare events above them.
LENGTH = (1 << 16) - 1
LANDED_CHANGED = 1 << 16  # the exchange changed the ground contact (landed / lifted off)
GPS_DUE = 1 << 17  # a GPS fix rides in the next datagram
LOG_FULL = 1 << 18  # the log area cannot take another record: hand it to the log writer
DONE = 1 << 19  # --duration reached

#: The link's state: the lockstep's fields and the link's own, named once (``Lockstep`` and the counters are views).
LINK = np.dtype([
    *lockstep.FIELDS,
    ("seq", np.int64),  # the next state datagram's first frame sequence number
    ("system_id", np.int64),
    ("component_id", np.int64),
    ("log", np.bool_),
    ("paced", np.bool_),  # the loop may delay the send: it starts the lockstep's wait itself (sent_state)
    ("log_channel", np.int64),
    ("log_fill", np.int64),  # bytes of records in the log area
    ("log_cap", np.int64),  # LOG_FULL when the next record would not fit under this
    ("gps_due_us", np.int64),  # the GPS divider: the state time of the next fix
    ("duration_us", np.int64),  # DONE once t_us reaches it
    ("bad_datagrams", np.int64),
    ("other_frames", np.int64),
    ("invalid_controls", np.int64),
    ("recv_errors", np.int64),
    ("send_errors", np.int64),
    ("peer_changes", np.int64),
    ("foreign", np.int64),  # valid frames from another address while the peer is alive: ignored
    ("early_reads", np.int64),  # replies read before waiting for them (already queued)
    # Where the World's arrays are in the arena (``World.layout``): the integer state (bytes), the float arena,
    # the wind block and the noise block (float64 slots after ``values``).
    ("at_iv", np.int64),
    ("at_f", np.int64),
    ("at_wind", np.int64),
    ("at_noise", np.int64),
])
NEVER_US = 1 << 62

#: Receive buffer bytes (a UDP datagram's maximum, as ``recvfrom`` is asked for).
RX_BYTES = 65536
#: The /sim/state record (``fastlink.STATE_FORMAT``): the four leading integers (as float64) and the body.
RECORD_VALUES = fastlink.STATE_FORMAT.width
RECORD_BYTES = RECORD_HEAD_BYTES + RECORD_VALUES * 8
#: The log area: records for one hand-off of the log writer's buffer.
LOG_BYTES = 128 * 1024
#: The arena's regions, each after the one before (8-aligned): the link's record, the receive buffer, the state
#: datagram, its float32 payloads, the log area, the /sim/state record's values; the World's arrays after
#: ``ARENA_LINK_BYTES`` (``World(reserve_bytes=ARENA_LINK_BYTES)``), float64 from ``values`` on.
_AT, ARENA_LINK_BYTES = regions((("link", LINK.itemsize), ("rx", RX_BYTES), ("out", fastlink.DATAGRAM_BYTES),
                                 ("f32", fastlink.SCRATCH_F32 * 4), ("log", LOG_BYTES), ("values", RECORD_VALUES * 8)))
_LINK_BYTES = LINK.itemsize
_A_RX, _A_OUT, _A_F32, _A_LOG, _A_VALUES = (_AT[k] for k in ("rx", "out", "f32", "log", "values"))
_A_OUT_END = _A_OUT + fastlink.DATAGRAM_BYTES


@numba.njit(cache=True)
def put_state_record(arena, r, t_us):
    """Append the /sim/state record of state ``t_us`` (its values in the arena's ``values``) to the log area: the
    R header (``put_record_head``) and the values' bytes. Returns ``LOG_FULL`` or 0."""
    pos = r["log_fill"]
    area = arena[_A_LOG:_A_LOG + LOG_BYTES]
    put_record_head(area, pos, r["log_channel"], t_us * 1000, RECORD_VALUES)
    area[pos + RECORD_HEAD_BYTES:pos + RECORD_BYTES] = arena[_A_VALUES:_A_VALUES + RECORD_VALUES * 8]
    r["log_fill"] = pos + RECORD_BYTES
    return LOG_FULL if pos + 2 * RECORD_BYTES > r["log_cap"] else 0


@register_jitable
def rare_events(r, landed_changed, t_next_us):
    """The flags of the rare events of an exchange whose next state is ``t_next_us`` (the link record ``r`` after
    its accept; ``landed_changed``: the exchange changed the ground contact)."""
    code = LANDED_CHANGED if landed_changed else 0
    if t_next_us >= r["gps_due_us"]:
        code |= GPS_DUE
    if r["t_us"] >= r["duration_us"]:
        code |= DONE
    return code


@numba.njit(cache=True)
def step(arena, nbytes, now, early):
    """The reply in the arena's ``rx[:nbytes]``, received at wall time ``now`` from the peer (``early``: 1 if read
    before waiting for it, counted in ``early_reads``), over the World's arrays in the same arena. Returns
    ``GENERAL`` (nothing changed) or the next datagram's length in ``out`` (0: out of float32 range) with the rare
    events' flags, and the lockstep's deadline for the next state (NaN when paced: the caller's ``sent_state`` at
    the send)."""
    r = arena[0:_LINK_BYTES].view(LINK)[0]
    if not r["awaiting"] or r["peer_lost"]:
        return GENERAL, 0.0
    t_us = r["t_us"]
    f32 = arena[_A_F32:_A_LOG].view(np.float32)
    rx = arena[_A_RX:_A_OUT]
    ok, time_usec, c0, c1, c2, c3, armed = controls_frame(rx, nbytes, f32, arena[_A_F32:_A_LOG])
    if not ok or time_usec != np.uint64(t_us):
        return GENERAL, 0.0
    if c0 != c0 or c1 != c1 or c2 != c2 or c3 != c3:
        return GENERAL, 0.0
    at_iv = r["at_iv"]
    iv = arena[at_iv:at_iv + wk.I_SIZE * 8].view(np.int64)
    v = arena[_A_VALUES:at_iv].view(np.float64)  # the record's values, then the World's float arrays
    f = v[r["at_f"]:r["at_wind"]]
    if plantlink.controls_rotors(rx) != (f[wk.F_P + wk.P_ROTORS] != 0.0):
        return GENERAL, 0.0  # controls for the other vehicle model: the general path refuses them
    released = iv[wk.I_RELEASED] != 0
    n = iv[wk.I_N]
    if iv[wk.I_DIST_LIVE] != 0:
        return GENERAL, 0.0
    if released:
        if iv[wk.I_COMPUTE_DELAY] != 0 or iv[wk.I_WIND_LEFT] < n or iv[wk.I_NOISE_LEFT] == 0:
            return GENERAL, 0.0
        t0_s = iv[wk.I_T] * 1e-6
        if not (t0_s + n * f[wk.F_P + wk.P_H] < f[wk.F_DIST_LO] or t0_s >= f[wk.F_DIST_HI]):
            return GENERAL, 0.0
    elif armed:
        return GENERAL, 0.0
    wind_block = wk.grid(v[r["at_wind"]:r["at_noise"]], iv[wk.I_WIND] + iv[wk.I_WIND_LEFT] + 1, 3)
    period = r["period_us"]
    rec = v[0:RECORD_VALUES]
    zd, sc, hi, size = wk.arena_offsets(n, iv[wk.I_R])
    s = f[wk.F_S:wk.F_S + wk.S_SIZE]
    p = f[wk.F_P:wk.F_P + wk.P_SIZE]
    zero = wk.grid(f[zd:sc], 2 * n + 1, 6)
    log = r["log"]
    landed0 = iv[wk.I_LANDED]
    if log:  # the record's head and body before the exchange
        record_before(rec, t_us, iv[wk.I_T], released, landed0 != 0, s, wind_block[iv[wk.I_WIND]],
                      iv[wk.I_DROPPED] != 0)
    if released:
        if iv[wk.I_TURBULENT] != 0:
            iv[wk.I_WIND_LEFT] -= n
        iv[wk.I_NOISE_LEFT] -= 1
        wk.exchange(s, (c0, c1, c2, c3), p, zero, wind_block, wk.grid(f[hi:size], iv[wk.I_R], 12), iv,
                    wk.grid(v[r["at_noise"]:], BLOCK, ROW), zero[0:0], wk.grid(f[sc:hi], n, 12))
        iv[wk.I_T] += period
    if log:
        # The injected disturbance the exchange sampled at its start: zero (a disturbance takes the general path).
        record_after(rec, s, zero[0], c0, c1, c2, c3, released)
    landed = iv[wk.I_LANDED]
    seq = r["seq"]
    t_next = t_us + period
    m = write_datagram(arena[_A_OUT:_A_OUT_END], f32, arena[_A_F32:_A_LOG], s, zero[2 * n], wind_block[iv[wk.I_WIND]],
                       p[wk.P_DAMPING:wk.P_DAMPING + 6], p[wk.P_GRAVITY], (not released) or landed != 0,
                       iv[wk.I_DROPPED] != 0, t_next, seq, r["system_id"], r["component_id"])
    code = max(m, 0)
    if m > 0:
        r["seq"] = (seq + 2) & 0xFF
    r["heard_s"] = now
    r["early_reads"] += early
    lockstep.accept(r, now)  # awaited, not lost, the time checked above: ACCEPT
    # Unpaced, the next state goes out at once: its wait starts now (the step's microseconds count as sent).
    deadline = np.nan if r["paced"] else lockstep.sent_state(r, now)
    if log:
        code |= put_state_record(arena, r, t_us)
    return code | rare_events(r, landed != landed0, t_next), deadline


class HotPath:
    """The link's state (:attr:`state`, one ``LINK`` record; :attr:`r` its element) and buffers in the World's
    buffer (:attr:`arena`, ``World.memory``: what ``step`` takes, the World's arrays after them): :attr:`rx`
    (receive), :attr:`out` (the state datagram; :attr:`scratch` its float32 payloads, :attr:`scratch_bytes` as
    bytes), :attr:`values` (the
    /sim/state record), :attr:`log_area` (records packed for the log writer)."""

    __slots__ = ("arena", "log_area", "out", "r", "rx", "scratch", "scratch_bytes", "state", "values")

    def __init__(self, *, world: World, period_us: int, system_id: int, component_id: int,
                 log_channel: int | None = None, log_cap: int = LOG_BYTES) -> None:
        """``world``: built with ``reserve_bytes=ARENA_LINK_BYTES``; ``log_channel``: the /sim/state channel of the
        log (None: no log); ``log_cap``: bytes of records the log area collects before ``LOG_FULL`` (at least one
        record)."""
        if world.period_us != period_us:
            raise ValueError(f"the world's exchange period {world.period_us} us is not the link's {period_us} us")
        if not RECORD_BYTES <= log_cap <= LOG_BYTES:
            raise ValueError(f"log_cap {log_cap} is not in {RECORD_BYTES}..{LOG_BYTES}")
        at = world.layout
        if at["f"] < ARENA_LINK_BYTES:
            raise ValueError(f"the World keeps {at['f']} leading bytes of its memory for the link, not "
                             f"{ARENA_LINK_BYTES} (World(reserve_bytes=hotpath.ARENA_LINK_BYTES))")
        arena = self.arena = world.memory
        #: The link's record, one ``LINK`` element at the arena's start (the step passes one array for both).
        self.state = arena[0:_LINK_BYTES].view(LINK)
        r = self.r = self.state[0]
        r["system_id"], r["component_id"] = system_id, component_id
        r["log"] = log_channel is not None
        r["log_channel"] = 0 if log_channel is None else log_channel
        r["log_cap"] = log_cap
        r["gps_due_us"] = r["duration_us"] = NEVER_US
        r["at_iv"] = at["iv"]
        r["at_f"], r["at_wind"], r["at_noise"] = ((at[k] - _A_VALUES) // 8 for k in ("f", "wind", "noise"))
        #: Receive buffer: ``socket.recv_into(rx)``, then ``step``.
        self.rx = arena[_A_RX:_A_OUT]
        self.out = arena[_A_OUT:_A_OUT_END]
        self.scratch = arena[_A_F32:_A_LOG].view(np.float32)
        self.scratch_bytes = arena[_A_F32:_A_LOG]
        self.values = arena[_A_VALUES:_A_VALUES + RECORD_VALUES * 8].view(np.float64)
        self.log_area = arena[_A_LOG:_A_LOG + LOG_BYTES]

    def take_log(self) -> memoryview | None:
        """The records packed so far (None: none), the log area emptied."""
        fill = int(self.r["log_fill"])
        if not fill:
            return None
        self.r["log_fill"] = 0
        return memoryview(self.log_area)[:fill]
