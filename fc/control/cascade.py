"""The PD+ESO cascade: position loop, attitude loop and six observers at their own fixed rates.

Stateful but pure: no I/O, no clock. Each loop runs when its divider (in the exchange record, ``fc.state``) says
so and every output is held between its ticks (zero-order hold), as a real autopilot does; the tick that
schedules and runs them is fc's exchange's (``fc.exchange.control_step``, compiled in). Paper frame (ENU, z up)
throughout; the MAVLink link converts at its boundary.

Per observer tick the order is: position law (if due) and attitude law (if due) from the estimates propagated
to this instant, hard clip to +-u_M (Eq. 2), then each ESO folds in this measurement and propagates with the
clipped command it will see held (DECISIONS.md: the observers are fed the clipped command).

The tick's arithmetic runs in ``fc.control.kernel`` (compiled, over flat arrays) from the same math functions
(``fc.control.position``, ``fc.control.attitude``, ``fc.estimation.eso``); this class holds the loops' rates,
loads the configuration and the tick's inputs and presents the state.
"""

from __future__ import annotations

import math

import numpy as np

from fc.config import FcConfig
from fc.control import allocation
from fc.control import kernel as k
from fc.control.attitude import wrap_pi
from fc.control.samples import Measurement, Setpoint, Vec3
from fc.estimation.eso import Eso, EsoGains, prefilter_gain
from fc.estimation.hover_thrust import hover_range
from fc.scheduler import FieldDivider
from fc.state import new_state

#: The cascade's arrays: the kernel's state, its parameters, the tick's measurement (12) and setpoint (11).
ARRAYS_SIZE = k.S_SIZE + k.P_SIZE + 23


class Cascade:
    """The paper's controller. ``observer.enabled = False`` is "PD alone": same code, no compensation, and
    the measured velocity in place of the ESO's z2."""

    def __init__(self, config: FcConfig, *, record: np.ndarray | None = None, arrays: np.ndarray | None = None) -> None:
        """``record``: the exchange record (``fc.state``) the loop dividers live in (a fresh one if None);
        ``arrays``: the zeroed float64 array of ``ARRAYS_SIZE`` the state lives in (``fc.exchange.cascade_of``: the
        exchange's arena; a fresh one if None)."""
        k.warm_up()  # loads the compiled tick
        # The controller state (fc.control.kernel's layout), the parameters, and this tick's measurement (pos, vel,
        # att, rates) and setpoint (pos, vel, acc, yaw, yaw rate), flat and float64 whatever came in (one array, so
        # the onboard log can take both in one copy): views of one array, ``arrays`` (fc.exchange's kernel takes
        # them in one argument).
        if arrays is None:
            arrays = np.zeros(ARRAYS_SIZE)
        elif arrays.shape != (ARRAYS_SIZE,):
            raise ValueError(f"Cascade: arrays of {ARRAYS_SIZE} float64 expected, got {arrays.shape}")
        self.arrays = arrays
        self._s = self.arrays[:k.S_SIZE]
        self._p = self.arrays[k.S_SIZE:k.S_SIZE + k.P_SIZE]
        self._io = self.arrays[k.S_SIZE + k.P_SIZE:]
        self._meas = self._io[:12]
        self._sp = self._io[12:]
        self.record = record if record is not None else new_state()
        self._override_on = self.record["override"]
        self._override_u = self.record["override_u"][0]
        self.configure(config)
        self.started = False
        self.attitude_override = None

    def configure(self, config: FcConfig) -> None:
        """(Re)read gains, limits and rates; takes effect at the next tick. Observer states are kept."""
        self.config = config
        model, obs = config.model, config.observer
        damping = model.damping_per_s()
        rates = config.rates
        dt_obs = 1.0 / rates.observer_hz
        channels = []
        for c in range(6):
            beta, alpha, delta = obs.channel_gains(c)
            gains = EsoGains(beta1=beta[0], beta2=beta[1], beta3=beta[2], alpha1=alpha[0], alpha2=alpha[1],
                             alpha3=alpha[2], delta=delta, output=obs.output, tau_s=obs.tau_s)
            channels.append((beta, alpha, delta, Eso(gains).fal_slopes))  # Eso validates; its slopes are ours
        p = self._p
        p[k.P_KP_POS:k.P_KP_POS + 3] = config.position.kp
        p[k.P_KD_POS:k.P_KD_POS + 3] = config.position.kd
        p[k.P_KP_ATT:k.P_KP_ATT + 3] = config.attitude.kp
        p[k.P_KD_ATT:k.P_KD_ATT + 3] = config.attitude.kd
        p[k.P_DAMPING:k.P_DAMPING + 6] = damping
        p[k.P_K_COMP:k.P_K_COMP + 6] = obs.compensation if obs.enabled else (0.0,) * 6
        p[k.P_BOUNDS:k.P_BOUNDS + 4] = config.limits.bounds
        p[k.P_GRAVITY] = model.gravity_mps2
        p[k.P_TILT_MAX] = config.limits.tilt_max_rad
        p[k.P_DT_OBS] = 1.0 / rates.observer_hz
        p[k.P_DT_POS] = 1.0 / rates.position_hz
        p[k.P_LPF_GAIN] = 1.0 - math.exp(-(1.0 / rates.observer_hz) / obs.tau_s)
        att = config.attitude
        p[k.P_FEEDFORWARD] = (0.0 if not att.feedforward else k.FF_REFERENCE if att.feedforward_source == "reference"
                              else 1.0)
        p[k.P_FF_ACC] = float(att.feedforward_acceleration)
        p[k.P_ESO_ON] = float(obs.enabled)
        p[k.P_FILTERED] = float(obs.output == "filtered_velocity")
        for c, (beta, alpha, delta, slopes) in enumerate(channels):
            p[k.P_BETA + 3 * c:k.P_BETA + 3 * c + 3] = beta
            p[k.P_ALPHA + 3 * c:k.P_ALPHA + 3 * c + 3] = alpha
            p[k.P_DELTA + c] = delta
            p[k.P_FAL_SLOPE + 3 * c:k.P_FAL_SLOPE + 3 * c + 3] = slopes
            tau = obs.prefilter_tau_s[c]
            p[k.P_PF_GAIN + c] = prefilter_gain(tau, dt_obs) if tau > 0.0 else 0.0
        p[k.P_TAU] = obs.tau_s
        alloc = config.allocation
        p[k.P_ROTORS] = float(alloc.rotor_count)
        if alloc.rotor_count:
            b = allocation.effectiveness(px_m=alloc.rotor_px_m, py_m=alloc.rotor_py_m, km_m=alloc.rotor_km_m,
                                         thrust_max_n=model.mass_kg * config.limits.thrust_max_mps2 / 4.0,
                                         mass_kg=model.mass_kg, inertia_kgm2=model.inertia_kgm2)
            p[k.P_EFF:k.P_EFF + 16] = b.ravel()
            p[k.P_MIX:k.P_MIX + 16] = np.linalg.inv(b).ravel()
        hte = config.hover_thrust
        p[k.P_HTE] = float(hte.enabled)
        p[k.P_HT_NOISE] = hte.process_noise
        p[k.P_HT_GATE] = hte.acc_gate
        p[k.P_HT_VXY] = hte.vxy_thr_mps
        p[k.P_HT_VZ] = hte.vz_thr_mps
        p[k.P_HT_H0] = model.gravity_mps2 / config.limits.thrust_max_mps2  # fc's thrust: the model mass's acceleration
        p[k.P_HT_MIN], p[k.P_HT_MAX] = hover_range(p[k.P_HT_H0], hte.thr_range)
        p[k.P_HT_VAR0] = hte.err_init * hte.err_init
        self._filtered = obs.output == "filtered_velocity"
        self.pos_div = FieldDivider(rates.position_hz, self.record, "pos")
        self.att_div = FieldDivider(rates.attitude_hz, self.record, "att")
        self.obs_div = FieldDivider(rates.observer_hz, self.record, "obs")

    @property
    def attitude_override(self) -> tuple[float, float, float] | None:
        """``(U1, phi_d, theta_d)`` flown instead of the position loop's output (SET_ATTITUDE_TARGET), or None
        (the record's ``override`` says which, for the compiled exchange)."""
        return self._override

    @attitude_override.setter
    def attitude_override(self, value: tuple[float, float, float] | None) -> None:
        self._override = value
        self._override_on[0] = value is not None
        self._override_u[:] = value if value is not None else 0.0

    # ---- the state, read-only views -------------------------------------------------------------------------
    @property
    def controls(self) -> tuple[float, float, float, float]:
        """The normalised controls ``clip(U) / u_M`` of the last ticks (held between them)."""
        return tuple(self._s[k.S_CTRL:k.S_CTRL + 4].tolist())  # type: ignore[return-value]

    @property
    def u_raw(self) -> tuple[float, float, float, float]:
        """U1..U4 before the clip."""
        return tuple(self._s[k.S_U_RAW:k.S_U_RAW + 4].tolist())  # type: ignore[return-value]

    @property
    def u_clip(self) -> tuple[float, float, float, float]:
        """U1..U4 after the clip (Eq. 2): what is sent, times u_M; with rotors, what the motor commands achieve."""
        return tuple(self._s[k.S_U_CLIP:k.S_U_CLIP + 4].tolist())  # type: ignore[return-value]

    @property
    def rotors(self) -> bool:
        """The controls are four rotor commands (``allocation.rotor_count`` 4), not U / u_M."""
        return bool(self._p[k.P_ROTORS] != 0.0)

    @property
    def thrust_mps2(self) -> float:
        """U1 after the clip (m/s^2): ``u_clip[0]``."""
        return float(self._s[k.S_U_CLIP])

    @property
    def att_ref(self) -> Vec3:
        """(phi_d, theta_d, psi_d) of the last ticks (rad)."""
        return tuple(self._s[k.S_ATT_REF:k.S_ATT_REF + 3].tolist())  # type: ignore[return-value]

    @property
    def observer_states(self) -> tuple[float, ...]:
        """z1 of the six channels (x, y, z, roll, pitch, yaw), then their z2, then their z3: 18 floats."""
        return tuple(self._s[k.S_Z1:k.S_Z3 + 6].tolist())

    def observer(self, channel: int) -> tuple[float, float, float]:
        """(z1, z2, z3) of one channel (0..5: x, y, z, roll, pitch, yaw)."""
        s = self._s
        return float(s[k.S_Z1 + channel]), float(s[k.S_Z2 + channel]), float(s[k.S_Z3 + channel])

    @property
    def hover_thrust(self) -> tuple[float, float, float]:
        """The hover thrust estimator's (estimate, variance, thrust scale the loops use): normalised thrust,
        its square, thrust per unit acceleration (``fc.estimation.hover_thrust``; meaningful with MPC_USE_HTE)."""
        s = self._s
        return float(s[k.S_HT]), float(s[k.S_HT_VAR]), float(s[k.S_HT_SCALE])

    @property
    def disturbance_estimates(self) -> tuple[float, ...]:
        """The six z3 (x, y, z in m/s^2; roll, pitch, yaw in rad/s^2)."""
        return tuple(self._s[k.S_Z3:k.S_Z3 + 6].tolist())

    # ---- lifecycle ----------------------------------------------------------------------------------------
    def reset(self, meas: Measurement) -> None:
        """Observers start at the measured state with zero disturbance estimate; outputs and phases cleared."""
        s = self._s
        s[:] = 0.0
        k.reset_hover_thrust(s, self._p)
        s[k.S_PSI] = meas.att[2]
        self._start_observers((*meas.pos, *meas.att), (*meas.vel, *meas.rates))
        s[k.S_ATT_REF + 2] = meas.att[2]
        for div in (self.pos_div, self.att_div, self.obs_div):
            div.reset()
        self.started = True

    def reset_observers(self, meas: Measurement) -> None:
        """The observers back at the measured state with zero disturbance estimate (loop phases and outputs kept):
        called while the vehicle sits on the ground, where the support's reaction is no disturbance to learn."""
        self._s[k.S_HT_GROUND] = 1.0  # the hover thrust estimator fuses nothing there (PX4: not in air)
        psi_prev = float(self._s[k.S_PSI])
        psi = psi_prev + wrap_pi(meas.att[2] - psi_prev)
        self._start_observers((*meas.pos, meas.att[0], meas.att[1], psi), (*meas.vel, *meas.rates))

    def _start_observers(self, outputs: tuple[float, ...], rates: tuple[float, ...]) -> None:
        s = self._s
        s[k.S_Z1:k.S_Z1 + 6] = rates if self._filtered else outputs
        s[k.S_Z2:k.S_Z2 + 6] = rates
        s[k.S_Z3:k.S_Z3 + 6] = 0.0
        s[k.S_LPF:k.S_LPF + 6] = rates
        s[k.S_PF:k.S_PF + 6] = s[k.S_Z1:k.S_Z1 + 6]  # prefilters start at the output the observers start at

    def next_tick_us(self) -> int:
        """The earliest time at which some loop is due (0 before the first tick): callers may skip until then."""
        if not self.started:
            return 0
        a, b, c = self.pos_div.next_us, self.att_div.next_us, self.obs_div.next_us
        if a is None or b is None or c is None:
            return 0
        return min(a, b, c)

    def load(self, meas: Measurement, sp: Setpoint) -> None:
        """This tick's measurement and setpoint into the arrays the tick reads (the observers started first if
        they were not)."""
        if not self.started:
            self.reset(meas)
        self._meas[:] = (*meas.pos, *meas.vel, *meas.att, *meas.rates)
        self._sp[:] = (*sp.pos, *sp.vel, *sp.acc, sp.yaw_rad, sp.yaw_rate_radps)
