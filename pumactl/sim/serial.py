"""The serial closed loop: one scenario's plant under a torque law (computed torque or any
other), one MuJoCo ``MjData`` stepped in Python (:func:`simulate`).

Timing conventions:

* physics at ``dt_s`` (default 1 ms, the model's timestep), ``implicitfast``;
* the reference is ``jtraj(q0, qf)`` over ``duration_s`` (a quintic with zero boundary
  velocity and acceleration), or the run's :class:`~pumactl.references.Reference`, then
  ``qf`` held for ``hold_s``;
* the controller runs every ``control_every`` physics steps and its torque is held in between
  (zero-order hold); its period is ``control_every · dt_s``;
* sample ``k`` of the log is the state at ``t_k = k·dt_s`` (``k = 0..N``,
  ``N = (duration_s + hold_s)/dt_s``) and the torque applied over ``[t_k, t_k+1)``; the
  disturbance row ``k`` acts over the same interval.

Errors are ``e = q_d − q`` [rad] and ``ė = qd_d − qd`` [rad/s].
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl import params
from pumactl.config import RunConfig
from pumactl.controllers.base import OuterLoopLaw
from pumactl.controllers.ctc import as_torque_law
from pumactl.controllers.registry import get_controller
from pumactl.controllers.torque import NominalModel, TorqueLaw, logs_signals
from pumactl.hardware import HardwareProfile
from pumactl.model import pooled_data, state_of
from pumactl.references import Reference
from pumactl.scenarios import Scenario, get_scenario
from pumactl.sim.guards import (
    CHECK_EVERY,
    check_block,
    check_run_memory,
    mujoco_warnings_routed,
)
from pumactl.sim.result import SimResult
from pumactl.sim.setup import Setup, prepare
from pumactl.sim.step import ControlStep, SignalLog, applied_buffer, law_kernel


def simulate(
    controller: str | OuterLoopLaw | TorqueLaw = "pd",
    scenario: str | Scenario = "nominal",
    config: RunConfig | None = None,
    *,
    duration_s: float | None = None,
    hold_s: float | None = None,
    dt_s: float | None = None,
    control_every: int | None = None,
    q0: ArrayLike | None = None,
    qf: ArrayLike | None = None,
    hardware: str | HardwareProfile | None = None,
    reference: Reference | None = None,
    gains: Mapping[str, Any] | None = None,
    nominal: mujoco.MjModel | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> SimResult:
    """Run one closed-loop simulation.

    Args:
        controller: a registry name (``"pd"``, ``"pid"``, ``"flc"``, ``"fpid"``, ``"pdg"``),
            a user law's import path ``"package.module:ClassName"``, an
            :class:`OuterLoopLaw` (run in computed torque) or a
            :class:`~pumactl.controllers.torque.TorqueLaw` instance.
        scenario: a registered scenario name (see :data:`pumactl.scenarios.SCENARIOS`) or a
            :class:`Scenario`.
        config: the run's :class:`~pumactl.config.RunConfig` (timing, q0, qf, hardware);
            default the paper's run. The keyword arguments below override its fields.
        duration_s: length of the move [s], > 0.
        hold_s: time ``qf`` is held after the move [s], ≥ 0.
        dt_s: physics time step [s], > 0 (the plant's ``opt.timestep`` is set to it).
        control_every: control period in physics steps (zero-order hold), ≥ 1.
        q0, qf: start and goal [rad]; defaults: zero pose and the paper's goal.
        hardware: a hardware profile (``"ideal"``, ``"puma"``, a JSON path or a
            :class:`~pumactl.hardware.HardwareProfile`).
        reference: what the arm follows instead of ``jtraj(q0, qf)`` (a
            :class:`~pumactl.references.Reference`); it sets q0, qf and the move's length.
        gains: the controller's parameters by their registry names (e.g. ``{"kp": 50}``);
            the same names ``SimResult.params`` reports.
        nominal: the controller's model; default the scenario's nominal model. Never the
            plant.
        progress: called as ``progress(steps_done, steps_total)`` every 500 steps.

    Returns:
        A :class:`SimResult`.

    Raises:
        ValueError: for bad arguments (the message names the argument).
        SimulationDiverged: the state became non-finite or MuJoCo warned; says when, which
            joint and what the state was.
        LawOutputError: the law returned something that is not a torque (names the law).
    """
    cfg = config if config is not None else _DEFAULT_CONFIG
    if not isinstance(cfg, RunConfig):
        raise ValueError(f"config must be a RunConfig, got {type(cfg).__name__}")
    overrides = {k: v for k, v in (("duration_s", duration_s), ("hold_s", hold_s),
                                   ("dt_s", dt_s), ("control_every", control_every),
                                   ("q0", q0), ("qf", qf), ("hardware", hardware),
                                   ("reference", reference))
                 if v is not None}
    if overrides:
        cfg = cfg.replace(**overrides)
    if gains is not None and not isinstance(gains, Mapping):
        raise ValueError(f"gains must be a mapping of parameter names to values, got "
                         f"{type(gains).__name__}")
    if isinstance(controller, (OuterLoopLaw, TorqueLaw)):
        if gains:
            raise ValueError("gains can only be given with a controller name, not a law")
        law = as_torque_law(controller)
        name = law.name or type(controller).__name__
    else:
        entry = get_controller(controller)
        law, name = as_torque_law(entry.make(**(gains or {}))), entry.name
    scen = get_scenario(scenario)
    check_run_memory(cfg.n_steps)
    setup = prepare(scen, cfg, nominal=nominal)
    with pooled_data(setup.plant) as data, pooled_data(setup.nominal) as nominal_data:
        model = NominalModel(setup.nominal, nominal_data, control_period_s=cfg.ctrl_dt_s)
        return _simulate(setup, data, model, law, name, progress)


_DEFAULT_CONFIG = RunConfig()
"""The paper's run (``RunConfig`` is frozen: one instance serves every call)."""


def _simulate(setup: Setup, data: mujoco.MjData, model: NominalModel, law: TorqueLaw,
              name: str, progress: Callable[[int, int], None] | None) -> SimResult:
    """:func:`simulate` once the set-up, the plant's data and the nominal view are there."""
    cfg = setup.config
    hw = cfg.hardware
    n_steps = cfg.n_steps
    law.reset(model)
    time_s = setup.time_s
    state = np.empty((n_steps + 1, 2, 6))  # row k: (q, qd) at t_k
    log_tau = np.empty((n_steps + 1, 6))
    signals = SignalLog(law, n_steps + 1, cfg.control_every) if logs_signals(law) else None

    data.qpos[:] = cfg.q0_rad
    with mujoco_warnings_routed():
        mujoco.mj_forward(setup.plant, data)
        kernel = law_kernel(law, model, setup.ref, setup.qdd_ref, time_s, signals,
                            rows=(setup.ref_rows, setup.qdd_rows))
        control = ControlStep(kernel, hw, cfg.ctrl_dt_s,
                              last_applied=applied_buffer(model, law))
        extra_logs: dict[str, Any] = {}
        meas = log_cmd = None
        if not control.ideal:
            meas = np.empty((n_steps + 1, 2, 6))
            log_cmd = np.empty((n_steps + 1, 6))
        run_loop(setup.plant, data, control, state, log_tau, log_cmd, meas,
                 setup.disturbance if setup.has_disturbance else None, n_steps,
                 cfg.control_every, time_s, progress, events=setup.plant_events)
        if meas is not None:
            extra_logs = {"tau_cmd": log_cmd, "q_meas": np.ascontiguousarray(meas[:, 0]),
                          "qd_meas": np.ascontiguousarray(meas[:, 1])}
    if signals is not None:
        extra_logs["signals"] = signals.expanded()
    log_q = np.ascontiguousarray(state[:, 0])
    log_qd = np.ascontiguousarray(state[:, 1])
    if progress is not None:
        progress(n_steps, n_steps)
    return SimResult(
        time_s=time_s, q=log_q, qd=log_qd, q_d=setup.q_d, qd_d=setup.qd_d,
        qdd_d=setup.qdd_d, tau=log_tau, disturbance=setup.disturbance, controller=name,
        scenario=setup.scenario.describe(), params=law.params(),
        duration_s=cfg.duration_s, hold_s=cfg.hold_s, dt_s=cfg.dt_s,
        control_every=cfg.control_every, hardware=hw.to_dict(),
        extra=_extra(cfg, law, setup),
        **extra_logs,
    )


def _extra(cfg: RunConfig, law: TorqueLaw, setup: Setup) -> dict[str, Any]:
    """Settings reported beside the standard keys: derived law figures, a moved pose, the
    reference, the tool, and when a payload was held (``payload_held``: its mass [kg], place
    [m] in the link-6 frame, and the times [s] of the first step with it and the first
    without it again)."""
    out: dict[str, Any] = {}
    info = law.info()
    if info:
        out["law_info"] = info
    if _moved_pose(cfg):
        out["q0_rad"], out["qf_rad"] = list(cfg.q0), list(cfg.qf)
    if cfg.reference is not None:
        out["reference"] = cfg.reference.to_dict()
    if any(cfg.tool_m):
        out["tool_m"] = list(cfg.tool_m)
    if setup.grasp_steps is not None:
        payload = setup.scenario.payload
        k0, k1 = setup.grasp_steps
        out["payload_held"] = {"mass_kg": payload.mass_kg, "pos_m": payload.pos_m.tolist(),
                               "from_s": float(setup.time_s[k0]),
                               "to_s": float(setup.time_s[k1])}
    return out


def _moved_pose(cfg: RunConfig) -> bool:
    """True if q0 or qf differ from the paper's (then they are recorded with the result)."""
    return (tuple(cfg.q0) != tuple(float(x) for x in params.Q_ZERO_RAD)
            or tuple(cfg.qf) != tuple(float(x) for x in params.Q_GOAL_RAD))


def run_loop(plant: mujoco.MjModel, data: mujoco.MjData, control: ControlStep,
             state: NDArray[np.float64], log_tau: NDArray[np.float64],
             log_cmd: NDArray[np.float64] | None, meas: NDArray[np.float64] | None,
             dist: NDArray[np.float64] | None, n_steps: int, control_every: int,
             time_s: NDArray[np.float64],
             progress: Callable[[int, int], None] | None, *,
             events: tuple[tuple[int, mujoco.MjModel], ...] = ()) -> None:
    """The serial step loop: fill ``state``, ``log_tau`` (and on hardware ``meas``,
    ``log_cmd``) in place.

    Every ``control_every`` physics steps the control step runs (:class:`~pumactl.sim.step.
    ControlStep`: measure → law → torque path, into ``data.ctrl``); the applied torque is
    held in between. The per-step Python overhead is stripped: ``(qpos, qvel)`` is copied as
    one strided block (:func:`~pumactl.model.state_of`), every array is bound to a local
    once, copies go through ``a[...] = b`` (the cheapest NumPy copy), the log rows come from
    iterating the log arrays, and the divergence check runs once per block of
    :data:`CHECK_EVERY` steps instead of a modulo test per step.

    Args:
        plant, data: the plant model and its data (state at t_0 already set).
        control: the control step (its ``run(k, state, applied)``).
        state: (n+1, 2, 6) output: row ``k`` is ``(q, qd)`` at ``t_k`` [rad, rad/s].
        log_tau: (n+1, 6) output: torque applied over ``[t_k, t_k+1)`` [N·m].
        log_cmd: (n+1, 6) output on hardware: the command before the torque path [N·m].
        meas: (n+1, 2, 6) output on hardware: the measured ``(q, qd)``.
        dist: (n+1, 6) disturbance torques [N·m], or ``None`` for none.
        n_steps: number of physics steps ``N``.
        control_every: control period in physics steps.
        time_s: (n+1,) sample times [s] (for error messages).
        progress: ``progress(done, total)`` every 500 steps, or ``None``.
        events: ``((k, model), ...)``, increasing ``k``: from physics step ``k`` on, step
            ``model`` (same ``MjData`` layout) instead of ``plant`` — the payload held
            between grasp and release (:attr:`~pumactl.sim.setup.Setup.plant_events`). A
            block with a switch is stepped in two pieces; without events nothing changes.

    Raises:
        SimulationDiverged: see :func:`check_block`.
    """
    run = control.run
    logs_hw = meas is not None
    m, cmd = control.meas, control.cmd
    p_state, ctrl, applied = state_of(data), data.ctrl, data.qfrc_applied
    step = mujoco.mj_step
    has_dist = dist is not None
    every_step = control_every == 1
    switches = [(int(k), model) for k, model in events]
    for lo in range(0, n_steps, CHECK_EVERY):
        hi = min(lo + CHECK_EVERY, n_steps)
        pieces = ((lo, hi, plant),) if not switches else _pieces(lo, hi, plant, switches)
        for a, b, model in pieces:
            plant = model  # the model the data is stepped with from step a on
            for k, s_row, tau_row in zip(range(a, b), state[a:b], log_tau[a:b],
                                         strict=True):
                s_row[...] = p_state
                if every_step or k % control_every == 0:
                    run(k, s_row, ctrl)
                tau_row[...] = ctrl
                if logs_hw:
                    meas[k] = m
                    log_cmd[k] = cmd
                if has_dist:
                    applied[...] = dist[k]
                step(plant, data)
        if hi - lo == CHECK_EVERY:
            check_block(data, state, lo, hi, time_s)
            if progress is not None and hi % 500 == 0:
                progress(hi, n_steps)
    # the last sample (t_N): logged, its torque computed if due, never applied
    k = n_steps
    state[k] = p_state
    if k % control_every == 0:
        run(k, state[k], ctrl)
    log_tau[k] = ctrl
    if logs_hw:
        meas[k] = m
        log_cmd[k] = cmd
    check_block(data, state, max(0, n_steps - CHECK_EVERY), n_steps + 1, time_s)


def _pieces(lo: int, hi: int, plant: mujoco.MjModel,
            switches: list[tuple[int, mujoco.MjModel]]
            ) -> list[tuple[int, int, mujoco.MjModel]]:
    """Steps ``lo..hi-1`` as ``(a, b, model)`` pieces: ``plant`` (the model stepped at
    ``lo``) until the next switch ``(k, model)`` in the block, then that model; the
    switches reached are popped from the front of ``switches``."""
    out = []
    a = lo
    while switches and switches[0][0] < hi:
        k, model = switches.pop(0)
        k = max(k, lo)
        if k > a:
            out.append((a, k, plant))
        a, plant = k, model
    out.append((a, hi, plant))
    return out
