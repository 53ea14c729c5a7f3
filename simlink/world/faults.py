"""The world's failures (PX4's MAV_CMD_INJECT_FAILURE units and types, ``sitl_common.failures``; docs/faults.md):
what each does to what fc is told, written once for both ways a failure starts: commanded through fc (the plant
link's COMMAND_LONG, :meth:`Faults.command`) and scheduled by the scenario at case times (``world.faults``, one
window per unit).

:func:`in_force` says which failure of a unit is in force at a case time (a commanded one first, then the
scheduled window, ``start_s <= t < end_s``); the unit's sensor model applies it at each sample:

- the odometry fc flies on (:func:`odometry_fault`, compiled into ``simlink.world.kernel``'s sensor step, so the
  plant process and the in-process runner apply the same code), per sample: ``off`` the last horizontal position
  and velocity again, the height, attitude and rates fresh (:func:`lost_sample`), flagged lost (ODOMETRY quality
  -1); ``stuck`` the last measurement again, not flagged;
  ``wrong`` the position drifting away from the truth at :data:`VIO_DRIFT_ENU_MPS` since the onset; ``garbage``
  every value replaced by a pattern unrelated to the state (:data:`GARBAGE_SCALE` x sines of the time since the
  onset: deterministic, no draws); ``delayed`` the state :data:`VIO_DELAY_S` older than the sample's time;
  ``intermittent`` lost (as ``off``) in every other :data:`INTERMITTENT_SLOT_S` slot from the onset;
- GPS (:class:`GpsFaults`, in ``simlink.world.gps.GpsModel.sample``), per fix: ``off`` no HIL_GPS at all (the
  receiver is silent); ``stuck`` the last fix before the onset, repeated with new time stamps; ``wrong`` the fix
  displaced by :data:`GPS_WRONG_OFFSET_ENU_M`; ``garbage`` a 3D fix anywhere on Earth at any velocity (drawn);
  ``delayed`` the fix of :data:`GPS_DELAY_S` earlier; ``intermittent`` no fix in every other
  :data:`INTERMITTENT_SLOT_S` slot from the onset.

Randomness (GPS garbage only): the failures' own generator, the world seed's fourth child
(``SeedSequence(seed).spawn(4)[3]``: wind, sensors and the GPS noise keep the first three), six draws per GPS fix
whatever is in force, so the noise of everything else does not depend on the failures. Pure math: no sockets, no
clock.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from sitl_common import failures as fl
from sitl_common.failures import in_force

if TYPE_CHECKING:
    from simlink.world.config import FaultWindow
    from simlink.world.gps import GpsFix

GPS_WRONG_OFFSET_ENU_M = (0.0, 50.0, 0.0)  # a wrong fix: 50 m north of the truth
GPS_DELAY_S = 0.5  # a delayed fix: this much older than its time stamp
INTERMITTENT_SLOT_S = 0.5  # an intermittent sensor: lost for a slot, back for a slot, from the onset
VIO_DRIFT_ENU_MPS = (0.5, 0.0, 0.0)  # a wrong odometry: its position drifts east at 0.5 m/s
VIO_DELAY_S = 0.1  # a delayed odometry: the state this much older
GARBAGE_SCALE = 100.0  # garbage odometry: values of this size (m, rad, m/s, rad/s)

OK, OFF, STUCK, GARBAGE, WRONG, DELAYED, INTERMITTENT = (fl.TYPE_OK, fl.TYPE_OFF, fl.TYPE_STUCK, fl.TYPE_GARBAGE,
                                                         fl.TYPE_WRONG, fl.TYPE_DELAYED, fl.TYPE_INTERMITTENT)


def lost_slot(elapsed_s: float) -> bool:
    """An intermittent sensor's sample ``elapsed_s`` after the onset is lost (the first slot, the third, ...)."""
    return int(elapsed_s / INTERMITTENT_SLOT_S) % 2 == 0


def repeats_last(ftype: int, elapsed_s: float) -> bool:
    """The odometry failure ``ftype``, ``elapsed_s`` after its onset, delivers the last measurement again (off,
    stuck, an intermittent one's lost slot): the caller takes the sample elsewhere (its noise and bias walk go on)."""
    return ftype in (OFF, STUCK) or (ftype == INTERMITTENT and lost_slot(elapsed_s))


def lost_sample(meas, fresh) -> None:
    """A lost odometry sample: ``meas`` keeps its horizontal position and velocity (slots x, y, vx, vy: the vision
    source's part, gone), the rest from ``fresh`` (12): the height and vertical velocity (the barometer's) and the
    attitude and rates (the IMU's) an estimator such as PX4's EKF2 keeps when its vision source stops."""
    for i in range(12):
        if i != 0 and i != 1 and i != 6 and i != 7:
            meas[i] = fresh[i]


def odometry_fault(ftype: int, elapsed_s: float, meas, dropped: bool, fresh) -> bool:
    """The odometry failure ``ftype`` (OK: none), in force ``elapsed_s`` since its onset, applied to ``meas`` (12,
    in place): the sample just taken (``dropped``: not taken, the last one kept), or the last one where
    :func:`repeats_last`, the sample then taken into ``fresh`` (``delayed`` is the caller's, which samples an
    older state). A lost sample (off, an intermittent one's lost slot) keeps the last horizontal position and
    velocity and takes the fresh sample's height, attitude, vertical velocity and rates (:func:`lost_sample`).
    Returns whether the sample is flagged lost."""
    if repeats_last(ftype, elapsed_s):
        if ftype == STUCK:
            return False
        if not dropped:
            lost_sample(meas, fresh)
        return True
    if not dropped:
        if ftype == WRONG:
            for i in range(3):
                meas[i] += VIO_DRIFT_ENU_MPS[i] * elapsed_s
        elif ftype == GARBAGE:
            for i in range(12):
                meas[i] = GARBAGE_SCALE * math.sin((1.7 + 0.9 * i) * elapsed_s + i)
    return dropped


def fault_seed(world_seed: int) -> np.random.SeedSequence:
    """The failures' generator: the world seed's fourth child (wind, sensors and GPS have the first three)."""
    return np.random.SeedSequence(world_seed).spawn(4)[3]


class Active(NamedTuple):
    """The failure of a unit in force: its FAILURE_TYPE (``TYPE_OK``: none) and its onset (case time, s)."""

    type: int
    onset_s: float


_NONE = Active(OK, 0.0)


class Faults:
    """The failures of one world's units: the scheduled windows and the commanded ones. ``listeners`` are called
    with ``(unit, Active or None)`` at each change of a commanded failure (the World copies the odometry's into
    its kernel state)."""

    def __init__(self, windows: Sequence[FaultWindow] = ()) -> None:
        #: unit -> (type, start_s, end_s): the scenario's window of a plant unit (at most one per unit, WorldConfig
        #: checks; fc's units' windows are fc's)
        self.windows = {fl.unit_by_name(w.unit): (fl.type_by_name(w.type), float(w.start_s), float(w.end_s))
                        for w in fl.windows_at(windows, fl.PLANT)}
        self.commanded: dict[int, Active] = {}
        self.listeners: list[Callable[[int, Active | None], None]] = []
        #: the motor unit's effect (the World's rotors: ``(instance, type, loss) -> refusal or ""``); None: no rotors
        self.motors: Callable[[int, int, float], str] | None = None

    def command(self, failure: fl.Failure, case_t_s: float, *, loss: float = 0.0) -> tuple[int, str]:
        """A commanded failure (or its clearing, type OK) at case time ``case_t_s``: ``(MAV_RESULT, reason)``;
        only the plant's units and the types ``sitl_common.failures.UNITS`` lists are accepted. ``loss``: a wrong
        motor's loss of thrust (0..1)."""
        result, reason, checked = fl.check(failure.unit, failure.type, failure.instance)
        if checked is None:
            return result, reason
        if fl.UNITS[failure.unit].where != fl.PLANT:
            return fl.UNSUPPORTED, f"Failure injection: {failure.describe()} is not the plant's"
        if failure.unit == fl.UNIT_MOTOR:
            if self.motors is None:
                return fl.UNSUPPORTED, "Failure injection: no rotors in this world"
            if not 0.0 <= loss <= 1.0:  # also NaN
                return fl.DENIED, f"Failure injection: motor loss {loss!r} not in 0..1"
            refusal = self.motors(failure.instance, failure.type, loss)
            return (fl.UNSUPPORTED, refusal) if refusal else (fl.ACCEPTED, "")
        if failure.type == OK:
            if self.commanded.pop(failure.unit, None) is not None:
                for listener in self.listeners:
                    listener(failure.unit, None)
        elif self.commanded.get(failure.unit, _NONE).type != failure.type:  # a resent copy keeps its onset
            got = self.commanded[failure.unit] = Active(failure.type, case_t_s)
            for listener in self.listeners:
                listener(failure.unit, got)
        return fl.ACCEPTED, ""

    def answer(self, fields: tuple[float, ...], case_t_s: float) -> tuple[int, int, str]:
        """A plant-link COMMAND_LONG's (command, param1..param5) at case time ``case_t_s`` (docs/sitl.md "Failure
        injection on the plant link"): ``(MAV_RESULT, the request id to echo, what happened)``; INJECT_FAILURE goes
        to :meth:`command`, any other command is UNSUPPORTED."""
        command, p1, p2, p3, p4, p5 = fields
        request_id = int(p4) if p4 == p4 and abs(p4) < 2**31 else 0
        if command != fl.MAV_CMD_INJECT_FAILURE:
            return fl.UNSUPPORTED, request_id, f"command {command:g} unsupported"
        result, reason, failure = fl.check(p1, p2, p3)
        if failure is not None:
            result, reason = self.command(failure, case_t_s, loss=p5)
        what = failure.describe() if failure is not None else f"({p1:g}, {p2:g}, {p3:g})"
        return result, request_id, f"failure {what}: {reason or 'accepted'}"

    def window(self, unit: int) -> tuple[int, float, float]:
        """The scheduled window of ``unit``: (type, start_s, end_s); (OK, 0, 0) without one."""
        return self.windows.get(unit, (OK, 0.0, 0.0))

    def active(self, unit: int, case_t_s: float) -> Active:
        """The failure of ``unit`` in force at ``case_t_s`` (:func:`in_force`)."""
        cmd = self.commanded.get(unit, _NONE)
        win = self.window(unit)
        return Active(*in_force(cmd.type, cmd.onset_s, win[0], win[1], win[2], case_t_s))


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
        z = self._rng.random(6)
        self._history.append((case_t_s, fix))
        ftype, onset_s = self.faults.active(fl.UNIT_GPS, case_t_s)
        if ftype == OK:
            self._good = fix
            return fix
        if ftype == OFF or (ftype == INTERMITTENT and lost_slot(case_t_s - onset_s)):
            return None
        if ftype == INTERMITTENT:
            return fix
        if ftype == STUCK:
            return fix if self._good is None else self._good
        if ftype == DELAYED:
            for t_s, old in self._history:  # oldest first: the first at most GPS_DELAY_S old
                if t_s >= case_t_s - GPS_DELAY_S - 1e-9:
                    return old
            return fix
        if ftype == WRONG:
            de, dn, du = GPS_WRONG_OFFSET_ENU_M
            pos = (fix.pos_enu_m[0] + de, fix.pos_enu_m[1] + dn, fix.pos_enu_m[2] + du)
            lat, lon, alt = place(*pos)
            return fix._replace(lat_deg=float(lat), lon_deg=float(lon), alt_m=float(alt), pos_enu_m=pos)
        # garbage: a valid-looking 3D fix anywhere (no point of the local frame: its ENU position is NaN), at any
        # velocity
        vel = (float(200.0 * z[3] - 100.0), float(200.0 * z[4] - 100.0), float(40.0 * z[5] - 20.0))
        return fix._replace(fix_type=3, lat_deg=float(180.0 * z[0] - 90.0), lon_deg=float(360.0 * z[1] - 180.0),
                            alt_m=float(10000.0 * z[2] - 1000.0), pos_enu_m=(math.nan,) * 3, vel_enu_mps=vel,
                            satellites=max(fix.satellites, 6))
