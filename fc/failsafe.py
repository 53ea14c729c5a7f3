"""The failsafe monitor: what is lost or running out, turned into :class:`fc.commander.Commander` outcomes.

Checked at ``FAILSAFE_HZ`` of simulated time by the vehicle core (``fc.vehicle``), which passes the simulated time
and the wall time in (no clock is read here):

- GCS link: lost after ``COM_DL_LOSS_T`` without a GCS HEARTBEAT ("Connection to ground station lost", PX4's
  text); then ``NAV_DLL_ACT``; regained on the next one ("GCS connection regained");
- offboard setpoints: lost after ``COM_OF_LOSS_T`` without a sample of either kind (in OFFBOARD); then
  ``COM_OBL_RC_ACT``; the failsafe clears when the stream is back while it still holds;
- battery: ``COM_LOW_BAT_ACT`` at each new level of the model (``fc.battery``);
- global position (GPS): lost in a mode that needs it, PX4's mode fallback: land at once;
- odometry: flagged lost (quality -1) for ``ODOMETRY_TIMEOUT_US``: in a mode that needs the local position, PX4's
  mode fallback: Descend (fc's AUTO.LAND on the height and attitude the odometry still gives);
- escalation: the failsafe's hold of ``COM_FAIL_ACT_T``, then its action (``Commander.failsafe_step``);
- landed: disarm ``COM_DISARM_LAND`` after the land detector's LANDED (negative: never, as in PX4);
- plant link: lost while armed, then restored: land.

Both loss timeouts count in simulated time (PX4's clock in lockstep) and must also have passed in wall time: a GCS
that streams in real time is never declared lost because the simulation runs many times faster than real time.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from fc.battery import CRITICAL, EMERGENCY, LOW, UNHEALTHY, Battery
from fc.commander import (
    ACTION_DISARM,
    ACTION_HOLD,
    ACTION_LAND,
    ACTION_POSITION,
    ACTION_RTL,
    GLOBAL_POSITION_MODES,
    LAND,
    LANDED,
    LOCAL_POSITION_MODES,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_SEVERITY_CRITICAL,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    Commander,
    LandDetector,
    Outcome,
)
from fc.control.cascade import Cascade
from fc.health import ODOMETRY_LOST, ODOMETRY_TIMEOUT_US, fix_valid
from fc.setpoint import SetpointStore

#: What each supported COM_OBL_RC_ACT / NAV_DLL_ACT value does (fc.params' table refuses the others;
#: NAV_DLL_ACT 0: report only).
OBL_ACTIONS = {0: ACTION_POSITION, 3: ACTION_RTL, 4: ACTION_LAND, 5: ACTION_HOLD, 7: ACTION_DISARM}
DLL_ACTIONS = {1: ACTION_HOLD, 2: ACTION_RTL, 3: ACTION_LAND, 6: ACTION_DISARM}

NO_GLOBAL_POSITION = "no global position"
NO_LOCAL_POSITION = "no local position"

#: The GCS link's loss and return, PX4's words (src/modules/commander/Commander.cpp, dataLinkCheck:
#: mavlink_log_critical "Connection to ground station lost", mavlink_log_info "GCS connection regained");
#: ``GCS_LOST`` is the failsafe's cause in its own texts ("Failsafe: GCS link lost, then land").
GCS_LOST_TEXT = "Connection to ground station lost"
GCS_REGAINED_TEXT = "GCS connection regained"
GCS_LOST = "GCS link lost"

Apply = Callable[..., None]  # apply(outcome, *, command, event=None)
Notify = Callable[..., None]  # notify(severity, text, event, **detail)


class FailsafeMonitor:
    """Loss and exhaustion detection; outcomes go to ``apply`` at once (or to ``defer``: after the tick's reply)."""

    def __init__(self, commander: Commander, setpoints: SetpointStore, battery: Battery, land: LandDetector,
                 cascade: Cascade, params: dict[str, float], *, gravity_mps2: float, apply: Apply, notify: Notify,
                 defer: Callable[[tuple[Outcome, int, str | None]], None]) -> None:
        self.cmd = commander
        self.setpoints = setpoints
        self.battery = battery
        self.land = land
        self.cascade = cascade
        self.p = params
        self._g = gravity_mps2
        self._apply = apply
        self._notify = notify
        self._defer = defer
        self.reset()

    def reset(self) -> None:
        self.gcs_hb_us: int | None = None  # simulated time of the last GCS HEARTBEAT (None before the first)
        self.gcs_hb_wall = 0.0
        self.gcs_lost = False
        self.plant_lost_armed = False
        self.bat_level_seen = 1
        self.landed_since: int | None = None  # when the land detector last said LANDED (armed)
        self.global_lost = False
        self.odometry_lost_since: int | None = None  # the first check that saw the odometry flagged lost
        self.odometry_lost = False

    # ---- events ----------------------------------------------------------------------------------------
    def gcs_heartbeat(self, t_us: int, wall_s: float) -> None:
        self.gcs_hb_us = t_us
        self.gcs_hb_wall = wall_s
        if self.gcs_lost:
            self.gcs_lost = False
            self._notify(MAV_SEVERITY_INFO, GCS_REGAINED_TEXT, "gcs_link_regained")
            out = self.cmd.clear_failsafe(GCS_LOST)
            if out is not None:
                self._apply(out, command=MAV_CMD_DO_SET_MODE, event="failsafe_cleared")

    def new_time_base(self, t_us: int) -> None:
        """The plant restarted at ``t_us``: the GCS's HEARTBEAT age counts from there."""
        self.gcs_hb_us = None if self.gcs_hb_us is None else t_us

    def plant_link_lost(self) -> None:
        armed = self.cmd.armed
        self.plant_lost_armed = armed
        text = "plant link lost: armed, nothing to fly" if armed else "plant link lost"
        self._notify(MAV_SEVERITY_CRITICAL, text, "plant_link_lost")

    def plant_link_restored(self, t_us: int, *, first: bool) -> None:
        if not first:
            self._notify(MAV_SEVERITY_INFO, "plant link restored", "plant_link_restored")
            if self.plant_lost_armed and self.cmd.armed:
                # The vehicle was armed with nothing to fly it: take no chances, land it (the land detector then
                # disarms). In lockstep the plant waited, so its state is consistent with ours.
                out = self.cmd.trigger_failsafe("plant link was lost", ACTION_LAND, t_us)
                self._defer((out, MAV_CMD_DO_SET_MODE, "failsafe"))
        self.plant_lost_armed = False

    # ---- periodic checks -------------------------------------------------------------------------------
    def check(self, t: int, wall_s: float) -> bool:
        """GCS link, battery, and (armed) offboard stream and escalation; returns whether it got that far armed."""
        cmd = self.cmd
        p = self.p
        now = wall_s
        if self.gcs_hb_us is not None and not self.gcs_lost:
            loss = p["COM_DL_LOSS_T"]
            if (t - self.gcs_hb_us) * 1e-6 > loss and now - self.gcs_hb_wall > loss:
                self.gcs_lost = True
                self._notify(MAV_SEVERITY_CRITICAL, GCS_LOST_TEXT, "gcs_link_lost")
                action = DLL_ACTIONS.get(int(p["NAV_DLL_ACT"]))
                if cmd.armed and action is not None:
                    out = cmd.trigger_failsafe(GCS_LOST, action, t)
                    self._apply(out, command=MAV_CMD_DO_SET_MODE, event="failsafe")
        self.battery_check(t)
        if not cmd.armed:
            return False
        loss = p["COM_OF_LOSS_T"]
        age_us, age_wall = self.setpoints.offboard_age(t, now)
        lost = age_us * 1e-6 > loss and age_wall > loss
        if cmd.offboard and lost:
            action = OBL_ACTIONS[int(p["COM_OBL_RC_ACT"])]  # the table admits no other value
            out = cmd.trigger_failsafe("offboard setpoints lost", action, t)
            self._apply(out, command=MAV_CMD_DO_SET_MODE, event="failsafe")
        elif cmd.failsafe == "offboard setpoints lost" and not lost:
            out2 = cmd.clear_failsafe("offboard setpoints lost")
            if out2 is not None:
                self.setpoints.restart_references()
                self._apply(out2, command=MAV_CMD_DO_SET_MODE, event="failsafe_cleared")
        step = cmd.failsafe_step(t, round(p["COM_FAIL_ACT_T"] * 1e6))
        if step is not None:
            self._apply(step, command=MAV_CMD_DO_SET_MODE, event="failsafe")
        return True

    def global_position_check(self, t: int, *, ok: bool) -> None:
        """The global position (the GPS receiver's fix, ``fc.health.gps_health``) lost or back. PX4's mode fallback
        (commander ``Failsafe::checkModeFallback``): a mode that needs it cannot run, nor can its fallback RTL;
        LAND can (fc's local position, the odometry, is still valid), so the vehicle lands at once (no hold:
        holding needs the global position too)."""
        if ok:
            if self.global_lost:
                self.global_lost = False
                self._notify(MAV_SEVERITY_INFO, "GPS regained", "gps_regained")
            return
        if not self.global_lost:
            self.global_lost = True
            # fc's words: PX4 reports the lost estimate in its events and health ("...: switching to Land"), its
            # STATUSTEXT for the reaction is the framework's "Failsafe activated" (failsafe/framework.cpp).
            self._notify(MAV_SEVERITY_CRITICAL, "GPS lost: no global position", "gps_lost")
        self.mode_fallback(t, NO_GLOBAL_POSITION, GLOBAL_POSITION_MODES)

    def position_checks(self, t: int, *, gps: Any, odometry: Any) -> None:
        """The position sources at this check: ``gps`` the receiver's last fix (None: no receiver, the global
        position is the odometry's), valid by ``fc.health.fix_valid`` at ``t``; ``odometry`` the last state's
        ODOMETRY fields (None before one). A plant link that stalls is the plant-link failsafe's, not a GPS loss."""
        if gps is not None:
            self.global_position_check(t, ok=fix_valid(fix_type=gps.fix_type, fix_age_us=t - gps.time_usec))
        if odometry is not None:
            self.odometry_check(t, flagged_lost=getattr(odometry, "quality", 0) == ODOMETRY_LOST)

    def odometry_check(self, t: int, *, flagged_lost: bool) -> None:
        """The odometry fc flies on, seen at this check: flagged lost (ODOMETRY quality -1, a dropped or failed
        sample) or not. Lost once flagged at every check for ODOMETRY_TIMEOUT_US; back at the first good one."""
        if not flagged_lost:
            self.odometry_lost_since = None
            if self.odometry_lost:
                self.odometry_lost = False
                self._notify(MAV_SEVERITY_INFO, "Odometry regained", "odometry_regained")
            return
        if self.odometry_lost_since is None:
            self.odometry_lost_since = t
        if not self.odometry_lost and t - self.odometry_lost_since >= ODOMETRY_TIMEOUT_US:
            self.odometry_lost = True
            self._notify(MAV_SEVERITY_CRITICAL, "Odometry lost: no local position", "odometry_lost")
        if self.odometry_lost:
            self.descend(t)

    def descend(self, t: int) -> None:
        """The local position lost, armed in a mode that needs it: PX4's mode fallback (commander
        ``Failsafe::checkModeFallback``, then the framework's chain: RTL needs the global position, AUTO.LAND the
        horizontal one) ends in Descend, at once (no hold: holding needs the position). PX4's Descend
        (``FlightTaskDescend``: level, the heading kept, down at MPC_LAND_SPEED while the vertical velocity is
        valid, then the land detector) is fc's AUTO.LAND on what the odometry still gives: its held horizontal
        position (so the horizontal loop commands no tilt of its own) and its live height, vertical velocity and
        attitude (``simlink.world.faults.lost_sample``)."""
        self.mode_fallback(t, NO_LOCAL_POSITION, LOCAL_POSITION_MODES)

    def mode_fallback(self, t: int, cause: str, needs: tuple[tuple[int, int], ...]) -> None:
        """Armed in one of the modes that ``needs`` what ``cause`` lost: land at once (the failsafe with no hold)."""
        cmd = self.cmd
        if cmd.armed and cmd.mode in needs:
            self._apply(cmd.trigger_failsafe(cause, ACTION_LAND, t), command=MAV_CMD_DO_SET_MODE, event="failsafe")
            step = cmd.failsafe_step(t, 0)
            if step is not None:
                self._apply(step, command=MAV_CMD_DO_SET_MODE, event="failsafe")

    def check_landed(self, t: int) -> None:
        """Landed: disarm after COM_DISARM_LAND (negative: never)."""
        since = self.landed_since
        delay = self.p["COM_DISARM_LAND"]
        if since is not None and delay >= 0.0 and self.land.state == LANDED and (t - since) * 1e-6 >= delay:
            self._apply(self.cmd.disarm(reason="landed"), command=MAV_CMD_COMPONENT_ARM_DISARM)

    def battery_check(self, t: int) -> None:
        """The battery model, and COM_LOW_BAT_ACT as PX4: a warning at each new level; then 2 Land: at critical,
        hold COM_FAIL_ACT_T and land; 3 Return: at critical, hold and return (AUTO.RTL), at emergency land at
        once; 0 Warning: warnings only."""
        cmd = self.cmd
        bat = self.battery
        bat.update(t, self.cascade.thrust_mps2 / self._g if cmd.armed else 0.0)
        level = bat.level
        if level <= self.bat_level_seen or level == UNHEALTHY:  # disconnected: a health error, no failsafe
            return
        self.bat_level_seen = level
        names = {LOW: "low", CRITICAL: "critical", EMERGENCY: "emergency"}
        # PX4's STATUSTEXT is "Low battery level" at every level (HealthAndArmingChecks/checks/batteryCheck.cpp,
        # mavlink_log_emergency), the level and its advice only in its events ("Critical battery level, land now",
        # failsafe/framework.cpp), which fc does not speak: fc's text carries the level and the charge instead.
        text = f"battery {names.get(level, '?')}: {bat.remaining * 100.0:.0f}% left"
        act = int(self.p["COM_LOW_BAT_ACT"])
        if not cmd.armed or level == LOW or act == 0:
            self._notify(MAV_SEVERITY_CRITICAL if level > LOW else MAV_SEVERITY_WARNING, text, "battery")
            return
        if level == EMERGENCY and cmd.mode != LAND and (act == 3 or cmd.failsafe is not None):
            self._notify(MAV_SEVERITY_CRITICAL, text + ": landing", "battery")
            self._apply(cmd.land(), command=MAV_CMD_DO_SET_MODE, event="failsafe")
            return
        out = cmd.trigger_failsafe(text, ACTION_RTL if act == 3 else ACTION_LAND, t)
        self._apply(out, command=MAV_CMD_DO_SET_MODE, event="failsafe")


__all__ = ["DLL_ACTIONS", "OBL_ACTIONS", "FailsafeMonitor"]
