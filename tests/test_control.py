"""Closed loop: computed torque on a nominal model, PD / PID laws, scenarios, the step loop."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from pumactl import params
from pumactl.controllers import ComputedTorque, PDLaw, PIDLaw, make_law
from pumactl.metrics import METRIC_KEYS
from pumactl.model import load_model
from pumactl.scenarios import (
    SCENARIOS,
    ConstantDisturbance,
    NoiseDisturbance,
    Scenario,
    SineDisturbance,
    StepDisturbance,
    get_scenario,
)
from pumactl.simulate import SimResult, SimulationDiverged, simulate


@pytest.fixture(scope="module")
def pd_disturbance() -> SimResult:
    return simulate("pd", "disturbance", duration_s=5.0, hold_s=2.0)


def test_pd_ctc_tracks_within_a_milliradian_on_the_exact_model():
    result = simulate("pd", "nominal")
    assert np.max(np.abs(result.e)) <= 1e-3


def test_pd_steady_state_error_under_constant_disturbance_is_minv_tau_over_kp(pd_disturbance):
    model = load_model(scene=False)
    data = mujoco.MjData(model)
    data.qpos[:] = params.Q_GOAL_RAD
    mujoco.mj_forward(model, data)
    mass = np.zeros((6, 6))
    mujoco.mj_fullM(model, data, mass)
    expected = -np.linalg.solve(mass, params.PAPER_DISTURBANCE_NM) / 100.0
    got = np.array(pd_disturbance.metrics()["metrics"]["steady_state_error_rad"])
    np.testing.assert_allclose(got, expected, rtol=0.05)


def test_pid_ctc_removes_the_constant_disturbance_error():
    result = simulate("pid", "disturbance", duration_s=5.0, hold_s=4.0)
    assert np.max(np.abs(result.e[-1])) < 1e-5


def test_payload_mismatch_is_real_and_nominal_model_is_untouched():
    scen = get_scenario("payload")
    nominal = scen.nominal_model()
    masses = nominal.body_mass.copy()
    inertia = nominal.body_inertia.copy()
    loaded = simulate("pd", scen, nominal=nominal, duration_s=2.0, hold_s=0.5)
    np.testing.assert_array_equal(nominal.body_mass, masses)
    np.testing.assert_array_equal(nominal.body_inertia, inertia)
    clean = simulate("pd", "nominal", duration_s=2.0, hold_s=0.5)
    assert np.max(np.abs(loaded.e)) > 10 * np.max(np.abs(clean.e))
    # The payload hangs on joint 5: its error is the largest, as the paper notes.
    assert int(np.argmax(np.max(np.abs(loaded.e), axis=0))) == 4


def test_friction_scenario_has_friction_in_the_plant_only():
    scen = get_scenario("friction")
    assert np.any(scen.plant_model().dof_frictionloss)
    assert not np.any(scen.nominal_model().dof_frictionloss)


def test_same_inputs_give_bit_identical_results():
    a = simulate("pid", "noise", duration_s=1.0, hold_s=0.2)
    b = simulate("pid", "noise", duration_s=1.0, hold_s=0.2)
    for key in SimResult.ARRAYS:
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))


def test_result_logs_have_one_row_per_step_and_the_reference_ends_at_qf():
    r = simulate("pd", "nominal", duration_s=1.0, hold_s=0.5, dt_s=0.002)
    assert r.time_s.shape == (751,)
    assert r.q.shape == r.tau.shape == r.q_d.shape == (751, 6)
    np.testing.assert_allclose(r.q_d[-1], params.Q_GOAL_RAD, atol=1e-14)
    np.testing.assert_array_equal(r.qd_d[-1], 0.0)
    np.testing.assert_allclose(r.q_d[0], 0.0, atol=1e-15)


def test_zero_order_hold_keeps_torque_between_control_steps():
    r = simulate("pd", "nominal", duration_s=1.0, hold_s=0.0, control_every=5)
    np.testing.assert_array_equal(r.tau[1:5], np.repeat(r.tau[:1], 4, axis=0))
    assert np.max(np.abs(r.e)) < 5e-3


def test_step_and_sine_and_noise_disturbances():
    t = np.arange(0, 3.0, 0.001)
    step = StepDisturbance([1, 2, 3, 4, 5, 6], t_step_s=1.0).torques(t)
    assert np.all(step[t < 1.0] == 0) and np.all(step[t >= 1.0] == [1, 2, 3, 4, 5, 6])
    sine = SineDisturbance(2.0, frequency_hz=2.0).torques(t)
    assert sine.max() == pytest.approx(2.0, abs=1e-3)
    noise = NoiseDisturbance([1, 1, 1, 0.5, 0.5, 0.5], bandwidth_hz=5.0, seed=3).torques(t)
    np.testing.assert_allclose(np.sqrt(np.mean(noise**2, axis=0)), [1, 1, 1, .5, .5, .5])
    np.testing.assert_array_equal(
        noise, NoiseDisturbance([1, 1, 1, 0.5, 0.5, 0.5], bandwidth_hz=5.0, seed=3).torques(t)
    )
    assert not np.array_equal(noise, NoiseDisturbance(1.0, seed=4).torques(t))
    # band-limited: little power above 3x the cut-off
    spectrum = np.abs(np.fft.rfft(noise[:, 0])) ** 2
    freqs = np.fft.rfftfreq(len(t), 0.001)
    assert spectrum[freqs > 15].sum() < 1e-3 * spectrum.sum()


def test_constant_disturbance_goes_through_qfrc_applied(pd_disturbance):
    np.testing.assert_array_equal(pd_disturbance.disturbance[0], params.PAPER_DISTURBANCE_NM)
    np.testing.assert_array_equal(pd_disturbance.disturbance[-1], params.PAPER_DISTURBANCE_NM)


def test_metrics_have_named_keys_and_match_an_independent_computation(pd_disturbance):
    # The definitions are pinned on hand-computed signals in test_metrics.py; here the real
    # run's metrics are recomputed independently (scipy's trapezoid, explicit loops).
    from scipy.integrate import trapezoid

    m = pd_disturbance.metrics()
    assert list(m["metrics"]) == list(METRIC_KEYS)
    assert set(m["overall"]) == set(METRIC_KEYS)
    r = pd_disturbance
    e = r.q_d - r.q
    for j in range(6):
        col = [float(x) for x in e[:, j]]
        assert m["metrics"]["max_abs_error_rad"][j] == max(abs(x) for x in col)
        assert m["metrics"]["final_error_rad"][j] == col[-1]
        assert m["metrics"]["peak_torque_nm"][j] == max(abs(float(x)) for x in r.tau[:, j])
        assert m["metrics"]["iae_rad_s"][j] == pytest.approx(
            trapezoid(np.abs(e[:, j]), r.time_s), rel=1e-12)
        last = r.time_s >= r.time_s[-1] - 0.5 - 1e-9
        assert np.count_nonzero(last) == 501  # 0.5 s at 1 ms, both ends included
        assert m["metrics"]["steady_state_error_rad"][j] == pytest.approx(
            sum(x for x, keep in zip(col, last, strict=True) if keep) / 501, rel=1e-12)
    assert m["overall"]["max_abs_error_rad"] == max(m["metrics"]["max_abs_error_rad"])
    assert m["overall"]["iae_rad_s"] == pytest.approx(sum(m["metrics"]["iae_rad_s"]), rel=1e-12)


def test_result_round_trips_through_npz_and_csv(tmp_path, pd_disturbance):
    path = pd_disturbance.save_npz(tmp_path / "run.npz")
    back = SimResult.load_npz(path)
    for key in SimResult.ARRAYS:
        np.testing.assert_array_equal(getattr(back, key), getattr(pd_disturbance, key))
    assert back.params == pd_disturbance.params and back.controller == "pd"
    csv_path = pd_disturbance.save_csv(tmp_path / "run.csv")
    table = np.genfromtxt(csv_path, delimiter=",", names=True)
    assert len(table) == len(pd_disturbance.time_s)
    np.testing.assert_array_equal(table["q_rad_j5"], pd_disturbance.q[:, 4])
    assert not list(tmp_path.glob("*.partial*"))


def test_pid_integral_resets_and_clamps():
    law = PIDLaw(ki=10.0, integral_limit=0.01)
    out = np.zeros(6)
    for _ in range(100):
        law.compute(np.ones(6), np.zeros(6), 0.001, out)
    np.testing.assert_allclose(law.integral, 0.01)
    law.reset()
    np.testing.assert_array_equal(law.integral, 0.0)
    np.testing.assert_allclose(law.compute(np.ones(6), np.zeros(6), 0.001, out),
                               100 + 10 * 0.001)


def test_pd_law_per_joint_gains():
    law = PDLaw(kp=[1, 2, 3, 4, 5, 6], kv=0.5)
    out = law.compute(np.ones(6), 2 * np.ones(6), 0.001, np.zeros(6))
    np.testing.assert_array_equal(out, [2, 3, 4, 5, 6, 7])
    assert law.params() == {"kp": [1, 2, 3, 4, 5, 6], "kv": [0.5] * 6}


def test_computed_torque_cancels_dynamics_on_the_exact_model():
    model = load_model(scene=False)
    from pumactl.controllers.torque import NominalModel, Reference

    ctc = ComputedTorque(PDLaw(0.0, 0.0))
    view = NominalModel(load_model(scene=False))
    ctc.reset(view)
    rng = np.random.default_rng(0)
    q, qd, qdd = rng.normal(size=(3, 6))
    tau = ctc.torque(0.0, q, qd, Reference(q, qd, qdd), view, np.zeros(6))
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:], data.ctrl[:] = q, qd, tau
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.qacc, qdd, atol=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"kp": [1, 2, 3]}, "kp"),
        ({"kp": float("nan")}, "kp"),
        ({"kv": float("inf")}, "kv"),
        ({"kv": -1.0}, "kv"),
        ({"kp": "stiff"}, "kp"),
    ],
)
def test_raises_if_pd_gains_are_invalid(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        PDLaw(**kwargs)


def test_raises_if_pid_gains_are_invalid():
    with pytest.raises(ValueError, match="ki"):
        PIDLaw(ki=-1)
    with pytest.raises(ValueError, match="integral_limit"):
        PIDLaw(integral_limit=0.0)


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(ValueError, match="valid: pd, pid, flc"):
        make_law("lqr")
    with pytest.raises(ValueError, match="disturbance\\+payload"):
        get_scenario("windy")
    with pytest.raises(ValueError, match="unknown parameter .kq."):
        make_law("pd", kq=1.0)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"duration_s": 0.0}, "duration_s"),
        ({"duration_s": -1.0}, "duration_s"),
        ({"duration_s": float("nan")}, "duration_s"),
        ({"hold_s": -0.5}, "hold_s"),
        ({"dt_s": 0.0}, "dt_s"),
        ({"control_every": 0}, "control_every"),
        ({"control_every": 1.5}, "control_every"),
        ({"dt_s": 0.0007}, "whole number"),
        ({"qf": [0, 1]}, "qf"),
    ],
)
def test_raises_if_simulation_settings_are_invalid(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        simulate("pd", "nominal", **kwargs)


def test_raises_if_disturbance_settings_are_invalid():
    with pytest.raises(ValueError, match="amplitude_nm"):
        ConstantDisturbance([1, 2])
    with pytest.raises(ValueError, match="frequency_hz"):
        SineDisturbance(1.0, frequency_hz=0.0)
    with pytest.raises(ValueError, match="seed"):
        NoiseDisturbance(1.0, seed=-1)
    with pytest.raises(ValueError, match="bandwidth_hz"):
        NoiseDisturbance(1.0, bandwidth_hz=600.0).torques(np.arange(0, 1, 0.001))


def test_divergence_stops_the_run_and_says_when_and_which_joint(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its instability warning to ./MUJOCO_LOG.TXT
    wild = Scenario("wild", "a huge torque on joint 3",
                    disturbance=ConstantDisturbance([0, 0, 1e12, 0, 0, 0]))
    with pytest.raises(SimulationDiverged, match=r"t = .* s.*j\d|j\d.*t = "):
        simulate("pd", wild, duration_s=1.0, hold_s=0.0)


def test_every_registered_scenario_runs():
    for name in SCENARIOS:
        r = simulate("pd", name, duration_s=0.2, hold_s=0.0)
        assert np.all(np.isfinite(r.q)), name


@pytest.mark.parametrize("name, params, hardware", [
    ("pd", {}, "ideal"), ("pid", {}, "ideal"), ("pid", {"integral_limit": 0.002}, "ideal"),
    ("flc", {}, "ideal"), ("fpid", {}, "ideal"), ("fpid", {"integral_limit": 0.002}, "ideal"),
    ("pid", {}, "puma"), ("fpid", {}, "puma"),
])
def test_law_kernels_equal_their_compute_methods_bit_for_bit(name, params, hardware):
    """The step loop calls each law's prebound kernel; a law whose ``compute`` is replaced
    on the instance goes through ``compute``. Both must give the same bits (PID's clamp
    branch and the fuzzy PID included; the clamp is small enough to act)."""
    law = make_law(name, **params)
    slow = make_law(name, **params)
    slow.compute = type(slow).compute.__get__(slow)  # an instance override: generic path
    assert slow.kernel(0.003).__name__ == "call" and law.kernel(0.003).__name__ != "call"
    kw = {"duration_s": 1.0, "hold_s": 0.3, "control_every": 3, "hardware": hardware}
    fast_r = simulate(law, "disturbance+payload", **kw)
    slow_r = simulate(slow, "disturbance+payload", **kw)
    for key in SimResult.ARRAYS:
        np.testing.assert_array_equal(getattr(fast_r, key), getattr(slow_r, key))
    if "integral_limit" in params:
        assert np.any(np.abs(law.integral) >= 0.002 * (1 - 1e-12))  # the clamp acted
