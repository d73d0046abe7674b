"""The lockstep loop: N closed-loop runs of one physics step stepped together on ``mujoco.batch``.

:func:`simulate_batch` takes :class:`BatchRun` (plant and nominal models, a law, a
disturbance, optionally its own :class:`~pumactl.config.RunConfig`) and the batch's
:class:`~pumactl.config.RunConfig`, and returns a :class:`BatchOutcome` per run (status,
message, metrics, optionally the full logs).

:func:`simulate_batch` runs many closed loops side by side, one physics step of all of them
per Python iteration. They share the physics step ``dt_s``, the control period and the
hardware profile (up to its noise seed: each run draws its own sensor noise); each follows
its **own move** — its reference ``(q_d, qd_d, qdd_d)`` from its own start, goal, path,
duration and hold (:attr:`BatchRun.config`) — for its own number of steps. A run that has
reached its last sample is stepped no more (as a diverged one), and its metrics are over its
own samples, so a run gives the numbers it gives alone bit for bit, whatever its neighbours'
moves (tested: :mod:`tests.test_lockstep_mixed`): the outer loop's error ``q_d − q`` and
``qdd_d`` are gathered per run from the distinct references (elementwise, no shared
reduction); a joint-space torque law's batched form gets its runs' reference rows (its
arithmetic on them is elementwise too), a task-space one (``osc``, ``cpd``) or a plugin's one
call per reference; the block sums of the metrics are taken over each run's own rows. The
cost: the law of a run that is through is still evaluated (on its last state) until the
longest run of the batch ends.

* the **plants** are :class:`mujoco.batch.Batch` simulations, each on its own model
  (``set_models``: payload, friction), one batch per model layout (a payload adds a body);
  their state is stepped on MuJoCo's thread pool, bit-identical to one ``MjData`` per run;
* the **nominal** models (the controllers', e.g. with a mass error) are a second batch that
  only ever sees the plants' ``qpos``/``qvel`` (or their measured versions): after
  ``forward(stage=mjSTAGE_VEL)`` it holds ``M(q)`` (sparse lower triangle: ``M_rownnz``,
  ``M_rowadr``, ``M_colind``, made dense as ``mj_fullM`` does) and ``qfrc_bias(q, qd)``, and
  the computed torque is ``tau = M·(qdd_d + u) + qfrc_bias`` per run — algebraically what
  ``mj_inverse`` returns for a nominal model without damping or friction loss, so a batched
  run equals the serial :func:`~pumactl.sim.serial.simulate` up to round-off (tested: ≤ 1e-9
  rad on every sample). A run whose nominal model has exactly its plant's dynamics (``M``
  and ``qfrc_bias`` equal bit for bit at probe states, no damping or friction loss: no
  payload, no mass error) on ideal hardware needs no nominal simulation: its plant batch is
  persistent and stepped with ``stage=mjSTAGE_VEL``, which leaves ``M`` and ``qfrc_bias``
  of the new state in the plant's data at no extra cost (the next step continues from
  them), and the controller takes them from there — the same numbers bit for bit
  (``plant_dynamics=False`` turns it off; tested), ~40 % less MuJoCo time per step;
* the **laws** run vectorised over all runs: the built-in laws stack per-run parameters
  (``batch_key``/``stacked_kernel``; the FLC is one fast fuzzy engine over all ``6·N``
  inputs, with ``exact_lanes`` so that a run's torque never depends on its neighbours); a
  user law with ``batched_kernel(dt, n)`` runs on it for runs with equal parameters; any
  other law runs per run through its ``kernel`` (slower; its outcome says so); a torque law
  that is not computed torque (:class:`~pumactl.controllers.torque.TorqueLaw`) runs on its
  batched form (every built-in one: :mod:`pumactl.controllers.batched_laws`; a plugin's
  :meth:`~pumactl.controllers.torque.TorqueLaw.batched`), one call per control step for all
  its runs on a :class:`~pumactl.controllers.nominal_batch.NominalBatch` over the same
  nominal ``M`` and ``qfrc_bias`` (the serial numbers to ≤ 1e-10 rad, tested); one without
  (or on a nominal model with friction) runs per run through the serial loop's step kernel
  (:func:`~pumactl.sim.step.law_kernel`) on a nominal model of its own — the serial
  numbers, its outcome saying "per-run";
* the **hardware** profile (shared by the batch) goes through the same
  :class:`~pumactl.hardware.Sensor` and :class:`~pumactl.hardware.TorquePath` as the serial
  loop, on ``(N, 6)`` arrays (the profile's noise seed for every run, as serially);
* the **metrics** stream: error sums, maxima and the trapezoidal IAE are accumulated per
  block of :data:`~pumactl.sim.guards.CHECK_EVERY` steps, so no ``(steps, N, 6)`` state log is
  kept; only the applied torque log is (the torque chatter is a zero-phase filter over the
  whole signal), ``8·(steps+1)·6`` bytes per run over the longest run's steps (288 kB for
  6 s at 1 kHz; :func:`batch_bytes`). The keys and
  definitions are those of :mod:`pumactl.metrics` (agreement ≤ 1e-9 relative, tested).
  Full logs (a :class:`~pumactl.sim.result.SimResult`) only for the runs asked for (``keep``).

A run that diverges (non-finite state or a MuJoCo warning, checked every
:data:`~pumactl.sim.guards.CHECK_EVERY` steps as serially) is marked ``"diverged"`` with the
time, joint and state in its message and stops being stepped; the others go on unchanged.
"""

from __future__ import annotations

import copy
import json
import threading
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from mujoco import batch as mjbatch
from numpy.typing import NDArray

from pumactl.config import RunConfig
from pumactl.controllers.base import LawOutputError, OuterLoopLaw
from pumactl.controllers.batched_laws import builtin_form, per_run_reference
from pumactl.controllers.ctc import ComputedTorque, checked_kernel
from pumactl.controllers.nominal_batch import BATCH_FIELDS, NominalBatch, batchable_nominal
from pumactl.controllers.torque import (
    NominalModel,
    Reference,
    TorqueLaw,
    batched_form,
    logs_signals,
    take_output,
)
from pumactl.metrics import (
    METRIC_KEYS,
    STEADY_WINDOW_S,
    saturation_fraction,
    summarise,
    torque_chatter,
)
from pumactl.model import data_layout, has_friction, pooled_data
from pumactl.provenance import usable_cores
from pumactl.sim.guards import (
    BYTES_PER_STEP,
    CHECK_EVERY,
    available_memory_bytes,
    diverged_message,
    mujoco_warnings_collected,
)
from pumactl.sim.result import SimResult
from pumactl.sim.setup import reference_of
from pumactl.sim.step import ControlStep, SignalLog, law_kernel

__all__ = ["LAW_BATCHED", "LAW_PER_RUN", "BatchOutcome", "BatchRun", "simulate_batch"]

LAW_BATCHED = "batched"
"""``BatchOutcome.law_kernel`` of a run whose law ran in a batched kernel."""
LAW_PER_RUN = "per-run"
"""``BatchOutcome.law_kernel`` of a run whose law ran through its own kernel (slower)."""

_STAGE_NONE = int(mujoco.mjtStage.mjSTAGE_NONE)
_STAGE_VEL = int(mujoco.mjtStage.mjSTAGE_VEL)
_STAGE_ACC = int(mujoco.mjtStage.mjSTAGE_ACC)


@dataclass
class BatchRun:
    """One closed-loop run of a lockstep batch.

    Attributes:
        plant: the plant ``MjModel``, as :func:`pumactl.sim.setup.plant_model` makes it
            (timestep = the config's ``dt_s``; torque limits in ``ctrlrange``).
        nominal: the controller's model (for computed torque: no damping, no friction
            loss).
        law: the outer-loop law (run in computed torque) or a torque law (``reset`` is
            called; a law run per run is copied first; a
            :class:`~pumactl.controllers.ctc.ComputedTorque` runs as its outer-loop law).
        disturbance: (steps+1, 6) disturbance torque on the plant [N·m], or ``None``.
        controller: the name reported in a kept :class:`~pumactl.sim.result.SimResult`.
        scenario: the scenario description reported there.
        noise_seed: this run's sensor-noise seed (``None``: the config's profile's), so runs
            that differ only in their noise seed share one batch.
        plant_events: ``((k, model), ...)``, increasing ``k``: from physics step ``k`` on,
            the run steps ``model`` instead of ``plant`` (one ``MjData`` layout with it):
            a payload held between grasp and release, as
            :attr:`~pumactl.sim.setup.Setup.plant_events` gives it. The batch switches the
            run's model (``set_models``) between two steps, as the serial loop does.
        config: this run's own timing and move (``duration_s``, ``hold_s``, ``q0``/``qf``
            or ``reference``), or ``None`` for the batch's config. Its ``dt_s``,
            ``control_every`` and hardware profile (up to its noise seed, which the run
            then uses unless ``noise_seed`` is given) must be the batch's: runs of
            different moves, durations and holds share one batch, each following its own
            reference for its own number of steps (see :func:`simulate_batch`).
    """

    plant: mujoco.MjModel
    nominal: mujoco.MjModel
    law: OuterLoopLaw | TorqueLaw
    disturbance: NDArray[np.float64] | None = None
    controller: str = ""
    scenario: dict[str, Any] = field(default_factory=dict)
    noise_seed: int | None = None
    plant_events: tuple[tuple[int, mujoco.MjModel], ...] = ()
    config: RunConfig | None = None


@dataclass
class BatchOutcome:
    """What a batched run produced.

    Attributes:
        status: ``"ok"`` or ``"diverged"``.
        message: the divergence (time, joint, state), or ``""``.
        metrics: ``{"joints", "metrics", "overall"}`` as
            :func:`pumactl.metrics.compute_metrics` returns them (``None`` if diverged).
        law_kernel: how the law ran: :data:`LAW_BATCHED` or :data:`LAW_PER_RUN`.
        result: the full logs, for the runs given in ``keep`` (``None`` otherwise).
    """

    status: str
    message: str
    metrics: dict[str, Any] | None
    law_kernel: str
    result: SimResult | None = None


# --------------------------------------------------------------------------------------------
# helpers


def _index(ix: NDArray[np.intp]) -> slice | NDArray[np.intp]:
    """A slice when ``ix`` is a contiguous ascending range (cheaper copies), else ``ix``."""
    if ix.size and np.array_equal(ix, np.arange(ix[0], ix[0] + ix.size)):
        return slice(int(ix[0]), int(ix[0]) + ix.size)
    return ix


class _Sims:
    """One ``mujoco.batch.Batch`` over the runs ``ix`` of the lockstep arrays."""

    def __init__(self, models: list[mujoco.MjModel], ix: NDArray[np.intp],
                 nthread: int, own_dynamics: bool = False) -> None:
        # own_dynamics: these plants also give their runs' controller M and qfrc_bias (see
        # _Lockstep): a persistent batch stepped with stage=VEL has them at the new state
        # for free, and continues its next step from there.
        self.own_dynamics = own_dynamics
        # the stage computed at the end of each step (and by the first forward): position
        # and velocity for these, nothing extra (a plain mj_step) for the others
        self.stage = _STAGE_VEL if own_dynamics else _STAGE_NONE
        self.batch = mjbatch.Batch(models[0], len(models), nthread, persistent=own_dynamics)
        if any(m is not models[0] for m in models):
            self.batch.set_models(models)
        else:
            self.batch.set_models(models[0])
        self.ix = _index(ix)
        self.global_ix = ix
        b = self.batch
        qpos, qvel = b.bind("qpos"), b.bind("qvel")
        st = b.state
        qo = (qpos.ctypes.data - st.ctypes.data) // st.itemsize
        vo = (qvel.ctypes.data - st.ctypes.data) // st.itemsize
        if vo == qo + qpos.shape[1]:  # one strided (2, n, nv) view over qpos and qvel
            self.state = st[:, qo:qo + 2 * qpos.shape[1]].reshape(len(models), 2, -1
                                                                    ).transpose(1, 0, 2)
        else:  # pragma: no cover - the state layout of mujoco.batch changed
            self.state = None
        self.qpos, self.qvel = qpos, qvel
        self.ids: NDArray[np.int32] | None = None  # None: every simulation is active

    def read_state(self, out: NDArray[np.float64]) -> None:
        """Copy ``(qpos, qvel)`` into ``out[:, ix]`` ((2, N, 6))."""
        if self.state is not None:
            out[:, self.ix] = self.state
        else:  # pragma: no cover
            out[0, self.ix] = self.qpos
            out[1, self.ix] = self.qvel

    def write_state(self, src: NDArray[np.float64]) -> None:
        """Copy ``src[:, ix]`` ((2, N, 6)) into ``(qpos, qvel)``."""
        if self.state is not None:
            self.state[...] = src[:, self.ix]
        else:  # pragma: no cover
            self.qpos[...] = src[0, self.ix]
            self.qvel[...] = src[1, self.ix]

    @property
    def idle(self) -> bool:
        """Every simulation is inactive (diverged or through): nothing to step."""
        return self.ids is not None and self.ids.size == 0

    def deactivate(self, local: list[int]) -> None:
        n = self.batch.nsim
        active = np.ones(n, bool) if self.ids is None else np.isin(np.arange(n), self.ids)
        active[local] = False
        self.ids = np.flatnonzero(active).astype(np.int32)


def _prefix_layout(plant: mujoco.MjModel, nominal: mujoco.MjModel) -> bool:
    """Whether ``nominal``'s bodies, joints and sites are ``plant``'s first ones, the same
    tree (parents, joint bodies, site bodies), so that the nominal's field rows can be read
    from the plant's data."""
    nb, nj, ns = nominal.nbody, nominal.njnt, nominal.nsite
    return (plant.nbody >= nb and plant.njnt == nj and plant.nsite >= ns
            and np.array_equal(plant.body_parentid[:nb], nominal.body_parentid)
            and np.array_equal(plant.jnt_bodyid, nominal.jnt_bodyid)
            and np.array_equal(plant.site_bodyid[:ns], nominal.site_bodyid))


def _dense_index(model: mujoco.MjModel) -> NDArray[np.intp]:
    """Index of each of the 36 dense ``M`` entries in the sparse ``M`` of ``model``."""
    dense = np.empty(36, dtype=np.intp)
    for i in range(6):
        adr, nnz = int(model.M_rowadr[i]), int(model.M_rownnz[i])
        for a in range(adr, adr + nnz):
            j = int(model.M_colind[a])
            dense[6 * i + j] = a
            dense[6 * j + i] = a
    return dense


def _gather(s: _Sims, mm: NDArray, bb: NDArray, dense_index: NDArray[np.intp],
            m_dense: NDArray, bias: NDArray) -> None:
    """Dense ``M`` and ``qfrc_bias`` of the simulations ``s`` into their batch rows."""
    if isinstance(s.ix, slice):
        mm.take(dense_index, 1, m_dense[s.ix])
    else:
        m_dense[s.ix] = mm.take(dense_index, 1)
    bias[s.ix] = bb


_PROBE_STATES = 3


def _same_dynamics(plant: mujoco.MjModel, nominal: mujoco.MjModel,
                   cache: dict[tuple[int, int], bool]) -> bool:
    """Whether ``nominal`` gives the controller exactly the plant's ``M`` and ``qfrc_bias``:
    neither model has damping or friction loss (no constraint whose solver start would
    differ), ``M`` has the same sparse structure, and ``M`` and ``qfrc_bias`` are equal bit
    for bit at the zero pose and at :data:`_PROBE_STATES` seeded random states (a
    parameter that differs shows at a generic state). Cached per model pair."""
    key = (id(plant), id(nominal))
    hit = cache.get(key)
    if hit is not None:
        return hit

    same = (plant.nv == nominal.nv == 6 and plant.nM == nominal.nM
            and not has_friction(plant) and not has_friction(nominal)
            and not np.any(plant.dof_damping) and not np.any(nominal.dof_damping)
            and np.array_equal(plant.M_rowadr, nominal.M_rowadr)
            and np.array_equal(plant.M_colind, nominal.M_colind))
    if same:
        rng = np.random.default_rng(0)
        states = [(np.zeros(6), np.zeros(6))] + [
            (rng.uniform(-np.pi, np.pi, 6), rng.uniform(-3.0, 3.0, 6))
            for _ in range(_PROBE_STATES)]
        with pooled_data(plant) as dp, pooled_data(nominal) as dn:
            for q, qd in states:
                for model, data in ((plant, dp), (nominal, dn)):
                    data.qpos[:] = q
                    data.qvel[:] = qd
                    mujoco.mj_forward(model, data)
                if not (np.array_equal(dp.M.view(np.int64), dn.M.view(np.int64))
                        and np.array_equal(dp.qfrc_bias.view(np.int64),
                                           dn.qfrc_bias.view(np.int64))):
                    same = False
                    break
    cache[key] = same
    return same


def outer_law(law: OuterLoopLaw | TorqueLaw) -> OuterLoopLaw | TorqueLaw:
    """The outer-loop law of plain computed torque (which the engine batches), else
    ``law``."""
    if type(law) is ComputedTorque:
        return law.law
    return law


def kernel_key(law: OuterLoopLaw | TorqueLaw) -> Hashable | None:
    """How runs share a batched law kernel: the built-in ``batch_key``, a user law's
    ``batched_kernel`` for equal parameters, a torque law's batched form
    (:meth:`~pumactl.controllers.torque.TorqueLaw.batched`, runs of one class and equal
    ``batch_key()``), or ``None`` (per-run kernel: a torque law without a batched form).
    A torque law with a batched form still runs per run on a nominal model that
    :func:`~pumactl.controllers.nominal_batch.batchable_nominal` rejects (friction)."""
    law = outer_law(law)
    if isinstance(law, TorqueLaw):
        builtin = builtin_form(law)
        if builtin is not None:
            return ("torque", type(law), builtin[0])
        if not batched_form(law):
            return None
        k = law.batch_key()
        return None if k is None else ("torque", type(law), k)
    key = getattr(law, "batch_key", None)
    if callable(key) and callable(getattr(type(law), "stacked_kernel", None)):
        k = key()
        if k is not None:
            return ("stacked", k)
    if callable(getattr(law, "batched_kernel", None)):
        try:
            return ("batched", type(law), json.dumps(law.params(), sort_keys=True,
                                                     default=str))
        except (TypeError, ValueError):
            return None
    return None


def _per_run_kernels(laws: list[OuterLoopLaw], dt: float) -> Callable:
    """A batched-kernel-shaped loop over the laws' own kernels (one per run)."""
    kernels = [checked_kernel(lw, dt) for lw in laws]
    e_buf = np.empty((2, 6))

    def per_run(err: NDArray[np.float64], u: NDArray[np.float64]) -> None:
        for i, kern in enumerate(kernels):
            e_buf[...] = err[:, i]
            kern(e_buf, u[i])

    return per_run


def _checked_batched(law: Any, kernel: Callable) -> Callable:
    """A user law's batched kernel, a ``u`` it returns instead of writing used (see
    :func:`~pumactl.controllers.torque.take_output`); the built-in laws' kernels as they
    are."""
    if str(getattr(type(law), "batched_kernel", None).__module__).startswith(
            "pumactl.controllers."):
        return kernel

    def checked(err: NDArray[np.float64], u: NDArray[np.float64]) -> None:
        r = kernel(err, u)
        if r is not None and r is not u:
            take_output(r, u, law, "u")

    return checked


def _hardware_sans_seed(cfg: RunConfig) -> dict[str, Any]:
    data = cfg.hardware.to_dict()
    data.pop("noise_seed", None)
    return data


def run_configs(runs: Sequence[BatchRun], cfg: RunConfig) -> list[RunConfig]:
    """Each run's own :class:`~pumactl.config.RunConfig` (its ``config``, else ``cfg``),
    checked to share ``cfg``'s physics step, control period and hardware profile up to the
    noise seed; one clear error naming the run and the field otherwise."""
    out: list[RunConfig] = []
    shared = None
    for i, r in enumerate(runs):
        own = getattr(r, "config", None)
        if own is None:
            out.append(cfg)
            continue
        if not isinstance(own, RunConfig):
            raise ValueError(f"runs[{i}].config must be a RunConfig or None, got "
                             f"{type(own).__name__}")
        for name in ("dt_s", "control_every"):
            if getattr(own, name) != getattr(cfg, name):
                raise ValueError(
                    f"runs[{i}].config has {name} = {getattr(own, name)!r}, the batch's "
                    f"config {getattr(cfg, name)!r}; runs of one batch share the physics "
                    "step and the control period (run them in separate batches)")
        if own.hardware is not cfg.hardware:
            shared = _hardware_sans_seed(cfg) if shared is None else shared
            if json.dumps(_hardware_sans_seed(own), sort_keys=True, default=str) != \
                    json.dumps(shared, sort_keys=True, default=str):
                raise ValueError(
                    f"runs[{i}].config has another hardware profile than the batch's "
                    "config (they may differ only in noise_seed); run them in separate "
                    "batches")
        out.append(own)
    return out


def _check_run_inputs(runs: Sequence[BatchRun], cfgs: Sequence[RunConfig]) -> None:
    for i, (r, cfg) in enumerate(zip(runs, cfgs, strict=True)):
        if not isinstance(r, BatchRun):
            raise ValueError(f"runs[{i}] must be a BatchRun, got {type(r).__name__}")
        n_rows = cfg.n_steps + 1
        if not isinstance(r.plant, mujoco.MjModel) or not isinstance(r.nominal, mujoco.MjModel):
            raise ValueError(f"runs[{i}]: plant and nominal must be mujoco.MjModel")
        if r.plant.nv != 6 or r.nominal.nv != 6 or r.plant.nu != 6:
            raise ValueError(f"runs[{i}]: plant and nominal must have 6 dofs and 6 actuators")
        if r.plant.opt.timestep != cfg.dt_s:
            raise ValueError(
                f"runs[{i}]: plant timestep {r.plant.opt.timestep:g} s differs from the "
                f"batch's dt_s = {cfg.dt_s:g} s; runs of different timesteps cannot share a "
                "batch (run them in separate batches)")
        _check_events(i, r, cfg)
        m0 = runs[0].nominal
        if not (np.array_equal(r.nominal.M_rowadr, m0.M_rowadr)
                and np.array_equal(r.nominal.M_colind, m0.M_colind)):
            raise ValueError(f"runs[{i}]: the nominal model's mass-matrix sparsity differs "
                             "from runs[0]'s; a batch needs one kinematic tree")
        law = outer_law(r.law)
        if not isinstance(law, (OuterLoopLaw, TorqueLaw)):
            raise ValueError(f"runs[{i}]: law must be an OuterLoopLaw or a TorqueLaw, got "
                             f"{type(r.law).__name__}")
        if isinstance(law, OuterLoopLaw) and has_friction(r.nominal):
            raise ValueError(
                f"runs[{i}]: the nominal model has friction, which the batched computed "
                "torque (M·qacc + qfrc_bias) lacks; run it with pumactl.simulate.simulate")
        if r.disturbance is not None:
            d = np.asarray(r.disturbance)
            if d.shape != (n_rows, 6) or not np.all(np.isfinite(d)):
                raise ValueError(f"runs[{i}]: disturbance must be finite with shape "
                                 f"({n_rows}, 6), got {d.shape}")


def _check_events(i: int, r: BatchRun, cfg: RunConfig) -> None:
    """``runs[i].plant_events``: (step, model) pairs, steps increasing in ``1..n_steps``,
    models of the plant's ``MjData`` layout and timestep."""
    last = 0
    for j, ev in enumerate(r.plant_events):
        ok = (isinstance(ev, tuple) and len(ev) == 2
              and isinstance(ev[0], (int, np.integer)) and not isinstance(ev[0], bool)
              and isinstance(ev[1], mujoco.MjModel))
        if not ok:
            raise ValueError(f"runs[{i}].plant_events[{j}] must be (step, MjModel), got "
                             f"{ev!r}")
        k, model = int(ev[0]), ev[1]
        if not last < k <= cfg.n_steps:
            raise ValueError(f"runs[{i}].plant_events[{j}]: step {k} must be in "
                             f"{last + 1}..{cfg.n_steps} (increasing, after step 0)")
        if data_layout(model) != data_layout(r.plant) or model.opt.timestep != cfg.dt_s:
            raise ValueError(f"runs[{i}].plant_events[{j}]: the model at step {k} must "
                             f"give MjData the plant's layout and have dt_s = {cfg.dt_s:g} s "
                             "(build both as pumactl.sim.setup.grasp_plants does)")
        last = k


def resolve_nthread(nthread: int | None) -> int:
    """``nthread`` checked (an integer ≥ 1), or every usable core for ``None``."""
    if nthread is None:
        return usable_cores()
    if isinstance(nthread, bool) or not isinstance(nthread, (int, np.integer)) or nthread < 1:
        raise ValueError(f"nthread must be an integer >= 1 or None (every usable core), got "
                         f"{nthread!r}")
    return int(nthread)


# --------------------------------------------------------------------------------------------
# the lockstep loop


def simulate_batch(runs: Sequence[BatchRun], config: RunConfig | None = None, *,
                   nthread: int | None = None, keep: Sequence[int] = (),
                   progress: Callable[[int, int], None] | None = None,
                   plant_dynamics: bool = True) -> list[BatchOutcome]:
    """Run ``runs`` in lockstep with the physics step, control period and hardware of
    ``config``.

    Each run follows its own reference for its own number of steps: that of its
    :attr:`BatchRun.config` (its move, duration and hold), or of ``config`` when it has
    none. A run that has reached its last sample stops being stepped (as a diverged one
    does) and its metrics are those of its own samples (its own steady-state window, its
    own torque log), the numbers it gives alone bit for bit (tested): every run's
    arithmetic is its own (the references are gathered per run, the metric sums of a block
    taken over each run's own rows), never a shared reduction.

    Args:
        runs: the runs (at least one); see :class:`BatchRun`.
        config: the physics step, control period and hardware profile shared by every run,
            and the timing and move of a run without a config of its own (default the
            paper's run).
        nthread: MuJoCo batch threads (default every usable core); results do not depend
            on it.
        keep: indices of runs whose full logs are returned (``BatchOutcome.result``).
        progress: called as ``progress(steps_done, steps_total)`` in the calling thread as
            the runs pass each block of :data:`~pumactl.sim.guards.CHECK_EVERY` steps (the
            slowest part of a split batch, see :data:`PARTS`).
        plant_dynamics: let runs whose nominal model has the plant's dynamics (checked
            bit for bit, ideal hardware only) take ``M`` and ``qfrc_bias`` from the plant's
            own step instead of a nominal forward pass (default; the same numbers bit for
            bit, tested). ``False`` runs a nominal simulation for every run.

    Returns:
        One :class:`BatchOutcome` per run, in order.

    Raises:
        ValueError: no runs, a bad run (names it and why: a plant of another timestep, a
            nominal model with friction, a bad disturbance), bad ``nthread`` or ``keep``.
    """
    cfg = config if config is not None else RunConfig()
    if not isinstance(cfg, RunConfig):
        raise ValueError(f"config must be a RunConfig, got {type(cfg).__name__}")
    runs = list(runs)
    if not runs:
        raise ValueError("runs must hold at least one BatchRun, got 0 (N must be >= 1)")
    cfgs = run_configs(runs, cfg)
    _check_run_inputs(runs, cfgs)
    n_thr = resolve_nthread(nthread)
    keep_list = sorted({int(k) for k in keep})
    if keep_list and not (0 <= keep_list[0] and keep_list[-1] < len(runs)):
        raise ValueError(f"keep must hold run indices in [0, {len(runs)}), got {list(keep)}")
    need = batch_bytes(cfgs, keep_list)
    have = available_memory_bytes()
    if have is not None and need > 0.8 * have:
        longest = max(c.n_steps for c in cfgs)
        raise ValueError(f"a batch of {len(runs)} runs of up to {longest} steps needs about "
                         f"{need / 1e9:.3g} GB for its torque log but {have / 1e9:.3g} GB is "
                         "available: run fewer at once (run_batch's max_batch) or shorter runs")
    if not isinstance(plant_dynamics, (bool, np.bool_)):
        raise ValueError(f"plant_dynamics must be True or False, got {plant_dynamics!r}")
    parts = _parts(len(runs), n_thr, sum(kernel_key(r.law) is not None for r in runs))
    # MuJoCo's warnings (a diverging plant) are collected, not printed or appended to
    # ./MUJOCO_LOG.TXT; the handler is process-global, so it is set once for all parts
    with mujoco_warnings_collected():
        if len(parts) == 1:
            return _Lockstep(runs, cfg, n_thr, keep_list, bool(plant_dynamics),
                             cfgs).run(progress)
        return _run_parts(runs, cfg, parts, max(1, n_thr // len(parts)), keep_list,
                          bool(plant_dynamics), progress, cfgs)


def batch_bytes(cfgs: Sequence[RunConfig], keep: Sequence[int] = ()) -> int:
    """Bytes a lockstep batch of runs with these configs holds for its logs: the applied
    torque log (``8·6`` bytes per sample, every run over the longest run's samples: the
    log is one ``(rows, N, 6)`` array, written once per step for all runs), each distinct
    reference (``q_d``, ``qd_d``, ``qdd_d``: ``8·18`` bytes per sample) and the full logs
    of the runs in ``keep`` (:data:`~pumactl.sim.guards.BYTES_PER_STEP` per sample, over
    the longest run's samples too)."""
    rows = max(c.n_steps for c in cfgs) + 1
    refs = len({_reference_key(c) for c in cfgs})
    return rows * (8 * 6 * len(cfgs) + 8 * 18 * refs + BYTES_PER_STEP * len(keep))


def _reference_key(cfg: RunConfig) -> tuple:
    """What a run's reference samples depend on (:func:`~pumactl.sim.setup.reference_of`'s
    cache key): runs with equal keys follow the same reference, sample for sample."""
    return (cfg.q0_rad.tobytes(), cfg.qf_rad.tobytes(), cfg.duration_s, cfg.hold_s,
            cfg.dt_s, cfg.reference)


PARTS = 2
"""A batch whose runs are mostly on a batched law kernel, at least :data:`MIN_PART_RUNS` of
them per part, on two or more threads, is split into this many parts, stepped concurrently
from as many Python threads: ``mujoco.batch`` releases the GIL while it steps, so one part's
physics runs while another part's Python (the laws, the torque, the metrics) does, instead of
the cores idling through it (measured on 2 cores: 3.4 → 2.5 µs per PD robot-step for 256
runs). Each part gets ``nthread // PARTS`` MuJoCo threads. A run's numbers never depend on its
batch neighbours, so they do not depend on the split either (tested)."""
MIN_PART_RUNS = 32
"""Fewest batched-kernel runs per part for a split to pay. Measured on the 2-core machine
(6 s runs, puma hardware, wall time per run, one thread against two parts): pd 16 runs
0.045 → 0.071 s, 32 runs 0.038 → 0.035–0.038 s, 64 runs 0.036 → 0.026 s; flc 16 runs
0.047 → 0.063 s, 32 runs 0.039 → 0.049 s. Runs on a per-run kernel (a torque law without a
batched form, a user law without a batched kernel) hold the GIL through their Python step,
so two parts only contend for it (smc per run, before its batched form, 64 runs: 0.074 →
0.095 s; adaptive, 16 runs: 0.136 → 0.178 s): a batch with fewer batched-kernel runs than
per-run ones is never split. A torque law on its batched form counts as batched."""


class _RunSignals:
    """Run ``i`` of a batched form as a law whose ``signals()`` :class:`SignalLog` polls."""

    def __init__(self, law: TorqueLaw, form: Any, i: int) -> None:
        self.name = getattr(law, "name", "") or type(law).__name__
        self._form, self._i = form, i

    def signals(self) -> Any:
        return self._form.signals(self._i)


def _batched_output_check(law: TorqueLaw, sl: slice) -> Callable:
    """A plugin's batched torque: a returned array used (copied into ``out``) if it has the
    shape (n, 6), else one clear error."""
    m = sl.stop - sl.start

    def check(r: Any, out: NDArray[np.float64]) -> None:
        if r is None or r is out:
            return
        arr = np.asarray(r, dtype=np.float64) if isinstance(r, np.ndarray) else None
        if arr is None or arr.shape != (m, 6):
            raise LawOutputError(
                f"torque law {type(law).__name__}: its batched torque must write out or "
                f"return an ({m}, 6) array, got "
                f"{type(r).__name__}{'' if arr is None else ' of shape ' + str(arr.shape)}")
        out[...] = arr

    return check


class _Cancelled(Exception):
    """A part was told to stop (another part failed or the caller was interrupted)."""


def _parts(n: int, nthread: int, n_batched: int | None = None) -> list[NDArray[np.intp]]:
    """The parts of a batch of ``n`` runs, ``n_batched`` of them (default all) on a batched
    law kernel (see :data:`PARTS`)."""
    n_batched = n if n_batched is None else n_batched
    if nthread < 2 or n_batched < PARTS * MIN_PART_RUNS or 2 * n_batched < n:
        return [np.arange(n)]
    return [a for a in np.array_split(np.arange(n), PARTS)]


def _run_parts(runs: list[BatchRun], cfg: RunConfig, parts: list[NDArray[np.intp]],
               nthread: int, keep: list[int], plant_dynamics: bool,
               progress: Callable[[int, int], None] | None,
               cfgs: list[RunConfig]) -> list[BatchOutcome]:
    """The parts' lockstep loops in worker threads; progress is reported, and an interrupt
    (``KeyboardInterrupt``, the CLI's SIGTERM exception) lands, in the calling thread."""
    keep_set = set(keep)
    steps = [
        _Lockstep([runs[i] for i in idx], cfg, nthread,
                  [j for j, i in enumerate(idx) if int(i) in keep_set], plant_dynamics,
                  [cfgs[i] for i in idx])
        for idx in parts]
    total_steps = max(c.n_steps for c in cfgs)
    cancel = threading.Event()
    done = [0] * len(parts)
    results: list[list[BatchOutcome] | None] = [None] * len(parts)
    errors: list[BaseException] = []
    changed = threading.Condition()

    def work(p: int) -> None:
        def report(k: int, total: int) -> None:
            with changed:  # a part that is through counts as the longest run's end
                done[p] = total_steps if k >= total else k
                changed.notify()
        try:
            steps[p].cancel = cancel
            results[p] = steps[p].run(report)
        except BaseException as exc:  # noqa: BLE001 - handed to the calling thread
            if not isinstance(exc, _Cancelled):
                errors.append(exc)
            cancel.set()
        finally:
            with changed:
                changed.notify()

    threads = [threading.Thread(target=work, args=(p,), daemon=True,
                                name=f"pumactl-batch-part-{p}") for p in range(len(parts))]
    for t in threads:
        t.start()
    shown = -1
    try:
        while True:
            with changed:
                changed.wait(0.1)
                low = min(done)
                alive = any(t.is_alive() for t in threads)
            if progress is not None and low > shown and not cancel.is_set():
                shown = low
                progress(min(low, total_steps), total_steps)
            if not alive:
                break
    except BaseException:
        cancel.set()
        for t in threads:
            t.join()
        raise
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    outcomes: list[BatchOutcome] = [None] * len(runs)  # type: ignore[list-item]
    for idx, res in zip(parts, results, strict=True):
        for i, outcome in zip(idx, res or [], strict=True):
            outcomes[int(i)] = outcome
    return outcomes


class _Lockstep:
    """The state of one lockstep batch (arrays in *batch order*: runs sorted by law kernel
    group, so that every group's rows are one contiguous block)."""

    def __init__(self, runs: list[BatchRun], cfg: RunConfig, nthread: int,
                 keep: list[int], plant_dynamics: bool = True,
                 cfgs: list[RunConfig] | None = None) -> None:
        self.cfg = cfg
        cfgs = [cfg] * len(runs) if cfgs is None else cfgs
        self.nthread = nthread
        self.cancel: threading.Event | None = None  # set: stop at the next block
        self._probe_cache: dict[tuple[int, int], bool] = {}
        n = len(runs)
        self.n = n
        dt_ctrl = cfg.ctrl_dt_s
        # --- law kernel groups, contiguous in batch order
        keys = [kernel_key(r.law) for r in runs]
        ref_keys = [_reference_key(c) for c in cfgs]
        order_keys: dict[Hashable, int] = {}
        group_of = []
        for i, k in enumerate(keys):
            gk = ("per-run", i) if k is None else k
            if k is not None and k[0] == "torque" and not per_run_reference(
                    outer_law(runs[i].law)):
                gk = (k, ref_keys[i])  # its batched form follows one reference per call
            group_of.append(order_keys.setdefault(gk, len(order_keys)))
        self.order = np.array(sorted(range(n), key=lambda i: (group_of[i], i)), dtype=np.intp)
        self.cfgs = [cfgs[i] for i in self.order]  # each run's own timing and move
        self.noise_seeds = [self.cfgs[p].hardware.noise_seed if runs[i].noise_seed is None
                            else int(runs[i].noise_seed) for p, i in enumerate(self.order)]
        self.position = np.empty(n, dtype=np.intp)
        self.position[self.order] = np.arange(n)
        batchable: dict[int, bool] = {}
        for i, k in enumerate(keys):
            if k is not None and k[0] == "torque":
                nom = runs[i].nominal
                ok = batchable.get(id(nom))
                if ok is None:
                    ok = batchable[id(nom)] = batchable_nominal(nom)
                if not ok:
                    keys[i] = None
        self.law_kernel = [LAW_BATCHED if k is not None else LAW_PER_RUN for k in keys]
        self.kernels: list[tuple[slice, Callable]] = []
        self.torque_laws: list[tuple[int, TorqueLaw]] = []
        """(batch position, own copy of the law) of every run of a torque law that is not
        computed torque and has no batched form: each runs through the serial step kernel
        (see :meth:`run`)."""
        self.torque_groups: list[tuple[slice, list[TorqueLaw]]] = []
        """(batch rows, laws) of the runs of each batched torque-law form (see
        :meth:`~pumactl.controllers.torque.TorqueLaw.batched`)."""
        pos = 0
        groups: dict[int, list[int]] = {}
        for i in self.order:
            groups.setdefault(group_of[i], []).append(int(i))
        for g in sorted(groups):
            members = groups[g]
            sl = slice(pos, pos + len(members))
            pos += len(members)
            key = keys[members[0]]
            laws = [outer_law(runs[i].law) for i in members]
            if key is None and isinstance(laws[0], TorqueLaw):
                # own state, never shared with another run; reset in run() with its model
                self.torque_laws.append((sl.start, copy.deepcopy(laws[0])))
            elif key is None:
                law = copy.deepcopy(laws[0])  # own state, never shared with another run
                law.reset()
                self.kernels.append((sl, _per_run_kernels([law], dt_ctrl)))
            elif key[0] == "torque":
                self.torque_groups.append((sl, laws))  # only read by their batched form
            elif key[0] == "stacked":
                for lw in laws:
                    lw.reset()
                self.kernels.append((sl, type(laws[0]).stacked_kernel(laws, dt_ctrl)))
            else:
                law = copy.deepcopy(laws[0])
                law.reset()
                self.kernels.append((sl, _checked_batched(
                    law, law.batched_kernel(dt_ctrl, len(members)))))
        # --- MuJoCo batches, one per model layout (plants) and one per nominal layout.
        # A run whose nominal model has its plant's dynamics (M and qfrc_bias equal bit for
        # bit, see _same_dynamics) on ideal hardware (the controller reads the true state)
        # takes them from its plant's own step: its plant batch is persistent and stepped
        # with stage=VEL, and no nominal simulation is run for it. The numbers are the same
        # bit for bit; the nominal forward pass (~40 % of a step's MuJoCo time) is saved.
        # A torque law's run needs neither: its law asks its own nominal model.
        torque_pos = {p for p, _ in self.torque_laws}
        # a batched torque law also reads position-stage fields (bodies, joints, the flange
        # site): from its plant's data only if the nominal's bodies, joints and sites are
        # the plant's first ones (a sweep's plant adds a massless payload body at the end)
        group_pos = {p for sl, _ in self.torque_groups for p in range(sl.start, sl.stop)}
        own = [bool(plant_dynamics and cfg.hardware.is_ideal and p not in torque_pos
                    and not runs[i].plant_events  # its plant changes mid-run
                    and _same_dynamics(runs[i].plant, runs[i].nominal, self._probe_cache)
                    and (p not in group_pos or _prefix_layout(runs[i].plant, runs[i].nominal)))
               for p, i in enumerate(self.order)]
        positions = list(range(n))
        self.plants = self._sims([runs[i].plant for i in self.order], positions, nthread,
                                 own)
        nominal_pos = [p for p in positions if not own[p] and p not in torque_pos]
        self.nominals = self._sims([runs[self.order[p]].nominal for p in nominal_pos],
                                   nominal_pos, nthread)
        self.own_dynamics = own
        self.dense_index = _dense_index(runs[0].nominal)
        self.runs = [runs[i] for i in self.order]
        self.keep = [int(self.position[k]) for k in keep]

    def _sims(self, models: list[mujoco.MjModel], positions: list[int], nthread: int,
              own: list[bool] | None = None) -> list[_Sims]:
        """One :class:`_Sims` per (model layout, ``own`` flag) over batch positions."""
        if len(positions) != len(models):  # pragma: no cover - internal
            raise ValueError("positions and models differ in length")
        by_layout: dict[tuple, list[int]] = {}
        cache: dict[int, tuple] = {}
        for j, m in enumerate(models):
            sig = cache.get(id(m))
            if sig is None:
                sig = cache[id(m)] = data_layout(m)
            by_layout.setdefault((sig, bool(own[j]) if own else False), []).append(j)
        return [_Sims([models[j] for j in js], np.array([positions[j] for j in js],
                                                        dtype=np.intp),
                      min(nthread, len(js)), key[1])
                for key, js in by_layout.items()]

    # ------------------------------------------------------------------ the loop

    def _references(self, n_rows: int) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                 NDArray[np.intp]]:
        """The distinct references of the runs, ``(ref (rows, 2, U, 6), qdd (rows, U, 6),
        index (N,))``: reference ``index[p]`` is run ``p``'s, each over ``n_rows`` samples
        (a shorter one's last sample repeated past its end, where its run is no longer
        stepped and nothing reads it); read-only."""
        index = np.empty(self.n, dtype=np.intp)
        distinct: dict[tuple, int] = {}
        first: list[RunConfig] = []
        for p, c in enumerate(self.cfgs):
            key = _reference_key(c)
            u = distinct.get(key)
            if u is None:
                u = distinct[key] = len(first)
                first.append(c)
            index[p] = u
        ref = np.empty((n_rows, 2, len(first), 6))
        qdd = np.empty((n_rows, len(first), 6))
        for u, c in enumerate(first):
            _, _, _, rows, qdd_rows = reference_of(c, c.time_s, with_qdd=True)
            m = len(rows)
            ref[:m, :, u] = rows
            ref[m:, :, u] = rows[-1]
            qdd[:m, u] = qdd_rows
            qdd[m:, u] = qdd_rows[-1]
        ref.flags.writeable = False
        qdd.flags.writeable = False
        return ref, qdd, index

    def run(self, progress: Callable[[int, int], None] | None) -> list[BatchOutcome]:
        cfg, n = self.cfg, self.n
        hw = cfg.hardware
        cfgs = self.cfgs
        # every run's own samples: rows 0 .. ends[p] - 1 (its own n_steps + 1)
        ends = np.array([c.n_steps + 1 for c in cfgs], dtype=np.intp)
        n_rows = int(ends.max())
        n_steps = n_rows - 1
        time_s = cfgs[int(np.argmax(ends))].time_s  # k·dt_s: every run's is its prefix
        same_length = bool(np.all(ends == n_rows))
        ref_u, qdd_u, ref_ix = self._references(n_rows)
        one_ref = ref_u.shape[2] == 1
        if one_ref:  # one reference (the common case): broadcast its rows
            ref = ref_u  # (rows, 2, 1, 6)
            qdd = qdd_u  # (rows, 1, 6)
            q_d_blk = ref_u[:, 0]  # (rows, 1, 6)
        else:  # per run, gathered at each control step (elementwise: the same numbers)
            ref_k = np.empty((2, n, 6))
            qdd_k = np.empty((n, 6))
            ref_k_ro, qdd_k_ro = ref_k.view(), qdd_k.view()
            ref_k_ro.flags.writeable = False
            qdd_k_ro.flags.writeable = False
            q_d_blk = None
        dt_rows = np.diff(time_s)
        steady = np.empty(n, dtype=np.intp)  # each run's first steady-state sample
        for p, c in enumerate(cfgs):
            window = min(STEADY_WINDOW_S, float(c.hold_s))
            own_t = time_s[:ends[p]]
            steady[p] = (int(np.flatnonzero(own_t >= own_t[-1] - window - 1e-12)[0])
                         if window > 0 else ends[p] - 1)
        # runs that reach their last sample before the longest: not stepped after it
        ending: dict[int, list[int]] = {}
        for p in range(n):
            if ends[p] < n_rows:
                ending.setdefault(int(ends[p]) - 1, []).append(p)
        finished: set[int] = set()

        # disturbances: constant ones are written once, the others every step
        varying: list[tuple[_Sims, NDArray[np.intp], NDArray[np.float64]]] = []
        for sims in self.plants:
            local_var, rows = [], []
            applied = sims.batch.bind("qfrc_applied")
            for local, gi in enumerate(sims.global_ix):
                d = self.runs[gi].disturbance
                if d is None or not np.any(d):
                    continue
                d = np.asarray(d, dtype=np.float64)
                if np.all(d == d[0]):
                    applied[local] = d[0]
                else:
                    local_var.append(local)
                    full = np.zeros((n_rows, 6))  # past the run's end: never applied
                    full[:len(d)] = d
                    rows.append(full)
            if local_var:
                varying.append((sims, np.array(local_var, dtype=np.intp),
                                np.ascontiguousarray(np.stack(rows, axis=1))))

        # batched torque laws: the position-stage fields their NominalBatch reads, bound
        # before the first forward (a bound output field is filled from the next call on)
        group_fields = [self._group_fields(sl) for sl, _ in self.torque_groups]

        # initial state: each run's q0, at rest; forward once as the serial loop does
        q0 = np.stack([c.q0_rad for c in cfgs])
        for sims in self.plants:
            sims.batch.bind("qpos")[...] = q0[sims.global_ix]
            # a persistent batch continues from the stages computed: stop before the
            # acceleration stage, which depends on the ctrl about to be written
            sims.batch.forward(None, _STAGE_VEL if sims.own_dynamics else _STAGE_ACC)
        own_plants = [(s, s.batch.bind("M"), s.batch.bind("qfrc_bias"))
                      for s in self.plants if s.own_dynamics]
        plant_qacc = [s.batch.bind("qacc") for s in self.plants]
        plant_warn = [s.batch.warning for s in self.plants]
        plant_ctrl = [s.batch.bind("ctrl") for s in self.plants]
        nom_m = [s.batch.bind("M") for s in self.nominals]
        nom_bias = [s.batch.bind("qfrc_bias") for s in self.nominals]

        # buffers (batch order)
        blk = np.zeros((CHECK_EVERY, 2, n, 6))  # true (q, qd) of the current block's rows
        err = np.empty((2, n, 6))
        u = np.zeros((n, 6))
        acc = np.empty((n, 6))
        m_dense = np.empty((n, 36))
        m3 = m_dense.reshape(n, 6, 6)
        bias = np.empty((n, 6))
        tau = np.zeros((n, 6))  # applied over [t_k, t_k+1)
        tau_log = np.empty((n_rows, n, 6))
        ideal = hw.is_ideal
        limit = hw.torque_limit_nm
        keep = np.array(self.keep, dtype=np.intp)
        # torque laws (not computed torque): the serial step kernel, per run
        every = cfg.control_every
        torque_kernels: list[tuple[int, Callable]] = []
        self.signal_logs: dict[int, SignalLog] = {}
        applied_prev = np.zeros((n, 6))  # the torque applied over the last control period
        applied_ro = applied_prev.view()
        applied_ro.flags.writeable = False
        for p, law in self.torque_laws:
            nominal = self.runs[p].nominal
            view = NominalModel(nominal, mujoco.MjData(nominal),
                                control_period_s=cfg.ctrl_dt_s)
            view.applied = applied_ro[p]  # as the serial loop's (a row of the batch's)
            law.reset(view)
            log = None
            if p in self.keep and logs_signals(law):
                log = self.signal_logs[p] = SignalLog(law, int(ends[p]), every)
            c = cfgs[p]
            _, _, _, own_ref, own_qdd = reference_of(c, c.time_s, with_qdd=True)
            torque_kernels.append((p, law_kernel(law, view, own_ref, own_qdd, c.time_s, log)))
        has_ctc = len(torque_kernels) < n
        # batched torque laws: one NominalBatch and one batched form per group, each with
        # its reference sample: one row for the group's runs if they follow one reference,
        # else (a form that takes per-run references) their rows of the gathered one
        samples: list[tuple[Reference, int | None, slice]] = []
        batched_torque: list[tuple[slice, NominalBatch, Any, Callable | None,
                                   Reference]] = []
        batched_logs: list[tuple[SignalLog, int]] = []
        for (sl, laws), fields in zip(self.torque_groups, group_fields, strict=True):
            nb = NominalBatch([self.runs[p].nominal for p in range(sl.start, sl.stop)],
                              cfg.ctrl_dt_s, m3[sl], bias[sl], fields, applied_ro[sl],
                              nthread=self.nthread)
            builtin = builtin_form(laws[0])
            form = (builtin[1](laws, nb) if builtin is not None
                    else type(laws[0]).batched(laws, nb))
            if form is None or not callable(getattr(form, "torque", None)):
                raise ValueError(f"torque law {type(laws[0]).__name__}: batched() must return "
                                 f"an object with torque(t, q, qd, ref, nominal, out), got "
                                 f"{type(form).__name__}")
            for p in range(sl.start, sl.stop):
                if p in self.keep and logs_signals(laws[p - sl.start]):
                    if not callable(getattr(form, "signals", None)):
                        raise ValueError(f"torque law {type(laws[0]).__name__} reports "
                                         "signals(), so its batched form needs signals(i)")
                    log = self.signal_logs[p] = SignalLog(
                        _RunSignals(laws[p - sl.start], form, p - sl.start), int(ends[p]),
                        every)
                    batched_logs.append((log, int(ends[p]) - 1))
            own_module = str(type(laws[0]).__module__).startswith("pumactl.controllers.")
            check = None if own_module else _batched_output_check(laws[0], sl)
            group_refs = np.unique(ref_ix[sl])
            sample = Reference(ref_u[0, 0, 0], ref_u[0, 1, 0], qdd_u[0, 0], float(time_s[0]))
            samples.append((sample, int(group_refs[0]) if group_refs.size == 1 else None, sl))
            batched_torque.append((sl, nb, form.torque, check, sample))
        need_mb = has_ctc
        gather = not one_ref and (has_ctc or any(r is None for _, r, _ in samples))
        keep_applied = bool(batched_torque or torque_kernels)
        # kept runs' logs
        k_state = np.empty((n_rows, 2, len(keep), 6)) if keep.size else None
        k_meas = np.empty((n_rows, 2, len(keep), 6)) if keep.size and not ideal else None
        k_cmd = np.empty((n_rows, len(keep), 6)) if keep.size and not ideal else None
        # streaming metrics
        sum_e2 = np.zeros((n, 6))
        max_abs = np.zeros((n, 6))
        iae = np.zeros((n, 6))
        sum_ss = np.zeros((n, 6))
        final_e = np.zeros((n, 6))
        speed_limit = hw.speed_limit_rad_s
        over_speed = np.zeros((n, 6))  # samples with |qd| above the speed limit
        prev_abs = np.zeros((n, 6))  # |e| of the previous block's last row
        prev_state: NDArray[np.float64] | None = None  # (2, n, 6): the previous block's last
        failed: dict[int, str] = {}
        dense_index = self.dense_index
        kernels = self.kernels
        plants, nominals = self.plants, self.nominals
        sub, add, einsum, take = np.subtract, np.add, np.einsum, np.take

        def law_step(k: int, src: NDArray[np.float64], out: NDArray[np.float64]) -> None:
            """The batch's step kernel: every run's command for sample ``k`` from the
            measured ``src`` (2, n, 6) into ``out`` (n, 6)."""
            if keep_applied:
                np.copyto(applied_prev, tau)
            if gather:  # every run's own reference sample
                take(ref_u[k], ref_ix, 1, ref_k)
                take(qdd_u[k], ref_ix, 0, qdd_k)
            if need_mb:
                if one_ref:
                    sub(ref[k], src, err)
                else:
                    sub(ref_k, src, err)
                for sl, kern in kernels:
                    kern(err[:, sl], u[sl])
                for s, mm, bb in zip(nominals, nom_m, nom_bias, strict=True):
                    if s.idle:
                        continue
                    s.write_state(src)
                    try:
                        s.batch.forward(s.ids, _STAGE_VEL)
                    except mjbatch.SimulationError as exc:
                        self._fail_sims(s, exc, failed, time_s[k], "nominal forward")
                    _gather(s, mm, bb, dense_index, m_dense, bias)
                for s, mm, bb in own_plants:
                    _gather(s, mm, bb, dense_index, m_dense, bias)
                if kernels:
                    add(qdd[k] if one_ref else qdd_k, u, acc)
                    einsum("nij,nj->ni", m3, acc, out=out)  # M·(qdd_d + u), per run
                    add(out, bias, out)
            if batched_torque:
                t = float(time_s[k])
                for sample, r, sl in samples:
                    if r is not None:  # the group's one reference
                        sample.q, sample.qd, sample.qdd = ref_u[k, 0, r], ref_u[k, 1, r], \
                            qdd_u[k, r]
                    else:
                        sample.q, sample.qd, sample.qdd = ref_k_ro[0, sl], ref_k_ro[1, sl], \
                            qdd_k_ro[sl]
                    sample.t = t
                for sl, nb, torque, check, sample in batched_torque:
                    q_ro, qd_ro = src[0, sl], src[1, sl]
                    q_ro.flags.writeable = False
                    qd_ro.flags.writeable = False
                    nb.begin(q_ro, qd_ro)
                    r = torque(t, q_ro, qd_ro, sample, nb, out[sl])
                    if check is not None:
                        check(r, out[sl])
                for log, last in batched_logs:
                    if k <= last:
                        log.record(k)
            for p, kern in torque_kernels:
                if p not in failed and p not in finished:
                    kern(k, src[:, p], out[p])

        # the control step (measure -> law -> torque path), the serial loop's
        step_n = ControlStep(law_step, hw, cfg.ctrl_dt_s, n=n, seeds=self.noise_seeds)
        run_step, meas, tau_cmd = step_n.run, step_n.meas, step_n.cmd

        def control(row: NDArray[np.float64], k: int) -> None:
            run_step(k, row, tau)
            for s, c in zip(plants, plant_ctrl, strict=True):
                c[...] = tau[s.ix]

        switches = self._switches()
        total_blocks = (n_rows + CHECK_EVERY - 1) // CHECK_EVERY
        # a diverging run's NaNs must not warn per step (MuJoCo's own warnings are collected
        # by simulate_batch around every part)
        with np.errstate(all="ignore"):
            for b in range(total_blocks):
                if self.cancel is not None and self.cancel.is_set():
                    raise _Cancelled
                lo = b * CHECK_EVERY
                hi = min(lo + CHECK_EVERY, n_rows)
                for k in range(lo, hi):
                    row = blk[k - lo]
                    for s in plants:
                        s.read_state(row)
                    if k % every == 0:
                        control(row, k)
                    tau_log[k] = tau
                    if keep.size:
                        k_state[k] = row[:, keep]
                        if k_meas is not None:
                            k_meas[k] = meas[:, keep]
                            k_cmd[k] = tau_cmd[keep]
                    if k == n_steps:
                        break  # the last sample: logged, never applied
                    if ending and k in ending:  # runs at their last sample: stepped no more
                        finished.update(ending[k])
                        self._deactivate(ending[k])
                    for sims, local, rows_d in varying:
                        sims.batch.bind("qfrc_applied")[local] = rows_d[k]
                    if switches and k in switches:  # a plant changes (payload grasped)
                        for s, models in switches[k]:
                            s.batch.set_models(models)
                    for s in plants:
                        if s.idle:
                            continue
                        try:
                            s.batch.step(s.ids, 1, s.stage)
                        except mjbatch.SimulationError as exc:
                            self._fail_sims(s, exc, failed, time_s[k], "step")
                # block: metrics and divergence checks, each run over its own rows
                rows = blk[: hi - lo]
                if one_ref:
                    q_blk = q_d_blk[lo:hi]
                else:
                    q_blk = take(ref_u[lo:hi, 0], ref_ix, 1)
                for cols, h, ss in self._block_groups(lo, hi, ends, steady, same_length):
                    r = h - lo
                    if isinstance(cols, slice):  # every run, over the whole block
                        e = q_blk - rows[:, 0]
                        spd = rows[:, 1]
                    else:
                        qb = q_blk[:r] if one_ref else q_blk[:r].take(cols, 1)
                        e = qb - rows[:r, 0].take(cols, 1)
                        spd = rows[:r, 1].take(cols, 1)
                    sum_e2[cols] = add(sum_e2[cols], np.sum(e * e, axis=0))
                    abs_e = np.abs(e)
                    max_abs[cols] = np.maximum(max_abs[cols], np.max(abs_e, axis=0))
                    if lo > 0:
                        ext = np.concatenate([prev_abs[cols][None], abs_e])
                        d_t = dt_rows[lo - 1:h - 1]
                    else:
                        ext = abs_e
                        d_t = dt_rows[lo:h - 1]
                    if len(ext) > 1:
                        iae[cols] = add(iae[cols], np.sum(
                            0.5 * (ext[1:] + ext[:-1]) * d_t[:, None, None], axis=0))
                    if ss is not None:
                        sum_ss[cols] = add(sum_ss[cols], np.sum(e[ss:], axis=0))
                    final_e[cols] = e[-1]  # the last write is each run's last sample
                    if speed_limit is not None:
                        over_speed[cols] = add(over_speed[cols],
                                               np.sum(np.abs(spd) > speed_limit, axis=0))
                    prev_abs[cols] = abs_e[-1]
                self._check(rows, lo, hi, ends, time_s, plant_qacc, plant_warn, prev_state,
                            failed)
                prev_state = rows[-1].copy()
                if progress is not None:
                    progress(min(hi, n_steps), n_steps)

        with np.errstate(all="ignore"):  # diverged runs' rows hold inf/NaN; dropped below
            per_all = self._per_joint(sum_e2, max_abs, iae, sum_ss, final_e, tau_log,
                                      limit, ends, steady, time_s)
        per_all["speed_limit_fraction"] = over_speed / ends[:, None].astype(np.float64)
        outcomes: list[BatchOutcome] = [None] * n  # type: ignore[list-item]
        for p in range(n):
            orig = int(self.order[p])
            if p in failed:
                outcomes[orig] = BatchOutcome("diverged", failed[p], None, self.law_kernel[orig])
                continue
            per = {k: per_all[k][p] for k in METRIC_KEYS}
            outcomes[orig] = BatchOutcome("ok", "", summarise(per), self.law_kernel[orig])
        for j, p in enumerate(self.keep):
            orig = int(self.order[p])
            outcomes[orig].result = self._result(
                self.runs[p], cfgs[p], j, k_state, k_meas, k_cmd, tau_log[:, p],
                self.signal_logs.get(p))
        return outcomes

    @staticmethod
    def _block_groups(lo: int, hi: int, ends: NDArray[np.intp], steady: NDArray[np.intp],
                      same_length: bool) -> list[tuple[slice | NDArray[np.intp], int,
                                                       int | None]]:
        """The runs of block ``[lo, hi)`` grouped by how much of it is theirs: ``(cols, h,
        ss)``: the runs ``cols`` (batch positions; ``slice(None)``: every run) own rows
        ``lo .. h - 1`` of it and their steady-state window starts at block row ``ss``
        (``None``: not in this block). Runs past their end are in no group. One group of
        every run over the whole block whenever their lengths and windows agree."""
        if same_length and np.all(steady == steady[0]):
            s0 = int(steady[0])
            return [(slice(None), hi, max(s0 - lo, 0) if hi > s0 else None)]
        h = np.minimum(ends, hi)
        live = np.flatnonzero(h > lo)
        groups: dict[tuple[int, int | None], list[int]] = {}
        for p in live:
            hp, sp = int(h[p]), int(steady[p])
            groups.setdefault((hp, max(sp - lo, 0) if hp > sp else None), []).append(int(p))
        if len(groups) == 1 and len(live) == len(ends):
            (hp, ss), = groups
            return [(slice(None), hp, ss)] if hp == hi else [(live, hp, ss)]
        return [(np.array(ps, dtype=np.intp), hp, ss) for (hp, ss), ps in groups.items()]

    def _group_fields(self, sl: slice) -> Callable[[str], NDArray[np.float64]]:
        """``fields(name)``: the MuJoCo data field ``name`` (one of
        :data:`~pumactl.controllers.nominal_batch.BATCH_FIELDS`) of the runs ``sl`` at their
        current state, from the batches that hold it (the nominal batch, or the plant's own
        for a run that takes its dynamics from its plant); the fields are bound here, before
        the first forward."""
        parts: list[tuple[_Sims, Any, NDArray[np.intp]]] = []
        for s in (*self.nominals, *(p for p in self.plants if p.own_dynamics)):
            local = np.flatnonzero((s.global_ix >= sl.start) & (s.global_ix < sl.stop))
            if local.size:
                parts.append((s, _index(local), s.global_ix[local] - sl.start))
        m = sl.stop - sl.start
        nominal = self.runs[sl.start].nominal
        count = {"xaxis": nominal.njnt, "xanchor": nominal.njnt, "xmat": nominal.nbody,
                 "subtree_com": nominal.nbody, "cinert": nominal.nbody,
                 "cvel": nominal.nbody, "cdof": nominal.nv, "cdof_dot": nominal.nv,
                 "site_xpos": nominal.nsite,
                 "site_xmat": nominal.nsite}
        # the nominal's rows of each field (a plant may have more bodies after them)
        bound = {name: [(s.batch.bind(name), (loc, slice(0, count[name])), rows)
                        for s, loc, rows in parts]
                 for name in BATCH_FIELDS}
        whole = (len(parts) == 1 and parts[0][2].size == m
                 and np.array_equal(parts[0][2], np.arange(m)))
        if whole and isinstance(parts[0][1], slice):
            # views of the bound outputs, made once: MuJoCo refills those in place each call
            views = {name: src[0][0][src[0][1]] for name, src in bound.items()}
            return views.__getitem__

        def fields(name: str) -> NDArray[np.float64]:
            src = bound[name]
            if whole:
                arr, loc, _ = src[0]
                return arr[loc]
            out = np.empty((m, count[name], *src[0][0].shape[2:]))
            for arr, loc, rows in src:
                out[rows] = arr[loc]
            return out

        return fields

    def _switches(self) -> dict[int, list[tuple[_Sims, list[mujoco.MjModel]]]]:
        """The runs' ``plant_events`` as, per step ``k``, the plant batches whose models
        change before step ``k`` and the model of each of their simulations from then on."""
        steps = sorted({int(k) for r in self.runs for k, _ in r.plant_events})
        out: dict[int, list[tuple[_Sims, list[mujoco.MjModel]]]] = {}
        for sims in self.plants:
            runs = [self.runs[int(p)] for p in sims.global_ix]
            if not any(r.plant_events for r in runs):
                continue
            for k in steps:
                if not any(int(e) == k for r in runs for e, _ in r.plant_events):
                    continue
                models = []
                for r in runs:
                    now = r.plant
                    for e, model in r.plant_events:
                        if int(e) <= k:
                            now = model
                    models.append(now)
                out.setdefault(k, []).append((sims, models))
        return out

    def _per_joint(self, sum_e2: NDArray, max_abs: NDArray, iae: NDArray, sum_ss: NDArray,
                   final_e: NDArray, tau_log: NDArray, limit: NDArray | None,
                   ends: NDArray[np.intp], steady_from: NDArray[np.intp], time_s: NDArray
                   ) -> dict[str, NDArray]:
        """(N, 6) per-joint metrics from the streamed sums and the torque log, each run's
        over its own ``ends[p]`` samples (the torque terms per group of equal length)."""
        n = self.n
        n_samples = ends[:, None].astype(np.float64)
        rms_e = np.sqrt(sum_e2 / n_samples)
        steady = sum_ss / (ends - steady_from)[:, None].astype(np.float64)
        rms_tau, peak_tau = np.empty((n, 6)), np.empty((n, 6))
        sat, chatter = np.empty((n, 6)), np.empty((n, 6))
        for rows in np.unique(ends):
            rows = int(rows)
            cols: slice | NDArray[np.intp] = slice(None)
            log = tau_log
            if rows != len(tau_log) or not np.all(ends == rows):
                cols = np.flatnonzero(ends == rows)
                log = tau_log[:rows].take(cols, 1)
            m = log.shape[1]
            rms_tau[cols] = np.sqrt(np.mean(log**2, axis=0))
            peak_tau[cols] = np.max(np.abs(log), axis=0)
            flat = log.reshape(rows, m * 6)
            sat[cols] = saturation_fraction(flat, None if limit is None else np.tile(limit, m)
                                            ).reshape(m, 6)
            dt_s = float(time_s[1] - time_s[0]) if rows > 1 else 1.0
            chatter[cols] = torque_chatter(flat, dt_s).reshape(m, 6)
        return {"rms_error_rad": rms_e, "max_abs_error_rad": max_abs, "iae_rad_s": iae,
                "steady_state_error_rad": steady, "final_error_rad": final_e,
                "rms_torque_nm": rms_tau, "peak_torque_nm": peak_tau,
                "saturation_fraction": sat, "torque_chatter_nm": chatter}

    def _fail_sims(self, sims: _Sims, exc: Exception, failed: dict[int, str], t: float,
                   what: str) -> None:
        ids = getattr(exc, "ids", np.zeros(0, dtype=np.intp))
        for local in ids:
            p = int(sims.global_ix[int(local)])
            if p not in failed:
                msg = " ".join(sims.batch.error(int(local)).split())
                failed[p] = f"MuJoCo raised in the {what} at t = {t:.4f} s: {msg}"
        self._deactivate([int(sims.global_ix[int(i)]) for i in ids])

    def _deactivate(self, positions: list[int]) -> None:
        for group in (self.plants, self.nominals):
            for s in group:
                local = [int(np.flatnonzero(s.global_ix == p)[0]) for p in positions
                         if np.any(s.global_ix == p)]
                if local:
                    s.deactivate(local)

    def _check(self, rows: NDArray, lo: int, hi: int, ends: NDArray[np.intp],
               time_s: NDArray, plant_qacc: list, plant_warn: list,
               prev_state: NDArray | None, failed: dict[int, str]) -> None:
        """Mark the runs whose block rows are non-finite or whose plant warned (a run that
        is through is no longer stepped: its rows past its end repeat its last one, and its
        message is from its own rows)."""
        bad_state = ~np.isfinite(rows).all(axis=(0, 1, 3))
        newly: list[int] = []
        for s, qacc, warn in zip(self.plants, plant_qacc, plant_warn, strict=True):
            counts = warn[:, :, 1]
            bad_local = ~np.isfinite(qacc).all(axis=1) | (counts != 0).any(axis=1)
            bad_local |= bad_state[s.global_ix]
            for local in np.flatnonzero(bad_local):
                p = int(s.global_ix[local])
                if p in failed:
                    continue
                warned = [mujoco.mjtWarning(int(i)).name
                          for i in np.flatnonzero(counts[local])]
                prev = None
                if prev_state is not None:
                    prev = (prev_state[0, p], prev_state[1, p], float(time_s[lo - 1]))
                r = min(hi, int(ends[p])) - lo
                failed[p] = diverged_message(rows[:r, 0, p], rows[:r, 1, p],
                                              time_s[lo:lo + r], qacc[local], warned, prev)
                newly.append(p)
        if newly:
            self._deactivate(newly)

    def _result(self, run: BatchRun, cfg: RunConfig, j: int, k_state: NDArray,
                k_meas: NDArray | None, k_cmd: NDArray | None, tau: NDArray,
                signals: SignalLog | None = None) -> SimResult:
        """The full logs of kept run ``j`` (its config ``cfg``), over its own samples."""
        time_s = cfg.time_s
        m = len(time_s)
        q_d, qd_d, qdd_d, _ = reference_of(cfg, time_s)
        dist = (np.zeros((m, 6)) if run.disturbance is None
                else np.asarray(run.disturbance, dtype=np.float64))
        extra: dict[str, Any] = {}
        if k_meas is not None:
            extra = {"tau_cmd": np.ascontiguousarray(k_cmd[:m, j]),
                     "q_meas": np.ascontiguousarray(k_meas[:m, 0, j]),
                     "qd_meas": np.ascontiguousarray(k_meas[:m, 1, j])}
        return SimResult(
            time_s=time_s, q=np.ascontiguousarray(k_state[:m, 0, j]),
            qd=np.ascontiguousarray(k_state[:m, 1, j]), q_d=q_d, qd_d=qd_d, qdd_d=qdd_d,
            tau=np.ascontiguousarray(tau[:m]), disturbance=dist, controller=run.controller,
            scenario=run.scenario, params=run.law.params(), duration_s=cfg.duration_s,
            hold_s=cfg.hold_s, dt_s=cfg.dt_s, control_every=cfg.control_every,
            hardware=cfg.hardware.to_dict(),
            signals={} if signals is None else signals.expanded(), **extra)
