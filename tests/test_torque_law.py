"""The torque-law interface: the nominal-model view against its defining identities, the
returned-output rule, computed torque as a torque law, and PD + gravity compensation."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from pumactl import params
from pumactl.controllers import PDLaw
from pumactl.controllers.base import OuterLoopLaw
from pumactl.controllers.ctc import ComputedTorque, as_torque_law
from pumactl.controllers.pdg import DEFAULT_PDG_KD, DEFAULT_PDG_KP, PDGravityLaw
from pumactl.controllers.torque import (
    LawOutputError,
    NominalModel,
    Reference,
    TorqueLaw,
    take_output,
)
from pumactl.model import load_model, set_friction

RNG = np.random.default_rng(7)
STATES = [(RNG.uniform(-np.pi, np.pi, 6), RNG.uniform(-2, 2, 6), RNG.uniform(-5, 5, 6))
          for _ in range(4)]


@pytest.fixture(scope="module")
def view() -> NominalModel:
    return NominalModel(load_model(scene=False), control_period_s=0.002)


@pytest.mark.parametrize("state", STATES)
def test_inverse_is_M_qdd_plus_bias_and_gravity_is_bias_at_rest(view, state) -> None:
    q, qd, qdd = state
    M = view.M(q)
    np.testing.assert_allclose(M, M.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    np.testing.assert_allclose(view.inverse(q, qd, qdd), M @ qdd + view.bias(q, qd),
                               rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(view.gravity(q), view.bias(q, np.zeros(6)), atol=1e-12)
    # M's columns from inverse dynamics alone (independent of mj_crb/mj_fullM)
    base = view.inverse(q, qd, np.zeros(6))
    cols = np.column_stack([view.inverse(q, qd, np.eye(6)[i]) - base for i in range(6)])
    np.testing.assert_allclose(M, cols, atol=1e-9)


def test_M_includes_the_reflected_motor_inertia(view) -> None:
    m = load_model(scene=False)
    m.dof_armature[:] = 0.0
    bare = NominalModel(m).M(params.Q_GOAL_RAD)
    np.testing.assert_allclose(np.diag(view.M(params.Q_GOAL_RAD)) - np.diag(bare),
                               load_model(scene=False).dof_armature, rtol=1e-12)
    assert np.all(load_model(scene=False).dof_armature > 0)


def test_gravity_holds_the_arm_at_rest(view) -> None:
    """Applying g(q) to a free model at rest at q gives zero acceleration."""
    m = load_model(scene=False)
    d = mujoco.MjData(m)
    q = STATES[0][0]
    d.qpos[:] = q
    d.qfrc_applied[:] = view.gravity(q)
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.qacc, 0.0, atol=1e-9)


def test_bias_includes_the_nominal_viscous_friction() -> None:
    m = load_model(scene=False)
    set_friction(m, True)
    m.dof_frictionloss[:] = 0.0  # viscous only: bias is linear in qd's damping term
    with_b = NominalModel(m)
    without = NominalModel(load_model(scene=False))
    q, qd, _ = STATES[1]
    np.testing.assert_allclose(with_b.bias(q, qd) - without.bias(q, qd),
                               m.dof_damping * qd, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("state", STATES[:2])
def test_jacobian_and_its_derivative_against_finite_differences(view, state) -> None:
    q, qd, _ = state
    J = view.jacobian(q)
    h = 1e-6
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        p1, r1 = view.flange_pose(q + dq)
        p0, r0 = view.flange_pose(q - dq)
        np.testing.assert_allclose((p1 - p0) / (2 * h), J[:3, i], atol=1e-7)
        w = r1 @ r0.T  # rotation over 2h, world frame: skew(omega)·2h to first order
        omega = np.array([w[2, 1] - w[1, 2], w[0, 2] - w[2, 0], w[1, 0] - w[0, 1]]) / 2
        np.testing.assert_allclose(omega / (2 * h), J[3:, i], atol=1e-6)
    Jdot = view.jacobian_dot(q, qd)
    fd = (view.jacobian(q + h * qd) - view.jacobian(q - h * qd)) / (2 * h)
    np.testing.assert_allclose(Jdot, fd, atol=1e-6)


def test_every_call_returns_a_new_array(view) -> None:
    q = STATES[0][0]
    a = view.gravity(q)
    b = view.gravity(STATES[1][0])
    assert not np.shares_memory(a, b) and not np.allclose(a, b)


def test_a_returned_array_is_used_and_a_bad_one_names_the_law() -> None:
    out = np.zeros(6)
    take_output([1, 2, 3, 4, 5, 6], out, PDLaw(), "u")
    assert out.tolist() == [1, 2, 3, 4, 5, 6]
    take_output(None, out, PDLaw(), "u")
    assert out.tolist() == [1, 2, 3, 4, 5, 6]
    with pytest.raises(LawOutputError, match=r"law 'pd' returned shape \(3,\) for tau"):
        take_output(np.zeros(3), out, PDLaw(), "tau")
    with pytest.raises(LawOutputError, match="returned str"):
        take_output("x", out, PDLaw(), "u")


class _ReturnsU(OuterLoopLaw):
    name = "returns-u"

    def compute(self, e, de, dt, out):
        return 100.0 * e + 20.0 * de  # a new array: out is never written

    def params(self):
        return {}


def test_an_outer_loop_law_that_returns_u_has_it_used_by_its_kernel() -> None:
    err = np.array([np.arange(6.0), np.ones(6)])
    u = np.zeros(6)
    _ReturnsU().kernel(0.001)(err, u)
    np.testing.assert_array_equal(u, 100.0 * err[0] + 20.0 * err[1])


def test_computed_torque_is_a_torque_law_that_matches_mj_inverse(view) -> None:
    q, qd, qdd = STATES[2]
    ref = Reference(q + 0.1, qd - 0.2, qdd, 0.0)
    ctc = as_torque_law(PDLaw(100.0, 20.0))
    assert isinstance(ctc, ComputedTorque) and isinstance(ctc, TorqueLaw)
    assert as_torque_law(ctc) is ctc and ctc.name == "pd"
    ctc.reset(view)
    out = np.zeros(6)
    ctc.torque(0.0, q, qd, ref, view, out)
    u = 100.0 * (ref.q - q) + 20.0 * (ref.qd - qd)
    np.testing.assert_allclose(out, view.M(q) @ (qdd + u) + view.bias(q, qd), atol=1e-9)
    # the prebound step kernel: bit for bit the same
    kern = ctc.step_kernel(view, np.stack([ref.q, ref.qd])[None], qdd[None])
    tau = np.zeros(6)
    kern(0, np.stack([q, qd]), tau)
    np.testing.assert_array_equal(tau, out)
    with pytest.raises(ValueError, match="TorqueLaw or an OuterLoopLaw"):
        as_torque_law("pd")


def test_pdg_is_pd_plus_the_nominal_gravity(view) -> None:
    q, qd, qdd = STATES[3]
    ref = Reference(q + RNG.uniform(-0.1, 0.1, 6), RNG.uniform(-1, 1, 6), qdd, 0.5)
    law = PDGravityLaw()
    assert law.params() == {"kp": list(DEFAULT_PDG_KP), "kd": list(DEFAULT_PDG_KD)}
    out = np.full(6, np.nan)
    law.torque(0.5, q, qd, ref, view, out)
    kp, kd = np.array(DEFAULT_PDG_KP), np.array(DEFAULT_PDG_KD)
    d = mujoco.MjData(view.mjmodel)
    d.qpos[:] = q
    mujoco.mj_inverse(view.mjmodel, d)  # qvel = qacc = 0: the gravity torque
    np.testing.assert_allclose(out, kp * (ref.q - q) + kd * (ref.qd - qd) + d.qfrc_inverse,
                               rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="kp"):
        PDGravityLaw(kp=-1.0)


def test_pdg_default_gains_are_the_pd_ctc_poles_scaled_by_the_inertia_at_the_goal(view):
    diag = np.diag(view.M(params.Q_GOAL_RAD))
    np.testing.assert_allclose(DEFAULT_PDG_KP, 100.0 * diag, rtol=0.03)
    np.testing.assert_allclose(DEFAULT_PDG_KD, 20.0 * diag, rtol=0.03)
