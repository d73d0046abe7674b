"""The serial loop's compiled PD-CTC step (``pumactl/controllers/_ctc_step.c``): the same
bits as the NumPy step it replaces, on whole runs (ideal and ``puma`` hardware, a payload
and a disturbance), and taken only where it applies."""

from __future__ import annotations

import numpy as np
import pytest

from pumactl.controllers import ctc
from pumactl.controllers.linear import PDLaw, PIDLaw
from pumactl.simulate import simulate

pytestmark = pytest.mark.skipif(ctc._PDStep is None,
                                reason="the compiled PD-CTC step is not built")

FIELDS = ("q", "qd", "tau", "tau_cmd", "q_meas", "qd_meas")


def _runs(monkeypatch, **kw):
    calls = []
    fused = ctc._pd_step

    def spy(*args):
        calls.append(fused(*args))
        return calls[-1]

    monkeypatch.setattr(ctc, "_pd_step", spy)
    compiled = simulate("pd", **kw)
    assert calls and all(c is not None for c in calls)     # the compiled step ran
    monkeypatch.setattr(ctc, "_PDStep", None)
    numpy_path = simulate("pd", **kw)
    return compiled, numpy_path


@pytest.mark.parametrize("hardware", ["ideal", "puma"])
@pytest.mark.parametrize("scenario", ["nominal", "disturbance+payload"])
def test_the_compiled_pd_step_gives_the_numpy_steps_bits(monkeypatch, hardware: str,
                                                         scenario: str) -> None:
    compiled, numpy_path = _runs(monkeypatch, scenario=scenario, hardware=hardware,
                                 gains={"kp": 150.0, "kv": 25.0}, duration_s=0.5, hold_s=0.1)
    for name in FIELDS:
        a, b = getattr(compiled, name), getattr(numpy_path, name)
        if a is None:
            assert b is None
            continue
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert compiled.metrics() == numpy_path.metrics()


def test_the_compiled_step_leaves_the_laws_error_and_output_as_the_numpy_step() -> None:
    """``u`` (the law's last output) and the nominal data after a step are those of the
    NumPy step; a law that is not PD's own kernel gets no compiled step."""
    import mujoco

    from pumactl.controllers.torque import NominalModel
    from pumactl.model import load_model

    model = load_model(scene=False, visual=False)
    rng = np.random.default_rng(1)
    ref = [np.ascontiguousarray(r) for r in rng.normal(size=(4, 2, 6))]
    qdd = [np.ascontiguousarray(r) for r in rng.normal(size=(4, 6))]
    meas = rng.normal(size=(2, 6))
    out = []
    for step in (ctc._PDStep, None):
        law = ctc.ComputedTorque(PDLaw(kp=[100.0, 200, 300, 40, 50, 60], kv=[10.0] * 6))
        view = NominalModel(model, mujoco.MjData(model))
        law.reset(view)
        old, ctc._PDStep = ctc._PDStep, step
        try:
            kernel = law.step_kernel(view, ref, qdd)
        finally:
            ctc._PDStep = old
        tau = np.empty(6)
        kernel(2, meas, tau)
        out.append((tau.copy(), law.u.copy(), view.data.qacc.copy(), view.data.qpos.copy(),
                    view.data.qvel.copy()))
    for a, b in zip(*out, strict=True):
        np.testing.assert_array_equal(a, b)
    view = NominalModel(model, mujoco.MjData(model))
    assert ctc._pd_step(PIDLaw(), ref, qdd, np.zeros((2, 6)), np.zeros(6), view.data) is None
    assert ctc._pd_step(PDLaw(), np.stack(ref), np.stack(qdd), np.zeros((2, 6)), np.zeros(6),
                        view.data) is None                  # arrays, not rows: NumPy's step
    with pytest.raises(ValueError, match="meas"):
        step = ctc._pd_step(PDLaw(), ref, qdd, np.zeros((2, 6)), np.zeros(6), view.data)
        step(0, np.zeros(6))
    with pytest.raises(IndexError, match="sample 4"):
        step(4, meas)
