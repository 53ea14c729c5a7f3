"""The pytest plugin's example in README.md and docs/tools.md, verbatim: a user's mission test in a few lines."""

import pytest

from fc.control.cascade import Setpoint

pytestmark = pytest.mark.sitl


def test_climb(sitl_vehicle):
    sitl_vehicle.fly(lambda t: Setpoint(pos=(0.0, 0.0, 2.0)), duration_s=6.0)
    assert sitl_vehicle.last["LOCAL_POSITION_NED"].z == pytest.approx(-2.0, abs=0.05)   # NED: up is -z


@pytest.mark.sitl_scenario(initial_position_m=[1.0, 2.0, 5.0], ground=False)
def test_scenario_marker_sets_the_start(sitl_vehicle):
    msg = sitl_vehicle.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", timeout_s=10, what="position")
    assert (msg.x, msg.y, msg.z) == pytest.approx((2.0, 1.0, -5.0), abs=1e-4)  # ENU (1, 2, 5) in NED
