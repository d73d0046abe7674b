"""The serial closed loop: one scenario's plant under a computed-torque controller, one
MuJoCo ``MjData`` stepped in Python (:func:`simulate`).

Timing conventions:

* physics at ``dt_s`` (default 1 ms, the model's timestep), ``implicitfast``;
* the reference is ``jtraj(q0, qf)`` over ``duration_s`` (a quintic with zero boundary
  velocity and acceleration), then ``qf`` held for ``hold_s``;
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
from pumactl.controllers.base import Kernel, OuterLoopLaw
from pumactl.controllers.ctc import ComputedTorque
from pumactl.controllers.registry import get_controller
from pumactl.hardware import HardwareProfile, Sensor, TorquePath
from pumactl.model import pooled_data
from pumactl.scenarios import Scenario, get_scenario
from pumactl.sim.guards import (
    CHECK_EVERY,
    check_block,
    check_run_memory,
    mujoco_warnings_routed,
)
from pumactl.sim.result import SimResult
from pumactl.sim.setup import disturbance_torques, reference_of, shared_plant


def simulate(
    controller: str | OuterLoopLaw = "pd",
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
    gains: Mapping[str, Any] | None = None,
    nominal: mujoco.MjModel | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> SimResult:
    """Run one closed-loop simulation.

    Args:
        controller: a registry name (``"pd"``, ``"pid"``, ``"flc"``, ``"fpid"``), a user
            law's import path ``"package.module:ClassName"`` or an :class:`OuterLoopLaw`
            instance.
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
    """
    cfg = config if config is not None else _DEFAULT_CONFIG
    if not isinstance(cfg, RunConfig):
        raise ValueError(f"config must be a RunConfig, got {type(cfg).__name__}")
    overrides = {k: v for k, v in (("duration_s", duration_s), ("hold_s", hold_s),
                                   ("dt_s", dt_s), ("control_every", control_every),
                                   ("q0", q0), ("qf", qf), ("hardware", hardware))
                 if v is not None}
    if overrides:
        cfg = cfg.replace(**overrides)
    if gains is not None and not isinstance(gains, Mapping):
        raise ValueError(f"gains must be a mapping of parameter names to values, got "
                         f"{type(gains).__name__}")
    if isinstance(controller, OuterLoopLaw):
        if gains:
            raise ValueError("gains can only be given with a controller name, not a law")
        law, name = controller, (controller.name or type(controller).__name__)
    else:
        entry = get_controller(controller)
        law, name = entry.make(**(gains or {})), entry.name
    scen = get_scenario(scenario)
    check_run_memory(cfg.n_steps)

    plant = shared_plant(scen, cfg)
    if nominal is None:
        nominal = scen.nominal_model(shared=type(scen).nominal_model is
                                     Scenario.nominal_model)
    ComputedTorque.check(nominal, law)
    with pooled_data(plant) as data, pooled_data(nominal) as nominal_data:
        return _simulate(plant, data, ComputedTorque(nominal, law, data=nominal_data), law,
                         name, scen, cfg, progress)


_DEFAULT_CONFIG = RunConfig()
"""The paper's run (``RunConfig`` is frozen: one instance serves every call)."""


def _simulate(plant: mujoco.MjModel, data: mujoco.MjData, ctc: ComputedTorque,
              law: OuterLoopLaw, name: str, scen: Scenario, cfg: RunConfig,
              progress: Callable[[int, int], None] | None) -> SimResult:
    """:func:`simulate` once the models, their data and the controller are there."""
    hw = cfg.hardware
    n_steps, dt = cfg.n_steps, cfg.dt_s
    ctc.reset()

    time_s = cfg.time_s
    q_d, qd_d, qdd_d, ref = reference_of(cfg, time_s)
    dist = np.ascontiguousarray(disturbance_torques(scen, time_s), dtype=np.float64)
    has_dist = bool(np.any(dist))
    state = np.empty((n_steps + 1, 2, 6))  # row k: (q, qd) at t_k
    log_tau = np.empty((n_steps + 1, 6))

    data.qpos[:] = cfg.q0_rad
    with mujoco_warnings_routed():
        mujoco.mj_forward(plant, data)
        kernel = law.kernel(cfg.ctrl_dt_s)
        extra_logs: dict[str, NDArray[np.float64]] = {}
        if hw.is_ideal:
            _run_loop(plant, data, ctc, kernel, state, log_tau, ref, qdd_d,
                      dist if has_dist else None, n_steps, cfg.control_every, time_s, progress)
        else:
            meas = np.empty((n_steps + 1, 2, 6))
            log_cmd = np.empty((n_steps + 1, 6))
            _run_loop_hardware(plant, data, ctc, kernel, state, log_tau, log_cmd, meas, ref,
                               qdd_d, dist if has_dist else None, n_steps, cfg, time_s, progress)
            extra_logs = {"tau_cmd": log_cmd, "q_meas": np.ascontiguousarray(meas[:, 0]),
                          "qd_meas": np.ascontiguousarray(meas[:, 1])}
    log_q = np.ascontiguousarray(state[:, 0])
    log_qd = np.ascontiguousarray(state[:, 1])
    if progress is not None:
        progress(n_steps, n_steps)
    return SimResult(
        time_s=time_s, q=log_q, qd=log_qd, q_d=q_d, qd_d=qd_d, qdd_d=qdd_d, tau=log_tau,
        disturbance=dist, controller=name, scenario=scen.describe(), params=ctc.params(),
        duration_s=cfg.duration_s, hold_s=cfg.hold_s, dt_s=dt,
        control_every=cfg.control_every, hardware=hw.to_dict(),
        extra=_extra(cfg, law),
        **extra_logs,
    )


def _extra(cfg: RunConfig, law: OuterLoopLaw) -> dict[str, Any]:
    """Settings reported beside the standard keys: derived law figures, a moved pose."""
    out: dict[str, Any] = {}
    info = law.info()
    if info:
        out["law_info"] = info
    if _moved_pose(cfg):
        out["q0_rad"], out["qf_rad"] = list(cfg.q0), list(cfg.qf)
    return out


def _moved_pose(cfg: RunConfig) -> bool:
    """True if q0 or qf differ from the paper's (then they are recorded with the result)."""
    return (tuple(cfg.q0) != tuple(float(x) for x in params.Q_ZERO_RAD)
            or tuple(cfg.qf) != tuple(float(x) for x in params.Q_GOAL_RAD))



def _state_view(data: mujoco.MjData) -> NDArray[np.float64]:
    """A writable (2, nv) view of ``data`` whose rows are ``qpos`` and ``qvel`` themselves.

    MuJoCo allocates ``qvel`` right after ``qpos`` in its arena (64-byte aligned), so one
    strided view covers both and a state copy is one NumPy call instead of two. The view is
    checked to alias exactly ``data.qpos`` and ``data.qvel``; if the layout ever differs, a
    ``ValueError`` says so (the caller falls back to two copies).
    """
    qpos, qvel = data.qpos, data.qvel
    delta = qvel.ctypes.data - qpos.ctypes.data
    itemsize = qpos.itemsize
    if qpos.shape != qvel.shape or delta < qpos.nbytes or delta % itemsize \
            or qpos.strides != (itemsize,) or qvel.strides != (itemsize,):
        raise ValueError("qpos and qvel do not form one strided block")
    view = np.lib.stride_tricks.as_strided(qpos, shape=(2, qpos.size),
                                           strides=(delta, itemsize))
    if view[0].ctypes.data != qpos.ctypes.data or view[1].ctypes.data != qvel.ctypes.data:
        raise ValueError("qpos and qvel do not form one strided block")
    return view


class _TwoArrays:
    """Fallback for :func:`_state_view`: ``x[...] = y`` copies into/out of qpos and qvel."""

    def __init__(self, data: mujoco.MjData) -> None:
        self.qpos, self.qvel = data.qpos, data.qvel

    def __getitem__(self, row: int) -> NDArray[np.float64]:
        return (self.qpos, self.qvel)[row]

    def __setitem__(self, key: Any, value: Any) -> None:
        self.qpos[...] = value[0]
        self.qvel[...] = value[1]

    def __array__(self, dtype: Any = None, copy: Any = None) -> NDArray[np.float64]:
        return np.stack([self.qpos, self.qvel]).astype(dtype or np.float64)


def state_of(data: mujoco.MjData) -> Any:
    try:
        return _state_view(data)
    except ValueError:  # pragma: no cover - MuJoCo's arena layout changed
        return _TwoArrays(data)


def _run_loop(plant: mujoco.MjModel, data: mujoco.MjData, ctc: ComputedTorque,
              kernel: Kernel, state: NDArray[np.float64], log_tau: NDArray[np.float64],
              ref: NDArray[np.float64], qdd_d: NDArray[np.float64],
              dist: NDArray[np.float64] | None, n_steps: int, control_every: int,
              time_s: NDArray[np.float64],
              progress: Callable[[int, int], None] | None) -> None:
    """The step loop on ideal hardware: fill ``state`` and ``log_tau`` in place.

    Computes exactly what ``ctc.torque`` computes, operation for operation and in the same
    order (so the results are bit-identical), with the per-step Python overhead stripped:
    the law is called through its prebound ``kernel(err, u)`` on a stacked ``(e, ė)``
    buffer (one subtraction for both halves), ``(qpos, qvel)`` of the plant and of the
    nominal data are copied as one strided block (:func:`_state_view`), every array is
    bound to a local once, ufuncs take ``out`` positionally, copies go through
    ``a[...] = b`` (the cheapest NumPy copy), the log rows come from iterating the log
    arrays, and the divergence check runs once per block of :data:`CHECK_EVERY` steps
    instead of a modulo test per step.

    Args:
        plant, data: the plant model and its data (state at t_0 already set).
        ctc: the computed-torque controller (nominal model, data and law).
        kernel: the law's ``kernel(err, u)`` for the control period.
        state: (n+1, 2, 6) output: row ``k`` is ``(q, qd)`` at ``t_k`` [rad, rad/s].
        log_tau: (n+1, 6) output: torque applied over ``[t_k, t_k+1)`` [N·m].
        ref: (n+1, 2, 6) reference ``(q_d, qd_d)`` [rad, rad/s].
        qdd_d: (n+1, 6) reference acceleration [rad/s²].
        dist: (n+1, 6) disturbance torques [N·m], or ``None`` for none.
        n_steps: number of physics steps ``N``.
        control_every: control period in physics steps.
        time_s: (n+1,) sample times [s] (for error messages).
        progress: ``progress(done, total)`` every 500 steps, or ``None``.

    Raises:
        SimulationDiverged: see :func:`check_block`.
    """
    err = np.zeros((2, 6))
    u = np.zeros(6)
    nominal, nd = ctc.nominal, ctc.data
    n_state, n_qacc, n_qfrc = state_of(nd), nd.qacc, nd.qfrc_inverse
    p_state, ctrl, applied = state_of(data), data.ctrl, data.qfrc_applied
    step, inverse = mujoco.mj_step, mujoco.mj_inverse
    add, sub = np.add, np.subtract
    has_dist = dist is not None
    every_step = control_every == 1
    for lo in range(0, n_steps, CHECK_EVERY):
        hi = min(lo + CHECK_EVERY, n_steps)
        rows = zip(range(lo, hi), state[lo:hi], log_tau[lo:hi], ref[lo:hi], qdd_d[lo:hi],
                   strict=True)
        for k, s_row, tau_row, ref_row, qdd_row in rows:
            s_row[...] = p_state
            if every_step or k % control_every == 0:
                sub(ref_row, s_row, err)
                kernel(err, u)
                add(qdd_row, u, n_qacc)
                n_state[...] = s_row
                inverse(nominal, nd)
                ctrl[...] = n_qfrc
            tau_row[...] = ctrl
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
        sub(ref[k], state[k], err)
        kernel(err, u)
        add(qdd_d[k], u, n_qacc)
        n_state[...] = state[k]
        inverse(nominal, nd)
        ctrl[...] = n_qfrc
    log_tau[k] = ctrl
    check_block(data, state, max(0, n_steps - CHECK_EVERY), n_steps + 1, time_s)


def _run_loop_hardware(plant: mujoco.MjModel, data: mujoco.MjData, ctc: ComputedTorque,
                       kernel: Kernel, state: NDArray[np.float64],
                       log_tau: NDArray[np.float64], log_cmd: NDArray[np.float64],
                       meas: NDArray[np.float64], ref: NDArray[np.float64],
                       qdd_d: NDArray[np.float64], dist: NDArray[np.float64] | None,
                       n_steps: int, cfg: RunConfig, time_s: NDArray[np.float64],
                       progress: Callable[[int, int], None] | None) -> None:
    """The step loop through a hardware profile (see :mod:`pumactl.hardware`).

    Each control period: the sensor turns the true ``(q, qd)`` into the measurement (logged
    in ``meas``), the law and the nominal model form the command from it (logged in
    ``log_cmd``), and the torque path delays and saturates it into the torque applied to the
    plant (logged in ``log_tau``; the plant's ``ctrlrange`` holds the same limits). Between
    control periods the applied torque is held. ``state`` logs the *true* plant state.
    """
    sensor = Sensor(cfg.hardware, cfg.ctrl_dt_s)
    path = TorquePath(cfg.hardware)
    control_every = cfg.control_every
    err = np.zeros((2, 6))
    u = np.zeros(6)
    m = np.zeros((2, 6))
    cmd = np.zeros(6)
    nominal, nd = ctc.nominal, ctc.data
    n_state, n_qacc, n_qfrc = state_of(nd), nd.qacc, nd.qfrc_inverse
    p_state, ctrl, applied = state_of(data), data.ctrl, data.qfrc_applied
    step, inverse = mujoco.mj_step, mujoco.mj_inverse
    add, sub = np.add, np.subtract

    def control(k: int) -> None:
        sensor.measure(state[k, 0], state[k, 1], m)
        sub(ref[k], m, err)
        kernel(err, u)
        add(qdd_d[k], u, n_qacc)
        n_state[...] = m
        inverse(nominal, nd)
        cmd[...] = n_qfrc
        path.apply(cmd, ctrl)

    for lo in range(0, n_steps, CHECK_EVERY):
        hi = min(lo + CHECK_EVERY, n_steps)
        for k in range(lo, hi):
            state[k] = p_state
            if k % control_every == 0:
                control(k)
            meas[k] = m
            log_cmd[k] = cmd
            log_tau[k] = ctrl
            if dist is not None:
                applied[...] = dist[k]
            step(plant, data)
        if hi - lo == CHECK_EVERY:
            check_block(data, state, lo, hi, time_s)
            if progress is not None and hi % 500 == 0:
                progress(hi, n_steps)
    k = n_steps
    state[k] = p_state
    if k % control_every == 0:
        control(k)
    meas[k] = m
    log_cmd[k] = cmd
    log_tau[k] = ctrl
    check_block(data, state, max(0, n_steps - CHECK_EVERY), n_steps + 1, time_s)
