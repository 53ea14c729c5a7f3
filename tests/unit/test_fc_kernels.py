"""fc's compiled kernels (``fc.exchange.exchange``, ``fc.control.kernel.tick``) equal their interpreted Python
source (``kernel.py_func``) exactly, on inputs that reach their branches. That the numba cache a process loads
holds today's source is ``sitl_common.jit.refresh_cache``'s job; this is the check that the compiled code is the
source's meaning (numba's typing and casts, float32 rounding, integer widths)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from reference.jitcheck import same

from fc import exchange as fx
from fc.commander import AIRBORNE
from fc.control import allocation
from fc.control import kernel as ck
from fc.state import RING, SLOT_FULL, SLOT_HAS_YAW, TASK_HOLD, TASK_OFFBOARD
from mavlean import Encoder
from sitl_common import plantlink


def exchange_probe(fn: Callable[..., int]) -> list[np.ndarray]:
    """Exchanges in each mode on fixed datagram-shaped inputs: a hold whose loops fall due at different
    exchanges, an OFFBOARD stream interpolated, promoted and propagated, the land detector's candidate branch,
    a disarmed exchange, a declined one; a repeat, a restart, a non-finite state, a lone ODOMETRY frame,
    SIM_OF_WAIT's hold; then the core's tick (``CORE_TICK``): an attitude target, a tick between the loops'
    (rotor commands flagged), the land detector saying LANDED, a disarmed answer."""
    enc = Encoder(1, 200)
    a = fx.new_arena()
    u8, state, c = fx.buffers_of(a), fx.record_of(a), fx.cascade_of(a)
    r = state[0]
    c[fx.C_S:fx.C_P] = np.linspace(-0.2, 0.3, ck.S_SIZE)
    p = c[fx.C_P:fx.C_IO]
    p[:] = np.linspace(0.5, 2.0, ck.P_SIZE)
    p[ck.P_FEEDFORWARD] = p[ck.P_ESO_ON] = 1.0
    p[ck.P_FILTERED] = p[ck.P_ROTORS] = 0.0
    p[ck.P_DELTA:ck.P_DELTA + 6] = 0.01
    r["plant_up"] = r["cmd_armed"] = r["armed"] = True
    r["task"] = TASK_OFFBOARD
    r["last_t"] = 1000
    r["due_us"] = 9000
    r["seq"] = 250
    r["system_id"], r["component_id"] = 1, 1
    r["log_channel"] = 3
    r["t_arm"] = 1000
    r["pos_period"], r["att_period"], r["obs_period"] = 10000, 4000, 2000
    r["pos_next"], r["att_next"], r["obs_next"] = 0, 0, 0
    r["land_state"] = AIRBORNE
    r["horizon_us"] = 5000
    r["sp_head"], r["sp_count"] = RING - 1, 3
    for k in range(3):
        i = (RING - 1 + k) % RING
        r["ring_stamp"][i], r["ring_received"][i] = 1000 + 3000 * k, 900 + 3000 * k
        r["ring_flags"][i] = (SLOT_FULL | SLOT_HAS_YAW) if k < 2 else SLOT_HAS_YAW
        r["ring"][i] = np.linspace(0.1 * k, -0.4, 11)
    r["hover_mps2"] = 9.81
    r["low_thrust"], r["max_vz"], r["max_vxy"] = 5.0, 0.25, 0.5
    r["contact_s"], r["landed_s"] = 0.014, 1.0
    r["sp"] = np.linspace(0.1, -0.4, 11)
    codes = []
    for k in range(9):
        t = 2000 * (k + 1)
        if k == 5:
            r["task"] = TASK_HOLD
        if k == 7:
            r["cmd_armed"] = r["armed"] = False
        st = (0.1 * k, -0.2, 1.0 + 0.01 * k, 0.05, -0.03, 0.4, 0.01, 0.002 * k, -0.01, 0.02, 0.0, -0.1)
        gram = plantlink.encode_state(enc, time_usec=t if k != 8 else 3000, state=st, accel_enu=(0.1, 0.0, 0.2),
                                      gravity_mps2=9.81)
        u8[:len(gram)] = np.frombuffer(gram, dtype=np.uint8)
        codes.append(fn(a, len(gram)))
    st = (0.0,) * 12
    grams = [plantlink.encode_state(enc, time_usec=t, state=st, accel_enu=(0.0, 0.0, 0.0), gravity_mps2=9.81)
             for t in (16000, 0, 20000, 22000, 24000)]
    grams[2] = plantlink.encode_state(enc, time_usec=20000, state=(math.nan,) * 12, accel_enu=(0.0, 0.0, 0.0),
                                      gravity_mps2=9.81)
    grams[3] = grams[3][12 + grams[3][1]:]
    for k, gram in enumerate(grams):
        r["lone"] = k == 3
        if k == 4:
            r["cmd_armed"] = r["of_wait"] = True
            r["main_mode"] = fx.OFFBOARD_MAIN
            r["newest_stamp"] = 24000
        u8[:len(gram)] = np.frombuffer(gram, dtype=np.uint8)
        codes.append(fn(a, len(gram)))
    r["lone"] = False
    r["contact_s"], r["landed_s"] = 0.0, 0.0
    r["override_u"] = (9.0, 0.1, -0.1)
    c[fx.C_IO:fx.C_SIZE] = np.linspace(-0.02, 0.03, 23)  # the core's reference and measurement: slow, level
    for k in range(5):
        r["t_now"] = 30000 + 2000 * k
        r["armed"] = k != 4
        r["ticked"] = k != 1
        r["override"] = k == 0
        p[ck.P_ROTORS] = 4.0 if k == 1 else 0.0
        codes.append(fn(a, fx.CORE_TICK))
    return [np.array(codes), a]


def tick_probe(fn: Callable[..., tuple[float, ...]]) -> list:
    """Ticks with every loop due on fixed non-trivial inputs (both branches of fal, the override, a downward
    demand that the inversion takes as no thrust along z, the rotors' allocation, both rate feed-forwards, the
    hover thrust estimator's fusion, on the ground and valid)."""
    s = np.zeros(ck.S_SIZE)
    p = np.linspace(0.5, 2.0, ck.P_SIZE)
    p[ck.P_HTE] = 0.0  # the hover thrust estimator off first, on at the end
    ck.reset_hover_thrust(s, p)
    p[ck.P_FEEDFORWARD] = p[ck.P_ESO_ON] = 1.0
    p[ck.P_FILTERED] = 0.0
    p[ck.P_DELTA:ck.P_DELTA + 6] = 0.01
    p[ck.P_PF_GAIN:ck.P_PF_GAIN + 3] = 0.0  # prefilter off on three channels, on (gains 1.9..2) on the others
    meas = np.linspace(-0.3, 0.4, 12)
    sp = np.linspace(0.2, -0.5, 11)
    due = ck.POS_DUE | ck.ATT_DUE | ck.OBS_DUE
    fn(s, p, due | ck.OVERRIDE, 9.0, 0.1, -0.1, meas, sp)
    high = meas * 0.5
    high[2] = 100.0  # far above the reference: u1z < 0
    first = fn(s, p, due, 0.0, 0.0, 0.0, high, sp)
    out = fn(s, p, due, 0.0, 0.0, 0.0, meas * 0.5, sp)
    # a quad's allocation, saturating (the bounds are small: the roll demand exceeds what the rotors give)
    px, py, km = allocation.quad_x_geometry(0.255)
    b = allocation.effectiveness(px_m=px, py_m=py, km_m=km, thrust_max_n=10.4, mass_kg=1.06,
                                 inertia_kgm2=(0.02, 0.02, 0.05))
    p[ck.P_EFF:ck.P_EFF + 16] = b.ravel()
    p[ck.P_MIX:ck.P_MIX + 16] = np.linalg.inv(b).ravel()
    p[ck.P_BOUNDS:ck.P_BOUNDS + 4] = (39.2, 400.0, 400.0, 30.0)
    rotors = fn(s, p, due, 0.0, 0.0, 0.0, meas, sp)
    p[ck.P_ROTORS] = 0.0
    virtual = fn(s, p, due, 0.0, 0.0, 0.0, meas * 0.7, sp)
    p[ck.P_FEEDFORWARD] = ck.FF_REFERENCE  # the rate feed-forward from the trajectory's tilt: set, then differenced
    fn(s, p, due, 0.0, 0.0, 0.0, meas, sp)
    reference = fn(s, p, due, 0.0, 0.0, 0.0, meas * 0.6, sp * 0.9)
    p[ck.P_HTE] = 1.0
    p[ck.P_HT_H0], p[ck.P_HT_MIN], p[ck.P_HT_MAX], p[ck.P_HT_VAR0] = 0.25, 0.05, 0.45, 0.01
    p[ck.P_BOUNDS], p[ck.P_GRAVITY], p[ck.P_HT_GATE] = 39.2, 9.8, 3.0
    ck.reset_hover_thrust(s, p)
    fused = fn(s, p, due, 0.0, 0.0, 0.0, meas * 0.5, sp)
    s[ck.S_HT_GROUND] = 1.0
    ground = fn(s, p, due, 0.0, 0.0, 0.0, meas * 0.5, sp)
    s[ck.S_HT_VAR], s[ck.S_HT_VALID_S] = 1e-5, 5.0
    valid = fn(s, p, due, 0.0, 0.0, 0.0, meas * 0.5, sp)
    return [(*first, *out, *rotors, *virtual, *reference, *fused, *ground, *valid), s]


def _flat(x: object) -> np.ndarray:
    if isinstance(x, np.ndarray):
        return x.astype(float).ravel()
    if isinstance(x, (list, tuple)):
        return np.concatenate([_flat(v) for v in x])
    return np.array([float(x)])  # type: ignore[arg-type]


@pytest.mark.parametrize(("kernel", "probe"), [(fx.exchange, exchange_probe), (ck.tick, tick_probe)],
                         ids=["fc.exchange", "fc.control.kernel"])
def test_compiled_kernel_equals_its_python_source_on_every_branch_the_probe_reaches(
        kernel: object, probe: Callable[[Callable[..., object]], list]) -> None:
    py_func = getattr(kernel, "py_func", kernel)  # (NUMBA_DISABLE_JIT=1: the kernel is its source)
    compiled, interpreted = probe(kernel), probe(py_func)  # type: ignore[arg-type]
    assert same(compiled, interpreted)
    assert np.count_nonzero(_flat(compiled)) > 10  # the probe reaches the kernel's code, not only zeros


def test_the_exchange_probe_reaches_every_answer_of_the_exchange() -> None:
    """What the probe covers: a repeat, a stale, a restarted, a non-finite and a held state; states answered by
    the exchange armed and disarmed (the periodic work due or not); the core's tick armed with the loops ticking,
    between them (no record), the land detector saying LANDED, and disarmed."""
    codes = [int(c) for c in exchange_probe(fx.exchange)[0]]
    assert {c for c in codes if c < 0} == {fx.AGAIN, fx.OLD, fx.RESTARTED, fx.BAD, fx.HOLD}
    flags = [c & 0xF for c in codes if c >= 0]
    assert {fx.ARMED | fx.LOGGED, fx.ARMED | fx.LOGGED | fx.DUE, fx.LOGGED | fx.DUE} <= set(flags[:9])
    assert flags[-5:] == [fx.ARMED | fx.LOGGED | fx.DUE | fx.LANDED_NOW, fx.ARMED | fx.DUE,
                          fx.ARMED | fx.LOGGED | fx.DUE, fx.ARMED | fx.LOGGED | fx.DUE, fx.LOGGED | fx.DUE]
