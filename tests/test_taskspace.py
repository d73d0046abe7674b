"""Task-space torque laws (pumactl.controllers.taskspace): operational space and Cartesian PD."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pumactl import kinematics as kin
from pumactl.controllers import make_law
from pumactl.controllers.taskspace import (
    DEFAULT_CPD_KD,
    DEFAULT_CPD_KP,
    CartesianPDLaw,
    OperationalSpaceLaw,
    damped_inverse,
)
from pumactl.controllers.torque import NominalModel, Reference
from pumactl.model import load_model, pose
from pumactl.references import CartesianCircle
from pumactl.simulate import simulate


@pytest.fixture(scope="module")
def model() -> NominalModel:
    return NominalModel(load_model(scene=False))


def _states(rng: np.random.Generator):
    """(q, qd, reference) near the nominal pose qn: non-singular, a small error."""
    q = pose("qn") + rng.normal(0.0, 0.3, 6)
    qd = rng.normal(0.0, 0.5, 6)
    ref = Reference(q + rng.normal(0.0, 0.05, 6), qd + rng.normal(0.0, 0.1, 6),
                    rng.normal(0.0, 1.0, 6), 0.0)
    return q, qd, ref


def _errors(q, qd, ref):
    """e, ė from the numpy D-H kinematics (independent of the MuJoCo view the laws use)."""
    t, t_d = kin.fkine(q), kin.fkine(ref.q)
    e = np.r_[t_d[:3, 3] - t[:3, 3],
              Rotation.from_matrix(t_d[:3, :3] @ t[:3, :3].T).as_rotvec()]
    return e, t, t_d


def _jdot_qd(model, q, qd, eps=1e-6):
    return (model.jacobian(q + eps * qd) - model.jacobian(q - eps * qd)) / (2 * eps) @ qd


def test_osc_is_khatibs_law(model):
    """tau = Jᵀ·Λ·(ẍ_d + Kv·ė + Kp·e − J̇·q̇) + b with Λ = (J·M⁻¹·Jᵀ)⁻¹, rebuilt from the
    D-H kinematics, M, b and finite-difference J̇."""
    rng = np.random.default_rng(1)
    law = OperationalSpaceLaw(kp=[100, 120, 80, 60, 50, 40], kv=[20, 21, 19, 15, 14, 13])
    for _ in range(8):
        q, qd, ref = _states(rng)
        e, _, _ = _errors(q, qd, ref)
        j, j_d = model.jacobian(q), model.jacobian(ref.q)
        de = j_d @ ref.qd - j @ qd
        xdd_d = j_d @ ref.qdd + _jdot_qd(model, ref.q, ref.qd)
        a = xdd_d + law.kv * de + law.kp * e - _jdot_qd(model, q, qd)
        m = model.M(q)
        lam = np.linalg.inv(j @ np.linalg.solve(m, j.T))
        want = j.T @ lam @ a + model.bias(q, qd)
        got = np.empty(6)
        law.torque(0.0, q, qd, ref, model, got)
        assert np.allclose(got, want, rtol=1e-6, atol=1e-6), (got, want)


def test_cartesian_pd_is_a_spring_and_damper_at_the_flange_on_gravity(model):
    rng = np.random.default_rng(2)
    law = CartesianPDLaw()
    kp, kd = np.array(DEFAULT_CPD_KP), np.array(DEFAULT_CPD_KD)
    for _ in range(8):
        q, qd, ref = _states(rng)
        e, _, _ = _errors(q, qd, ref)
        j = model.jacobian(q)
        de = model.jacobian(ref.q) @ ref.qd - j @ qd
        got = np.empty(6)
        law.torque(0.0, q, qd, ref, model, got)
        assert np.allclose(got - model.gravity(q), j.T @ (kp * e + kd * de), rtol=1e-9,
                           atol=1e-9)


def test_damped_inverse_is_exact_away_from_singularities_and_bounded_at_them(model):
    j = model.jacobian(pose("qn"))
    assert np.allclose(damped_inverse(j), np.linalg.inv(j), rtol=1e-12, atol=1e-12)
    js = model.jacobian(pose("qz"))  # wrist-singular: q5 = 0
    assert np.linalg.matrix_rank(js, tol=1e-9) == 5
    assert np.abs(damped_inverse(js)).max() < 1e3


def test_osc_tracks_a_circle_at_the_tool_like_pd_ctc_does_in_joints():
    """The task-space twin of PD-CTC (same per-unit gains, exact model): on the circle the
    tool errors of the two agree within 10 %, and both stay below 1 mm."""
    c = CartesianCircle(centre_m=(0.5, 0.15, 0.1), radius_m=0.1, move_s=2.0)
    osc = simulate("osc", "nominal", reference=c, hold_s=0.2).tool_metrics()
    pd = simulate("pd", "nominal", reference=c, hold_s=0.2).tool_metrics()
    assert osc["max_position_error_mm"] < 1.0 and pd["max_position_error_mm"] < 1.0
    assert osc["rms_position_error_mm"] == pytest.approx(pd["rms_position_error_mm"], rel=0.1)


def test_task_space_laws_are_in_the_registry():
    assert make_law("osc").params() == {"kp": [100.0] * 6, "kv": [20.0] * 6}
    assert make_law("cpd", kp=1000.0).params()["kp"] == [1000.0] * 6
    with pytest.raises(ValueError, match="kp must be >= 0"):
        OperationalSpaceLaw(kp=-1.0)
