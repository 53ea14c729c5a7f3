"""``attitude.feedforward_source`` (ATT_FF_SRC) flown: the rate feed-forward taken from the trajectory's own tilt
instead of the tilt command keeps the position noise out of the roll/pitch commands (docs/observer.md)."""

from __future__ import annotations

import numpy as np

from gcs_scripts.experiments.cases import load_cases
from gcs_scripts.experiments.inprocess import run_case
from gcs_scripts.experiments.metrics import METRICS

NOISY = {"world": {"sensors": {"position": {"noise_sigma": [0.015, 0.015, 0.015]}}}}  # the tune's noisiest


def test_the_reference_feed_forward_keeps_15_mm_of_position_noise_out_of_the_roll_commands_on_the_helix() -> None:
    book = load_cases()
    flown = {}
    for source in ("command", "reference"):
        trace = run_case(book, "helix", controller="pd_eso_robust", world="realistic", seed=1,
                         scenario_overrides=NOISY, fc_overrides={"attitude": {"feedforward_source": source}})
        steady = trace.t_s >= 5.0
        flown[source] = (METRICS["helix"](trace)["rms_error_5_10s_m"],
                         float(np.sqrt(np.mean(trace.u_cmd[steady, 1] ** 2))))
    (rms_cmd, roll_cmd), (rms_ref, roll_ref) = flown["command"], flown["reference"]
    assert 0.09 < rms_cmd < 0.11 and 0.05 < rms_ref < 0.07  # measured 0.0986 and 0.0609 m
    assert roll_ref < 0.15 * roll_cmd  # measured 44 against 455 rad/s^2 RMS
