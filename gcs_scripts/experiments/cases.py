"""The paper's five cases as validated scenarios (``cases.yaml``): gains, start, trajectory, disturbance."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated, Any

from pydantic import ConfigDict, Field, Strict, TypeAdapter, model_validator
from pydantic.dataclasses import dataclass

from fc.config import load_config as load_fc_config
from gcs_scripts import PAPER_CASES as PAPER_CASES  # its home is the package (light for the command line)
from gcs_scripts.experiments.trajectories import Trajectory
from simlink.disturbance import Component
from sitl_common.config import ConfigError, load_layers, merge, package_yaml

_CFG = ConfigDict(extra="forbid")
_Real = Annotated[float, Strict()]
_Vec3 = tuple[_Real, _Real, _Real]
PAPER_CONTROLLERS = ("pd", "pd_eso")
#: The controllers ``sitl paper`` flies in a world other than ``ideal``: the paper's two and the recommended one.
WORLD_CONTROLLERS = ("pd", "pd_eso", "pd_eso_robust")


def paper_controllers(world: str) -> tuple[str, ...]:
    """What ``sitl paper --world NAME`` flies: PD and PD+ESO in the paper's ideal world, and the robust
    configuration beside them in any other."""
    return PAPER_CONTROLLERS if world == "ideal" else WORLD_CONTROLLERS


@dataclass(frozen=True, config=_CFG)
class GainSet:
    """Position PD gains (x, y, z): a row of Table 2."""

    kp: tuple[Annotated[float, Strict(), Field(ge=0, le=1e4)], ...]
    kd: tuple[Annotated[float, Strict(), Field(ge=0, le=1e4)], ...]


@dataclass(frozen=True, config=_CFG)
class Case:
    """One scenario: the vehicle starts at rest at ``initial_position_m`` (yaw 0) and is released at t = 0."""

    duration_s: Annotated[float, Strict(), Field(gt=0, le=3600, description="s")]
    gains: str
    trajectory: Trajectory
    initial_position_m: _Vec3 = (0.0, 0.0, 0.0)
    disturbance: tuple[Component, ...] = ()

    @property
    def initial_state(self) -> tuple[float, ...]:
        return (*self.initial_position_m, *(0.0,) * 9)


@dataclass(frozen=True, config=_CFG)
class Controller:
    """A named flight-controller configuration: a label for reports and the fc configuration it lays over the
    case's gains (any key of fc/defaults.yaml); ``worlds`` adds, per named world, what that world needs on top
    (e.g. attitude gains the world's actuator lag allows: docs/observer.md); ``gain_sets``, per named world, the
    position gains this controller flies there in place of a gain set's row (its own loops' derivation)."""

    label: str
    fc: dict[str, Any]
    worlds: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    gain_sets: dict[str, dict[str, GainSet]] = dataclasses.field(default_factory=dict)


@dataclass(frozen=True, config=_CFG)
class CaseBook:
    gain_sets: dict[str, GainSet]
    cases: dict[str, Case]
    controllers: dict[str, Controller]
    #: Per named world, gain sets that replace Table 2's rows there (a row the world's loops cannot fly).
    world_gain_sets: dict[str, dict[str, GainSet]] = dataclasses.field(default_factory=dict)

    @model_validator(mode="after")
    def _known_gains(self) -> CaseBook:
        for name, case in self.cases.items():
            if case.gains not in self.gain_sets:
                raise ValueError(
                    f"cases.{name}.gains = {case.gains!r}: not one of gain_sets {sorted(self.gain_sets)}"
                )
        for world, sets in self.world_gain_sets.items():
            for set_name in sets:
                if set_name not in self.gain_sets:
                    raise ValueError(f"world_gain_sets.{world}.{set_name}: not one of gain_sets "
                                     f"{sorted(self.gain_sets)}")
        for name, controller in self.controllers.items():
            for world, sets in controller.gain_sets.items():
                for set_name in sets:
                    if set_name not in self.gain_sets:
                        raise ValueError(f"controllers.{name}.gain_sets.{world}.{set_name}: not one of gain_sets "
                                         f"{sorted(self.gain_sets)}")
            try:
                load_fc_config(overrides=controller.fc)
            except ConfigError as err:
                raise ValueError(f"controllers.{name}.fc: {err}") from None
            for world, extra in controller.worlds.items():
                try:
                    load_fc_config(overrides=merge(controller.fc, extra))
                except ConfigError as err:
                    raise ValueError(f"controllers.{name}.worlds.{world}: {err}") from None
        return self

    def gains_for(self, name: str, *, world: str = "ideal", controller: str | None = None) -> GainSet:
        """The position gains case ``name`` flies in ``world`` (with ``controller``): the controller's own row for
        the case's gain set in that world, else the world's replacement row, else the Table 2 row."""
        set_name = self.cases[name].gains
        own = self.controllers[controller].gain_sets.get(world, {}) if controller is not None else {}
        if set_name in own:
            return own[set_name]
        return self.world_gain_sets.get(world, {}).get(set_name, self.gain_sets[set_name])

    def controller_overrides(self, name: str, *, controller: str, world: str = "ideal") -> dict[str, Any]:
        """The flight-controller configuration overrides that fly case ``name`` with the named ``controller`` in
        ``world``: the case's position gains (the controller's or the world's replacement row, if any), then the
        controller's own configuration, then what the controller adds for that world."""
        if controller not in self.controllers:
            raise KeyError(f"controller {controller!r}: not one of {sorted(self.controllers)}")
        gains = self.gains_for(name, world=world, controller=controller)
        ctrl = self.controllers[controller]
        out = merge({"position": {"kp": list(gains.kp), "kd": list(gains.kd)}}, ctrl.fc)
        return merge(out, ctrl.worlds.get(world, {}))

    def label(self, controller: str) -> str:
        """The report label of a named controller (its name if the book does not have it)."""
        found = self.controllers.get(controller)
        return found.label if found is not None else controller


_ADAPTER = TypeAdapter(CaseBook)


def load_cases(path: str | Path | None = None, *, overrides: dict[str, Any] | None = None) -> CaseBook:
    """The shipped ``cases.yaml`` (or ``path`` over it, then ``overrides``), validated."""
    return load_layers(_ADAPTER, package_yaml("gcs_scripts.experiments", "cases.yaml"), path, overrides)
