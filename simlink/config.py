"""The plant simulator's configuration: the true vehicle, the physics rate and integrator, the lockstep link;
and the scenario the process flies (start, disturbance, ground).

YAML over the shipped ``defaults.yaml``, validated (``sitl_common.config.ConfigError`` names key, value, range).
A scenario file (``python -m simlink --scenario FILE``) is validated the same way over ``Scenario``'s defaults.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import ConfigDict, Field, Strict, TypeAdapter, model_validator
from pydantic.dataclasses import dataclass

from simlink.disturbance import Component
from simlink.plant import VehicleParams
from simlink.world.config import WorldConfig, world_layer
from sitl_common.config import ConfigError, load_layers, package_yaml

_CFG = ConfigDict(extra="forbid")


@dataclass(frozen=True, config=_CFG)
class PhysicsConfig:
    rate_hz: Annotated[int, Strict(), Field(ge=10, le=100_000, description="Hz; must divide 1e6")] = 1000
    integrator: Literal["rk4", "euler"] = "rk4"

    @model_validator(mode="after")
    def _whole_us(self) -> PhysicsConfig:
        if 1_000_000 % self.rate_hz:
            raise ValueError(f"physics.rate_hz={self.rate_hz} must divide 1000000 (whole microsecond steps)")
        return self


@dataclass(frozen=True, config=_CFG)
class LinkConfig:
    """The lockstep plant link (docs/sitl.md): exchange rate and the wall-clock timeouts of the loss handling."""

    exchange_hz: Annotated[int, Strict(), Field(ge=1, le=100_000, description="Hz; must divide 1e6")] = 500
    resend_timeout_ms: Annotated[float, Strict(), Field(gt=0, le=10_000, description="ms")] = 20.0
    resend_timeout_min_ms: Annotated[float, Strict(), Field(gt=0, le=10_000, description="ms")] = 0.5
    resend_backoff_max_s: Annotated[float, Strict(), Field(gt=0, le=60, description="s")] = 1.0
    peer_timeout_s: Annotated[float, Strict(), Field(gt=0, le=3600, description="s")] = 2.0
    pace_max_lag_s: Annotated[float, Strict(), Field(gt=0, le=3600, description="s")] = 0.1
    spin_us: Annotated[float, Strict(), Field(ge=0, le=100_000, description="us")] = 500.0

    @model_validator(mode="after")
    def _whole_us(self) -> LinkConfig:
        if 1_000_000 % self.exchange_hz:
            raise ValueError(f"link.exchange_hz={self.exchange_hz} must divide 1000000 (whole microsecond periods)")
        if self.resend_timeout_min_ms > self.resend_timeout_ms:
            raise ValueError(f"link.resend_timeout_min_ms={self.resend_timeout_min_ms} must not exceed "
                             f"link.resend_timeout_ms={self.resend_timeout_ms} (the floor and the ceiling)")
        return self


@dataclass(frozen=True, config=_CFG)
class SimConfig:
    vehicle: VehicleParams = VehicleParams()
    physics: PhysicsConfig = PhysicsConfig()
    link: LinkConfig = LinkConfig()

    def exchange_steps(self) -> int:
        """Physics steps per lockstep exchange; ``ConfigError`` unless physics.rate_hz is a multiple of it."""
        rate, hz = self.physics.rate_hz, self.link.exchange_hz
        if rate % hz:
            raise ConfigError(
                f"link.exchange_hz = {hz}: must divide physics.rate_hz = {rate} (whole physics steps per exchange)"
            )
        return rate // hz


_Real = Annotated[float, Strict()]
_Coord = Annotated[float, Strict(), Field(ge=-1e6, le=1e6, description="m")]
_Lat = Annotated[float, Field(ge=-90.0, le=90.0, description="deg")]
_Lon = Annotated[float, Field(ge=-180.0, le=180.0, description="deg")]
_Alt = Annotated[float, Field(ge=-1000.0, le=20000.0, description="m AMSL")]


@dataclass(frozen=True, config=_CFG)
class Scenario:
    """What the plant process flies: the vehicle starts at rest at ``initial_position_m`` (ENU, m) with yaw
    ``initial_yaw_deg`` and level attitude; ``disturbance`` components act in case time (as in
    ``gcs_scripts/experiments/cases.yaml``); ``ground`` adds the ground plane z >= 0 (``simlink.world``). The paper's
    cases
    fly without ground (the default). ``world``: sensors, actuators, wind, rotor drag, model mismatch, compute
    delay (``simlink.world.config``; the default is the ideal world)."""

    initial_position_m: tuple[_Coord, _Coord, _Coord] = (0.0, 0.0, 0.0)
    initial_yaw_deg: Annotated[float, Strict(), Field(ge=-360.0, le=360.0, description="deg")] = 0.0
    disturbance: tuple[Component, ...] = ()
    ground: Annotated[bool, Strict()] = False
    world: WorldConfig = WorldConfig()
    #: The geodetic point of the local frame's origin (lat deg, lon deg, alt m AMSL): where the GPS model puts
    #: its fixes (HIL_GPS). fc's default home (PX4 SITL's); ``sitl-sim --home`` and fc's ``--home`` must agree.
    home: tuple[_Lat, _Lon, _Alt] = (47.397742, 8.545594, 488.0)

    @model_validator(mode="after")
    def _above_ground(self) -> Scenario:
        z = self.initial_position_m[2]
        if self.ground and z < 0.0:
            raise ValueError(f"initial_position_m[2] = {z}: must be >= 0 with ground: true (z up, ground at 0)")
        return self

    @property
    def initial_state(self) -> tuple[float, ...]:
        """The paper-frame 12-state: at rest, level, at the initial position and yaw."""
        x, y, z = self.initial_position_m
        return (x, y, z, 0.0, 0.0, math.radians(self.initial_yaw_deg), *(0.0,) * 6)


_ADAPTER = TypeAdapter(SimConfig)
_SCENARIO = TypeAdapter(Scenario)


def defaults_dict() -> dict[str, Any]:
    """The shipped defaults as a plain mapping."""
    return package_yaml("simlink")


def load_config(path: str | Path | None = None, *, overrides: dict[str, Any] | None = None) -> SimConfig:
    """Defaults, then the YAML file at ``path`` (if any), then ``overrides``; validated."""
    return load_layers(_ADAPTER, defaults_dict(), path, overrides)


def load_scenario(path: str | Path | None = None, *, overrides: dict[str, Any] | None = None,
                  world: str | Path | None = None) -> Scenario:
    """``Scenario``'s defaults (origin, yaw 0, no disturbance, no ground, the ideal world), then the named world
    (``world``: a name from ``simlink/worlds/`` or a world YAML) as the ``world`` key, then the YAML at ``path``,
    then ``overrides``; validated."""
    base = {"world": world_layer(world)} if world is not None else {}
    return load_layers(_SCENARIO, base, path, overrides)
