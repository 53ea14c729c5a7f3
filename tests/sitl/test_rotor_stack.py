"""Issue 22 through the stack: the rotor-level vehicle with fc's allocation, a rotor fault at case time, and the
plant link's refusal of controls for the other vehicle model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from stack_helpers import fly_both
from test_simlink_process import FakeFc, SimProcess

from gcs_scripts.experiments.cases import load_cases
from gcs_scripts.experiments.metrics import METRICS
from gcs_scripts.station.zygote import Zygote
from simlink.world.config import load_world
from sitl_common import plantlink

pytestmark = pytest.mark.sitl

ROTORS = {"allocation": {"rotor_count": 4}}


def test_a_rotor_fault_flies_the_same_in_process_and_through_sitl(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    """rotor_loe (hover at 10 m) with rotor 3 losing 40 % at 1 s, PD+ESO: through the stack (fc allocating, the
    ROTORS flag on the link, simlink's rotor model and the fault in its exchange) the flight is the in-process
    one up to the link's float32 (the state to 1e-5 m), and the observer holds the hover (peak below 2 cm)."""
    book = load_cases(overrides={"cases": {"rotor_loe": {"duration_s": 2.5}}})
    world = load_world("ideal", overrides={"rotors": {"enabled": True, "fault": {"rotor": 3, "loss": 0.4,
                                                                                 "at_s": 1.0}}})
    sitl, ref = fly_both(book, "rotor_loe", controller="pd_eso", flight_dir=tmp_path / "eso", world=world,
                         fc_overrides=ROTORS, zygote=sitl_zygote)
    steps = ref.state[::2][: len(sitl.t_s)]
    assert len(sitl.t_s) == len(steps) == 1251
    assert abs(sitl.state[:, :3] - steps[:, :3]).max() < 1e-5
    m, r = METRICS["rotor_loe"](sitl), METRICS["rotor_loe"](ref)
    assert m["peak_deviation_m"] == pytest.approx(r["peak_deviation_m"], abs=1e-5)
    assert 0.002 < r["peak_deviation_m"] < 0.02  # the fault acted, and the observer held
    before = ref.t_s < 1.0
    assert np.linalg.norm(ref.pos[before] - ref.ref_pos[before], axis=1).max() < 1e-9


def test_rotor_commands_to_a_virtual_input_world_are_refused(tmp_path: Path) -> None:
    """fc allocates to rotors (HIL_ACTUATOR_CONTROLS' ROTORS flag) but simlink's world takes virtual inputs:
    simlink states the mismatch once, counts each such reply as invalid and answers none (the same state comes
    again); controls of its own model then advance it. (The other direction is the same check.)"""
    world_rotors = False
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(f"world: {{rotors: {{enabled: {str(world_rotors).lower()}}}}}\n", encoding="utf-8")
    sim = SimProcess("--scenario", str(scenario))
    fc = FakeFc(sim.port)
    try:
        fc.hello()
        t, _, first = fc.recv_state()
        for _ in range(3):
            fc.send(plantlink.encode_controls(fc.enc, time_usec=t, controls=(0.25,) * 4, armed=False,
                                              rotors=not world_rotors))
            t_again, _, again = fc.recv_state()
            assert (t_again, again) == (t, first)  # refused: no exchange
        want = "this world flies rotors" if world_rotors else "this world takes virtual inputs"
        sim.wait_line(want)
        fc.send(plantlink.encode_controls(fc.enc, time_usec=t, controls=(0.25,) * 4, armed=False,
                                          rotors=world_rotors))
        t_next, _, _ = fc.next_state(t)
        assert t_next == t + 2000
        c = sim.stop()
        assert c["invalid_controls"] == 3 and c["exchanges"] == 1
        assert sim.stderr().count("plant link:") == 1
    finally:
        fc.close()
        sim.close()
