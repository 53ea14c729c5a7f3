"""Issue 22: the rotor-level vehicle, PX4's allocation, the scheduled rotor fault."""

from __future__ import annotations

import numpy as np
import pytest

from fc.config import load_config as load_fc_config
from fc.control import allocation
from gcs_scripts import PAPER_CASES
from gcs_scripts.experiments.campaign.batch import BatchRun, UnsupportedRunError, fly_batch
from gcs_scripts.experiments.cases import load_cases
from simlink.plant import VehicleParams
from simlink.world.config import load_world
from simlink.world.pipeline import World
from sitl_common.rotors import effectiveness, quad_x_geometry

PARAMS = VehicleParams()
T_MAX_N = PARAMS.mass_kg * PARAMS.thrust_max_mps2 / 4.0
INERTIA = (PARAMS.inertia_x_kgm2, PARAMS.inertia_y_kgm2, PARAMS.inertia_z_kgm2)


def _b() -> np.ndarray:
    px, py, km = quad_x_geometry(PARAMS.arm_length_m)
    return effectiveness(px_m=px, py_m=py, km_m=km, thrust_max_n=T_MAX_N, mass_kg=PARAMS.mass_kg,
                         inertia_kgm2=INERTIA)


def _allocate(u: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    b = _b()
    m = np.array(allocation.allocate(np.linalg.inv(b).ravel(), *(float(x) for x in u)))
    return m, b @ m


def test_fc_default_geometry_is_the_worlds_quad_x() -> None:
    """fc's CA_ROTORn_PX/PY/KM defaults are the plant's quad X of the same arm length, bit for bit."""
    alloc = load_fc_config().allocation
    assert (alloc.rotor_px_m, alloc.rotor_py_m, alloc.rotor_km_m) == quad_x_geometry(0.255)
    assert alloc.rotor_count == 0


def test_effectiveness_is_px4s_matrix_for_the_same_geometry() -> None:
    """PX4's effectiveness for airframe 4001_quad_x (CA_ROTORn_PX/PY = +-0.15, KM +-0.05, CT 6.5: PX4's docs)
    has rows roll (-py CT), pitch (px CT), yaw (km CT), thrust z (-CT); ours is its FLU reading per unit command:
    U1 = -Fz / m, U2 = roll / Ix, U3 = -pitch / Iy, U4 = -yaw / Iz."""
    ct = 6.5
    px4 = {"roll": [-0.975, 0.975, 0.975, -0.975], "pitch": [0.975, -0.975, 0.975, -0.975],
           "yaw": [0.325, 0.325, -0.325, -0.325], "thrust_z": [-6.5, -6.5, -6.5, -6.5]}
    px = (0.15, -0.15, 0.15, -0.15)
    py = (0.15, -0.15, -0.15, 0.15)
    km = (0.05, 0.05, -0.05, -0.05)
    b = effectiveness(px_m=px, py_m=py, km_m=km, thrust_max_n=ct, mass_kg=1.5, inertia_kgm2=(0.03, 0.04, 0.06))
    np.testing.assert_allclose(b[0], -np.array(px4["thrust_z"]) / 1.5, rtol=1e-15)
    np.testing.assert_allclose(b[1], np.array(px4["roll"]) / 0.03, rtol=1e-15)
    np.testing.assert_allclose(b[2], -np.array(px4["pitch"]) / 0.04, rtol=1e-15)
    np.testing.assert_allclose(b[3], -np.array(px4["yaw"]) / 0.06, rtol=1e-15)


def test_mix_is_the_closed_form_inverse_and_unsaturated_demands_are_met_exactly() -> None:
    """A symmetric X's rows are orthogonal: ``B^-1[i, j] = B[j, i] / (4 B[j, 0]^2)``; an allocatable demand is
    delivered to 1e-12 (relative)."""
    b = _b()
    closed = np.array([[b[j, i] / (4.0 * b[j, 0] ** 2) for j in range(4)] for i in range(4)])
    np.testing.assert_allclose(np.linalg.inv(b), closed, rtol=1e-13, atol=1e-16)
    for u in [(9.8, 0.0, 0.0, 0.0), (9.8, 40.0, -30.0, 2.0), (5.0, -20.0, 10.0, -1.5)]:
        m, got = _allocate(u)
        assert np.all((m > 0.0) & (m < 1.0))
        np.testing.assert_allclose(got, u, rtol=1e-12, atol=1e-12)
    m, _ = _allocate((9.8, 0.0, 0.0, 0.0))
    np.testing.assert_allclose(m, 0.25, rtol=1e-15)  # hover: a quarter of full thrust each (4 g)


def test_yaw_is_given_up_before_roll_and_pitch() -> None:
    """Roll and pitch at the hover's edge plus a yaw demand: roll and pitch are delivered, yaw is cut."""
    u = (9.8, 60.0, 30.0, 8.0)
    m, got = _allocate(u)
    assert got[1] == pytest.approx(60.0, abs=1e-9) and got[2] == pytest.approx(30.0, abs=1e-9)
    assert got[0] == pytest.approx(9.8, abs=1e-9)
    assert 0.0 <= got[3] < 8.0 * 0.5  # most of the yaw given up
    assert np.all((m >= 0.0) & (m <= 1.0))


def test_thrust_is_traded_to_keep_attitude_and_roll_beyond_reach_is_cut() -> None:
    """Near full thrust a roll demand is kept by lowering the thrust (never raised: airmode off); a roll beyond
    what the rotors give at hover thrust is cut to what they give (both rotors of a side at 0 and 0.5)."""
    m, got = _allocate((38.0, 50.0, 0.0, 0.0))
    assert got[1] == pytest.approx(50.0, abs=1e-9)
    assert got[0] < 38.0 and m.max() == pytest.approx(1.0)
    m, got = _allocate((9.8, 500.0, 0.0, 0.0))
    assert got[0] == pytest.approx(9.8, abs=1e-9)
    assert got[1] == pytest.approx(_b()[1, 1] * 0.5 * 2, rel=1e-12)  # rotors 1, 2 at 0.5; 0, 3 at 0
    np.testing.assert_allclose(m, (0.0, 0.5, 0.5, 0.0), atol=1e-15)


@pytest.mark.parametrize("world", ["ideal", "realistic"])
def test_rotor_model_reproduces_the_virtual_inputs_before_tanh_on_the_paper_cases(world: str) -> None:
    """Each paper case's PD command history (in-process, virtual inputs; in the realistic world with its attitude
    gains and quiet sensors, whose noise keeps the rotors at their limits) driven into two worlds: the
    virtual-input one (its lagged command ``a``, times u_M, before Eq. 3's tanh,
    times the mismatch) and the rotor one (fc's allocation of the same command): wherever no rotor has been at a
    limit for 0.7 s (28 motor time constants: the lag's memory of a clipped command below 1e-12), the rotor
    model's applied inputs are those to 1e-9."""
    book = load_cases()
    quiet = {"sensors": {"position": {"noise_sigma": [0.0] * 3}, "velocity": {"noise_sigma": [0.0] * 3},
                         "attitude": {"noise_sigma": [0.0] * 3}, "rates": {"noise_sigma": [0.0] * 3}}}
    pd = "pd" if world == "ideal" else "pd_lag"  # the realistic world's: PD tuned for lag and delay
    traces = fly_batch(book, [BatchRun(name, pd, world=load_world(world, overrides=quiet)) for name in PAPER_CASES])
    base = load_world(world)
    rotor_world = load_world(world, overrides={"rotors": {"enabled": True}})
    bounds = np.array(PARAMS.input_bounds)
    scale = np.array([1.0 / base.mismatch.mass_scale] + [1.0 / base.mismatch.inertia_scale] * 3)
    b = _b()
    mix = np.linalg.inv(b).ravel()
    spans = {}
    for name, trace in zip(PAPER_CASES, traces, strict=True):
        virtual = World(params=PARAMS, world=base, initial_state=trace.state[0])
        rotors = World(params=PARAMS, world=rotor_world, initial_state=trace.state[0])
        checked = 0
        clipped_row = -10_000
        for row in range(0, trace.t_s.size - 1, virtual.n_steps):
            u = np.clip(trace.u_cmd[row], -bounds, bounds)
            m = np.array(allocation.allocate(mix, *u.tolist()))
            virtual.exchange(tuple((u / bounds).tolist()), True)
            rotors.exchange(tuple(m.tolist()), True)
            free = bool(np.all((m > 0.0) & (m < 1.0))) and np.allclose(b @ m, u, rtol=1e-12, atol=1e-9)
            if not free:
                clipped_row = row
            elif row - clipped_row > 700:
                want = np.array(virtual.actuator_state) * bounds * scale
                np.testing.assert_allclose(rotors.applied, want, rtol=0, atol=1e-9, err_msg=f"{name} row {row}")
                checked += 1
        spans[name] = checked
    assert sum(spans.values()) > 2000, spans  # exchanges compared (the helix's 44 deg tilt keeps rotors at a limit)


def test_scheduled_rotor_fault_takes_effect_at_its_case_time() -> None:
    """Rotor 2 loses 30 % at 0.01 s: before, the hover commands give the hover thrust; from that exchange on,
    rotor 2 delivers 0.7 of its share (U1 = 9.8 (3 + 0.7) / 4), and a roll and pitch moment appear."""
    world = load_world("ideal", overrides={"rotors": {"enabled": True, "fault": {"rotor": 2, "loss": 0.3,
                                                                                 "at_s": 0.01}}})
    w = World(params=PARAMS, world=world, initial_state=(0.0, 0.0, 10.0, *(0.0,) * 9))
    applied = []
    for _ in range(8):
        w.exchange((0.25, 0.25, 0.25, 0.25), True)
        applied.append((w.t_us, w.applied, w.rotor_effectiveness))
    for t_us, u, eff in applied:
        if t_us <= 10_000:
            assert u == pytest.approx((9.8, 0.0, 0.0, 0.0), abs=1e-12) and eff == (1.0, 1.0, 1.0, 1.0)
        else:
            assert u[0] == pytest.approx(9.8 * 3.7 / 4.0, rel=1e-12)
            assert eff == (1.0, 1.0, 0.7, 1.0)
    w.set_rotor_effectiveness(2, 1.0)  # what MAV_CMD_INJECT_FAILURE ok will call
    w.exchange((0.25, 0.25, 0.25, 0.25), True)
    assert w.applied == pytest.approx((9.8, 0.0, 0.0, 0.0), abs=1e-12)


def test_a_stuck_rotor_holds_its_thrust_while_the_commands_change_scheduled_or_commanded() -> None:
    """Rotor 1 stuck at 0.01 s (instant actuators): it keeps the command it was delivering (0.25) while fc's
    commands for it go to 0.9 and 0.0, so its thrust stays T_max / 4 and U1 is 9.8 (0.25 + 3 c) (the other
    three at c); a scheduled ``rotors.fault.stuck`` and MAV_CMD_INJECT_FAILURE motor 2 stuck give the same
    inputs, and ok frees the rotor again."""
    from sitl_common import failures as fl

    def fly(world: World, *, command_at_us: int | None) -> list[tuple[float, ...]]:
        got = []
        for k in range(12):
            if command_at_us is not None and world.t_us == command_at_us:
                assert world.faults.answer((420, fl.UNIT_MOTOR, fl.TYPE_STUCK, 2, 1, 0.25), 0.0)[0] == fl.ACCEPTED
            c = 0.25 if k < 5 else (0.9 if k < 9 else 0.0)
            world.exchange((c, c, c, c), True)
            got.append((world.t_us, c, *world.applied, *world.actuator_state))
        return got

    over = {"rotors": {"enabled": True, "fault": {"rotor": 1, "stuck": True, "at_s": 0.01}}}
    scheduled = World(params=PARAMS, world=load_world("ideal", overrides=over),
                      initial_state=(0.0, 0.0, 10.0, *(0.0,) * 9))
    commanded = World(params=PARAMS, world=load_world("ideal", overrides={"rotors": {"enabled": True}}),
                      initial_state=(0.0, 0.0, 10.0, *(0.0,) * 9))
    sched, cmd = fly(scheduled, command_at_us=None), fly(commanded, command_at_us=10_000)
    assert sched == cmd
    for t_us, c, u1, *_, a0, a1, a2, a3 in sched:
        held = 0.25 if t_us > 10_000 else c
        assert a1 == held and (a0, a2, a3) == (c, c, c)
        assert u1 == pytest.approx(9.8 * (held + 3 * c), rel=1e-12)
    assert commanded.rotor_stuck == (-1.0, 0.25, -1.0, -1.0)
    commanded.faults.answer((420, fl.UNIT_MOTOR, fl.TYPE_OK, 0, 2, 0.0), 0.0)
    commanded.exchange((0.5, 0.5, 0.5, 0.5), True)
    assert commanded.actuator_state == (0.5,) * 4 and commanded.rotor_stuck == (-1.0,) * 4


def test_a_fault_without_rotors_and_a_rotor_mismatch_are_refused() -> None:
    """A rotor fault in a virtual-input world is a config error naming the key; a run whose world and fc disagree
    about rotors is refused before it flies."""
    with pytest.raises(Exception, match=r"rotors\.enabled"):
        load_world("ideal", overrides={"rotors": {"fault": {"loss": 0.2}}})
    book = load_cases()
    with pytest.raises(UnsupportedRunError, match="CA_ROTOR_COUNT"):
        fly_batch(book, [BatchRun("rotor_loe", "pd", scenario_overrides={"world": {"rotors": {"enabled": True}}})])
    with pytest.raises(UnsupportedRunError, match="CA_ROTOR_COUNT"):
        fly_batch(book, [BatchRun("rotor_loe", "pd", fc_overrides={"allocation": {"rotor_count": 4}})])
    with pytest.raises(Exception, match="rotor_count"):
        load_fc_config(overrides={"allocation": {"rotor_count": 3}})


def test_eso_holds_the_hover_through_a_25pct_rotor_loss_where_pd_drifts() -> None:
    """Ideal world, rotor 0 loses 25 % at 5 s: the paper's PD+ESO keeps the hover within 1 cm, PD alone settles
    16 cm off (its steady error: the lost moment over its gains)."""
    book = load_cases()
    scen = {"world": {"rotors": {"enabled": True, "fault": {"rotor": 0, "loss": 0.25, "at_s": 5.0}}}}
    pd, eso = fly_batch(book, [BatchRun("rotor_loe", c, fc_overrides={"allocation": {"rotor_count": 4}},
                                        scenario_overrides=scen) for c in ("pd", "pd_eso")])
    err = {k: np.linalg.norm(t.pos - t.ref_pos, axis=1) for k, t in (("pd", pd), ("eso", eso))}
    assert err["eso"].max() < 0.01
    assert err["pd"][-1] == pytest.approx(0.163, abs=0.005)
    assert err["pd"][pd.t_s < 5.0].max() < 1e-9  # nothing before the fault


def test_ca_parameters_set_the_allocation_and_a_rotor_count_fc_cannot_fly_is_refused() -> None:
    """PARAM_SET CA_ROTOR_COUNT 4 and a moved rotor (CA_ROTOR0_PX, CA_ROTOR2_KM): the cascade allocates with that
    geometry's matrix; CA_ROTOR_COUNT 3 is refused with its reason and the old value stays."""
    from fc.control import kernel as k
    from fc.control.cascade import Cascade
    from fc.params import ParamStore

    store = ParamStore()
    assert store.set("CA_ROTOR_COUNT", 4)[0]
    assert store.set("CA_ROTOR0_PX", 0.2)[0] and store.set("CA_ROTOR2_KM", -0.04)[0]
    ok, why = store.set("CA_ROTOR_COUNT", 3)
    assert not ok and "0 (virtual inputs) or 4" in why and store.get("CA_ROTOR_COUNT") == 4
    cascade = Cascade(store.to_config())
    px, py, km = quad_x_geometry(0.255)
    b = effectiveness(px_m=(0.2, *px[1:]), py_m=py, km_m=(km[0], km[1], -0.04, km[3]), thrust_max_n=T_MAX_N,
                      mass_kg=PARAMS.mass_kg, inertia_kgm2=INERTIA)
    assert cascade.rotors
    p = cascade.arrays[k.S_SIZE:k.S_SIZE + k.P_SIZE]  # the kernel's parameters (fc.control.kernel's layout)
    np.testing.assert_array_equal(p[k.P_EFF:k.P_EFF + 16], b.ravel())
    np.testing.assert_allclose(p[k.P_MIX:k.P_MIX + 16].reshape(4, 4) @ b, np.eye(4), atol=1e-12)
