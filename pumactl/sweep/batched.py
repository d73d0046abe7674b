"""Sweep specs in, sweep rows out: :func:`run_batch` and the sweep's batch and Ray backends.

Specs that share a physics step (and so a control period) and a hardware profile (up to its
noise seed) share batches of at most :data:`DEFAULT_MAX_BATCH` runs, whatever their moves,
durations and holds (each run of a lockstep batch follows its own reference for its own
number of steps: :func:`~pumactl.sim.lockstep.simulate_batch`); models and laws are built once
per distinct payload, mass error and controller parameters; rows have the columns and meaning
of :func:`pumactl.sweep.run_one`'s.

:func:`run_batch` is the sweep's entry point: :class:`~pumactl.sweep.RunSpec` in, rows with
the columns of :func:`pumactl.sweep.run_one` out, in the order given. Specs that cannot share
a batch (a different physics step or hardware profile) are split into separate batches
automatically (never mixed); a batch holds at most ``max_batch`` runs. So a tuner's
generation (its trials on every training scenario, each with its own drawn move and
duration) is one batch, and so is a chunk of a study's test runs. A spec whose nominal
model has friction runs on the serial loop (``mj_inverse``'s friction loss is a soft
constraint that ``qfrc_bias`` lacks) and its row's ``message`` says so.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import mujoco
import numpy as np

from pumactl.config import RunConfig
from pumactl.controllers.base import OuterLoopLaw
from pumactl.controllers.registry import get_controller
from pumactl.controllers.torque import TorqueLaw
from pumactl.hardware import HARDWARE
from pumactl.model import has_friction
from pumactl.sim.lockstep import (
    LAW_PER_RUN,
    BatchRun,
    kernel_key,
    resolve_nthread,
    simulate_batch,
)
from pumactl.sim.setup import plant_model, prepare
from pumactl.sweep.runs import (
    run_one,
    spec_gains,
    spec_hardware,
    spec_nominal,
    spec_reference,
    spec_scenario,
)
from pumactl.sweep.spec import COLUMNS, RunSpec, spec_control_every

__all__ = [
    "DEFAULT_MAX_BATCH", "PER_RUN_LAW_NOTE", "SERIAL_FRICTION_NOTE", "batch_inputs",
    "ray_chunks", "run_batch", "run_batch_chunk", "sweep_backend",
]

DEFAULT_MAX_BATCH = 256
"""Largest number of runs :func:`run_batch` puts into one lockstep batch (memory: the
torque log is 288 kB per 6 s run; throughput no longer improves beyond ~256 on 2 cores)."""

PER_RUN_LAW_NOTE = ("lockstep loop with a per-run law kernel (the law has no batched_kernel; "
                    "slower)")
SERIAL_FRICTION_NOTE = ("serial loop: the nominal model has friction (mj_inverse's friction "
                        "loss has no batched form)")


_GROUP_FIELDS = ("hardware", "dt_s")
"""The spec fields that :func:`_group_key` compares (named in :func:`batch_inputs`' error)."""


def _group_key(spec: Any) -> tuple:
    """Specs with equal keys share a batch: the hardware profile up to its noise seed (each
    run of a batch draws its own sensor noise from its own seed) and the physics step (and
    with it the control period, :func:`~pumactl.sweep.spec.spec_control_every`). Duration,
    hold and move are each run's own (the lockstep loop follows a reference per run)."""
    return (_hardware_sans_seed(spec.hardware), spec.dt_s)


def _hardware_sans_seed(hardware: str) -> str:
    if not hardware.startswith("{"):
        return hardware if hardware != "puma" else _hardware_sans_seed(_puma_json())
    data = json.loads(hardware)
    data.pop("noise_seed", None)
    return json.dumps(data, sort_keys=True, separators=(",", ":"))


def _puma_json() -> str:
    data = HARDWARE["puma"].to_dict()
    data.pop("resolution_rad", None)
    return json.dumps(data, sort_keys=True, separators=(",", ":"))


def _noise_seed(spec: Any) -> int:
    return spec_hardware(spec).noise_seed


def _checked(specs: Sequence[Any]) -> list[Any]:
    """``specs`` as a list of at least one :class:`~pumactl.sweep.RunSpec`, or ValueError."""
    specs = list(specs)
    if not specs:
        raise ValueError("specs must hold at least one RunSpec, got 0 (N must be >= 1)")
    for i, s in enumerate(specs):
        if not isinstance(s, RunSpec):
            raise ValueError(f"specs[{i}] must be a RunSpec, got {type(s).__name__}")
    return specs


def run_batch(specs: Sequence[Any], *, nthread: int | None = None,
              max_batch: int = DEFAULT_MAX_BATCH,
              progress: Callable[[float, int], None] | None = None,
              emit: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Run sweep specs on the lockstep loop; rows as :func:`pumactl.sweep.run_one`'s.

    Specs of equal ``(hardware, dt_s)`` (the hardware up to its noise seed) share batches of
    at most ``max_batch`` runs, whatever their moves, durations and holds; others go to
    separate batches (never mixed). A row's ``wall_s`` is its
    batch's wall time divided by the batch's runs. Its ``message`` is ``""`` for a batched run
    that finished, the divergence for one that did not, and says so when the run took
    another path: :data:`PER_RUN_LAW_NOTE` (a user law without a batched kernel) or
    :data:`SERIAL_FRICTION_NOTE`.

    Args:
        specs: :class:`~pumactl.sweep.RunSpec` (at least one).
        nthread: MuJoCo threads per batch (default every usable core).
        max_batch: largest batch, ≥ 1.
        progress: called as ``progress(runs_done, runs_total)`` (``runs_done`` counts a
            running batch's finished fraction, so it may be fractional).
        emit: called with each batch's rows as the batch finishes (in batch order).

    Returns:
        One row per spec, in the order of ``specs``.

    Raises:
        ValueError: no specs (N must be ≥ 1), a spec that is not a ``RunSpec``, bad
            ``nthread`` or ``max_batch``.
    """
    specs = _checked(specs)
    if isinstance(max_batch, bool) or not isinstance(max_batch, (int, np.integer)) \
            or max_batch < 1:
        raise ValueError(f"max_batch must be an integer >= 1, got {max_batch!r}")
    resolve_nthread(nthread)
    groups: dict[tuple, list[int]] = {}
    for i, s in enumerate(specs):
        groups.setdefault(_group_key(s), []).append(i)
    chunks = [ix[a:a + max_batch] for ix in groups.values()
              for a in range(0, len(ix), max_batch)]
    rows: list[dict[str, Any] | None] = [None] * len(specs)
    done = 0
    cache = _InputCache()
    for chunk in chunks:
        def step_progress(k: int, total: int, _n: int = len(chunk), _d: int = done) -> None:
            if progress is not None:
                progress(_d + _n * k / max(total, 1), len(specs))

        out = _run_chunk([specs[i] for i in chunk], nthread, cache, step_progress)
        for i, row in zip(chunk, out, strict=True):
            rows[i] = row
        done += len(chunk)
        if progress is not None:
            progress(done, len(specs))
        if emit is not None:
            for row in out:
                emit(row)
    return rows  # type: ignore[return-value]


class _InputCache:
    """Models and laws shared by equal specs of one :func:`run_batch` call: a plant per
    payload, a nominal per mass error (scalar or per link), a law per (controller, params,
    gain scale). The batch never edits a model, and stacked kernels keep their state apart
    from the law."""

    def __init__(self) -> None:
        self.plants: dict[tuple, mujoco.MjModel] = {}
        self.nominals: dict[tuple[float, str], mujoco.MjModel] = {}
        self.laws: dict[tuple, OuterLoopLaw | TorqueLaw] = {}

    def inputs(self, spec: Any, cfg: RunConfig) -> tuple[BatchRun, Any]:
        scen = spec_scenario(spec)
        pkey = (spec.payload_kg, spec.payload_x_m, spec.payload_y_m, spec.payload_z_m,
                _hardware_sans_seed(spec.hardware), spec.dt_s)  # (the plant's timestep)
        plant = self.plants.get(pkey)
        if plant is None:
            # every plant with a payload body (massless when there is none): one layout,
            # one mujoco.batch for all plants
            plant = _lean(plant_model(scen, cfg, visual=False, payload_body=True))
            self.plants[pkey] = plant
        nkey = (spec.mass_error, spec.link_mass_errors)
        nominal = self.nominals.get(nkey)
        if nominal is None:
            nominal = _lean(spec_nominal(spec, visual=False))
            self.nominals[nkey] = nominal
        setup = prepare(scen, cfg, plant=plant, nominal=nominal)  # the serial loop's set-up
        lkey = (spec.controller, spec.params, spec.gain_scale)
        law = self.laws.get(lkey)
        if law is None:
            entry = get_controller(spec.controller)
            law = entry.make(**spec_gains(spec))
            if kernel_key(law) is None:  # per-run kernels carry state: never share
                return BatchRun(plant, nominal, law, setup.disturbance, spec.controller,
                                scen.describe(), _noise_seed(spec), config=cfg), scen
            self.laws[lkey] = law
        return BatchRun(plant, nominal, law, setup.disturbance, spec.controller,
                        scen.describe(), _noise_seed(spec), config=cfg), scen


def _lean(model: mujoco.MjModel) -> mujoco.MjModel:
    """``model`` (built without geoms) with the constraint stage off when it could never
    have a constraint (no joint limits, no friction loss, no collidable geoms, no
    equalities): stepping, ``M`` and ``qfrc_bias`` are the same bit for bit (tested), and a
    step or forward pass is ~10-20 % cheaper. Edits ``model`` in place and returns it."""
    if not np.any(model.jnt_limited) and not np.any(model.dof_frictionloss) \
            and not np.any(model.geom_contype | model.geom_conaffinity) and model.neq == 0:
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    return model


def batch_inputs(specs: Sequence[Any]) -> tuple[RunConfig, list[BatchRun]]:
    """The :class:`~pumactl.config.RunConfig` and :class:`BatchRun` list of sweep specs that
    share one batch (for :func:`simulate_batch`, e.g. with ``keep`` for full logs).

    Each run carries its own config (:attr:`~pumactl.sim.lockstep.BatchRun.config`: its
    move, duration and hold); the returned config is ``specs[0]``'s.

    Raises:
        ValueError: no specs, or specs that cannot share a batch (says which field of which
            spec differs: ``hardware`` or ``dt_s``).
    """
    specs = _checked(specs)
    for i, s in enumerate(specs):
        for name, a, b in zip(_GROUP_FIELDS, _group_key(s), _group_key(specs[0]),
                              strict=True):
            if a != b:
                raise ValueError(f"specs cannot share a batch: specs[{i}] has {name} = {a}, "
                                 f"specs[0] {b} (run_batch splits them into batches)")
    cache = _InputCache()
    configs = _Configs()
    return configs.of(specs[0]), [cache.inputs(s, configs.of(s))[0] for s in specs]


class _Configs:
    """The :class:`~pumactl.config.RunConfig` of each spec, one per distinct timing, move and
    hardware profile (the same object for equal specs, so their runs share a reference)."""

    def __init__(self) -> None:
        self._by_key: dict[tuple, RunConfig] = {}

    def of(self, spec: Any) -> RunConfig:
        key = (spec.duration_s, spec.hold_s, spec.dt_s, spec.hardware, spec.move)
        cfg = self._by_key.get(key)
        if cfg is None:
            cfg = self._by_key[key] = _spec_config(spec)
        return cfg


def _spec_config(spec: Any) -> RunConfig:
    ref = spec_reference(spec)  # a move sets the duration (the spec's, checked)
    timing = {"duration_s": spec.duration_s} if ref is None else {"reference": ref}
    return RunConfig(hold_s=spec.hold_s, dt_s=spec.dt_s, control_every=spec_control_every(spec),
                     hardware=spec_hardware(spec), **timing)


def _row(spec: Any, status: str, message: str, metrics: dict | None,
         wall_s: float) -> dict[str, Any]:
    row: dict[str, Any] = {**spec.to_dict(), "key": spec.key(), "status": status,
                           "message": message, "wall_s": wall_s}
    if metrics is not None:
        row.update({k: float(v) for k, v in metrics["overall"].items()})
        for k, per in metrics["metrics"].items():
            row.update({f"{k}_{j}": float(v)
                        for j, v in zip(metrics["joints"], per, strict=True)})
    return {c: row.get(c, math.nan) for c in COLUMNS}


def _run_chunk(specs: list[Any], nthread: int | None, cache: _InputCache,
               progress: Callable[[int, int], None]) -> list[dict[str, Any]]:
    t0 = time.perf_counter()
    configs = _Configs()
    cfg = configs.of(specs[0])
    runs, batched, serial = [], [], []
    for i, spec in enumerate(specs):
        run, _ = cache.inputs(spec, configs.of(spec))
        if has_friction(run.nominal):
            serial.append(i)
        else:
            runs.append(run)
            batched.append(i)
    rows: list[dict[str, Any] | None] = [None] * len(specs)
    if runs:
        outcomes = simulate_batch(runs, cfg, nthread=nthread, progress=progress)
        wall = (time.perf_counter() - t0) / len(runs)
        for i, out in zip(batched, outcomes, strict=True):
            msg = out.message
            if out.law_kernel == LAW_PER_RUN:
                msg = PER_RUN_LAW_NOTE if not msg else f"{PER_RUN_LAW_NOTE}; {msg}"
            rows[i] = _row(specs[i], out.status, msg, out.metrics, wall)
    for i in serial:
        row = run_one(specs[i])
        row["message"] = (SERIAL_FRICTION_NOTE if not row["message"]
                          else f"{SERIAL_FRICTION_NOTE}; {row['message']}")
        rows[i] = row
    return rows  # type: ignore[return-value]


# --------------------------------------------------------------------------------------------
# the sweep's backends


def sweep_backend(todo: list[Any], emit: Callable[[dict[str, Any]], None], nthread: int,
                  bar: Any = None) -> None:
    """``pumactl.sweep``'s ``"batch"`` backend: :func:`run_batch` on ``todo``, each row
    emitted as its batch finishes; ``bar`` (a tqdm bar) shows the running batch's steps and
    the time left in it, from its own step rate (its set-up excluded)."""
    start: dict[str, float] = {"t": 0.0, "done": -1.0, "last": math.inf}

    def progress(done: float, total: int) -> None:
        if bar is None:
            return
        now = time.perf_counter()
        if done < start["last"]:  # a new batch: its steps start now
            start["t"], start["done"] = now, done
        start["last"] = done
        left = ""
        if done > start["done"] and now > start["t"]:
            rate = (done - start["done"]) / (now - start["t"])
            left = f", ~{(total - done) / rate:.0f} s left"
        bar.set_postfix_str(f"batch {100.0 * done / max(total, 1):.0f}%{left}", refresh=True)

    run_batch(todo, nthread=nthread, progress=progress, emit=emit)


def ray_chunks(specs: list[Any], cpus: int) -> list[list[Any]]:
    """Chunks of ``specs`` for Ray tasks: about two per CPU (so that a slow chunk does not
    hold the others up), at most :data:`DEFAULT_MAX_BATCH` each, specs that share a batch
    kept together. A run's row does not depend on its chunk."""
    groups: dict[tuple, list[Any]] = {}
    for s in specs:
        groups.setdefault(_group_key(s), []).append(s)
    size = max(1, min(DEFAULT_MAX_BATCH, math.ceil(len(specs) / max(2 * int(cpus), 1))))
    return [g[a:a + size] for g in groups.values() for a in range(0, len(g), size)]


def run_batch_chunk(specs: list[Any]) -> list[dict[str, Any]]:
    """One Ray task: ``specs`` as one batch on one thread (Ray schedules one CPU each)."""
    return run_batch(specs, nthread=1)
