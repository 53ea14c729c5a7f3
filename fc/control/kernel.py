"""One tick of the PD+ESO cascade as a compiled kernel over flat arrays (numba), from the same math functions.

``Cascade`` (``fc.control.cascade``) keeps the schedule, the configuration and the interface; per tick it calls
``tick(s, p, flags, thrust, phi_d, theta_d, meas, sp)``, which runs the due loops and the six observers on

- ``s``, the controller state (float64, layout ``S_*`` below): observer states ``z1``, ``z2``, ``z3`` (six
  channels x, y, z, roll, pitch, yaw each), the unwrapped yaw, the attitude reference
  and its rate feed-forward, ``u_raw``, ``u_clip`` and the normalised controls;
- ``p``, the parameters (float64, layout ``P_*``), filled by ``Cascade.configure``;
  with rotors (``P_ROTORS``), ``u_clip`` is the virtual input the motor commands achieve and the controls are
  the four motor commands in 0..1 (``fc.control.allocation``);
- ``flags`` (``POS_DUE | ATT_DUE | OBS_DUE | OVERRIDE``); with ``OVERRIDE``, (``thrust``, ``phi_d``,
  ``theta_d``) of an attitude setpoint replace the position loop's output;
- ``meas`` = (x, y, z, vx, vy, vz, phi, theta, psi, p, q, r) and ``sp`` = (x, y, z, vx, vy, vz, ax, ay, az,
  yaw, yaw_rate), float64 arrays; paper frame (ENU, ZYX Euler), SI units.

It calls the math of ``fc.control.position``, ``fc.control.attitude`` and ``fc.estimation.eso`` (their
``*_core`` / ``eso_step`` functions, registered here as jitable), so there is one source of the equations.
``cascade_tick`` is the plain-Python function; ``tick`` is it compiled (numba, cached on disk). Compiled and
plain give the same floats bit for bit (tests/unit/test_kernel.py). Why compile: in the SITL stack the cascade
runs once per lockstep exchange, and as plain Python it was the largest single cost of the fc process.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba.extending import register_jitable

from fc.control import allocation, attitude, position
from fc.estimation import eso, hover_thrust
from sitl_common import frames

# ---- state layout (s) ------------------------------------------------------------------------------------
S_U_RAW = 0  # 4: U1..U4 before the clip
S_U_CLIP = 4  # 4: after the clip (what is sent, times u_M)
S_Z1 = 8  # 6: observer z1 of x, y, z, roll, pitch, yaw
S_Z2 = 14  # 6: z2
S_Z3 = 20  # 6: z3 (the disturbance estimates)
S_RECORD = 26  # s[:S_RECORD] is u_raw, u_clip, z1, z2, z3: the order of the onboard log's record (fc.log)
S_PSI = 26  # the unwrapped yaw (rad)
S_ATT_REF = 27  # 3: phi_d, theta_d, psi_d (rad)
S_RATE_REF = 30  # 2: phi_d, theta_d rate feed-forward (rad/s)
S_CTRL = 32  # 4: u_clip / u_M
S_LPF = 36  # 6: low-passed velocities (filtered_velocity output)
S_PF = 42  # 6: the prefiltered observer outputs y_f (channels whose prefilter is on)
S_REF_SET = 48  # 1 once a position tick (or an attitude override) has set the tilt reference, 0 after a reset
S_FF_TILT = 49  # 2: the reference's own tilt (phi, theta) at the last position tick (feed-forward from the reference)
S_FF_SET = 51  # 1 once a position tick has set S_FF_TILT (2 once it has differenced it), 0 after a reset or an override
# The hover thrust estimator (P_HTE; fc.estimation.hover_thrust): its estimate (normalised thrust), variance, learned
# acceleration noise variance, the residual's and the signed test ratio's low-passes, the last test ratio
S_HT = 52
S_HT_VAR = 53
S_HT_ACC_VAR = 54
S_HT_RES_LPF = 55
S_HT_RATIO_LPF = 56
S_HT_RATIO = 57
S_HT_SCALE = 58  # the thrust per unit of acceleration the loops use (u_M h / g of the last valid estimate)
S_HT_VALID_S = 59  # how long (s) the estimate has met PX4's validity condition
S_HT_GROUND = 60  # 1: on the ground since the last position tick (Cascade.reset_observers): no fusion
S_ACC_REF = 61  # 2: phi_d, theta_d angular acceleration feed-forward (rad/s^2; P_FF_ACC)
S_SIZE = 63

# ---- parameter layout (p) --------------------------------------------------------------------------------
P_KP_POS = 0  # 3
P_KD_POS = 3  # 3
P_KP_ATT = 6  # 3
P_KD_ATT = 9  # 3
P_DAMPING = 12  # 6: linear damping per channel (1/s)
P_K_COMP = 18  # 6: disturbance compensation gains (zero for PD alone)
P_BOUNDS = 24  # 4: u_M per control
P_GRAVITY = 28
P_TILT_MAX = 29
P_DT_OBS = 30
P_DT_POS = 31
P_LPF_GAIN = 32
P_FEEDFORWARD = 33  # 0: off; 1: the tilt reference's change; 2: the trajectory's own tilt's change (FF_REFERENCE)
P_ESO_ON = 34  # 0/1: the loops use the observers' z2 (else the measured rates)
P_FILTERED = 35  # 0/1: observer output is the low-passed velocity (Eq. 22)
# Observer settings per channel c (0..5: x, y, z, roll, pitch, yaw), options applied (ObserverConfig.channel_gains)
P_BETA = 36  # 18: beta_j of channel c at P_BETA + 3 c + j
P_ALPHA = 54  # 18: alpha_j, same layout
P_DELTA = 72  # 6: fal's linear zone per channel
P_FAL_SLOPE = 78  # 18: delta_c**(alpha_j - 1), same layout as beta
P_TAU = 96
P_PF_GAIN = 97  # 6: prefilter gain 1 - exp(-dt/tau) per channel; 0 = no prefilter
P_ROTORS = 103  # 0: the controls are U / u_M; else four motor commands (fc.control.allocation)
P_MIX = 104  # 16: the allocation's mix B^-1, row-major
P_EFF = 120  # 16: the effectiveness B, row-major
P_HTE = 136  # 0/1: the hover thrust estimator scales the thrust (MPC_USE_HTE)
P_HT_NOISE = 137  # HTE_HT_NOISE (normalised thrust/s)
P_HT_GATE = 138  # HTE_ACC_GATE (SD)
P_HT_VXY = 139  # HTE_VXY_THR (m/s)
P_HT_VZ = 140  # HTE_VZ_THR (m/s)
P_HT_MIN = 141  # the estimate's bounds (normalised thrust; HTE_THR_RANGE around P_HT_H0)
P_HT_MAX = 142
P_HT_H0 = 143  # the model's hover thrust MDL_G / LIM_THR_MAX: the estimate's start
P_HT_VAR0 = 144  # HTE_HT_ERR_INIT^2: its variance's start
P_FF_ACC = 145  # 0/1: with FF_REFERENCE, the trajectory's tilt acceleration fed forward too (Eq. 20's acc_ref)
P_SIZE = 146

FF_REFERENCE = 2.0  # P_FEEDFORWARD: the rate fed forward is the change of the tilt the reference alone demands
POS_DUE = 1
ATT_DUE = 2
OBS_DUE = 4
OVERRIDE = 8


def cascade_tick(s: np.ndarray, p: np.ndarray, flags: int, thrust: float, phi_d: float, theta_d: float,
                 meas: np.ndarray, sp: np.ndarray) -> tuple[float, float, float, float]:
    """Run the loops ``flags`` says are due and return the normalised controls; updates ``s`` in place."""
    psi = s[S_PSI] + frames.wrap_pi(meas[8] - s[S_PSI])  # continuous yaw: no 2 pi jump for the yaw observer
    s[S_PSI] = psi
    phi = meas[6]
    theta = meas[7]
    eso_on = p[P_ESO_ON] != 0.0
    feedforward = p[P_FEEDFORWARD] != 0.0
    hte = p[P_HTE] != 0.0
    if flags & POS_DUE:
        if hte:
            _hover_thrust(s, p, meas, psi)
        if flags & OVERRIDE:
            s[S_RATE_REF] = 0.0
            s[S_RATE_REF + 1] = 0.0
            s[S_ACC_REF] = 0.0
            s[S_ACC_REF + 1] = 0.0
            s[S_U_RAW] = thrust
            s[S_ATT_REF] = phi_d
            s[S_ATT_REF + 1] = theta_d
            s[S_REF_SET] = 1.0
            s[S_FF_SET] = 0.0
        else:
            vel = (s[S_Z2], s[S_Z2 + 1], s[S_Z2 + 2]) if eso_on else (meas[3], meas[4], meas[5])
            u1 = position.position_pd_core(
                (meas[0], meas[1], meas[2]), vel, (sp[0], sp[1], sp[2]), (sp[3], sp[4], sp[5]),
                (sp[6], sp[7], sp[8]), (s[S_Z3], s[S_Z3 + 1], s[S_Z3 + 2]),
                (p[P_KP_POS], p[P_KP_POS + 1], p[P_KP_POS + 2]), (p[P_KD_POS], p[P_KD_POS + 1], p[P_KD_POS + 2]),
                (p[P_DAMPING], p[P_DAMPING + 1], p[P_DAMPING + 2]), p[P_GRAVITY],
                (p[P_K_COMP], p[P_K_COMP + 1], p[P_K_COMP + 2]),
            )
            u_thrust, u_phi, u_theta = position.invert_core(u1, psi, p[P_TILT_MAX])
            if hte:  # the acceleration demanded of the vehicle as the estimator has it, not of the model mass
                u_thrust *= s[S_HT_SCALE]
            # The rate feed-forward is the tilt reference's change over one position period; the first reference
            # after a reset has no predecessor (the zeros there are no reference), so it feeds no rate forward: a
            # step from 0 to the helix's 44 deg tilt over 10 ms would command 77 rad/s and tumble the vehicle.
            if p[P_FEEDFORWARD] == FF_REFERENCE:
                # The tilt the trajectory alone demands (its acceleration, damping and gravity, along the setpoint
                # yaw): no measurement enters it, so position noise is not differenced into the rate reference.
                _, r_phi, r_theta = position.invert_core(
                    (sp[6] + p[P_DAMPING] * sp[3], sp[7] + p[P_DAMPING + 1] * sp[4],
                     sp[8] + p[P_DAMPING + 2] * sp[5] + p[P_GRAVITY]), sp[9], p[P_TILT_MAX])
                if s[S_FF_SET] != 0.0:
                    rate_phi = (r_phi - s[S_FF_TILT]) / p[P_DT_POS]
                    rate_theta = (r_theta - s[S_FF_TILT + 1]) / p[P_DT_POS]
                    # its acceleration: the rates' change, once there are two (Eq. 20's acc_ref, from the reference)
                    if p[P_FF_ACC] != 0.0 and s[S_FF_SET] == 2.0:
                        s[S_ACC_REF] = (rate_phi - s[S_RATE_REF]) / p[P_DT_POS]
                        s[S_ACC_REF + 1] = (rate_theta - s[S_RATE_REF + 1]) / p[P_DT_POS]
                    s[S_RATE_REF] = rate_phi
                    s[S_RATE_REF + 1] = rate_theta
                    s[S_FF_SET] = 2.0
                else:
                    s[S_FF_SET] = 1.0
                s[S_FF_TILT] = r_phi
                s[S_FF_TILT + 1] = r_theta
            elif feedforward and s[S_REF_SET] != 0.0:
                s[S_RATE_REF] = (u_phi - s[S_ATT_REF]) / p[P_DT_POS]
                s[S_RATE_REF + 1] = (u_theta - s[S_ATT_REF + 1]) / p[P_DT_POS]
            s[S_U_RAW] = u_thrust
            s[S_ATT_REF] = u_phi
            s[S_ATT_REF + 1] = u_theta
            s[S_REF_SET] = 1.0
    if flags & ATT_DUE:
        psi_d = sp[9]
        s[S_ATT_REF + 2] = psi_d
        errors = (phi - s[S_ATT_REF], theta - s[S_ATT_REF + 1], frames.wrap_pi(psi - psi_d))
        rate_refs = (s[S_RATE_REF], s[S_RATE_REF + 1], sp[10]) if feedforward else (0.0, 0.0, 0.0)
        acc_refs = (s[S_ACC_REF], s[S_ACC_REF + 1], 0.0)  # zero unless P_FF_ACC set them
        for i in range(3):
            rate = s[S_Z2 + 3 + i] if eso_on else meas[9 + i]
            s[S_U_RAW + 1 + i] = attitude.attitude_pd_core(
                errors[i], rate, rate_refs[i], acc_refs[i], s[S_Z3 + 3 + i], p[P_KP_ATT + i], p[P_KD_ATT + i],
                p[P_DAMPING + 3 + i], p[P_K_COMP + 3 + i],
            )
    for i in range(4):
        bound = p[P_BOUNDS + i]
        u = attitude.clip(s[S_U_RAW + i], bound)
        s[S_U_CLIP + i] = u
        s[S_CTRL + i] = u / bound
    if p[P_ROTORS] != 0.0:
        _allocate(s, p)
    if flags & OBS_DUE:
        _observe(s, p, meas, psi)
    return (s[S_CTRL], s[S_CTRL + 1], s[S_CTRL + 2], s[S_CTRL + 3])


def _allocate(s: np.ndarray, p: np.ndarray) -> None:
    """The clipped virtual inputs -> four motor commands (PX4's allocation) into the controls; ``u_clip`` becomes
    what they achieve, so the observers see the unallocatable remainder as disturbance."""
    m = allocation.allocate(p[P_MIX:P_MIX + 16], s[S_U_CLIP], s[S_U_CLIP + 1], s[S_U_CLIP + 2], s[S_U_CLIP + 3])
    b = p[P_EFF:P_EFF + 16]
    for j in range(4):
        s[S_CTRL + j] = m[j]
        s[S_U_CLIP + j] = allocation.achieved(b, m, j)


def _thrust_axis(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """The body z axis in the paper's frame at ZYX Euler angles: its x and y components, and the cosines of roll and
    pitch, whose product is its z component."""
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    return cph * sth * cps + sph * sps, cph * sth * sps - sph * cps, cph, cth


def _observe(s: np.ndarray, p: np.ndarray, meas: np.ndarray, psi: float) -> None:
    """Each ESO folds in this measurement and propagates with the clipped command it will see held."""
    phi = meas[6]
    theta = meas[7]
    ax, ay, cph, cth = _thrust_axis(phi, theta, psi)
    thrust = s[S_U_CLIP]
    if p[P_HTE] != 0.0:
        thrust /= s[S_HT_SCALE]  # the acceleration that thrust gives the vehicle, as the estimator has it
    known = (
        thrust * ax,
        thrust * ay,
        thrust * cph * cth - p[P_GRAVITY],
        s[S_U_CLIP + 1],
        s[S_U_CLIP + 2],
        s[S_U_CLIP + 3],
    )
    filtered = p[P_FILTERED] != 0.0
    if filtered:
        gain = p[P_LPF_GAIN]
        for i in range(6):
            rate = meas[3 + i] if i < 3 else meas[6 + i]  # vx, vy, vz, then the Euler rates
            s[S_LPF + i] += gain * (rate - s[S_LPF + i])
        outputs = (s[S_LPF], s[S_LPF + 1], s[S_LPF + 2], s[S_LPF + 3], s[S_LPF + 4], s[S_LPF + 5])
    else:
        outputs = (meas[0], meas[1], meas[2], phi, theta, psi)
    dt = p[P_DT_OBS]
    for i in range(6):
        y = outputs[i]
        gain = p[P_PF_GAIN + i]
        if gain != 0.0:
            y = eso.prefilter_step(s[S_PF + i], y, gain)
            s[S_PF + i] = y
        j = P_BETA + 3 * i
        a = P_ALPHA + 3 * i
        f = P_FAL_SLOPE + 3 * i
        z1, z2, z3, _ = eso.eso_step(
            s[S_Z1 + i], s[S_Z2 + i], s[S_Z3 + i], y, known[i], dt,
            p[j], p[j + 1], p[j + 2], p[a], p[a + 1], p[a + 2], p[P_DELTA + i],
            p[f], p[f + 1], p[f + 2], p[P_DAMPING + i], p[P_TAU], filtered,
        )
        s[S_Z1 + i] = z1
        s[S_Z2 + i] = z2
        s[S_Z3 + i] = z3


def _hover_thrust(s: np.ndarray, p: np.ndarray, meas: np.ndarray, psi: float) -> None:
    """PX4's hover thrust estimator at the position tick: one fusion of the z observer's vertical acceleration
    (its known input plus its disturbance estimate) at the thrust acting now; once the estimate has been valid
    for PX4's 2 s, the loops' thrust scale follows it, and each x, y, z observer's z3 takes the change of its known
    input, so its acceleration estimate (and the command) does not jump (PX4 moves its velocity integrator so)."""
    if s[S_HT_GROUND] != 0.0:  # on the ground (PX4: not in air): no fusion, not valid
        s[S_HT_GROUND] = 0.0
        s[S_HT_VALID_S] = 0.0
        return
    g = p[P_GRAVITY]
    ax, ay, cph, cth = _thrust_axis(meas[6], meas[7], psi)
    u = s[S_U_CLIP]
    scale = s[S_HT_SCALE]
    acc_z = u * cph * cth / scale - g + s[S_Z3 + 2]
    dt = p[P_DT_POS]
    coeff = hover_thrust.noise_scale(math.sqrt(meas[3] * meas[3] + meas[4] * meas[4]), meas[5], p[P_HT_VXY],
                                     p[P_HT_VZ])
    h, var, acc_var, res_lpf, ratio_lpf, ratio = hover_thrust.hte_fuse(
        s[S_HT], s[S_HT_VAR], s[S_HT_ACC_VAR], s[S_HT_RES_LPF], s[S_HT_RATIO_LPF], acc_z, u * cph * cth / p[P_BOUNDS],
        dt, p[P_HT_NOISE], p[P_HT_GATE], coeff, p[P_HT_MIN], p[P_HT_MAX], g)
    s[S_HT] = h
    s[S_HT_VAR] = var
    s[S_HT_ACC_VAR] = acc_var
    s[S_HT_RES_LPF] = res_lpf
    s[S_HT_RATIO_LPF] = ratio_lpf
    s[S_HT_RATIO] = ratio
    was_valid = s[S_HT_VALID_S] >= hover_thrust.VALID_HYSTERESIS_S
    if var < hover_thrust.VALID_VAR and (was_valid or ratio < 1.0):
        s[S_HT_VALID_S] += dt
    else:
        s[S_HT_VALID_S] = 0.0
    if s[S_HT_VALID_S] >= hover_thrust.VALID_HYSTERESIS_S:
        new = p[P_BOUNDS] * h / g
        change = u * (1.0 / new - 1.0 / scale)
        s[S_Z3] -= change * ax
        s[S_Z3 + 1] -= change * ay
        s[S_Z3 + 2] -= change * cph * cth
        s[S_HT_SCALE] = new


def reset_hover_thrust(s: np.ndarray, p: np.ndarray) -> None:
    """The estimator at its start (PX4's reset on disarm): the model's hover thrust, HTE_HT_ERR_INIT, PX4's
    acceleration noise; the loops' scale that of the model's hover thrust, not valid."""
    s[S_HT] = p[P_HT_H0]
    s[S_HT_VAR] = p[P_HT_VAR0]
    s[S_HT_ACC_VAR] = hover_thrust.ACC_VAR_INIT
    s[S_HT_RES_LPF] = 0.0
    s[S_HT_RATIO_LPF] = 0.0
    s[S_HT_RATIO] = 0.0
    s[S_HT_SCALE] = p[P_BOUNDS] * p[P_HT_H0] / p[P_GRAVITY]
    s[S_HT_VALID_S] = 0.0
    s[S_HT_GROUND] = 0.0


for _fn in (position.position_pd_core, position.invert_core, attitude.attitude_pd_core, attitude.clip,
            eso.eso_step, eso.prefilter_step, frames.wrap_pi, allocation.desaturation_gain, allocation.desaturate,
            allocation.inside_limits, allocation.allocate, allocation.achieved, _allocate, _thrust_axis, _observe,
            hover_thrust.noise_scale, hover_thrust.hte_fuse, _hover_thrust):
    register_jitable(_fn)  # plain Python when called from Python; compiled into ``tick``

#: ``cascade_tick`` compiled (the first call compiles, or loads numba's on-disk cache; that the cache holds today's
#: source of this file and the math modules it calls is ``sitl_common.jit.refresh_cache``'s job).
tick = numba.njit(cache=True)(cascade_tick)


def warm_up() -> None:
    """Load the compiled tick now (numba's cache; a cold one compiles) so the first real tick is on time: one call
    with the argument types fc passes (no loop due; unit parameters: no division by zero)."""
    tick(np.zeros(S_SIZE), np.ones(P_SIZE), 0, 0.0, 0.0, 0.0, np.zeros(12), np.zeros(11))
