"""simlink's accepted-reply path as one compiled call: fc's controls datagram in, the next state datagram out.

Per exchange ``LinkServer`` (``simlink.app``) reads fc's reply into a preallocated buffer and, when the reply
comes from its peer while a state is awaited, calls :meth:`HotPath.step`: one numba call that

- checks and decodes the datagram as ``fastlink.read_controls`` does (``fastlink.controls_frame``: one plain
  HIL_ACTUATOR_CONTROLS frame, CRC included),
- refuses anything unusual *before it changes anything* (returns ``GENERAL``): a datagram the parser must read,
  a reply for another state than the awaited one (duplicate, stale, future), NaN controls, the release (the
  first armed controls), a compute delay, a disturbance active over this exchange or the last one, a wind or
  noise block to refill (Python draws those),
- runs the world's exchange (``simlink.world.kernel.exchange``, the same compiled step ``World.exchange``
  calls, on the World's own arrays), advances case time and the blocks' row counts as ``World.exchange`` does,
- fills the ``/sim/state`` record's body (``fastlink``'s ``_record_before`` / ``_record_after``) when logging,
- writes the state datagram of ``t_us + period`` (``fastlink._datagram``, sequence numbers and CRCs included),

and returns the datagram's length (0: a value beyond float32, the caller takes the reference encoding, which
raises as before), plus ``LANDED_CHANGED`` when the ground contact changed. Python keeps the sockets, the
lockstep (its wall clock: deadline, RTT sample, counters), the events, the GPS fixes and every case above.
The tests hold a LinkServer on this path to one whose every datagram takes the general path: datagram bytes, state
bits, record bytes and counters, on valid and damaged input.
"""

from __future__ import annotations

import numba
import numpy as np

from simlink import fastlink
from simlink.fastlink import _datagram, _record_after, _record_before, controls_frame
from simlink.world import kernel as wk
from simlink.world.pipeline import World
from sitl_common import jit

#: ``step`` could not take this reply: nothing changed, the general path (parser, lockstep, World) takes it.
GENERAL = -1
#: Added to the length when the exchange changed the ground contact (landed / lifted off).
LANDED_CHANGED = 1 << 16

#: Receive buffer bytes (a UDP datagram's maximum, as ``recvfrom`` is asked for).
RX_BYTES = 65536
# The link's arena: one uint8 array (so the compiled call takes one argument for all of it), 8-aligned regions:
# the receive buffer, the state datagram, its float32 scratch, the /sim/state record body, the link's integers.
_A_RX = 0
_A_OUT = _A_RX + RX_BYTES
_A_F32 = _A_OUT + (fastlink.DATAGRAM_BYTES + 7) // 8 * 8
_A_REC = _A_F32 + fastlink.SCRATCH_F32 * 4
_A_LI = _A_REC + fastlink.RECORD_BODY * 8
L_PERIOD = 0
L_SYSID = 1
L_COMPID = 2
L_LOG = 3
L_SIZE = 4
_A_SIZE = _A_LI + L_SIZE * 8


@numba.njit(cache=True)
def _step(link, nbytes, t_us, seq, f, iv, wind_block, noise_block):
    f32 = link[_A_F32:_A_REC].view(np.float32)
    ok, time_usec, c0, c1, c2, c3, armed = controls_frame(link[_A_RX:_A_OUT], nbytes, f32)
    if not ok or time_usec != np.uint64(t_us):
        return GENERAL
    if c0 != c0 or c1 != c1 or c2 != c2 or c3 != c3:
        return GENERAL
    released = iv[wk.I_RELEASED] != 0
    n = iv[wk.I_N]
    if iv[wk.I_DIST_LIVE] != 0:
        return GENERAL
    if released:
        if iv[wk.I_COMPUTE_DELAY] != 0 or iv[wk.I_WIND_LEFT] < n or iv[wk.I_NOISE_LEFT] == 0:
            return GENERAL
        t0_s = iv[wk.I_T] * 1e-6
        if not (t0_s + n * f[wk.F_P + wk.P_H] < f[wk.F_DIST_LO] or t0_s >= f[wk.F_DIST_HI]):
            return GENERAL
    elif armed:
        return GENERAL
    li = link[_A_LI:_A_SIZE].view(np.int64)
    rec = link[_A_REC:_A_LI].view(np.float64)
    zd, sc, hi, size = wk.arena_offsets(n, iv[wk.I_R])
    s = f[wk.F_S:wk.F_S + wk.S_SIZE]
    p = f[wk.F_P:wk.F_P + wk.P_SIZE]
    zero = f[zd:sc].reshape((2 * n + 1, 6))
    log = li[L_LOG] != 0
    landed0 = iv[wk.I_LANDED]
    if log:
        _record_before(rec, s, wind_block[iv[wk.I_WIND]], iv[wk.I_DROPPED] != 0)
    if released:
        if iv[wk.I_TURBULENT] != 0:
            iv[wk.I_WIND_LEFT] -= n
        iv[wk.I_NOISE_LEFT] -= 1
        wk.exchange(s, (c0, c1, c2, c3), p, zero, wind_block, f[hi:size].reshape((iv[wk.I_R], 12)), iv,
                    noise_block, zero[0:0], f[sc:hi].reshape((n, 12)))
        iv[wk.I_T] += li[L_PERIOD]
    if log:
        # The injected disturbance the exchange sampled at its start: zero (a disturbance takes the general path).
        _record_after(rec, s, zero[0], c0, c1, c2, c3, released)
    landed = iv[wk.I_LANDED]
    m = _datagram(link[_A_OUT:_A_F32], f32, s, zero[2 * n], wind_block[iv[wk.I_WIND]],
                  p[wk.P_DAMPING:wk.P_DAMPING + 6], p[wk.P_GRAVITY], (not released) or landed != 0,
                  iv[wk.I_DROPPED] != 0, t_us + li[L_PERIOD], seq, li[L_SYSID], li[L_COMPID])
    code = m if m > 0 else 0
    if landed != landed0:
        code += LANDED_CHANGED
    return code


#: The compiled step verify checks (``_step`` is what ``HotPath.step`` calls: the tests wrap it to count calls).
_STEP = _step


class HotPath:
    """The compiled accepted-reply path of one LinkServer over its World; it owns the link's buffers (one arena):
    :attr:`rx` (receive), :attr:`datagram` (the state datagram) and :attr:`record` (the /sim/state body)."""

    __slots__ = ("_f", "_iv", "_link", "datagram", "record", "rx", "world")

    def __init__(self, *, world: World, period_us: int, system_id: int, component_id: int, log: bool) -> None:
        if world.period_us != period_us:
            raise ValueError(f"the world's exchange period {world.period_us} us is not the link's {period_us} us")
        warm_up()
        self.world = world
        self._f = world._f
        self._iv = world._iv
        link = self._link = np.zeros(_A_SIZE, dtype=np.uint8)
        #: Receive buffer: ``socket.recvfrom_into(rx)``, then ``step(nbytes, ...)``.
        self.rx = link[_A_RX:_A_OUT]
        self.datagram = fastlink.StateDatagram(out=link[_A_OUT:_A_F32], scratch=link[_A_F32:_A_REC].view(np.float32))
        self.record = fastlink.StateRecord(body=link[_A_REC:_A_LI].view(np.float64))
        link[_A_LI:_A_SIZE].view(np.int64)[:] = (period_us, system_id, component_id, int(log))

    def step(self, nbytes: int, t_us: int, seq: int) -> int:
        """The reply in ``rx[:nbytes]`` to state ``t_us`` (awaited, from the peer); the next state's frames
        numbered ``seq``, ``seq + 1``. Returns ``GENERAL`` (nothing changed) or the next datagram's length in
        ``datagram.out`` (0: out of float32 range), ``+ LANDED_CHANGED`` if the ground contact changed.
        Positional: it runs every exchange."""
        w = self.world
        return _step(self._link, nbytes, t_us, seq, self._f, self._iv, w._wind_block, w.noise.block)


def verify() -> None:
    """``_step`` compiles the world's exchange, the controls check, the record and the datagram in, but numba keys
    its cache on this module only: ``sitl_common.jit.verify`` on a probe (a world with ground contact, wind,
    noise and a delay line, logging). Once per process; every HotPath is built after it (a stale cache never
    runs)."""
    jit.verify(_STEP, _probe, name="simlink.hotpath")


warm_up = verify


def _probe(fn) -> list:
    from mavlean import Encoder
    from simlink.config import load_config
    from simlink.world.config import validate_world
    from sitl_common import plantlink

    world_config = validate_world({
        "seed": 5, "sensors": {"position": {"noise_sigma": [0.01, 0.01, 0.02]}, "delay_steps": 2,
                               "dropout_prob": 0.2},
        "wind": {"mean_mps": [2.0, -1.0, 0.0], "turbulence": "light"}})
    world = World(params=load_config(None).vehicle, world=world_config,
                  initial_state=(0.0,) * 12, ground=True)
    world.exchange((0.0, 0.0, 0.0, 0.0), True)
    hot = HotPath(world=world, period_us=world.period_us, system_id=3, component_id=200, log=True)
    enc = Encoder(1, 1)
    got: list = []
    for k in range(8):  # on the ground, a hop (lift-off, landing)
        data = plantlink.encode_controls(enc, time_usec=2000 * k, controls=(0.9 if k == 2 else 0.0, 0.01, -0.02, 0.0),
                                         armed=True)
        hot.rx[:len(data)] = np.frombuffer(data, dtype=np.uint8)
        w = world
        code = fn(hot._link, len(data), 2000 * k, k, w._f, w._iv, w._wind_block, w.noise.block)
        got += [code, *w._f.tolist(), *w._iv.tolist(), *hot._link[_A_OUT:].tolist()]
    return got
