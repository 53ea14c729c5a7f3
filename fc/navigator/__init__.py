"""The navigator: the references of the autonomous modes, one task per mode, as PX4's navigator keeps them.

No I/O and no clock: a task is entered with the simulated time and the measured state, asked for its reference
at each cascade tick (``reference(t_us, pos, yaw) -> Setpoint``) and reports progress as events
(:class:`Event`: item reached, current item changed, mission complete, landing) that the process turns into
MISSION_ITEM_REACHED / MISSION_CURRENT and mode changes. Positions are ENU metres in fc's local frame, whose origin
is the geodetic home (``fc.geo``).

:class:`~fc.navigator.modes.Navigator` (``fc.navigator.modes``) keeps the task of the mode in force: it makes one at
each mode change and enters the hold-type ones at the first state after it. Besides the AUTO tasks below,
:class:`~fc.navigator.modes.HoldTask` (AUTO.LOITER without a target, POSCTL: hold where entered, or at the
takeoff's altitude) and :class:`~fc.navigator.modes.OffboardTask` (OFFBOARD: the ``fc.setpoint.SetpointStore``
lookup, or its SET_ATTITUDE_TARGET).

Tasks (``fc.navigator.tasks``): :class:`~fc.navigator.tasks.TakeoffTask` (AUTO.TAKEOFF),
:class:`~fc.navigator.tasks.LandTask` (AUTO.LAND), :class:`~fc.navigator.tasks.GotoTask` (AUTO.LOITER at a
DO_REPOSITION target), :class:`~fc.navigator.tasks.MissionTask` (AUTO.MISSION),
:class:`~fc.navigator.tasks.RtlTask` (AUTO.RTL). The parameters are PX4's names (:data:`NAV_DEFAULTS`).
"""

from fc.navigator.tasks import NAV_DEFAULTS, Event, GotoTask, LandTask, MissionTask, RtlTask, TakeoffTask, Task

__all__ = ["NAV_DEFAULTS", "Event", "GotoTask", "LandTask", "MissionTask", "RtlTask", "TakeoffTask", "Task"]
