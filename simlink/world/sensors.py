"""Sensors: what the flight controller is told of the vehicle, one sample per lockstep exchange.

Per slot of the plant's 12-state (position, attitude, velocity, angular rates; ``simlink.plant``'s layout):
``measured = true(t - delay_steps h) + bias + walk + sigma n`` with ``n ~ N(0, 1)`` per sample and the bias
random walk advanced per sample ``walk += bias_walk_sigma sqrt(T) n'`` (T the exchange period). With probability
``dropout_prob`` a sample is dropped: the previous measurement is delivered again (a lost packet, as fc sees
it: nothing new). Metrics are computed from the true state, never from this.

Noise is drawn from the injected generator in blocks of ``BLOCK`` samples (``BLOCK x 25`` numbers: 12 white, 12
walk, 1 uniform for the dropout), so the draws depend only on how many samples were taken: the in-process
runner and the plant process, which take the same samples, see the same noise.

The first sample (index 0) is the one fc gets while the vehicle is held before release; it is not committed
until release (the held vehicle's measurement does not change however long fc takes to arm), so a run's noise
does not depend on how many exchanges passed before arming.
"""

from __future__ import annotations

import math

import numpy as np

from simlink.world.config import SensorsConfig

BLOCK = 1024
ROW = 25  # 12 white, 12 walk increments, 1 uniform
# The 12-state layout's slots of each measured quantity.
SLOTS = {"position": (0, 1, 2), "attitude": (3, 4, 5), "velocity": (6, 7, 8), "rates": (9, 10, 11)}


def sensor_arrays(config: SensorsConfig, *, period_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(sigma, bias, walk_step)`` per slot of the 12-state; ``walk_step = bias_walk_sigma sqrt(period)``."""
    sigma, bias, walk = np.zeros(12), np.zeros(12), np.zeros(12)
    for name, slots in SLOTS.items():
        ch = getattr(config, name)
        for j, slot in enumerate(slots):
            sigma[slot] = ch.noise_sigma[j]
            bias[slot] = ch.bias[j]
            walk[slot] = ch.bias_walk_sigma[j] * math.sqrt(period_s)
    return sigma, bias, walk


def measure_core(src, noise, walk, sigma, bias, walk_step, dropout_prob, commit, meas):
    """One sample into ``meas`` (12) from the delayed true state ``src``: ``noise`` is this sample's row (25).
    ``commit``: advance the bias walk and roll the dropout (after release); returns whether it was dropped.
    Plain array math (``simlink.world.kernel`` compiles this very source)."""
    if commit:
        if noise[24] < dropout_prob:
            return True
        for i in range(12):
            walk[i] += walk_step[i] * noise[12 + i]
    for i in range(12):
        meas[i] = src[i] + bias[i] + walk[i] + sigma[i] * noise[i]
    return False


class Noise:
    """Blocks of standard normals and uniforms from one generator, taken a row at a time."""

    def __init__(self, *, random: bool, block: np.ndarray | None = None) -> None:
        """``block``: the (BLOCK, ROW) array the rows are drawn into (default: its own); every draw writes it in
        place, so a view of it stays the block."""
        self.random = random
        self.block = np.zeros((BLOCK, ROW)) if block is None else block
        if self.block.shape != (BLOCK, ROW):
            raise ValueError(f"Noise: the block is {self.block.shape}, not ({BLOCK}, {ROW})")
        self.index = 0
        self._rng: np.random.Generator | None = None

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self.index = 0
        if self.random:
            self._draw()
        else:
            self.block[:] = 0.0
            self.block[:, 24] = 1.0  # never below a dropout probability (which is 0 here anyway)

    def _draw(self) -> None:
        assert self._rng is not None
        self.block[:, :24] = self._rng.standard_normal((BLOCK, 24))
        self.block[:, 24] = self._rng.random(BLOCK)

    def row(self) -> np.ndarray:
        """The current row (not consumed)."""
        return self.block[self.index]

    def advance(self) -> None:
        self.index += 1
        if self.index == BLOCK:
            self.refill()

    def refill(self) -> None:
        """The next block (the same rows again without randomness); the current row becomes its first."""
        if self.random:
            self._draw()
        self.index = 0


class Sensors:
    """The measurement model as a small stateful piece (the pipeline runs the same ``measure_core``, compiled)."""

    def __init__(self, config: SensorsConfig, *, period_s: float) -> None:
        self.config = config
        self.sigma, self.bias, self.walk_step = sensor_arrays(config, period_s=period_s)
        self.walk = np.zeros(12)
        self.meas = np.zeros(12)
        self.noise = Noise(random=config.random)

    def reset(self, rng: np.random.Generator) -> None:
        self.walk[:] = 0.0
        self.meas[:] = 0.0
        self.noise.reset(rng)

    def measure(self, src: np.ndarray, *, commit: bool = True) -> tuple[np.ndarray, bool]:
        """The next sample of ``src`` (the delayed true state): ``(measurement, dropped)``."""
        if commit:
            self.noise.advance()
        dropped = measure_core(src, self.noise.row(), self.walk, self.sigma, self.bias, self.walk_step,
                               self.config.dropout_prob, commit, self.meas)
        return self.meas.copy(), dropped
