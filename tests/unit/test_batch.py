"""The in-process closed loop (gcs_scripts.experiments.campaign.batch; run_case is it with one run) against independent
references: closed forms, the disturbance and trajectory objects themselves, a hand-computed divergence stop,
and determinism for a given seed."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest
from reference.closed_forms import hover_thrust_mps2
from reference.jitcheck import same

from gcs_scripts.experiments.campaign import batch
from gcs_scripts.experiments.campaign.batch import BatchRun, UnsupportedRunError, final_states, fly_batch, supported
from gcs_scripts.experiments.cases import PAPER_CASES, PAPER_CONTROLLERS, load_cases
from gcs_scripts.experiments.inprocess import DivergedError, run_case
from simlink.disturbance import Disturbance
from simlink.plant import VehicleParams
from simlink.world.config import load_world, world_names, world_params

MISMATCH = {"vehicle": {"mass_kg": 1.25, "inertia_x_kgm2": 0.026, "inertia_z_kgm2": 0.04}}
# A case beside the paper's: every disturbance shape overlapping on several channels.
EXTRA_CASES = {
    "cases": {
        "all_shapes": {
            "duration_s": 2.5, "gains": "case_II", "initial_position_m": [0.0, 1.0, 0.0],
            "trajectory": {"kind": "helix", "radius_m": 1.0, "omega_radps": 3.0, "climb_mps": 1.0},
            "disturbance": [
                {"kind": "pulse", "channel": "x", "start_s": 0.3, "end_s": 0.9, "amplitude": 1.5},
                {"kind": "half_sine", "channel": "yaw", "start_s": 0.5, "end_s": 1.7, "amplitude": 2.0},
                {"kind": "one_minus_cosine", "channel": "z", "start_s": 0.2, "end_s": 1.1, "amplitude": -2.0},
                {"kind": "sinusoid", "channel": "z", "start_s": 1.0, "end_s": 2.2, "amplitude": 1.0,
                 "frequency_hz": 3.0, "phase_rad": 0.4},
                {"kind": "sinusoid", "channel": "roll", "start_s": 0.0, "end_s": 2.5, "amplitude": 0.5,
                 "frequency_hz": 7.0},
            ],
        },
        # hovering where it starts, nothing acting: the loop's equilibrium
        "hover": {"duration_s": 10.0, "gains": "case_I", "initial_position_m": [1.0, -2.0, 3.0],
                  "trajectory": {"kind": "hold", "position_m": [1.0, -2.0, 3.0], "yaw_deg": 0.0}},
    }
}
# Every world model at once, beyond what the named worlds use: bias, bias walk, dropouts, a rate limit on the
# motor lag, a longer compute delay, rotor drag on z, mismatch of drag; and a steady wind without turbulence.
EVERYTHING = {
    "seed": 99,
    "sensors": {"position": {"noise_sigma": [0.004, 0.004, 0.008], "bias": [0.01, -0.02, 0.005],
                             "bias_walk_sigma": [0.001, 0.001, 0.002]},
                "velocity": {"noise_sigma": [0.02, 0.02, 0.02]},
                "attitude": {"noise_sigma": [0.002, 0.002, 0.002], "bias": [0.001, 0.0, -0.001]},
                "rates": {"noise_sigma": [0.02, 0.02, 0.02], "bias_walk_sigma": [0.001, 0.001, 0.001]},
                "delay_steps": 3, "dropout_prob": 0.05},
    "actuators": {"tau_s": [0.02, 0.01, 0.01, 0.03], "rate_limit_per_s": [40.0, 200.0, 200.0, 100.0]},
    "wind": {"mean_mps": [3.0, -4.0, 0.5], "turbulence": "moderate", "altitude_m": 20.0},
    "aero": {"rotor_drag_xy_kgps": 0.15, "rotor_drag_z_kgps": 0.05},
    "mismatch": {"mass_scale": 0.9, "inertia_scale": 1.2, "drag_scale": 2.0},
    "compute_delay_exchanges": 3,
}
STEADY_WIND = {"wind": {"mean_mps": [2.0, 1.0, 0.0]}, "actuators": {"tau_s": [0.02, 0.02, 0.02, 0.02]}}


def _assert_traces_equal(ref, got, label: str) -> None:
    for field in ref.__dataclass_fields__:
        a, b = getattr(ref, field), getattr(got, field)
        assert a.shape == b.shape, (label, field)
        assert np.array_equal(a, b), (label, field, float(np.max(np.abs(a - b))))


def test_hovering_at_its_setpoint_the_vehicle_settles_where_the_closed_form_puts_it() -> None:
    """The equilibrium in closed form, in the ideal world: nothing moves sideways or turns; in z the actuator's
    tanh delivers ``u_M tanh(U1)``, so PD alone settles where ``-kp (z - z_ref) + g`` is the hover thrust
    (``u_M artanh(g / u_M)``): ``z_ref - (hover - g) / kp``; PD+ESO estimates the deficit and settles on the
    setpoint; both then command the hover thrust."""
    book = load_cases(overrides=EXTRA_CASES)
    hover, g = hover_thrust_mps2(VehicleParams()), VehicleParams().gravity_mps2
    kp_z = book.gain_sets["case_I"].kp[2]
    for controller, z_end in (("pd", 3.0 - (hover - g) / kp_z), ("pd_eso", 3.0)):
        trace = run_case(book, "hover", controller=controller)
        assert trace.state.shape == (10001, 12)
        assert np.all(trace.state[:, 0] == 1.0) and np.all(trace.state[:, 1] == -2.0), controller
        assert not np.any(trace.state[:, [3, 4, 5, 6, 7, 9, 10, 11]]), controller
        assert trace.state[-1, 2] == pytest.approx(z_end, abs=1e-5), controller
        assert trace.u_cmd[-1, 0] == pytest.approx(hover, rel=1e-6), controller
        assert not np.any(trace.u_cmd[:, 1:]), controller


def test_the_injected_disturbance_is_the_cases_disturbance_at_every_physics_step() -> None:
    """Every shape, overlapping on several channels, at other physics and exchange rates too: the recorded
    injected disturbance is ``simlink.disturbance.Disturbance(t)`` of the case at each step's time, and the
    state moves off the undisturbed flight once the first window opens (0.0 s: the roll sinusoid)."""
    book = load_cases(overrides=EXTRA_CASES)
    case = book.cases["all_shapes"]
    quiet = {"disturbance": []}
    runs = [BatchRun("all_shapes", "pd_eso"),
            BatchRun("all_shapes", "pd", sim_overrides={"physics": {"rate_hz": 2000}}),
            BatchRun("all_shapes", "pd_eso", scenario_overrides={"duration_s": 1.2345},
                     sim_overrides={"physics": {"rate_hz": 800}, "link": {"exchange_hz": 400}}),
            BatchRun("all_shapes", "pd_eso", scenario_overrides=quiet)]
    traces = fly_batch(book, runs)
    d = Disturbance(case.disturbance)
    for run, trace in zip(runs[:3], traces[:3], strict=True):
        h = float(trace.t_s[1])
        steps = _steps_per_exchange(run)
        period_s = steps * h
        # each step's time as the world takes it: its exchange's start (case time in us) plus 2 k h / 2
        times = [(k // steps) * round(period_s * 1e6) * 1e-6 + 2 * (k % steps) * (0.5 * h)
                 for k in range(trace.t_s.shape[0] - 1)]
        times.append(times[-steps] + 2 * steps * (0.5 * h))  # the last exchange's end
        assert np.allclose(times, trace.t_s, rtol=0, atol=1e-12)
        assert np.array_equal(trace.d_inj, np.array([d(t) for t in times])), run
    assert traces[1].state.shape == (5001, 12)  # 2.5 s at 2 kHz, plus the final sample
    assert traces[2].state.shape == (989, 12)  # 1.2345 s: 494 exchanges of 2 steps at 800 Hz, plus one
    assert not np.any(traces[3].d_inj)
    assert np.array_equal(traces[0].state[0], traces[3].state[0])
    assert not np.array_equal(traces[0].state[1:3], traces[3].state[1:3])


def _steps_per_exchange(run: BatchRun) -> int:
    sim = run.sim_overrides or {}
    return sim.get("physics", {}).get("rate_hz", 1000) // sim.get("link", {}).get("exchange_hz", 500)


def test_every_paper_case_meets_its_reference_within_the_papers_tolerance() -> None:
    """The paper's five cases with both controllers in one call: each trace follows its trajectory (the trace's
    reference is the trajectory object's own ``reference_at``), ends near it, and PD+ESO tracks at least as well
    as PD; a plant heavier than fc's model flies another flight."""
    book = load_cases()
    runs = [BatchRun(case, controller) for case in PAPER_CASES for controller in PAPER_CONTROLLERS]
    runs.append(BatchRun("z_gust", "pd_eso", sim_overrides=MISMATCH))
    traces = fly_batch(book, runs)
    for run, trace in zip(runs, traces, strict=True):
        ref_pos, _ = book.cases[run.name].trajectory.reference_at(trace.t_s)
        assert np.array_equal(trace.ref_pos, ref_pos), run
        assert np.all(np.isfinite(trace.state)), run
        assert np.linalg.norm(trace.state[-1, 0:3] - ref_pos[-1]) < 0.1, run
    for i in range(0, 2 * len(PAPER_CASES), 2):
        pd, eso = traces[i], traces[i + 1]
        rms = [float(np.sqrt(np.mean(np.sum((t.state[:, 0:3] - t.ref_pos) ** 2, axis=1)))) for t in (pd, eso)]
        assert rms[1] <= rms[0] * 1.001, (runs[i].name, rms)
    nominal, mismatched = traces[PAPER_CASES.index("z_gust") * 2 + 1], traces[-1]
    assert np.max(np.abs(nominal.pos[:, 2] - mismatched.pos[:, 2])) > 1e-4


def test_threads_chunks_and_recording_do_not_change_a_flight() -> None:
    book = load_cases(overrides=EXTRA_CASES)
    runs = [BatchRun("all_shapes", c, sim_overrides={"vehicle": {"mass_kg": m}}, world="realistic", seed=3)
            for c in PAPER_CONTROLLERS for m in (0.9, 1.06, 1.2)]
    serial = final_states(book, runs)
    assert np.array_equal(final_states(book, runs, parallel=True), serial)
    assert np.array_equal(final_states(book, runs, chunk=2), serial)
    recorded = fly_batch(book, runs)
    assert np.array_equal(np.array([t.state[-1] for t in recorded]), serial)  # the recorded flight's last state
    for got, ref in zip(fly_batch(book, runs, parallel=True, chunk=4), recorded, strict=True):
        _assert_traces_equal(ref, got, "threads")
    assert len({tuple(row) for row in serial.round(6)}) == len(runs)  # six different flights


@pytest.mark.parametrize("world", ["ideal", "mocap", "rtk", "realistic", "everything", "steady_wind"])
def test_every_world_flies_the_same_flight_for_a_seed_and_another_for_another(world: str) -> None:
    """The named worlds, one with every model on and one with a steady wind, both controllers: flown twice, the
    same flight bit for bit (the noise, wind and dropouts are the seed's); another seed, another flight where the
    world draws anything; the run's ``seed`` is the world's."""
    book = load_cases(overrides=EXTRA_CASES)
    config = {"everything": load_world("ideal", overrides=EVERYTHING),
              "steady_wind": load_world("ideal", overrides=STEADY_WIND)}.get(world) or load_world(world)
    named = world if world in world_names() else config
    seeded = load_world("ideal", overrides={**world_params(config), "seed": 12345})
    runs = [BatchRun("all_shapes", c, world=named) for c in PAPER_CONTROLLERS]
    runs += [BatchRun("all_shapes", "pd_eso", world=seeded),
             BatchRun("all_shapes", "pd_eso", world=named, seed=12345)]
    first, again = fly_batch(book, runs), fly_batch(book, runs)
    for run, a, b in zip(runs, first, again, strict=True):
        _assert_traces_equal(a, b, f"{run}")
        assert np.all(np.isfinite(a.state)), run
    _assert_traces_equal(first[2], first[3], "seed")
    drawn = config.sensors.random or config.wind.turbulence != "none"
    assert np.array_equal(first[1].state, first[2].state) != drawn


def test_a_world_prepared_for_one_controller_flies_the_same_under_the_next() -> None:
    """A process keeps each prepared world (its arrays, noise and wind drawn) per world, seed, plant and case, and
    runs that differ only in fc's configuration share it (a tune's candidates on the same worlds): flown again
    after another controller used it, a run is the same flight bit for bit, and the other controller's flight is
    its own."""
    book = load_cases(overrides=EXTRA_CASES)

    def run(controller: str) -> BatchRun:
        return BatchRun("all_shapes", controller, world="realistic", seed=424242,
                        scenario_overrides={"duration_s": 1.0})

    (first,) = fly_batch(book, [run("pd")])
    eso, again, eso_again = fly_batch(book, [run("pd_eso"), run("pd"), run("pd_eso")])
    _assert_traces_equal(first, again, "kept world")
    _assert_traces_equal(eso, eso_again, "shared in one call")
    assert not np.array_equal(first.state, eso.state)
    assert first.state.shape == (1001, 12)
    # kept by value: another book's case of the same name is another world
    shorter = load_cases(overrides={"cases": {"all_shapes": {**EXTRA_CASES["cases"]["all_shapes"], "duration_s": 0.5}}})
    (short,) = fly_batch(shorter, [BatchRun("all_shapes", "pd", world="realistic", seed=424242)])
    assert short.state.shape == (501, 12)
    assert np.array_equal(short.state, first.state[:501])  # the same world, noise and wind, for half as long


def test_a_scenario_world_override_is_the_world_with_that_key() -> None:
    """The scenario's ``world`` key lays over the run's world: the same flight as that world given whole."""
    book = load_cases(overrides=EXTRA_CASES)
    gust = {"wind": {"mean_mps": [4.0, 0.0, 0.0], "turbulence": "light"}}
    whole = load_world("mocap", overrides={**gust, "seed": 5})
    a, b, c = fly_batch(book, [BatchRun("all_shapes", "pd", world="mocap", seed=5,
                                        scenario_overrides={"world": gust, "duration_s": 1.5}),
                               BatchRun("all_shapes", "pd", world=whole, scenario_overrides={"duration_s": 1.5}),
                               BatchRun("all_shapes", "pd", world="mocap", seed=5,
                                        scenario_overrides={"duration_s": 1.5})])
    _assert_traces_equal(a, b, "override")
    assert a.state.shape == (1501, 12)
    assert not np.array_equal(a.state, c.state)


def test_a_run_it_cannot_fly_is_refused_before_anything_flies() -> None:
    book = load_cases()
    euler = BatchRun("step", "pd", sim_overrides={"physics": {"integrator": "euler"}})
    assert supported(book, BatchRun("step", "pd")) is None
    assert "integrator" in (supported(book, euler) or "")
    with pytest.raises(UnsupportedRunError, match=r"run 1 \(step, pd\).*euler.*rk4"):
        fly_batch(book, [BatchRun("helix", "pd_eso"), euler])
    with pytest.raises(KeyError, match="nope"):
        fly_batch(book, [BatchRun("nope", "pd")])
    with pytest.raises(KeyError, match="controller 'nope'"):
        fly_batch(book, [BatchRun("step", "nope")])
    assert fly_batch(book, []) == []


def _expected_stop(trace, trajectory, limit_m: float) -> float | None:
    """The divergence check by hand over a flight flown without a limit: at every 10 ms of case time, the
    position's distance from the trajectory's; the first instant it exceeds the limit plus its value at 0."""
    every = round(batch.DIVERGENCE_CHECK_US * 1e-6 / (trace.t_s[1] - trace.t_s[0]))
    rows = np.arange(0, trace.t_s.shape[0] - 1, every)
    errors = [math.dist(trace.state[r, 0:3], trajectory(float(trace.t_s[r])).pos) for r in rows]
    for r, e in zip(rows, errors, strict=True):
        if e > limit_m + errors[0]:
            return float(trace.t_s[r])
    return None


def test_a_divergence_stop_is_the_first_check_past_the_limit() -> None:
    """Scenario overrides (the case's own fields), a seed and divergence limits: a run stops with
    ``DivergedError`` at the first 10 ms instant its distance from the trajectory exceeds the limit plus its
    distance at release (found by hand on the same flight flown without a limit); the others fly on, whole."""
    book = load_cases()
    gust = {"duration_s": 4.0, "initial_position_m": [0.0, 0.0, 1.0],
            "disturbance": [{"kind": "one_minus_cosine", "channel": "z", "start_s": 1.0, "end_s": 2.5,
                             "amplitude": 5.0}]}
    runs = [
        BatchRun("z_gust", "pd", scenario_overrides=gust, seed=8, divergence_m=0.5),  # within 0.5 m: flies whole
        BatchRun("helix", "pd", divergence_m=0.3),  # the helix's first 0.15 s lag the reference by > 0.3 m
        BatchRun("helix", "pd_eso", divergence_m=0.05),  # the climb's first 20 ms: 6 cm
        BatchRun("step", "pd", divergence_m=0.5),  # starts 12.2 m off its goal: the limit counts from there
        BatchRun("helix", "pd", divergence_m=0.0),  # at release the distance equals the threshold: not a stop
    ]
    free = fly_batch(book, [BatchRun(r.name, r.controller, scenario_overrides=r.scenario_overrides, seed=r.seed)
                            for r in runs])
    outcomes = fly_batch(book, runs)
    for run, got, whole in zip(runs, outcomes, free, strict=True):
        case = book.cases[run.name] if not run.scenario_overrides else None
        trajectory = (case.trajectory if case is not None else book.cases["z_gust"].trajectory)
        t_stop = _expected_stop(whole, trajectory, run.divergence_m)
        if t_stop is None:
            _assert_traces_equal(whole, got, f"{run}")
        else:
            assert isinstance(got, DivergedError), run
            assert got.t_s == pytest.approx(t_stop, abs=1e-9), run
            assert f"(limit {run.divergence_m:g} m + " in str(got) and "m at release)" in str(got)
    assert [isinstance(o, DivergedError) for o in outcomes] == [False, True, True, False, True]
    with pytest.raises(DivergedError) as raised:
        run_case(book, **runs[1].kwargs())
    assert str(raised.value) == str(outcomes[1])
    again = fly_batch(book, runs[1:2], record=False)[0]
    assert isinstance(again, DivergedError) and str(again) == str(outcomes[1])
    assert fly_batch(book, runs[3:4], record=False) == [None]


def test_a_scenario_gain_set_override_flies_those_gains() -> None:
    book = load_cases()
    other = {"gains": "case_II", "duration_s": 3.0}
    a, b = fly_batch(book, [BatchRun("step", "pd_eso", scenario_overrides=other),
                            BatchRun("step", "pd_eso", scenario_overrides={"duration_s": 3.0})])
    assert a.state.shape == b.state.shape == (3001, 12)
    assert not np.array_equal(a.state, b.state)


def test_the_divergence_distance_is_the_positions_and_nan_for_a_state_not_finite() -> None:
    sp = np.zeros(11)
    state = np.zeros(12)
    check = batch.off_reference  # plain Python here; the kernel compiles the same function
    assert check(state, sp) == 0.0
    far = state.copy()
    far[0:3] = (3.0, 4.0, 0.0)
    assert check(far, sp) == 5.0
    for bad in ((np.nan,), (np.inf,), (-np.inf,), (np.nan, np.inf), (np.inf, -np.inf)):
        x = state.copy()
        x[6:6 + len(bad)] = bad
        assert math.isnan(check(x, sp)), bad


_SHORT_FLIGHT = """
import sys
import numpy as np
from gcs_scripts.experiments.cases import load_cases
from gcs_scripts.experiments.inprocess import run_case
book = load_cases(overrides={"cases": {"z_gust": {"duration_s": 0.3, "disturbance": [
    {"kind": "pulse", "channel": "z", "start_s": 0.1, "end_s": 0.2, "amplitude": 3.0}]}}})
trace = run_case(book, "z_gust", controller="pd_eso", world="realistic", divergence_m=100.0)
np.save(sys.argv[1], np.column_stack([trace.state, trace.d_inj, trace.u_cmd, trace.eso.reshape(-1, 18)]))
"""


def test_numba_disable_jit_flies_the_same_code_interpreted(tmp_path) -> None:
    """``NUMBA_DISABLE_JIT=1`` (for debugging) runs the closed loop as plain Python: the same flight, bit for bit,
    as compiled (a gust, the realistic world's noise, lags and compute delay, the divergence check on)."""
    out = {}
    for jit in ("0", "1"):
        env = {**os.environ, "NUMBA_DISABLE_JIT": jit}
        path = tmp_path / f"jit{jit}.npy"
        subprocess.run([sys.executable, "-c", _SHORT_FLIGHT, str(path)], env=env, check=True, timeout=600)
        out[jit] = np.load(path)
    assert out["0"].shape == (301, 12 + 6 + 4 + 18)
    assert np.array_equal(out["0"], out["1"])
    assert np.any(out["0"][:, 12 + 2])  # the gust was injected


@pytest.mark.parametrize("parallel", [False, True], ids=["serial", "threads"])
def test_the_compiled_batch_kernel_equals_its_python_source_on_every_world_model(parallel: bool) -> None:
    """The warm-up's flights (every world model and disturbance shape, a 250 Hz position loop, a downward demand,
    a divergence check, the rotor-level vehicle losing a rotor, the hover thrust estimator), through the compiled
    kernel and through its Python source interpreted: the same recorded arrays, bit for bit, and not trivial."""
    compiled = batch.KERNELS[parallel]
    got, want = batch.probe(compiled), batch.probe(compiled.py_func)
    assert same(got, want)
    states = np.asarray(got[4])
    assert states.shape[0] > 20 and np.count_nonzero(states) > 100
