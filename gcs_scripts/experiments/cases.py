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
from sitl_common.config import ConfigError, load_layers, merge, package_yaml, read_yaml

_CFG = ConfigDict(extra="forbid")
_Real = Annotated[float, Strict()]
_Vec3 = tuple[_Real, _Real, _Real]
PAPER_CONTROLLERS = ("pd", "pd_eso")
#: The controllers ``sitl paper`` flies in a world other than ``ideal``: PD tuned for lag and delay, the paper's
#: PD+ESO and the recommended PD+ESO robust.
WORLD_CONTROLLERS = ("pd_lag", "pd_eso", "pd_eso_robust")


def paper_controllers(world: str | Path) -> tuple[str, ...]:
    """What ``sitl paper --world W`` flies: the paper's PD and PD+ESO in the paper's ideal world; PD tuned for lag
    and delay, the paper's PD+ESO and PD+ESO robust in any other (a world name or file). The choice names
    controllers; each flies the same configuration in every world."""
    return PAPER_CONTROLLERS if str(world) == "ideal" else WORLD_CONTROLLERS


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
    """A named flight-controller configuration, complete and world-independent: a label for reports, the fc
    configuration it lays over the case's position gains (any key of fc/defaults.yaml; position gains there fly in
    every case) and ``gain_sets``: its own position gains per gain set, in place of Table 2's row (its own loops'
    derivation)."""

    label: str
    fc: dict[str, Any]
    gain_sets: dict[str, GainSet] = dataclasses.field(default_factory=dict)


@dataclass(frozen=True, config=_CFG)
class CaseBook:
    gain_sets: dict[str, GainSet]
    cases: dict[str, Case]
    controllers: dict[str, Controller]

    @model_validator(mode="after")
    def _known_gains(self) -> CaseBook:
        for name, case in self.cases.items():
            if case.gains not in self.gain_sets:
                raise ValueError(
                    f"cases.{name}.gains = {case.gains!r}: not one of gain_sets {sorted(self.gain_sets)}"
                )
        for name, controller in self.controllers.items():
            for set_name in controller.gain_sets:
                if set_name not in self.gain_sets:
                    raise ValueError(f"controllers.{name}.gain_sets.{set_name}: not one of gain_sets "
                                     f"{sorted(self.gain_sets)}")
            try:
                load_fc_config(overrides=controller.fc)
            except ConfigError as err:
                raise ValueError(f"controllers.{name}.fc: {err}") from None
        return self

    def gains_for(self, name: str, *, controller: str | None = None) -> GainSet:
        """The position gains case ``name`` flies with ``controller``: the controller's own row for the case's
        gain set, else the Table 2 row (a controller whose ``fc`` sets position gains flies those instead)."""
        set_name = self.cases[name].gains
        own = self.controllers[controller].gain_sets if controller is not None else {}
        return own.get(set_name, self.gain_sets[set_name])

    def controller_overrides(self, name: str, *, controller: str) -> dict[str, Any]:
        """The flight-controller configuration overrides that fly case ``name`` with the named ``controller``, in
        any world: the case's position gains (the controller's own row, if any), then the controller's own
        configuration."""
        if controller not in self.controllers:
            raise KeyError(f"controller {controller!r}: not one of {sorted(self.controllers)}")
        gains = self.gains_for(name, controller=controller)
        return merge({"position": {"kp": list(gains.kp), "kd": list(gains.kd)}}, self.controllers[controller].fc)

    def label(self, controller: str) -> str:
        """The report label of a named controller (its name if the book does not have it)."""
        found = self.controllers.get(controller)
        return found.label if found is not None else controller


_ADAPTER = TypeAdapter(CaseBook)


def load_cases(path: str | Path | None = None, *, overrides: dict[str, Any] | None = None) -> CaseBook:
    """The shipped ``cases.yaml`` (or ``path`` over it, then ``overrides``), validated."""
    return load_layers(_ADAPTER, package_yaml("gcs_scripts.experiments", "cases.yaml"), path, overrides)


CONTROLLER_SUFFIXES = (".yaml", ".yml")


def is_controller_file(name: str | Path) -> bool:
    """Whether a controller name is a file: a YAML flight-controller configuration (``sitl-fc --config``'s,
    e.g. ``sitl tune``'s ``tuned.yaml``) that flies as a named controller."""
    return str(name).endswith(CONTROLLER_SUFFIXES)


def controller_file_layer(path: str | Path) -> tuple[str, dict[str, Any]]:
    """A controller file as a case-book layer: its name (the file's stem) and ``{"controllers": {name: ...}}``
    with the file's configuration as the controller's ``fc`` (position gains there fly in every case)."""
    path = Path(path)
    data = read_yaml(path)
    try:
        load_fc_config(overrides=data)
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None
    return path.stem, {"controllers": {path.stem: {"label": path.stem, "fc": data}}}


def with_controllers(book_overrides: dict[str, Any] | None, names: tuple[str, ...] | list[str],
                     *, base: Path | None = None) -> tuple[dict[str, Any] | None, tuple[str, ...]]:
    """Case-book overrides with every controller file of ``names`` added (relative paths from ``base``), and
    the names as the book then knows them (a file's stem)."""
    out = book_overrides
    resolved = []
    for name in names:
        if is_controller_file(name):
            path = Path(name) if base is None or Path(name).is_absolute() else base / name
            stem, layer = controller_file_layer(path)
            out = merge(out or {}, layer)
            resolved.append(stem)
        else:
            resolved.append(str(name))
    return out, tuple(resolved)
