"""Additive disturbances per channel, evaluated in case time (seconds since the vehicle was released).

Each component acts on one channel (x, y, z in m/s^2; roll, pitch, yaw in rad/s^2, paper/ENU frame) over the
window ``start_s <= t < end_s``; components add up. ``Disturbance(t_s)`` returns the 6-tuple the plant adds.
Shapes:

- ``pulse``: ``amplitude`` inside the window (a step on, a step off).
- ``half_sine``: ``amplitude sin(pi (t - start) / (end - start))``: one smooth hump.
- ``one_minus_cosine``: ``amplitude / 2 (1 - cos(2 pi (t - start) / (end - start)))``: the classic discrete gust.
- ``sinusoid``: ``amplitude sin(2 pi frequency_hz (t - start) + phase_rad)``.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import ConfigDict, Field, Strict, model_validator
from pydantic.dataclasses import dataclass

from simlink.plant import CHANNELS, ZERO_DISTURBANCE

Channel = Literal["x", "y", "z", "roll", "pitch", "yaw"]
_Real = Annotated[float, Strict()]
_Time = Annotated[float, Strict(), Field(ge=0.0, le=1e6, description="s")]
_CFG = ConfigDict(extra="forbid")


# ---- the shapes' math, positional (one signature for all, so a compiled batch engine can call them) ----------
# ``(t_s, start_s, end_s, amplitude, frequency_hz, phase_rad) -> value`` inside the window; the components'
# ``value`` methods call these, and ``simlink.world.step`` compiles the very same functions (numba).


def pulse_value(t_s: float, start_s: float, end_s: float, amplitude: float, frequency_hz: float,
                phase_rad: float) -> float:
    return amplitude


def half_sine_value(t_s: float, start_s: float, end_s: float, amplitude: float, frequency_hz: float,
                    phase_rad: float) -> float:
    return amplitude * math.sin(math.pi * (t_s - start_s) / (end_s - start_s))


def one_minus_cosine_value(t_s: float, start_s: float, end_s: float, amplitude: float, frequency_hz: float,
                           phase_rad: float) -> float:
    phase = 2.0 * math.pi * (t_s - start_s) / (end_s - start_s)
    return 0.5 * amplitude * (1.0 - math.cos(phase))


def sinusoid_value(t_s: float, start_s: float, end_s: float, amplitude: float, frequency_hz: float,
                   phase_rad: float) -> float:
    return amplitude * math.sin(2.0 * math.pi * frequency_hz * (t_s - start_s) + phase_rad)


#: the shapes in a fixed order: a compiled caller identifies a component's shape by its index here
SHAPES = ("pulse", "half_sine", "one_minus_cosine", "sinusoid")
# ``Disturbance.table`` columns: shape index (SHAPES), channel index, start_s, end_s, amplitude, frequency_hz,
# phase_rad
C_SHAPE, C_CHANNEL, C_START, C_END, C_AMP, C_FREQ, C_PHASE = range(7)
C_SIZE = 7



@dataclass(frozen=True, slots=True, config=_CFG)
class _Window:
    channel: Channel
    start_s: _Time
    end_s: _Time
    amplitude: Annotated[float, Strict(), Field(ge=-1e4, le=1e4, description="m/s^2 or rad/s^2")]

    @model_validator(mode="after")
    def _ordered(self) -> _Window:
        if not self.end_s > self.start_s:
            raise ValueError(f"end_s ({self.end_s}) must be greater than start_s ({self.start_s})")
        return self

    @property
    def index(self) -> int:
        return CHANNELS.index(self.channel)


@dataclass(frozen=True, slots=True, config=_CFG)
class Pulse(_Window):
    kind: Literal["pulse"] = "pulse"

    def value(self, t_s: float) -> float:
        return pulse_value(t_s, self.start_s, self.end_s, self.amplitude, 0.0, 0.0)


@dataclass(frozen=True, slots=True, config=_CFG)
class HalfSine(_Window):
    kind: Literal["half_sine"] = "half_sine"

    def value(self, t_s: float) -> float:
        return half_sine_value(t_s, self.start_s, self.end_s, self.amplitude, 0.0, 0.0)


@dataclass(frozen=True, slots=True, config=_CFG)
class OneMinusCosine(_Window):
    kind: Literal["one_minus_cosine"] = "one_minus_cosine"

    def value(self, t_s: float) -> float:
        return one_minus_cosine_value(t_s, self.start_s, self.end_s, self.amplitude, 0.0, 0.0)


@dataclass(frozen=True, slots=True, config=_CFG)
class Sinusoid(_Window):
    frequency_hz: Annotated[float, Strict(), Field(gt=0.0, le=1e3, description="Hz")] = 1.0
    phase_rad: _Real = 0.0
    kind: Literal["sinusoid"] = "sinusoid"

    def value(self, t_s: float) -> float:
        return sinusoid_value(t_s, self.start_s, self.end_s, self.amplitude, self.frequency_hz, self.phase_rad)


Component = Annotated[Pulse | HalfSine | OneMinusCosine | Sinusoid, Field(discriminator="kind")]


class Disturbance:
    """A sum of components; callable as ``d(t_s) -> 6-tuple``. Immutable after construction."""

    __slots__ = ("_active_until_s", "_components", "table")

    def __init__(self, components: tuple[Pulse | HalfSine | OneMinusCosine | Sinusoid, ...] = ()) -> None:
        self._components = tuple((c.index, c.start_s, c.end_s, c.value) for c in components)
        self._active_until_s = max((c.end_s for c in components), default=-math.inf)
        #: The components as rows (``C_*`` columns), what ``simlink.world.step`` samples (read-only).
        self.table = np.array([(float(SHAPES.index(c.kind)), float(c.index), c.start_s, c.end_s, c.amplitude,
                                getattr(c, "frequency_hz", 0.0), getattr(c, "phase_rad", 0.0))
                               for c in components], dtype=float).reshape(-1, C_SIZE)
        self.table.flags.writeable = False

    def __call__(self, t_s: float) -> tuple[float, ...]:
        if t_s >= self._active_until_s:
            return ZERO_DISTURBANCE
        out = None
        for index, start_s, end_s, value in self._components:
            if start_s <= t_s < end_s:
                if out is None:
                    out = [0.0] * 6
                out[index] += value(t_s)
        return ZERO_DISTURBANCE if out is None else tuple(out)

    def active_between(self, t0_s: float, t1_s: float) -> bool:
        """Whether any component acts somewhere in ``[t0_s, t1_s]``."""
        return any(start_s <= t1_s and t0_s < end_s for _, start_s, end_s, _ in self._components)

    @property
    def span(self) -> tuple[float, float]:
        """``(first start, last end)`` of the components (``(inf, -inf)`` without any): nothing acts outside."""
        return (min((c[1] for c in self._components), default=math.inf), self._active_until_s)

    def __bool__(self) -> bool:
        return bool(self._components)
