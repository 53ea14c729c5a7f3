"""The GNSS receiver: what a GPS module would report of the true state, as PX4 SITL's Gazebo GPS plugin does.

Every ``1 / rate_hz`` s of simulated time (10 Hz by default, as Gazebo's plugin) one fix:

- position: the true position plus white Gaussian noise, ``sigma_h`` on east and north each and ``sigma_v`` up
  (``gps.horizontal_sigma_m`` / ``vertical_sigma_m``; unset: the world's position sensor, ``sqrt((s_e^2 + s_n^2)
  / 2)`` and ``s_u``), placed on the WGS-84 ellipsoid from the home (the local frame's geodetic origin) with
  pymap3d's conversion (``sitl_common.geodesy``, as fc's telemetry); velocity likewise with ``sigma_vel``
  (``velocity_sigma_mps``; unset: the velocity sensor's RMS of its three sigmas); course over ground from the
  noisy velocity.
- accuracy: ``eph = 100 sigma_h``, ``epv = 100 sigma_v`` (cm, at least 1): the 1-sigma errors in cm, the
  convention of PX4's SITL (its Gazebo bridge sends the plugin's standard deviations times 100 as HIL_GPS
  eph/epv). MAVLink names the fields HDOP/VDOP x 100: the relation is HDOP = sigma_h / UERE for a user
  equivalent range error of 1 m.
- ``satellites`` in view and ``fix_type`` (3 = 3D) while there is a fix; in an outage window (case time), or
  of a non-finite (diverged) truth, fix type 1 (NO_FIX), no satellites, eph/epv unknown (UINT16_MAX), the last
  fix's position and zero velocity.

The noise comes from its own generator, the world seed's third child (``SeedSequence(seed).spawn(3)[2]``; the wind
and the sensors keep the first two), six draws per fix whether or not there is one: the fixes depend only on the
seed and on how many were taken. Pure math: no sockets, no clock; time and truth come in as arguments.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from simlink.world.config import GpsConfig, SensorsConfig
from simlink.world.faults import Faults, GpsFaults
from sitl_common.geodesy import EnuOrigin

GPS_FIX_TYPE_NO_FIX = 1
UNKNOWN_U16 = 0xFFFF
Vec3 = tuple[float, float, float]


class GpsFix(NamedTuple):
    """One receiver report. ``pos_enu_m`` / ``vel_enu_mps``: the measurement in the local frame (what lat, lon,
    alt encode); ``eph_cm`` / ``epv_cm``: accuracy (UINT16_MAX unknown); ``cog_cdeg``: course over ground
    (centidegrees from north, UINT16_MAX below 0.2 m/s)."""

    fix_type: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    pos_enu_m: Vec3
    vel_enu_mps: Vec3
    eph_cm: int
    epv_cm: int
    cog_cdeg: int
    satellites: int


def gps_sigmas(gps: GpsConfig, sensors: SensorsConfig) -> tuple[float, float, float]:
    """(sigma_h per horizontal axis m, sigma_v m, sigma_vel m/s): the ``gps`` section's, else the sensors'."""
    ps, vs = sensors.position.noise_sigma, sensors.velocity.noise_sigma
    h = gps.horizontal_sigma_m if gps.horizontal_sigma_m is not None else math.sqrt(0.5 * (ps[0] ** 2 + ps[1] ** 2))
    v = gps.vertical_sigma_m if gps.vertical_sigma_m is not None else ps[2]
    vel = gps.velocity_sigma_mps if gps.velocity_sigma_mps is not None else math.sqrt(sum(x * x for x in vs) / 3.0)
    return float(h), float(v), float(vel)


def gps_seed(world_seed: int) -> np.random.SeedSequence:
    """The GPS generator's seed: the world seed's third child (wind and sensors have the first two)."""
    return np.random.SeedSequence(world_seed).spawn(3)[2]


def accuracy_cm(sigma_m: float) -> int:
    """eph / epv (cm) for a 1-sigma error of ``sigma_m``: 100 sigma, at least 1, at most UINT16_MAX - 1."""
    return max(1, min(UNKNOWN_U16 - 1, round(100.0 * sigma_m)))


class GpsModel:
    """The receiver of one world. ``due(t_us)`` says whether a fix is due at simulated time ``t_us`` (the caller's
    divider); ``sample(case_t_s, pos, vel)`` takes it."""

    def __init__(self, gps: GpsConfig, *, sensors: SensorsConfig, home: Vec3, seed: int, exchange_hz: int,
                 faults: Faults | None = None) -> None:
        if exchange_hz % gps.rate_hz:
            raise ValueError(f"gps.rate_hz = {gps.rate_hz} must divide the exchange rate {exchange_hz} Hz")
        self.config = gps
        self.home = (float(home[0]), float(home[1]), float(home[2]))
        # fc's telemetry and the log writers' conversion (pymap3d's, in scalar math); made only with a receiver
        self._origin = EnuOrigin(*self.home)
        self.period_us = 1_000_000 // gps.rate_hz
        self.sigma_h, self.sigma_v, self.sigma_vel = gps_sigmas(gps, sensors)
        self.eph_cm = accuracy_cm(self.sigma_h)
        self.epv_cm = accuracy_cm(self.sigma_v)
        self._seed = seed
        self._outages = tuple((o.start_s, o.end_s) for o in gps.outages)
        # the GPS unit's injected failures (simlink.world.faults), applied to each fix
        self.faults = GpsFaults(faults if faults is not None else Faults(), seed=seed, rate_hz=gps.rate_hz)
        self.reset()

    def reset(self) -> None:
        """Re-seed; no fix taken yet (the first is due at t = 0)."""
        self._rng = np.random.default_rng(gps_seed(self._seed))
        self.next_us = 0
        self.fixes = 0
        self.last: GpsFix | None = None
        self.faults.reset()

    def in_outage(self, case_t_s: float) -> bool:
        """``case_t_s`` (s) lies in a configured outage window."""
        return any(a <= case_t_s < b for a, b in self._outages)

    def sample(self, case_t_s: float, pos_enu: Vec3, vel_enu: Vec3) -> GpsFix | None:
        """The fix of the true ``pos_enu`` (m) / ``vel_enu`` (m/s) at case time ``case_t_s`` as the receiver reports
        it with the GPS failure in force (None: it reports nothing, ``simlink.world.faults``); the next is due one
        period later."""
        self.next_us += self.period_us
        self.fixes += 1
        z = self._rng.standard_normal(6)
        if self.in_outage(case_t_s) or not all(math.isfinite(x) for x in (*pos_enu, *vel_enu)):
            # an outage, or a diverged plant's non-finite truth (no receiver measures that): no fix
            last = self.last
            if last is None:
                lat, lon, alt = self.home
                pos = (0.0, 0.0, 0.0)
            else:
                lat, lon, alt, pos = last.lat_deg, last.lon_deg, last.alt_m, last.pos_enu_m
            fix = GpsFix(GPS_FIX_TYPE_NO_FIX, lat, lon, alt, pos, (0.0, 0.0, 0.0), UNKNOWN_U16, UNKNOWN_U16,
                         UNKNOWN_U16, 0)
        else:
            sh, sv, sw = self.sigma_h, self.sigma_v, self.sigma_vel
            pos = (pos_enu[0] + sh * z[0], pos_enu[1] + sh * z[1], pos_enu[2] + sv * z[2])
            vel = (vel_enu[0] + sw * z[3], vel_enu[1] + sw * z[4], vel_enu[2] + sw * z[5])
            lat, lon, alt = self._origin.to_geodetic(pos[0], pos[1], pos[2])
            ground = math.hypot(vel[0], vel[1])
            cog = round(math.degrees(math.atan2(vel[0], vel[1])) % 360.0 * 100.0) % 36000 if ground > 0.2 \
                else UNKNOWN_U16
            cfg = self.config
            fix = GpsFix(cfg.fix_type, float(lat), float(lon), float(alt), (float(pos[0]), float(pos[1]),
                         float(pos[2])), (float(vel[0]), float(vel[1]), float(vel[2])), self.eph_cm, self.epv_cm,
                         cog, cfg.satellites)
        self.last = fix
        return self.faults.apply(case_t_s, fix, self._origin.to_geodetic)
