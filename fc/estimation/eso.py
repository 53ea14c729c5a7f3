"""Han's nonlinear extended state observer (Eq. 24-25), one channel, explicit state, ``dt`` passed in.

For a channel ``x_ddot = a_known - c x_dot + d`` (``a_known`` the acceleration the controller knows it
commands, ``c`` the model's linear damping in 1/s, ``d`` everything else), the third-order ESO estimates
``z1 ~ y``, ``z2 ~ x_dot`` and ``z3 ~ d`` from the output ``y`` alone:

    e = z1 - y
    z1' = z2 - beta1 fal(e, alpha1, delta)                        (output "position", Han's form)
    z1' = (z2 - z1) / tau - beta1 fal(e, alpha1, delta)           (output "filtered_velocity", Eq. 22-24)
    z2' = z3 - beta2 fal(e, alpha2, delta) + a_known - c z2
    z3' = -beta3 fal(e, alpha3, delta)

discretised with forward Euler at the observer rate (Han's discrete form: the estimate used at tick k is the one
propagated from tick k-1; ``step`` folds in ``y_k`` and the command held over the next interval).

Options for noisy measurements (each per channel in ``fc.config.ObserverConfig``; docs/observer.md):

- **Linear ESO, bandwidth parameterised** (Gao, "Scaling and bandwidth-parameterization based controller
  tuning", ACC 2003): ``alpha = (1, 1, 1)`` and ``beta = (3 w, 3 w^2, w^3)`` (:func:`linear_gains`), which puts
  the three poles of the observer's error dynamics at ``-w``: one number trades estimation speed for noise.
- **fal's linear-zone width delta**: inside ``|e| <= delta`` fal is linear with slope ``delta**(alpha-1)``, so
  for errors of the size of the measurement noise Han's ESO is a linear ESO with gains
  ``beta_i delta**(alpha_i-1)`` (Table 3 with delta = 0.01: 100, 9500, 2.1e5). A wider delta lowers that gain.
- **First-order prefilter on y** (:func:`prefilter_gain`): ``y_f += a (y - y_f)``, ``a = 1 - exp(-dt/tau)``,
  the discrete first-order low-pass that Han ("From PID to active disturbance rejection control", IEEE TIE
  56(3), 2009, Sec. III) places before the observer as the noise-filtering stage of ADRC (there a tracking
  differentiator; its linear approximation is this filter). The observer then sees ``y`` delayed by about tau.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


def fal(e: float, alpha: float, delta: float) -> float:
    """Eq. 25: linear with slope ``delta**(alpha-1)`` inside ``|e| <= delta``, ``|e|**alpha sign(e)`` outside."""
    if abs(e) <= delta:
        return e / delta ** (1.0 - alpha)
    return math.copysign(abs(e) ** alpha, e)


def linear_gains(bandwidth_radps: float) -> tuple[float, float, float]:
    """Gao's bandwidth parameterisation: ``(3 w, 3 w^2, w^3)``, all three observer poles at ``-w``."""
    w = bandwidth_radps
    return 3.0 * w, 3.0 * w * w, w * w * w


def prefilter_gain(tau_s: float, dt: float) -> float:
    """The first-order prefilter's gain per step, ``1 - exp(-dt / tau)`` (exact discretisation of 1/(tau s + 1))."""
    return 1.0 - math.exp(-dt / tau_s)


def prefilter_step(y_f: float, y: float, gain: float) -> float:
    """One step of the prefilter: ``y_f + gain (y - y_f)``."""
    return y_f + gain * (y - y_f)


@dataclass(frozen=True, slots=True)
class EsoGains:
    """Observer gains and fal settings of one channel (Table 3 defaults, alpha/delta per DECISIONS.md)."""

    beta1: float = 100.0
    beta2: float = 950.0
    beta3: float = 6800.0
    alpha1: float = 1.0
    alpha2: float = 0.5
    alpha3: float = 0.25
    delta: float = 0.01
    damping_per_s: float = 0.0
    output: str = "position"
    tau_s: float = 0.02
    prefilter_tau_s: float = 0.0  # first-order prefilter on y (s); 0 = off

    @classmethod
    def linear(cls, bandwidth_radps: float, **kwargs: float | str) -> EsoGains:
        """The linear ESO of bandwidth ``w`` (Gao 2003): ``beta = (3 w, 3 w^2, w^3)``, ``alpha = (1, 1, 1)``."""
        b1, b2, b3 = linear_gains(bandwidth_radps)
        return cls(beta1=b1, beta2=b2, beta3=b3, alpha1=1.0, alpha2=1.0, alpha3=1.0, **kwargs)  # type: ignore[arg-type]


class Eso:
    """One channel's observer. ``z1, z2, z3`` are public state; ``reset`` starts them at a measured state."""

    __slots__ = ("_filtered", "_k1", "_k2", "_k3", "e", "gains", "y_f", "z1", "z2", "z3")

    def __init__(self, gains: EsoGains) -> None:
        if gains.output not in ("position", "filtered_velocity"):
            raise ValueError(f"ESO output must be 'position' or 'filtered_velocity', got {gains.output!r}")
        self.gains = gains
        self._filtered = gains.output == "filtered_velocity"
        # fal's inner slope per stage, precomputed: fal(e) = e * k inside |e| <= delta.
        d = gains.delta
        self._k1 = d ** (gains.alpha1 - 1.0)
        self._k2 = d ** (gains.alpha2 - 1.0)
        self._k3 = d ** (gains.alpha3 - 1.0)
        self.reset(y=0.0, rate=0.0)

    def reset(self, *, y: float, rate: float = 0.0, disturbance: float = 0.0) -> None:
        """Start at the measured output ``y`` and rate, with disturbance estimate ``disturbance``."""
        self.z1 = y
        self.z2 = rate
        self.z3 = disturbance
        self.e = 0.0
        self.y_f = self.z1  # the prefilter starts at the output the observer starts at

    @property
    def fal_slopes(self) -> tuple[float, float, float]:
        """fal's slope inside ``|e| <= delta`` per stage, ``delta**(alpha_i - 1)``."""
        return self._k1, self._k2, self._k3

    def step(self, y: float, a_known: float, dt: float) -> None:
        """Fold in the output ``y`` measured now and propagate over ``dt`` s with the known input ``a_known``."""
        g = self.gains
        if g.prefilter_tau_s > 0.0:
            self.y_f = prefilter_step(self.y_f, y, prefilter_gain(g.prefilter_tau_s, dt))
            y = self.y_f
        self.z1, self.z2, self.z3, self.e = eso_step(
            self.z1, self.z2, self.z3, y, a_known, dt, g.beta1, g.beta2, g.beta3, g.alpha1, g.alpha2, g.alpha3,
            g.delta, self._k1, self._k2, self._k3, g.damping_per_s, g.tau_s, self._filtered,
        )


def eso_step(z1: float, z2: float, z3: float, y: float, a_known: float, dt: float, beta1: float, beta2: float,
             beta3: float, alpha1: float, alpha2: float, alpha3: float, delta: float, k1: float, k2: float,
             k3: float, damping_per_s: float, tau_s: float, filtered: bool) -> tuple[float, float, float, float]:
    """One forward-Euler step of the observer; returns the new ``(z1, z2, z3)`` and the error ``e = z1 - y``.

    The math of :meth:`Eso.step` with positional arguments (``fc.control.kernel`` compiles it for the six
    channels of the cascade): ``k1..k3`` are fal's inner slopes ``delta**(alpha_i - 1)``.
    """
    e = z1 - y
    ae = abs(e)
    if ae <= delta:
        f1 = e * k1
        f2 = e * k2
        f3 = e * k3
    else:
        f1 = math.copysign(ae**alpha1, e) if alpha1 != 1.0 else e
        f2 = math.copysign(ae**alpha2, e)
        f3 = math.copysign(ae**alpha3, e)
    dz1 = (z2 - z1) / tau_s - beta1 * f1 if filtered else z2 - beta1 * f1
    return (z1 + dt * dz1, z2 + dt * (z3 - beta2 * f2 + a_known - damping_per_s * z2), z3 - dt * beta3 * f3, e)
