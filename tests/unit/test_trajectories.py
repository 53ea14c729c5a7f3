"""The case trajectories: ``reference_at`` (many times at once) against ``__call__``, and the in-process trace's
reference taken at every row's own time, as the SITL trace takes it."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_scripts.cases import load_cases
from gcs_scripts.inprocess import run_case
from gcs_scripts.trajectories import Helix, Hold


@pytest.mark.parametrize("trajectory", [
    Helix(kind="helix", radius_m=1.5, omega_radps=-2.0, climb_mps=0.5, center_m=(1.0, -2.0, 3.0), yaw_deg=30.0),
    Hold(kind="hold", position_m=(5.0, 5.0, 10.0), yaw_deg=-60.0),
])
def test_reference_at_gives_the_trajectory_at_every_time(trajectory: Helix | Hold) -> None:
    t = np.linspace(0.0, 7.3, 501)
    pos, yaw = trajectory.reference_at(t)
    assert pos.shape == (501, 3) and yaw.shape == (501,)
    for k in (0, 1, 250, 500):
        sp = trajectory(float(t[k]))
        assert pos[k] == pytest.approx(sp.pos, abs=1e-12)
        assert yaw[k] == sp.yaw_rad


def test_the_in_process_trace_holds_the_state_to_the_reference_at_each_row() -> None:
    """Rows are physics steps (1 ms), ticks every 2 ms: the reference is the trajectory at the row's time, not the
    tick's setpoint held over the next row (3 mm behind on the helix)."""
    book = load_cases(overrides={"cases": {"helix": {"duration_s": 0.1}}})
    trace = run_case(book, "helix", controller="pd")
    assert trace is not None
    exact = np.array([book.cases["helix"].trajectory(float(t)).pos for t in trace.t_s])
    assert trace.ref_pos == pytest.approx(exact, abs=1e-12)
    assert np.abs(trace.ref_pos[1] - trace.ref_pos[0]).max() > 1e-3  # row 1 (between ticks) moved on
