"""The batch engine (gcs_scripts.campaign.batch) against the per-flight runner (gcs_scripts.inprocess.run_case)."""

from __future__ import annotations

import numpy as np
import pytest

from fc.config import load_config as load_fc_config
from fc.control.cascade import Cascade
from gcs_scripts.campaign import batch
from gcs_scripts.campaign.batch import BatchRun, UnsupportedRunError, final_states, fly_batch, supported
from gcs_scripts.cases import PAPER_CASES, PAPER_CONTROLLERS, load_cases
from gcs_scripts.inprocess import DivergedError, fly, run_case
from gcs_scripts.metrics import METRICS
from simlink.config import load_config as load_sim_config
from simlink.disturbance import Disturbance
from simlink.world.config import load_world, world_names, world_params
from simlink.world.pipeline import World

MISMATCH = {"vehicle": {"mass_kg": 1.25, "inertia_x_kgm2": 0.026, "inertia_z_kgm2": 0.04}}
# Cases beside the paper's: every disturbance shape overlapping on several channels (with a mass mismatch on
# top), and the paper's z gust changed (later, larger, a different shape).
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
        "z_gust": {"disturbance": [{"kind": "half_sine", "channel": "z", "start_s": 6.0, "end_s": 7.5,
                                    "amplitude": 4.5}]},
    }
}


def _assert_traces_equal(ref, got, label: str) -> None:
    for field in ref.__dataclass_fields__:
        a, b = getattr(ref, field), getattr(got, field)
        assert a.shape == b.shape, (label, field)
        assert np.array_equal(a, b), (label, field, float(np.max(np.abs(a - b))))


def test_every_paper_case_with_both_controllers_equals_run_case_bit_for_bit() -> None:
    """One batch of mixed cases and controllers: every trace array (state at every physics step, commands,
    setpoints, observer states, disturbances) equal bit for bit, hence every metric."""
    book = load_cases()
    runs = [BatchRun(case, controller) for case in PAPER_CASES for controller in PAPER_CONTROLLERS]
    runs.append(BatchRun("z_gust", "pd_eso", sim_overrides=MISMATCH))
    traces = fly_batch(book, runs)
    assert len(traces) == len(runs)
    for run, got in zip(runs, traces, strict=True):
        ref = run_case(book, **run.kwargs())
        label = f"{run.name}/{run.controller}/{run.sim_overrides}"
        _assert_traces_equal(ref, got, label)
        assert METRICS[run.name](got) == METRICS[run.name](ref), label
    # the mismatched plant flew differently from the nominal one (the override reached the plant: in this model
    # mass and inertia enter through the drag terms, so the ESO keeps the difference to a fraction of a mm)
    nominal, mismatched = traces[PAPER_CASES.index("z_gust") * 2 + 1], traces[-1]
    assert np.max(np.abs(nominal.pos[:, 2] - mismatched.pos[:, 2])) > 1e-4


def test_changed_disturbances_rates_and_gains_equal_run_case_bit_for_bit() -> None:
    """Every disturbance shape (overlapping, several channels), a changed gust, a mass/inertia mismatch, other
    loop rates and physics rates, other observer gains and its filtered-velocity output, in one batch."""
    book = load_cases(overrides=EXTRA_CASES)
    runs = [
        BatchRun("all_shapes", "pd_eso"),
        BatchRun("all_shapes", "pd", sim_overrides=MISMATCH),
        BatchRun("all_shapes", "pd_eso", fc_overrides={"rates": {"position_hz": 50, "attitude_hz": 250,
                                                                  "observer_hz": 400}},
                 sim_overrides={"physics": {"rate_hz": 2000}}),
        BatchRun("all_shapes", "pd_eso", fc_overrides={"observer": {"beta": [45.0, 675.0, 3375.0],
                                                                     "output": "filtered_velocity"},
                                                        "attitude": {"feedforward": True}}),
        BatchRun("z_gust", "pd_eso", sim_overrides=MISMATCH),
        # per-channel observers: linear ESOs on some channels, prefilters on others
        BatchRun("all_shapes", "pd_eso", world="rtk",
                 fc_overrides={"observer": {"bandwidth_radps": [0.0, 0.0, 40.0, 80.0, 80.0, 0.0],
                                            "prefilter_tau_s": [0.01, 0.01, 0.0, 0.0, 0.0, 0.02]}}),
        # loop periods that are no multiple of the physics step (ticks run late and re-align), an odd duration
        BatchRun("all_shapes", "pd_eso", fc_overrides={"rates": {"position_hz": 125, "attitude_hz": 200,
                                                                  "observer_hz": 400}},
                 sim_overrides={"physics": {"rate_hz": 800}, "link": {"exchange_hz": 400}},
                 scenario_overrides={"duration_s": 1.2345}),
    ]
    for run, got in zip(runs, fly_batch(book, runs), strict=True):
        _assert_traces_equal(run_case(book, **run.kwargs()), got, f"{run}")
    assert fly_batch(book, runs[2:3])[0].state.shape == (5001, 12)  # 2.5 s at 2 kHz, plus the final sample


def test_threads_and_chunks_do_not_change_a_flight() -> None:
    book = load_cases(overrides=EXTRA_CASES)
    runs = [BatchRun("all_shapes", c, sim_overrides={"vehicle": {"mass_kg": m}})
            for c in PAPER_CONTROLLERS for m in (0.9, 1.06, 1.2)]
    serial = final_states(book, runs)
    assert np.array_equal(final_states(book, runs, parallel=True), serial)
    assert np.array_equal(final_states(book, runs, chunk=2), serial)
    threaded = fly_batch(book, runs, parallel=True, chunk=4)
    for got, ref in zip(threaded, fly_batch(book, runs), strict=True):
        _assert_traces_equal(ref, got, "threads")
    assert len({tuple(row) for row in serial.round(6)}) == len(runs)  # six different flights


def test_final_states_are_the_worlds_state_after_its_last_exchange() -> None:
    """``final_states`` keeps only the last state: the World's own after the runner's loop."""
    book = load_cases(overrides=EXTRA_CASES)
    case = book.cases["all_shapes"]
    simc = load_sim_config(None, overrides=MISMATCH)
    world = World(params=simc.vehicle, world=load_world("realistic"), initial_state=case.initial_state,
                  disturbance=Disturbance(case.disturbance))
    cascade = Cascade(load_fc_config(None, overrides=book.controller_overrides("all_shapes", controller="pd_eso")))
    fly(world, cascade, case.trajectory, n_exchanges=round(case.duration_s * 500))
    got = final_states(book, [BatchRun("all_shapes", "pd_eso", sim_overrides=MISMATCH, world="realistic")])
    assert got.shape == (1, 12)
    assert tuple(got[0]) == world.state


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


@pytest.mark.parametrize("world", ["ideal", "mocap", "rtk", "realistic", "everything", "steady_wind"])
def test_every_world_equals_run_case_bit_for_bit(world: str) -> None:
    """The named worlds, one with every model on and one with a steady wind: the same noise and wind draws, the
    same flight, both controllers; another seed, another flight."""
    book = load_cases(overrides=EXTRA_CASES)
    config = {"everything": load_world("ideal", overrides=EVERYTHING),
              "steady_wind": load_world("ideal", overrides=STEADY_WIND)}.get(world) or load_world(world)
    seeded = load_world("ideal", overrides={**world_params(config), "seed": 12345})
    runs = [BatchRun("all_shapes", c, world=world if world in world_names() else config)
            for c in PAPER_CONTROLLERS]
    runs.append(BatchRun("all_shapes", "pd_eso", world=seeded))
    got = fly_batch(book, runs)
    for run, trace in zip(runs, got, strict=True):
        _assert_traces_equal(run_case(book, **run.kwargs()), trace, f"{run}")
    if config.sensors.random:
        assert not np.array_equal(got[1].state, got[2].state)


def test_a_runs_seed_and_scenario_world_overrides_reach_the_world_as_in_run_case() -> None:
    """``seed`` becomes the world's seed; the scenario's ``world`` key lays over the world."""
    book = load_cases(overrides=EXTRA_CASES)
    gusty = {"world": {"wind": {"mean_mps": [4.0, 0.0, 0.0], "turbulence": "light"}}, "duration_s": 1.5}
    runs = [BatchRun("all_shapes", "pd_eso", world="realistic", seed=s) for s in (5, 6)]
    runs += [BatchRun("all_shapes", "pd", world="mocap", seed=5, scenario_overrides=gusty)]
    got = fly_batch(book, runs)
    for run, trace in zip(runs, got, strict=True):
        _assert_traces_equal(run_case(book, **run.kwargs()), trace, f"{run}")
    assert not np.array_equal(got[0].state, got[1].state)
    assert got[2].state.shape == (1501, 12)


def test_a_run_it_cannot_fly_exactly_is_refused_before_anything_flies() -> None:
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


def test_scenario_overrides_and_divergence_stops_are_run_cases() -> None:
    """Scenario overrides (the case's own fields), a seed, and the divergence limit: a run that stops early gives
    the DivergedError run_case raises, word for word; the others fly on to the same traces."""
    book = load_cases()
    gust = {"duration_s": 4.0, "initial_position_m": [0.0, 0.0, 1.0],
            "disturbance": [{"kind": "one_minus_cosine", "channel": "z", "start_s": 1.0, "end_s": 2.5,
                             "amplitude": 5.0}]}
    runs = [
        BatchRun("z_gust", "pd_eso", scenario_overrides=gust, seed=7),
        BatchRun("z_gust", "pd", scenario_overrides=gust, seed=8, divergence_m=0.5),
        BatchRun("helix", "pd", divergence_m=0.3),  # the helix's first 0.15 s lag the reference by > 0.3 m
        BatchRun("helix", "pd_eso", divergence_m=0.05),
        BatchRun("step", "pd", divergence_m=0.5),  # starts 12.2 m off its goal: the limit counts from there
        BatchRun("step", "pd_eso", scenario_overrides={"gains": "case_II", "duration_s": 3.0}),  # other gains
    ]
    outcomes = fly_batch(book, runs)
    diverged = 0
    for run, got in zip(runs, outcomes, strict=True):
        try:
            ref = run_case(book, **run.kwargs())
        except DivergedError as exc:
            assert isinstance(got, DivergedError), run
            assert str(got) == str(exc) and got.t_s == exc.t_s, run
            diverged += 1
        else:
            _assert_traces_equal(ref, got, f"{run}")
    assert diverged == 2
    assert not np.array_equal(outcomes[-1].state, fly_batch(book, [BatchRun("step", "pd_eso", scenario_overrides={
        "duration_s": 3.0})])[0].state)  # the gain set was overridden, not only the case's label
    assert outcomes[0].state.shape == (4001, 12) and outcomes[0].state[0, 2] == 1.0
    again = fly_batch(book, runs[2:3], record=False)[0]
    assert isinstance(again, DivergedError) and str(again) == str(outcomes[2])
    assert fly_batch(book, runs[:1], record=False) == [None]


def test_a_check_too_close_to_call_is_left_to_run_case() -> None:
    """A zero limit: at release the distance equals the threshold exactly, which the compiled check leaves to
    run_case (math.dist could round the other way); the outcome is run_case's own."""
    book = load_cases()
    run = BatchRun("helix", "pd", divergence_m=0.0)
    with pytest.raises(DivergedError) as ref:
        run_case(book, **run.kwargs())
    (got,) = fly_batch(book, [run])
    assert isinstance(got, DivergedError) and str(got) == str(ref.value)


def test_the_divergence_check_decides_only_what_run_case_would_decide_the_same() -> None:
    """NaN or one-signed infinities: not finite; both infinities (math.fsum raises) or a distance within rounding
    of the limit: undecided (the run is flown again by run_case)."""
    sp = np.zeros(11)
    state = np.zeros(12)
    check = batch._diverged  # plain Python here; the kernel compiles the same function
    assert check(state, sp, 1.0) == batch.OK
    far = state.copy()
    far[0:3] = (3.0, 4.0, 0.0)
    assert check(far, sp, 4.9) == batch.TOO_FAR
    assert check(far, sp, 5.1) == batch.OK
    assert check(far, sp, 5.0) == batch.UNDECIDED
    for bad in ((np.nan,), (np.inf,), (-np.inf,), (np.nan, np.inf)):
        x = state.copy()
        x[6:6 + len(bad)] = bad
        assert check(x, sp, 1.0) == batch.NOT_FINITE, bad
    both = state.copy()
    both[9:11] = (np.inf, -np.inf)
    assert check(both, sp, 1.0) == batch.UNDECIDED
