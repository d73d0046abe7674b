"""The step loop's bookkeeping: progress reports, divergence checks in both loops (ideal and
through a hardware profile), result files that round-trip their metadata."""

from __future__ import annotations

import numpy as np
import pytest

from pumactl.scenarios import ConstantDisturbance, Scenario
from pumactl.simulate import SimResult, SimulationDiverged, reference, simulate

WILD = Scenario("wild", "a huge torque on joint 3",
                disturbance=ConstantDisturbance([0, 0, 1e12, 0, 0, 0]))


@pytest.mark.parametrize("hardware", ["ideal", "puma"])
def test_progress_is_reported_every_500_steps_and_at_the_end(hardware):
    calls: list[tuple[int, int]] = []
    simulate("pd", "nominal", duration_s=1.2, hold_s=0.3, hardware=hardware,
             progress=lambda done, total: calls.append((done, total)))
    assert sorted(set(calls)) == [(500, 1500), (1000, 1500), (1500, 1500)]
    assert calls == sorted(calls) and calls[-1] == (1500, 1500)


@pytest.mark.parametrize("hardware", ["ideal", "puma"])
@pytest.mark.parametrize("duration_s", [1.0, 0.05])  # 0.05 s: fewer steps than one check block
def test_divergence_is_caught_in_both_loops_and_in_a_short_run(tmp_path, monkeypatch,
                                                               hardware, duration_s):
    monkeypatch.chdir(tmp_path)  # MuJoCo may write MUJOCO_LOG.TXT
    with pytest.raises(SimulationDiverged, match=r"t = 0\.0\d+ s"):
        simulate("pd", WILD, duration_s=duration_s, hold_s=0.0, hardware=hardware)


@pytest.mark.parametrize("hardware", ["ideal", "puma"])
def test_npz_round_trip_keeps_the_metadata(tmp_path, hardware):
    r = simulate("pid", "disturbance", duration_s=0.3, hold_s=0.1, hardware=hardware)
    back = SimResult.load_npz(r.save_npz(tmp_path / "run.npz"))
    assert back.meta() == r.meta()
    assert back.extra == r.extra
    for key in SimResult.ARRAYS:
        np.testing.assert_array_equal(getattr(back, key), getattr(r, key))


def test_reference_moves_over_the_duration_then_holds_the_goal():
    q0, qf = np.zeros(6), np.arange(1.0, 7.0)
    t = np.arange(0, 2001) * 0.001  # 2 s
    q_d, qd_d, qdd_d = reference(q0, qf, 1.0, t)
    np.testing.assert_allclose(q_d[1000], qf, rtol=0, atol=1e-15)  # t = 1 s exactly: arrived
    np.testing.assert_allclose(q_d[500], 0.5 * qf, rtol=1e-12)  # quintic: half way at t/2
    np.testing.assert_array_equal(q_d[1001:], np.broadcast_to(qf, (1000, 6)))
    np.testing.assert_array_equal(qd_d[1001:], 0.0)
    np.testing.assert_array_equal(qdd_d[1001:], 0.0)
    assert np.all(qd_d[1:1000] > 0)


@pytest.mark.parametrize("control_every", [1, 3])
def test_every_logged_torque_is_the_ctc_law_of_the_logged_state(control_every):
    """tau_k = M(q_k)(qdd_d,k + Kp·e_k + Kv·ė_k) + N(q_k, qd_k) at every control sample,
    the last sample included (it is logged, never applied), and held in between."""
    from pumactl.controllers import ComputedTorque, PDLaw
    from pumactl.controllers.torque import NominalModel, Reference
    from pumactl.model import load_model

    r = simulate("pd", "disturbance", duration_s=0.3, hold_s=0.1, control_every=control_every)
    n = len(r.time_s) - 1
    ctc = ComputedTorque(PDLaw())
    view = NominalModel(load_model(scene=False), control_period_s=0.001 * control_every)
    ctc.reset(view)
    last_control = n - n % control_every
    for k in (0, control_every, 150 - 150 % control_every, last_control):
        want = ctc.torque(r.time_s[k], r.q[k], r.qd[k],
                          Reference(r.q_d[k], r.qd_d[k], r.qdd_d[k]), view, np.zeros(6))
        np.testing.assert_allclose(r.tau[k], want, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(r.tau[last_control:], np.broadcast_to(
        r.tau[last_control], (n + 1 - last_control, 6)))


def test_on_a_hardware_profile_each_command_is_the_ctc_law_of_the_measurement():
    """Through a hardware profile the law sees the measurement: tau_cmd_k is the CTC torque
    of (q_meas_k, qd_meas_k) at every control sample, the last sample included."""
    from pumactl.controllers import ComputedTorque, PDLaw
    from pumactl.controllers.torque import NominalModel, Reference
    from pumactl.model import load_model

    r = simulate("pd", "disturbance", duration_s=0.3, hold_s=0.1, hardware="puma")
    n = len(r.time_s) - 1
    step = r.control_every
    ctc = ComputedTorque(PDLaw())
    view = NominalModel(load_model(scene=False), control_period_s=0.001 * step)
    ctc.reset(view)
    for k in sorted({0, step, n - n % step}):
        want = ctc.torque(r.time_s[k], r.q_meas[k], r.qd_meas[k],
                          Reference(r.q_d[k], r.qd_d[k], r.qdd_d[k]), view, np.zeros(6))
        np.testing.assert_allclose(r.tau_cmd[k], want, rtol=1e-12, atol=1e-12)


def test_the_hardware_loop_measures_every_sample_the_last_one_included():
    """A profile whose only imperfection is a (never reached) torque limit runs the hardware
    loop with exact sensors: every measurement is the true state of its sample."""
    from pumactl.hardware import HardwareProfile

    exact = HardwareProfile(name="limited", torque_limit_nm=[1e6] * 6)
    assert not exact.is_ideal
    r = simulate("pd", "disturbance", duration_s=0.3, hold_s=0.1, hardware=exact)
    np.testing.assert_array_equal(r.q_meas, r.q)
    np.testing.assert_array_equal(r.qd_meas, r.qd)
    ideal = simulate("pd", "disturbance", duration_s=0.3, hold_s=0.1)
    np.testing.assert_allclose(r.q, ideal.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.tau, ideal.tau, rtol=1e-12, atol=1e-9)


def test_runs_that_reuse_pooled_data_and_shared_models_equal_a_first_run():
    from pumactl.model import shared_model

    first = simulate("pid", "disturbance", duration_s=0.4, hold_s=0.1)
    simulate("flc", "payload", duration_s=0.3, hold_s=0.0, hardware="puma")
    simulate("pd", "friction", duration_s=0.2, hold_s=0.0, dt_s=0.002)
    again = simulate("pid", "disturbance", duration_s=0.4, hold_s=0.1)
    for field in ("q", "qd", "tau"):
        assert np.array_equal(getattr(first, field), getattr(again, field)), field
    # the shared nominal model is read, never written, by the runs
    fresh = mujoco_compiled()
    nominal = shared_model(scene=False)
    for name in ("body_mass", "body_inertia", "dof_damping", "dof_frictionloss",
                 "dof_armature", "actuator_ctrlrange", "actuator_ctrllimited"):
        assert np.array_equal(getattr(nominal, name), getattr(fresh, name)), name
    assert nominal.opt.timestep == fresh.opt.timestep


def mujoco_compiled():
    from pumactl.model import _compile

    return _compile(False, False, None, True, False)


def test_a_scenario_subclass_that_builds_its_own_plant_is_honoured():
    class Heavy(Scenario):
        def plant_model(self, **kw):
            model = super().plant_model(**kw)
            model.body_mass[6] *= 3.0
            return model

    plain = Scenario("plain", "no payload")
    base = simulate("pd", plain, duration_s=0.3, hold_s=0.0)
    heavy = simulate("pd", Heavy("heavy", "link 6 three times as heavy"), duration_s=0.3,
                     hold_s=0.0)
    assert not np.array_equal(base.q, heavy.q)
    assert np.array_equal(simulate("pd", plain, duration_s=0.3, hold_s=0.0).q, base.q)


def test_runs_in_parallel_threads_equal_the_same_runs_one_after_the_other():
    from concurrent.futures import ThreadPoolExecutor

    cases = [("pd", "disturbance"), ("flc", "payload"), ("pid", "nominal"),
             ("fpid", "disturbance+payload")] * 2
    kw = {"duration_s": 0.3, "hold_s": 0.1}
    alone = [simulate(c, s, **kw) for c, s in cases]
    with ThreadPoolExecutor(4) as pool:  # shared model and reference caches, own data pools
        together = list(pool.map(lambda cs: simulate(cs[0], cs[1], **kw), cases))
    for a, b in zip(alone, together, strict=True):
        assert np.array_equal(a.q, b.q) and np.array_equal(a.tau, b.tau)
