"""The world's configuration: sensors, actuators, wind, aerodynamics, model mismatch, compute delay, GPS.

One validated schema (pydantic, as every configuration of the project), laid as the ``world:`` key of a scenario
(``simlink.config.Scenario``). Named worlds are YAML files in ``simlink/worlds/`` (``ideal``, ``mocap``, ``rtk``,
``realistic``); ``load_world(NAME or FILE)`` lays one over the defaults below, which are the ideal world (exact
measurements, instant motors, still air, the plant exactly fc's model): today's behaviour. Units are SI and in
the key names; docs/world.md gives every parameter's source.

Frames: the paper's (ENU, z up). The 12 measured quantities are the plant's state layout (``simlink.plant``):
position, attitude (ZYX Euler), velocity, Euler-angle rates (equal to the body rates at hover).
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import ConfigDict, Field, Strict, TypeAdapter, model_validator
from pydantic.dataclasses import dataclass

from sitl_common.config import ConfigError, load_layers, package_yaml, read_yaml
from sitl_common.failures import FaultWindow

_CFG = ConfigDict(extra="forbid")


def _real(*, ge: float | None = None, gt: float | None = None, le: float, unit: str) -> Any:
    return Annotated[float, Strict(), Field(ge=ge, gt=gt, le=le, description=unit)]


def _vec3(*, ge: float | None = None, le: float, unit: str) -> Any:
    item = Annotated[float, Strict(), Field(ge=ge, le=le, description=unit)]
    return tuple[item, item, item]


@dataclass(frozen=True, config=_CFG)
class SensorChannel:
    """One measured quantity (three components): ``measured = true(t - delay) + bias + walk(t) + noise``.

    ``noise_sigma``: white noise per sample (one sample per lockstep exchange); ``bias``: constant;
    ``bias_walk_sigma``: the bias random walk's rate (unit per sqrt(s); the walk's standard deviation after
    T seconds is ``bias_walk_sigma * sqrt(T)``)."""

    noise_sigma: _vec3(ge=0.0, le=10.0, unit="m | m/s | rad | rad/s") = (0.0, 0.0, 0.0)
    bias: _vec3(ge=-10.0, le=10.0, unit="m | m/s | rad | rad/s") = (0.0, 0.0, 0.0)
    bias_walk_sigma: _vec3(ge=0.0, le=10.0, unit="(m | m/s | rad | rad/s) / sqrt(s)") = (0.0, 0.0, 0.0)

    @property
    def active(self) -> bool:
        return any(self.noise_sigma) or any(self.bias) or any(self.bias_walk_sigma)


@dataclass(frozen=True, config=_CFG)
class SensorsConfig:
    """What fc measures. ``delay_steps``: the measurement is the state this many physics steps old;
    ``dropout_prob``: per exchange, the chance that no new measurement is delivered (fc is sent the previous
    one again: the lockstep datagram is the clock and always goes; ODOMETRY's quality is -1 then)."""

    position: SensorChannel = SensorChannel()
    velocity: SensorChannel = SensorChannel()
    attitude: SensorChannel = SensorChannel()
    rates: SensorChannel = SensorChannel()
    delay_steps: Annotated[int, Strict(), Field(ge=0, le=1000, description="physics steps")] = 0
    dropout_prob: _real(ge=0.0, le=0.5, unit="probability per exchange") = 0.0

    @property
    def random(self) -> bool:
        chans = (self.position, self.velocity, self.attitude, self.rates)
        return self.dropout_prob > 0.0 or any(any(c.noise_sigma) or any(c.bias_walk_sigma) for c in chans)


_Tau = Annotated[float, Strict(), Field(ge=0.0, le=1.0, description="s")]
_Rate = Annotated[float, Strict(), Field(gt=0.0, le=1e6, description="1/s (normalised control per second)")]


@dataclass(frozen=True, config=_CFG)
class ActuatorsConfig:
    """Per control U1..U4: a first-order lag of time constant ``tau_s`` (0 = instant) on the normalised command,
    then (optionally) a rate limit on the lag's output, then the plant's ``u_M tanh``."""

    tau_s: tuple[_Tau, _Tau, _Tau, _Tau] = (0.0, 0.0, 0.0, 0.0)
    rate_limit_per_s: tuple[_Rate, _Rate, _Rate, _Rate] | None = None


Turbulence = Literal["none", "light", "moderate", "severe"]


@dataclass(frozen=True, config=_CFG)
class WindConfig:
    """A mean wind plus Dryden turbulence (MIL-F-8785C low-altitude form, ``simlink.world.wind``), acting through
    the plant's drag on the air-relative velocity. The turbulence is evaluated at ``altitude_m`` (the case's
    flight level) and carried past the vehicle at the mean wind speed (Taylor's frozen turbulence)."""

    mean_mps: _vec3(ge=-50.0, le=50.0, unit="m/s (ENU)") = (0.0, 0.0, 0.0)
    turbulence: Turbulence = "none"
    altitude_m: _real(ge=1.0, le=300.0, unit="m") = 10.0

    @model_validator(mode="after")
    def _airspeed(self) -> WindConfig:
        if self.turbulence != "none" and math.hypot(*self.mean_mps) < 1.0:
            raise ValueError(f"wind.turbulence = {self.turbulence!r} needs |wind.mean_mps| >= 1 m/s (the Dryden "
                             f"filters' airspeed), got {math.hypot(*self.mean_mps):.3g}")
        return self


@dataclass(frozen=True, config=_CFG)
class AeroConfig:
    """Rotor (blade-flapping / induced) drag the plant has and fc's model does not: linear in the air-relative
    velocity, added to the vehicle's translational drag K (kg/s)."""

    rotor_drag_xy_kgps: _real(ge=0.0, le=10.0, unit="kg/s") = 0.0
    rotor_drag_z_kgps: _real(ge=0.0, le=10.0, unit="kg/s") = 0.0


@dataclass(frozen=True, config=_CFG)
class MismatchConfig:
    """The plant against fc's model: the true mass, inertia and (paper) drag are these multiples of the
    configured vehicle's, which is what fc's model holds."""

    mass_scale: _real(ge=0.5, le=2.0, unit="1") = 1.0
    inertia_scale: _real(ge=0.5, le=2.0, unit="1") = 1.0
    drag_scale: _real(ge=0.0, le=10.0, unit="1") = 1.0


@dataclass(frozen=True, config=_CFG)
class GpsOutage:
    """No fix from ``start_s`` to ``end_s`` (case time, s): fix type NO_FIX, no satellites."""

    start_s: _real(ge=0.0, le=1e6, unit="s (case time)")
    end_s: _real(ge=0.0, le=1e6, unit="s (case time)")

    @model_validator(mode="after")
    def _ordered(self) -> GpsOutage:
        if not self.end_s > self.start_s:
            raise ValueError(f"gps outage end_s = {self.end_s} must be after start_s = {self.start_s}")
        return self


_OptSigma = Annotated[float, Strict(), Field(ge=0.0, le=100.0, description="m | m/s")] | None


@dataclass(frozen=True, config=_CFG)
class GpsConfig:
    """A GNSS receiver (``simlink.world.gps``): HIL_GPS at ``rate_hz`` of simulated time, the true position and
    velocity plus white noise of ``horizontal_sigma_m`` (east and north each), ``vertical_sigma_m`` and
    ``velocity_sigma_mps`` (None: the position / velocity sensor's own ``noise_sigma``), reported with
    eph / epv = 100 x those sigmas (cm) and ``satellites`` in view at ``fix_type``; during an ``outages``
    window no fix. Off (the default): no HIL_GPS, fc reports GPS_RAW_INT from its state."""

    enabled: Annotated[bool, Strict()] = False
    rate_hz: Annotated[int, Strict(), Field(ge=1, le=50, description="Hz (must divide the exchange rate)")] = 10
    horizontal_sigma_m: _OptSigma = None
    vertical_sigma_m: _OptSigma = None
    velocity_sigma_mps: _OptSigma = None
    satellites: Annotated[int, Strict(), Field(ge=4, le=40, description="satellites in view with a fix")] = 10
    fix_type: Annotated[int, Strict(), Field(ge=3, le=6, description="GPS_FIX_TYPE: 3 3D, 4 DGPS, 5 RTK float, "
                                                                       "6 RTK fixed")] = 3
    outages: tuple[GpsOutage, ...] = ()


@dataclass(frozen=True, config=_CFG)
class RotorFault:
    """From case time ``at_s`` on, rotor ``rotor`` (PX4's quad X numbering, ``sitl_common.rotors``) delivers
    ``1 - loss`` of the thrust it is commanded (loss of effectiveness); ``stuck``: it also holds the command it
    had at ``at_s`` whatever fc sends (MAV_CMD_INJECT_FAILURE motor stuck). ``loss`` 0 and not stuck: no fault."""

    rotor: Annotated[int, Strict(), Field(ge=0, le=3, description="rotor index (0..3)")] = 0
    loss: _real(ge=0.0, le=1.0, unit="fraction of the rotor's thrust lost") = 0.0
    at_s: _real(ge=0.0, le=1e6, unit="s (case time)") = 0.0
    stuck: Annotated[bool, Strict()] = False


@dataclass(frozen=True, config=_CFG)
class RotorsConfig:
    """The rotor-level vehicle (``simlink.world.rotors``): off (the default), the plant takes the paper's virtual
    inputs through ``u_M tanh`` (Eq. 3); on, four rotors of an X quadrotor from the vehicle's arm length, each
    commanded in [0, 1] (HIL_ACTUATOR_CONTROLS from fc's allocation), thrust ``eff * clip(a, 0, 1) * T_max`` with
    ``T_max = m * thrust_max_mps2 / 4``, its lag ``actuators.tau_s[i]`` (and rate limit) per rotor, the yaw
    moment ``yaw_moment_m`` times the thrust; ``eff`` each rotor's effectiveness (1 healthy), ``fault`` a
    scheduled loss of it."""

    enabled: Annotated[bool, Strict()] = False
    yaw_moment_m: _real(gt=0.0, le=1.0, unit="m (N m of yaw per N of thrust)") = 0.05
    fault: RotorFault = RotorFault()

    @model_validator(mode="after")
    def _needs_rotors(self) -> RotorsConfig:
        if (self.fault.loss > 0.0 or self.fault.stuck) and not self.enabled:
            raise ValueError(f"rotors.fault = {self.fault}: a rotor fault needs rotors.enabled: true")
        return self


@dataclass(frozen=True, config=_CFG)
class WorldConfig:
    """Everything around the rigid body. The defaults are the ideal world."""

    seed: Annotated[int, Strict(), Field(ge=0, le=2**63 - 1, description="numpy SeedSequence entropy")] = 0
    sensors: SensorsConfig = SensorsConfig()
    actuators: ActuatorsConfig = ActuatorsConfig()
    wind: WindConfig = WindConfig()
    aero: AeroConfig = AeroConfig()
    mismatch: MismatchConfig = MismatchConfig()
    compute_delay_exchanges: Annotated[int, Strict(), Field(ge=0, le=50, description="exchanges")] = 0
    gps: GpsConfig = GpsConfig()
    rotors: RotorsConfig = RotorsConfig()
    #: failures scheduled at case times (``sitl_common.failures.FaultWindow``, the types each unit implements are
    #: ``sitl_common.failures.UNITS``'): the plant's act in this world (``simlink.world.faults``), fc's in fc
    faults: tuple[FaultWindow, ...] = ()

    @model_validator(mode="after")
    def _one_window_per_unit(self) -> WorldConfig:
        units = [w.unit for w in self.faults]
        for unit in sorted(set(units)):
            if units.count(unit) > 1:
                raise ValueError(f"faults: {units.count(unit)} windows of {unit}: at most one per unit")
        return self


_ADAPTER = TypeAdapter(WorldConfig)
DEFAULT_WORLD = "ideal"


def world_names() -> tuple[str, ...]:
    """The named worlds shipped in ``simlink/worlds/``."""
    files = resources.files("simlink").joinpath("worlds").iterdir()
    return tuple(sorted(f.name[:-5] for f in files if f.name.endswith(".yaml")))


def world_layer(world: str | Path | None) -> dict[str, Any]:
    """The YAML mapping of a named world (``ideal``, ``realistic``, ...) or of a world file."""
    if world is None:
        return {}
    text = str(world)
    if text in world_names():
        return package_yaml("simlink", f"worlds/{text}.yaml")
    if text.endswith((".yaml", ".yml")) or "/" in text:
        return read_yaml(text)
    raise ConfigError(f"world = {text!r}: not one of {list(world_names())} nor a .yaml file")


def load_world(world: str | Path | None = DEFAULT_WORLD, *, overrides: dict[str, Any] | None = None) -> WorldConfig:
    """A named world (or world file) over the ideal defaults, then ``overrides``; validated."""
    return load_layers(_ADAPTER, world_layer(world), None, overrides)


def realistic() -> WorldConfig:
    """The ``realistic`` world as flown (for the observer side: actuator tau, delays, noise levels)."""
    return load_world("realistic")


def timing(world: WorldConfig, *, physics_hz: int = 1000, exchange_hz: int = 500) -> dict[str, Any]:
    """The world's lags in seconds, for a loop analysis: the measurement delay, the compute delay, their sum
    (the pure delay from a state to the controls that answer it taking effect, besides the exchange's zero-order
    hold) and the actuators' time constants and rate limits."""
    measurement = world.sensors.delay_steps / physics_hz
    compute = world.compute_delay_exchanges / exchange_hz
    return {"measurement_delay_s": measurement, "compute_delay_s": compute, "total_delay_s": measurement + compute,
            "exchange_period_s": 1.0 / exchange_hz, "actuator_tau_s": list(world.actuators.tau_s),
            "actuator_rate_limit_per_s": None if world.actuators.rate_limit_per_s is None
            else list(world.actuators.rate_limit_per_s)}


def world_params(world: WorldConfig) -> dict[str, Any]:
    """Every model's parameters as flown, SI units, keys as in the world YAML (``metrics.json``'s
    ``world_params``)."""
    return _ADAPTER.dump_python(world, mode="json")


def validate_world(data: dict[str, Any], *, source: str = "world") -> WorldConfig:
    from sitl_common.config import validate

    return validate(_ADAPTER, data, source=source)
