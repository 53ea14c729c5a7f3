"""Wind: a mean vector plus Dryden turbulence, MIL-F-8785C / MIL-HDBK-1797 low-altitude form.

Low altitude (h < 1000 ft, h in feet in the standard's formulas; here converted to SI):

- scale lengths ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2``;
- intensities ``sigma_w = 0.1 W20``, ``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``, where ``W20`` is
  the wind speed at 20 ft: 15 kt (light), 30 kt (moderate), 45 kt (severe);
- spectra (one-sided, in the temporal frequency omega of a vehicle at airspeed V, ``int_0^inf Phi = sigma^2``)
  ``Phi_u = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u omega / V)^2)``,
  ``Phi_v = sigma_v^2 (L_v / (pi V)) (1 + 3 (L_v omega / V)^2) / (1 + (L_v omega / V)^2)^2``, ``Phi_w`` likewise.

The shaping filters ``H_u = sigma_u sqrt(2 L_u / (pi V)) / (1 + T_u s)`` and
``H_v = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) T_v s) / (1 + T_v s)^2`` (``T = L / V``) driven by white noise of
intensity pi give exactly these spectra. They are discretised exactly for the physics step (Van Loan's matrix
exponential: the samples are those of the continuous process, no discretisation error), and each run starts
from the stationary distribution, so a 10 s flight sees the full turbulence intensity from t = 0.

Axes: u along the mean wind's horizontal direction, v horizontal to its left, w up (ENU). V is the mean wind
speed: a hovering vehicle's airspeed, the frozen turbulence field carried past it. The altitude is the fixed
``wind.altitude_m`` (clamped to the standard's 10..1000 ft), not the vehicle's: the filters stay time-invariant.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np
import scipy.linalg

from simlink.world.config import WindConfig

FT_M = 0.3048
KNOT_MPS = 1852.0 / 3600.0
W20_KNOTS = {"light": 15.0, "moderate": 30.0, "severe": 45.0}
NOISE_INTENSITY = math.pi  # E[n(t) n(s)] = pi delta(t - s): then int_0^inf |H(j w)|^2 dw = sigma^2
N_STATES = 5  # u: 1, v: 2, w: 2


def dryden_low_altitude(altitude_m: float, turbulence: str) -> dict[str, float]:
    """Scale lengths (m) and intensities (m/s) of the low-altitude Dryden model."""
    h_ft = min(max(altitude_m / FT_M, 10.0), 1000.0)
    base = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * W20_KNOTS[turbulence] * KNOT_MPS
    sigma_uv = sigma_w / base**0.4
    l_uv = h_ft / base**1.2 * FT_M
    return {"sigma_u_mps": sigma_uv, "sigma_v_mps": sigma_uv, "sigma_w_mps": sigma_w,
            "L_u_m": l_uv, "L_v_m": l_uv, "L_w_m": h_ft * FT_M}


def shaping_filters(p: dict[str, float], V: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous ``(A, B, C)`` of the three filters, block-diagonal over the 5 states; outputs (u, v, w)."""
    A = np.zeros((N_STATES, N_STATES))
    B = np.zeros((N_STATES, 3))
    C = np.zeros((3, N_STATES))
    tu = p["L_u_m"] / V
    A[0, 0] = -1.0 / tu
    B[0, 0] = 1.0 / tu
    C[0, 0] = p["sigma_u_mps"] * math.sqrt(2.0 * p["L_u_m"] / (math.pi * V))
    for axis, (sig, L) in enumerate(((p["sigma_v_mps"], p["L_v_m"]), (p["sigma_w_mps"], p["L_w_m"])), start=1):
        i = 2 * axis - 1  # states 1-2 (v), 3-4 (w): controllable canonical form of K (1 + sqrt3 T s) / (1 + T s)^2
        T = L / V
        A[i, i + 1] = 1.0
        A[i + 1, i] = -1.0 / T**2
        A[i + 1, i + 1] = -2.0 / T
        B[i + 1, axis] = 1.0
        K = sig * math.sqrt(L / (math.pi * V)) / T**2
        C[axis, i] = K
        C[axis, i + 1] = K * math.sqrt(3.0) * T
    return A, B, C


def discretise(A: np.ndarray, B: np.ndarray, *, h_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact discretisation under white noise of intensity pi (Van Loan): ``(Ad, Ld, P_chol)`` with
    ``x' = Ad x + Ld e``, ``e ~ N(0, I)``, and the Cholesky factor of the stationary covariance."""
    n = A.shape[0]
    Qc = NOISE_INTENSITY * B @ B.T
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = Qc
    M[n:, n:] = A.T
    E = scipy.linalg.expm(M * h_s)
    Ad = E[n:, n:].T
    Qd = Ad @ E[:n, n:]
    Qd = 0.5 * (Qd + Qd.T)
    P = scipy.linalg.solve_continuous_lyapunov(A, -Qc)
    P = 0.5 * (P + P.T)
    return Ad, np.linalg.cholesky(Qd), np.linalg.cholesky(P)


@numba.njit(cache=True)
def _filter_block(Ad, Ld, C, x, e, out):
    """``out[k] = C x_k``; ``x_{k+1} = Ad x_k + Ld e_k``; ``x`` (updated in place) is x_0 on entry."""
    n = x.shape[0]
    xn = np.empty(n)
    for k in range(out.shape[0]):
        for j in range(3):
            acc = 0.0
            for i in range(n):
                acc += C[j, i] * x[i]
            out[k, j] = acc
        for r in range(n):
            acc = 0.0
            for i in range(n):
                acc += Ad[r, i] * x[i] + Ld[r, i] * e[k, i]
            xn[r] = acc
        for r in range(n):
            x[r] = xn[r]


@functools.lru_cache(maxsize=64)
def design(altitude_m: float, turbulence: str, V: float,
           h_s: float) -> tuple[dict[str, float], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(params, C, Ad, Ld, P_chol)`` of the discretised filters (cached: a campaign builds many worlds)."""
    params = dryden_low_altitude(altitude_m, turbulence)
    A, B, C = shaping_filters(params, V)
    Ad, Ld, P_chol = discretise(A, B, h_s=h_s)
    for a in (C, Ad, Ld, P_chol):
        a.setflags(write=False)
    return params, C, Ad, Ld, P_chol


class Wind:
    """The wind velocity (ENU, m/s) at every physics step instant, in blocks: ``samples(count)``.

    ``reset(rng)`` draws the filters' initial state from their stationary distribution; each later block draws
    its white noise from the same generator, ``count x 5`` standard normals at a time."""

    def __init__(self, config: WindConfig, *, h_s: float) -> None:
        self.config = config
        self.mean = np.array(config.mean_mps, dtype=float)
        self.turbulent = config.turbulence != "none"
        self.params: dict[str, float] = {}
        self.x = np.zeros(N_STATES)
        self._rng: np.random.Generator | None = None
        if self.turbulent:
            V = math.hypot(*config.mean_mps)
            self.airspeed_mps = V
            params, self.C, self.Ad, self.Ld, self.P_chol = design(config.altitude_m, config.turbulence, V, h_s)
            self.params = dict(params)
            heading = math.atan2(config.mean_mps[1], config.mean_mps[0]) if math.hypot(*config.mean_mps[:2]) > 0 \
                else 0.0
            c, s = math.cos(heading), math.sin(heading)
            # (u, v, w) -> ENU: u along the mean wind's horizontal direction, v to its left, w up.
            self.R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng
        if self.turbulent:
            self.x = self.P_chol @ rng.standard_normal(N_STATES)

    def samples(self, count: int) -> np.ndarray:
        """The next ``count`` wind samples, shape (count, 3), ENU m/s."""
        if not self.turbulent:
            return np.tile(self.mean, (count, 1))
        assert self._rng is not None, "Wind.reset(rng) first"
        e = self._rng.standard_normal((count, N_STATES))
        uvw = np.empty((count, 3))
        _filter_block(self.Ad, self.Ld, self.C, self.x, e, uvw)
        return self.mean + uvw @ self.R.T
