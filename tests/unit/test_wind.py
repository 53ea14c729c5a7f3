"""Dryden turbulence against its analytic spectrum and variance (MIL-F-8785C low altitude)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import scipy.signal
from reference.closed_forms import psd_u, psd_vw

from simlink.world.config import WindConfig
from simlink.world.wind import Wind, dryden_low_altitude

H_S = 0.01  # the filters are discretised exactly, so any step gives samples of the continuous process
N = 2**20  # 10486 s: >5000 correlation times of the slowest (u, T = L_u / V = 1.8 s) component


def _series(config: WindConfig, seed: int = 7) -> tuple[Wind, np.ndarray]:
    wind = Wind(config, h_s=H_S)
    wind.reset(np.random.default_rng(seed))
    return wind, wind.samples(N)


def test_low_altitude_scale_lengths_and_intensities_follow_the_standard() -> None:
    p = dryden_low_altitude(1000 * 0.3048 / 10, "moderate")  # h = 100 ft
    base = 0.177 + 0.000823 * 100
    assert p["L_w_m"] == pytest.approx(100 * 0.3048)
    assert p["L_u_m"] == pytest.approx(100 / base**1.2 * 0.3048)
    assert p["sigma_w_mps"] == pytest.approx(0.1 * 30 * 1852 / 3600)  # W20 = 30 kt
    assert p["sigma_u_mps"] == pytest.approx(p["sigma_w_mps"] / base**0.4)
    assert dryden_low_altitude(0.5, "light")["L_w_m"] == pytest.approx(10 * 0.3048)  # clamped at 10 ft


def test_turbulence_variance_and_psd_match_the_dryden_spectra() -> None:
    """Over 10486 s: mean within 8 % of sigma, variance within 7 % (each about 4 standard errors for the slowest
    component, T_u = 1.8 s: the estimators' spread is ~sqrt(2 T / duration)); Welch PSD (8192-sample segments)
    averaged over log-spaced bands between 0.08 and 5 Hz within 12 % of the analytic one-sided spectrum
    (2 pi Phi(2 pi f) per Hz). Ten seeds tried: worst mean 4.1 %, variance 3.1 %, band 9.6 %."""
    config = WindConfig(mean_mps=(20.0, 0.0, 0.0), turbulence="moderate", altitude_m=5.0)
    wind, w = _series(config)
    p, V = wind.params, 20.0
    gust = w - np.array(config.mean_mps)
    f_band = np.geomspace(0.08, 5.0, 9)
    for axis, (sigma, L, psd) in enumerate(((p["sigma_u_mps"], p["L_u_m"], psd_u),
                                            (p["sigma_v_mps"], p["L_v_m"], psd_vw),
                                            (p["sigma_w_mps"], p["L_w_m"], psd_vw))):
        x = gust[:, axis]
        assert abs(x.mean()) < 0.08 * sigma
        assert x.var() == pytest.approx(sigma**2, rel=0.07)
        f, s = scipy.signal.welch(x, fs=1.0 / H_S, nperseg=8192)
        analytic = 2.0 * math.pi * psd(2.0 * math.pi * f, sigma=sigma, L=L, V=V)
        for lo, hi in itertools.pairwise(f_band):
            band = (f >= lo) & (f < hi)
            assert s[band].mean() == pytest.approx(analytic[band].mean(), rel=0.12), (axis, lo, hi)


def test_turbulence_starts_stationary_and_is_seeded() -> None:
    """Across many seeds the first sample already has the stationary variance (no spin-up from zero); the same
    seed gives the same bits."""
    config = WindConfig(mean_mps=(0.0, 8.0, 0.0), turbulence="severe", altitude_m=10.0)
    first = []
    wind = Wind(config, h_s=1e-3)
    for seed in range(1500):
        wind.reset(np.random.default_rng(seed))
        first.append(wind.samples(1)[0])
    first = np.array(first) - np.array(config.mean_mps)
    p = dryden_low_altitude(10.0, "severe")
    # Mean wind along +y (north): u is north, v west (-x), w up.
    assert first[:, 1].std() == pytest.approx(p["sigma_u_mps"], rel=0.06)
    assert first[:, 0].std() == pytest.approx(p["sigma_v_mps"], rel=0.06)
    assert first[:, 2].std() == pytest.approx(p["sigma_w_mps"], rel=0.06)
    a, b = Wind(config, h_s=1e-3), Wind(config, h_s=1e-3)
    a.reset(np.random.default_rng(3))
    b.reset(np.random.default_rng(3))
    assert np.array_equal(a.samples(500), b.samples(500))


def test_still_air_and_steady_wind_draw_nothing() -> None:
    wind = Wind(WindConfig(mean_mps=(3.0, -1.0, 0.5)), h_s=1e-3)
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    wind.reset(rng)
    assert np.array_equal(wind.samples(4), np.tile([3.0, -1.0, 0.5], (4, 1)))
    assert rng.bit_generator.state == state
