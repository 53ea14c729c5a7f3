"""Each observer option flown: z_gust in the ideal world with the per-channel options on still cuts PD's peak."""

from __future__ import annotations

import pytest

from gcs_scripts.experiments.cases import load_cases
from gcs_scripts.experiments.inprocess import run_case
from gcs_scripts.experiments.metrics import METRICS

OPTIONS = {
    "linear ESO 30 rad/s": {"bandwidth_radps": [30.0] * 6},
    "linear ESO + 5 ms prefilter on z": {"bandwidth_radps": [30.0] * 6,
                                         "prefilter_tau_s": [0.0, 0.0, 0.005, 0.0, 0.0, 0.0]},
    "Han's ESO, delta 5 cm on z": {"delta_per_channel": [0.0, 0.0, 0.05, 0.0, 0.0, 0.0]},
}


def _peak(controller: str, observer: dict | None = None) -> float:
    trace = run_case(load_cases(), "z_gust", controller=controller,
                     fc_overrides={"observer": observer} if observer else None)
    assert trace is not None
    return METRICS["z_gust"](trace)["peak_deviation_m"]


@pytest.mark.parametrize("name", list(OPTIONS))
def test_each_observer_option_flies_and_cuts_the_z_gust_peak(name: str) -> None:
    pd = _peak("pd")
    with_option = _peak("pd_eso", OPTIONS[name])
    assert with_option < pd / 5.0, (name, pd, with_option)
