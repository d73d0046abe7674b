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

import contextlib
import csv
import io
import json
import math
import os
import re
import threading
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl import params
from pumactl.config import DEFAULT_DT_S, DEFAULT_DURATION_S, DEFAULT_HOLD_S, RunConfig
from pumactl.controllers.base import Kernel, OuterLoopLaw
from pumactl.controllers.ctc import ComputedTorque
from pumactl.controllers.registry import get_controller
from pumactl.hardware import HardwareProfile, Sensor, TorquePath
from pumactl.model import pooled_data, remember
from pumactl.scenarios import Scenario, get_scenario
from pumactl.trajectory import jtraj

__all__ = [
    "DEFAULT_DT_S", "DEFAULT_DURATION_S", "DEFAULT_HOLD_S", "RunConfig", "SimResult",
    "SimulationDiverged", "reference", "simulate",
]
CHECK_EVERY = 100
CSV_CHUNK_ROWS = 10_000
"""Rows formatted at a time by :meth:`SimResult.save_csv`."""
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
        controller: controller registry name (``pd``, ``pid``, ``flc``, ``fpid`` or a user
            law's ``package.module:ClassName``).
        scenario: the scenario's description (see :meth:`Scenario.describe`).
        params: every gain and scaling the controller used, by its registry names.
        duration_s, hold_s, dt_s, control_every: the run's timing.
        hardware: the hardware profile as plain data (``HardwareProfile.to_dict``).
        tau_cmd: (n, 6) torque the controller commanded [N·m] before delay and saturation,
            or ``None`` on ideal hardware (where it equals ``tau``).
        q_meas, qd_meas: (n, 6) what the controller measured [rad, rad/s] (quantised, noisy
            ``q``; estimated ``qd``), or ``None`` on ideal hardware (where they are ``q``,
            ``qd``).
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
    hardware: dict[str, Any] = field(default_factory=lambda: HardwareProfile().to_dict())
    tau_cmd: NDArray[np.float64] | None = None
    q_meas: NDArray[np.float64] | None = None
    qd_meas: NDArray[np.float64] | None = None

    ARRAYS = ("time_s", "q", "qd", "q_d", "qd_d", "qdd_d", "tau", "disturbance")
    OPTIONAL_ARRAYS = ("tau_cmd", "q_meas", "qd_meas")

    @property
    def commanded_torque(self) -> NDArray[np.float64]:
        """Torque the controller commanded [N·m] (``tau`` on ideal hardware), (n, 6)."""
        return self.tau if self.tau_cmd is None else self.tau_cmd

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
            "hardware": self.hardware, **self.extra,
        }

    def report(self) -> dict[str, Any]:
        """Settings and metrics as ``pumactl simulate --json`` prints them.

        Keys (documented in the README; none may be renamed): ``controller``, ``scenario``,
        ``duration_s``, ``hold_s``, ``dt_s``, ``control_every``, ``params``, ``hardware``,
        ``joints``, ``metrics`` and ``overall`` (and ``q0_rad``/``qf_rad`` when they are not
        the paper's).
        """
        m = self.metrics()
        return {
            "controller": self.controller, "scenario": self.scenario_name,
            "duration_s": self.duration_s, "hold_s": self.hold_s, "dt_s": self.dt_s,
            "control_every": self.control_every, "params": self.params,
            "hardware": self.hardware, **self.extra,
            "joints": m["joints"], "metrics": m["metrics"], "overall": m["overall"],
        }

    def decimate(self, k: int) -> SimResult:
        """A copy with every ``k``-th sample (``t_0, t_k, ...``; the last sample kept), for
        smaller logs. Metrics of the copy are those of the thinned samples.

        Raises:
            ValueError: ``k`` not an integer ≥ 1.
        """
        import dataclasses

        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"k must be an integer >= 1, got {k!r}")
        if k == 1:
            return self
        n = len(self.time_s)
        idx = np.unique(np.r_[np.arange(0, n, int(k)), n - 1])
        arrays = {name: getattr(self, name)[idx] for name in self.ARRAYS}
        arrays.update({name: getattr(self, name)[idx] for name in self.OPTIONAL_ARRAYS
                       if getattr(self, name) is not None})
        return dataclasses.replace(self, **arrays,
                                   extra={**self.extra, "decimated_every": int(k)})

    def to_dataframe(self) -> Any:
        """The log as a ``pandas.DataFrame`` (the columns of :meth:`save_csv`, indexed by
        ``time_s``). Needs pandas: ``pip install 'pumactl[pandas]'``."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("SimResult.to_dataframe needs pandas: pip install "
                              "'pumactl[pandas]' (or pip install pandas)") from None
        return pd.DataFrame(dict(self._columns())).set_index("time_s")

    def _columns(self) -> list[tuple[str, NDArray[np.float64]]]:
        names = params.JOINT_NAMES
        columns: list[tuple[str, NDArray[np.float64]]] = [("time_s", self.time_s)]
        for label, arr in (("q_rad", self.q), ("qd_rad_s", self.qd), ("q_d_rad", self.q_d),
                           ("qd_d_rad_s", self.qd_d), ("e_rad", self.e),
                           ("tau_nm", self.tau), ("tau_dist_nm", self.disturbance)):
            columns += [(f"{label}_{j}", arr[:, i]) for i, j in enumerate(names)]
        return columns

    def metrics(self) -> dict[str, Any]:
        """Per-joint and overall metrics (see :mod:`pumactl.metrics`)."""
        from pumactl.metrics import compute_metrics

        return compute_metrics(self)

    def save_npz(self, path: str | Path) -> Path:
        """Write every array and the settings (as JSON) to a ``.npz`` file."""
        from pumactl.io import atomic_write_bytes

        buf = io.BytesIO()
        arrays = {k: getattr(self, k) for k in self.ARRAYS}
        arrays.update({k: getattr(self, k) for k in self.OPTIONAL_ARRAYS
                       if getattr(self, k) is not None})
        np.savez_compressed(buf, **arrays, meta=np.array(json.dumps(self.meta())))
        return atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load_npz(cls, path: str | Path) -> SimResult:
        """Read a result written by :meth:`save_npz`."""
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {k: z[k] for k in cls.ARRAYS}
            arrays.update({k: z[k] for k in cls.OPTIONAL_ARRAYS if k in z.files})
        extra = {k: v for k, v in meta.items() if k not in {
            "controller", "scenario", "params", "duration_s", "hold_s", "dt_s",
            "control_every", "joints", "hardware"}}
        hw = meta.get("hardware") or HardwareProfile().to_dict()
        return cls(**arrays, controller=meta["controller"], scenario=meta["scenario"],
                   params=meta["params"], duration_s=meta["duration_s"],
                   hold_s=meta["hold_s"], dt_s=meta["dt_s"],
                   control_every=meta["control_every"], extra=extra, hardware=hw)

    def save_csv(self, path: str | Path) -> Path:
        """Write the log as CSV: one row per sample; radians, rad/s, N·m in the headers."""
        from pumactl.io import atomic_path

        columns = self._columns()
        with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
            writer = csv.writer(fh, lineterminator="\n")
            writer.writerow([c for c, _ in columns])
            # In chunks of rows: a cell as a Python string costs ~60 bytes, so formatting
            # the whole log at once needed ~6x its size in memory.
            for lo in range(0, len(self.time_s), CSV_CHUNK_ROWS):
                data = np.column_stack([a[lo:lo + CSV_CHUNK_ROWS] for _, a in columns])
                writer.writerows([[repr(x) for x in row] for row in data.tolist()])
            fh.flush()
            os.fsync(fh.fileno())
        return Path(path)


def reference(q0: NDArray[np.float64], qf: NDArray[np.float64], duration_s: float,
              time_s: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    """``jtraj(q0, qf)`` over ``[0, duration_s]`` sampled at ``time_s``, then ``qf`` held."""
    n = len(time_s)
    q_d = np.empty((n, 6))
    qd_d = np.zeros((n, 6))
    qdd_d = np.zeros((n, 6))
    moving = time_s <= duration_s + 1e-12
    k = int(np.count_nonzero(moving))
    if moving[:k].all():  # increasing times (every caller's): slices, not masks
        moving = slice(0, k)
        still = slice(k, n)
    else:
        still = ~moving
    t_move = np.minimum(time_s[moving], duration_s)
    t_move[-1] = duration_s  # jtraj scales time by max(t): make it exactly the duration
    qm, qdm, qddm = jtraj(q0, qf, t_move)
    q_d[moving], qd_d[moving], qdd_d[moving] = qm, qdm, qddm
    q_d[still] = qf
    return q_d, qd_d, qdd_d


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

    plant = _shared_plant(scen, cfg)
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
    q_d, qd_d, qdd_d, ref = _reference_of(cfg, time_s)
    dist = np.ascontiguousarray(_disturbance_torques(scen, time_s), dtype=np.float64)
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


def _reference_of(cfg: RunConfig, time_s: NDArray[np.float64]) -> tuple[NDArray, ...]:
    """``reference(...)`` of ``cfg`` as fresh arrays, plus the loop's stacked ``(q_d, qd_d)``
    (read-only). The reference depends only on q0, qf and the timing, which whole sweeps
    and tuning studies share, so the last few are kept (~1 ms of a 6 s run's set-up
    becomes three copies)."""
    key = (cfg.q0_rad.tobytes(), cfg.qf_rad.tobytes(), cfg.duration_s, cfg.hold_s, cfg.dt_s)
    hit = _REFERENCES.get(key)
    if hit is None:
        q_d, qd_d, qdd_d = reference(cfg.q0_rad, cfg.qf_rad, cfg.duration_s, time_s)
        ref = np.stack([q_d, qd_d], axis=1)
        hit = (q_d, qd_d, qdd_d, ref)
        for arr in hit:
            arr.flags.writeable = False
        remember(_REFERENCES, key, hit, 8)
    q_d, qd_d, qdd_d, ref = hit
    return q_d.copy(), qd_d.copy(), qdd_d.copy(), ref


_REFERENCES: dict[tuple, tuple[NDArray, ...]] = {}


def plant_model(scen: Scenario, cfg: RunConfig, *, visual: bool = True,
                payload_body: bool = False) -> mujoco.MjModel:
    """The plant ``MjModel`` a run steps: the scenario's plant (no scene), ``opt.timestep``
    set to ``cfg.dt_s``, MuJoCo's auto-reset off (a diverging run is reported, not silently
    reset) and, on hardware with torque limits, ``ctrlrange`` set to them (the plant
    saturates; the controller does not know). ``visual=False`` drops the (massless,
    collision-free) geoms: the same dynamics bit for bit, cheaper steps; ``payload_body``
    adds a massless payload body when there is no payload (see
    :func:`~pumactl.model.load_model`)."""
    plant = scen.plant_model(scene=False, visual=visual, payload_body=payload_body)
    plant.opt.timestep = cfg.dt_s
    plant.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
    hw = cfg.hardware
    if hw.torque_limit_nm is not None:
        plant.actuator_ctrlrange[:] = np.stack([-hw.torque_limit_nm, hw.torque_limit_nm], 1)
        plant.actuator_ctrllimited[:] = 1
    return plant


def _shared_plant(scen: Scenario, cfg: RunConfig) -> mujoco.MjModel:
    """:func:`plant_model` for :func:`simulate`, cached and shared **read-only** (a run only
    steps its plant; the ~0.3 ms copy per run is saved). Keyed by everything
    :func:`plant_model` reads."""
    if type(scen).plant_model is not Scenario.plant_model:  # a subclass builds its own
        return plant_model(scen, cfg)
    limit = cfg.hardware.torque_limit_nm
    key = (scen.plant_friction, scen.payload, cfg.dt_s,
           None if limit is None else tuple(limit.tolist()))
    plant = _PLANTS.get(key)
    if plant is None:
        plant = remember(_PLANTS, key, plant_model(scen, cfg), 64)
    return plant


_PLANTS: dict[tuple, mujoco.MjModel] = {}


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


def _disturbance_torques(scen: Scenario, time_s: NDArray[np.float64]) -> NDArray[np.float64]:
    """The scenario's disturbance on the time grid, checked to be finite and (n, 6)."""
    try:
        tau = np.asarray(scen.disturbance.torques(time_s), dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"scenario {scen.name!r}: its disturbance failed: {exc}") from None
    if tau.shape != (len(time_s), 6):
        raise ValueError(f"scenario {scen.name!r}: disturbance.torques must return shape "
                         f"({len(time_s)}, 6), got {tau.shape}")
    if not np.all(np.isfinite(tau)):
        raise ValueError(f"scenario {scen.name!r}: disturbance torques must be finite")
    return tau


BYTES_PER_STEP = 8 * 6 * 16
"""Bytes per step that :func:`check_run_memory` budgets for one run: the logs, the
reference, their copies in the result and the metrics' temporaries. Measured with
``tracemalloc``: a peak of 553 B/step for ``simulate("pd", duration_s=30)`` plus
``metrics()`` (and ``save_csv`` adds a constant ~40 MB chunk); 768 leaves a margin."""


MEMORY_CHECK_FROM_BYTES = 32 * 2**20
"""Runs needing less than this (32 MiB: ~43 000 steps) are not checked against the free
memory (reading ``/proc/meminfo`` costs ~0.2 ms a run)."""


def available_memory_bytes() -> int | None:
    """``MemAvailable`` of ``/proc/meminfo`` [bytes], or ``None`` where there is none."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def check_run_memory(n_steps: int, runs: int = 1, what: str = "the run") -> None:
    """Refuse (``ValueError``, before any work) a run whose logs would not fit in memory.

    Args:
        n_steps: physics steps of one run (``(duration_s + hold_s) / dt_s``).
        runs: runs held in memory at once (e.g. pool workers).
        what: how to name it in the message.
    """
    need = (n_steps + 1) * BYTES_PER_STEP * runs
    if need < MEMORY_CHECK_FROM_BYTES:  # too small to matter: skip reading /proc/meminfo
        return
    have = available_memory_bytes()
    if have is not None and need > 0.8 * have:
        raise ValueError(
            f"{what} needs about {need / 1e9:.3g} GB of memory for its logs "
            f"({n_steps:.4g} steps{f' x {runs} at once' if runs > 1 else ''}) but "
            f"{have / 1e9:.3g} GB is available: shorten it (--duration/--hold, duration_s/"
            "hold_s) or take larger steps (--dt, dt_s)")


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
        SimulationDiverged: see :func:`_check`.
    """
    err = np.zeros((2, 6))
    u = np.zeros(6)
    nominal, nd = ctc.nominal, ctc.data
    n_state, n_qacc, n_qfrc = _state_of(nd), nd.qacc, nd.qfrc_inverse
    p_state, ctrl, applied = _state_of(data), data.ctrl, data.qfrc_applied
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
            _check(data, state, lo, hi, time_s)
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
    _check(data, state, max(0, n_steps - CHECK_EVERY), n_steps + 1, time_s)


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
    n_state, n_qacc, n_qfrc = _state_of(nd), nd.qacc, nd.qfrc_inverse
    p_state, ctrl, applied = _state_of(data), data.ctrl, data.qfrc_applied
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
            _check(data, state, lo, hi, time_s)
            if progress is not None and hi % 500 == 0:
                progress(hi, n_steps)
    k = n_steps
    state[k] = p_state
    if k % control_every == 0:
        control(k)
    meas[k] = m
    log_cmd[k] = cmd
    log_tau[k] = ctrl
    _check(data, state, max(0, n_steps - CHECK_EVERY), n_steps + 1, time_s)


_WARNINGS = threading.local()
"""``messages``: MuJoCo's warnings in this thread since :func:`mujoco_warnings_routed` began."""


def _collect_warning(message: str) -> None:
    msgs = getattr(_WARNINGS, "messages", None)
    if msgs is None:  # a warning from a thread outside any run: keep it, in Python
        import warnings

        warnings.warn(f"MuJoCo: {message}", RuntimeWarning, stacklevel=2)
    elif len(msgs) < 100:
        msgs.append(str(message))


@contextlib.contextmanager
def mujoco_warnings_routed() -> Iterator[list[str]]:
    """Route MuJoCo's warnings into Python for the duration of a run (this thread).

    MuJoCo's default handler prints ``WARNING: ...`` to stdout and appends to
    ``MUJOCO_LOG.TXT`` in the current directory; inside this block its messages are
    collected instead (yielded; also what :func:`_check` names in its error), so a
    diverging run writes nothing outside its output folder and fails with one message.
    The previous handler is restored afterwards. MuJoCo's handler is process-global:
    runs in other threads meanwhile report into their own (thread-local) lists.
    """
    previous = mujoco.get_mju_user_warning()
    outer = getattr(_WARNINGS, "messages", None)
    _WARNINGS.messages = []
    mujoco.set_mju_user_warning(_collect_warning)
    try:
        yield _WARNINGS.messages
    finally:
        _WARNINGS.messages = outer
        if outer is None:
            mujoco.set_mju_user_warning(previous)


_MJ_WHERE = re.compile(r"\b(ACTUATOR|DOF)\s+(\d+)")


def _name_joints(message: str) -> str:
    """MuJoCo's message with ``ACTUATOR i``/``DOF i`` named (actuator i drives joint i)."""
    def repl(m: re.Match) -> str:
        i = int(m.group(2))
        if 0 <= i < len(params.JOINT_NAMES):
            return f"{m.group(1).lower()} {i} (joint {params.JOINT_NAMES[i]})"
        return m.group(0)

    return _MJ_WHERE.sub(repl, " ".join(message.split()))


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
        first = _first_warning()
        raise SimulationDiverged(
            f"simulation diverged at t = {time_s[k]:.4f} s: joint {joint} became non-finite"
            f"{first}; last finite state at t = {time_s[k_ok]:.4f} s: "
            f"q = {np.round(log_q[k_ok], 4).tolist()} rad, "
            f"qd = {np.round(log_qd[k_ok], 4).tolist()} rad/s"
        )
    names = [mujoco.mjtWarning(int(i)).name for i in warned]
    k = hi - 1
    first = _first_warning()
    if first:
        where = first
    else:
        worst = int(np.argmax(np.abs(log_qd[k])))
        where = f"; largest velocity on joint {params.JOINT_NAMES[worst]}"
    raise SimulationDiverged(
        f"MuJoCo warned ({', '.join(names)}) between t = {time_s[lo]:.4f} and "
        f"{time_s[k]:.4f} s{where}; "
        f"state at t = {time_s[k]:.4f} s: q = {np.round(log_q[k], 4).tolist()} rad, "
        f"qd = {np.round(log_qd[k], 4).tolist()} rad/s"
    )


def _first_warning() -> str:
    """``"; first MuJoCo warning: ..."`` (joints named) if one was routed, else ``""``."""
    msgs = getattr(_WARNINGS, "messages", None)
    if not msgs:
        return ""
    return f"; first MuJoCo warning: {_name_joints(msgs[0]).rstrip('.')}"
