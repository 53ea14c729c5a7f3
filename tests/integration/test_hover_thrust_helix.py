"""PX4's hover thrust estimator (MPC_USE_HTE) flown: on the helix a vehicle 1.3x its model's mass gets the thrust
its mass needs in every axis, so the x/y observers no longer chase the turning shortfall (docs/observer.md)."""

from __future__ import annotations

from gcs_scripts.experiments.cases import load_cases
from gcs_scripts.experiments.inprocess import run_case
from gcs_scripts.experiments.metrics import METRICS

HEAVY = {"world": {"mismatch": {"mass_scale": 1.3}}}  # the tune's heaviest corner


def test_the_hover_thrust_estimate_removes_the_heavy_vehicles_helix_error() -> None:
    book = load_cases()
    rms, d_xy = {}, {}
    for enabled in (False, True):
        trace = run_case(book, "helix", controller="pd_eso_robust", world="realistic", seed=1,
                         scenario_overrides=HEAVY,
                         fc_overrides={"attitude": {"feedforward_source": "reference"},
                                       "hover_thrust": {"enabled": enabled}})
        steady = trace.t_s >= 5.0
        rms[enabled] = METRICS["helix"](trace)["rms_error_5_10s_m"]
        d_xy[enabled] = float(abs(trace.d_hat[steady, :2]).mean())  # what the x/y observers hold
    assert 0.11 < rms[False] < 0.135 and rms[True] < 0.045  # measured 0.123 and 0.036 m
    assert d_xy[True] < 0.4 * d_xy[False]  # the turning thrust shortfall is out of the x/y observers
