"""fc's one exchange (fc.exchange through fc.plantside) against the protocol (docs/sitl.md) and pymavlink: every
kind of plant datagram is answered, resent, counted or dropped as the lockstep says, every reply is the
HIL_ACTUATOR_CONTROLS pymavlink decodes for the state's time, and the state fc takes is the ODOMETRY pymavlink
decodes from the same bytes. One FlightController, its sockets replaced by taps; no second path to compare with."""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from fc import exchange as fx
from fc.app import FlightController, Options
from fc.commander import AIRBORNE, LANDED, OFFBOARD, LandDetector, land_step, px4_custom_mode
from fc.config import load_config
from fc.mavlink.plant import ZERO_CONTROLS
from fc.params import ParamStore
from mavlean import Encoder
from mavlean.codec import MSG_ID_ODOMETRY
from mavlean.layout import get_layout
from sitl_common import frames, plantlink

SIM = ("127.0.0.1", 45999)
STEP_US = 2000
HOVER = (0.0, 0.0, 1.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # pos, att, vel, rates: 1 m up, yaw 0.3 rad


class Tap:
    """A socket stand-in: what is sent is kept."""

    def __init__(self, local: tuple[str, int]) -> None:
        self.sent: list[bytes] = []
        self.local = local

    def sendto(self, data: Any, dest: Any) -> int:
        self.sent.append(bytes(data))
        return len(data)

    def getsockname(self) -> tuple[str, int]:
        return self.local

    def close(self) -> None:
        pass


class Fc:
    """One FlightController fed datagrams directly; its plant replies decoded by pymavlink."""

    def __init__(self) -> None:
        self.wall = [100.0]
        config = load_config()
        store = ParamStore(config)
        opts = Options(sim=SIM, gcs_bind=("127.0.0.1", 0), gcs_remote=None, api_bind=("127.0.0.1", 0),
                       api_remote=None, system_id=1, quiet=True)
        self.fc = FlightController(store.to_config(), opts, params=store, wall_clock=lambda: self.wall[0],
                                   err=io.StringIO())
        self.fc.plant.sock.close()
        self.fc.plant.sock = self.tap = Tap(("127.0.0.1", 0))
        self.enc = Encoder(1, 200)
        self.mav = mavlink.MAVLink(None, 1, 200)
        self.mav.robust_parsing = True
        self.gcs_mav = mavlink.MAVLink(None, 255, 190)

    def send(self, data: bytes, addr: tuple[str, int] = SIM) -> list[Any]:
        """``data`` to the plant port; the messages fc sent back (pymavlink's decode, CRC checked)."""
        n = len(self.tap.sent)
        side = self.fc.plant_side
        side.data[:len(data)] = np.frombuffer(data, dtype=np.uint8)
        side.received(len(data), addr)
        self.wall[0] += 0.0005
        return [m for raw in self.tap.sent[n:] for m in (self.mav.parse_buffer(raw) or [])]

    def state(self, t: int, state: tuple[float, ...] = HOVER) -> bytes:
        return plantlink.encode_state(self.enc, time_usec=t, state=state, accel_enu=(0.0, 0.0, 0.0),
                                      gravity_mps2=9.81)

    def arm(self) -> None:
        self._gcs(self.gcs_mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0,
                                                   0))

    def _gcs(self, msg: Any) -> None:
        data = msg.pack(self.gcs_mav)
        link = self.fc.gcs
        link.udp.sock.close()
        inbox = [(data, ("127.0.0.1", 45998))]

        class Inbox(Tap):
            def recvfrom(self, _n: int) -> tuple[bytes, Any]:
                if not inbox:
                    raise BlockingIOError
                return inbox.pop(0)

        link.udp.sock = Inbox(link.udp.local)
        self.fc._read_gcs(link)

    def counters(self) -> dict[str, int]:
        return self.fc.stats()

    def close(self) -> None:
        self.fc.close()


@pytest.fixture
def fcn() -> Any:
    f = Fc()
    yield f
    f.close()


def controls(msgs: list[Any], t: int) -> Any:
    """The one HIL_ACTUATOR_CONTROLS among ``msgs``, for ``t``."""
    (m,) = [m for m in msgs if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
    assert m.time_usec == t and m.flags & plantlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
    return m


def test_each_datagram_class_is_answered_resent_counted_or_dropped(fcn: Fc) -> None:
    """Disarmed and then armed: a new state answered (zero controls disarmed, the armed flag and the cascade's
    controls armed, consecutive sequence numbers), a repeat answered with the cached bytes, a stale state, a
    flipped CRC byte, a cut datagram, trailing and leading garbage, a non-finite state, a
    GPS-bearing datagram, another sender, a time beyond T_MAX_US and simlink's restart; the exit counters."""
    t = 0
    seqs = []
    for _ in range(30):
        t += STEP_US
        m = controls(fcn.send(fcn.state(t)), t)
        assert list(m.controls[:4]) == [0.0] * 4 and not m.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        seqs.append(m.get_seq())
    assert seqs == [(seqs[0] + k) % 256 for k in range(30)]
    first = fcn.tap.sent[-1]
    assert fcn.send(fcn.state(t)) and fcn.tap.sent[-1] == first  # a repeat: the cached reply, byte for byte
    assert fcn.send(fcn.state(t - 3 * STEP_US)) == []  # stale
    bad = bytearray(fcn.state(t + STEP_US))
    bad[-10] ^= 0x40
    assert fcn.send(bytes(bad)) == []  # ODOMETRY's CRC fails
    assert fcn.send(fcn.state(t + STEP_US)[:-4]) == []  # cut short
    assert fcn.send(fcn.state(t + STEP_US, (math.nan,) * 12)) == []  # non-finite
    assert fcn.send(fcn.state(t + STEP_US), ("127.0.0.1", 1234)) == []  # another sender
    beyond = plantlink.encode_state(fcn.enc, time_usec=fx.T_MAX_US, state=HOVER, accel_enu=(0, 0, 0),
                                    gravity_mps2=9.81)
    assert fcn.send(beyond) == []
    t += STEP_US
    controls(fcn.send(fcn.state(t) + b"\x00garbage"), t)  # trailing garbage: the parser finds the state
    t += STEP_US
    controls(fcn.send(b"\x01\x02" + fcn.state(t)), t)  # leading garbage
    t += STEP_US
    gps = plantlink.encode_gps(fcn.enc, time_usec=t, fix_type=3, lat_deg=47.39, lon_deg=8.54, alt_m=490.0,
                               vel_ned_mps=(0.1, 0.0, 0.0), eph_cm=80, epv_cm=120, cog_cdeg=0, satellites=10)
    controls(fcn.send(fcn.state(t) + gps), t)
    ref = mavlink.MAVLink(None).parse_buffer(gps)[0]
    fix = fcn.fc.vehicle.gps
    assert (fix.time_usec, fix.lat, fix.lon, fix.alt, fix.satellites_visible) == (t, ref.lat, ref.lon, ref.alt, 10)
    c = fcn.counters()
    assert (c["states"], c["repeats"], c["stale"], c["bad_state"], c["foreign"]) == (33, 1, 1, 2, 1)
    assert (c["plant_bad_crc"], c["plant_truncated"]) == (1, 1) and c["plant_garbage_bytes"] >= 10
    # Armed (a hold on the ground at first, then the exchange's own ticks): the armed flag and the controls.
    fcn.arm()
    assert fcn.fc.vehicle.commander.armed
    for _ in range(20):
        t += STEP_US
        m = controls(fcn.send(fcn.state(t)), t)
        assert m.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert tuple(m.controls[:4]) == pytest.approx(fcn.fc.vehicle.cascade.controls, abs=1e-6)
    assert fcn.fc.vehicle.t_arm == t - 19 * STEP_US
    # simlink restarted (t = 0 after t > 0): a new time base, disarmed, answered.
    m = controls(fcn.send(fcn.state(0)), 0)
    assert not m.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and not fcn.fc.vehicle.commander.armed
    c = fcn.counters()
    assert (c["restarts"], c["states"]) == (1, 54)


def test_sim_of_wait_holds_a_state_until_a_sample_covers_it_or_the_script_is_silent(fcn: Fc) -> None:
    """SIM_OF_WAIT 1, armed in OFFBOARD: a state the newest sample is not stamped after is not answered (held); a sample
    stamped after it answers it at once (the reply for its time); a state held for COM_OF_LOSS_T of wall time
    is answered by the housekeeping, and the next states are not held until the script streams again."""
    mav = fcn.gcs_mav

    def sample(stamp_us: int) -> Any:
        return mav.set_position_target_local_ned_encode(stamp_us // 1000, 1, 1, 1, 0b0000_1111_1111_1000, 0.0, 0.0,
                                                        -1.0, 0, 0, 0, 0, 0, 0, 0, 0)

    t = 0
    for _ in range(50):
        t += STEP_US
        controls(fcn.send(fcn.state(t)), t)
    int_one = np.frombuffer(np.int32(1).tobytes(), dtype=np.float32)[0]
    fcn._gcs(mav.param_set_encode(1, 1, b"SIM_OF_WAIT", float(int_one), mavlink.MAV_PARAM_TYPE_INT32))
    assert fcn.fc.vehicle.of_wait
    stamp = t + 100_000
    fcn._gcs(sample(stamp))
    fcn._gcs(mav.set_mode_encode(1, 1, px4_custom_mode(*OFFBOARD)))
    fcn.arm()
    assert fcn.fc.vehicle.commander.offboard and fcn.fc.vehicle.commander.armed
    while t + STEP_US < stamp:  # before the sample's stamp: answered
        t += STEP_US
        controls(fcn.send(fcn.state(t)), t)
    t += STEP_US
    assert fcn.send(fcn.state(t)) == [] and fcn.fc.plant_side.held is not None  # at it: held
    n = len(fcn.tap.sent)
    stamp = t + 40_000
    fcn._gcs(sample(stamp))  # the stream covers t: the held state's reply goes out
    assert fcn.fc.plant_side.held is None
    controls([m for raw in fcn.tap.sent[n:] for m in fcn.mav.parse_buffer(raw) or []], t)
    while t + STEP_US < stamp:
        t += STEP_US
        controls(fcn.send(fcn.state(t)), t)
    t += STEP_US
    assert fcn.send(fcn.state(t)) == []  # held again; the script is silent
    fcn.wall[0] += fcn.fc.vehicle.params["COM_OF_LOSS_T"]
    n = len(fcn.tap.sent)
    fcn.fc._housekeeping(fcn.wall[0])
    controls([m for raw in fcn.tap.sent[n:] for m in fcn.mav.parse_buffer(raw) or []], t)
    t += STEP_US
    controls(fcn.send(fcn.state(t)), t)  # not held while the script stays silent
    assert fcn.counters()["held_states"] == 2


def random_datagrams(rng: np.random.Generator, enc: Encoder, t0: int, count: int) -> list[bytes]:
    """simlink's datagrams with random numbers: ODOMETRY payloads cut by MAVLink 2's truncation (zeros at its
    end), NaN fields, a failed odometry's quality."""
    out = []
    for k in range(count):
        fields = list(rng.normal(0.0, [0.1, 10.0, 1e4][k % 3], 24))
        if k % 5 == 0:
            fields[11 + k % 13:24] = [0.0] * (13 - k % 13)
        if k % 9 == 0:
            fields[int(rng.integers(24))] = math.nan
        out.append(plantlink.encode_state_fields(enc, t0 + k * STEP_US, tuple(fields), bool(k % 2)))
    return out


def damaged(rng: np.random.Generator, good: bytes, k: int) -> bytes:
    data = bytearray(good)
    kind = k % 8
    e1 = 12 + data[1]
    if kind == 0:  # a flipped bit in either payload (that frame's CRC fails)
        at = int(rng.integers(10, 10 + data[1])) if rng.integers(2) else int(rng.integers(e1 + 10, len(data) - 2))
        data[at] ^= 1 << int(rng.integers(8))
    elif kind == 1:  # cut short
        del data[int(rng.integers(1, len(data))):]
    elif kind == 2:  # trailing garbage
        data += bytes(rng.integers(0, 256, int(rng.integers(1, 20)), dtype=np.uint8))
    elif kind == 3:  # leading garbage (no magic byte in it: where a parser resyncs after one is its own choice)
        data[:0] = bytes(rng.integers(0, 0xFE, int(rng.integers(1, 5)), dtype=np.uint8)).replace(b"\xfd", b"\x00")
    elif kind == 4:  # the "signed" incompat flag on ODOMETRY (its CRC then wrong too)
        data[e1 + 2] = 1
    elif kind == 5:  # the two frames swapped
        data = data[e1:] + data[:e1]
    elif kind == 6:  # only one of them
        data = data[:e1] if rng.integers(2) else data[e1:]
    else:  # the state twice
        data += data[e1:]
    return bytes(data)


ODOMETRY_FLOATS = ("x", "y", "z", "vx", "vy", "vz", "rollspeed", "pitchspeed", "yawspeed")


def expect(fcn: Fc, datagram: bytes, last: int) -> tuple[list[tuple[int, Any]], int]:
    """What the protocol says fc does with ``datagram`` after answering ``last``, by pymavlink's decode of it:
    each ODOMETRY with a later time and a finite state is a new state (answered), one at ``last`` a repeat."""
    ref = mavlink.MAVLink(None)
    ref.robust_parsing = True
    out = []
    for m in ref.parse_buffer(datagram) or []:
        if m.get_type() != "ODOMETRY":
            continue
        if m.time_usec == last:
            out.append((last, None))
            continue
        if m.time_usec < last:
            continue
        st = frames.paper_state_from_ned(m.x, m.y, m.z, tuple(m.q), m.vx, m.vy, m.vz, m.rollspeed, m.pitchspeed,
                                         m.yawspeed)
        if all(math.isfinite(x) for part in st for x in part):
            out.append((m.time_usec, m))
            last = m.time_usec
    return out, last


def test_the_state_fc_takes_is_the_odometry_pymavlink_decodes_on_simlinks_and_damaged_datagrams(fcn: Fc) -> None:
    """400 of simlink's datagrams with random numbers and 1200 damaged copies (a flipped payload bit, cut, trailing
    or leading garbage, ODOMETRY flagged signed, the frames swapped, one frame alone, the state twice): fc answers
    exactly the new states pymavlink finds in the bytes (the reply's time), resends the cached reply to a repeat,
    and the state it then holds is that ODOMETRY: its fields, its quality, and the paper-frame state made of them."""
    rng = np.random.default_rng(11)
    v = fcn.fc.vehicle
    last = -1
    t0 = STEP_US
    goods = random_datagrams(rng, fcn.enc, t0, 400)
    answered = 0
    for k in range(1600):
        good = goods[k % 400]
        if k >= 400:  # the damaged copies: re-stamped after the last answered state
            e1 = 12 + good[1]
            fields = plantlink_fields(good, e1)
            good = plantlink.encode_state_fields(fcn.enc, last + STEP_US, fields, bool(k % 2))
            good = damaged(rng, good, k)
        want, last_after = expect(fcn, good, last)
        msgs = fcn.send(good)
        got = [m.time_usec for m in msgs if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
        assert got == [t for t, _ in want], (k, got, want)
        new = [m for _, m in want if m is not None]
        if new:
            ref = new[-1]
            odo = v.odo
            assert [getattr(odo, name) for name in ODOMETRY_FLOATS] == [getattr(ref, name) for name in ODOMETRY_FLOATS]
            assert list(odo.q) == list(ref.q) and odo.quality == ref.quality and odo.time_usec == ref.time_usec
            st = frames.paper_state_from_ned(ref.x, ref.y, ref.z, tuple(ref.q), ref.vx, ref.vy, ref.vz,
                                             ref.rollspeed, ref.pitchspeed, ref.yawspeed)
            assert (v.st.pos, v.st.vel, v.st.att, v.st.euler_rates) == st
            answered += len(new)
        last = last_after
    assert answered > 1000 and fcn.counters()["states"] == answered


def plantlink_fields(datagram: bytes, e1: int) -> tuple[float, ...]:
    """The 24 numbers ``plantlink.encode_state_fields`` made ``datagram`` of (pymavlink's decode)."""
    sensor, odo = mavlink.MAVLink(None).parse_buffer(datagram)
    return (sensor.xacc, sensor.yacc, sensor.zacc, sensor.xgyro, sensor.ygyro, sensor.zgyro, sensor.xmag,
            sensor.ymag, sensor.zmag, sensor.abs_pressure, sensor.pressure_alt, odo.x, odo.y, odo.z, *odo.q,
            odo.vx, odo.vy, odo.vz, odo.rollspeed, odo.pitchspeed, odo.yawspeed)


def test_a_longer_odometry_from_a_newer_sender_is_taken_through_the_parser(fcn: Fc) -> None:
    """An ODOMETRY payload one extension byte longer than fc's definition (a newer dialect): not a plain state
    datagram, so the parser's; the ODOMETRY frame it finds is the state, answered."""
    sensor = plantlink.encode_state_fields(fcn.enc, 2000, (0.0,) * 11 + (1.0, 2.0, 3.0, 1.0) + (0.0,) * 9)
    e1 = 12 + sensor[1]
    layout = get_layout(MSG_ID_ODOMETRY)
    payload = bytes(sensor[e1 + 10:e1 + 10 + sensor[e1 + 1]]).ljust(plantlink.ODOMETRY_SIZE, b"\x00") + b"\x07"
    longer = fcn.enc._frame(layout.frame_key, payload)
    controls(fcn.send(sensor[:e1] + longer), 2000)
    assert (fcn.fc.vehicle.odo.x, fcn.fc.vehicle.odo.y, fcn.fc.vehicle.odo.z) == (1.0, 2.0, 3.0)


def test_land_step_is_the_land_detectors_arithmetic() -> None:
    det = LandDetector(contact_s=0.01, landed_s=0.015)
    det.reset(AIRBORNE)
    states = []
    for k in range(40):
        thrust = 1.0 if k < 30 else 9.0
        states.append(det.update(k * 1000, thrust, 9.81, (0.0, 0.0, 0.0)))
    assert states[:10] == [AIRBORNE] * 10 and states[10] != AIRBORNE and LANDED in states[:30]
    assert states[30:] == [AIRBORNE] * 10  # a thrust no longer low leaves LANDED
    assert land_step(AIRBORNE, -1, 5, 0.0, 9.81, 0.0, 0.0, 1.0, False, 0.3, 0.25, 0.5, 0.35, 1.0) == (AIRBORNE, -1)


def test_kernel_classifies_each_datagram_and_changes_nothing_it_should_not() -> None:
    """The kernel alone: what is not a plain state datagram is the parser's with the record unchanged; a repeat,
    a stale time, a restart and a non-finite state each its code (repeats, stale and bad states counted); a
    state the record leaves to Python's tick is decoded into it; a disarmed state answered with zero controls."""
    fx.warm_up()
    arena = fx.new_arena()
    u8, state = fx.buffers_of(arena), fx.record_of(arena)
    enc = Encoder(1, 200)

    def gram(t: int, st: tuple[float, ...] = HOVER) -> bytes:
        return plantlink.encode_state(enc, time_usec=t, state=st, accel_enu=(0, 0, 0), gravity_mps2=9.81)

    def run(data: bytes) -> int:
        u8[:len(data)] = np.frombuffer(data, dtype=np.uint8)
        return fx.exchange(arena, len(data))

    good = gram(10_000)
    assert run(good) == fx.GENERAL  # no state answered yet: the core's first tick
    r = state[0]
    assert r["kept_t"] == 10_000 and r["states"] == 1 and r["last_t"] == -1
    assert tuple(r["meas"][:3]) == pytest.approx((0.0, 0.0, 1.0), abs=1e-7) and r["meas"][8] == pytest.approx(0.3)
    state["plant_up"] = True
    state["last_t"] = 8000
    state["due_us"] = 1 << 40
    before = state.copy()
    for bad in (good[:-1], good + b"\x00", good[:5] + bytes([good[5] ^ 1]) + good[6:], bytes([0xFE]) + good[1:]):
        assert run(bad) == fx.PARSE
        assert state.tobytes() == before.tobytes()
    ret = run(good)
    assert ret >= 0 and ret >> 12 == 10_000 and ret & fx.LOGGED and not ret & (fx.ARMED | fx.DUE)
    reply = bytes(u8[fx.U8_OUT:fx.U8_OUT + ((ret >> 4) & 0xFF)])
    assert reply == plantlink.encode_controls(Encoder(0, 0, seq=0), time_usec=10_000, controls=ZERO_CONTROLS,
                                              armed=False)
    assert run(good) == fx.AGAIN and r["repeats"] == 1
    assert run(gram(9000)) == fx.OLD and r["stale"] == 1
    assert run(gram(0)) == fx.RESTARTED
    assert run(gram(12_000, (math.nan,) * 12)) == fx.BAD and r["bad_state"] == 1
    assert (r["states"], r["fast"], r["last_t"]) == (2, 1, 10_000)
