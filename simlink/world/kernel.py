"""One lockstep exchange of the world, compiled (numba), from the same model functions as the pure pieces.

Per physics step of ``h``: actuators (``simlink.world.actuators.lag_step`` per control, then ``u_M tanh`` and the
mass / inertia mismatch; with rotors per rotor command, ``simlink.world.rotors``, after the scheduled rotor
fault; a stuck rotor holds its command), environment (the additive disturbance and the wind's drag on the
air-relative velocity, ``damping * (w - v) = -damping v + damping w``: the wind enters as the acceleration
``damping * w`` beside the disturbance), RK4 of the rigid body (``simlink.plant.derivative_kernel``), the true
state into the delay line. Then once per exchange: contact (``simlink.world.contact.ground_core``) and sensors
(``simlink.world.sensors.measure_core`` on the state ``delay_steps`` old).

Arrays: ``s`` (``S_*``) the float state: true state, actuator states, bias walk, measurement (kept when
dropped), inputs applied over the last step, RK4 scratch; ``p`` the parameters (``P_*``); ``dist`` (2 n + 1, 6) the
disturbance at every RK4 stage time; ``wind_block`` the wind at every step instant from row ``iv[I_WIND]`` on
(linear in between; a block of n + 1 rows is steady wind and stays put); ``hist`` (R, 12) the delay line;
``iv`` (``I_*``) integer state; ``noise_block`` (B, 25) rows of noise, the next one ``iv[I_NOISE] + 1``;
``env`` (n or 0, 6) the injected disturbance at each step start (recorded if it has rows; the wind is logged
apart); ``out`` (n, 12) the state at each step start.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba.extending import register_jitable
from numpy.lib.stride_tricks import as_strided

from simlink.fast import rk4_step_into
from simlink.world import rotors
from simlink.world.actuators import lag_step
from simlink.world.contact import ground_core
from simlink.world.faults import DELAYED, in_force, lost_sample, lost_slot, odometry_fault, repeats_last
from simlink.world.sensors import ROW, measure_core

P_BOUNDS = 0  # 4: u_M per control
P_IN_SCALE = 4  # 4: 1 / mass_scale, 1 / inertia_scale (x3)
P_DAMPING = 8  # 6: the plant's true linear damping (1/s)
P_GRAVITY = 14
P_H = 15
P_DECAY = 16  # 4: exp(-h / tau)
P_MAX_STEP = 20  # 4: rate limit * h
P_SIGMA = 24  # 12
P_BIAS = 36  # 12
P_WALK = 48  # 12: bias_walk_sigma sqrt(T)
P_DROPOUT = 60
P_GROUND = 61  # 0/1
P_ROTORS = 62  # 0: the controls are U / u_M (tanh); 1: four rotor commands (simlink.world.rotors)
P_ROTOR_B = 63  # 16: the rotors' effectiveness B (virtual inputs per unit command), row-major
P_VIO_TYPE = 79  # the scenario's odometry failure (FAILURE_TYPE, 0 none: simlink.world.faults) ...
P_VIO_START = 80  # ... in force from this case time (s) ...
P_VIO_END = 81  # ... to this one
P_VIO_DELAY = 82  # a delayed odometry's extra delay (physics steps)
P_SIZE = 83

I_HEAD = 0  # the delay line's newest row
I_DELAY = 1  # delay_steps
I_LANDED = 2
I_DROPPED = 3
I_WIND = 4  # the wind block's row of the current instant
I_NOISE = 5  # the noise block's row of the current measurement (the kernel takes the next)
# The World's own integer state beyond the exchange's (``world_exchange`` neither reads nor writes these; the
# compiled hot path of the plant process does, ``simlink.link.hotpath``):
I_T = 6  # case time (us): 0 until release, then + period per exchange
I_RELEASED = 7  # 0/1
I_WIND_LEFT = 8  # rows of the wind block after the current instant's
I_NOISE_LEFT = 9  # rows of the noise block after the current measurement's
I_DIST_LIVE = 10  # 1: the last exchange's disturbance rows are not the zero block
I_TURBULENT = 11  # 0/1: the wind block is consumed (else it is steady wind and stays put)
I_COMPUTE_DELAY = 12  # world.compute_delay_exchanges
I_N = 13  # physics steps per exchange
I_R = 14  # rows of the delay line
I_FIFO = 15  # the compute-delay queue's oldest row (``simlink.world.step``)
I_PERIOD = 16  # the exchange period (us)
I_VIO_CMD = 17  # the commanded odometry failure (FAILURE_TYPE, 0 none) ...
I_VIO_ONSET = 18  # ... since this case time (us)
I_SIZE = 19

S_X = 0  # 12: the true rigid-body state
S_ACT = 12  # 4: actuator states (normalised)
S_WALK = 16  # 12: the sensors' bias walk
S_MEAS = 28  # 12: the measurement (kept when dropped)
S_APPLIED = 40  # 4: the inputs applied over the last physics step
S_XT = 44  # 12: RK4's stage scratch (no state: written before it is read, every step)
S_EFF = 56  # 4: each rotor's effectiveness (1 healthy; simlink.world.rotors)
S_FAULT = 60  # 5: the scheduled rotor fault: rotor, loss, onset (case time, us), 1 once applied, 1 stuck
S_STUCK = 65  # 4: each rotor's stuck command (simlink.world.rotors; negative: the rotor follows its command)
S_SIZE = 69

# The World's float arena (one array, so the plant process's hot path passes one argument for all of it):
# ``s`` (S_SIZE), ``p`` (P_SIZE), the disturbance's active span, then rows that depend on n (physics steps per
# exchange) and R (delay-line rows): the zero disturbance (2 n + 1, 6), the scratch states (n, 12), the delay
# line (R, 12).
F_S = 0
F_P = S_SIZE
F_DIST_LO = F_P + P_SIZE  # Disturbance.span: nothing acts outside [lo, hi)
F_DIST_HI = F_DIST_LO + 1
F_ROWS = F_DIST_HI + 1


@register_jitable
def grid(flat, rows, cols):
    """``flat[:rows * cols]`` (contiguous) as a (rows, cols) array in C order: a view, built inline when compiled
    (numba's ``reshape`` calls a helper of ~250 instructions)."""
    return as_strided(flat[:rows * cols], shape=(rows, cols), strides=(cols * flat.itemsize, flat.itemsize))


@register_jitable
def arena_offsets(n: int, rows: int) -> tuple[int, int, int, int]:
    """(zero disturbance, scratch, delay line, total size) in the float arena for ``n`` steps, ``rows``."""
    zd = F_ROWS
    scratch = zd + (2 * n + 1) * 6
    hist = scratch + n * 12
    return zd, scratch, hist, hist + rows * 12


for _fn in (lag_step, ground_core, measure_core, rotors.rotor_inputs, rotors.rotor_command, rotors.set_effectiveness,
            rotors.stick, rotors.scheduled_fault, in_force, lost_slot, repeats_last, lost_sample, odometry_fault):
    register_jitable(_fn)


def world_exchange(s, ctrl, p, dist, wind_block, hist, iv, noise_block, env, out):
    """Advance ``out.shape[0]`` physics steps with the command ``ctrl`` held, then contact and one sample."""
    x = s[S_X:S_X + 12]
    act = s[S_ACT:S_ACT + 4]
    walk = s[S_WALK:S_WALK + 12]
    meas = s[S_MEAS:S_MEAS + 12]
    applied = s[S_APPLIED:S_APPLIED + 4]
    w0 = iv[I_WIND]
    wind = wind_block[w0:]
    iv[I_WIND] = w0 + out.shape[0] if wind_block.shape[0] > out.shape[0] + 1 else 0
    iv[I_NOISE] += 1
    noise = noise_block[iv[I_NOISE]]
    n = out.shape[0]
    R = hist.shape[0]
    h = p[P_H]
    half = 0.5 * h
    sixth = h / 6.0
    g = p[P_GRAVITY]
    damping = (p[P_DAMPING], p[P_DAMPING + 1], p[P_DAMPING + 2], p[P_DAMPING + 3], p[P_DAMPING + 4],
               p[P_DAMPING + 5])
    D0 = damping[0]
    D1 = damping[1]
    D2 = damping[2]
    record = env.shape[0] > 0
    head = iv[I_HEAD]
    xt = s[S_XT:S_XT + 12]  # scratch in place: no allocation per exchange
    with_rotors = p[P_ROTORS] != 0.0
    rotor_b = p[P_ROTOR_B:P_ROTOR_B + 16]
    in_scale = p[P_IN_SCALE:P_IN_SCALE + 4]
    eff = s[S_EFF:S_EFF + 4]
    if with_rotors:
        stuck = s[S_STUCK:S_STUCK + 4]
        rotors.scheduled_fault(eff, stuck, act, s[S_FAULT:S_FAULT + 5], iv[I_T])
        c = (rotors.rotor_command(ctrl[0], stuck[0]), rotors.rotor_command(ctrl[1], stuck[1]),
             rotors.rotor_command(ctrl[2], stuck[2]), rotors.rotor_command(ctrl[3], stuck[3]))
    else:
        c = (ctrl[0], ctrl[1], ctrl[2], ctrl[3])
    for k in range(n):
        for i in range(12):
            out[k, i] = x[i]
        if with_rotors:
            for i in range(4):
                act[i] = lag_step(act[i], c[i], p[P_DECAY + i], p[P_MAX_STEP + i])
            rotors.rotor_inputs(act, eff, rotor_b, in_scale, applied)
        else:
            for i in range(4):
                act[i] = lag_step(act[i], c[i], p[P_DECAY + i], p[P_MAX_STEP + i])
                applied[i] = p[P_BOUNDS + i] * math.tanh(act[i]) * p[P_IN_SCALE + i]
        u = (applied[0], applied[1], applied[2], applied[3])
        j = 2 * k
        d0 = (dist[j, 0] + D0 * wind[k, 0], dist[j, 1] + D1 * wind[k, 1], dist[j, 2] + D2 * wind[k, 2],
              dist[j, 3], dist[j, 4], dist[j, 5])
        if record:
            for i in range(6):
                env[k, i] = dist[j, i]
        j = 2 * k + 1
        dm = (dist[j, 0] + D0 * 0.5 * (wind[k, 0] + wind[k + 1, 0]),
              dist[j, 1] + D1 * 0.5 * (wind[k, 1] + wind[k + 1, 1]),
              dist[j, 2] + D2 * 0.5 * (wind[k, 2] + wind[k + 1, 2]), dist[j, 3], dist[j, 4], dist[j, 5])
        j = 2 * k + 2
        d1 = (dist[j, 0] + D0 * wind[k + 1, 0], dist[j, 1] + D1 * wind[k + 1, 1], dist[j, 2] + D2 * wind[k + 1, 2],
              dist[j, 3], dist[j, 4], dist[j, 5])
        rk4_step_into(x, xt, u, d0, dm, d1, damping, g, h, half, sixth)
        head = head + 1
        if head == R:
            head = 0
        for i in range(12):
            hist[head, i] = x[i]
    iv[I_HEAD] = head
    if p[P_GROUND] > 0.0:
        dz = dist[2 * n, 2] + D2 * wind[n, 2]
        xs = (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11])
        acts, landed, new = ground_core(xs, applied[0], g, dz)
        iv[I_LANDED] = 1 if landed else 0
        if acts:
            for i in range(12):
                x[i] = new[i]
                hist[head, i] = new[i]
    # The odometry failure in force at the sample's case time (simlink.world.faults): a delayed one samples an
    # older state, one that repeats the last measurement samples into the scratch (the sensors' noise and bias
    # walk go on; a lost sample takes its height, attitude and rates from there), the others act on the sample.
    t_s = (iv[I_T] + iv[I_PERIOD]) * 1e-6
    ftype, onset_s = in_force(iv[I_VIO_CMD], iv[I_VIO_ONSET] * 1e-6, int(p[P_VIO_TYPE]), p[P_VIO_START],
                              p[P_VIO_END], t_s)
    elapsed_s = t_s - onset_s
    src = head - iv[I_DELAY] - (int(p[P_VIO_DELAY]) if ftype == DELAYED else 0)
    while src < 0:
        src += R
    dropped = measure_core(hist[src], noise, walk, p[P_SIGMA:P_SIGMA + 12], p[P_BIAS:P_BIAS + 12],
                           p[P_WALK:P_WALK + 12], p[P_DROPOUT], True, xt if repeats_last(ftype, elapsed_s) else meas)
    dropped = odometry_fault(ftype, elapsed_s, meas, dropped, xt)
    iv[I_DROPPED] = 1 if dropped else 0


exchange = numba.njit(cache=True)(world_exchange)


def warm_up() -> None:
    """Load the compiled exchange (numba's cache: the first exchange is then on time) with one call of no physics
    step in the argument types its callers pass. Whether the cache is today's source is
    ``sitl_common.jit.refresh_cache``'s to ensure."""
    exchange(np.zeros(S_SIZE), (0.0, 0.0, 0.0, 0.0), np.zeros(P_SIZE), np.zeros((1, 6)), np.zeros((1, 3)),
             np.zeros((1, 12)), np.zeros(I_SIZE, dtype=np.int64), np.zeros((1, ROW)), np.zeros((0, 6)),
             np.zeros((0, 12)))
