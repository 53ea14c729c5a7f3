"""The navigator proper: which task flies the mode in force, and the two tasks that are not AUTO legs.

:class:`HoldTask` (AUTO.LOITER without a target, POSCTL, ALTCTL, ... : hold where the mode was entered, or at a
given point after a takeoff) and :class:`OffboardTask` (OFFBOARD: the :class:`fc.setpoint.SetpointStore` lookup,
or its SET_ATTITUDE_TARGET), beside the AUTO tasks of ``fc.navigator.tasks``.

:class:`Navigator` makes the task of each mode (:meth:`Navigator.mode_changed`), enters the hold-type tasks at the
first state after the change (where the vehicle is then; the AUTO tasks enter at their first reference, as they
always did) and gives the reference at each cascade tick. No I/O, no clock.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import NamedTuple

import numpy as np

from fc.commander import LAND, LOITER, MISSION, ORBIT, RTL, TAKEOFF
from fc.control.cascade import Measurement, Setpoint
from fc.mission import MissionItem
from fc.navigator.tasks import GotoTask, LandTask, MissionTask, OrbitTarget, OrbitTask, RtlTask, TakeoffTask, Task
from fc.setpoint import Fence, SetpointStore
from fc.state import TASK_GENERAL, TASK_HOLD, TASK_OFFBOARD

Vec3 = tuple[float, float, float]


class MissionStart(NamedTuple):
    """What AUTO.MISSION's task flies: the stored ``items`` from ``start_seq``; ``to_local(item, pos) -> ENU``
    places an item in the local frame (``pos``: where the vehicle is, for an item without a position)."""

    items: list[MissionItem]
    start_seq: int
    to_local: Callable[[MissionItem, Vec3], Vec3]


class GotoTarget(NamedTuple):
    """AUTO.LOITER at a target (DO_REPOSITION, a GCS's goto): ENU m, yaw (None: keep), speed (None: cruise)."""

    target: Vec3
    yaw_rad: float | None
    speed_mps: float | None


class HoldTask(Task):
    """Hold ``at`` if given, else where the task is entered (position and yaw)."""

    enters_on_state = True

    def __init__(self, params: Mapping[str, float], at: Setpoint | None = None) -> None:
        super().__init__(params)
        self._at = at
        self.sp = at

    def enter(self, t_us: int, pos: Vec3, yaw: float) -> None:
        if self._at is None:
            self.sp = Setpoint(pos, yaw_rad=yaw)

    def reference(self, t_us: int, pos: Vec3, yaw: float) -> Setpoint:
        if self.sp is None:
            self.enter(t_us, pos, yaw)
        assert self.sp is not None
        return self.sp


class OffboardTask(Task):
    """OFFBOARD: the latest SET_ATTITUDE_TARGET if it came last (``attitude_override`` for the cascade), else the
    offboard setpoint stream at the tick (``SetpointStore.setpoint_at``), else hold where the mode was entered."""

    enters_on_state = True

    def __init__(self, params: Mapping[str, float], setpoints: SetpointStore) -> None:
        super().__init__(params)
        self.setpoints = setpoints
        self.hold: Setpoint | None = None
        self.attitude_override: tuple[float, float, float] | None = None

    def enter(self, t_us: int, pos: Vec3, yaw: float) -> None:
        self.hold = Setpoint(pos, yaw_rad=yaw)

    def reference(self, t_us: int, pos: Vec3, yaw: float) -> Setpoint:
        """Without the stream's context (tests, a caller that has only a position): hold."""
        if self.hold is None:
            self.enter(t_us, pos, yaw)
        assert self.hold is not None
        return self.hold

    def reference_at(self, t_us: int, t_arm_us: int, meas: Measurement, *, horizon_us: int,
                     fence: Fence | None) -> Setpoint:
        store = self.setpoints
        a = store.attitude
        if store.attitude_active and a is not None:
            self.attitude_override = (a.thrust_mps2, a.att[0], a.att[1])
            return Setpoint(meas.pos, meas.vel, yaw_rad=a.att[2])
        self.attitude_override = None
        hold = self.hold
        if hold is None:
            self.enter(t_us, meas.pos, meas.att[2])
            hold = self.hold
            assert hold is not None
        sp = store.setpoint_at(t_us, t_arm_us, hold.yaw_rad, meas_pos=meas.pos, meas_vel=meas.vel,
                               meas_yaw=meas.att[2], horizon_us=horizon_us, fence=fence)
        return sp or hold


class Navigator:
    """The task of the mode in force (``task``; an :class:`OffboardTask` in OFFBOARD, a :class:`HoldTask` in
    the modes without a reference of their own)."""

    def __init__(self, params: Mapping[str, float], setpoints: SetpointStore, *,
                 record: np.ndarray | None = None) -> None:
        """``record``: the exchange record (``fc.state``) whose ``task`` tells fc.exchange what the task is
        (``setpoints.record`` if None)."""
        self.p = params
        self.setpoints = setpoints
        self.record = record if record is not None else setpoints.record
        self._task_kind = self.record["task"]
        self._hold_yaw = self.record["hold_yaw"]
        self._task: Task = HoldTask(params)
        #: The task waits for the first state after a change (a hold-type task is entered there).
        self.fresh = True
        self.attitude_override: tuple[float, float, float] | None = None

    @property
    def task(self) -> Task:
        return self._task

    @task.setter
    def task(self, task: Task) -> None:
        """A new task: the compiled exchange leaves its reference to Python until the next tick says otherwise."""
        self._task = task
        self._task_kind[0] = TASK_GENERAL

    def reset(self) -> None:
        """A new time base or a new arming: hold-type tasks are entered afresh at the next state."""
        task = self.task
        if isinstance(task, HoldTask):
            task.sp = task._at
        elif isinstance(task, OffboardTask):
            task.hold = None
        self._task_kind[0] = TASK_GENERAL
        self.fresh = True

    def mode_changed(self, mode: tuple[int, int], *, armed: bool, offboard: bool, goto: GotoTarget | None,
                     home: Vec3, takeoff_target: Callable[[float], float],
                     mission: MissionStart | None = None, orbit: OrbitTarget | None = None,
                     rtl_to: Vec3 | None = None) -> None:
        """The task of the new mode: ``goto`` for AUTO.LOITER entered to fly to a target, ``orbit`` for the orbit
        mode (MAV_CMD_DO_ORBIT's), ``mission`` for AUTO.MISSION (the mission server's items and where to start;
        None: no mission, hold), ``rtl_to`` AUTO.RTL's destination (None: home)."""
        p = self.p
        task: Task
        if not armed:
            task = HoldTask(p)
        elif offboard:
            task = OffboardTask(p, self.setpoints)
        elif mode == RTL:
            task = RtlTask(p, home if rtl_to is None else rtl_to, ground_z=home[2])
        elif mode == ORBIT and orbit is not None:
            task = OrbitTask(p, orbit)
        elif mode == LOITER and goto is not None:
            task = GotoTask(p, goto.target, goto.yaw_rad, goto.speed_mps)
        elif mode == TAKEOFF:
            task = TakeoffTask(p, takeoff_target)
        elif mode == LAND:
            task = LandTask(p, home)
        elif mode == MISSION and mission is not None:
            task = MissionTask(p, mission.items, mission.start_seq, mission.to_local, home)
        else:
            task = HoldTask(p)
        self.task = task
        self.fresh = True

    def start_mission(self, mission: MissionStart, *, home: Vec3) -> None:
        """AUTO.MISSION afresh from ``mission.start_seq`` (a new upload, DO_SET_MISSION_CURRENT in flight)."""
        self.task = MissionTask(self.p, mission.items, mission.start_seq, mission.to_local, home)

    def goto(self, target: GotoTarget) -> None:
        """Already in AUTO.LOITER: fly to a new target."""
        self.task = GotoTask(self.p, target.target, target.yaw_rad, target.speed_mps)

    def orbit(self, target: OrbitTarget) -> None:
        """Already orbiting: a new DO_ORBIT's task, from where the vehicle is."""
        self.task = OrbitTask(self.p, target)

    def hold_here(self) -> None:
        """Hold where the vehicle is at the next state (a geofence breach in AUTO.LOITER: a goto's target dropped)."""
        self.task = HoldTask(self.p)
        self.fresh = True

    def hold_at(self, sp: Setpoint) -> None:
        """Hold ``sp`` (AUTO.LOITER after a takeoff: at its altitude)."""
        self.task = HoldTask(self.p, sp)
        self.fresh = True

    def enter_state(self, t_us: int, pos: Vec3, yaw: float) -> None:
        """The first state after a change: hold-type tasks are entered here."""
        self.fresh = False
        task = self.task
        if getattr(task, "enters_on_state", False):
            task.enter(t_us, pos, yaw)  # type: ignore[attr-defined]

    def reference(self, t_us: int, t_arm_us: int, meas: Measurement, *, offboard: bool, horizon_us: int,
                  fence: Fence | None) -> Setpoint:
        """The setpoint at this cascade tick; ``attitude_override`` is the offboard attitude target, or None.

        ``offboard``: the commander is in OFFBOARD. It left it without the task having changed yet only for a
        failsafe decided before the tick and applied after its reply (plant link back): hold then."""
        task = self._task
        kind = self._task_kind
        if type(task) is OffboardTask:
            if offboard:
                sp = task.reference_at(t_us, t_arm_us, meas, horizon_us=horizon_us, fence=fence)
                override = self.attitude_override = task.attitude_override
                if override is None and task.hold is not None:  # the stream (or the hold): fc.exchange can fly it
                    kind[0] = TASK_OFFBOARD
                    self._hold_yaw[0] = task.hold.yaw_rad
                else:
                    kind[0] = TASK_GENERAL
                return sp
            self.attitude_override = None
            kind[0] = TASK_GENERAL
            return task.reference(t_us, meas.pos, meas.att[2])
        self.attitude_override = None
        sp = task.reference(t_us, meas.pos, meas.att[2])  # type: ignore[attr-defined]
        kind[0] = TASK_HOLD if type(task) is HoldTask and not offboard else TASK_GENERAL
        return sp

    @property
    def descending(self) -> bool:
        return self.task.descending
