"""Which torque the disturbance observer sees (issue 28, item 6): on ``puma`` hardware the
torque the plant received (``observer_input = "applied"``, the default), the law's command as
an option; the observer's defining recursion recomputed from a run's logs with each torque;
bit-identical forms on ideal hardware in the serial and the lockstep loop; what a plugin
sees as ``model.applied`` (and that one that never reads it runs as before)."""

from __future__ import annotations

import numpy as np
import pytest

from pumactl.batch import BatchRun, simulate_batch
from pumactl.config import RunConfig
from pumactl.controllers.dob import DEFAULT_OBSERVER_INPUT, DisturbanceObserverLaw
from pumactl.controllers.registry import make_law
from pumactl.controllers.torque import TorqueLaw
from pumactl.hardware import get_hardware
from pumactl.regressor import regressor_for
from pumactl.scenarios import get_scenario
from pumactl.sim.serial import simulate
from pumactl.sim.setup import disturbance_torques, prepare

SHORT = {"duration_s": 0.4, "hold_s": 0.1}
GAINS = {"kp": [900.0] * 6, "kv": [50.0] * 6, "k_o": [40.0] * 6}


def _replay(result, torque: np.ndarray, k_o: float) -> np.ndarray:
    """``d̂_k`` from the run's measured states and a torque log by the observer's recursion
    ``r_k = K_O(p_k − p_0 − I_k)``, ``I_{k+1} = I_k + T(τ̄_k + C_kᵀq̇_k − g_k + r_k)``, on the
    run's nominal model (the paper's arm: no friction)."""
    cfg = RunConfig(**SHORT, hardware=get_hardware("puma"))
    reg = regressor_for(prepare(get_scenario("payload"), cfg).nominal, None)
    q, qd = result.q_meas, result.qd_meas
    period = result.dt_s * result.control_every
    integral = np.zeros(6)
    p0 = reg.mass_matrix(q[0]) @ qd[0]
    out = np.empty((len(q), 6))
    for k in range(len(q)):
        p = reg.mass_matrix(q[k]) @ qd[k]
        beta = reg.coriolis(q[k], qd[k]).T @ qd[k] - reg.gravity(q[k])
        out[k] = k_o * (p - p0 - integral)
        integral = integral + period * (torque[k] + beta + out[k])
    return out


@pytest.mark.parametrize("observer_input", ["applied", "commanded"])
def test_the_observer_integrates_the_torque_it_is_said_to_see(observer_input) -> None:
    """puma hardware (delay, saturation): the logged ``d̂`` is the recursion fed the applied
    torque log (``tau``) or the command log (``tau_cmd``), and not the other one."""
    r = simulate("dob", "payload", hardware="puma", **SHORT,
                 gains={**GAINS, "observer_input": observer_input})
    assert r.params["observer_input"] == observer_input
    d_hat = r.signals["d_hat"]
    seen, other = (r.tau, r.tau_cmd) if observer_input == "applied" else (r.tau_cmd, r.tau)
    assert np.max(np.abs(r.tau - r.tau_cmd)) > 1.0  # the torque path matters here [N·m]
    np.testing.assert_allclose(_replay(r, seen, 40.0), d_hat, rtol=0, atol=1e-8)
    assert np.max(np.abs(_replay(r, other, 40.0) - d_hat)) > 1e-3


def test_applied_is_the_default_and_a_bad_input_is_named() -> None:
    assert DEFAULT_OBSERVER_INPUT == "applied"
    assert DisturbanceObserverLaw().params()["observer_input"] == "applied"
    assert make_law("dob", **DisturbanceObserverLaw(observer_input="commanded").params()
                    ).observer_input == "commanded"
    with pytest.raises(ValueError, match="observer_input must be one of applied, commanded, "
                                         "got 'measured'"):
        DisturbanceObserverLaw(observer_input="measured")


def test_on_ideal_hardware_both_inputs_give_the_same_run_bit_for_bit() -> None:
    runs = {i: simulate("dob", "disturbance+payload", hardware="ideal", control_every=2,
                        **SHORT, gains={**GAINS, "observer_input": i})
            for i in ("applied", "commanded")}
    a, c = runs["applied"], runs["commanded"]
    assert np.array_equal(a.q, c.q) and np.array_equal(a.tau, c.tau)
    assert np.array_equal(a.signals["d_hat"], c.signals["d_hat"])
    assert np.any(a.signals["d_hat"] != 0.0)


def _batch(law: TorqueLaw, scenario: str, hardware: str, per_run: bool = False) -> list:
    """One run of ``law`` in the lockstep loop (the profile's noise seed, as serially)."""
    cfg = RunConfig(**SHORT, hardware=get_hardware(hardware))
    scen = get_scenario(scenario)
    setup = prepare(scen, cfg)
    if per_run:  # a subclass that overrides torque: the lockstep loop runs it per run
        law.__class__ = type("PerRunDOB", (DisturbanceObserverLaw,),
                             {"torque": DisturbanceObserverLaw.torque})
    runs = [BatchRun(setup.plant, setup.nominal, law, disturbance_torques(scen, cfg.time_s),
                     "law", {})]
    return simulate_batch(runs, cfg, keep=[0])


def _dob(observer_input: str) -> DisturbanceObserverLaw:
    return DisturbanceObserverLaw(**GAINS, observer_input=observer_input)


@pytest.mark.parametrize("per_run", [False, True])
def test_in_the_lockstep_loop_ideal_hardware_gives_one_run_for_both_inputs(per_run) -> None:
    a, c = (_batch(_dob(i), "disturbance+payload", "ideal", per_run)[0]
            for i in ("applied", "commanded"))
    assert a.law_kernel == c.law_kernel == ("per-run" if per_run else "batched")
    assert np.array_equal(a.result.q, c.result.q)


@pytest.mark.parametrize("observer_input", ["applied", "commanded"])
@pytest.mark.parametrize("per_run", [False, True])
def test_the_lockstep_loop_feeds_each_input_as_the_serial_loop(observer_input, per_run
                                                               ) -> None:
    serial = simulate("dob", "disturbance+payload", hardware="puma", **SHORT,
                      gains={**GAINS, "observer_input": observer_input})
    (o,) = _batch(_dob(observer_input), "disturbance+payload", "puma", per_run)
    assert o.law_kernel == ("per-run" if per_run else "batched")
    np.testing.assert_allclose(o.result.q, serial.q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(o.result.signals["d_hat"], serial.signals["d_hat"], rtol=0,
                               atol=1e-6)


class _SeesApplied(TorqueLaw):
    """A plugin written against the unchanged interface that records ``model.applied`` and
    feeds a tenth of it back (so a loop that passed another torque would move the arm
    elsewhere)."""

    name = "sees_applied"

    def __init__(self) -> None:
        self.seen: list = []

    def torque(self, t, q, qd, ref, model, out):
        applied = model.applied
        self.seen.append((applied.copy(), applied.flags.writeable))
        out[:] = model.inverse(q, qd, 400.0 * (ref.q - q) + 40.0 * (ref.qd - qd) + ref.qdd)
        out += 0.1 * applied

    def params(self):
        return {}


@pytest.mark.parametrize("hardware,every", [("puma", 1), ("puma", 2), ("ideal", 1)])
def test_a_plugin_sees_the_torque_applied_over_the_last_period(hardware, every) -> None:
    law = _SeesApplied()
    r = simulate(law, "payload", hardware=hardware, control_every=every, **SHORT)
    steps = range(0, len(r.q), every)
    assert len(law.seen) == len(steps)
    assert np.all(law.seen[0][0] == 0.0)  # nothing applied before the first step
    assert not any(w for _, w in law.seen)  # read-only for the law
    for i, k in enumerate(steps):
        if k:
            np.testing.assert_array_equal(law.seen[i][0], r.tau[k - 1])
    if hardware == "puma":  # the applied torque, not the command
        assert any(np.any(law.seen[i][0] != r.tau_cmd[k - 1]) for i, k in enumerate(steps)
                   if k)
        (o,) = _batch(_SeesApplied(), "payload", hardware)
        assert o.law_kernel == "per-run" and o.status == "ok"
        if every == 1:
            np.testing.assert_allclose(o.result.q, r.q, rtol=0, atol=1e-10)


def test_the_damping_rule_gives_both_inputs_one_zeta() -> None:
    """The damping rule calls a law on its own (``model.applied`` is None: the ideal nominal
    loop, where ``applied`` means the command), so DOB's ζ is the same for both inputs.
    (Plugins that never read ``model.applied``: tests/test_torque_law_loops.py.)"""
    from pumactl.damping import closed_loop_damping

    z = {i: closed_loop_damping("dob", {"kp": 900.0, "kv": 9.0, "k_o": 50.0,
                                        "observer_input": i})["zeta"]
         for i in ("applied", "commanded")}
    assert z["applied"] == z["commanded"]
