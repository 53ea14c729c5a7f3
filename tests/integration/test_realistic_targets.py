"""The realistic world's targets (issue 8), flown in-process from the true state: PD tuned for lag and delay
and PD+ESO robust do not diverge and track the helix within 0.10 m, the robust observer cuts the
disturbance-caused peaks >= 5x against that PD and tracks the helix no worse than it; the paper's PD+ESO
diverges there (its loops are unstable: sitl analyze)."""

from __future__ import annotations

import functools

import numpy as np

from gcs_scripts.experiments.cases import load_cases
from gcs_scripts.experiments.inprocess import run_case
from gcs_scripts.experiments.metrics import METRICS
from gcs_scripts.experiments.paper import bounded

WORLD = "realistic"


@functools.cache
def metrics(case: str, controller: str) -> dict[str, float]:
    book = load_cases()
    with np.errstate(all="ignore"):  # the paper's observer diverges here
        trace = run_case(book, case, controller=controller, world=WORLD)
    assert trace is not None
    return {**METRICS[case](trace), **bounded(trace)}


def test_robust_observer_cuts_the_gust_peaks_at_least_fivefold_against_pd() -> None:
    for case, metric in (("z_gust", "peak_deviation_m"), ("yaw_gust", "peak_deviation_deg")):
        pd, robust = metrics(case, "pd_lag"), metrics(case, "pd_eso_robust")
        assert pd[metric] / robust[metric] >= 5.0, (case, pd[metric], robust[metric])
        for m in (pd, robust):
            assert all(np.isfinite(v) for v in m.values())
            assert m["late_error_max_m"] < 1.0


def test_pd_and_the_robust_observer_track_the_helix_within_10_cm_robust_no_worse() -> None:
    pd, robust = metrics("helix", "pd_lag"), metrics("helix", "pd_eso_robust")
    assert pd["rms_error_5_10s_m"] < 0.10  # PD tuned for lag and delay (docs/observer.md): 0.089 m
    assert robust["rms_error_5_10s_m"] < 0.10
    assert robust["rms_error_5_10s_m"] <= pd["rms_error_5_10s_m"]
    assert pd["late_error_max_m"] < 1.0 and robust["late_error_max_m"] < 1.0


def test_the_papers_observer_diverges_in_the_realistic_world() -> None:
    paper = metrics("helix", "pd_eso")
    assert not paper["late_error_max_m"] < 10.0  # metres to hundreds of metres (or not finite)
