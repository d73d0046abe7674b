"""The laws a reviewer pits against the FLC — sliding mode (smc), Slotine–Li adaptive
(adaptive), its fixed-parameter passivity form (pbc), computed torque with a disturbance
observer (dob) — held to their defining equations, on a plain MuJoCo loop
(``tests/torque_loop.py``) with ideal sensing."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from torque_loop import excitation, run

from pumactl.controllers.adaptive import PassivityBasedLaw, SlotineLiLaw
from pumactl.controllers.dob import DisturbanceObserverLaw
from pumactl.controllers.smc import SlidingModeLaw
from pumactl.controllers.torque import NominalModel, Reference
from pumactl.dynamics import Payload
from pumactl.model import load_model
from pumactl.params import PAPER_DISTURBANCE_NM
from pumactl.regressor import RigidBodyRegressor
from pumactl.trajectory import jtraj

QF = np.deg2rad([90.0, -90.0, 90.0, 45.0, 66.0, 15.0])
DT = 1e-3


_MOVE = jtraj(np.zeros(6), QF, np.linspace(0.0, 5.0, 5001))


def paper_move(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's 5 s jtraj from zero to q_f on the 1 ms grid, then held."""
    k = min(int(round(t / DT)), 5000)
    return _MOVE[0][k], _MOVE[1][k], _MOVE[2][k]


@pytest.fixture(scope="module")
def nominal() -> mujoco.MjModel:
    return load_model(scene=False)


def _state(seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    return (rng.uniform(-2, 2, 6), rng.uniform(-2, 2, 6), rng.uniform(-2, 2, 6),
            rng.uniform(-2, 2, 6), rng.uniform(-5, 5, 6))


def _full_m(model: NominalModel, q: np.ndarray) -> np.ndarray:
    """MuJoCo's M(q) (with armature), independently of the law under test."""
    return model.M(q)


# ------------------------------------------------------------------ smc

@pytest.mark.parametrize("seed", range(4))
def test_smc_torque_is_m_times_qdd_d_plus_lambda_edot_plus_k_sat_s_over_phi_plus_n(nominal,
                                                                                  seed):
    q, qd, q_d, qd_d, qdd_d = _state(seed)
    lam = np.array([5.0, 8.0, 10.0, 12.0, 3.0, 7.0])
    s_at = (qd_d - qd) + lam * (q_d - q)
    k = np.full(6, 40.0)
    phi = np.abs(s_at) * np.array([0.5, 2.0, 0.5, 2.0, 0.5, 2.0])  # 3 joints in, 3 out
    law = SlidingModeLaw(lam, k, phi)
    view = NominalModel(nominal)
    law.reset(view)
    out = np.zeros(6)
    law.torque(0.0, q, qd, Reference(q_d, qd_d, qdd_d), view, out)
    e, de = q_d - q, qd_d - qd
    s = de + lam * e                          # s > 0 when the joint lags
    acc = qdd_d + lam * de + k * np.clip(s / phi, -1, 1)
    want = _full_m(view, q) @ acc + view.bias(q, qd)
    assert np.max(np.abs(out - want)) <= 1e-9
    assert np.array_equal(law.signals()["s"], s)
    assert np.any(np.abs(s) > phi) and np.any(np.abs(s) < phi)


def test_smc_reaches_the_layer_at_rate_k_then_decays_inside_it(nominal):
    # Exact model: ṡ = −K·sat(s/φ). Start 0.5 rad behind a fixed goal (s = Λ·0.5 = 5 rad/s >
    # φ = 1): s falls linearly at K = 20 rad/s² until it enters the layer, then exponentially.
    law = SlidingModeLaw(lam=10.0, k=20.0, phi=1.0)
    plant = load_model(scene=False, visual=False)
    goal = QF.copy()
    s_log = []
    run(law, plant, nominal, lambda t: (goal, np.zeros(6), np.zeros(6)), 0.4,
        q0=goal - 0.5, watch=lambda t, lw: s_log.append(lw.s.copy()))
    s = np.array(s_log)
    slope = (s[100] - s[50]) / (50 * DT)    # 50-100 ms: all joints still outside the layer
    assert np.all(s[100] > 1.0)
    assert np.allclose(slope, -20.0, rtol=0.02), slope
    assert np.all(np.abs(s[-1]) < 0.2)       # inside the layer it decays (rate K/φ = 20/s)


# ------------------------------------------------------------------ adaptive / pbc

@pytest.mark.parametrize("cls", [SlotineLiLaw, PassivityBasedLaw])
@pytest.mark.parametrize("seed", range(3))
def test_slotine_li_torque_is_m_qr_dd_plus_christoffel_c_qr_d_plus_g_plus_kd_s(nominal, cls,
                                                                              seed):
    q, qd, q_d, qd_d, qdd_d = _state(seed)
    lam, kd = np.array([4.0, 6.0, 8.0, 10.0, 12.0, 14.0]), np.arange(1.0, 7.0)
    law = cls(lam=lam, kd=kd)
    view = NominalModel(nominal)
    law.reset(view)
    out = np.zeros(6)
    law.torque(0.0, q, qd, Reference(q_d, qd_d, qdd_d), view, out)
    e, de = q_d - q, qd_d - qd
    qr_d, qr_dd, s = qd_d + lam * e, qdd_d + lam * de, de + lam * e
    # M with armature and g from MuJoCo; the Christoffel C(q, q̇) from Pinocchio's own routine;
    # it multiplies q̇_r, and is evaluated at the measured q̇ (not at q̇_r).
    c = RigidBodyRegressor(nominal).coriolis(q, qd)
    want = _full_m(view, q) @ qr_dd + c @ qr_d + view.gravity(q) + kd * s
    assert np.max(np.abs(out - want)) <= 1e-9


def test_adaptation_moves_only_the_adapted_links_along_gamma_y_transpose_s(nominal):
    q, qd, q_d, qd_d, qdd_d = _state(11)
    law = SlotineLiLaw(gamma_m=3.0, gamma_c=2.0, gamma_i=0.5, links=[4, 6])
    view = NominalModel(nominal, control_period_s=0.002)
    law.reset(view)
    before = law.theta_hat.copy()
    law.torque(0.0, q, qd, Reference(q_d, qd_d, qdd_d), view, np.zeros(6))
    lam = law.lam
    e, de = q_d - q, qd_d - qd
    y = RigidBodyRegressor(nominal).slotine_li(q, qd, qd_d + lam * e, qdd_d + lam * de)
    gamma = np.tile([3.0] + [2.0] * 3 + [0.5] * 6, 6)
    step = 0.002 * gamma * (y.T @ (de + lam * e))        # â̇ = Γ·Yᵀ·s, (60, 6)·(6,)
    mask = np.zeros(60, dtype=bool)
    mask[30:40] = mask[50:60] = True
    assert np.allclose(law.theta_hat - before, np.where(mask, step, 0.0), rtol=1e-12,
                       atol=1e-15)
    assert np.all(step[mask] != 0.0)


def test_slotine_li_lyapunov_function_falls_as_minus_s_kd_s(nominal):
    # V = ½sᵀM_p s + ½θ̃ᵀΓ⁻¹θ̃ (plant M, θ̃ = â − θ_plant) obeys V̇ = −sᵀK_D·s for the true
    # plant (payload: only link 6's parameters differ): the two large terms, the kinetic
    # ½sᵀMs and the estimate's ½θ̃ᵀΓ⁻¹θ̃, trade energy and cancel. A sign error in s, τ or â̇,
    # or a regressor of the wrong velocity term, breaks the balance. At 0.25 ms steps
    # (explicit Euler adaptation, ZOH torque) measured: |V̇ + sᵀK_D s| ≤ 0.065 where the
    # exchanged terms reach 5.4 and the dissipation 1.6.
    dt = 2.5e-4
    plant = load_model(scene=False, visual=False, payload=Payload.paper())
    theta_p = RigidBodyRegressor(plant).theta[50:60]
    d = mujoco.MjData(plant)
    m_p = np.zeros((6, 6))
    kinetic, estimate, dissipation = [], [], []

    class Tap(SlotineLiLaw):  # V at the sample the law sees: its q and its â before update
        def torque(self, t, q, qd, ref, model, out):
            d.qpos[:] = q
            mujoco.mj_forward(plant, d)
            mujoco.mj_fullM(plant, d, m_p)
            tilde = self.theta_hat[50:60] - theta_p
            estimate.append(0.5 * tilde @ (tilde / self._gamma))
            super().torque(t, q, qd, ref, model, out)
            kinetic.append(0.5 * self.s @ m_p @ self.s)
            dissipation.append(self.s @ (self.kd * self.s))
            return out

    run(Tap(), plant, nominal, excitation, 1.0, dt=dt)
    k, p = np.array(kinetic), np.array(estimate)
    v = k + p
    rate = np.diff(v) / dt
    want = -np.array(dissipation[:-1])
    exchanged = np.max(np.abs(np.diff(k) / dt))
    assert exchanged > 3.0  # the payload error really drives the estimate
    assert v[-1] < 0.2 * v[0]
    assert np.max(np.abs(rate - want)) <= 0.02 * exchanged, np.max(np.abs(rate - want))
    assert np.max(np.abs(rate - want)) <= 0.1 * np.max(-want)


def test_adaptive_payload_estimate_converges_within_5_percent_of_6_kg(nominal):
    plant = load_model(scene=False, visual=False, payload=Payload.paper())
    law = SlotineLiLaw()
    est = []
    run(law, plant, nominal, excitation, 15.0,
        watch=lambda t, lw: est.append(lw.signals()["payload_kg"]))
    est = np.array(est)
    last5 = est[-5000:]
    assert np.all(np.abs(last5 - 6.0) <= 0.05 * 6.0), (last5.min(), last5.max())
    assert abs(law.payload_kg() - 6.0) <= 0.05 * 6.0
    assert law.info()["payload_kg_estimate"] == law.payload_kg()


def test_pbc_never_adapts_and_adaptive_with_zero_gamma_is_pbc(nominal):
    plant = load_model(scene=False, visual=False, payload=Payload.paper())
    pbc, frozen = PassivityBasedLaw(), SlotineLiLaw(gamma_m=0, gamma_c=0, gamma_i=0)
    a = run(pbc, plant, nominal, paper_move, 0.5, q0=np.zeros(6))
    b = run(frozen, plant, nominal, paper_move, 0.5, q0=np.zeros(6))
    assert np.array_equal(a["tau"], b["tau"])
    assert np.array_equal(pbc.theta_hat, RigidBodyRegressor(nominal).theta)


# ------------------------------------------------------------------ dob

def test_dob_estimates_the_papers_constant_disturbance_and_removes_the_error(nominal):
    plant = load_model(scene=False, visual=False)
    law = DisturbanceObserverLaw()
    log = run(law, plant, nominal, paper_move, 7.0, q0=np.zeros(6), tau_d=PAPER_DISTURBANCE_NM)
    rel = np.abs(law.d_hat - PAPER_DISTURBANCE_NM) / np.abs(PAPER_DISTURBANCE_NM)
    assert np.all(rel <= 0.01), rel
    error = np.abs(log["q_d"][-1] - log["q"][-1])
    assert np.all(error < 1e-6), error
    assert np.array_equal(law.signals()["d_hat"], law.d_hat)


def test_dob_estimate_follows_a_first_order_lag_k_o(nominal):
    # Held at rest, a step τ_d at t = 0: d̂(t) = τ_d·(1 − exp(−K_O·t)).
    plant = load_model(scene=False, visual=False)
    law = DisturbanceObserverLaw(k_o=40.0)
    tau_d = np.array([2.0, -3.0, 1.0, 0.5, -0.4, 0.2])
    trace = []
    run(law, plant, nominal, lambda t: (QF, np.zeros(6), np.zeros(6)), 0.1, q0=QF,
        tau_d=tau_d, watch=lambda t, lw: trace.append(lw.d_hat.copy()))
    at = np.array(trace)[25]                  # t = 25 ms = 1/K_O
    assert np.allclose(at / tau_d, 1 - np.exp(-1.0), atol=0.02), at / tau_d


def test_dob_sees_no_disturbance_during_a_fast_undisturbed_move(nominal):
    # The momentum balance needs Cᵀq̇ (not Cq̇): measured max |d̂| 3e-4 N·m with Cᵀ, 0.64 N·m
    # with C, on the paper's move.
    plant = load_model(scene=False, visual=False)
    law = DisturbanceObserverLaw()
    peak = [0.0]
    run(law, plant, nominal, paper_move, 5.0, q0=np.zeros(6),
        watch=lambda t, lw: peak.__setitem__(0, max(peak[0], np.abs(lw.d_hat).max())))
    assert peak[0] < 0.01


# ------------------------------------------------------------------ arguments

@pytest.mark.parametrize(("make", "name"), [
    (lambda: SlidingModeLaw(lam=-1.0), "lam"),
    (lambda: SlidingModeLaw(phi=0.0), "phi"),
    (lambda: SlidingModeLaw(k=[1, 2]), "k"),
    (lambda: SlotineLiLaw(gamma_m=-1.0), "gamma_m"),
    (lambda: SlotineLiLaw(links=[7]), "links"),
    (lambda: SlotineLiLaw(links="six"), "links"),
    (lambda: SlotineLiLaw(kd=0.0), "kd"),
    (lambda: DisturbanceObserverLaw(k_o=float("nan")), "k_o"),
])
def test_bad_parameters_are_refused_naming_them(make, name):
    with pytest.raises(ValueError, match=name):
        make()
