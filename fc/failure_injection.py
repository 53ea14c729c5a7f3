"""MAV_CMD_INJECT_FAILURE, as PX4 answers it (docs/faults.md): refused with DENIED while ``SYS_FAILURE_EN`` is 0
(PX4's mavlink receiver), checked against the one table of what is implemented (``sitl_common.failures``:
UNSUPPORTED for any other unit, type or instance, DENIED for a parameter that is no number), then:

- the units fc owns act here: the battery (``off``: the pack reads disconnected; ``wrong``: it reads just below
  ``BAT_CRIT_THR``, so COM_LOW_BAT_ACT acts, as PX4's SYS_FAIL_BAT_LVL default), the MAVLink signal (``off``: the
  link goes silent both ways, instance 1 the GCS link, 2 the API link, 0 both; answered before it goes);
- the plant's units (GPS, the odometry, the motors: a wrong one loses ``SIM_MOT_LOSS`` of its thrust) are
  forwarded to simlink on the plant link (a COMMAND_LONG its world applies in its sensor step or its rotors,
  docs/sitl.md), and simlink's COMMAND_ACK is the answer relayed to the requester; resent until answered, FAILED
  after :data:`PLANT_ANSWER_S` of wall time without one.

Type OK clears a failure. Every answer is one COMMAND_ACK on the requesting link, a refusal with a STATUSTEXT.

fc's own units can also be scheduled at case times: the scenario's ``world.faults`` windows of the battery and
the MAVLink signal (:func:`scenario_windows`; ``--scenario``, the file simlink reads). At each check
(:meth:`FailureInjection.at_case_time`, the core's 50 Hz on simulated time) the failure in force of each unit
is ``sitl_common.failures.in_force`` (a commanded one first, then the window) and is applied as a commanded one
is, with the same STATUSTEXT. Case time is the time since arming (simlink's release): unarmed, no window acts.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from pydantic import TypeAdapter

from fc.replies import Ack, Reply, Text
from sitl_common import failures as fl
from sitl_common.config import read_yaml, validate

MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_INFO = 6
PLANT_RESEND_S = 0.1  # wall: a forwarded failure not answered yet goes again
PLANT_ANSWER_S = 1.0  # wall: no answer from simlink for this long: FAILED


_WINDOWS = TypeAdapter(tuple[fl.FaultWindow, ...])


def scenario_windows(path: str | Path) -> tuple[fl.FaultWindow, ...]:
    """The windows of fc's units (battery, mavlink_signal) in the scenario file at ``path`` (its ``world.faults``,
    each checked as simlink checks the plant's: ``ConfigError`` naming the key and the allowed values)."""
    world = read_yaml(path).get("world")
    faults = world.get("faults") if isinstance(world, dict) else None
    windows = validate(_WINDOWS, faults or [], source=f"{path}: world.faults")  # type: ignore[arg-type]
    return fl.windows_at(windows, fl.FC)


class _Pending(NamedTuple):
    failure: fl.Failure
    command: Any  # the request (fc.mavlink.gcs.Command)
    link: str
    since_s: float


class FailureInjection:
    """fc's MAV_CMD_INJECT_FAILURE service. ``links``: the GCS links by name (their ``udp.silent``); ``battery``:
    fc's model (its ``fault``); ``send_plant(bytes)`` and ``encoder``: the plant link; ``emit(replies)``: the
    shell's output; ``params`` the commander's parameters (``SYS_FAILURE_EN``)."""

    def __init__(self, *, params: dict[str, float], battery: Any, links: Sequence[Any], has_gps: Callable[[], bool],
                 plant_up: Callable[[], bool], send_plant: Callable[[bytes], None], encoder: Any,
                 emit: Callable[[Sequence[Reply]], None], schedule: Sequence[fl.FaultWindow] = ()) -> None:
        self.p = params
        self.battery = battery
        self.links = tuple(links)
        self._has_gps = has_gps
        self._plant_up = plant_up
        self._send_plant = send_plant
        self._encoder = encoder
        self._emit = emit
        self._next_id = 1
        self.pending: dict[int, _Pending] = {}
        self._sent_s: dict[int, float] = {}
        self.injected = 0  # failures accepted (cleared ones included)
        #: fc's units: the scenario's window of each (at most one per unit), the commanded failure, what acts
        self.windows = {fl.unit_by_name(w.unit): w for w in schedule}
        self.commanded: dict[int, fl.Failure] = {}
        self.acting: dict[int, fl.Failure] = {}
        self._case_t_s: float | None = None

    # ---- requests -------------------------------------------------------------------------------------------
    def handle(self, link: str, req: Any, *, wall_s: float) -> None:
        """One MAV_CMD_INJECT_FAILURE (COMMAND_LONG or COMMAND_INT) that arrived on ``link``."""
        p = (*req.params, 0.0, 0.0, 0.0)
        if int(self.p["SYS_FAILURE_EN"]) != 1:
            self._answer(req, link, fl.DENIED, "Failure injection disabled (SYS_FAILURE_EN)")
            return
        result, reason, failure = fl.check(p[0], p[1], p[2])
        if failure is None:
            self._answer(req, link, result, reason)
            return
        if fl.UNITS[failure.unit].where == fl.FC:
            if failure.type == fl.TYPE_OK:
                self.commanded.pop(failure.unit, None)
            else:
                self.commanded[failure.unit] = failure
            self._answer(req, link, fl.ACCEPTED, "")
            self._applied(failure)
            self._settle(failure.unit)  # after the answer has gone out (a link it silences)
            return
        if failure.unit == fl.UNIT_GPS and not self._has_gps():
            self._answer(req, link, fl.UNSUPPORTED, "Failure injection: no GPS receiver in this world")
            return
        if not self._plant_up():
            self._answer(req, link, fl.TEMPORARILY_REJECTED, "Failure injection: no plant link")
            return
        request_id = self._next_id
        self._next_id = self._next_id % 0x7FFFFFFF + 1
        self.pending[request_id] = _Pending(failure, req, link, wall_s)
        self._forward(request_id, wall_s)

    def on_plant_ack(self, command: int, result: int, request_id: int) -> None:
        """simlink's COMMAND_ACK of a forwarded failure: the answer to its requester (a repeat: nothing)."""
        got = self.pending.pop(request_id, None)
        self._sent_s.pop(request_id, None)
        if got is None or command != fl.MAV_CMD_INJECT_FAILURE:
            return
        self._answer(got.command, got.link, result, "" if result == fl.ACCEPTED else
                     f"Failure injection: {got.failure.describe()} refused by the simulator")
        if result == fl.ACCEPTED:
            self._applied(got.failure)

    def poll(self, wall_s: float) -> None:
        """Wall-paced: resend what simlink has not answered; FAILED once it has not for PLANT_ANSWER_S."""
        for request_id, got in list(self.pending.items()):
            if wall_s - got.since_s >= PLANT_ANSWER_S:
                del self.pending[request_id]
                self._sent_s.pop(request_id, None)
                self._answer(got.command, got.link, fl.FAILED, "Failure injection: no answer from the simulator")
            elif wall_s - self._sent_s.get(request_id, got.since_s) >= PLANT_RESEND_S:
                self._forward(request_id, wall_s)

    def at_case_time(self, case_t_s: float | None) -> None:
        """The core's check at case time ``case_t_s`` (None: unarmed): each scheduled unit's failure in force."""
        self._case_t_s = case_t_s
        for unit in self.windows:
            changed = self._settle(unit)
            if changed is not None and unit not in self.commanded:
                self._applied(changed)

    # ---- what acts here ------------------------------------------------------------------------------------
    def _settle(self, unit: int) -> fl.Failure | None:
        """Apply the failure of fc's ``unit`` in force now (``fl.in_force``: the commanded one, else its window);
        the failure now acting if that changed (type OK: none), else None."""
        cmd = self.commanded.get(unit)
        win = self.windows.get(unit)
        t_s = self._case_t_s
        on = win is not None and t_s is not None
        ftype, _ = fl.in_force(fl.TYPE_OK if cmd is None else cmd.type, 0.0,
                               fl.type_by_name(win.type) if on else fl.TYPE_OK,  # type: ignore[union-attr]
                               win.start_s if on else 0.0, win.end_s if on else 0.0,  # type: ignore[union-attr]
                               t_s if t_s is not None else 0.0)
        instance = cmd.instance if cmd is not None else (win.instance if win is not None else 0)
        want = fl.Failure(unit, ftype, instance)
        have = self.acting.get(unit, fl.Failure(unit, fl.TYPE_OK, instance))
        if want == have or (want.type == have.type == fl.TYPE_OK):
            return None
        if have.type != fl.TYPE_OK:
            self._apply_here(fl.Failure(unit, fl.TYPE_OK, have.instance))  # the one acting cleared first
        self._apply_here(want)
        self.acting[unit] = want
        return want

    def _apply_here(self, failure: fl.Failure) -> None:
        if failure.unit == fl.UNIT_BATTERY:
            self.battery.fault = failure.type
        elif failure.unit == fl.UNIT_MAVLINK_SIGNAL:
            for link in self._links_of(failure.instance):
                link.udp.silent = failure.type == fl.TYPE_OFF

    def _links_of(self, instance: int) -> tuple[Any, ...]:
        return self.links if instance == 0 else (self.links[instance - 1],)

    def _forward(self, request_id: int, wall_s: float) -> None:
        self._sent_s[request_id] = wall_s
        self._send_plant(fl.encode_command(self._encoder, self.pending[request_id].failure, request_id=request_id,
                                           loss=self.p["SIM_MOT_LOSS"]))

    def _applied(self, failure: fl.Failure) -> None:
        self.injected += 1
        cleared = failure.type == fl.TYPE_OK
        self._emit((Text(MAV_SEVERITY_INFO if cleared else MAV_SEVERITY_WARNING,
                         f"Failure injection: {failure.describe()}"),))

    def _answer(self, req: Any, link: str, result: int, reason: str) -> None:
        replies: list[Reply] = [Ack(req.command, result, req.src_system, req.src_component, link)]
        if reason:
            replies.append(Text(MAV_SEVERITY_WARNING, reason))
        self._emit(replies)
