"""The PD+ESO cascade: position loop, attitude loop and six observers at their own fixed rates.

Stateful but pure: no I/O, no clock. ``update(t_us, meas, sp)`` is called with the simulated time; each loop
runs when its divider says so and every output is held between its ticks (zero-order hold), as a real
autopilot does. Paper frame (ENU, z up) throughout; the MAVLink link converts at its boundary.

Per observer tick the order is: position law (if due) and attitude law (if due) from the estimates propagated
to this instant, hard clip to +-u_M (Eq. 2), then each ESO folds in this measurement and propagates with the
clipped command it will see held (DECISIONS.md: the observers are fed the clipped command).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from fc.config import FcConfig
from fc.control.attitude import attitude_pd, clip, wrap_pi
from fc.control.position import invert_virtual_inputs, position_pd
from fc.estimation.eso import Eso, EsoGains
from fc.scheduler import Divider

Vec3 = tuple[float, float, float]


class Measurement(NamedTuple):
    """What the controller is told of the vehicle (ENU): position m, velocity m/s, ZYX Euler rad, rates rad/s."""

    pos: Vec3
    vel: Vec3
    att: Vec3
    rates: Vec3

    @classmethod
    def from_state(cls, s: tuple[float, ...]) -> Measurement:
        """From the plant's 12-state layout (x, y, z, phi, theta, psi, vx, vy, vz, p, q, r)."""
        return cls((s[0], s[1], s[2]), (s[6], s[7], s[8]), (s[3], s[4], s[5]), (s[9], s[10], s[11]))


class Setpoint(NamedTuple):
    """A trajectory sample (ENU): position m, velocity m/s, acceleration m/s^2, yaw rad, yaw rate rad/s."""

    pos: Vec3
    vel: Vec3 = (0.0, 0.0, 0.0)
    acc: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    yaw_rate_radps: float = 0.0


class Cascade:
    """The paper's controller. ``observer.enabled = False`` is "PD alone": same code, no compensation, and
    the measured velocity in place of the ESO's z2."""

    def __init__(self, config: FcConfig) -> None:
        self.config = config
        self.configure(config)
        self.controls: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.u_raw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.u_clip: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.att_ref: Vec3 = (0.0, 0.0, 0.0)
        self.started = False
        #: ``(U1, phi_d, theta_d)`` flown instead of the position loop's output (SET_ATTITUDE_TARGET), or None.
        self.attitude_override: tuple[float, float, float] | None = None

    def configure(self, config: FcConfig) -> None:
        """(Re)read gains, limits and rates; takes effect at the next tick. Observer states are kept."""
        self.config = config
        model, obs = config.model, config.observer
        self._damping = model.damping_per_s()
        self._g = model.gravity_mps2
        self._kp_pos = config.position.kp
        self._kd_pos = config.position.kd
        self._kp_att = config.attitude.kp
        self._kd_att = config.attitude.kd
        self._ff = config.attitude.feedforward
        self._bounds = config.limits.bounds
        self._tilt_max = config.limits.tilt_max_rad
        self._eso_on = obs.enabled
        self._k_comp = obs.compensation if obs.enabled else (0.0,) * 6
        old = getattr(self, "esos", None)
        self.esos = tuple(
            Eso(
                EsoGains(
                    beta1=obs.beta[0], beta2=obs.beta[1], beta3=obs.beta[2],
                    alpha1=obs.alpha[0], alpha2=obs.alpha[1], alpha3=obs.alpha[2],
                    delta=obs.delta, damping_per_s=self._damping[i], output=obs.output, tau_s=obs.tau_s,
                )
            )
            for i in range(6)
        )
        if old is not None:
            for new, prev in zip(self.esos, old, strict=True):
                new.z1, new.z2, new.z3 = prev.z1, prev.z2, prev.z3
        self._filtered = obs.output == "filtered_velocity"
        rates = config.rates
        self.pos_div = Divider(rates.position_hz)
        self.att_div = Divider(rates.attitude_hz)
        self.obs_div = Divider(rates.observer_hz)
        self._dt_obs = 1.0 / rates.observer_hz
        self._dt_pos = 1.0 / rates.position_hz
        self._lpf_gain = 1.0 - math.exp(-self._dt_obs / obs.tau_s)

    def reset(self, meas: Measurement) -> None:
        """Observers start at the measured state with zero disturbance estimate; outputs and phases cleared."""
        self._psi = meas.att[2]
        outputs = (*meas.pos, *meas.att)
        rates = (*meas.vel, *meas.rates)
        for eso, y, v in zip(self.esos, outputs, rates, strict=True):
            if self._filtered:
                eso.reset(y=v, rate=v)
            else:
                eso.reset(y=y, rate=v)
        self._vel_lpf = list(rates)
        self.controls = (0.0, 0.0, 0.0, 0.0)
        self.u_raw = (0.0, 0.0, 0.0, 0.0)
        self.u_clip = (0.0, 0.0, 0.0, 0.0)
        self.att_ref = (0.0, 0.0, meas.att[2])
        self._att_rate_ref = (0.0, 0.0)
        for div in (self.pos_div, self.att_div, self.obs_div):
            div.reset()
        self.started = True

    def reset_observers(self, meas: Measurement) -> None:
        """The observers back at the measured state with zero disturbance estimate (loop phases and outputs kept):
        called while the vehicle sits on the ground, where the support's reaction is no disturbance to learn."""
        psi = self._psi + wrap_pi(meas.att[2] - self._psi)
        outputs = (*meas.pos, meas.att[0], meas.att[1], psi)
        rates = (*meas.vel, *meas.rates)
        filtered = self._filtered
        for eso, y, v in zip(self.esos, outputs, rates):
            eso.reset(y=v if filtered else y, rate=v)
        self._vel_lpf = list(rates)

    def next_tick_us(self) -> int:
        """The earliest time at which some loop is due (0 before the first tick): callers may skip until then."""
        if not self.started:
            return 0
        return min(d.next_us if d.next_us is not None else 0 for d in (self.pos_div, self.att_div, self.obs_div))

    @property
    def disturbance_estimates(self) -> tuple[float, ...]:
        """The six z3 (x, y, z in m/s^2; roll, pitch, yaw in rad/s^2)."""
        return tuple(e.z3 for e in self.esos)

    def update(self, t_us: int, meas: Measurement, sp: Setpoint) -> tuple[float, float, float, float]:
        """Run whichever loops are due at ``t_us``; return the normalised controls ``clip(U) / u_M``."""
        if not self.started:
            self.reset(meas)
        pos_due = self.pos_div.due(t_us)
        att_due = self.att_div.due(t_us)
        obs_due = self.obs_div.due(t_us)
        if not (pos_due or att_due or obs_due):
            return self.controls
        # Continuous yaw: unwrap the measurement so the yaw observer never sees a 2 pi jump.
        psi = self._psi + wrap_pi(meas.att[2] - self._psi)
        self._psi = psi
        phi, theta = meas.att[0], meas.att[1]
        esos = self.esos
        eso_on = self._eso_on
        u_raw = list(self.u_raw)
        if pos_due and self.attitude_override is not None:
            thrust, phi_d, theta_d = self.attitude_override
            self._att_rate_ref = (0.0, 0.0)
            u_raw[0] = thrust
            self.att_ref = (phi_d, theta_d, self.att_ref[2])
        elif pos_due:
            vel = (esos[0].z2, esos[1].z2, esos[2].z2) if eso_on else meas.vel
            u1 = position_pd(
                pos=meas.pos, vel=vel, ref_pos=sp.pos, ref_vel=sp.vel, ref_acc=sp.acc,
                d_hat=(esos[0].z3, esos[1].z3, esos[2].z3), kp=self._kp_pos, kd=self._kd_pos,
                damping_per_s=self._damping[0:3], gravity_mps2=self._g, k_comp=self._k_comp[0:3],
            )
            thrust, phi_d, theta_d = invert_virtual_inputs(u1, psi, tilt_max_rad=self._tilt_max)
            if self._ff:
                prev = self.att_ref
                self._att_rate_ref = ((phi_d - prev[0]) / self._dt_pos, (theta_d - prev[1]) / self._dt_pos)
            u_raw[0] = thrust
            self.att_ref = (phi_d, theta_d, self.att_ref[2])
        if att_due:
            ref = self.att_ref
            psi_d = sp.yaw_rad
            self.att_ref = (ref[0], ref[1], psi_d)
            ff = self._ff
            rate_refs = (*self._att_rate_ref, sp.yaw_rate_radps) if ff else (0.0, 0.0, 0.0)
            errors = (phi - ref[0], theta - ref[1], wrap_pi(psi - psi_d))
            for i in range(3):
                rate = esos[3 + i].z2 if eso_on else meas.rates[i]
                u_raw[1 + i] = attitude_pd(
                    angle_error_rad=errors[i], rate_radps=rate, rate_ref_radps=rate_refs[i], acc_ref_radps2=0.0,
                    d_hat=esos[3 + i].z3, kp=self._kp_att[i], kd=self._kd_att[i],
                    damping_per_s=self._damping[3 + i], k_comp=self._k_comp[3 + i],
                )
        b = self._bounds
        u_clip = (clip(u_raw[0], b[0]), clip(u_raw[1], b[1]), clip(u_raw[2], b[2]), clip(u_raw[3], b[3]))
        self.u_raw = (u_raw[0], u_raw[1], u_raw[2], u_raw[3])
        self.u_clip = u_clip
        self.controls = (u_clip[0] / b[0], u_clip[1] / b[1], u_clip[2] / b[2], u_clip[3] / b[3])
        if obs_due:
            self._observe(meas, psi, u_clip)
        return self.controls

    def _observe(self, meas: Measurement, psi: float, u_clip: tuple[float, ...]) -> None:
        phi, theta = meas.att[0], meas.att[1]
        cph, sph = math.cos(phi), math.sin(phi)
        cth, sth = math.cos(theta), math.sin(theta)
        cps, sps = math.cos(psi), math.sin(psi)
        thrust = u_clip[0]
        known = (
            thrust * (cph * sth * cps + sph * sps),
            thrust * (cph * sth * sps - sph * cps),
            thrust * cph * cth - self._g,
            u_clip[1],
            u_clip[2],
            u_clip[3],
        )
        dt = self._dt_obs
        if self._filtered:
            lpf = self._vel_lpf
            k = self._lpf_gain
            rates = (*meas.vel, *meas.rates)
            for i in range(6):
                lpf[i] += k * (rates[i] - lpf[i])
            outputs = lpf
        else:
            outputs = (meas.pos[0], meas.pos[1], meas.pos[2], phi, theta, psi)
        for eso, y, a in zip(self.esos, outputs, known, strict=True):
            eso.step(y, a, dt)
