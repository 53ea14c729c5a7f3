"""The flight controller's onboard log: one MCAP file (``--log PATH.mcap``), log time = simulated time.

Channels:

- ``/fc/tick``, one record per controller tick (every cascade tick while armed, every exchange while
  disarmed), a binary record (``TICK_FORMAT``: ros2msg schema ``quad_eso_sitl/msg/FcTick``, CDR messages,
  ``sitl_common.mcaplog``; the exact doubles) written by a log-writer child process (``AsyncMcapLog``):
  ``t_us`` (simulated us), ``case_t_us`` (``t_us - t_arm``; -1 while disarmed), ``armed`` (0/1),
  ``meas`` (12: pos, vel, att, euler_rates; ENU, ZYX Euler), ``sp`` (11: pos 3, vel 3, acc 3, yaw, yaw rate; the
  setpoint the cascade flew at this tick, the last one while disarmed), ``u_raw`` (4), ``u_clip`` (4: what was
  sent, times u_M; zeros while disarmed), ``z1``, ``z2``, ``z3`` (6 each: the ESO states of x, y, z, roll, pitch,
  yaw). Every record is framed by fc's exchange (``fc.exchange``: armed, the cascade's own arrays after the first
  three fields, copied without a Python float in between) and handed over packed (``FcLog.tick_packed``).
- ``/fc/event``, JSON records ``{"t_us", "event", ...}``: arm/disarm, mode changes, refusals, plant link
  lost/restored/restarted.
- ``/fc/status``, JSON records of the vehicle's status snapshot (``fc.vehicle.Status``), written when its
  summary changes and once a second besides (``fc.outputs.StatusRecords``): ``t_us``, ``mode`` (PX4's name),
  ``armed``, ``failsafe`` (its cause, "" for none), ``landed_state`` (MAV_LANDED_STATE without the prefix),
  ``task`` (the navigator's), ``mission_seq``, ``mission_state`` (MISSION_CURRENT's), ``battery_remaining``
  (0..1), ``battery_voltage_v``, ``changed`` (false: the periodic record).

The writer child also derives Foxglove channels from ``/fc/tick`` (``/fc/tf``, ``/fc/setpoint``, ``/fc/scene``,
``/fc/eso``, ``/fc/position_error``) and ``/fc/status_log`` (a ``foxglove.Log`` line at each status change)
from ``/fc/status`` (``sitl_common.foxglove_out``).

``close()`` finishes the file; the process calls it when SIGINT/SIGTERM stop its loop.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from sitl_common.logwriter import AsyncMcapLog
from sitl_common.mcaplog import RecordFormat, number_schema

TICK_FIELDS: list[tuple[str, int | str]] = [
    ("t_us", "int"),
    ("case_t_us", "int"),
    ("armed", "int"),
    ("meas", 12),
    ("sp", 11),
    ("u_raw", 4),
    ("u_clip", 4),
    ("z1", 6),
    ("z2", 6),
    ("z3", 6),
]
TICK_FORMAT = RecordFormat("FcTick", TICK_FIELDS, encoding="cdr")  # binary records (sitl_common.mcaplog)
TICK_TOPIC = "/fc/tick"
EVENT_TOPIC = "/fc/event"
STATUS_TOPIC = "/fc/status"
STATUS_SCHEMA: dict[str, str] = {"t_us": "integer", "mode": "string", "armed": "boolean", "failsafe": "string",
                                 "landed_state": "string", "task": "string", "mission_seq": "integer",
                                 "mission_state": "integer", "battery_remaining": "number",
                                 "battery_voltage_v": "number", "changed": "boolean"}


class FcLog:
    """``tick_packed(record)`` with one ``/fc/tick`` record as fc.exchange packs it (:data:`TICK_FIELDS`);
    ``event(t_us, name, **detail)``; ``status(t_us, record)``."""

    def __init__(self, path: str | Path, *, cpus: set[int] | None = None, arm_length_m: float | None = None,
                 home: tuple[float, float, float] | None = None) -> None:
        """``arm_length_m``: the vehicle model's arm length, for the Foxglove scene the writer child derives;
        ``home``: the local frame's geodetic origin (``--home``: lat deg, lon deg, alt m), for its LocationFix."""
        self.path = Path(path)
        meta: dict[str, object] = {} if arm_length_m is None else {"arm_length_m": arm_length_m}
        if home is not None:
            meta["home"] = {"lat_deg": home[0], "lon_deg": home[1], "alt_m": home[2]}
        # Formatting and writing (and the Foxglove channels, sitl_common.foxglove_out) happen in a child process.
        self._log = AsyncMcapLog(self.path, cpus=cpus, meta=meta or None)
        self._fmt = TICK_FORMAT
        self._tick_ch = self._log.record_channel(TICK_TOPIC, self._fmt)
        self._event_ch = self._log.channel(
            EVENT_TOPIC, number_schema("fc_event", {"t_us": "integer", "event": "string", "text": "string"})
        )
        self._status_ch = self._log.channel(STATUS_TOPIC, number_schema("fc_status", STATUS_SCHEMA))
        # One /fc/tick record already packed for the writer's pipe (a buffer: fc.exchange's record): the writer's
        # own method, one Python call per exchange fewer.
        self.tick_packed: Callable[[Any], None] = self._log.write_packed

    @property
    def tick_channel(self) -> int:
        """The ``/fc/tick`` channel's id on the writer's pipe (fc.exchange packs whole records for it)."""
        return self._tick_ch


    def event(self, t_us: int, event: str, /, **detail: Any) -> None:
        self._log.write(self._event_ch, t_us * 1000, {"t_us": t_us, "event": event, **detail})

    def status(self, t_us: int, record: dict[str, Any]) -> None:
        """One ``/fc/status`` record (``fc.outputs.status_record``)."""
        self._log.write(self._status_ch, t_us * 1000, record)

    @property
    def closed(self) -> bool:
        return self._log.closed

    def close(self) -> None:
        self._log.close()
