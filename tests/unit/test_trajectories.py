"""The case trajectories: the helix against its closed form (points of the circle, the radius, the climb, and its
velocity and acceleration as the derivatives of its position), ``reference_at`` (many times at once) against
``__call__``, and the in-process trace's reference taken at every row's own time, as the SITL trace takes it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_scripts.experiments.cases import load_cases
from gcs_scripts.experiments.inprocess import run_case
from gcs_scripts.experiments.trajectories import Helix, Hold

HELIX = Helix(kind="helix", radius_m=1.5, omega_radps=-2.0, climb_mps=0.5, center_m=(1.0, -2.0, 3.0), yaw_deg=30.0)


def test_the_helix_passes_the_points_of_its_closed_form() -> None:
    """x = cx + r sin(w t), y = cy + r cos(w t), z = cz + climb t: with w = -2 rad/s at |w| t = 0, pi/2, pi the
    circle's north, west and south points; the paper's Case II (r = 1, w = 3 rad/s, 1 m/s up from the origin)."""
    quarter = math.pi / 2 / 2.0  # |w| t = pi/2
    for t, xy in ((0.0, (1.0, -0.5)), (quarter, (-0.5, -2.0)), (2 * quarter, (1.0, -3.5))):
        sp = HELIX(t)
        assert sp.pos == pytest.approx((*xy, 3.0 + 0.5 * t), abs=1e-12)
        assert sp.yaw_rad == pytest.approx(math.radians(30.0), abs=1e-15)
    paper = Helix(kind="helix")
    assert paper(math.pi / 6).pos == pytest.approx((1.0, 0.0, math.pi / 6), abs=1e-12)
    assert paper(0.0).vel == pytest.approx((3.0, 0.0, 1.0), abs=1e-12)


def test_the_helix_stays_on_its_cylinder_and_feeds_forward_the_derivatives_of_its_position() -> None:
    h = 1e-5
    for t in np.linspace(0.0, 7.3, 37):
        sp = HELIX(float(t))
        x, y, z = sp.pos
        assert math.hypot(x - 1.0, y + 2.0) == pytest.approx(1.5, abs=1e-12)  # the radius
        assert z == pytest.approx(3.0 + 0.5 * t, abs=1e-12)  # the climb
        ahead, behind = HELIX(float(t) + h), HELIX(float(t) - h)
        # central differences: truncation r |w|^3 h^2 / 6 = 2e-10, rounding ~1e-16 / h = 1e-11
        vel = [(a - b) / (2 * h) for a, b in zip(ahead.pos, behind.pos)]
        acc = [(a - b) / (2 * h) for a, b in zip(ahead.vel, behind.vel)]
        assert sp.vel == pytest.approx(vel, abs=1e-8)
        assert sp.acc == pytest.approx(acc, abs=1e-8)
        assert math.hypot(*sp.vel[:2]) == pytest.approx(1.5 * 2.0, abs=1e-12)  # speed r |w| on the circle
        assert math.hypot(*sp.acc[:2]) == pytest.approx(1.5 * 4.0, abs=1e-12)  # centripetal r w^2
        assert sp.acc[2] == 0.0


@pytest.mark.parametrize("trajectory", [
    HELIX,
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
