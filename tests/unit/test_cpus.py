"""CPU placement of the lockstep pair (sitl_common.cpus)."""

from __future__ import annotations

import pytest

from sitl_common import cpus


def test_plan_puts_pairs_on_the_highest_cpus_first_and_spreads_many_over_all() -> None:
    assert cpus.plan_cpus(1, {0, 1}) == [1]
    assert cpus.plan_cpus(2, {0, 1}) == [1, 0]
    assert cpus.plan_cpus(3, {0, 1}) == [1, 0, 1]
    assert cpus.plan_cpus(5, {0, 1, 2, 3}) == [3, 2, 1, 0, 3]
    assert cpus.plan_cpus(2, {4, 6, 9}) == [9, 6]


def test_plan_does_not_pin_on_one_cpu() -> None:
    assert cpus.plan_cpus(3, {0}) == [None, None, None]


def test_plan_rejects_no_instances() -> None:
    with pytest.raises(ValueError, match="instances"):
        cpus.plan_cpus(0, {0, 1})


@pytest.mark.skipif(not cpus.available(), reason="no CPU affinity on this OS")
def test_pin_refuses_a_cpu_outside_the_allowed_set_and_names_them() -> None:
    allowed = cpus.allowed()
    with pytest.raises(ValueError, match=r"CPU 4096 is not one this process may use \(allowed: \["):
        cpus.pin(4096)
    assert cpus.allowed() == allowed  # nothing changed


@pytest.mark.serial  # the whole machine's CPUs (an xdist worker has one)
@pytest.mark.skipif(not cpus.available(), reason="no CPU affinity on this OS")
def test_others_excludes_the_pair_cpu_unless_nothing_would_remain() -> None:
    allowed = cpus.allowed()
    if len(allowed) < 2:  # asked here: under xdist the CPUs are widened for this test only (tests/conftest.py)
        pytest.skip("needs two CPUs")
    top = max(allowed)
    assert cpus.others(top) == allowed - {top}
    assert cpus.others(4096) == allowed
