"""The outer-loop laws and computed torque against their formulas, computed independently
(MuJoCo's mass matrix and bias forces on a separate MjData, hand-written sums)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from pumactl.controllers import ComputedTorque, PDLaw, PIDLaw
from pumactl.controllers.torque import NominalModel, Reference
from pumactl.model import load_model

RNG = np.random.default_rng(7)


def test_default_gains_are_the_documented_ones():
    pd, pid = PDLaw(), PIDLaw()
    assert pd.params() == {"kp": [100.0] * 6, "kv": [20.0] * 6}
    assert pid.params() == {"kp": [100.0] * 6, "kv": [20.0] * 6, "ki": [200.0] * 6}
    assert pid.integral_limit is None


def test_pd_law_is_kp_e_plus_kv_de():
    kp, kv = np.arange(1.0, 7.0), np.arange(10.0, 16.0)
    e, de = RNG.normal(size=(2, 6))
    out = np.full(6, np.nan)
    got = PDLaw(kp, kv).compute(e, de, 0.001, out)
    assert got is out
    for j in range(6):
        assert got[j] == pytest.approx(kp[j] * e[j] + kv[j] * de[j], rel=1e-15)


def test_pid_law_integrates_e_dt_and_adds_ki_times_the_integral():
    kp, kv, ki = 3.0, 2.0, 5.0
    law = PIDLaw(kp, kv, ki)
    es = RNG.normal(size=(4, 6))
    de = RNG.normal(size=6)
    out = np.zeros(6)
    total = np.zeros(6)
    for e in es:
        total = total + e * 0.01
        law.compute(e, de, 0.01, out)
    np.testing.assert_allclose(law.integral, total, rtol=1e-14)
    np.testing.assert_allclose(out, kp * es[-1] + kv * de + ki * total, rtol=1e-13)


def test_pid_clamp_is_symmetric_and_per_joint():
    law = PIDLaw(0.0, 0.0, 1.0, integral_limit=[0.01, 0.02, 0.03, 0.04, 0.05, 0.06])
    out = np.zeros(6)
    for _ in range(200):
        law.compute(-np.ones(6), np.zeros(6), 0.001, out)
    np.testing.assert_allclose(law.integral, -np.array([0.01, 0.02, 0.03, 0.04, 0.05, 0.06]))
    np.testing.assert_allclose(out, law.integral)
    assert law.params()["integral_limit"] == [0.01, 0.02, 0.03, 0.04, 0.05, 0.06]


@pytest.mark.parametrize("kwargs", [{"kp": -1.0}, {"kv": [-1, 0, 0, 0, 0, 0]}, {"ki": -0.5}])
def test_negative_gains_are_rejected(kwargs):
    name = next(iter(kwargs))
    with pytest.raises(ValueError, match=name):
        PIDLaw(**kwargs)
    assert PIDLaw(kp=0.0, kv=0.0, ki=0.0).params()["kp"] == [0.0] * 6  # zero is allowed


def _independent_ctc(model, q, qd, qdd_command):
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = q, qd
    mujoco.mj_forward(model, data)
    mass = np.zeros((6, 6))
    mujoco.mj_fullM(model, data, mass)
    return mass @ qdd_command + data.qfrc_bias


def test_computed_torque_is_m_times_reference_plus_u_plus_bias():
    model = load_model(scene=False)
    kp, kv = 49.0, 14.0
    ctc = ComputedTorque(PDLaw(kp, kv))
    view = NominalModel(load_model(scene=False))
    ctc.reset(view)
    q, qd, q_d, qd_d, qdd_d = RNG.normal(size=(5, 6))
    tau = ctc.torque(0.0, q, qd, Reference(q_d, qd_d, qdd_d), view, np.zeros(6))
    np.testing.assert_array_equal(ctc.e, q_d - q)
    np.testing.assert_array_equal(ctc.de, qd_d - qd)
    np.testing.assert_allclose(ctc.u, kp * (q_d - q) + kv * (qd_d - qd), rtol=1e-14)
    want = _independent_ctc(model, q, qd, qdd_d + kp * (q_d - q) + kv * (qd_d - qd))
    np.testing.assert_allclose(tau, want, rtol=1e-9, atol=1e-9)


def test_computed_torque_reset_clears_the_law_and_its_buffers():
    ctc = ComputedTorque(PIDLaw())
    view = NominalModel(load_model(scene=False), control_period_s=0.01)
    ctc.reset(view)
    q, qd, q_d, qd_d, qdd_d = RNG.normal(size=(5, 6))
    for _ in range(3):
        ctc.torque(0.0, q, qd, Reference(q_d, qd_d, qdd_d), view, np.zeros(6))
    assert np.all(ctc.law.integral != 0) and np.all(ctc.e != 0) and np.all(ctc.u != 0)
    ctc.reset(view)
    np.testing.assert_array_equal(ctc.law.integral, 0.0)
    for buf in (ctc.e, ctc.de, ctc.u):
        np.testing.assert_array_equal(buf, 0.0)
    assert ctc.name == "pid" and ctc.params() == PIDLaw().params()


def test_computed_torque_rejects_what_is_not_a_six_dof_model_and_a_law():
    with pytest.raises(ValueError, match="model must be a mujoco.MjModel"):
        NominalModel("model")  # type: ignore[arg-type]
    two = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><joint/><geom size='.1' mass='1'/></body></worldbody>"
        "</mujoco>")
    with pytest.raises(ValueError, match="6 joints"):
        NominalModel(two)
    with pytest.raises(ValueError, match="law must be an OuterLoopLaw"):
        ComputedTorque("pd")  # type: ignore[arg-type]
