"""The numpy Newton–Euler reference against Corke's toolbox, and params.py against the table.

Reference data (``tests/data``): ``akb_params.json`` (the AKB table as RTB-MATLAB
``mdl_puma560akb.m`` builds ``p560m``), ``rne_reference.json`` (roboticstoolbox-python 1.5.0
torques, mass matrices and poses) and ``kinematics_reference.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pumactl import dynamics, params
from pumactl.dynamics import Payload
from pumactl.trajectory import jtraj

DATA = Path(__file__).parent / "data"
AKB = json.loads((DATA / "akb_params.json").read_text())
RNE = json.loads((DATA / "rne_reference.json").read_text())
KIN = json.loads((DATA / "kinematics_reference.json").read_text())
STATES = RNE["public"]
STATE_IDS = [s["id"] for s in STATES]
JOINTS = AKB["joints"]

TAU_TOL_NM = 1e-8
INERTIA_TOL = 1e-10
POSE_TOL = 1e-9

# variant name -> rne keyword arguments (None: gravity_torque)
BASE_VARIANTS: dict[str, dict[str, object] | None] = {
    "gravity_only": None,
    "rigid": {"motor_inertia": False},
    "rigid_jm": {"motor_inertia": True},
    "rigid_jm_fric": {"motor_inertia": True, "friction": True, "coulomb": "asymmetric"},
}
PAYLOAD_SUFFIXES = {"": None, "__payload_combine": "combine", "__payload_overwrite": "overwrite"}
VARIANTS = [b + s for b in BASE_VARIANTS for s in PAYLOAD_SUFFIXES]


def _torque(state: dict, variant: str) -> np.ndarray:
    base, _, suffix = variant.partition("__")
    mode = PAYLOAD_SUFFIXES["__" + suffix] if suffix else None
    kw: dict[str, object] = {}
    if mode is not None:
        kw = {"payload": Payload.paper(), "payload_mode": mode}
    opts = BASE_VARIANTS[base]
    if opts is None:
        return dynamics.gravity_torque(state["q"], **kw)
    return dynamics.rne(state["q"], state["qd"], state["qdd"], **opts, **kw)


# ---------------------------------------------------------------------------------------------
# params.py is the AKB table


def _col(key: str) -> np.ndarray:
    return np.array([j[key] for j in JOINTS], dtype=float)


def _borrowed(key: str) -> np.ndarray:
    return np.array([j["borrowed_from_mdl_puma560"][key] for j in JOINTS], dtype=float)


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("a_prev", params.A_PREV_M),
        ("alpha_prev", params.ALPHA_PREV_RAD),
        ("d", params.D_M),
        ("theta_offset", params.THETA_OFFSET_RAD),
        ("m", params.MASS_KG),
        ("Jm", params.JM_KGM2),
        ("G", params.GEAR_RATIO),
        ("armature_link_side_G2Jm", params.armature_kgm2()),
    ],
)
def test_params_scalar_columns_equal_akb_table(key: str, value: np.ndarray) -> None:
    np.testing.assert_allclose(value, _col(key), rtol=1e-12, atol=1e-15)


def test_params_centres_of_mass_equal_akb_table() -> None:
    np.testing.assert_allclose(params.COM_M, [j["r"] for j in JOINTS], rtol=0, atol=1e-15)


def test_params_inertias_equal_akb_table_and_are_diagonal() -> None:
    for i, j in enumerate(JOINTS):
        np.testing.assert_allclose(np.diag(params.INERTIA_DIAG_KGM2[i]), j["I33"], atol=1e-15)
        np.testing.assert_allclose(j["I6_Ixx_Iyy_Izz_Ixy_Iyz_Ixz"][3:], 0.0)


def test_params_borrowed_friction_equals_mdl_puma560_values() -> None:
    np.testing.assert_allclose(params.B_MOTOR_NMS_PER_RAD, _borrowed("B"), rtol=1e-12)
    tc = np.array([j["borrowed_from_mdl_puma560"]["Tc_plus_minus"] for j in JOINTS])
    np.testing.assert_allclose(params.TC_POS_MOTOR_NM, tc[:, 0], rtol=1e-12)
    np.testing.assert_allclose(params.TC_NEG_MOTOR_NM, tc[:, 1], rtol=1e-12)


def test_params_derived_link_side_friction_equals_table() -> None:
    np.testing.assert_allclose(
        params.viscous_nms_per_rad(), _borrowed("viscous_link_side_G2B"), rtol=1e-12
    )
    coul = np.array(
        [j["borrowed_from_mdl_puma560"]["coulomb_link_side_absG_Tc_plus_minus"] for j in JOINTS]
    )
    pos, neg = params.coulomb_link_nm()
    np.testing.assert_allclose(pos, coul[:, 0], rtol=1e-12)
    np.testing.assert_allclose(neg, coul[:, 1], rtol=1e-12)
    np.testing.assert_allclose(params.coulomb_symmetric_nm(), (coul[:, 0] - coul[:, 1]) / 2)


def test_params_akb_file_itself_has_no_friction() -> None:
    assert all(j["B"] == 0.0 and j["Tc_plus_minus"] == [0.0, 0.0] for j in JOINTS)


def test_params_gravity_payload_and_ready_pose_equal_references() -> None:
    assert params.GRAVITY_MPS2 == pytest.approx(-RNE["gravity_world"][2], abs=0)
    assert params.GRAVITY_MPS2 == AKB["gravity"]["matlab_robot.gravity_default"][2]
    assert params.PAYLOAD_MASS_KG == RNE["payload"]["mass"]
    np.testing.assert_array_equal(params.PAYLOAD_POS_M, RNE["payload"]["pos_link6_frame"])
    np.testing.assert_allclose(params.Q_READY_RAD, AKB["poses"]["qr"], atol=1e-15)
    np.testing.assert_allclose(params.Q_GOAL_PAPER_RAD, KIN["qf"]["q"], atol=0)


# ---------------------------------------------------------------------------------------------
# inverse dynamics against RTB


@pytest.mark.parametrize("variant", VARIANTS)
def test_rne_matches_toolbox_torques_for_every_public_state(variant: str) -> None:
    worst = 0.0
    for s in STATES:
        tau = _torque(s, variant)
        assert tau.shape == (6,)
        worst = max(worst, float(np.max(np.abs(tau - s["tau"][variant]))))
    assert worst <= TAU_TOL_NM, f"{variant}: max |error| {worst:.3e} N·m"


@pytest.mark.parametrize("variant", [v for v in VARIANTS if not v.startswith("gravity")])
def test_rne_batch_of_states_equals_state_by_state(variant: str) -> None:
    base, _, suffix = variant.partition("__")
    kw = dict(BASE_VARIANTS[base] or {})
    if suffix:
        kw.update(payload=Payload.paper(), payload_mode=PAYLOAD_SUFFIXES["__" + suffix])
    q = np.array([s["q"] for s in STATES])
    qd = np.array([s["qd"] for s in STATES])
    qdd = np.array([s["qdd"] for s in STATES])
    tau = dynamics.rne(q, qd, qdd, **kw)
    assert tau.shape == (len(STATES), 6)
    np.testing.assert_allclose(tau, [s["tau"][variant] for s in STATES], rtol=0, atol=TAU_TOL_NM)


def test_mass_matrix_without_motor_inertia_matches_toolbox_inertia() -> None:
    for s in STATES:
        m = dynamics.mass_matrix(s["q"], motor_inertia=False)
        np.testing.assert_allclose(m, s["inertia_rigid"], rtol=0, atol=INERTIA_TOL, err_msg=s["id"])


def test_mass_matrix_with_motor_inertia_adds_reflected_rotor_diagonal() -> None:
    q = STATES[0]["q"]
    diff = dynamics.mass_matrix(q) - dynamics.mass_matrix(q, motor_inertia=False)
    np.testing.assert_allclose(diff, np.diag(params.armature_kgm2()), atol=1e-13)


def test_mass_matrix_batch_has_shape_n_6_6_and_equals_single() -> None:
    q = np.array([s["q"] for s in STATES[:4]])
    m = dynamics.mass_matrix(q, payload=Payload.paper())
    assert m.shape == (4, 6, 6)
    for k in range(4):
        np.testing.assert_array_equal(m[k], dynamics.mass_matrix(q[k], payload=Payload.paper()))


@pytest.mark.parametrize("mode", ["combine", "overwrite"])
@pytest.mark.parametrize("motor_inertia", [False, True])
def test_mass_matrix_is_symmetric_positive_definite_on_random_states(
    mode: str, motor_inertia: bool
) -> None:
    rng = np.random.default_rng(7)
    q = rng.uniform(-np.pi, np.pi, size=(50, 6))
    m = dynamics.mass_matrix(q, motor_inertia=motor_inertia, payload=Payload.paper(),
                             payload_mode=mode)
    np.testing.assert_allclose(m, np.swapaxes(m, 1, 2), rtol=0, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(m) > 0.0)


def test_rne_decomposes_into_mass_matrix_times_qdd_plus_coriolis_gravity() -> None:
    for s in STATES:
        tau = dynamics.rne(s["q"], s["qd"], s["qdd"], payload=Payload.paper())
        m = dynamics.mass_matrix(s["q"], payload=Payload.paper())
        n = dynamics.coriolis_gravity(s["q"], s["qd"], payload=Payload.paper())
        np.testing.assert_allclose(m @ np.array(s["qdd"]) + n, tau, rtol=0, atol=1e-11)


def test_gravity_torque_equals_rne_at_rest_and_vanishes_without_gravity() -> None:
    q = STATES[1]["q"]
    z = np.zeros(6)
    np.testing.assert_array_equal(dynamics.gravity_torque(q), dynamics.rne(q, z, z))
    np.testing.assert_allclose(dynamics.gravity_torque(q, gravity=0.0), 0.0, atol=0)


def _potential_energy(q: np.ndarray) -> float:
    frames = dynamics.link_frames(q)
    z_com = np.einsum("ij,ij->i", frames[:, 2, :3], params.COM_M) + frames[:, 2, 3]
    return float(params.GRAVITY_MPS2 * params.MASS_KG @ z_com)


def test_gravity_torque_is_gradient_of_potential_energy_with_gravity_along_minus_z() -> None:
    # V(q) = Σ m_i g z_com,i for gravity pointing −z; the holding torque is +dV/dq.
    rng = np.random.default_rng(3)
    h = 1e-6
    for q in rng.uniform(-np.pi, np.pi, size=(5, 6)):
        grad = np.array([
            (_potential_energy(q + h * e) - _potential_energy(q - h * e)) / (2 * h)
            for e in np.eye(6)
        ])
        np.testing.assert_allclose(dynamics.gravity_torque(q), grad, rtol=0, atol=1e-7)
    # q = 0: upper arm along +x, shoulder axis +y, so holding it up needs tau_2 < 0.
    assert dynamics.gravity_torque(np.zeros(6))[1] < 0.0
    flipped = dynamics.gravity_torque(np.zeros(6), gravity=-params.GRAVITY_MPS2)
    np.testing.assert_allclose(flipped, -dynamics.gravity_torque(np.zeros(6)), atol=1e-14)


def test_symmetric_coulomb_is_mean_magnitude_times_sign_of_velocity() -> None:
    s = STATES[0]
    qd = np.array(s["qd"])
    qd[2] = 0.0
    no_fric = dynamics.rne(s["q"], qd, s["qdd"])
    sym = dynamics.rne(s["q"], qd, s["qdd"], friction=True, coulomb="symmetric")
    expected = params.viscous_nms_per_rad() * qd + params.coulomb_symmetric_nm() * np.sign(qd)
    np.testing.assert_allclose(sym - no_fric, expected, rtol=0, atol=1e-12)
    assert sym[2] - no_fric[2] == 0.0


def test_asymmetric_coulomb_is_zero_at_zero_velocity_and_signed_by_velocity() -> None:
    q = np.zeros(6)
    z = np.zeros(6)
    pos, neg = params.coulomb_link_nm()
    base = dynamics.rne(q, z, z)
    np.testing.assert_array_equal(dynamics.rne(q, z, z, friction=True), base)
    tiny = np.full(6, 1e-12)
    np.testing.assert_allclose(dynamics.rne(q, tiny, z, friction=True) - dynamics.rne(q, tiny, z),
                               pos + params.viscous_nms_per_rad() * tiny, atol=1e-12)
    np.testing.assert_allclose(
        dynamics.rne(q, -tiny, z, friction=True) - dynamics.rne(q, -tiny, z),
        neg - params.viscous_nms_per_rad() * tiny, atol=1e-12,
    )


def test_zero_mass_payload_combine_changes_nothing() -> None:
    s = STATES[2]
    empty = Payload(0.0, [0.3, -0.2, 0.1])
    np.testing.assert_allclose(
        dynamics.rne(s["q"], s["qd"], s["qdd"], payload=empty),
        dynamics.rne(s["q"], s["qd"], s["qdd"]), rtol=0, atol=1e-13,
    )


def test_payload_paper_is_6kg_at_10cm_along_link6_z() -> None:
    p = Payload.paper()
    assert p.mass_kg == params.PAYLOAD_MASS_KG == 6.0
    np.testing.assert_array_equal(p.pos_m, [0.0, 0.0, 0.1])


# ---------------------------------------------------------------------------------------------
# forward kinematics


def test_fkine_matches_toolbox_end_effector_pose_of_every_state() -> None:
    for s in STATES:
        np.testing.assert_allclose(dynamics.fkine(s["q"]), s["fkine_ee"], rtol=0, atol=POSE_TOL,
                                   err_msg=s["id"])


@pytest.mark.parametrize("pose", ["q0", "qf", "qr"])
def test_fkine_matches_kinematics_reference_poses(pose: str) -> None:
    ref = KIN[pose]
    np.testing.assert_allclose(dynamics.fkine(ref["q"]), ref["fkine_ee"], rtol=0, atol=POSE_TOL)


@pytest.mark.parametrize("pose", ["q0", "qf"])
def test_link_frames_match_kinematics_reference_for_each_link(pose: str) -> None:
    ref = KIN[pose]
    frames = dynamics.link_frames(ref["q"])
    assert frames.shape == (6, 4, 4)
    for i in range(6):
        np.testing.assert_allclose(frames[i], ref["link_frames"][i], rtol=0, atol=POSE_TOL,
                                   err_msg=f"{pose} link {i + 1}")


def test_fkine_batch_has_shape_n_4_4_and_equals_single() -> None:
    q = np.array([s["q"] for s in STATES])
    t = dynamics.fkine(q)
    assert t.shape == (len(STATES), 4, 4)
    assert dynamics.link_frames(q).shape == (len(STATES), 6, 4, 4)
    for k, s in enumerate(STATES):
        np.testing.assert_allclose(t[k], s["fkine_ee"], rtol=0, atol=POSE_TOL)


# ---------------------------------------------------------------------------------------------
# the paper's disturbance vector


def test_paper_disturbance_is_ten_percent_of_signed_peak_torque_of_normalised_jtraj() -> None:
    # Recipe spelled out: jtraj over normalised time (n = 11), p560m as defined (motor
    # inertia, no friction, no payload), signed peak per joint, 10 %.
    q, qd, qdd = jtraj(np.zeros(6), params.Q_GOAL_PAPER_RAD, 11)
    tau = dynamics.rne(q, qd, qdd, motor_inertia=True, friction=False)
    peak = tau[np.argmax(np.abs(tau), axis=0), np.arange(6)]
    np.testing.assert_allclose(0.1 * peak, params.PAPER_DISTURBANCE_NM, rtol=0, atol=0.01)
    np.testing.assert_array_equal(dynamics.paper_disturbance(), 0.1 * peak)


def test_paper_disturbance_computation_keeps_the_intermediates() -> None:
    c = dynamics.paper_disturbance_computation()
    assert c.fraction == 0.1
    assert c.tau_nm.shape == (11, 6)
    np.testing.assert_array_equal(c.peak_nm, c.tau_nm[c.peak_index, np.arange(6)])
    np.testing.assert_array_equal(c.disturbance_nm, 0.1 * c.peak_nm)
    assert np.all(np.abs(c.peak_nm) == np.max(np.abs(c.tau_nm), axis=0))
    # the move's samples are the reference's jtraj states: torques agree with RTB there too
    for s in STATES:
        if s["kind"] == "paper_jtraj_n11":
            k = int(s["id"].removeprefix("jtraj"))
            np.testing.assert_allclose(c.tau_nm[k], s["tau"]["rigid_jm"], rtol=0, atol=TAU_TOL_NM)


# ---------------------------------------------------------------------------------------------
# argument checks


@pytest.mark.parametrize(
    ("bad", "arg"),
    [
        ({"q": np.zeros(5)}, "q"),
        ({"qd": np.zeros((2, 7))}, "qd"),
        ({"qdd": [0, 0, 0, 0, 0, np.nan]}, "qdd"),
        ({"q": [0, 0, 0, 0, 0, np.inf]}, "q"),
        ({"qd": "fast"}, "qd"),
        ({"qdd": np.zeros((2, 2, 6))}, "qdd"),
    ],
)
def test_rne_rejects_malformed_states_naming_the_argument(bad: dict, arg: str) -> None:
    kw = {"q": np.zeros(6), "qd": np.zeros(6), "qdd": np.zeros(6)} | bad
    with pytest.raises(ValueError, match=rf"^{arg} must"):
        dynamics.rne(kw["q"], kw["qd"], kw["qdd"])


def test_rne_rejects_mismatched_batch_sizes() -> None:
    with pytest.raises(ValueError, match="batch sizes differ"):
        dynamics.rne(np.zeros((3, 6)), np.zeros((4, 6)), np.zeros(6))


def test_rne_broadcasts_a_single_state_against_a_batch() -> None:
    qdd = np.eye(6)
    tau = dynamics.rne(np.zeros(6), np.zeros(6), qdd)
    assert tau.shape == (6, 6)
    np.testing.assert_allclose(tau[2], dynamics.rne(np.zeros(6), np.zeros(6), qdd[2]))


def test_unknown_mode_names_list_the_valid_ones() -> None:
    z = np.zeros(6)
    with pytest.raises(ValueError, match=r"payload_mode must be one of \['combine', 'overwrite'\]"):
        dynamics.rne(z, z, z, payload=Payload.paper(), payload_mode="replace")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"coulomb must be one of \['asymmetric', 'symmetric'\]"):
        dynamics.rne(z, z, z, friction=True, coulomb="mean")  # type: ignore[arg-type]


def test_bad_gravity_and_payload_type_are_rejected() -> None:
    z = np.zeros(6)
    with pytest.raises(ValueError, match="gravity must be finite"):
        dynamics.rne(z, z, z, gravity=float("nan"))
    with pytest.raises(ValueError, match="payload must be a Payload"):
        dynamics.rne(z, z, z, payload=(6.0, [0, 0, 0.1]))  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("mass", "pos", "arg"),
    [
        (-1.0, [0, 0, 0.1], "mass_kg"),
        (float("nan"), [0, 0, 0.1], "mass_kg"),
        ("six", [0, 0, 0.1], "mass_kg"),
        (6.0, [0, 0.1], "pos_m"),
        (6.0, [0, 0, float("inf")], "pos_m"),
        (6.0, [[0, 0, 0.1]], "pos_m"),
    ],
)
def test_payload_rejects_bad_mass_or_position_naming_the_field(
    mass: object, pos: object, arg: str
) -> None:
    with pytest.raises(ValueError, match=rf"^{arg} must"):
        Payload(mass, pos)  # type: ignore[arg-type]


def test_fkine_and_mass_matrix_reject_bad_q() -> None:
    with pytest.raises(ValueError, match=r"^q must have shape \(6,\) or \(n, 6\)"):
        dynamics.fkine(np.zeros(3))
    with pytest.raises(ValueError, match="^q must be finite"):
        dynamics.mass_matrix([np.nan] * 6)


def test_paper_disturbance_rejects_bad_fraction_and_sample_count() -> None:
    with pytest.raises(ValueError, match="^fraction must be >= 0"):
        dynamics.paper_disturbance(-0.1)
    with pytest.raises(ValueError, match="^n must be an integer"):
        dynamics.paper_disturbance(0.1, 11.5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^t as a sample count must be an integer >= 2"):
        dynamics.paper_disturbance(0.1, 1)


def test_payloads_compare_by_value_and_are_hashable() -> None:
    assert Payload(6.0, [0, 0, 0.1]) == Payload.paper()
    assert Payload(6.0, [0, 0, 0.2]) != Payload.paper()
    assert len({Payload.paper(), Payload.paper()}) == 1


def test_inertial_parameters_combine_gives_toolbox_combined_link6() -> None:
    # RTB-python 1.5.0 payload(): m6 = 6.09, r6 = [0, 0, 0.098995...]
    mass, com, inertia = dynamics.inertial_parameters(Payload.paper(), "combine")
    assert mass[5] == pytest.approx(6.09, abs=1e-12)
    np.testing.assert_allclose(com[5], [0, 0, (0.09 * 0.032 + 6 * 0.1) / 6.09], atol=1e-15)
    assert com[5][2] == pytest.approx(0.098995, abs=1e-6)
    np.testing.assert_allclose(inertia[5], inertia[5].T, atol=0)
    np.testing.assert_array_equal(mass[:5], params.MASS_KG[:5])
    m_o, c_o, i_o = dynamics.inertial_parameters(Payload.paper(), "overwrite")
    assert m_o[5] == 6.0
    np.testing.assert_array_equal(c_o[5], params.PAYLOAD_POS_M)
    np.testing.assert_array_equal(i_o[5], np.diag(params.INERTIA_DIAG_KGM2[5]))
