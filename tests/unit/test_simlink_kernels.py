"""simlink's compiled kernels equal their interpreted Python source (``kernel.py_func``) on inputs that reach their
branches: the link's step, the state datagram's writer, the World's step and the physics exchange. (That the cache
holds today's source is ``sitl_common.jit.refresh_cache``'s job; these hold the compiled code to its source.)"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from reference.jitcheck import same

from simlink.link import fastlink, hotpath, lockstep
from simlink.world import kernel as wk
from simlink.world import step as ws


def link_exchanges(fn: Any) -> list[tuple[int, float, np.ndarray]]:
    """Eight exchanges of a world with ground contact, wind, noise, dropouts and a delay line, logging: on the
    ground, a hop (lift-off, landing), rotor commands for virtual inputs (declined: GENERAL)."""
    from mavlean import Encoder
    from simlink.config import load_config
    from simlink.world.config import validate_world
    from simlink.world.pipeline import World
    from sitl_common import plantlink

    world_config = validate_world({
        "seed": 5, "sensors": {"position": {"noise_sigma": [0.01, 0.01, 0.02]}, "delay_steps": 2,
                               "dropout_prob": 0.2},
        "wind": {"mean_mps": [2.0, -1.0, 0.0], "turbulence": "light"}})
    world = World(params=load_config(None).vehicle, world=world_config, initial_state=(0.0,) * 12, ground=True,
                  reserve_bytes=hotpath.ARENA_LINK_BYTES)
    world.exchange((0.0, 0.0, 0.0, 0.0), True)
    hot = hotpath.HotPath(world=world, period_us=world.period_us, system_id=3, component_id=200, log_channel=1)
    ls = lockstep.Lockstep(period_us=world.period_us, record=hot.state)
    enc = Encoder(1, 1)
    got = []
    for k in range(8):
        data = plantlink.encode_controls(enc, time_usec=2000 * k, controls=(0.9 if k == 2 else 0.0, 0.01, -0.02, 0.0),
                                         armed=True, rotors=k == 5)
        hot.rx[:len(data)] = np.frombuffer(data, dtype=np.uint8)
        ls.sent_state(0.001 * k)
        code = fn(hot.arena, len(data), 0.001 * k + 0.0003, 1)
        got.append((*code, hot.arena.copy()))  # the link's record, the buffers, the log area, the World's arrays
    return got


def hotpath_probe(fn: Any) -> np.ndarray:
    return np.concatenate([np.concatenate(([code, deadline], arena)) for code, deadline, arena in link_exchanges(fn)])


def fastlink_probe(fn: Any) -> np.ndarray:
    """One state datagram in the air (the IMU's acceleration from the derivative), a dropped measurement."""
    s = np.zeros(wk.S_SIZE)
    s[wk.S_X:wk.S_X + 12] = np.linspace(-0.5, 0.6, 12)
    s[wk.S_MEAS:wk.S_MEAS + 12] = np.linspace(0.1, 1.2, 12)
    s[wk.S_APPLIED:wk.S_APPLIED + 4] = (10.0, 0.5, -0.3, 0.2)
    out, scratch = np.zeros(fastlink.DATAGRAM_BYTES, dtype=np.uint8), np.zeros(fastlink.SCRATCH_F32, dtype=np.float32)
    n = fn(out, scratch, scratch.view(np.uint8), s, np.array([0.1, -0.2, 0.3, 0.01, -0.02, 0.03]),
           np.array([1.0, -2.0, 0.5]), np.array([0.01, 0.01, 0.01, 0.15, 0.15, 0.06]), 9.8, False, True, 123456789,
           254, 3, 200)
    return out[:n].copy()


def step_probe(fn: Any) -> np.ndarray:
    """Four World steps: release, the compute-delay queue filling and turning over, the disturbance on and off."""
    n = 2
    s = np.linspace(-0.2, 0.3, wk.S_SIZE)
    s[wk.S_WALK:wk.S_WALK + 12] = 0.0
    p = np.linspace(0.1, 0.9, wk.P_SIZE)
    p[wk.P_BOUNDS:wk.P_BOUNDS + 4] = (39.2, 1000.0, 1000.0, 1000.0)
    p[wk.P_GRAVITY] = 9.8
    p[wk.P_H] = 1e-3
    p[wk.P_DROPOUT] = 0.0
    p[wk.P_GROUND] = 0.0
    iv = np.zeros(wk.I_SIZE, dtype=np.int64)
    iv[wk.I_DELAY] = 1
    iv[wk.I_COMPUTE_DELAY] = 2
    iv[wk.I_N] = n
    iv[wk.I_PERIOD] = 2000
    table = np.array([(0.0, 2.0, 0.0, 0.003, 1.5, 0.0, 0.0), (1.0, 5.0, 0.001, 0.005, 2.0, 0.0, 0.0),
                      (2.0, 0.0, 0.0, 0.004, -1.0, 0.0, 0.0), (3.0, 3.0, 0.0, 0.004, 0.7, 40.0, 0.3)])
    table.flags.writeable = False  # as ``Disturbance.table``: the signature World.exchange compiles
    fifo = np.zeros((2, 4))
    rows = np.zeros((2 * n + 1, 6))
    wind = np.linspace(3.0, 6.0, 10 * 3).reshape(10, 3)
    hist = np.tile(s[:12], (2, 1))
    noise = np.linspace(-1.0, 1.0, 6 * 25).reshape(6, 25)
    env = np.zeros((n, 6))
    out = np.zeros((n, 12))
    got: list[float] = []
    for k in range(4):
        fn(s, p, iv, (0.3 + k, -0.1, 0.2, 0.05 * k), fifo, table, rows, wind, hist, noise, env, out)
        got += [*s, *iv, *fifo.ravel(), *rows.ravel(), *hist.ravel(), *env.ravel(), *out.ravel()]
    return np.array(got)


def kernel_probe(fn: Any) -> np.ndarray:
    """The physics exchange with every model on: ground contact, dropouts, a scheduled then commanded odometry
    failure (drifting, delayed, garbage, off, intermittent), then four rotors, one failing and stuck."""
    n = 2
    s = np.linspace(-0.2, 0.3, wk.S_SIZE)
    s[wk.S_X + 2] = -0.001  # touching the ground: contact acts
    s[wk.S_WALK:wk.S_WALK + 12] = 0.0
    p = np.linspace(0.1, 0.9, wk.P_SIZE)
    p[wk.P_BOUNDS:wk.P_BOUNDS + 4] = (39.2, 1000.0, 1000.0, 1000.0)
    p[wk.P_GRAVITY] = 9.8
    p[wk.P_H] = 1e-3
    p[wk.P_MAX_STEP] = 1e-3
    p[wk.P_DROPOUT] = 0.01
    p[wk.P_GROUND] = 1.0
    dist = np.linspace(-0.5, 0.5, (2 * n + 1) * 6).reshape(2 * n + 1, 6)
    wind = np.linspace(3.0, 6.0, (8 * n + 2) * 3).reshape(8 * n + 2, 3)
    hist = np.tile(s[:12], (4, 1))
    p[wk.P_VIO_TYPE], p[wk.P_VIO_START], p[wk.P_VIO_END], p[wk.P_VIO_DELAY] = 4.0, 0.0, 1.0, 2.0
    iv = np.zeros(wk.I_SIZE, dtype=np.int64)
    iv[:6] = (0, 3, 0, 0, 1, 0)
    iv[wk.I_PERIOD] = 2000
    noise = np.linspace(-1.0, 1.0, 8 * 25).reshape(8, 25)
    noise[1, 24] = 0.5
    env = np.zeros((n, 6))
    out = np.zeros((n, 12))
    p[wk.P_ROTORS] = 0.0
    got: list[float] = []
    for cmd in (0, 6, 3, 1, 7):
        iv[wk.I_VIO_CMD] = cmd
        fn(s, (0.3, -0.1, 0.2, 0.05), p, dist, wind, hist, iv, noise, env, out)
        got += [*s, *hist.ravel(), *iv, *env.ravel(), *out.ravel()]
    iv[wk.I_VIO_CMD] = 0
    p[wk.P_ROTORS] = 1.0
    s[wk.S_EFF:wk.S_EFF + 4] = 1.0
    s[wk.S_FAULT:wk.S_FAULT + 5] = (2.0, 0.4, 0.0, 0.0, 1.0)
    s[wk.S_STUCK:wk.S_STUCK + 4] = (-1.0, 0.6, -1.0, -1.0)
    fn(s, (0.3, 1.2, -0.2, 0.25), p, dist, wind, hist, iv, noise, env, out)
    return np.array([*got, *s, *hist.ravel(), *iv, *env.ravel(), *out.ravel()])


KERNELS = {
    "hotpath.step": (hotpath.step, hotpath_probe),
    "fastlink.write_datagram": (fastlink.write_datagram, fastlink_probe),
    "world.step": (ws.step_compiled, step_probe),
    "world.kernel.exchange": (wk.exchange, kernel_probe),
}


@pytest.mark.parametrize("name", list(KERNELS))
def test_compiled_kernel_equals_its_python_source(name: str) -> None:
    kernel, probe = KERNELS[name]
    compiled = probe(kernel)
    assert same(compiled, probe(getattr(kernel, "py_func", kernel))), name
    assert np.count_nonzero(compiled) > 10, name  # the probe reaches the kernel's code, not only zeros


def test_the_link_step_probe_takes_exchanges_flags_the_lift_off_and_declines_rotor_commands() -> None:
    codes = [code for code, _, _ in link_exchanges(hotpath.step)]
    assert all(c & hotpath.LENGTH == 316 for c in codes[:5])  # taken: a 316-byte state datagram each
    assert [bool(c & hotpath.LANDED_CHANGED) for c in codes[:5]] == [False, False, True, False, False]
    assert codes[5:] == [hotpath.GENERAL] * 3  # rotor commands declined: t stays, the later replies are early
