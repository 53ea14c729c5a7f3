"""The plant simulator's configuration: the true vehicle, the physics rate and integrator, the world.

YAML over the shipped ``defaults.yaml``, validated (``sitl_common.config.ConfigError`` names key, value, range).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import ConfigDict, Field, Strict, TypeAdapter, model_validator
from pydantic.dataclasses import dataclass

from simlink.plant import VehicleParams
from sitl_common.config import load_layers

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
class SimConfig:
    vehicle: VehicleParams = VehicleParams()
    physics: PhysicsConfig = PhysicsConfig()


_ADAPTER = TypeAdapter(SimConfig)


def defaults_dict() -> dict[str, Any]:
    """The shipped defaults as a plain mapping."""
    return yaml.safe_load(resources.files("simlink").joinpath("defaults.yaml").read_text(encoding="utf-8")) or {}


def load_config(path: str | Path | None = None, *, overrides: dict[str, Any] | None = None) -> SimConfig:
    """Defaults, then the YAML file at ``path`` (if any), then ``overrides``; validated."""
    return load_layers(_ADAPTER, defaults_dict(), path, overrides)
