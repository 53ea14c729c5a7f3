"""The plant link's general path: a datagram the compiled exchange (``simlink.link.hotpath``) declines, the
general way.

The frames of the datagram (fc's plain reply decoded without the parser's scan, else ``mavlean.Parser``), the
valid controls among them (other messages and NaN controls counted and dropped), and the exchange of controls
the lockstep accepted: ``World.exchange`` (which releases, queues the compute delay, samples the disturbance), the
``/sim/state`` record and the next state datagram, written into the same buffers the compiled step writes (the
link record's sequence number and counters, ``HotPath.out``, the log area), and the rare events in the form
the compiled step returns them (``hotpath.LANDED_CHANGED``, ``GPS_DUE``, ``DONE``, ``LOG_FULL``, the length).
The lockstep's classification and the events are the shell's (``simlink.app.LinkServer``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np

from mavlean import Parser
from simlink.link import fastlink
from simlink.link.events import Events
from simlink.link.fastlink import controls_frame, record_after, record_before, write_datagram
from simlink.link.hotpath import HotPath, put_state_record, rare_events
from simlink.world.pipeline import World
from sitl_common import failures, plantlink

Controls = tuple[float, float, float, float]


class GeneralPath:
    """The general path over one World and the compiled exchange's buffers (``hot``)."""

    __slots__ = ("_damping", "_env_rows", "_gravity", "_rotors_refused", "events", "hot", "logging", "on_command",
                 "parser", "world")

    def __init__(self, *, world: World, hot: HotPath, parser: Parser, events: Events) -> None:
        """``events``: where a refusal is stated; with a log, each exchange appends its ``/sim/state`` record to the
        log area."""
        self.world = world
        self.hot = hot
        self.parser = parser
        self.events = events
        self.logging = events.log is not None
        self._rotors_refused = False  # the plant-link mismatch (rotors) has been stated
        self._env_rows = np.zeros((world.n_steps, 6))  # the injected disturbance per physics step (logged)
        self._damping = np.array(world.damping, dtype=np.float64)
        self._gravity = world.params.gravity_mps2
        #: a COMMAND_LONG from fc (the failures it forwards, docs/sitl.md): the shell answers it
        self.on_command: Callable[[Any], None] | None = None

    def frames(self, data: bytes) -> Sequence[Any] | None:
        """The frames of one datagram: fc's plain reply already decoded (a ``(t_us, controls, armed, frame
        bytes)`` tuple, counted in the parser's ``frames`` as if it had seen it), else the parser's frames; None
        (counted in ``bad_datagrams``) when it holds no valid frame."""
        ok, t_us, c0, c1, c2, c3, armed = controls_frame(data, len(data), self.hot.scratch, self.hot.scratch_bytes)
        if ok:
            self.parser.frames += 1
            return ((int(t_us), (c0, c1, c2, c3), armed, data),)
        frames = self.parser.feed(data)
        if not frames:
            self.hot.r["bad_datagrams"] += 1
            return None
        return frames

    def controls(self, frames: Sequence[Any]) -> Iterator[tuple[int, Controls, bool]]:
        """The controls of each HIL_ACTUATOR_CONTROLS among ``frames`` (``frames``' output), in order: ``(t_us,
        controls, armed)``; other messages are counted in ``other_frames``, NaN controls (they would poison the
        plant for good: refused like a lost reply) and controls for the other vehicle model (rotor commands for
        virtual inputs or back: never flown, stated once) in ``invalid_controls``."""
        r = self.hot.r
        for frame in frames:
            if type(frame) is tuple:
                t_us, controls, armed, raw = frame
            elif frame.msg_id != plantlink.ID_CONTROLS:
                if frame.msg_id == failures.ID_COMMAND_LONG and self.on_command is not None:
                    self.on_command(frame)
                else:
                    r["other_frames"] += 1
                continue
            else:
                (t_us, controls, armed), raw = plantlink.decode_controls(frame), frame.raw
            c0, c1, c2, c3 = controls
            if c0 != c0 or c1 != c1 or c2 != c2 or c3 != c3:
                r["invalid_controls"] += 1
                continue
            if plantlink.controls_rotors(raw) != self.world.rotors:
                r["invalid_controls"] += 1
                if not self._rotors_refused:
                    self._rotors_refused = True
                    self.events.event("plant link mismatch", plantlink.rotors_mismatch(self.world.rotors),
                                      t_us=int(r["t_us"]), case_t_us=self.world.t_us)
                continue
            yield t_us, controls, armed

    def exchange(self, t_us: int, controls: Controls, armed: bool) -> int:
        """Controls for state ``t_us`` accepted (the lockstep advanced): one world exchange (which releases the World
        if they are its first armed controls), its record, the state datagram of ``t_us + period``. Returns the
        datagram's length with the rare events' flags, as the compiled step does."""
        sim = self.world
        landed = sim.landed
        code = 0
        if self.logging:
            # The record (fastlink.STATE_FORMAT) from the world's arrays: the instant the exchange starts from,
            # then what it applied.
            released = sim.released or armed  # over this exchange
            values = self.hot.values
            s, _dist, wind = sim.sensor_inputs()
            record_before(values, t_us, sim.t_us, released, landed, s, wind, sim.dropped)
            # The injected disturbance at this instant as the exchange samples it (its first physics step's row,
            # what the in-process runner records there; the one ``sensor_inputs()`` gives is the previous
            # exchange's end, zero at an onset that exchange did not reach).
            env = self._env_rows
            env[0] = 0.0
            sim.exchange(controls, armed, env=env)
            record_after(values, s, env[0], *controls, released)
            code |= put_state_record(self.hot.arena, self.hot.r, t_us)
        else:
            sim.exchange(controls, armed)
        t_next = t_us + sim.period_us
        return code | self.encode(t_next) | rare_events(self.hot.r, sim.landed != landed, t_next)

    def encode(self, t_us: int) -> int:
        """The state datagram for ``t_us`` into ``hot.out`` (compiled: ``fastlink.write_datagram``), numbered from the
        link's sequence number; returns its length. A value beyond float32 raises ``OverflowError`` as ``struct``
        does."""
        sim = self.world
        # Held before release, or sitting on the ground, the support carries the weight: no acceleration.
        supported = not sim.released or sim.landed
        s, dist, wind = sim.sensor_inputs()
        hot = self.hot
        r = hot.r
        seq = int(r["seq"])
        n = write_datagram(hot.out, hot.scratch, hot.scratch_bytes, s, dist, wind, self._damping, self._gravity,
                           supported, sim.dropped, t_us, seq, int(r["system_id"]), int(r["component_id"]))
        if n < 0:
            raise OverflowError(fastlink.OVERFLOW)
        r["seq"] = (seq + 2) & 0xFF
        return n
