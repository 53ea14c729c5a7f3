"""The flight controller's configuration: YAML in, validated frozen dataclasses out.

Every tunable has a name, a unit (in its description), a range and a default here, in one place; the shipped
``defaults.yaml`` reproduces the paper (DECISIONS.md). Loading merges a user's YAML over the defaults and
validates: an unknown key, a wrong type or a value out of range raises ``ConfigError`` naming the key, the
value and what is allowed.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import ConfigDict, Field, Strict, TypeAdapter, model_validator
from pydantic.dataclasses import dataclass

from sitl_common.config import ConfigError, load_layers, package_yaml

__all__ = ["ConfigError", "FcConfig", "load_config"]

_CFG = ConfigDict(extra="forbid")


def _real(*, le: float, ge: float | None = None, gt: float | None = None, unit: str = "") -> Any:
    return Annotated[float, Strict(), Field(ge=ge, gt=gt, le=le, description=unit)]


def _triple(*, le: float, ge: float | None = None, gt: float | None = None, unit: str = "") -> Any:
    return tuple[_real(le=le, ge=ge, gt=gt, unit=unit), _real(le=le, ge=ge, gt=gt, unit=unit),
                 _real(le=le, ge=ge, gt=gt, unit=unit)]


def _six(*, le: float, ge: float | None = None, gt: float | None = None, unit: str = "") -> Any:
    """One value per channel: x, y, z, roll, pitch, yaw."""
    r = _real(le=le, ge=ge, gt=gt, unit=unit)
    return tuple[r, r, r, r, r, r]


Rate = Annotated[int, Strict(), Field(ge=1, le=100_000, description="Hz; must divide 1e6")]


@dataclass(frozen=True, config=_CFG)
class ModelConfig:
    """The controller's model of the vehicle (Table 1); used for drag feed-forward and the observers."""

    mass_kg: _real(gt=0, le=1000, unit="kg") = 1.06
    arm_length_m: _real(gt=0, le=10, unit="m") = 0.255
    gravity_mps2: _real(ge=0, le=100, unit="m/s^2") = 9.8
    drag_xyz_kgps: _triple(ge=0, le=100, unit="kg/s") = (0.01, 0.01, 0.01)
    drag_rpy: _triple(ge=0, le=100, unit="N s") = (0.012, 0.012, 0.012)
    inertia_kgm2: _triple(gt=0, le=1000, unit="kg m^2") = (0.02, 0.02, 0.05)

    def damping_per_s(self) -> tuple[float, ...]:
        """Linear damping per channel (x, y, z, roll, pitch, yaw) in 1/s: K/m and l K / I."""
        kx, ky, kz = self.drag_xyz_kgps
        return (
            kx / self.mass_kg,
            ky / self.mass_kg,
            kz / self.mass_kg,
            *(self.arm_length_m * k / i for k, i in zip(self.drag_rpy, self.inertia_kgm2, strict=True)),
        )


@dataclass(frozen=True, config=_CFG)
class PositionConfig:
    """Position PD gains per axis (x, y, z); defaults are Table 2 Case I."""

    kp: _triple(ge=0, le=1e4, unit="1/s^2") = (5.0, 5.0, 5.0)
    kd: _triple(ge=0, le=1e4, unit="1/s") = (5.0, 5.0, 5.0)


@dataclass(frozen=True, config=_CFG)
class AttitudeConfig:
    """Attitude PD gains per axis (roll, pitch, yaw), whether desired-rate feed-forward is used and what the roll
    and pitch rates fed forward are the change of: the tilt reference (``command``: the position loop's output,
    feedback and measurement noise in it) or the tilt the trajectory alone demands (``reference``); with
    ``reference``, ``feedforward_acceleration`` feeds that tilt's angular acceleration forward too (Eq. 20's
    acceleration term)."""

    kp: _triple(ge=0, le=1e7, unit="1/s^2") = (10000.0, 10000.0, 5.0)
    kd: _triple(ge=0, le=1e5, unit="1/s") = (140.0, 140.0, 5.0)
    feedforward: Annotated[bool, Strict()] = False
    feedforward_source: Literal["command", "reference"] = "command"
    feedforward_acceleration: Annotated[bool, Strict()] = False  # with "reference": its tilt acceleration too


@dataclass(frozen=True, config=_CFG)
class ObserverConfig:
    """The six ESOs (Eq. 24-25): gains (Table 3), fal settings, output choice and compensation gains k_i."""

    enabled: Annotated[bool, Strict()] = True
    beta: _triple(gt=0, le=1e8, unit="1/s, 1/s^2, 1/s^3 (scaled by fal)") = (100.0, 950.0, 6800.0)
    alpha: _triple(gt=0, le=1, unit="") = (1.0, 0.5, 0.25)
    delta: _real(gt=0, le=100, unit="same unit as the channel's output") = 0.01
    compensation: tuple[_real(ge=0, le=2), _real(ge=0, le=2), _real(ge=0, le=2),
                        _real(ge=0, le=2), _real(ge=0, le=2), _real(ge=0, le=2)] = (1.0,) * 6
    output: Literal["position", "filtered_velocity"] = "position"
    tau_s: _real(gt=0, le=10, unit="s") = 0.02
    # Per channel (x, y, z, roll, pitch, yaw): the options for noisy measurements (fc.estimation.eso, docs).
    bandwidth_radps: _six(ge=0, le=1e4, unit="rad/s (0: Han's fal ESO with beta, alpha; > 0: linear ESO, "
                          "beta = 3w, 3w^2, w^3)") = (0.0,) * 6
    delta_per_channel: _six(ge=0, le=100, unit="channel's output unit (0: observer.delta)") = (0.0,) * 6
    prefilter_tau_s: _six(ge=0, le=1, unit="s (0: off)") = (0.0,) * 6

    def channel_gains(self, channel: int) -> tuple[tuple[float, float, float], tuple[float, float, float], float]:
        """``(beta, alpha, delta)`` the observer of ``channel`` (0..5) runs with, options applied."""
        from fc.estimation.eso import linear_gains

        w = self.bandwidth_radps[channel]
        delta = self.delta_per_channel[channel] or self.delta
        if w > 0.0:
            return linear_gains(w), (1.0, 1.0, 1.0), delta
        return self.beta, self.alpha, delta


@dataclass(frozen=True, config=_CFG)
class LimitsConfig:
    """Saturation bounds u_M (Eq. 2) and the tilt limit on phi_d, theta_d."""

    thrust_max_mps2: _real(gt=0, le=1000, unit="m/s^2") = 39.2
    angular_accel_max_radps2: _triple(gt=0, le=1e6, unit="rad/s^2") = (1000.0, 1000.0, 1000.0)
    tilt_max_deg: _real(gt=0, le=89, unit="deg") = 60.0

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return (self.thrust_max_mps2, *self.angular_accel_max_radps2)

    @property
    def tilt_max_rad(self) -> float:
        return math.radians(self.tilt_max_deg)


@dataclass(frozen=True, config=_CFG)
class RatesConfig:
    """Loop rates. Each must divide 1e6 so ticks land on whole microseconds."""

    position_hz: Rate = 100
    attitude_hz: Rate = 500
    observer_hz: Rate = 500

    @model_validator(mode="after")
    def _whole_us(self) -> RatesConfig:
        for name in ("position_hz", "attitude_hz", "observer_hz"):
            value = getattr(self, name)
            if 1_000_000 % value:
                raise ValueError(f"rates.{name}={value} must divide 1000000 (whole microsecond periods)")
        return self


_Pos = Annotated[float, Strict(), Field(ge=-100.0, le=100.0, description="m")]
_ARM45 = 0.255 / math.sqrt(2.0)  # the model's arm length at 45 degrees (quad X)
_Km = Annotated[float, Strict(), Field(ge=-1.0, le=1.0, description="m (Nm/N)")]


@dataclass(frozen=True, config=_CFG)
class AllocationConfig:
    """What fc sends: ``rotor_count`` 0, the paper's virtual inputs U1..U4 (normalised by u_M); 4, PX4's quad
    allocation (``fc.control.allocation``) of them to four motor commands in 0..1 over the rotor geometry
    (PX4's CA_ROTORn_PX / PY / KM: body FRD position, moment ratio, > 0 counter-clockwise). The rotor's full
    thrust is ``model.mass_kg * limits.thrust_max_mps2 / 4``. The world must fly rotors too (docs/sitl.md)."""

    rotor_count: Annotated[int, Strict(), Field(ge=0, le=4, description="rotors (0: virtual inputs)")] = 0
    rotor_px_m: tuple[_Pos, _Pos, _Pos, _Pos] = (_ARM45, -_ARM45, _ARM45, -_ARM45)
    rotor_py_m: tuple[_Pos, _Pos, _Pos, _Pos] = (_ARM45, -_ARM45, -_ARM45, _ARM45)
    rotor_km_m: tuple[_Km, _Km, _Km, _Km] = (0.05, 0.05, -0.05, -0.05)

    @model_validator(mode="after")
    def _quad(self) -> AllocationConfig:
        if self.rotor_count not in (0, 4):
            raise ValueError(f"allocation.rotor_count = {self.rotor_count}: 0 (virtual inputs) or 4 (quad X)")
        return self


@dataclass(frozen=True, config=_CFG)
class HoverThrustConfig:
    """PX4's hover thrust estimator (``MPC_USE_HTE``, ``HTE_*``; ``fc.estimation.hover_thrust``), off by default.
    On, the position loop scales its thrust by the estimated hover thrust over the model's (``MDL_G /
    LIM_THR_MAX``: fc's thrust command is an acceleration of the model mass), and the x, y, z observers are told
    the acceleration that thrust gives the vehicle so estimated; the estimate fuses the z observer's acceleration."""

    enabled: Annotated[bool, Strict()] = False
    process_noise: _real(ge=0.0001, le=1.0, unit="normalized_thrust/s") = 0.0036
    acc_gate: _real(ge=1.0, le=10.0, unit="SD") = 3.0
    err_init: _real(ge=0.0, le=1.0, unit="normalized_thrust") = 0.1
    vxy_thr_mps: _real(ge=1.0, le=20.0, unit="m/s") = 10.0
    vz_thr_mps: _real(ge=1.0, le=10.0, unit="m/s") = 2.0
    thr_range: _real(ge=0.01, le=0.4, unit="normalized_thrust") = 0.2


@dataclass(frozen=True, config=_CFG)
class FcConfig:
    model: ModelConfig = ModelConfig()
    position: PositionConfig = PositionConfig()
    attitude: AttitudeConfig = AttitudeConfig()
    observer: ObserverConfig = ObserverConfig()
    limits: LimitsConfig = LimitsConfig()
    rates: RatesConfig = RatesConfig()
    allocation: AllocationConfig = AllocationConfig()
    hover_thrust: HoverThrustConfig = HoverThrustConfig()

    @model_validator(mode="after")
    def _hover_thrust_needs_gravity(self) -> FcConfig:
        if self.hover_thrust.enabled and self.model.gravity_mps2 <= 0.0:
            raise ValueError("hover_thrust.enabled needs model.gravity_mps2 > 0 (the hover thrust is MDL_G / "
                             "LIM_THR_MAX)")
        return self


_ADAPTER = TypeAdapter(FcConfig)


def defaults_dict() -> dict[str, Any]:
    """The shipped defaults as a plain mapping."""
    return package_yaml("fc")


def load_config(path: str | Path | None = None, *, overrides: dict[str, Any] | None = None) -> FcConfig:
    """Defaults, then the YAML file at ``path`` (if any), then ``overrides``; validated (``ConfigError``)."""
    return load_layers(_ADAPTER, defaults_dict(), path, overrides)
