"""The world's failures (PX4's MAV_CMD_INJECT_FAILURE units and types, ``sitl_common.failures``; docs/faults.md):
what each does to what fc is told, written once for both ways a failure starts: commanded through fc (the plant
link's COMMAND_LONG, :meth:`Faults.command`) and scheduled by the scenario at case times (``world.faults``).

:class:`Faults` says which failure of a unit is in force at a case time (a commanded one first, then a scheduled
window, ``start_s <= t < end_s``); the unit's sensor model asks it at each sample and applies it there:

- GPS (:class:`GpsFaults`, in ``simlink.world.gps.GpsModel.sample``), per fix: ``off`` no HIL_GPS at all (the
  receiver is silent); ``stuck`` the last fix before the onset, repeated with new time stamps; ``wrong`` the fix
  displaced by :data:`GPS_WRONG_OFFSET_ENU_M`; ``garbage`` a 3D fix anywhere on Earth at any velocity (drawn);
  ``delayed`` the fix of :data:`GPS_DELAY_S` earlier; ``intermittent`` each fix lost with probability
  :data:`INTERMITTENT_LOSS`.

Randomness: the failures' own generator, the world seed's fourth child (``SeedSequence(seed).spawn(4)[3]``: wind,
sensors and the GPS noise keep the first three), seven draws per GPS fix whatever is in force, so the noise of
everything else does not depend on the failures. Pure math: no sockets, no clock.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from sitl_common import failures as fl

if TYPE_CHECKING:
    from simlink.world.config import FaultWindow
    from simlink.world.gps import GpsFix

GPS_WRONG_OFFSET_ENU_M = (0.0, 50.0, 0.0)  # a wrong fix: 50 m north of the truth
GPS_DELAY_S = 0.5  # a delayed fix: this much older than its time stamp
INTERMITTENT_LOSS = 0.5  # an intermittent sensor: the probability a sample is lost


def fault_seed(world_seed: int) -> np.random.SeedSequence:
    """The failures' generator: the world seed's fourth child (wind, sensors and GPS have the first three)."""
    return np.random.SeedSequence(world_seed).spawn(4)[3]


class Active(NamedTuple):
    """The failure of a unit in force: its FAILURE_TYPE (``TYPE_OK``: none) and its onset (case time, s)."""

    type: int
    onset_s: float


_NONE = Active(fl.TYPE_OK, 0.0)


class Faults:
    """The failures of one world's units: the scheduled windows and the commanded ones."""

    def __init__(self, windows: Sequence[FaultWindow] = ()) -> None:
        self.windows = tuple((fl.unit_by_name(w.unit), fl.type_by_name(w.type), float(w.start_s), float(w.end_s))
                             for w in windows)
        self.commanded: dict[int, Active] = {}

    def command(self, failure: fl.Failure, case_t_s: float) -> tuple[int, str]:
        """A commanded failure (or its clearing, type OK) at case time ``case_t_s``: ``(MAV_RESULT, reason)``;
        only the plant's units and the types ``sitl_common.failures.UNITS`` lists are accepted."""
        result, reason, checked = fl.check(failure.unit, failure.type, failure.instance)
        if checked is None:
            return result, reason
        if fl.UNITS[failure.unit].where != fl.PLANT:
            return fl.UNSUPPORTED, f"Failure injection: {failure.describe()} is not the plant's"
        if failure.type == fl.TYPE_OK:
            self.commanded.pop(failure.unit, None)
        elif self.commanded.get(failure.unit, _NONE).type != failure.type:  # a resent copy keeps its onset
            self.commanded[failure.unit] = Active(failure.type, case_t_s)
        return fl.ACCEPTED, ""

    def active(self, unit: int, case_t_s: float) -> Active:
        """The failure of ``unit`` in force at ``case_t_s``: the commanded one, else a scheduled window's."""
        got = self.commanded.get(unit)
        if got is not None:
            return got
        for u, ftype, start, end in self.windows:
            if u == unit and start <= case_t_s < end:
                return Active(ftype, start)
        return _NONE


class GpsFaults:
    """The GPS unit's failures applied to the receiver's fixes (``GpsModel.sample`` calls :meth:`apply`)."""

    def __init__(self, faults: Faults, *, seed: int, rate_hz: int) -> None:
        self.faults = faults
        self._seed = seed
        self._history: deque[tuple[float, GpsFix]] = deque(maxlen=round(GPS_DELAY_S * rate_hz) + 2)
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng(fault_seed(self._seed))
        self._history.clear()
        self._good: GpsFix | None = None  # the last fix delivered with no failure in force

    def apply(self, case_t_s: float, fix: GpsFix, place: Callable[[float, float, float], tuple[float, ...]]
              ) -> GpsFix | None:
        """What the receiver reports of ``fix`` (its true measurement at ``case_t_s``) with the GPS failure in
        force; None: nothing (no HIL_GPS). ``place(e, n, u)``: the local point's (lat, lon, alt)."""
        z = self._rng.random(7)
        self._history.append((case_t_s, fix))
        ftype = self.faults.active(fl.UNIT_GPS, case_t_s).type
        if ftype == fl.TYPE_OK:
            self._good = fix
            return fix
        if ftype == fl.TYPE_OFF or (ftype == fl.TYPE_INTERMITTENT and z[0] < INTERMITTENT_LOSS):
            return None
        if ftype == fl.TYPE_INTERMITTENT:
            return fix
        if ftype == fl.TYPE_STUCK:
            return fix if self._good is None else self._good
        if ftype == fl.TYPE_DELAYED:
            for t_s, old in self._history:  # oldest first: the first at most GPS_DELAY_S old
                if t_s >= case_t_s - GPS_DELAY_S - 1e-9:
                    return old
            return fix
        if ftype == fl.TYPE_WRONG:
            de, dn, du = GPS_WRONG_OFFSET_ENU_M
            pos = (fix.pos_enu_m[0] + de, fix.pos_enu_m[1] + dn, fix.pos_enu_m[2] + du)
            lat, lon, alt = place(*pos)
            return fix._replace(lat_deg=float(lat), lon_deg=float(lon), alt_m=float(alt), pos_enu_m=pos)
        # garbage: a valid-looking 3D fix anywhere, at any velocity
        vel = (float(200.0 * z[4] - 100.0), float(200.0 * z[5] - 100.0), float(40.0 * z[6] - 20.0))
        return fix._replace(fix_type=3, lat_deg=float(180.0 * z[1] - 90.0), lon_deg=float(360.0 * z[2] - 180.0),
                            alt_m=float(10000.0 * z[3] - 1000.0), vel_enu_mps=vel, satellites=max(fix.satellites, 6))
