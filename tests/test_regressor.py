"""The linear-in-parameters dynamics of the adaptive law: Y·θ is MuJoCo's inverse dynamics,
C is Christoffel-consistent (Ṁ − 2C skew), θ folds a welded payload into link 6."""

from __future__ import annotations

import subprocess
import sys

import mujoco
import numpy as np
import pytest

from pumactl.dynamics import Payload
from pumactl.model import load_model
from pumactl.regressor import PARAM_NAMES, RigidBodyRegressor, point_mass_params


def _rigid(payload: Payload | None = None) -> mujoco.MjModel:
    """The arm with damping and friction loss off: rigid body plus armature only."""
    m = load_model(scene=False, friction=True, payload=payload)
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_DAMPER \
        | mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS
    return m


def _states(n: int, seed: int) -> list[tuple[np.ndarray, ...]]:
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-np.pi, np.pi, 6), rng.uniform(-3, 3, 6), rng.uniform(-3, 3, 6),
             rng.uniform(-20, 20, 6)) for _ in range(n)]


@pytest.fixture(scope="module")
def nominal() -> tuple[mujoco.MjModel, RigidBodyRegressor]:
    m = _rigid()
    return m, RigidBodyRegressor(m)


@pytest.mark.parametrize("payload", [None, Payload.paper()], ids=["nominal", "payload"])
def test_y_q_qd_qd_qdd_times_theta_is_mj_inverse_to_1e_9(payload):
    m = _rigid(payload)
    reg = RigidBodyRegressor(m)
    d = mujoco.MjData(m)
    worst = 0.0
    for q, qd, _, qdd in _states(25, seed=7):
        d.qpos[:], d.qvel[:], d.qacc[:] = q, qd, qdd
        mujoco.mj_inverse(m, d)
        tau = reg.slotine_li(q, qd, qd, qdd) @ reg.theta + reg.armature * qdd
        worst = max(worst, float(np.max(np.abs(tau - d.qfrc_inverse))))
    assert worst <= 1e-9, worst
    assert np.array_equal(reg.armature, m.dof_armature)


def test_the_velocity_term_is_the_christoffel_c_times_qr_dot_not_c_of_qr(nominal):
    # Y(q, q̇, q̇_r, 0)·θ − g(q) = C(q, q̇)·q̇_r with Pinocchio's Christoffel C; a regressor
    # built from rnea(q, q̇_r, ·) would give C(q, q̇_r)·q̇_r instead (checked to differ).
    _, reg = nominal
    worst = 0.0
    for q, qd, qr_d, _ in _states(10, seed=8):
        g = reg.rnea_regressor(q, np.zeros(6), np.zeros(6)) @ reg.theta
        got = reg.slotine_li(q, qd, qr_d, np.zeros(6)) @ reg.theta - g
        want = reg.coriolis(q, qd) @ qr_d
        worst = max(worst, float(np.max(np.abs(got - want))))
        assert np.max(np.abs(reg.coriolis(q, qr_d) @ qr_d - want)) > 1e-3
    assert worst <= 1e-9, worst


def test_m_dot_minus_2c_is_skew_symmetric_to_1e_9(nominal):
    m, reg = nominal
    d = mujoco.MjData(m)

    def mass(q: np.ndarray) -> np.ndarray:
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        out = np.empty((6, 6))
        mujoco.mj_fullM(m, d, out)
        return out

    h = 1e-5
    worst = 0.0
    for q, qd, _, _ in _states(10, seed=9):
        # Ṁ along q̇ by a 4th-order central difference of MuJoCo's own M (not Pinocchio's);
        # C from the law's regressor (column k: the velocity term with q̇_r = unit vector k)
        m_dot = (8 * (mass(q + h * qd) - mass(q - h * qd))
                 - (mass(q + 2 * h * qd) - mass(q - 2 * h * qd))) / (12 * h)
        g = reg.rnea_regressor(q, np.zeros(6), np.zeros(6)) @ reg.theta
        c = np.column_stack([reg.slotine_li(q, qd, unit, np.zeros(6)) @ reg.theta - g
                             for unit in np.eye(6)])
        n = m_dot - 2 * c
        worst = max(worst, float(np.max(np.abs(n + n.T))))
        assert np.max(np.abs(n)) > 0.1  # not trivially zero
    assert worst <= 1e-9, worst


def test_a_welded_payload_adds_its_point_mass_parameters_to_link_6_only(nominal):
    _, reg = nominal
    loaded = RigidBodyRegressor(_rigid(Payload.paper()))
    delta = loaded.theta - reg.theta
    assert np.allclose(delta[:50], 0.0, atol=1e-15)
    assert np.allclose(delta[50:], point_mass_params(6.0, [0.0, 0.0, 0.1]), atol=1e-12)
    assert loaded.link_params(loaded.theta, 6)["m"] == pytest.approx(6.09)
    assert np.allclose(point_mass_params(6.0, [0, 0, 0.1]), [6, 0, 0, 0.6, 0.06, 0, 0.06, 0,
                                                             0, 0], rtol=0, atol=1e-15)
    assert len(PARAM_NAMES) == 10


def test_theta_follows_the_nominal_models_masses_not_the_file(nominal):
    m, reg = nominal
    heavier = _rigid()
    heavier.body_mass[:] *= 1.2
    scaled = RigidBodyRegressor(heavier)
    masses = scaled.theta[0::10]
    assert np.allclose(masses, 1.2 * reg.theta[0::10])


def test_a_non_hinge_model_is_refused_naming_the_joint():
    m = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body name='b'><joint name='slider' type='slide'/>"
        "<geom size='0.1' mass='1'/></body></worldbody></mujoco>")
    with pytest.raises(ValueError, match="joint 'slider' is not a hinge"):
        RigidBodyRegressor(m)


def test_importing_pumactl_and_its_cli_does_not_import_pinocchio():
    code = ("import sys, pumactl.cli, pumactl.regressor, pumactl.controllers.registry; "
            "print('pinocchio' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "False"


def test_mass_matrix_is_mujocos_full_m_with_armature(nominal):
    m, reg = nominal
    d = mujoco.MjData(m)
    full = np.zeros((6, 6))
    for q, _, _, _ in _states(5, seed=12):
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        assert np.max(np.abs(reg.mass_matrix(q) - full)) <= 1e-12
