"""A failure scheduled in the scenario at a case time, flown in-process and through the real stack (a campaign run
both ways): the odometry fc flies on drifts (``vio wrong``, 0.5 m/s east from case time 0.5 s), the controller
holds the drifting measurement on the hold point, so the true vehicle leaves it at the drift's rate; both runs
agree with that closed form and with each other."""

from __future__ import annotations

import pytest
from test_campaign_sitl import fly_both_ways

from simlink.world.faults import VIO_DRIFT_ENU_MPS

pytestmark = pytest.mark.sitl

ONSET_S, DURATION_S = 0.5, 2.0
SPEC = {
    "name": "fault_check",
    "case": "step",
    "controllers": ["pd_eso"],
    "samples": 1,
    "seed": 1,
    "fixed": {"scenario.duration_s": DURATION_S, "scenario.initial_position_m": [5.0, 5.0, 10.0],
              "scenario.world.faults": [{"unit": "vio", "type": "wrong", "start_s": ONSET_S}]},
}


def test_scheduled_odometry_drift_moves_the_vehicle_alike_in_process_and_through_sitl(tmp_path):
    _, (ref,), (got,) = fly_both_ways(SPEC, tmp_path, workers=1)
    # The step metrics' steady error: the mean distance from the hold point over the last second, where the
    # drift is 0.5 m/s x (t - 0.5 s) for t in [1, 2] s: 0.5 m (the loop's ramp response adds 2 cm).
    drift_m = VIO_DRIFT_ENU_MPS[0] * (DURATION_S - 0.5 - ONSET_S)
    assert ref["steady_error_m"] == pytest.approx(drift_m, abs=0.03)
    assert got["steady_error_m"] == pytest.approx(ref["steady_error_m"], abs=1e-3)
