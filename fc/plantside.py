"""fc's end of the lockstep with simlink (docs/sitl.md): each plant-port datagram to its answer.

Every state goes through the one exchange, ``fc.exchange.exchange``, over the vehicle's record (``fc.state``):
it checks and decodes the datagram, classifies it (a repeat answered from the cache, a stale or non-finite
state counted and dropped, a restart, a state SIM_OF_WAIT holds), and where the record says the vehicle flies
what the exchange computes (disarmed; a hold or an OFFBOARD position stream, airborne) runs the setpoint, the
cascade's due loops and the land detector, frames HIL_ACTUATOR_CONTROLS(t) and the ``/fc/tick`` record, and
returns the flags of what the shell does next (send the reply, log the record, the periodic work is due, the
vehicle just landed). A state whose tick needs Python (the first one, arming or disarming, a task whose
reference Python computes, the ground, an attitude target, a sample that is not a position, the link coming
up, commander outcomes waiting) it leaves decoded in the record (``GENERAL``), and :meth:`PlantSide.tick` runs
the core's tick (``Vehicle.on_state``: the navigator's reference, then the exchange's own answer of the state,
``fc.exchange.CORE_TICK``). What is not one plain state datagram goes
to the parser (:meth:`PlantSide.parse`: HIL_GPS, simlink's COMMAND_ACK, damage counted); an ODOMETRY frame it
finds goes back to the exchange (``lone``). Either way the lockstep's state (last time answered, the reply's
bytes, the sequence number, the counters) is the record's.
"""

from __future__ import annotations

from collections.abc import Callable

from fc import exchange as fx
from fc.log import FcLog
from fc.mavlink.link import RECV_BYTES, Address
from fc.mavlink.plant import PlantLink
from fc.outputs import Outputs
from fc.periodic import Periodic
from fc.state import field, views
from fc.vehicle import Vehicle
from sitl_common import failures, plantlink

#: No state for this long (wall) means the plant link is lost.
LINK_TIMEOUT_S = 1.0
#: HEARTBEAT period (wall) to simlink before its first state / while the link is down.
WALL_HEARTBEAT_S = 1.0
#: After a reply, while the plant answers faster than this (wall), wait for its next state without sleeping.
SPIN_S = 0.0005
_exchange = fx.exchange
_LOGGED = fx.LOGGED
_EVENTS = fx.LANDED_NOW | fx.DUE


class PlantSide:
    """The plant link's exchanges (module docstring). ``may_spin``: busy-poll after a reply (not when pinned to
    a CPU shared with simlink)."""

    last_t = field("last_t", optional=True)
    plant_up = field("plant_up")
    wait_suspended = field("wait_suspended")

    def __init__(self, vehicle: Vehicle, plant: PlantLink, out: Outputs, periodic: Periodic, log: FcLog | None, *,
                 wall: Callable[[], float], may_spin: bool = True) -> None:
        self.vehicle = vehicle
        r = vehicle.record
        self.views = views(r)
        self.plant = plant
        self.out = out
        self.periodic = periodic
        self.wall = wall
        self.may_spin = may_spin
        #: simlink's COMMAND_ACK of a forwarded failure (fc.failure_injection): (command, result, request id)
        self.on_command_ack: Callable[..., None] | None = None
        fx.warm_up()
        self.arena = vehicle.arena  # the exchange's one array: the record, these buffers, the cascade's arrays
        u8 = fx.buffers_of(self.arena)
        assert fx.U8_DATA_BYTES == RECV_BYTES
        self.data = u8[fx.U8_DATA:fx.U8_DATA + RECV_BYTES]  # every plant datagram is received into this
        self._replies = [memoryview(u8)[fx.U8_OUT:fx.U8_OUT + k] for k in range(fx.OUT_SIZE + 1)]
        self._record_bytes = memoryview(u8)[fx.U8_LOG:fx.U8_LOG + fx.LOG_RECORD_BYTES]
        self._log_packed = log.tick_packed if log is not None else None
        self._sim = plant.sim
        self._send = plant.send
        self._lone = self.views["lone"]
        r["system_id"] = plant.outbox.encoder.system_id
        r["component_id"] = plant.outbox.encoder.component_id
        if log is not None:
            r["log_channel"] = log.tick_channel
        # Wall-clock liveness and pacing.
        self.ever_up = False
        self.last_state_wall = 0.0
        self.next_wall_hb = 0.0
        self.spin_until = 0.0
        self._fast_plant = False
        self._replied_wall = -1.0
        self._warned_foreign = False
        # SIM_OF_WAIT: the plant state held (its bytes, whether a lone ODOMETRY frame, its time) until the setpoint
        # stream covers its time, and since when (wall).
        self.held: tuple[bytes, bool, int] | None = None
        self.held_since = 0.0
        self.held_states = 0

    @property
    def fast_exchanges(self) -> int:
        """States the compiled exchange ticked alone (the rest took the core's tick)."""
        return self.views["fast"].item(0)

    # ---- a datagram ------------------------------------------------------------------------------------------
    def read(self) -> None:
        try:
            nbytes, addr = self.plant.sock.recvfrom_into(self.data)
        except OSError:
            return
        self.received(nbytes, addr)

    def received(self, nbytes: int, addr: Address) -> None:
        """A plant-port datagram of ``nbytes`` in ``data``."""
        if addr != self._sim:
            self.foreign(addr)
            return
        try:
            ret = _exchange(self.arena, nbytes)
        except ArithmeticError:  # the frame conversion divided by zero (a zero quaternion)
            self.plant.bad_state += 1
            return
        if ret >= 0:
            now = self.last_state_wall = self.wall()
            self._send(self._replies[(ret >> 4) & 0xFF])
            if ret & _LOGGED and self._log_packed is not None:  # the record, packed for the log's pipe
                self._log_packed(self._record_bytes)
            if ret & _EVENTS:
                if ret & fx.LANDED_NOW:
                    self.vehicle.failsafe.landed_since = ret >> 12
                if ret & fx.DUE:
                    self.periodic.run(ret >> 12, bool(ret & fx.ARMED))
            if self.may_spin:
                self._fast_plant = now - self._replied_wall < SPIN_S
                now = self.wall()
                self.spin_until = now + SPIN_S if self._fast_plant else 0.0
                self._replied_wall = now
            return
        self.declined(ret, nbytes)

    def declined(self, ret: int, nbytes: int) -> None:
        """What the exchange returned on (``ret``, fc.exchange's codes) for the datagram of ``nbytes`` in ``data``."""
        if ret == fx.GENERAL:
            self.state_seen()
            self.tick()
        elif ret == fx.AGAIN:
            self._send(self._replies[self.views["reply_len"].item(0)])  # the lockstep's cache: the last reply
            self.state_seen()
        elif ret == fx.PARSE:
            if not self._lone[0]:
                self.parse(self.data[:nbytes].tobytes())
        elif ret == fx.RESTARTED:
            self._restart(self.views["t_in"].item(0))
            self.received(nbytes, self._sim)
        elif ret == fx.HOLD:
            # SIM_OF_WAIT: the script's samples do not reach t yet; answer when they do (or when it is done),
            # unless it has been silent for COM_OF_LOSS_T of wall time (then the failsafes take over as usual).
            self.state_seen()
            now = self.wall()
            if self.held is None:
                self.held_since = now
                self.held_states += 1
            self.held = (self.data[:nbytes].tobytes(), bool(self._lone[0]), self.views["t_in"].item(0))
            self._stop_waiting_if_silent(now)
        # OLD, BAD: counted by the exchange, dropped

    def foreign(self, addr: Address) -> None:
        plant = self.plant
        plant.foreign += 1
        if not self._warned_foreign:
            self._warned_foreign = True
            self.out.say(f"fc: ignoring plant-port datagrams from {addr[0]}:{addr[1]} "
                         f"(simlink is {plant.sim[0]}:{plant.sim[1]})")

    def parse(self, data: bytes) -> None:
        """A datagram that is not one plain state datagram: the parser (its counters say what was wrong); each
        ODOMETRY frame it finds goes to the exchange."""
        plant = self.plant
        for frame in plant.parser.feed(data):
            if frame.msg_id == plantlink.ID_STATE:
                self._again(frame.raw, lone=True)
            elif frame.msg_id == failures.ID_COMMAND_ACK and self.on_command_ack is not None:
                self.on_command_ack(*failures.decode_fields(frame))  # type: ignore[misc]
            elif frame.msg_id == plantlink.ID_GPS:  # the world's GPS receiver (a few Hz): GPS_RAW_INT reports it
                gps = plantlink.decode_gps(frame)
                last_gps = self.vehicle.gps
                if last_gps is None or gps.time_usec > last_gps.time_usec:
                    self.vehicle.gps = gps
                else:  # a duplicated or reordered datagram's fix: older than the one reported
                    plant.stale_gps += 1

    def _again(self, data: bytes, *, lone: bool) -> None:
        """``data`` (a held state, an ODOMETRY frame the parser found) through the exchange."""
        n = len(data)
        self.data[:n] = memoryview(data)
        self._lone[0] = lone
        try:
            self.received(n, self._sim)
        finally:
            self._lone[0] = False

    def tick(self) -> None:
        """The core's tick of the state the exchange left in the record (``GENERAL``): the core answers it through
        the exchange (``Vehicle.on_state``); then what can wait until the reply is on its way: the core's replies,
        the log record, pending mode changes, checks, telemetry."""
        v = self.vehicle
        st = v.st
        assert st is not None
        t = st.time_usec
        ret = v.on_state(t, st, v.odo)
        self._send(self._replies[(ret >> 4) & 0xFF])
        if v.replies:
            self.out.emit(v.take_replies())
        armed = v.armed
        if armed and v.t_arm == t:
            self.periodic.arm_tick()
        if ret & _LOGGED and self._log_packed is not None:
            self._log_packed(self._record_bytes)
        if v.pending:
            v.apply_pending()
            self.out.emit(v.take_replies())
        if t >= self.periodic.due_us:
            self.periodic.run(t, armed)
        now = self.wall()
        self.spin_until = now + SPIN_S if self._fast_plant else 0.0
        self._replied_wall = now

    def release_held(self) -> None:
        """Answer the held state if nothing holds it any more (a sample arrived, SIM_OF_WAIT 0, a mode change)."""
        held = self.held
        v = self.vehicle
        if held is not None and not (v.of_wait and v.stream_behind(held[2])):
            self.held = None
            self._again(held[0], lone=held[1])

    def _stop_waiting_if_silent(self, now: float) -> None:
        """SIM_OF_WAIT: the script silent for COM_OF_LOSS_T of wall time since the state was held: answer it, and
        hold no state until the script streams again (a dead script must not make every tick wait)."""
        held = self.held
        if held is not None and now - self.held_since >= self.vehicle.params["COM_OF_LOSS_T"]:
            self.held = None
            self.wait_suspended = True
            self._again(held[0], lone=held[1])

    def streaming_again(self) -> None:
        """The script's setpoints arrive again: SIM_OF_WAIT holds states again, and the held one may go."""
        self.wait_suspended = False

    def state_seen(self) -> None:
        now = self.last_state_wall = self.wall()
        # Pinned to one CPU (--cpu, shared with simlink in sitl up), a busy-poll would only keep simlink off it.
        self._fast_plant = now - self._replied_wall < SPIN_S and self.may_spin
        if not self.plant_up:
            self.plant_up = True
            v = self.vehicle
            v.plant_link(True, first=not self.ever_up)  # restored while armed: the core lands the vehicle
            self.ever_up = True
            self.out.emit(v.take_replies())

    def _restart(self, t: int) -> None:
        """simlink restarted (its time went far back): a new time base, here and in the core (which disarms)."""
        self.plant.restarts += 1
        last = self.last_t
        self.last_t = None
        self.views["reply_len"][0] = 0
        self.periodic.new_time_base()
        v = self.vehicle
        v.restart(t, last)
        self.out.emit(v.take_replies())

    # ---- wall clock ------------------------------------------------------------------------------------------
    def housekeeping(self, now: float) -> None:
        """Wall-paced: a held state released once the script is silent too long, the link's liveness, HEARTBEAT
        to simlink while it is down."""
        v = self.vehicle
        self._stop_waiting_if_silent(now)
        if self.plant_up and now - self.last_state_wall > LINK_TIMEOUT_S:
            self.plant_up = False
            v.plant_link(False)
            self.out.emit(v.take_replies())
        if not self.plant_up and now >= self.next_wall_hb:
            self.next_wall_hb = now + WALL_HEARTBEAT_S
            cmd = v.commander
            self.plant.send_heartbeat(base_mode=cmd.base_mode, custom_mode=cmd.custom_mode,
                                      system_status=cmd.system_status)
            self.out.wall_status()


def counters(plant: PlantLink) -> dict[str, int]:
    """The plant port's counters (the exit line's ``states`` .. ``plant_unknown_id``)."""
    pp = plant.parser
    return {
        "states": plant.states, "repeats": plant.repeats, "stale": plant.stale, "restarts": plant.restarts,
        "stale_gps": plant.stale_gps, "bad_state": plant.bad_state, "foreign": plant.foreign,
        "plant_garbage_bytes": pp.garbage_bytes,
        "plant_bad_crc": pp.bad_crc, "plant_truncated": pp.truncated, "plant_unknown_id": pp.unknown_id,
    }

