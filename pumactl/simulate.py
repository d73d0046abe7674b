"""The MuJoCo step loop: a scenario's plant under a computed-torque controller.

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

import csv
import io
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl import params
from pumactl._validate import finite_float, vector
from pumactl.controllers import make_law
from pumactl.controllers.base import OuterLoopLaw
from pumactl.controllers.ctc import ComputedTorque
from pumactl.controllers.fuzzy import FuzzyLaw
from pumactl.controllers.linear import PDLaw, PIDLaw
from pumactl.scenarios import Scenario, get_scenario
from pumactl.trajectory import jtraj

DEFAULT_DURATION_S = 5.0
DEFAULT_HOLD_S = 1.0
DEFAULT_DT_S = 0.001
CHECK_EVERY = 100
"""Steps between divergence checks (non-finite state or MuJoCo warnings)."""


class SimulationDiverged(RuntimeError):
    """The plant's state became non-finite or MuJoCo raised a warning during the run."""


@dataclass
class SimResult:
    """Logs and settings of one run. Arrays have one row per physics step (plus t = 0).

    Attributes:
        time_s: (n,) time [s].
        q, qd: (n, 6) plant joint positions [rad] and velocities [rad/s].
        q_d, qd_d, qdd_d: (n, 6) reference position [rad], velocity [rad/s],
            acceleration [rad/s²].
        tau: (n, 6) commanded joint torque [N·m] applied over [t_k, t_k+1).
        disturbance: (n, 6) disturbance torque on the plant [N·m].
        controller: controller name (``pd``, ``pid``, ``flc``).
        scenario: the scenario's description (see :meth:`Scenario.describe`).
        params: every gain and scaling the controller used.
        duration_s, hold_s, dt_s, control_every: the run's timing.
    """

    time_s: NDArray[np.float64]
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    q_d: NDArray[np.float64]
    qd_d: NDArray[np.float64]
    qdd_d: NDArray[np.float64]
    tau: NDArray[np.float64]
    disturbance: NDArray[np.float64]
    controller: str
    scenario: dict[str, Any]
    params: dict[str, Any]
    duration_s: float
    hold_s: float
    dt_s: float
    control_every: int = 1
    extra: dict[str, Any] = field(default_factory=dict)

    ARRAYS = ("time_s", "q", "qd", "q_d", "qd_d", "qdd_d", "tau", "disturbance")

    @property
    def e(self) -> NDArray[np.float64]:
        """Position error ``q_d − q`` [rad], (n, 6)."""
        return self.q_d - self.q

    @property
    def de(self) -> NDArray[np.float64]:
        """Velocity error ``qd_d − qd`` [rad/s], (n, 6)."""
        return self.qd_d - self.qd

    @property
    def scenario_name(self) -> str:
        return str(self.scenario.get("name", "?"))

    def meta(self) -> dict[str, Any]:
        """Settings as plain data (JSON-ready)."""
        return {
            "controller": self.controller, "scenario": self.scenario, "params": self.params,
            "duration_s": self.duration_s, "hold_s": self.hold_s, "dt_s": self.dt_s,
            "control_every": self.control_every, "joints": list(params.JOINT_NAMES),
            **self.extra,
        }

    def report(self) -> dict[str, Any]:
        """Settings and metrics as ``pumactl simulate --json`` prints them.

        Keys (documented in the README; none may be renamed): ``controller``, ``scenario``,
        ``duration_s``, ``hold_s``, ``dt_s``, ``control_every``, ``params``, ``joints``,
        ``metrics`` and ``overall``.
        """
        m = self.metrics()
        return {
            "controller": self.controller, "scenario": self.scenario_name,
            "duration_s": self.duration_s, "hold_s": self.hold_s, "dt_s": self.dt_s,
            "control_every": self.control_every, "params": self.params,
            "joints": m["joints"], "metrics": m["metrics"], "overall": m["overall"],
        }

    def metrics(self) -> dict[str, Any]:
        """Per-joint and overall metrics (see :mod:`pumactl.metrics`)."""
        from pumactl.metrics import compute_metrics

        return compute_metrics(self)

    def save_npz(self, path: str | Path) -> Path:
        """Write every array and the settings (as JSON) to a ``.npz`` file."""
        from pumactl.io import atomic_write_bytes

        buf = io.BytesIO()
        np.savez_compressed(buf, **{k: getattr(self, k) for k in self.ARRAYS},
                            meta=np.array(json.dumps(self.meta())))
        return atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load_npz(cls, path: str | Path) -> SimResult:
        """Read a result written by :meth:`save_npz`."""
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {k: z[k] for k in cls.ARRAYS}
        extra = {k: v for k, v in meta.items() if k not in {
            "controller", "scenario", "params", "duration_s", "hold_s", "dt_s",
            "control_every", "joints"}}
        return cls(**arrays, controller=meta["controller"], scenario=meta["scenario"],
                   params=meta["params"], duration_s=meta["duration_s"],
                   hold_s=meta["hold_s"], dt_s=meta["dt_s"],
                   control_every=meta["control_every"], extra=extra)

    def save_csv(self, path: str | Path) -> Path:
        """Write the log as CSV: one row per sample; radians, rad/s, N·m in the headers."""
        from pumactl.io import atomic_write_bytes

        names = params.JOINT_NAMES
        columns: list[tuple[str, NDArray[np.float64]]] = [("time_s", self.time_s)]
        for label, arr in (("q_rad", self.q), ("qd_rad_s", self.qd), ("q_d_rad", self.q_d),
                           ("qd_d_rad_s", self.qd_d), ("e_rad", self.e),
                           ("tau_nm", self.tau), ("tau_dist_nm", self.disturbance)):
            columns += [(f"{label}_{j}", arr[:, i]) for i, j in enumerate(names)]
        text = io.StringIO()
        writer = csv.writer(text, lineterminator="\n")
        writer.writerow([c for c, _ in columns])
        data = np.column_stack([a for _, a in columns])
        writer.writerows([[repr(float(x)) for x in row] for row in data])
        return atomic_write_bytes(path, text.getvalue().encode())


def reference(q0: NDArray[np.float64], qf: NDArray[np.float64], duration_s: float,
              time_s: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    """``jtraj(q0, qf)`` over ``[0, duration_s]`` sampled at ``time_s``, then ``qf`` held."""
    n = len(time_s)
    q_d = np.empty((n, 6))
    qd_d = np.zeros((n, 6))
    qdd_d = np.zeros((n, 6))
    moving = time_s <= duration_s + 1e-12
    t_move = np.minimum(time_s[moving], duration_s)
    t_move[-1] = duration_s  # jtraj scales time by max(t): make it exactly the duration
    qm, qdm, qddm = jtraj(q0, qf, t_move)
    q_d[moving], qd_d[moving], qdd_d[moving] = qm, qdm, qddm
    q_d[~moving] = qf
    return q_d, qd_d, qdd_d


def _steps(name: str, total_s: float, dt_s: float) -> int:
    n = total_s / dt_s
    n_int = int(round(n))
    if abs(n - n_int) > 1e-6 * max(1.0, n):
        raise ValueError(f"{name} = {total_s} s is not a whole number of steps of dt {dt_s} s")
    return n_int


def simulate(
    controller: str | OuterLoopLaw = "pd",
    scenario: str | Scenario = "nominal",
    *,
    duration_s: float = DEFAULT_DURATION_S,
    hold_s: float = DEFAULT_HOLD_S,
    dt_s: float = DEFAULT_DT_S,
    control_every: int = 1,
    q0: ArrayLike = params.Q_ZERO_RAD,
    qf: ArrayLike = params.Q_GOAL_RAD,
    gains: dict[str, Any] | None = None,
    nominal: mujoco.MjModel | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> SimResult:
    """Run one closed-loop simulation.

    Args:
        controller: ``"pd"``, ``"pid"``, ``"flc"`` or an :class:`OuterLoopLaw` instance.
        scenario: a registered scenario name (see :data:`pumactl.scenarios.SCENARIOS`) or a
            :class:`Scenario`.
        duration_s: length of the move [s], > 0.
        hold_s: time ``qf`` is held after the move [s], ≥ 0.
        dt_s: physics time step [s], > 0 (the plant's ``opt.timestep`` is set to it).
        control_every: control period in physics steps (zero-order hold), ≥ 1.
        q0, qf: start and goal [rad]; defaults: zero pose and the paper's goal.
        gains: keyword overrides for the named controller's gains (e.g. ``{"kp": 50}``).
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
    duration_s = finite_float("duration_s", duration_s, positive=True)
    hold_s = finite_float("hold_s", hold_s, nonnegative=True)
    dt_s = finite_float("dt_s", dt_s, positive=True)
    if isinstance(control_every, bool) or not isinstance(control_every, (int, np.integer)) \
            or control_every < 1:
        raise ValueError(f"control_every must be an integer >= 1, got {control_every!r}")
    control_every = int(control_every)
    q0 = vector("q0", q0)
    qf = vector("qf", qf)
    _steps("duration_s", duration_s, dt_s)
    n_steps = _steps("duration_s + hold_s", duration_s + hold_s, dt_s)
    if isinstance(controller, OuterLoopLaw):
        if gains:
            raise ValueError("gains can only be given with a controller name, not a law")
        law = controller
    else:
        law = make_law(controller, **(gains or {}))
    scen = get_scenario(scenario)

    plant = scen.plant_model(scene=False)
    plant.opt.timestep = dt_s
    plant.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
    if nominal is None:
        nominal = scen.nominal_model()
    ctc = ComputedTorque(nominal, law)
    ctc.reset()

    time_s = np.arange(n_steps + 1) * dt_s
    q_d, qd_d, qdd_d = reference(q0, qf, duration_s, time_s)
    dist = np.ascontiguousarray(scen.disturbance.torques(time_s), dtype=np.float64)
    has_dist = bool(np.any(dist))
    state = np.empty((n_steps + 1, 2, 6))  # row k: (q, qd) at t_k
    log_tau = np.empty((n_steps + 1, 6))

    data = mujoco.MjData(plant)
    data.qpos[:] = q0
    mujoco.mj_forward(plant, data)
    _run_loop(plant, data, ctc, state, log_tau, np.stack([q_d, qd_d], axis=1), qdd_d,
              dist if has_dist else None, n_steps, control_every, control_every * dt_s,
              time_s, progress)
    log_q = np.ascontiguousarray(state[:, 0])
    log_qd = np.ascontiguousarray(state[:, 1])
    if progress is not None:
        progress(n_steps, n_steps)
    return SimResult(
        time_s=time_s, q=log_q, qd=log_qd, q_d=q_d, qd_d=qd_d, qdd_d=qdd_d, tau=log_tau,
        disturbance=dist, controller=law.name, scenario=scen.describe(), params=ctc.params(),
        duration_s=duration_s, hold_s=hold_s, dt_s=dt_s, control_every=control_every,
    )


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


def _state_of(data: mujoco.MjData) -> Any:
    try:
        return _state_view(data)
    except ValueError:  # pragma: no cover - MuJoCo's arena layout changed
        return _TwoArrays(data)


def _run_loop(plant: mujoco.MjModel, data: mujoco.MjData, ctc: ComputedTorque,
              state: NDArray[np.float64], log_tau: NDArray[np.float64],
              ref: NDArray[np.float64], qdd_d: NDArray[np.float64],
              dist: NDArray[np.float64] | None, n_steps: int, control_every: int,
              ctrl_dt: float, time_s: NDArray[np.float64],
              progress: Callable[[int, int], None] | None) -> None:
    """The step loop: fill ``state`` (n+1, 2, 6) and ``log_tau`` (n+1, 6) in place.

    Computes exactly what ``ctc.torque`` computes, operation for operation and in the same
    order (so the results are bit-identical), with the per-step Python overhead stripped:
    ``ComputedTorque.torque`` and the PD, PID and fuzzy laws' ``compute`` are inlined on a
    stacked ``(e, ė)`` buffer (one subtraction for both halves; one multiplication by
    ``(Kp, Kv)``, or one division by ``(S_e, S_de)``), ``(qpos, qvel)`` of the plant and of
    the nominal data are copied as one strided block (:func:`_state_view`), every array is
    bound to a local once, ufuncs take ``out`` positionally, copies go through
    ``a[...] = b`` (the cheapest NumPy copy), the log rows come from iterating the log
    arrays, and the divergence check runs once per block of :data:`CHECK_EVERY` steps
    instead of a modulo test per step. Any other law (a subclass, or an instance whose
    ``compute`` was replaced) is called through ``law.compute`` as
    :meth:`ComputedTorque.torque` does. A PID law's integral is its own ``law.integral``,
    updated in place as ``PIDLaw.compute`` does.

    Args:
        plant, data: the plant model and its data (state at t_0 already set).
        ctc: the computed-torque controller (nominal model, data and law).
        state: (n+1, 2, 6) output: row ``k`` is ``(q, qd)`` at ``t_k`` [rad, rad/s].
        log_tau: (n+1, 6) output: torque applied over ``[t_k, t_k+1)`` [N·m].
        ref: (n+1, 2, 6) reference ``(q_d, qd_d)`` [rad, rad/s].
        qdd_d: (n+1, 6) reference acceleration [rad/s²].
        dist: (n+1, 6) disturbance torques [N·m], or ``None`` for none.
        n_steps: number of physics steps ``N``.
        control_every: control period in physics steps.
        ctrl_dt: control period [s].
        time_s: (n+1,) sample times [s] (for error messages).
        progress: ``progress(done, total)`` every 500 steps, or ``None``.

    Raises:
        SimulationDiverged: see :func:`_check`.
    """
    law = ctc.law
    own = "compute" not in vars(law)  # no per-instance override of compute
    is_pd = own and type(law) is PDLaw
    is_pid = own and type(law) is PIDLaw
    is_flc = own and type(law) is FuzzyLaw
    gains = np.empty((2, 6))  # (Kp, Kv): gains·(e, ė) = (Kp·e, Kv·ė)
    integral = ki = limit = neg_limit = None
    if is_pd or is_pid:
        gains[0] = law.kp
        gains[1] = law.kv
    if is_pid:
        integral, ki, limit = law.integral, law.ki, law.integral_limit
        neg_limit = None if limit is None else -limit
    has_limit = limit is not None
    scales = np.empty((2, 6))  # (S_e, S_de): (e, ė)/scales = (e/S_e, ė/S_de)
    u_scale = evaluate = None
    if is_flc:
        scales[0] = law.e_scale
        scales[1] = law.de_scale
        u_scale, evaluate = law.u_scale, law.engine.evaluate
    compute = law.compute
    err = np.zeros((2, 6))
    e, de = err[0], err[1]
    g = np.empty((2, 6))
    g_e, g_de = g[0], g[1]
    x = np.empty((2, 6))
    x_e, x_de = x[0], x[1]
    u = np.zeros(6)
    tmp = np.empty(6)
    nominal, nd = ctc.nominal, ctc.data
    n_state, n_qacc, n_qfrc = _state_of(nd), nd.qacc, nd.qfrc_inverse
    p_state, ctrl, applied = _state_of(data), data.ctrl, data.qfrc_applied
    step, inverse = mujoco.mj_step, mujoco.mj_inverse
    add, sub, mul, div, clip = np.add, np.subtract, np.multiply, np.divide, np.clip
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
                if is_pd:  # PDLaw.compute
                    mul(gains, err, g)
                    add(g_e, g_de, u)
                elif is_flc:  # FuzzyLaw.compute
                    div(err, scales, x)
                    evaluate(x_e, x_de, u)
                    mul(u, u_scale, u)
                elif is_pid:  # PIDLaw.compute
                    mul(e, ctrl_dt, tmp)
                    add(integral, tmp, integral)
                    if has_limit:
                        clip(integral, neg_limit, limit, out=integral)
                    mul(gains, err, g)
                    add(g_e, g_de, u)
                    mul(ki, integral, tmp)
                    add(u, tmp, u)
                else:
                    compute(e, de, ctrl_dt, u)
                add(qdd_row, u, n_qacc)
                n_state[...] = s_row
                inverse(nominal, nd)
                ctrl[...] = n_qfrc
            tau_row[...] = ctrl
            if has_dist:
                applied[...] = dist[k]
            step(plant, data)
        if hi - lo == CHECK_EVERY:
            _check(data, state, lo, hi, time_s)
            if progress is not None and hi % 500 == 0:
                progress(hi, n_steps)
    # the last sample (t_N): logged, its torque computed if due, never applied
    k = n_steps
    state[k] = p_state
    if k % control_every == 0:
        ctrl[...] = ctc.torque(data.qpos, data.qvel, ref[k, 0], ref[k, 1], qdd_d[k], ctrl_dt)
    log_tau[k] = ctrl
    _check(data, state, max(0, n_steps - CHECK_EVERY), n_steps + 1, time_s)


def _check(data: mujoco.MjData, state: NDArray, lo: int, hi: int, time_s: NDArray) -> None:
    """Raise :class:`SimulationDiverged` if rows lo..hi are not finite or MuJoCo warned.

    Args:
        data: the plant's data (its ``qacc`` and warning counters are checked).
        state: (n+1, 2, 6) log of ``(q, qd)``; rows ``lo..hi-1`` are checked.
        lo, hi: the row range.
        time_s: sample times [s] (for the message).
    """
    # Cheap test first: a finite sum means every term is finite (an overflow to inf only
    # sends a healthy block to the exact test below).
    if math.isfinite(float(state[lo:hi].sum()) + float(data.qacc.sum())) \
            and not np.count_nonzero(data.warning.number):
        return
    log_q, log_qd = state[:, 0], state[:, 1]
    block = np.concatenate([log_q[lo:hi], log_qd[lo:hi]], axis=1)
    state_ok = np.isfinite(block).all() and math.isfinite(float(np.sum(data.qacc)))
    warned = np.flatnonzero(data.warning.number)
    if state_ok and warned.size == 0:
        return
    if not state_ok:
        bad_rows = np.flatnonzero(~np.isfinite(block).all(axis=1))
        k = lo + int(bad_rows[0]) if bad_rows.size else hi - 1
        cols = np.flatnonzero(~np.isfinite(block[k - lo])) if bad_rows.size else \
            np.flatnonzero(~np.isfinite(data.qacc))
        joint = params.JOINT_NAMES[int(cols[0]) % 6] if cols.size else "?"
        k_ok = max(k - 1, 0)
        raise SimulationDiverged(
            f"simulation diverged at t = {time_s[k]:.4f} s: joint {joint} became non-finite; "
            f"last finite state at t = {time_s[k_ok]:.4f} s: "
            f"q = {np.round(log_q[k_ok], 4).tolist()} rad, "
            f"qd = {np.round(log_qd[k_ok], 4).tolist()} rad/s"
        )
    names = [mujoco.mjtWarning(int(i)).name for i in warned]
    k = hi - 1
    worst = int(np.argmax(np.abs(log_qd[k])))
    raise SimulationDiverged(
        f"MuJoCo warned ({', '.join(names)}) between t = {time_s[lo]:.4f} and "
        f"{time_s[k]:.4f} s; largest velocity on joint {params.JOINT_NAMES[worst]}; "
        f"state at t = {time_s[k]:.4f} s: q = {np.round(log_q[k], 4).tolist()} rad, "
        f"qd = {np.round(log_qd[k], 4).tolist()} rad/s"
    )
