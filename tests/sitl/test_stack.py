"""The whole stack: simlink and fc as real processes over real UDP, this test as the GCS over MAVLink."""

from __future__ import annotations

import functools
import itertools
import re
import signal
from pathlib import Path

import numpy as np
import pytest
from stack_helpers import fly_both

from gcs_scripts.experiments.campaign.batch import resolve_world
from gcs_scripts.experiments.cases import load_cases
from gcs_scripts.experiments.inprocess import run_case
from gcs_scripts.experiments.metrics import METRICS
from gcs_scripts.experiments.sitl_flight import fly_case_sitl
from gcs_scripts.experiments.trace import Trace
from gcs_scripts.station.client import Vehicle
from gcs_scripts.station.launch import Stack
from gcs_scripts.station.zygote import Zygote
from simlink.world.config import load_world
from sitl_common.mcaplog import is_complete, read_messages

pytestmark = pytest.mark.sitl


@functools.cache
def _reference(case: str, controller: str) -> dict[str, float]:
    trace = run_case(load_cases(), case, controller=controller)
    assert trace is not None
    return METRICS[case](trace)


# How far a SITL metric may sit from the in-process one on the paper's world, by the metric's unit. Measured
# (step, z_gust and helix, both controllers): lengths 1.4e-6 m at most (the plant link's float32), times one
# physics step (1 ms: a threshold crossed one row apart), percentages 0, tilt 2.8e-5 deg, thrust 8.3e-6 m/s^2,
# the observer's error 6 s into the gust 1.3e-4 (one sample of an error of 2-3e-4, float32 measurement noise
# through the observer's gains). Each bound is about 3x the measured value.
AGREEMENT = (("_m", 5e-6), ("_s", 1e-3 + 1e-9), ("_pct", 1e-9), ("_deg", 1e-4), ("_mps2", 3e-5),
             ("eso_error_at_6s", 5e-4))


def _assert_agrees(sitl: dict[str, float], ref: dict[str, float]) -> None:
    for key, value in ref.items():
        tol = next(t for suffix, t in AGREEMENT if key.endswith(suffix))
        assert abs(sitl[key] - value) <= tol, (key, sitl[key], value, tol)


def test_step_case_through_the_stack(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    book = load_cases()
    pd = METRICS["step"](fly_case_sitl(book, "step", controller="pd", flight_dir=tmp_path / "pd", zygote=sitl_zygote))
    eso = METRICS["step"](fly_case_sitl(book, "step", controller="pd_eso", flight_dir=tmp_path / "eso",
                                        zygote=sitl_zygote))
    for m in (pd, eso):
        assert m["settle_5pct_s"] <= 3.0
        assert m["overshoot_pct"] <= 0.5
    assert eso["steady_error_m"] <= 0.005
    assert eso["path_deviation_m"] <= 0.10
    _assert_agrees(pd, _reference("step", "pd"))
    _assert_agrees(eso, _reference("step", "pd_eso"))
    # Every log is complete after the processes were stopped with SIGTERM: one /sim/state and one /fc/tick per
    # lockstep exchange (500 Hz), the same instants in both, none missing from the first to the last.
    flight = tmp_path / "eso"
    for name in ("sim.mcap", "fc.mcap", "gcs.mcap"):
        assert is_complete(flight / name), name
    sim_t = [r["t_us"] for _, _, r in read_messages(flight / "sim.mcap", topics=["/sim/state"])]
    fc_t = [r["t_us"] for _, _, r in read_messages(flight / "fc.mcap", topics=["/fc/tick"])]
    assert sim_t[0] == 0 and all(b - a == 2000 for a, b in itertools.pairwise(sim_t))
    assert fc_t == sim_t[:len(fc_t)] and len(sim_t) - len(fc_t) <= 1  # simlink may have sent one state more
    case_s = book.cases["step"].duration_s
    assert sim_t[-1] >= case_s * 1e6
    # The GCS's log: the vehicle's position telemetry over the whole flight, in order.
    lpos = [r["time_boot_ms"]
            for _, _, r in read_messages(flight / "gcs.mcap", topics=["/mavlink/LOCAL_POSITION_NED"])]
    assert lpos == sorted(lpos) and lpos[-1] - lpos[0] >= case_s * 1000 * 0.99


def test_z_gust_case_through_the_stack(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    book = load_cases()
    pd = METRICS["z_gust"](fly_case_sitl(book, "z_gust", controller="pd", flight_dir=tmp_path / "pd",
                                         zygote=sitl_zygote))
    eso = METRICS["z_gust"](fly_case_sitl(book, "z_gust", controller="pd_eso", flight_dir=tmp_path / "eso",
                                          zygote=sitl_zygote))
    assert pd["peak_z_m"] >= 10.5
    assert eso["peak_deviation_m"] <= 0.03
    assert eso["eso_90pct_s"] <= 0.15
    assert pd["peak_deviation_m"] >= 10.0 * eso["peak_deviation_m"]
    _assert_agrees(pd, _reference("z_gust", "pd"))
    _assert_agrees(eso, _reference("z_gust", "pd_eso"))


EVERY_MODEL_ON = Path(__file__).parent.parent / "data" / "every_model_on.yaml"
# Attitude gains the lagged motors of that world can carry (the paper's wn = 100 rad/s rings with tau = 25 ms).
SOFT_ATTITUDE = {"attitude": {"kp": [900.0, 900.0, 5.0], "kd": [42.0, 42.0, 5.0]}}


def _released_states(flight_dir: Path) -> list[tuple[int, tuple[float, ...]]]:
    fc_ticks = [r for _, _, r in read_messages(flight_dir / "fc.mcap", topics=["/fc/tick"]) if r["armed"]]
    t_arm = min(r["t_us"] for r in fc_ticks)
    return [(r["t_us"] - t_arm, (*r["state"], *r["meas"], *r["wind"], r["dropped"]))
            for _, _, r in read_messages(flight_dir / "sim.mcap", topics=["/sim/state"]) if r["t_us"] >= t_arm]


@pytest.mark.serial  # pinned (simlink and fc on one CPU of two) against placed by the kernel
def test_lockstep_runs_are_bit_identical_at_any_speed(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    """At --speed max with simlink and fc sharing a CPU, and at --speed 4 placed by the kernel (busy-polling),
    with every world model on (noise, bias walks, delay, dropouts, motor lag and rate limit, Dryden wind, rotor
    drag, mismatch, compute delay): the same true trajectory, measurements, wind and dropouts."""
    book = load_cases(overrides={"cases": {"z_gust": {"duration_s": 6.0}}})
    world = load_world(EVERY_MODEL_ON)
    for name, speed, pin in (("fast", "max", True), ("slow", "4", False)):
        fly_case_sitl(book, "z_gust", controller="pd_eso", flight_dir=tmp_path / name, speed=speed, pin=pin,
                      world=world, fc_overrides=SOFT_ATTITUDE, zygote=sitl_zygote)
    fast, slow = _released_states(tmp_path / "fast"), _released_states(tmp_path / "slow")
    n = min(len(fast), len(slow))
    assert n >= 2900  # 6 s of case time at 500 exchanges per second
    assert fast[:n] == slow[:n]  # exact float equality: the same plant trajectory bit for bit
    assert sum(row[-1] for _, row in fast[:n]) > 50  # dropouts happened (5 % of ~3000)
    assert len({row[-2] for _, row in fast[:n]}) > 1000  # the wind is turbulent


def test_every_world_model_flies_the_same_in_process_and_through_sitl(tmp_path: Path,
                                                                      sitl_zygote: Zygote | None) -> None:
    """The in-process runner and the SITL stack draw the same noise and wind and take the same dropouts: z_gust
    with every model on gives the same metrics and the same true trajectory (up to the plant link's float32:
    measured 2.4e-8 m on the peaks, 4.6e-8 m on the state; the observer's error 1 s into the gust, one noisy
    sample, to 1e-4 of its value)."""
    book = load_cases(overrides={"cases": {"z_gust": {"duration_s": 6.0}}})
    world = load_world(EVERY_MODEL_ON)
    sitl, ref = fly_both(book, "z_gust", controller="pd", flight_dir=tmp_path / "pd", world=world,
                         fc_overrides=SOFT_ATTITUDE, zygote=sitl_zygote)
    m, r = METRICS["z_gust"](sitl), METRICS["z_gust"](ref)
    assert m["peak_deviation_m"] == pytest.approx(r["peak_deviation_m"], abs=1e-6)
    assert m["peak_z_m"] == pytest.approx(r["peak_z_m"], abs=1e-6)
    assert m["eso_error_at_6s"] == pytest.approx(r["eso_error_at_6s"], rel=1e-3)  # the same tick sampled
    steps = ref.state[::2][: len(sitl.t_s)]  # in-process rows per physics step, SITL per exchange
    assert len(sitl.t_s) == len(steps)
    assert abs(sitl.state[:, :3] - steps[:, :3]).max() < 1e-6  # the link's float32 measurement: 4.6e-8 m
    assert 0.2 < r["peak_deviation_m"] < 1.0  # the gust and the wind act: a real flight, not a flat line


def test_the_realistic_helix_flies_the_same_in_process_and_through_sitl(tmp_path: Path,
                                                                        sitl_zygote: Zygote | None) -> None:
    """The realistic world with the recommended configuration on the helix: the reference streamed at 50 Hz in
    float32 and interpolated by fc, the attitude feed-forward differencing it, noise, wind, delays and lagged
    motors. Through the stack the flight is the in-process one up to the links' float32: the same state to
    1e-4 m over 3 s."""
    book = load_cases(overrides={"cases": {"helix": {"duration_s": 3.0}}})
    world = load_world("realistic")
    sitl = fly_case_sitl(book, "helix", controller="pd_eso_robust", flight_dir=tmp_path / "robust", world=world,
                         zygote=sitl_zygote)
    ref = run_case(book, "helix", controller="pd_eso_robust", world=world)
    assert ref is not None
    assert sitl.t_s[-1] == ref.t_s[-1] == 3.0  # the SITL trace ends with the case, as the in-process one does
    steps = ref.state[::2]  # in-process rows per physics step, SITL per exchange
    assert len(sitl.t_s) == len(steps) == 1501
    assert abs(sitl.state[:, :3] - steps[:, :3]).max() < 1e-4
    assert abs(sitl.state[:, 3:6] - steps[:, 3:6]).max() < 1e-3  # attitude (rad)
    def error_at_1s(trace: Trace) -> float:  # the helix metric (its 5-10 s window is beyond this flight)
        return float(np.interp(1.0, trace.t_s, np.linalg.norm(trace.pos - trace.ref_pos, axis=1)))

    assert error_at_1s(sitl) == pytest.approx(error_at_1s(ref), abs=1e-4)
    assert 0.1 < error_at_1s(ref) < 1.0  # a real start: the vehicle still catching up with the helix


def test_the_tuned_controller_with_its_hover_thrust_estimate_flies_the_same_through_sitl(
        tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    """``pd_eso_tuned`` (PX4's hover thrust estimator and the trajectory's rate and tilt acceleration fed forward)
    on the realistic helix, the vehicle 1.3x its model's mass: through the stack the flight is the in-process one
    up to the links' float32 (1e-4 m over 4 s; measured 2.3e-5 m), and the estimate acts in it: the flight with it
    off is the same for the 2 s before it is valid, and tens of centimetres apart after."""
    book = load_cases(overrides={"cases": {"helix": {"duration_s": 4.0}}})
    world = resolve_world("realistic", overrides={"mismatch": {"mass_scale": 1.3}})
    sitl, ref = fly_both(book, "helix", controller="pd_eso_tuned", flight_dir=tmp_path / "tuned", world=world,
                         fc_overrides=None, zygote=sitl_zygote)
    steps = ref.state[::2]  # in-process rows per physics step, SITL per exchange
    assert len(sitl.t_s) == len(steps) == 2001
    assert abs(sitl.state[:, :3] - steps[:, :3]).max() < 1e-4
    off = run_case(book, "helix", controller="pd_eso_tuned", world=world,
                   fc_overrides={"hover_thrust": {"enabled": False}})
    assert off is not None
    valid = ref.t_s >= 2.0  # PX4: the estimate is used once valid for 2 s
    assert abs(ref.pos[~valid] - off.pos[~valid]).max() == 0.0  # before: the same flight to the bit
    assert abs(ref.pos[valid] - off.pos[valid]).max() > 0.05  # after: the thrust scale flew (measured 0.30 m)


def _wait_statustext(vehicle: Vehicle, text: str, timeout_s: float) -> None:
    vehicle.wait_for(lambda m: m.get_type() == "STATUSTEXT" and text in m.text.lower(), timeout_s=timeout_s,
                     what=f"STATUSTEXT containing {text!r}")


def test_killing_simlink_leaves_fc_alive_and_reporting(sitl_vehicle: Vehicle) -> None:
    stack: Stack = sitl_vehicle.stack  # type: ignore[attr-defined]
    vehicle = sitl_vehicle
    vehicle.arm()
    assert stack.sim is not None and stack.fc is not None
    stack.sim.proc.send_signal(signal.SIGKILL)
    stack.sim.proc.wait(timeout=10)
    _wait_statustext(vehicle, "plant link lost", timeout_s=15.0)
    vehicle.wait_heartbeat(timeout_s=5.0)  # fc keeps its heartbeat going on the wall clock
    assert stack.fc.proc.poll() is None


def test_killing_fc_leaves_simlink_alive_and_reporting(sitl_vehicle: Vehicle) -> None:
    stack: Stack = sitl_vehicle.stack  # type: ignore[attr-defined]
    assert stack.sim is not None and stack.fc is not None
    stack.fc.proc.send_signal(signal.SIGKILL)
    stack.fc.proc.wait(timeout=10)
    stack.sim.wait_line(re.compile(r"not responding"), timeout_s=15.0)
    assert stack.sim.proc.poll() is None


HELIX_RMS_M = {"pd": 0.019654, "pd_eso": 0.016055}  # rms_error_5_10s_m through the stack, measured


def test_helix_case_through_the_stack(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    """The setpoint stream matters here: 50 Hz samples, propagated by fc with their feed-forward."""
    book = load_cases()
    for ctrl in ("pd", "pd_eso"):
        m = METRICS["helix"](fly_case_sitl(book, "helix", controller=ctrl, flight_dir=tmp_path / ctrl,
                                           zygote=sitl_zygote))
        ref = _reference("helix", ctrl)
        assert m["error_at_1s_m"] <= 0.20
        # Measured: 0.016055 m with the ESO, 0.019654 m PD alone (in-process 0.016054 / 0.019653): held to that
        # plus 1 mm (the flight is deterministic under SIM_OF_WAIT; the millimetre is room for a deliberate
        # change of the controllers, not for noise), inside the paper's 0.020 / 0.025 m.
        assert m["rms_error_5_10s_m"] <= HELIX_RMS_M[ctrl] + 0.001
        assert m["steady_tilt_deg"] == pytest.approx(42.6, abs=1.5)
        _assert_agrees(m, ref)
