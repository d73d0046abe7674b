"""Building and running one :class:`~pumactl.sweep.spec.RunSpec`: its scenario, nominal
model and gains (:func:`simulation_inputs`) and its results row (:func:`run_one`).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterable
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from pumactl import moves, params
from pumactl._validate import one_line
from pumactl.controllers.registry import get_controller
from pumactl.dynamics import Payload
from pumactl.hardware import PUMA_TORQUE_LIMITS_NM, get_hardware
from pumactl.model import LINK_BODIES, load_model
from pumactl.scenarios import (
    ConstantDisturbance,
    Disturbance,
    NoiseDisturbance,
    Scenario,
    SineDisturbance,
    StepDisturbance,
)
from pumactl.sim.guards import SimulationDiverged
from pumactl.sim.serial import simulate
from pumactl.sweep.spec import (
    COLUMNS,
    DT_S,
    NOISE_BANDWIDTH_HZ,
    PAPER_DISTURBANCE_SCALE,
    SINE_FREQUENCY_HZ,
    RunSpec,
    spec_control_every,
)

# --------------------------------------------------------------------------------------------
# building and running one spec


def _sum_disturbance(parts: list[Any]) -> Any:
    if not parts:
        return Disturbance()
    if len(parts) == 1:
        return parts[0]

    class SumDisturbance(Disturbance):
        kind = "sum"

        def torques(self, time_s: NDArray[np.float64]) -> NDArray[np.float64]:
            return sum((p.torques(time_s) for p in parts), np.zeros((len(time_s), 6)))

        def describe(self) -> dict:
            return {"kind": self.kind, "parts": [p.describe() for p in parts]}

    return SumDisturbance()


def spec_gains(spec: RunSpec) -> dict[str, Any]:
    """The controller's parameters for ``spec``: its base ``params`` (default: none, i.e.
    the registry's defaults) with the gains scaled by ``gain_scale``."""
    base = json.loads(spec.params) if spec.params else {}
    if spec.gain_scale == 1.0:
        return base  # exactly the controller's defaults (or the given parameters)
    return get_controller(spec.controller).scale_gains(base, spec.gain_scale)


def check_laws(specs: Iterable[RunSpec]) -> None:
    """Build each built-in controller's law of ``specs`` once (per distinct parameters), so
    that bad parameters (a ``fis`` that is no ``.fis`` file) are refused before a sweep
    writes anything. A plugin's law is not built here: its constructor is the user's code,
    run in the workers.

    Raises:
        ValueError: the first spec whose law cannot be built (names the controller).
    """
    seen: set[tuple[str, str, float]] = set()
    for spec in specs:
        key = (spec.controller, spec.params, spec.gain_scale)
        if key in seen or get_controller(spec.controller).plugin:
            continue
        seen.add(key)
        get_controller(spec.controller).make(**spec_gains(spec))


def simulation_inputs(spec: RunSpec) -> tuple[Any, Any, dict[str, Any]]:
    """What :func:`run_one` passes to :func:`pumactl.simulate.simulate`.

    Returns:
        ``(scenario, nominal, gains)``: the :class:`~pumactl.scenarios.Scenario` (plant:
        payload and disturbance, :func:`spec_scenario`), the nominal ``MjModel`` with the
        mass error applied (:func:`spec_nominal`) and the gain keywords for
        :func:`~pumactl.controllers.make_law` (empty: the defaults).
    """
    return spec_scenario(spec), spec_nominal(spec), spec_gains(spec)


class HeldDisturbance(Disturbance):
    """``inner``'s torques on the grid of ``period_s`` [s], each held over the finer steps in
    between: a spec with a finer physics step is disturbed as on the 1 ms grid (a noise
    disturbance's realisation is drawn per grid point: on a finer grid it would be another
    one), so only the plant's integration changes.

    Args:
        inner: the disturbance.
        period_s: the grid it is evaluated on [s] (:data:`~pumactl.sweep.spec.DT_S`).
    """

    def __init__(self, inner: Disturbance, period_s: float) -> None:
        self.inner, self.period_s = inner, float(period_s)
        self.kind = inner.kind

    def torques(self, time_s: NDArray[np.float64]) -> NDArray[np.float64]:
        idx = np.floor(np.asarray(time_s) / self.period_s + 1e-6).astype(np.intp)
        if not len(idx):
            return np.zeros((0, 6))
        coarse = np.arange(int(idx.max()) + 1) * self.period_s
        return self.inner.torques(coarse)[idx]

    def describe(self) -> dict:
        return {**self.inner.describe(), "held_s": self.period_s}


def spec_nominal(spec: RunSpec, *, visual: bool = True) -> Any:
    """The controller's nominal ``MjModel`` of ``spec``: no payload, no friction, link
    ``i``'s mass and inertia scaled by ``1 + e_i`` (``e_i`` from ``link_mass_errors``, else
    ``mass_error`` for every link; a fresh model each call; ``visual``: see
    :func:`pumactl.model.load_model`)."""
    nominal = load_model(scene=False, visual=visual)
    ids = [nominal.body(b).id for b in LINK_BODIES]
    if spec.link_mass_errors:
        factors = 1.0 + np.array(json.loads(spec.link_mass_errors))
        nominal.body_mass[ids] *= factors
        nominal.body_inertia[ids] *= factors[:, None]
        mujoco.mj_setConst(nominal, mujoco.MjData(nominal))
    elif spec.mass_error != 0.0:
        factor = 1.0 + spec.mass_error
        nominal.body_mass[ids] *= factor
        nominal.body_inertia[ids] *= factor
        mujoco.mj_setConst(nominal, mujoco.MjData(nominal))
    return nominal


def disturbance_amplitude(spec: RunSpec, scale: float) -> NDArray[np.float64]:
    """The disturbance torque per joint [N·m] of size ``scale`` (``disturbance_scale`` or
    ``noise_scale``) in ``spec``'s direction: ``(scale / 0.1)·tau_d`` for the paper's
    (``disturbance_direction`` ``""``), else ``(scale / 0.1)·‖tau_d ⊘ τ_lim‖·(u ⊙ τ_lim)``
    (see :class:`~pumactl.sweep.RunSpec`)."""
    tau_d = np.asarray(params.PAPER_DISTURBANCE_NM, dtype=np.float64)
    if not spec.disturbance_direction:
        return scale / PAPER_DISTURBANCE_SCALE * tau_d
    u = np.array(json.loads(spec.disturbance_direction))
    size = float(np.linalg.norm(tau_d / PUMA_TORQUE_LIMITS_NM))
    return scale / PAPER_DISTURBANCE_SCALE * size * (u * PUMA_TORQUE_LIMITS_NM)


def spec_reference(spec: RunSpec) -> Any:
    """The :class:`~pumactl.references.Reference` of ``spec``'s ``move`` (built once per
    process, :func:`pumactl.moves.move_reference`), or ``None`` for the paper's move."""
    return moves.move_reference(spec.move) if spec.move else None


def spec_scenario(spec: RunSpec) -> Any:
    """The :class:`~pumactl.scenarios.Scenario` of ``spec``: the plant's payload and the
    disturbance (its nominal model is friction-free and payload-free)."""
    parts = []
    if spec.disturbance_scale > 0.0:
        amp = disturbance_amplitude(spec, spec.disturbance_scale)
        if spec.disturbance_kind == "step":
            parts.append(StepDisturbance(amp, 0.5 * spec.duration_s))
        elif spec.disturbance_kind == "sine":
            parts.append(SineDisturbance(amp, SINE_FREQUENCY_HZ))
        else:
            parts.append(ConstantDisturbance(amp))
    if spec.noise_scale > 0.0:
        parts.append(NoiseDisturbance(np.abs(disturbance_amplitude(spec, spec.noise_scale)),
                                      NOISE_BANDWIDTH_HZ, spec.seed))
    pos = np.array([spec.payload_x_m, spec.payload_y_m, spec.payload_z_m])
    payload = Payload(spec.payload_kg, pos) if spec.payload_kg > 0.0 else None
    disturbance = _sum_disturbance(parts)
    if parts and spec.dt_s != DT_S:
        disturbance = HeldDisturbance(disturbance, DT_S)
    return Scenario(
        name="sweep",
        description=(f"sweep run {spec.key()}: payload {spec.payload_kg:g} kg, disturbance "
                     f"{spec.disturbance_scale:g}, noise {spec.noise_scale:g} of peak torque"),
        payload=payload, disturbance=disturbance)


def spec_hardware(spec: RunSpec) -> Any:
    """The :class:`~pumactl.hardware.HardwareProfile` of ``spec``."""
    hw = spec.hardware
    return get_hardware(json.loads(hw) if hw.startswith("{") else hw)


MESSAGE_CHARS = 500
"""Longest ``message`` of a sweep row [characters] (on one line)."""


def run_one(spec: RunSpec) -> dict[str, Any]:
    """Run one spec and return its row (see :data:`COLUMNS`).

    A run that diverges (:class:`~pumactl.simulate.SimulationDiverged`) gives a row with
    ``status = "diverged"``, the message and NaN metrics; any other error propagates.
    """
    if not isinstance(spec, RunSpec):
        raise ValueError(f"spec must be a RunSpec, got {type(spec).__name__}")
    row: dict[str, Any] = {**spec.to_dict(), "key": spec.key()}
    t0 = time.perf_counter()
    scen, nominal, gains = simulation_inputs(spec)
    try:
        ref = spec_reference(spec)  # a move sets the duration (the spec's, checked)
        timing = {"duration_s": spec.duration_s} if ref is None else {"reference": ref}
        result = simulate(spec.controller, scen, hold_s=spec.hold_s, dt_s=spec.dt_s,
                          control_every=spec_control_every(spec), gains=gains,
                          nominal=nominal, hardware=spec_hardware(spec), **timing)
        m = result.metrics()
    except SimulationDiverged as exc:
        row.update(status="diverged", message=one_line(exc, MESSAGE_CHARS))  # metrics stay NaN
    else:
        row.update(status="ok", message="")
        row.update({k: float(v) for k, v in m["overall"].items()})
        for k, per in m["metrics"].items():
            row.update({f"{k}_{j}": float(v) for j, v in zip(m["joints"], per, strict=True)})
    row["wall_s"] = time.perf_counter() - t0
    return {c: row.get(c, math.nan) for c in COLUMNS}

