"""The World's lockstep exchange around the physics: release, the compute-delay queue, the disturbance.

``step`` is what ``World.exchange`` does once its wind and noise blocks hold the rows the exchange takes: on the
first call it releases (``release``: the motors have been delivering the first command while held, and it fills
the compute-delay queue), then it queues the command and takes the one ``compute_delay_exchanges`` older, samples
the disturbance at every RK4 stage time of the exchange (``disturbance_rows``), advances the physics
(``simlink.world.kernel.exchange``) and case time by one period.

Written once, over arrays: ``World`` calls ``step`` compiled (``step_compiled``), and the in-process closed loop
(``gcs_scripts.experiments.campaign.batch``) compiles the very same functions into its kernel (``register_jitable``);
``NUMBA_DISABLE_JIT=1`` runs them as plain Python. Arrays: ``s``, ``p``, ``iv`` the kernel's float state,
parameters and integer state (``iv[I_FIFO]`` the queue's oldest row, ``iv[I_PERIOD]`` the exchange period);
``fifo`` (>= delay, 4) the compute-delay queue; ``table`` (components, ``simlink.disturbance.C_SIZE``) the
disturbance's components (``Disturbance.table``); ``rows`` (2 n + 1, 6) the disturbance rows (zero while nothing
acts); the rest as ``kernel.exchange`` takes them.
"""

from __future__ import annotations

import numba
from numba.extending import register_jitable

from simlink import disturbance as dist
from simlink.world import kernel as wk

for _fn in (dist.pulse_value, dist.half_sine_value, dist.one_minus_cosine_value, dist.sinusoid_value):
    register_jitable(_fn)


@register_jitable
def release(s, iv, fifo, ctrl):
    """Start the case with ``ctrl`` (the first armed command): the actuators hold it and it fills the queue."""
    iv[wk.I_RELEASED] = 1
    for i in range(4):
        s[wk.S_ACT + i] = ctrl[i]
    for j in range(iv[wk.I_COMPUTE_DELAY]):
        for i in range(4):
            fifo[j, i] = ctrl[i]
    iv[wk.I_FIFO] = 0


@register_jitable
def disturbance_rows(table, t0_s, n, h, rows):
    """The disturbance (``simlink.disturbance.Disturbance``: components add up in their windows
    ``start_s <= t < end_s``) at ``t0_s + j h / 2`` for j = 0 ... 2 n into ``rows``; ``False``, and ``rows``
    untouched, when no component acts anywhere in ``[t0_s, t0_s + n h]``."""
    t1_s = t0_s + n * h
    active = False
    for c in range(table.shape[0]):
        if table[c, dist.C_START] <= t1_s and t0_s < table[c, dist.C_END]:
            active = True
    if not active:
        return False
    half = 0.5 * h
    for j in range(2 * n + 1):
        t_s = t0_s + j * half
        for ch in range(6):
            rows[j, ch] = 0.0
        for c in range(table.shape[0]):
            start = table[c, dist.C_START]
            end = table[c, dist.C_END]
            if start <= t_s < end:
                shape = int(table[c, dist.C_SHAPE])
                amp = table[c, dist.C_AMP]
                freq = table[c, dist.C_FREQ]
                phase = table[c, dist.C_PHASE]
                if shape == 0:
                    v = dist.pulse_value(t_s, start, end, amp, freq, phase)
                elif shape == 1:
                    v = dist.half_sine_value(t_s, start, end, amp, freq, phase)
                elif shape == 2:
                    v = dist.one_minus_cosine_value(t_s, start, end, amp, freq, phase)
                else:
                    v = dist.sinusoid_value(t_s, start, end, amp, freq, phase)
                rows[j, int(table[c, dist.C_CHANNEL])] += v
    return True


@register_jitable
def step(s, p, iv, ctrl, fifo, table, rows, wind_block, hist, noise_block, env, out):
    """One exchange answering the current measurement with ``ctrl`` (released first if not yet): the command
    ``compute_delay_exchanges`` older is applied, the disturbance sampled into ``rows``, ``out.shape[0]`` physics
    steps, contact and the next measurement (``kernel.exchange``), case time + one period."""
    if iv[wk.I_RELEASED] == 0:
        release(s, iv, fifo, ctrl)
    delay = iv[wk.I_COMPUTE_DELAY]
    applied = (ctrl[0], ctrl[1], ctrl[2], ctrl[3])
    if delay > 0:
        head = iv[wk.I_FIFO]
        applied = (fifo[head, 0], fifo[head, 1], fifo[head, 2], fifo[head, 3])
        for i in range(4):
            fifo[head, i] = ctrl[i]
        iv[wk.I_FIFO] = head + 1 if head + 1 < delay else 0
    live = disturbance_rows(table, iv[wk.I_T] * 1e-6, iv[wk.I_N], p[wk.P_H], rows)
    if not live and iv[wk.I_DIST_LIVE] != 0:
        for j in range(rows.shape[0]):
            for ch in range(6):
                rows[j, ch] = 0.0
    iv[wk.I_DIST_LIVE] = 1 if live else 0
    wk.exchange(s, applied, p, rows, wind_block, hist, iv, noise_block, env, out)
    iv[wk.I_T] += iv[wk.I_PERIOD]


#: ``step`` compiled, for ``World.exchange`` (the closed loop compiles ``step`` into its own kernel instead).
step_compiled = numba.njit(cache=True)(step)
