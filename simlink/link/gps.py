"""The plant process's GPS output: the world's receiver (``simlink.world.gps``) sampled on the lockstep clock,
each fix encoded as HIL_GPS (``sitl_common.plantlink.encode_gps``) and logged with the truth it measured.

``LinkServer`` asks :meth:`GpsLink.frame` only when a fix is due (one integer compare per exchange, against
:attr:`GpsLink.next_us`); the frame rides in that exchange's datagram, after HIL_SENSOR + ODOMETRY.
"""

from __future__ import annotations

from typing import Any

from mavlean import Encoder
from simlink.config import Scenario
from simlink.world.faults import Faults
from simlink.world.gps import GpsModel
from sitl_common import plantlink
from sitl_common.config import ConfigError
from sitl_common.mcaplog import RecordFormat

#: ``/sim/gps``: every fix with the truth it measured (ENU, m and m/s; lat/lon deg, alt m AMSL, eph/epv cm).
GPS_FORMAT = RecordFormat(
    "SimGps",
    [
        ("t_us", "int"),  # simulated time of the fix (HIL_GPS time_usec)
        ("case_t_us", "int"),
        ("fix_type", "int"),
        ("satellites", "int"),
        ("eph_cm", "int"),
        ("epv_cm", "int"),
        ("true_pos", 3),  # ENU m: the truth
        ("true_vel", 3),  # ENU m/s
        ("pos", 3),  # ENU m: the measurement (what lat, lon, alt encode)
        ("vel", 3),  # ENU m/s
        ("lat_deg", "float"),
        ("lon_deg", "float"),
        ("alt_m", "float"),
    ],
    exact=True,
)


class GpsLink:
    """One receiver behind one plant link."""

    def __init__(self, model: GpsModel, encoder: Encoder, log: Any = None) -> None:
        self.model = model
        self.encoder = encoder
        self.log = log
        self._ch = log.record_channel("/sim/gps", GPS_FORMAT) if log is not None else None

    @classmethod
    def for_scenario(cls, scenario: Scenario, *, encoder: Encoder, exchange_hz: int, log: Any = None,
                     faults: Faults | None = None) -> GpsLink | None:
        """The scenario world's receiver, or None when it has none (``world.gps.enabled`` false); ``faults``: the
        world's failures (``simlink.world.faults``), of which the receiver applies the GPS unit's."""
        world = scenario.world
        if not world.gps.enabled:
            return None
        model = GpsModel(world.gps, sensors=world.sensors, home=scenario.home, seed=world.seed,
                         exchange_hz=exchange_hz, faults=faults)
        return cls(model, encoder, log)

    @staticmethod
    def check(scenario: Scenario, *, exchange_hz: int) -> None:
        """A receiver whose rate does not divide the exchange rate: a ``ConfigError`` naming both."""
        gps = scenario.world.gps
        if gps.enabled and exchange_hz % gps.rate_hz:
            raise ConfigError(f"world.gps.rate_hz = {gps.rate_hz}: must divide the exchange rate "
                              f"(link.exchange_hz = {exchange_hz})")

    @property
    def next_us(self) -> int:
        """Simulated time (us) the next fix is due."""
        return self.model.next_us

    def frame(self, t_us: int, case_t_us: int, state: tuple[float, ...]) -> bytes:
        """The fix of the true ``state`` (paper frame) at ``t_us``: HIL_GPS bytes, logged with its truth; empty
        when the receiver reports nothing (an injected failure)."""
        pos, vel = (state[0], state[1], state[2]), (state[6], state[7], state[8])
        fix = self.model.sample(case_t_us * 1e-6, pos, vel)
        if fix is None:
            return b""
        ve, vn, vu = fix.vel_enu_mps
        if self._ch is not None:
            self.log.write_record(self._ch, t_us * 1000, (
                t_us, case_t_us, fix.fix_type, fix.satellites, fix.eph_cm, fix.epv_cm, *pos, *vel, *fix.pos_enu_m,
                *fix.vel_enu_mps, fix.lat_deg, fix.lon_deg, fix.alt_m))
        return plantlink.encode_gps(self.encoder, time_usec=t_us, fix_type=fix.fix_type, lat_deg=fix.lat_deg,
                                    lon_deg=fix.lon_deg, alt_m=fix.alt_m, vel_ned_mps=(vn, ve, -vu),
                                    eph_cm=fix.eph_cm, epv_cm=fix.epv_cm, cog_cdeg=fix.cog_cdeg,
                                    satellites=fix.satellites)

    def append(self, datagram: bytes | memoryview, t_us: int, *, world: Any, record: Any) -> bytes:
        """The state datagram of ``t_us`` with the fix of ``world``'s true state appended (``frame``), numbered
        after the datagram's frames from the link record's ``seq``, which it advances; the record's ``gps_due_us``
        becomes the next fix's time."""
        self.encoder.seq = int(record["seq"])
        out = bytes(datagram) + self.frame(t_us, world.t_us, world.state)
        record["seq"] = self.encoder.seq
        record["gps_due_us"] = self.next_us
        return out
