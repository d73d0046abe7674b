"""Batched torque laws: every built-in torque law's batched form (one call per control step
for all runs of a lockstep batch) gives its per-run numbers — the serial loop's — to
≤ 1e-10 rad on every sample of 20 mixed runs (gains, payloads held between grasp and
release, a constant payload, disturbances, nominal mass errors, noise seeds), on ideal and
``puma`` hardware; the closed-form chain quantities equal MuJoCo's and Pinocchio's; a
plugin's batched form and the per-run path give the same numbers in a fresh process."""

from __future__ import annotations

import copy
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest
from mujoco import batch as mjbatch
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from pumactl.batch import BatchRun, simulate_batch
from pumactl.config import RunConfig
from pumactl.controllers import batched_laws, nominal_batch
from pumactl.controllers.adaptive import PassivityBasedLaw, SlotineLiLaw
from pumactl.controllers.batched_laws import (
    builtin_form,
    damped_inverse_batch,
    damped_solve_batch,
    rotation_vectors,
)
from pumactl.controllers.dob import DisturbanceObserverLaw
from pumactl.controllers.nominal_batch import BATCH_FIELDS, NominalBatch, batchable_nominal
from pumactl.controllers.passivity import (
    AdaptiveCTCLaw,
    PassivityCTCLaw,
    project_consistent,
    project_consistent_batch,
)
from pumactl.controllers.pdg import PDGravityLaw
from pumactl.controllers.smc import SlidingModeLaw
from pumactl.controllers.switching import SwitchingCTCLaw
from pumactl.controllers.taskspace import (
    CartesianPDLaw,
    OperationalSpaceLaw,
    damped_inverse,
    pose_and_twist_errors,
)
from pumactl.controllers.torque import NominalModel, Reference, TorqueLaw, batched_form
from pumactl.hardware import get_hardware
from pumactl.regressor import RigidBodyRegressor, point_mass_params
from pumactl.scenarios import ConstantDisturbance, Payload, Scenario, StepDisturbance
from pumactl.sim.serial import simulate
from pumactl.sim.setup import disturbance_torques, grasp_plants, prepare

ROOT = Path(__file__).resolve().parents[1]
TOL_RAD = 1e-10
N_RUNS = 20


def _nominal(mass_error: float) -> mujoco.MjModel:
    from pumactl.sweep.runs import spec_nominal
    from pumactl.sweep.spec import RunSpec

    return spec_nominal(RunSpec(mass_error=mass_error), visual=False)


def _scenarios() -> list[Scenario]:
    tau = np.array([3.95, -9.87, 0.56, -0.095, -0.122, 0.031])
    grasp = Payload(2.0, (0.0, 0.0, 0.1))
    return [
        Scenario("g1", "held between grasp and release", payload=grasp, payload_at_grasp=True),
        Scenario("g2", "held, disturbed", payload=Payload(4.0, (0.02, 0.0, 0.08)),
                 payload_at_grasp=True, disturbance=ConstantDisturbance(0.5 * tau)),
        Scenario("p", "a payload all along", payload=Payload(1.0, (0.0, 0.0, 0.1))),
        Scenario("d", "a step disturbance", disturbance=StepDisturbance(tau, 0.4)),
        Scenario("n", "nominal"),
    ]


LAWS = {
    "pdg": lambda i: PDGravityLaw(kp=[270.0 * (1 + 0.1 * i), 760.0, 120.0, 20.0, 18.0, 21.0]),
    "smc": lambda i: SlidingModeLaw(lam=8.0 + i, k=20.0 + 5 * i, phi=2.0 + 0.5 * (i % 3)),
    "osc": lambda i: OperationalSpaceLaw(kp=80.0 + 10 * i, kv=18.0 + i),
    "cpd": lambda i: CartesianPDLaw(kp=[3000.0 + 100 * i, 1200.0, 1700.0, 61.0, 18.0, 21.0]),
    "pbc": lambda i: PassivityBasedLaw(lam=8.0 + 0.5 * i),
    "dob": lambda i: DisturbanceObserverLaw(k_o=10.0 + 5 * (i % 4), kp=100.0 + 5 * i),
    "dob_commanded": lambda i: DisturbanceObserverLaw(k_o=10.0 + 5 * (i % 4), kp=100.0 + 5 * i,
                                                      observer_input="commanded"),
    "dob_mixed": lambda i: DisturbanceObserverLaw(  # two batched groups (the batch key)
        k_o=30.0, observer_input=("applied", "commanded")[i % 2]),
    "smc_ctc": lambda i: SwitchingCTCLaw(k=5.0 + 3 * i, phi=1.0 + 0.2 * i, lam=8.0 + i),
    "pbc_ctc": lambda i: PassivityCTCLaw(mu=(0.0, 0.5, 1.0)[i % 3], lam=9.0 + 0.5 * i),
    "adaptive": lambda i: SlotineLiLaw(gamma_m=20.0 + 10 * (i % 3),
                                       links=(6,) if i % 5 else (4, 5, 6)),
    # every 4th run without adaptation (pbc_ctc exactly), every 7th without the projection,
    # every 5th adapting links 4-6
    "adaptive_ctc": lambda i: AdaptiveCTCLaw(
        mu=(1.0, 0.5, 0.0)[i % 3], lam=9.0 + 0.5 * i,
        gamma_m=0.0 if i % 4 == 3 else 50.0 + 20 * (i % 3),
        gamma_c=0.0 if i % 4 == 3 else 5.0, gamma_i=0.0 if i % 4 == 3 else 0.5,
        links=(6,) if i % 5 else (4, 5, 6), project=i % 7 != 6),
}


def _cfg(hardware: str) -> RunConfig:
    return RunConfig(duration_s=0.6, hold_s=0.1, hardware=get_hardware(hardware))


def per_run(law: TorqueLaw) -> TorqueLaw:
    """``law`` as an instance of a subclass that overrides ``torque`` (with the parent's):
    the lockstep loop runs it per run, through its ``torque`` — the serial numbers."""
    cls = type(law)
    sub = type(f"PerRun{cls.__name__}", (cls,),
               {"torque": lambda self, *a: cls.torque(self, *a)})
    twin = copy.copy(law)
    twin.__class__ = sub
    return twin


GRASP, RELEASE = 150, 450
"""Physics steps at which the payload-event runs' payload is grasped and released."""


def _runs(name: str, hardware: str, cfg: RunConfig, wrap=lambda law: law) -> list[BatchRun]:
    scens = _scenarios()
    nominals = {me: _nominal(me) for me in (0.0, 0.1, -0.15)}
    runs = []
    for i in range(N_RUNS):
        scen = scens[i % len(scens)]
        nom = nominals[(0.0, 0.1, -0.15)[i % 3]]
        seed = None if hardware == "ideal" else 100 + i
        events: tuple = ()
        if scen.payload_at_grasp:
            released, held = grasp_plants(scen, cfg)
            plant = released
            events = ((GRASP + 7 * i, held), (RELEASE + 3 * i, released))
        else:
            plant = prepare(scen, cfg).plant
        dist = disturbance_torques(scen, cfg.time_s)
        runs.append(BatchRun(plant, nom, wrap(LAWS[name](i)), dist, name, {},
                             noise_seed=seed, plant_events=events))
    return runs


@pytest.mark.parametrize("hardware", ["ideal", "puma"])
@pytest.mark.parametrize("name", list(LAWS))
def test_batched_form_gives_the_per_run_numbers(name: str, hardware: str) -> None:
    cfg = _cfg(hardware)
    every = range(N_RUNS)
    batched = simulate_batch(_runs(name, hardware, cfg), cfg, keep=every)
    reference = simulate_batch(_runs(name, hardware, cfg, per_run), cfg, keep=every)
    worst = 0.0
    for o, ref in zip(batched, reference, strict=True):
        assert o.status == ref.status == "ok", (o.message, ref.message)
        assert o.law_kernel == "batched" and ref.law_kernel == "per-run"
        a, b = o.result, ref.result
        worst = max(worst, float(np.max(np.abs(a.q - b.q))))
        assert np.max(np.abs(a.qd - b.qd)) < 1e-7
        assert set(a.signals) == set(b.signals)
        for k, v in b.signals.items():
            np.testing.assert_allclose(a.signals[k], v, rtol=1e-7, atol=1e-7)
        for k, v in o.metrics["overall"].items():
            if isinstance(v, float):
                assert v == pytest.approx(ref.metrics["overall"][k], rel=1e-7, abs=1e-9), k
    print(f"{name} {hardware}: worst |q_batched - q_per_run| = {worst:.3g} rad")
    assert worst <= TOL_RAD, worst


def test_the_per_run_reference_of_these_tests_is_the_serial_loop() -> None:
    """The per-run lockstep path the test above compares with gives the serial loop's
    numbers bit for bit (puma hardware, a payload, a disturbance, a mass error)."""
    cfg = _cfg("puma")
    scen = _scenarios()[1]
    scen = Scenario("pd", "payload and disturbance", payload=scen.payload,
                    disturbance=scen.disturbance)
    nom = _nominal(0.1)
    setup = prepare(scen, cfg, nominal=nom)
    run = BatchRun(setup.plant, nom, per_run(LAWS["dob"](3)), setup.disturbance, "dob", {})
    out = simulate_batch([run], cfg, keep=[0])[0]
    serial = simulate(LAWS["dob"](3), scen, cfg, nominal=nom)
    assert out.law_kernel == "per-run"
    np.testing.assert_array_equal(out.result.q, serial.q)


# ------------------------------------------------------------------------- the batch's parts

def _forwarded(models, q, qd):
    """The position-stage fields of each state, as the lockstep loop binds them."""
    names = BATCH_FIELDS
    rows = []
    for m, qi, qdi in zip(models, q, qd, strict=True):
        b = mjbatch.Batch(m, 1, 1)
        b.set_models(m)
        bound = {k: b.bind(k) for k in names}
        b.bind("qpos")[...] = qi
        b.bind("qvel")[...] = qdi
        b.forward(None, int(mujoco.mjtStage.mjSTAGE_VEL))
        rows.append({k: v.copy() for k, v in bound.items()})
    return lambda name: np.concatenate([r[name] for r in rows])


def test_the_chain_quantities_equal_mujocos_and_pinocchios() -> None:
    models = [_nominal(0.0), _nominal(0.2), _nominal(-0.1)] * 2
    rng = np.random.default_rng(7)
    q, qd, w, qdd = (rng.uniform(-3.0, 3.0, (6, 6)) for _ in range(4))
    nb = NominalBatch(models, 0.001, np.zeros((6, 6, 6)), np.zeros((6, 6)),
                      _forwarded(models, q, qd), np.zeros((6, 6)))
    nb.begin(q, qd)
    p, r = nb.flange_pose()
    y_two = np.empty((6, 6, 60))
    probe = nominal_batch._Probe(models, 1).coriolis(q, qd, w)   # the bias evaluations
    y_c = None
    if nominal_batch.TASK_KERNEL is not None:
        y_c = np.empty((6, 6, 60))
        nb.slotine_li(w, qdd, y_c)
    for i, m in enumerate(models):
        view, reg = NominalModel(m), RigidBodyRegressor(m)
        np.testing.assert_allclose(nb.gravity()[i], view.gravity(q[i]), rtol=0, atol=1e-12)
        np.testing.assert_allclose(nb.jacobian()[i], view.jacobian(q[i]), rtol=0, atol=1e-14)
        np.testing.assert_allclose(nb.jacobian_dot_qd()[i],
                                   view.jacobian_dot(q[i], qd[i]) @ qd[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(nb.coriolis_t_qd()[i], reg.coriolis(q[i], qd[i]).T @ qd[i],
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(nb.coriolis(w)[i], reg.coriolis(q[i], qd[i]) @ w[i],
                                   rtol=0, atol=1e-12)
        bias = []  # the polarisation on the nominal model itself (its probe copy switches
        for v in (qd[i] + w[i], qd[i] - w[i]):  # off contacts, passive forces, ...): the same
            d = mujoco.MjData(m)
            d.qpos[:], d.qvel[:] = q[i], v
            mujoco.mj_forward(m, d)
            bias.append(d.qfrc_bias.copy())
        polarised = (bias[0] - bias[1]) * 0.25
        np.testing.assert_array_equal(probe[i], polarised)      # the probe: bit for bit
        np.testing.assert_allclose(nb.coriolis(w)[i], polarised, rtol=0,  # the RNEA in C
                                   atol=1e-13 * (1.0 + np.abs(polarised).max()))
        y = reg.slotine_li(q[i], qd[i], w[i], qdd[i])            # three regressor calls
        reg.slotine_li_many(q[i:i + 1], qd[i:i + 1], w[i:i + 1], qdd[i:i + 1], y_two[i:i + 1])
        np.testing.assert_allclose(y_two[i], y, rtol=0, atol=1e-14 * np.abs(y).max())
        if y_c is not None:                                      # the compiled regressor
            np.testing.assert_allclose(y_c[i], y, rtol=0, atol=2e-14 * np.abs(y).max())
        pose = view.flange_pose(q[i])
        np.testing.assert_array_equal(p[i], pose[0])
        np.testing.assert_array_equal(r[i], pose[1])
    assert np.abs(nb.coriolis_t_qd() - nb.coriolis(qd)).max() > 1e-3  # Cᵀq̇ is not Cq̇


def test_the_batched_damped_inverse_and_rotation_vectors_equal_the_per_run_ones() -> None:
    rng = np.random.default_rng(3)
    j = rng.normal(size=(30, 6, 6))
    j[1::3, :, 5] = j[1::3, :, 4] + 1e-3 * j[1::3, :, 3]   # near-singular: damped
    got = damped_inverse_batch(j)
    for i in range(30):
        np.testing.assert_allclose(got[i], damped_inverse(j[i]), rtol=0, atol=1e-9)
    j[0, :, 5] = j[0, :, 4]                                   # one exactly singular
    got = damped_inverse_batch(j)
    np.testing.assert_allclose(got[0], damped_inverse(j[0]), rtol=0, atol=1e-9)
    for scale in (0.0, 1e-9, 1e-4, 0.3, 1.4, 2.0, 3.1):
        rv = rng.normal(size=(40, 3))
        rv *= scale / np.linalg.norm(rv, axis=1)[:, None]
        m = Rotation.from_rotvec(rv).as_matrix()
        np.testing.assert_allclose(rotation_vectors(m), Rotation.from_matrix(m).as_rotvec(),
                                   rtol=0, atol=1e-14)


needs_kernel = pytest.mark.skipif(nominal_batch.TASK_KERNEL is None,
                                  reason="the compiled task-space kernel is not built")


@needs_kernel
def test_the_compiled_damped_solve_equals_the_per_run_damped_inverse() -> None:
    """``D(J)·a`` in C (Gauss–Jordan where no singular value is below sigma, else the
    one-sided Jacobi SVD, cold or warm-started) against the per-run SVD form; NaN for a
    non-finite run, the others untouched by it."""
    rng = np.random.default_rng(11)
    j = rng.normal(size=(60, 6, 6))
    j[1::4, :, 5] = j[1::4, :, 4] + 1e-3 * j[1::4, :, 3]   # one small singular value
    j[2::4] *= 0.02                                          # several below sigma
    j[3, :, 5] = j[3, :, 4]                                  # exactly singular
    j[7, :, 4:] = 0.0                                        # rank 4
    a = rng.normal(size=(60, 6))
    want = np.stack([damped_inverse(j[i]) @ a[i] for i in range(60)])
    scale = 1.0 + np.abs(want).max(axis=1, keepdims=True)
    cold = damped_solve_batch(j, a)
    np.testing.assert_allclose(cold / scale, want / scale, rtol=0, atol=1e-12)
    warm = np.tile(np.eye(6), (60, 1, 1))
    damped_solve_batch(j, a, warm=warm)                     # the V of each SVD kept
    assert not np.array_equal(warm[1], np.eye(6)) and np.array_equal(warm[0], np.eye(6))
    j2 = j + 1e-4 * rng.normal(size=j.shape)                # the next step's J
    want2 = np.stack([damped_inverse(j2[i]) @ a[i] for i in range(60)])
    warm[5] = 0.0                                           # no rotation: a cold start
    got = damped_solve_batch(j2, a, warm=warm)
    np.testing.assert_allclose(got / scale, want2 / scale, rtol=0, atol=1e-12)
    orth = np.einsum("nki,nkj->nij", warm, warm)
    np.testing.assert_allclose(orth, np.broadcast_to(np.eye(6), orth.shape), atol=1e-13)
    hint = np.zeros(60)                                     # the SVD at once where it was
    for _ in range(2):                                      # damped last time: same D
        out = np.empty((60, 6))
        nominal_batch.TASK_KERNEL.damped_solve(j2, a, out, 0.05, 0.05, warm, hint)
        np.testing.assert_allclose(out / scale, want2 / scale, rtol=0, atol=1e-12)
    assert hint[3] == 1.0 and hint[0] == 0.0 and 0 < hint.sum() < 60
    j2[9, 2, 2] = np.nan
    got9 = damped_solve_batch(j2, a)
    assert np.isnan(got9[9]).all() and np.isfinite(np.delete(got9, 9, axis=0)).all()


@needs_kernel
def test_the_compiled_coriolis_t_qd_equals_the_numpy_chain_form() -> None:
    """``C(q, q̇)ᵀ·q̇`` in C (the bodies' momenta summed from the last joint back) against
    :meth:`SerialChain.coriolis_t_qd`'s four einsums, on models of three mass errors (the
    world and the base, which do not move, in the fields too)."""
    models = [_nominal(0.0), _nominal(0.2), _nominal(-0.1)] * 3
    rng = np.random.default_rng(13)
    n = len(models)
    q, qd = rng.uniform(-3.0, 3.0, (n, 6)), rng.uniform(-4.0, 4.0, (n, 6))
    fields = _forwarded(models, q, qd)
    nb = NominalBatch(models, 0.001, np.zeros((n, 6, 6)), np.zeros((n, 6)), fields,
                      np.zeros((n, 6)))
    nb.begin(q, qd)
    got = nb.coriolis_t_qd()
    b = nb.chain.bodies
    assert b.size < models[0].nbody                          # static bodies skipped
    want = nb.chain.coriolis_t_qd(fields("cinert")[:, b], fields("cvel")[:, b],
                                  fields("cdof_dot"))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.abs(want).max())
    assert np.abs(want).max() > 1.0
    with pytest.raises(ValueError, match="cvel"):
        nominal_batch.TASK_KERNEL.coriolis_t_qd(fields("cinert"), fields("cvel")[:, :3],
                                                fields("cdof_dot"), nb.chain.body_link,
                                                np.empty((n, 6)))


@needs_kernel
@pytest.mark.parametrize("far", [False, True])
def test_the_compiled_osc_step_equals_its_numpy_form(far: bool, monkeypatch) -> None:
    """``osc``'s step in one compiled call (``NominalBatch.operational_space_torque``)
    against its NumPy form (the kernel off), on three nominal models (the reference's terms
    per model), near the wrist singularity (``q₅ ≈ 0``: damped rows) and away from it; with
    ``far`` some runs' orientation errors are past 90°, which the compiled call leaves to
    the other path."""
    models = [_nominal(0.0), _nominal(0.2), _nominal(-0.1)] * 4
    rng = np.random.default_rng(17)
    n = len(models)
    q_d = rng.uniform(-2.0, 2.0, 6)
    q_d[4] = 0.01
    q = q_d + rng.normal(scale=0.05, size=(n, 6))
    q[::2, 4] = rng.uniform(-0.02, 0.02, n // 2)             # near the wrist singularity
    if far:
        q[::3, 3] += 2.5
    qd = rng.uniform(-2.0, 2.0, (n, 6))
    ref = Reference(q_d, rng.uniform(-1.0, 1.0, 6), rng.uniform(-3.0, 3.0, 6), 0.1)
    m3 = np.stack([np.eye(6) * (1.0 + i) + 0.1 for i in range(n)])
    bias = rng.normal(size=(n, 6))
    laws = [OperationalSpaceLaw(kp=80.0 + 10 * i, kv=18.0 + i) for i in range(n)]
    fields = _forwarded(models, q, qd)

    def step() -> tuple[NDArray, NDArray]:
        nb = NominalBatch(models, 0.001, m3, bias, fields, np.zeros((n, 6)))
        form = builtin_form(laws[0])[1](laws, nb)
        out = np.empty((n, 6))
        for _ in range(2):                                   # the second warm-started
            nb.begin(q, qd)
            form.torque(0.1, q, qd, ref, nb, out)
        return out, form._warm

    calls: list[bool] = []
    fused = NominalBatch.operational_space_torque

    def spy(self: NominalBatch, *args: Any) -> bool:
        calls.append(fused(self, *args))
        return calls[-1]

    monkeypatch.setattr(NominalBatch, "operational_space_torque", spy)
    got, warm = step()
    assert calls == [not far] * 2                            # far: the other path
    monkeypatch.setattr(nominal_batch, "TASK_KERNEL", None)
    monkeypatch.setattr(batched_laws, "_kernel", None)
    want, _ = step()
    scale = 1.0 + np.abs(want).max()
    np.testing.assert_allclose(got / scale, want / scale, rtol=0, atol=1e-12)
    assert not np.array_equal(warm[0], np.eye(6))           # an SVD ran (damped rows)


@needs_kernel
@pytest.mark.parametrize("per_run_ref", [False, True])
def test_the_compiled_smc_step_equals_its_numpy_form(per_run_ref: bool, monkeypatch) -> None:
    """``smc``'s step in one compiled call against its NumPy form: ``s`` bit for bit (the
    same elementwise operations), the torque to round-off (``M·x + bias`` summed in another
    order); saturated and unsaturated rows, a NaN state kept NaN."""
    rng = np.random.default_rng(19)
    n = 12
    q, qd = rng.normal(size=(n, 6)), rng.normal(size=(n, 6))
    q[3, 2] = np.nan
    shape = (n, 6) if per_run_ref else (6,)
    ref = Reference(*(rng.normal(size=shape) for _ in range(3)), 0.1)
    m3 = rng.normal(size=(n, 6, 6))
    bias = rng.normal(size=(n, 6))
    laws = [SlidingModeLaw(lam=8.0 + i, k=20.0 + 5 * i, phi=0.5 + 0.5 * (i % 3))
            for i in range(n)]
    models = [_nominal(0.0)] * n

    def step() -> tuple[NDArray, NDArray]:
        nb = NominalBatch(models, 0.001, m3, bias, lambda name: None, np.zeros((n, 6)))
        form = builtin_form(laws[0])[1](laws, nb)
        out = np.empty((n, 6))
        nb.begin(q, qd)
        form.torque(0.1, q, qd, ref, nb, out)
        return out, form.s

    got, s_got = step()
    monkeypatch.setattr(batched_laws, "_kernel", None)
    want, s_want = step()
    np.testing.assert_array_equal(s_got, s_want)
    assert np.isnan(got[3]).all() and np.isnan(want[3]).all()
    keep = np.arange(n) != 3
    scale = 1.0 + np.abs(want[keep]).max()
    np.testing.assert_allclose(got[keep] / scale, want[keep] / scale, rtol=0, atol=1e-14)
    sat = np.abs(s_want / np.stack([law.phi for law in laws]))
    assert (sat[keep] > 1.0).any() and (sat[keep] < 1.0).any()


@needs_kernel
@pytest.mark.parametrize("observer_input", ["applied", "commanded"])
def test_the_compiled_dob_step_equals_its_numpy_form(observer_input: str,
                                                     monkeypatch) -> None:
    """``dob``'s step in one compiled call against its NumPy form over four steps (the first
    sets ``p(0)``, the later ones integrate the observer on the applied or the commanded
    torque): the torque and ``d̂`` to round-off (``M·q̇`` and ``M·x`` summed in another
    order)."""
    models = [_nominal(0.0), _nominal(0.2), _nominal(-0.1)] * 3
    rng = np.random.default_rng(23)
    n = len(models)
    laws = [DisturbanceObserverLaw(k_o=10.0 + 5 * i, kp=100.0 + 5 * i,
                                   observer_input=observer_input) for i in range(n)]
    states = [(rng.uniform(-2.0, 2.0, (n, 6)), rng.uniform(-2.0, 2.0, (n, 6)))
              for _ in range(4)]
    refs = [Reference(*(rng.normal(size=(n, 6)) for _ in range(3)), 0.001 * k)
            for k in range(4)]
    m3 = np.stack([np.eye(6) * (1.0 + i) + 0.1 for i in range(n)])
    biases = [rng.normal(size=(n, 6)) for _ in range(4)]
    applied = [rng.normal(size=(n, 6)) for _ in range(4)]

    def run() -> tuple[list[NDArray], NDArray]:
        outs = []
        bias, app = np.zeros((n, 6)), np.zeros((n, 6))
        for k, (q, qd) in enumerate(states):
            bias[...], app[...] = biases[k], applied[k]
            nb = NominalBatch(models, 0.001, m3, bias, _forwarded(models, q, qd), app)
            if k == 0:
                form = builtin_form(laws[0])[1](laws, nb)
            nb.begin(q, qd)
            out = np.empty((n, 6))
            form.torque(refs[k].t, q, qd, refs[k], nb, out)
            outs.append(out)
        return outs, form.d_hat.copy()

    got, d_got = run()
    monkeypatch.setattr(nominal_batch, "TASK_KERNEL", None)
    monkeypatch.setattr(batched_laws, "_kernel", None)
    want, d_want = run()
    for a, b in zip(got, want, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * (1.0 + np.abs(b).max()))
    np.testing.assert_allclose(d_got, d_want, rtol=0, atol=1e-12 * (1.0 + np.abs(d_want).max()))
    assert np.abs(d_want).max() > 1.0


@needs_kernel
def test_the_compiled_task_terms_equal_the_per_run_errors() -> None:
    """``NominalBatch.task_errors`` (C) gives ``pose_and_twist_errors``' ``e``, ``ė`` and
    ``J`` of every run, with the reference one per run or one for all (broadcast), and
    angles past 90° (SciPy's rows)."""
    models = [_nominal(0.0), _nominal(0.2), _nominal(-0.1)] * 3
    rng = np.random.default_rng(5)
    n = len(models)
    q, qd = rng.uniform(-3.0, 3.0, (n, 6)), rng.uniform(-2.0, 2.0, (n, 6))
    q_d = q + rng.normal(scale=0.05, size=(n, 6))
    q_d[::4, 3] += 2.0                                       # angles past 90°
    qd_d = rng.uniform(-2.0, 2.0, (n, 6))
    nb = NominalBatch(models, 0.001, np.zeros((n, 6, 6)), np.zeros((n, 6)),
                      _forwarded(models, q, qd), np.zeros((n, 6)))
    views = [NominalModel(m) for m in models]
    refs = [Reference(q_d[i], qd_d[i], np.zeros(6), 0.0) for i in range(n)]
    nb.begin(q, qd)
    poses = [views[i].flange_pose(q_d[i]) for i in range(n)]
    xd_d = np.stack([views[i].jacobian(q_d[i]) @ qd_d[i] for i in range(n)])
    e, de, jac = nb.task_errors(np.stack([p for p, _ in poses]),
                                np.stack([r for _, r in poses]), xd_d)
    assert nb.jacobian() is jac
    wide = 0
    for i in range(n):
        pe, pde, pj, _ = pose_and_twist_errors(q[i], qd[i], refs[i], views[i])
        wide += np.linalg.norm(pe[3:]) > np.pi / 2
        np.testing.assert_allclose(jac[i], pj, rtol=0, atol=1e-14)
        np.testing.assert_allclose(e[i], pe, rtol=0, atol=1e-13)
        np.testing.assert_allclose(de[i], pde, rtol=0, atol=1e-13)
    assert wide >= 2
    nb.begin(q, qd)                                          # one reference for all runs
    e1, de1, jac1 = nb.task_errors(poses[0][0], poses[0][1], xd_d[0])
    for i in range(n):
        p, r = views[i].flange_pose(q[i])
        rv = Rotation.from_matrix(poses[0][1] @ r.T).as_rotvec()
        np.testing.assert_allclose(e1[i], np.concatenate([poses[0][0] - p, rv]), rtol=0,
                                   atol=1e-13)
        np.testing.assert_allclose(de1[i], xd_d[0] - jac1[i] @ qd[i], rtol=0, atol=1e-13)


@pytest.mark.parametrize("name", ["osc", "cpd", "adaptive", "dob", "pbc", "smc"])
def test_the_numpy_path_without_the_kernel_gives_the_per_run_numbers(name: str,
                                                                     monkeypatch) -> None:
    """Where the compiled kernel is not built (no C compiler at install) the task-space
    forms run on NumPy (``dob``'s ``Cᵀq̇`` and ``smc``'s step too), ``pbc``'s ``C·s`` on bias
    evaluations and the regressor on Pinocchio: the same numbers, ≤ 1e-10 rad."""
    monkeypatch.setattr(nominal_batch, "TASK_KERNEL", None)
    monkeypatch.setattr(batched_laws, "_kernel", None)
    cfg = _cfg("ideal")
    every = range(8)
    batched = simulate_batch(_runs(name, "ideal", cfg)[:8], cfg, keep=every)
    reference = simulate_batch(_runs(name, "ideal", cfg, per_run)[:8], cfg, keep=every)
    worst = max(float(np.max(np.abs(o.result.q - r.result.q)))
                for o, r in zip(batched, reference, strict=True))
    assert all(o.law_kernel == "batched" for o in batched)
    assert worst <= TOL_RAD, worst


def test_the_batched_projection_equals_the_per_run_one() -> None:
    """``project_consistent_batch`` against ``project_consistent`` row by row: consistent
    parameters unchanged (the same values), inconsistent ones projected, rows not selected
    left as they are."""
    rng = np.random.default_rng(11)
    theta = np.stack([point_mass_params(rng.uniform(0.1, 5.0), rng.normal(0, 0.1, 3))
                      for _ in range(40)])
    theta[1::2] += rng.normal(0.0, 0.05, (20, 10))        # half of them made inconsistent
    theta[::5, 0] *= -1.0                                   # some with a negative mass
    got = project_consistent_batch(theta)
    changed = 0
    for i in range(40):
        want = project_consistent(theta[i])
        np.testing.assert_allclose(got[i], want, rtol=0, atol=1e-14)
        changed += not np.array_equal(want, theta[i])
    assert 10 < changed < 40
    rows = np.arange(40) % 3 == 0
    some = project_consistent_batch(theta, rows)
    np.testing.assert_array_equal(some[~rows], theta[~rows])
    np.testing.assert_array_equal(some[rows], got[rows])


def test_a_nominal_model_with_friction_keeps_the_per_run_path() -> None:
    from pumactl.model import load_model

    assert batchable_nominal(_nominal(0.0))
    assert not batchable_nominal(load_model(scene=False, friction=True))
    cfg = _cfg("ideal")
    scen = Scenario("n", "nominal")
    setup = prepare(scen, cfg)
    out = simulate_batch([BatchRun(setup.plant, load_model(scene=False, friction=True),
                                   LAWS["smc"](0))], cfg)
    assert out[0].law_kernel == "per-run"


def test_a_subclass_that_overrides_torque_runs_per_run(monkeypatch) -> None:
    monkeypatch.syspath_prepend(str(ROOT))
    from examples.my_batched_law import MyPIDG

    assert batched_form(MyPIDG()) and not batched_form(per_run(MyPIDG()))
    assert not batched_form(PDGravityLaw())  # built-in forms are keyed by the exact class
    assert builtin_form(PDGravityLaw()) is not None
    assert builtin_form(per_run(PDGravityLaw())) is None


# ------------------------------------------------------------------------- plugins

_PLUGIN_SCRIPT = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
from examples.my_batched_law import MyPIDG
from pumactl.batch import BatchRun, simulate_batch
from pumactl.config import RunConfig
from pumactl.hardware import get_hardware
from pumactl.scenarios import get_scenario
from pumactl.sim.setup import prepare

class PerRun(MyPIDG):  # the same law without its batched form
    def torque(self, *args):
        return super().torque(*args)

out = {}
for hw in ("ideal", "puma"):
    cfg = RunConfig(duration_s=0.5, hold_s=0.1, hardware=get_hardware(hw))
    s = prepare(get_scenario("disturbance+payload"), cfg)
    def runs(cls):
        return [BatchRun(s.plant, s.nominal, cls(kp=200.0 + 50 * i, ki=50.0 * i), s.disturbance,
                         noise_seed=i) for i in range(6)]
    a = simulate_batch(runs(MyPIDG), cfg, keep=range(6))
    b = simulate_batch(runs(PerRun), cfg, keep=range(6))
    out[hw] = {"kernels": [o.law_kernel for o in a] + [o.law_kernel for o in b],
               "dq": max(float(abs(x.result.q - y.result.q).max()) for x, y in zip(a, b)),
               "moved": float(abs(a[0].result.q - a[5].result.q).max())}
print(json.dumps(out))
"""


def test_a_plugin_with_and_without_a_batched_form_gives_the_same_numbers() -> None:
    """In a fresh process: ``examples/my_batched_law.py`` on its batched form and the same
    law per run (a subclass that overrides ``torque``)."""
    import json

    proc = subprocess.run([sys.executable, "-c", _PLUGIN_SCRIPT, str(ROOT)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    for hw in ("ideal", "puma"):
        assert out[hw]["kernels"] == ["batched"] * 6 + ["per-run"] * 6
        assert out[hw]["dq"] <= TOL_RAD, out[hw]
        assert out[hw]["moved"] > 1e-6  # the runs differ: their gains were stacked


@pytest.mark.parametrize("name", list(LAWS))
def test_a_runs_numbers_do_not_depend_on_its_batch_neighbours(name: str) -> None:
    """Bit for bit: run 3 of a mixed batch alone, and among the others in another order."""
    cfg = _cfg("puma")
    runs = _runs(name, "puma", cfg)[:8]
    alone = simulate_batch([runs[3]], cfg, keep=[0])[0].result.q
    mixed = simulate_batch(runs[::-1], cfg, keep=[4])[4].result.q
    np.testing.assert_array_equal(alone, mixed)
