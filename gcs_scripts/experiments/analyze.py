"""``sitl analyze``: the loop analysis of a gain set, per channel, in a named world (python-control).

Two analyses per channel (x, y, z, roll, pitch, yaw), both on the loop linearised at hover (small angles, yaw 0,
thrust = g), with the flight controller's configuration as flown (a case's position gains, a named controller of
the case book, a user's YAML) and the world's actuator lag and delays:

1. **The loop** (continuous time; every delay a Pade approximation of order ``PADE_ORDER``): the plant channel
   ``x'' = b u_applied - c x'`` (``b`` = the controller's model over the true vehicle: 1 / mass or inertia
   scale), a first-order actuator lag, the compute delay, the measurement delay, the hold of each loop (half a
   period) and, with the ESO on, one observer step (Han's discrete form uses the estimate propagated from the
   previous tick). The ESO is linearised in fal's linear zone (gains ``beta_i delta**(alpha_i - 1)``: what the
   observer is for errors of the size of the noise). x and y include the closed attitude loop of pitch / roll
   (and the x, y observers are fed the *measured* attitude, as the cascade does). Reported: the closed-loop
   poles (stable or not; the rightmost ones), gain / phase / delay margins with the loop broken at the channel's
   command, and the gain from white measurement noise (sampled at the observer rate) to that command, as an RMS
   ratio and as the peak of its frequency response.
2. **The paper's circle criterion** (Section 3.3, Lemma 1): the ESO's correction ``beta_i fal_i(e)`` is the
   Lurie system's nonlinearity. fal's gain ``fal(e) / e`` lies in ``[e_max**(alpha - 1), delta**(alpha - 1)]``
   for ``|e| <= e_max`` (Eq. 39-41 with the paper's phi_2 = delta**(alpha-1); the paper's phi_1 = 0 is the limit
   e_max -> inf, which no loop with integrating observer states passes). As in the paper's Lurie form (Eq. 31)
   the three stages share one normalised factor ``kappa in [kappa_min, 1]`` (the most nonlinear stage's,
   ``kappa_min = (e_max / delta)**(alpha_min - 1)``). With ``G(s)`` the linear part from the correction to ``e``:
   (1) ``1 + k G`` has no zeros in the right half-plane for every k of the sector (checked on a grid), and
   (2) ``Re[conj(1 + k1 G(jw)) (1 + k2 G(jw))] >= 0`` for all w. The margin is the smallest cosine of the angle
   between the two (>= 0 passes). A linear ESO (alpha = 1) has the sector [1, 1]: the criterion is then the
   closed loop's stability.

Worlds: the simlink worlds (``simlink/worlds``: ``ideal``, ``mocap``, ``rtk``, ``realistic``, or a world YAML),
as :func:`from_world_config` reads them: actuator lag, measurement and compute delay, mass and inertia scale,
sensor noise, the plant's extra damping.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import control as ct
import numpy as np

from fc.config import FcConfig

CHANNELS = ("x", "y", "z", "roll", "pitch", "yaw")
PADE_ORDER = 3
FREQS = np.geomspace(1e-2, 1e5, 4000)  # rad/s: the grid of every frequency-domain check
#: rad/s: the grid the gain and phase margins are read from (python-control interpolates between its points):
#: on 150 loops of the tune's range it gives FREQS's margins to 4e-5 deg and 1e-5 dB, in a tenth of the time
MARGIN_FREQS = np.geomspace(1e-2, 1e5, 400)
E_MAX = 1.0  # the error range (m or rad) the circle criterion's sector covers


@dataclass(frozen=True)
class LoopWorld:
    """What the linear analysis needs of a world (SI units)."""

    name: str = "ideal"
    motor_tau_s: float = 0.0
    meas_delay_s: float = 0.0
    compute_delay_s: float = 0.0
    mass_scale: float = 1.0  # true mass / the controller's model
    inertia_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    pos_noise_m: float = 0.0
    att_noise_rad: float = 0.0
    vel_noise_mps: float = 0.0
    rate_noise_radps: float = 0.0
    extra_damping_per_s: tuple[float, float, float, float, float, float] = (0.0,) * 6  # the plant's, not fc's
    source: str = "built-in"

    @property
    def noise(self) -> tuple[float, ...]:
        return (self.pos_noise_m,) * 3 + (self.att_noise_rad,) * 3

    @property
    def rate_noise(self) -> tuple[float, ...]:
        return (self.vel_noise_mps,) * 3 + (self.rate_noise_radps,) * 3

    def gain(self, channel: int) -> float:
        """``b``: acceleration the plant gives per unit commanded (model over truth)."""
        return 1.0 / (self.mass_scale if channel < 3 else self.inertia_scale[channel - 3])


WORLDS = {"ideal": LoopWorld()}


def from_world_config(world: Any, *, name: str, sim_config: str | Path | None = None) -> LoopWorld:
    """What the linear analysis takes of a simlink world (``simlink.world.config.WorldConfig``): the slowest
    actuator lag, the measurement delay (physics steps) and the compute delay (exchanges) in seconds, the mass
    and inertia scales, each sensor's largest noise sigma, and the damping the world adds to the plant (rotor
    drag, drag mismatch). Not in the linear loop: biases, dropouts, the wind (its mean is a constant
    disturbance; the turbulence an input, not a property of the loop)."""
    from simlink.config import load_config as load_sim_config
    from simlink.world.config import WorldConfig
    from simlink.world.pipeline import true_damping

    simc = load_sim_config(sim_config)
    s = world.sensors
    extra = tuple(a - b for a, b in zip(true_damping(simc.vehicle, world), true_damping(simc.vehicle, WorldConfig())))
    return LoopWorld(
        name=name, motor_tau_s=max(world.actuators.tau_s),
        meas_delay_s=s.delay_steps / simc.physics.rate_hz,
        compute_delay_s=world.compute_delay_exchanges / simc.link.exchange_hz,
        mass_scale=world.mismatch.mass_scale, inertia_scale=(world.mismatch.inertia_scale,) * 3,
        pos_noise_m=max(s.position.noise_sigma), att_noise_rad=max(s.attitude.noise_sigma),
        vel_noise_mps=max(s.velocity.noise_sigma), rate_noise_radps=max(s.rates.noise_sigma),
        extra_damping_per_s=extra, source=f"simlink world {name!r}",  # type: ignore[arg-type]
    )


def load_world(name_or_file: str, *, sim_config: str | Path | None = None) -> LoopWorld:
    """A simlink world by name (``simlink/worlds``: ideal, mocap, rtk, realistic) or world YAML file, as the
    linear analysis sees it; ``ValueError`` naming the choices."""
    from simlink.world.config import load_world as load_sim_world
    from simlink.world.config import world_names
    from sitl_common.config import ConfigError

    try:
        world = load_sim_world(name_or_file)
    except ConfigError as exc:
        raise ValueError(str(exc)) from None
    name = name_or_file if name_or_file in world_names() else Path(name_or_file).stem
    return from_world_config(world, name=name, sim_config=sim_config)


# ---- building blocks (python-control I/O systems with named signals) --------------------------------------------
def _delay(seconds: float, inp: str, out: str, name: str) -> ct.StateSpace:
    if seconds <= 0.0:
        return ct.ss([], [], [], [[1.0]], inputs=inp, outputs=out, name=name)
    num, den = ct.pade(seconds, PADE_ORDER)
    return ct.tf2ss(ct.tf(num, den), inputs=inp, outputs=out, name=name)


def _lag(tau_s: float, inp: str, out: str, name: str) -> ct.StateSpace:
    if tau_s <= 0.0:
        return ct.ss([], [], [], [[1.0]], inputs=inp, outputs=out, name=name)
    return ct.tf2ss(ct.tf([1.0], [tau_s, 1.0]), inputs=inp, outputs=out, name=name)


@dataclass(frozen=True)
class ChannelLaw:
    """One channel's controller, linearised: PD on the measured output (velocity: ESO z2 or measured), the
    compensation ``-k z3``, the ESO's effective linear gains ``b_eff`` (fal's inner slope applied)."""

    kp: float
    kd: float
    k_comp: float
    eso: bool
    b_eff: tuple[float, float, float]
    damping: float
    prefilter_tau_s: float
    known_is_command: bool  # the ESO's known input is this channel's own command (z, attitude) or external (x, y)
    slopes: tuple[float, float, float] = (1.0, 1.0, 1.0)
    alpha_min: float = 1.0
    delta: float = 0.01


def channel_law(config: FcConfig, channel: int) -> ChannelLaw:
    obs = config.observer
    beta, alpha, delta = obs.channel_gains(channel)
    slopes = tuple(delta ** (a - 1.0) for a in alpha)
    if channel < 3:
        kp, kd = config.position.kp[channel], config.position.kd[channel]
    else:
        kp, kd = config.attitude.kp[channel - 3], config.attitude.kd[channel - 3]
    return ChannelLaw(
        kp=kp, kd=kd, k_comp=obs.compensation[channel] if obs.enabled else 0.0, eso=obs.enabled,
        b_eff=tuple(b * s for b, s in zip(beta, slopes)), damping=config.model.damping_per_s()[channel],
        prefilter_tau_s=obs.prefilter_tau_s[channel], known_is_command=channel >= 2, slopes=slopes,
        alpha_min=min(alpha), delta=delta,
    )


def _controller(law: ChannelLaw, p: str, *, inj_scale: float = 1.0, open_injection: bool = False
                ) -> ct.StateSpace:
    """Inputs ``{p}ym`` (measured output), ``{p}vm`` (measured rate), ``{p}r`` (reference), ``{p}am`` (known
    acceleration, external channels only) and, if ``open_injection``, ``{p}w`` (the ESO's correction, for the
    circle criterion); outputs ``{p}u`` (command) and ``{p}e`` (the ESO's error z1 - y)."""
    inputs = [f"{p}ym", f"{p}vm", f"{p}r", f"{p}am"] + ([f"{p}w"] if open_injection else [])
    outputs = [f"{p}u", f"{p}e"]
    ni = len(inputs)
    if not law.eso:
        D = np.zeros((2, ni))
        D[0, :3] = (-law.kp, -law.kd, law.kp)
        return ct.ss(np.zeros((0, 0)), np.zeros((0, ni)), np.zeros((2, 0)), D, inputs=inputs, outputs=outputs,
                     name=f"{p}ctrl")
    pf = law.prefilter_tau_s > 0.0
    n = 4 if pf else 3
    b = np.array(law.b_eff) * inj_scale
    A = np.zeros((n, n))
    B = np.zeros((n, ni))
    A[0, 1] = 1.0
    A[1, 1] = -law.damping
    A[1, 2] = 1.0
    C = np.zeros((2, n))
    D = np.zeros((2, ni))
    # e = z1 - y_eso, y_eso = y_f (prefilter state) or y_m
    C[1, 0] = 1.0
    if pf:
        A[3, 3] = -1.0 / law.prefilter_tau_s
        B[3, 0] = 1.0 / law.prefilter_tau_s
        C[1, 3] = -1.0
    else:
        D[1, 0] = -1.0
    if open_injection:  # z' += -b w
        B[:3, 4] = -b
    else:  # z' += -b e
        A[:3, :] -= np.outer(b, C[1])
        B[:3, :] -= np.outer(b, D[1])
    # u = -kp (y_m - r) - kd z2 - k z3
    C[0, 1] = -law.kd
    C[0, 2] = -law.k_comp
    D[0, 0] = -law.kp
    D[0, 2] = law.kp
    if law.known_is_command:  # z2' += u
        A[1, :] += C[0]
        B[1, :] += D[0]
    else:
        B[1, 3] = 1.0
    return ct.ss(A, B, C, D, inputs=inputs, outputs=outputs, name=f"{p}ctrl")


def _plant(b: float, c: float, p: str) -> ct.StateSpace:
    """``x'' = b ua - c x'``: input ``{p}ua``, outputs ``{p}x`` and ``{p}v``."""
    A = np.array([[0.0, 1.0], [0.0, -c]])
    return ct.ss(A, [[0.0], [b]], np.eye(2), [[0.0], [0.0]], inputs=f"{p}ua", outputs=[f"{p}x", f"{p}v"],
                 name=f"{p}plant")


def _channel_blocks(law: ChannelLaw, world: LoopWorld, channel: int, p: str, *, hold_s: float, eso_step_s: float,
                    inj_scale: float = 1.0, open_injection: bool = False) -> list[ct.StateSpace]:
    """Controller, command path (hold, compute delay, lag), plant, measurement delay and noise of one channel.
    The command enters the actuator path as ``{p}uc`` (connect ``{p}u`` to it to close the loop)."""
    cmd_delay = hold_s + world.compute_delay_s + (eso_step_s if law.eso else 0.0)
    return [
        _controller(law, p, inj_scale=inj_scale, open_injection=open_injection),
        _delay(cmd_delay, f"{p}uc", f"{p}ud", f"{p}cd"),
        _lag(world.motor_tau_s, f"{p}ud", f"{p}ua", f"{p}lag"),
        _plant(world.gain(channel), law.damping + world.extra_damping_per_s[channel], p),
        _delay(world.meas_delay_s, f"{p}x", f"{p}xd", f"{p}md"),
        _delay(world.meas_delay_s, f"{p}v", f"{p}vd", f"{p}vdl"),
        ct.summing_junction(inputs=[f"{p}xd", f"{p}n"], output=f"{p}ym", name=f"{p}noise"),
        ct.summing_junction(inputs=[f"{p}vd", f"{p}nv"], output=f"{p}vm", name=f"{p}vpass"),
    ]


def _system(config: FcConfig, world: LoopWorld, channel: int, *, open_loop: bool, inj_scale: float = 1.0,
            open_injection: bool = False) -> ct.InterconnectedSystem:
    """The linearised loop of ``channel``. Inputs: ``uin`` (the command path's input, when ``open_loop``), ``n``
    and ``nv`` (noise on the channel's measured output and rate), ``w`` (ESO correction, when
    ``open_injection``). Outputs: ``u`` (the command), ``e`` (the ESO error)."""
    rates = config.rates
    eso_step = 1.0 / rates.observer_hz
    law = channel_law(config, channel)
    g = config.model.gravity_mps2
    blocks: list[Any] = []
    if channel in (0, 1):  # x or y: position loop around the closed pitch (x) or roll (y) loop
        inner = 4 if channel == 0 else 3
        sign = 1.0 if channel == 0 else -1.0  # x'' = g theta; y'' = -g phi
        ilaw = channel_law(config, inner)
        blocks += _channel_blocks(ilaw, world, inner, "a_", hold_s=0.5 / rates.attitude_hz, eso_step_s=eso_step)
        # (inputs left unconnected are zero: a_n, a_am; p_r)
        blocks.append(ct.summing_junction(inputs=["a_u"], output="a_uc", name="a_close"))
        # the position command u1 becomes the angle reference sign u1 / g, held for the position loop's period
        blocks.append(_delay(0.5 / rates.position_hz, "p_uc", "p_ucd", "p_hold"))
        blocks.append(ct.ss([], [], [], [[sign / g]], inputs="p_ucd", outputs="a_r", name="p_invert"))
        # translation: x'' = sign g angle - c x'
        A = np.array([[0.0, 1.0], [0.0, -law.damping - world.extra_damping_per_s[channel]]])
        blocks.append(ct.ss(A, [[0.0], [sign * g]], np.eye(2), [[0.0], [0.0]], inputs="a_x",
                            outputs=["p_x", "p_v"], name="p_plant"))
        blocks += [_delay(world.meas_delay_s, "p_x", "p_xd", "p_md"),
                   _delay(world.meas_delay_s, "p_v", "p_vd", "p_vdl"),
                   ct.summing_junction(inputs=["p_xd", "p_n"], output="p_ym", name="p_noise"),
                   ct.summing_junction(inputs=["p_vd", "p_nv"], output="p_vm", name="p_vpass"),
                   # the x / y observer is told sign g * (measured angle)
                   _delay(world.meas_delay_s, "a_x", "a_xm", "p_amd"),
                   ct.ss([], [], [], [[sign * g]], inputs="a_xm", outputs="p_am", name="p_known"),
                   _controller(law, "p_", inj_scale=inj_scale, open_injection=open_injection)]
    else:
        hold = 0.5 / (rates.position_hz if channel == 2 else rates.attitude_hz)
        blocks += _channel_blocks(law, world, channel, "p_", hold_s=hold, eso_step_s=eso_step, inj_scale=inj_scale,
                                  open_injection=open_injection)
    inplist = ["p_n", "p_nv"] + (["p_w"] if open_injection else [])
    if open_loop:
        blocks.append(ct.summing_junction(inputs=["uin"], output="p_uc", name="p_open"))
        inplist = ["uin", *inplist]
    else:
        blocks.append(ct.summing_junction(inputs=["p_u"], output="p_uc", name="p_close"))
    return ct.interconnect(blocks, inplist=inplist, outlist=["p_u", "p_e"], check_unused=False)


# ---- the analyses ---------------------------------------------------------------------------------------------
@dataclass
class ChannelResult:
    channel: str
    stable: bool
    rightmost_poles: list[complex]
    gain_margin_db: float
    phase_margin_deg: float
    crossover_radps: float
    delay_margin_ms: float
    noise_rms_gain: float  # RMS command per RMS white noise on the measured output (sampled at the observer rate)
    noise_peak_gain: float  # peak of |T_{n -> u}(j w)|
    rate_noise_rms_gain: float  # the same for noise on the measured rate (used by PD alone)
    noise_to_command_rms: float  # with the world's noise levels on both
    circle: dict[str, Any] = field(default_factory=dict)


def _db(x: float) -> float:
    return 20.0 * math.log10(x) if x > 0 and math.isfinite(x) else math.inf


def analyze_channel(config: FcConfig, world: LoopWorld, channel: int, *, e_max: float = E_MAX,
                    circle: bool = True, noise: bool = True) -> ChannelResult:
    """The loop analysis of one channel (module docstring); ``circle=False`` skips the circle criterion,
    ``noise=False`` the noise gains (NaN: stability and margins only, e.g. ``sitl tune``'s constraint).

    With the hover thrust estimator on (``MPC_USE_HTE``) the loop is taken with its estimate converged: the thrust
    scaled by the true hover thrust over the model's, so x, y and z see the model's input gain whatever the mass."""
    if config.hover_thrust.enabled:
        world = replace(world, mass_scale=1.0)
    closed = _system(config, world, channel, open_loop=False)
    poles = closed.poles()
    stable = bool(np.all(poles.real < 0.0))
    rightmost = sorted(poles, key=lambda z: -z.real)[:4]
    opened = _system(config, world, channel, open_loop=True)
    ss_open = ct.ss(opened)
    loop = -ct.ss(ss_open.A, ss_open.B[:, [0]], ss_open.C[[0], :], ss_open.D[[0], [0]])  # L = -u / uin
    # margins from the frequency response (robust for any order; the Pade poles stay far above the crossovers)
    gm, pm, _sm, _wpc, wgc, _wms = ct.stability_margins(ct.frd(loop, MARGIN_FREQS))
    delay_margin = math.radians(pm) / wgc * 1e3 if wgc and math.isfinite(wgc) and wgc > 0 and pm > 0 else 0.0
    ss_closed = ct.ss(closed)
    fs = float(config.rates.observer_hz)
    nyquist = math.pi * fs
    w = np.unique(np.concatenate([np.geomspace(1e-2, nyquist, 6000), np.linspace(0.0, nyquist, 4001)[1:]]))

    def gains(column: int) -> tuple[float, float]:
        """RMS and peak gain from white noise at input ``column`` to the command. Discrete white noise of
        variance s^2 at fs has the flat two-sided PSD s^2 / fs over |f| < fs / 2."""
        if not stable:
            return math.inf, math.inf
        if not noise:
            return math.nan, math.nan
        t_nu = ct.ss(ss_closed.A, ss_closed.B[:, [column]], ss_closed.C[[0], :], ss_closed.D[[0], [column]])
        mag = np.abs(t_nu(1j * w)).ravel()
        return float(math.sqrt(2.0 / fs * np.trapezoid(mag**2, w / (2 * math.pi)))), float(mag.max())

    rms_gain, peak_gain = gains(0)
    rate_gain, _ = gains(1)
    total = math.hypot(rms_gain * world.noise[channel], rate_gain * world.rate_noise[channel]) if stable else math.inf
    total = total if noise or not stable else math.nan
    result = ChannelResult(
        channel=CHANNELS[channel], stable=stable, rightmost_poles=[complex(z) for z in rightmost],
        gain_margin_db=_db(gm), phase_margin_deg=float(pm), crossover_radps=float(wgc),
        delay_margin_ms=float(delay_margin), noise_rms_gain=rms_gain, noise_peak_gain=peak_gain,
        rate_noise_rms_gain=rate_gain, noise_to_command_rms=total,
    )
    result.circle = circle_criterion(config, world, channel, e_max=e_max) if circle else {"applies": False,
                                                                                          "why": "not run"}
    return result


def _circle_at(G: ct.StateSpace, k1: float) -> tuple[list[float], float]:
    """Lemma 1 on ``G`` for the normalised sector [k1, 1]: the k of a grid with closed-loop poles in the right
    half-plane (condition 1), and the smallest cosine of condition 2 (>= 0 holds)."""
    unstable = [float(k) for k in (np.geomspace(k1, 1.0, 16) if k1 < 1.0 else (1.0,))
                if np.any(ct.feedback(G, k).poles().real >= 0.0)]
    g = G(1j * FREQS).ravel()
    one = 1.0 + k1 * g
    two = 1.0 + g
    cosine = np.real(np.conj(one) * two) / np.maximum(np.abs(one) * np.abs(two), 1e-300)
    return unstable, float(cosine.min())


def circle_criterion(config: FcConfig, world: LoopWorld, channel: int, *, e_max: float = E_MAX) -> dict[str, Any]:
    """The paper's Lemma 1 on the channel's Lurie form (module docstring). Keys: applies, passed, sector (the
    physical fal gain range of the most nonlinear stage for |e| <= e_max), sector_normalised, margin (the
    smallest cosine of condition 2), unstable_k (frozen gains of the sector whose loop is unstable), linear, and
    e_max_pass: the largest error range (up to 1e3 delta) over which the criterion holds (0 if none)."""
    law = channel_law(config, channel)
    if not law.eso:
        return {"applies": False, "why": "no observer (PD alone)"}
    a = law.alpha_min
    sys = ct.ss(_system(config, world, channel, open_loop=False, open_injection=True))
    # G: from the correction w (input 2) to -e (output 1): e = -G w, w = kappa e (negative feedback)
    G = -ct.ss(sys.A, sys.B[:, [2]], sys.C[[1], :], sys.D[[1], [2]])

    def k_of(e: float) -> float:
        return 1.0 if a == 1.0 else min(1.0, (e / law.delta) ** (a - 1.0))

    k1 = k_of(e_max)
    unstable, margin = _circle_at(G, k1)
    passed = not unstable and margin >= 0.0
    if a == 1.0:
        e_pass = math.inf if passed else 0.0
    else:  # bisection on log(e) between delta (sector [1, 1]) and 1e3 delta
        lo, hi = 0.0, 3.0
        first_unstable, first_margin = _circle_at(G, 1.0)
        if first_unstable or first_margin < 0.0:
            e_pass = 0.0
        else:
            ok_hi = not (r := _circle_at(G, k_of(law.delta * 10**hi)))[0] and r[1] >= 0.0
            if ok_hi:
                lo = hi
            else:
                for _ in range(12):
                    mid = 0.5 * (lo + hi)
                    u, m = _circle_at(G, k_of(law.delta * 10**mid))
                    lo, hi = (mid, hi) if (not u and m >= 0.0) else (lo, mid)
            e_pass = law.delta * 10**lo
    base = law.delta ** (a - 1.0)
    return {"applies": True, "passed": bool(passed), "sector": [float(base * k1), float(base)],
            "sector_normalised": [float(k1), 1.0], "e_max": e_max, "margin": margin,
            "unstable_k": unstable[:3], "linear": a == 1.0, "e_max_pass": float(e_pass)}


def analyze(config: FcConfig, world: LoopWorld) -> list[ChannelResult]:
    return [analyze_channel(config, world, c) for c in range(6)]


def _fmt_poles(poles: list[complex]) -> str:
    return ", ".join(f"{z.real:.3g}{z.imag:+.3g}j" if abs(z.imag) > 1e-9 else f"{z.real:.3g}" for z in poles[:2])


def format_table(results: list[ChannelResult], *, title: str) -> str:
    lines = [title, "",
             "| channel | stable | rightmost poles | GM dB | PM deg | wc rad/s | delay margin ms | noise RMS gain |"
             " noise -> cmd RMS | circle criterion (sector; margin) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        c = r.circle
        if not c.get("applies"):
            circ = "n/a (" + c["why"] + ")"
        else:
            verdict = "pass" if c["passed"] else "FAIL"
            kind = "linear" if c["linear"] else f"[{c['sector'][0]:.3g}, {c['sector'][1]:.3g}]"
            circ = f"{verdict} ({kind}; {c['margin']:.3f}; holds to |e| {c['e_max_pass']:.3g})"
        lines.append(f"| {r.channel} | {'yes' if r.stable else 'NO'} | {_fmt_poles(r.rightmost_poles)} | "
                     f"{r.gain_margin_db:.1f} | {r.phase_margin_deg:.1f} | {r.crossover_radps:.1f} | "
                     f"{r.delay_margin_ms:.1f} | {r.noise_rms_gain:.4g} | {r.noise_to_command_rms:.4g} | {circ} |")
    return "\n".join(lines)


def to_json(results: list[ChannelResult], world: LoopWorld) -> dict[str, Any]:
    out = {"world": asdict(world), "channels": {}}
    for r in results:
        d = asdict(r)
        d["rightmost_poles"] = [[z.real, z.imag] for z in r.rightmost_poles]
        out["channels"][r.channel] = d
    return out


def run_analyze(*, config_file: str | None = None, world: str = "ideal", controller: str | None = None,
                cases: tuple[str, ...] = (), cases_file: str | None = None, e_max: float = E_MAX
                ) -> list[tuple[str, str, list[ChannelResult]]]:
    """``sitl analyze``: for each case (default: one per gain set of the case book) and each controller (default:
    every named controller), the configuration as ``sitl paper`` would fly it, analysed in ``world``.
    Returns (case, controller, results) triples."""
    from fc.config import load_config
    from gcs_scripts.experiments.cases import load_cases

    book = load_cases(cases_file)
    loop_world = load_world(world)
    if not cases:
        first: dict[str, str] = {}
        for name, case in book.cases.items():
            first.setdefault(case.gains, name)
        cases = tuple(first.values())
    unknown = [c for c in cases if c not in book.cases]
    if unknown:
        raise ValueError(f"case {unknown[0]!r}: not one of {sorted(book.cases)}")
    controllers = (controller,) if controller else tuple(book.controllers)
    out = []
    for case in cases:
        for ctrl in controllers:
            overrides = book.controller_overrides(case, controller=ctrl)
            config = load_config(config_file, overrides=overrides)
            results = [analyze_channel(config, loop_world, c, e_max=e_max) for c in range(6)]
            out.append((case, ctrl, results))
    return out
