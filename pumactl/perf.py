"""Benchmarks of the step loop, the fuzzy engines and rendering, measured side by side.

:func:`run_perf` times, in one process,

* ``floor_step``: a bare ``mj_step`` loop on the plant with a constant ``ctrl`` [µs/step];
* ``floor_ctc``: ``mj_step`` on the plant plus ``mj_inverse`` on a separate nominal model
  every step (plant ``qpos``/``qvel`` copied into the nominal data, ``qacc`` set from the
  reference, ``qfrc_inverse`` copied into ``ctrl``), written with the cheapest NumPy calls
  known (the same strided ``(qpos, qvel)`` copy the library uses): the least any
  computed-torque loop in Python can cost [µs/step];
* ``pd_ctc``, ``pid_ctc``, ``flc``: :func:`pumactl.simulate.simulate` with each controller on
  the nominal scenario (default: the 5 s move + 1 s hold at 1 kHz = 6000 steps). The
  headline figure is wall time / steps [µs/step] and *includes* the setup (two model
  compilations, the reference, the controller) and the result's assembly; the steady-state
  loop cost (from the times ``simulate`` reports progress at, 500 steps in to the last
  500-step mark) and the overhead outside it [ms] are reported separately;
* ``flc_engine``: :meth:`FuzzyEngine.evaluate` alone [µs per six-joint call];
* ``flc_skfuzzy``: :meth:`SkfuzzyEngine.evaluate` (scikit-fuzzy's
  ``ControlSystemSimulation.compute()`` as shipped, no memoisation) for the same six joints,
  a short run whose call count is reported (``flc_skfuzzy_calls``) [µs per six-joint call,
  i.e. per control step];
* ``render``: 640×480 off-screen frames of the scene (shadows on) through
  :func:`pumactl.render.render_frames` on a short log [frames/s, steady state: the first
  frame, which carries the OpenGL context set-up, is left out]; ``None`` with the reason
  when rendering is unavailable;
* real-time factors: simulated seconds / wall seconds of each controller run;
* ``batch_pd``, ``batch_pid``, ``batch_flc``: :func:`pumactl.sweep.batched.run_batch` on
  :data:`BATCH_N` sweep specs of the nominal scenario (:data:`BATCH_STEPS` steps each), every
  core, rows with metrics included [µs per robot-step: wall time / (N · steps)];
* ``pool_pd``, ``pool_flc``: the same specs through :func:`pumactl.sweep.run_one` on a
  process pool of every core, started before the timing (the sweep's ``"process"``
  backend) [µs per robot-step, same definition];
* ``batch_<law>`` for the torque laws of :data:`TORQUE_LAWS` (``batch_smc``, ...) and
  ``batch_pd_64``: ``run_batch`` on :data:`TORQUE_BATCH_N` specs of the nominal scenario
  (the laws' default gains), each law on its batched form
  (:mod:`pumactl.controllers.batched_laws`) [µs per robot-step]; the ratio
  ``batch_<law>/batch_pd`` is ``batch_<law>`` over ``batch_pd_64`` (batched PD-CTC in a
  batch of the same size).

The batch and pool variants run in the first :data:`BATCH_REPEATS` rounds only (each takes
seconds; quick: one round of :data:`QUICK_BATCH_N` runs).

Each figure is the median over ``repeats`` rounds; in every round each variant runs once,
round-robin (the starting variant rotates from round to round), so machine noise hits all
of them alike. Ratios are ratios of those medians. The machine (CPU, cores, versions, load
average at start and end) is recorded with the numbers.

``mujoco.rollout`` (MuJoCo's batched C rollout) is not used: it rolls out *open-loop*
control sequences, so no feedback controller fits in its loop.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import statistics
import sys
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import mujoco
import numpy as np

from pumactl import params
from pumactl._validate import short_repr
from pumactl.config import DEFAULT_DT_S, DEFAULT_DURATION_S, DEFAULT_HOLD_S
from pumactl.controllers.batched_laws import task_kernel_error
from pumactl.controllers.ctc import pd_step_error
from pumactl.controllers.fuzzy import PAPER_RULE_TABLE, FuzzyEngine, SkfuzzyEngine
from pumactl.controllers.fuzzy.engine import resolve_backend
from pumactl.io import atomic_write_bytes
from pumactl.model import load_model, state_of
from pumactl.provenance import cpu_name, usable_cores
from pumactl.sim.lockstep import MIN_PART_RUNS, PARTS
from pumactl.sim.serial import simulate
from pumactl.sim.setup import reference
from pumactl.sweep import RunSpec, run_one
from pumactl.sweep.backends import pool_context, worker_init
from pumactl.sweep.batched import run_batch

DEFAULT_REPEATS = 9
"""Round-robin rounds of the full run."""
QUICK_REPEATS = 3
"""Round-robin rounds with ``quick=True``."""
DEFAULT_STEPS = round((DEFAULT_DURATION_S + DEFAULT_HOLD_S) / DEFAULT_DT_S)
"""Physics steps per timed run: the 5 s move + 1 s hold at 1 kHz."""
MIN_STEPS = 1000
"""Fewest steps per run (the steady-state cost needs two 500-step progress marks)."""
DT_S = DEFAULT_DT_S
"""Physics time step [s]."""
ENGINE_CALLS = 2000
"""``FuzzyEngine.evaluate`` calls per round (500 with ``quick=True``)."""
SKFUZZY_CALLS = 20
"""Timed ``SkfuzzyEngine.evaluate`` calls in all (:data:`QUICK_SKFUZZY_CALLS` with
``quick=True``), spread over rounds."""
QUICK_SKFUZZY_CALLS = 3
"""Timed ``SkfuzzyEngine.evaluate`` calls with ``quick=True`` (each ~0.8 s: the reference
engine is kept only to show what the vectorised one saves)."""
RENDER_LOG_S = 0.5
"""Length of the rendered log [s] per round (0.2 s with ``quick=True``); 30 frames/s."""
RENDER_WIDTH, RENDER_HEIGHT = 640, 480
BATCH_N = 256
"""Runs per batch (and per pool sweep) of the ``batch_*`` and ``pool_*`` figures."""
QUICK_BATCH_N = 16
"""Runs per batch with ``quick=True``."""
BATCH_STEPS = 1000
"""Physics steps per run of the batch and pool figures (a 0.834 s move + 0.166 s hold)."""
BATCH_REPEATS = 5
"""Rounds that include the batch and pool figures (1 with ``quick=True``). Five, not three:
a batch of 256 runs varies by ±25 % from round to round on a 2-core machine (two Python
threads and MuJoCo share the cores), and a median of three still flipped its target."""

CONTROLLERS: tuple[tuple[str, str], ...] = (("pd_ctc", "pd"), ("pid_ctc", "pid"),
                                            ("flc", "flc"))
"""Report name and :func:`simulate` controller name of each timed controller."""

BATCH_VARIANTS: tuple[tuple[str, str], ...] = (
    ("batch_pd", "pd"), ("batch_pid", "pid"), ("batch_flc", "flc"), ("pool_pd", "pd"),
    ("pool_flc", "flc"))
"""Report name and controller of each batch and pool figure."""
TORQUE_BATCH_N = 64
"""Runs per batch of the ``batch_<law>`` and ``batch_pd_64`` figures (16 with ``quick``)."""
TORQUE_LAWS: tuple[tuple[str, float], ...] = (
    ("smc", 1.2), ("pdg", 1.2), ("pbc", 2.0), ("dob", 2.0), ("osc", 2.0), ("cpd", 2.0),
    ("adaptive", 4.0))
"""The torque laws timed on their batched form and the target of each
``batch_<law>/batch_pd`` ratio."""
TORQUE_VARIANTS: tuple[tuple[str, str], ...] = (
    ("batch_pd_64", "pd"), *((f"batch_{law}", law) for law, _ in TORQUE_LAWS))
"""Report name and controller of each batched torque-law figure."""

US_PER_STEP_KEYS: tuple[str, ...] = ("floor_step", "floor_ctc", "pd_ctc", "pid_ctc", "flc",
                                     "flc_engine", "flc_skfuzzy",
                                     *(k for k, _ in BATCH_VARIANTS),
                                     *(k for k, _ in TORQUE_VARIANTS))
"""The keys of ``report["us_per_step"]``, in table order."""

TARGETS: tuple[tuple[str, str, str, float], ...] = (
    ("pd_ctc/floor_ctc", "ratio", "<=", 1.4),
    ("flc/pd_ctc", "ratio", "<=", 2.0),
    ("batch_pd/floor_step", "ratio", "<=", 1.0),
    ("batch_flc/batch_pd", "ratio", "<=", 1.4),
    ("batch_pd/pool_pd", "ratio", "<=", 0.6),
    ("flc_engine_us", "us", "<=", 20.0),
    ("flc_skfuzzy/flc_engine", "ratio", ">=", 1000.0),
    ("realtime_pd_ctc", "rtf", ">=", 50.0),
    ("realtime_pid_ctc", "rtf", ">=", 50.0),
    ("realtime_flc", "rtf", ">=", 25.0),
    *((f"batch_{law}/batch_pd", "ratio", "<=", limit) for law, limit in TORQUE_LAWS),
)
"""``(name, kind, comparison, limit)`` of every target."""

_DESCRIPTIONS = {
    "floor_step": "bare mj_step, constant ctrl",
    "floor_ctc": "mj_step + mj_inverse on a nominal model",
    "pd_ctc": 'simulate("pd"): PD-CTC',
    "pid_ctc": 'simulate("pid"): PID-CTC',
    "flc": 'simulate("flc"): FLC',
    "flc_engine": "FuzzyEngine.evaluate, 6 joints",
    "flc_skfuzzy": "SkfuzzyEngine.evaluate, 6 joints (as shipped)",
    "batch_pd": "run_batch: N PD-CTC runs in lockstep",
    "batch_pid": "run_batch: N PID-CTC runs in lockstep",
    "batch_flc": "run_batch: N FLC runs in lockstep",
    "pool_pd": "process pool: N PD-CTC runs (run_one)",
    "pool_flc": "process pool: N FLC runs (run_one)",
    "batch_pd_64": "run_batch: 64 PD-CTC runs in lockstep",
    **{f"batch_{law}": f"run_batch: 64 {law} runs, batched form" for law, _ in TORQUE_LAWS},
}

Progress = Callable[[int, int], None]


# --------------------------------------------------------------------------- machine

def machine_info() -> dict[str, Any]:
    """The machine and software the numbers were measured on.

    Returns:
        ``cpu`` (model name from ``/proc/cpuinfo``, else :func:`platform.processor`),
        ``logical_cores`` (:func:`os.cpu_count`), ``usable_cores`` (the process's CPU
        affinity), ``python``, ``mujoco``, ``numpy``, ``fuzzy_backend`` (``"c"``: the
        compiled feature kernel, or ``"numpy"``; what every fuzzy law here uses),
        ``task_kernel`` (``"c"``: the batched task-space laws' compiled kernel, or
        ``"numpy"``), ``ctc_step`` (``"c"``: the serial loop's compiled PD-CTC step, or
        ``"numpy"``), ``os`` and ``loadavg`` (1, 5, 15 min; ``None`` where the OS has none).
    """
    return {
        "cpu": cpu_name(),
        "logical_cores": os.cpu_count(),
        "usable_cores": usable_cores(),
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "fuzzy_backend": _fuzzy_backend(),
        "task_kernel": "numpy" if task_kernel_error() else "c",
        "ctc_step": "numpy" if pd_step_error() else "c",
        "os": platform.platform(),
        "loadavg": _loadavg(),
    }


def _fuzzy_backend() -> str:
    return resolve_backend()


def _loadavg() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except (AttributeError, OSError):
        return None


# --------------------------------------------------------------------------- measurements

class _Bench:
    """Everything the timed variants need, built once before the rounds."""

    def __init__(self, steps: int, engine_calls: int, render_log_s: float,
                 batch_n: int = BATCH_N, batch_steps: int = BATCH_STEPS) -> None:
        self.steps = steps
        self.hold_s = (steps // 6) * DT_S
        self.duration_s = (steps - steps // 6) * DT_S
        self.engine_calls = engine_calls
        self.render_log_s = render_log_s
        self.plant = load_model(scene=False)
        self.plant.opt.timestep = DT_S
        self.nominal = load_model(scene=False)
        time_s = np.arange(steps + 1) * DT_S
        _, _, qdd = reference(params.Q_ZERO_RAD, params.Q_GOAL_RAD, self.duration_s, time_s)
        self.qdd_d = np.ascontiguousarray(qdd[:steps])
        # constant ctrl for floor_step: the holding torque at the start pose
        data = mujoco.MjData(self.plant)
        data.qpos[:] = params.Q_ZERO_RAD
        mujoco.mj_forward(self.plant, data)
        self.hold_ctrl = data.qfrc_bias.copy()
        rng = np.random.default_rng(0)
        self.e_in = rng.uniform(-1.2, 1.2, (256, 6))
        self.de_in = rng.uniform(-1.2, 1.2, (256, 6))
        self.engine = FuzzyEngine(PAPER_RULE_TABLE)
        self._skfuzzy_engine_cls = SkfuzzyEngine
        self._skfuzzy: Any = None
        self._skfuzzy_k = 0
        self._render: Any = None
        self.render_error: str | None = None
        self.batch_n = batch_n
        self.batch_steps = batch_steps
        self._pool: Any = None

    # -- many runs: lockstep batch and process pool

    def _specs(self, controller: str, n: int) -> list[Any]:
        hold = (self.batch_steps // 6) * DT_S
        spec = RunSpec(controller, duration_s=round(self.batch_steps * DT_S - hold, 9),
                       hold_s=hold)
        return [spec] * n

    def batch(self, controller: str, n: int | None = None) -> float:
        """µs per robot-step of ``run_batch`` on ``n`` (default ``batch_n``) runs."""
        n = self.batch_n if n is None else n
        specs = self._specs(controller, n)
        t0 = time.perf_counter()
        rows = run_batch(specs)
        wall = time.perf_counter() - t0
        if any(r["status"] != "ok" for r in rows):  # pragma: no cover - a broken engine
            raise RuntimeError(f"batch {controller}: a run failed: {rows[0]['message']}")
        return wall / (n * self.batch_steps) * 1e6

    def pool(self, controller: str, n: int | None = None) -> float:
        """µs per robot-step of ``run_one`` on ``n`` runs over a process pool of every
        core (the pool is started on the first call, outside the timing)."""
        n = self.batch_n if n is None else n
        workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") \
            else (os.cpu_count() or 1)
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=workers,
                                             mp_context=pool_context(None),
                                             initializer=worker_init,
                                             initargs=(os.getpid(),))
            list(self._pool.map(run_one, self._specs(controller, workers)))
        specs = self._specs(controller, n)
        t0 = time.perf_counter()
        rows = list(self._pool.map(run_one, specs, chunksize=max(1, n // (4 * workers))))
        wall = time.perf_counter() - t0
        if any(r["status"] != "ok" for r in rows):  # pragma: no cover
            raise RuntimeError(f"pool {controller}: a run failed: {rows[0]['message']}")
        return wall / (n * self.batch_steps) * 1e6

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    # -- the floors

    def floor_step(self) -> float:
        """µs per bare ``mj_step`` with a constant ``ctrl``."""
        plant, data = self.plant, mujoco.MjData(self.plant)
        data.qpos[:] = params.Q_ZERO_RAD
        data.ctrl[:] = self.hold_ctrl
        step = mujoco.mj_step
        steps = range(self.steps)
        t0 = time.perf_counter()
        for _ in steps:
            step(plant, data)
        return (time.perf_counter() - t0) / self.steps * 1e6

    def floor_ctc(self) -> float:
        """µs per ``mj_step`` + ``mj_inverse`` step with the minimal copies between them."""
        plant, nominal = self.plant, self.nominal
        data, nd = mujoco.MjData(plant), mujoco.MjData(nominal)
        data.qpos[:] = params.Q_ZERO_RAD
        p_state, n_state = state_of(data), state_of(nd)
        ctrl, n_qacc, n_qfrc = data.ctrl, nd.qacc, nd.qfrc_inverse
        step, inverse = mujoco.mj_step, mujoco.mj_inverse
        t0 = time.perf_counter()
        for qdd_row in self.qdd_d:
            n_state[...] = p_state
            n_qacc[...] = qdd_row
            inverse(nominal, nd)
            ctrl[...] = n_qfrc
            step(plant, data)
        return (time.perf_counter() - t0) / self.steps * 1e6

    # -- the library's loop

    def controller(self, name: str) -> dict[str, float]:
        """One ``simulate(name, "nominal")`` run: wall, steady-state and overhead costs."""
        marks: dict[int, float] = {}

        def mark(done: int, total: int) -> None:
            marks.setdefault(done, time.perf_counter())

        t0 = time.perf_counter()
        simulate(name, "nominal", duration_s=self.duration_s, hold_s=self.hold_s, dt_s=DT_S,
                 progress=mark)
        wall = time.perf_counter() - t0
        last = max(m for m in marks if m % 500 == 0)
        steady = (marks[last] - marks[500]) / (last - 500)
        return {"wall_us": wall / self.steps * 1e6, "steady_us": steady * 1e6,
                "overhead_ms": (wall - steady * self.steps) * 1e3, "wall_s": wall}

    # -- the fuzzy engines

    def flc_engine(self) -> float:
        """µs per six-joint ``FuzzyEngine.evaluate`` (random inputs, some out of range)."""
        evaluate, e_in, de_in = self.engine.evaluate, self.e_in, self.de_in
        out = np.empty(6)
        n = len(e_in)
        t0 = time.perf_counter()
        for k in range(self.engine_calls):
            evaluate(e_in[k % n], de_in[k % n], out)
        return (time.perf_counter() - t0) / self.engine_calls * 1e6

    def flc_skfuzzy(self, calls: int) -> list[float]:
        """µs of each of ``calls`` six-joint ``SkfuzzyEngine.evaluate`` calls."""
        if self._skfuzzy is None:
            self._skfuzzy = self._skfuzzy_engine_cls()
            self._skfuzzy_call()  # warm-up, not timed: lazy state inside scikit-fuzzy
        times = []
        for _ in range(calls):
            t0 = time.perf_counter()
            self._skfuzzy_call()
            times.append((time.perf_counter() - t0) * 1e6)
        return times

    def _skfuzzy_call(self) -> None:
        k = self._skfuzzy_k % len(self.e_in)
        self._skfuzzy_k += 1
        with warnings.catch_warnings():
            # scikit-fuzzy 0.5 calls np.maximum with a positional out (deprecated, NumPy 2.4)
            warnings.filterwarnings("ignore", "Passing more than 2 positional",
                                    DeprecationWarning)
            self._skfuzzy.evaluate(self.e_in[k], self.de_in[k], np.empty(6))

    # -- rendering

    def render(self) -> dict[str, float] | None:
        """Frames/s of 640×480 off-screen rendering; ``None`` (reason kept) if unavailable."""
        if self.render_error is not None:
            return None
        try:
            if self._render is None:
                from pumactl.render import render_frames  # needs OpenGL

                log = simulate("pd", "nominal", duration_s=self.render_log_s, hold_s=0.0)
                self._render = (render_frames, load_model(scene=True), log)
            render_frames, model, log = self._render
            marks: list[float] = []
            t0 = time.perf_counter()
            frames = render_frames(model, log.time_s, log.q, q_ref=log.q_d,
                                   width=RENDER_WIDTH, height=RENDER_HEIGHT,
                                   progress=lambda done, total: marks.append(
                                       time.perf_counter()))
            wall = time.perf_counter() - t0
        except Exception as exc:  # no OpenGL here is a result to report, not a crash
            self.render_error = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
            return None
        n = len(frames)
        steady = (n - 1) / (marks[-1] - marks[0]) if n >= 2 and marks[-1] > marks[0] \
            else n / wall
        return {"fps": steady, "fps_with_setup": n / wall, "frames": float(n)}


def _median(values: list[float]) -> float:
    return float(statistics.median(values))


# --------------------------------------------------------------------------- run

def _check_args(quick: Any, repeats: Any, steps: Any, progress: Any) -> tuple[int, int]:
    if not isinstance(quick, (bool, np.bool_)):
        raise ValueError(f"quick must be True or False, got {short_repr(quick)}")
    checked = []
    for name, value, default, low in (
            ("repeats", repeats, QUICK_REPEATS if quick else DEFAULT_REPEATS, 1),
            ("steps", steps, DEFAULT_STEPS, MIN_STEPS)):
        if value is None:
            value = default
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
                or value < low:
            raise ValueError(f"{name} must be an integer >= {low} (or None for {default}), "
                             f"got {short_repr(value)}")
        checked.append(int(value))
    if checked[1] > 10_000_000:
        raise ValueError(f"steps must be <= 10000000, got {checked[1]}")
    if progress is not None and not callable(progress):
        raise ValueError(f"progress must be callable as progress(done, total) or None, got "
                         f"{short_repr(progress)}")
    return checked[0], checked[1]


def run_perf(*, quick: bool = False, repeats: int | None = None, steps: int | None = None,
             progress: Progress | None = None) -> dict[str, Any]:
    """Measure the loop, the engines and rendering side by side (see the module docstring).

    Args:
        quick: fewer rounds (:data:`QUICK_REPEATS`), 500 engine calls per round, 3
            scikit-fuzzy calls, a 0.2 s render log: a smoke run (about 20 s).
        repeats: round-robin rounds, ≥ 1 (default :data:`DEFAULT_REPEATS`, or
            :data:`QUICK_REPEATS` when quick). Each figure is the median over the rounds.
        steps: physics steps per timed run (floors and controllers), ≥ :data:`MIN_STEPS`
            (default 6000). The controller runs move for ``steps − steps // 6`` steps and
            hold for ``steps // 6`` (6000: the 5 s move and 1 s hold) at ``dt = 1 ms``.
        progress: called as ``progress(done, total)`` after each timed item.

    Returns:
        A JSON-ready dict::

            {"machine": {... "loadavg": [1, 5, 15 min], "loadavg_end": [...]},
             "settings": {...},
             "us_per_step": {"floor_step", "floor_ctc", "pd_ctc", "pid_ctc", "flc",
                             "flc_engine", "flc_skfuzzy": µs},
             "steady_us_per_step": {"pd_ctc", "pid_ctc", "flc": µs},
             "overhead_ms": {"pd_ctc", "pid_ctc", "flc": ms outside the steady loop},
             "flc_skfuzzy_calls": n,
             "render_fps": frames/s or None, "render": {..., "error": reason or None},
             "realtime_factor": {"pd_ctc", "pid_ctc", "flc": simulated s / wall s},
             "ratios": {"pd_ctc/floor_ctc", ...}: ratios of the medians,
             "ratios_per_round": {...}: medians of the per-round ratios,
             "targets": {name: {"value", "limit", "op", "met"}},
             "samples": {name: [per-round values]},
             "wall_s": total time of the benchmark}

        ``us_per_step`` of the controllers is wall time / steps including setup; the
        engines' entries are per six-joint call (one control step).

    Raises:
        ValueError: a bad argument (the message names it).
    """
    n_rounds, n_steps = _check_args(quick, repeats, steps, progress)
    t_start = time.perf_counter()
    machine = machine_info()
    engine_calls = 500 if quick else ENGINE_CALLS
    skfuzzy_calls = QUICK_SKFUZZY_CALLS if quick else SKFUZZY_CALLS
    batch_n = QUICK_BATCH_N if quick else BATCH_N
    batch_rounds = 1 if quick else min(BATCH_REPEATS, n_rounds)
    bench = _Bench(n_steps, engine_calls, 0.2 if quick else RENDER_LOG_S, batch_n=batch_n)
    try:
        return _run_rounds(bench, quick, n_rounds, n_steps, batch_rounds, engine_calls,
                           skfuzzy_calls, machine, progress, t_start)
    finally:
        bench.close()


def _run_rounds(bench: _Bench, quick: bool, n_rounds: int, n_steps: int, batch_rounds: int,
                engine_calls: int, skfuzzy_calls: int, machine: dict[str, Any],
                progress: Progress | None, t_start: float) -> dict[str, Any]:
    sk_share = [skfuzzy_calls // n_rounds + (r < skfuzzy_calls % n_rounds)
                for r in range(n_rounds)]
    batch_keys = {k for k, _ in BATCH_VARIANTS} | {k for k, _ in TORQUE_VARIANTS}
    torque_n = min(TORQUE_BATCH_N, bench.batch_n)

    variants: list[tuple[str, Callable[[int], Any]]] = [
        ("floor_step", lambda r: bench.floor_step()),
        ("floor_ctc", lambda r: bench.floor_ctc()),
        *[(key, lambda r, c=name: bench.controller(c)) for key, name in CONTROLLERS],
        ("flc_engine", lambda r: bench.flc_engine()),
        ("flc_skfuzzy", lambda r: bench.flc_skfuzzy(sk_share[r])),
        ("render", lambda r: bench.render()),
        *[(key, lambda r, c=name, k=key: (bench.batch(c) if k.startswith("batch")
                                          else bench.pool(c)))
          for key, name in BATCH_VARIANTS],
        *[(key, lambda r, c=name: bench.batch(c, torque_n)) for key, name in TORQUE_VARIANTS],
    ]
    total = len(variants) + (len(variants) - len(batch_keys)) * n_rounds \
        + len(batch_keys) * batch_rounds
    done = 0

    def tick() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)

    # warm-up: imports, first-call caches, scikit-fuzzy's and OpenGL's lazy set-up
    for name, run in variants:
        gc.collect()
        if name == "flc_skfuzzy":
            bench.flc_skfuzzy(0)
        elif name in batch_keys:  # imports, the pool's start: a few runs (for the batch
            # enough to be split into its concurrent parts, the path the timed rounds take)

            ctrl = dict(BATCH_VARIANTS + TORQUE_VARIANTS)[name]
            if name.startswith("batch"):
                bench.batch(ctrl, min(bench.batch_n, PARTS * MIN_PART_RUNS))
            else:
                bench.pool(ctrl, 4)
        else:
            run(0)
        tick()
    samples: dict[str, list[Any]] = {name: [] for name, _ in variants}
    # what the warm-up left alive (models, scikit-fuzzy's graphs) moved out of the collector's
    # reach: the collection before each figure then sweeps only the garbage since, in ms
    # instead of ~75 ms each
    gc.collect()
    gc.freeze()
    try:
        for r in range(n_rounds):
            this_round = [v for v in variants if r < batch_rounds or v[0] not in batch_keys]
            order = this_round[r % len(this_round):] + this_round[:r % len(this_round)]
            for name, run in order:
                gc.collect()
                result = run(r)
                if name == "flc_skfuzzy":
                    samples[name].extend(result)
                elif result is not None:
                    samples[name].append(result)
                tick()
    finally:
        gc.unfreeze()

    us: dict[str, float] = {
        "floor_step": _median(samples["floor_step"]),
        "floor_ctc": _median(samples["floor_ctc"]),
    }
    steady: dict[str, float] = {}
    overhead: dict[str, float] = {}
    rtf: dict[str, float] = {}
    for key, _ in CONTROLLERS:
        runs = samples[key]
        us[key] = _median([s["wall_us"] for s in runs])
        steady[key] = _median([s["steady_us"] for s in runs])
        overhead[key] = _median([s["overhead_ms"] for s in runs])
        rtf[key] = n_steps * DT_S / _median([s["wall_s"] for s in runs])
    us["flc_engine"] = _median(samples["flc_engine"])
    samples_us = {"floor_step": samples["floor_step"], "floor_ctc": samples["floor_ctc"],
                  **{k: [s["wall_us"] for s in samples[k]] for k, _ in CONTROLLERS}}
    us["flc_skfuzzy"] = _median(samples["flc_skfuzzy"])
    for key, _ in BATCH_VARIANTS + TORQUE_VARIANTS:
        us[key] = _median(samples[key])
        samples_us[key] = samples[key]

    renders = samples["render"]
    render = {
        "fps": _median([s["fps"] for s in renders]) if renders else None,
        "fps_with_setup": _median([s["fps_with_setup"] for s in renders]) if renders
        else None,
        "frames_per_round": int(renders[0]["frames"]) if renders else None,
        "width": RENDER_WIDTH, "height": RENDER_HEIGHT, "shadows": True,
        "rounds": len(renders), "error": bench.render_error,
    }
    ratios = {
        "pd_ctc/floor_ctc": us["pd_ctc"] / us["floor_ctc"],
        "pid_ctc/floor_ctc": us["pid_ctc"] / us["floor_ctc"],
        "flc/floor_ctc": us["flc"] / us["floor_ctc"],
        "flc/pd_ctc": us["flc"] / us["pd_ctc"],
        "floor_ctc/floor_step": us["floor_ctc"] / us["floor_step"],
        "flc_skfuzzy/flc_engine": us["flc_skfuzzy"] / us["flc_engine"],
        "steady pd_ctc/floor_ctc": steady["pd_ctc"] / us["floor_ctc"],
        "steady flc/pd_ctc": steady["flc"] / steady["pd_ctc"],
        "batch_pd/floor_step": us["batch_pd"] / us["floor_step"],
        "batch_flc/batch_pd": us["batch_flc"] / us["batch_pd"],
        "batch_pd/pool_pd": us["batch_pd"] / us["pool_pd"],
        "batch_flc/pool_flc": us["batch_flc"] / us["pool_flc"],
        "pd_ctc/batch_pd": us["pd_ctc"] / us["batch_pd"],
        **{f"batch_{law}/batch_pd": us[f"batch_{law}"] / us["batch_pd_64"]
           for law, _ in TORQUE_LAWS},
    }
    values = {
        "pd_ctc/floor_ctc": ratios["pd_ctc/floor_ctc"],
        "flc/pd_ctc": ratios["flc/pd_ctc"],
        "flc_engine_us": us["flc_engine"],
        "flc_skfuzzy/flc_engine": ratios["flc_skfuzzy/flc_engine"],
        "realtime_pd_ctc": rtf["pd_ctc"],
        "realtime_pid_ctc": rtf["pid_ctc"],
        "realtime_flc": rtf["flc"],
        "batch_pd/floor_step": ratios["batch_pd/floor_step"],
        "batch_flc/batch_pd": ratios["batch_flc/batch_pd"],
        "batch_pd/pool_pd": ratios["batch_pd/pool_pd"],
        **{f"batch_{law}/batch_pd": ratios[f"batch_{law}/batch_pd"] for law, _ in TORQUE_LAWS},
    }
    per_round = {  # the same ratios from variants run within one round (paired samples)
        f"{a}/{b}": _median([x / y for x, y in zip(samples_us[a], samples_us[b], strict=True)])
        for a, b in (("pd_ctc", "floor_ctc"), ("pid_ctc", "floor_ctc"), ("flc", "floor_ctc"),
                     ("flc", "pd_ctc"), ("floor_ctc", "floor_step"))
    }
    per_round.update({  # batch rounds: paired within the rounds that ran them
        f"{a}/{b}": _median([x / y for x, y in zip(samples_us[a], samples_us[b][:batch_rounds],
                                                   strict=False)])
        for a, b in (("batch_pd", "floor_step"), ("batch_flc", "batch_pd"),
                     ("batch_pd", "pool_pd"))
    })
    per_round.update({
        f"batch_{law}/batch_pd": _median([x / y for x, y in zip(
            samples_us[f"batch_{law}"], samples_us["batch_pd_64"], strict=False)])
        for law, _ in TORQUE_LAWS})
    targets = {}
    for name, _, op, limit in TARGETS:
        value = values[name]
        met = value <= limit if op == "<=" else value >= limit
        targets[name] = {"value": value, "limit": limit, "op": op,
                         "met": bool(met and math.isfinite(value))}
    machine["loadavg_end"] = _loadavg()
    return {
        "machine": machine,
        "settings": {
            "quick": bool(quick), "repeats": n_rounds, "steps": n_steps, "dt_s": DT_S,
            "controller_run_s": [bench.duration_s, bench.hold_s], "scenario": "nominal",
            "engine_calls_per_round": engine_calls, "render_log_s": bench.render_log_s,
            "statistic": "median over round-robin rounds; ratios of medians",
            "batch_n": bench.batch_n, "batch_steps": bench.batch_steps,
            "batch_rounds": batch_rounds, "torque_batch_n": torque_n,
        },
        "batch_n": bench.batch_n,
        "us_per_step": us,
        "steady_us_per_step": steady,
        "overhead_ms": overhead,
        "flc_skfuzzy_calls": len(samples["flc_skfuzzy"]),
        "render_fps": render["fps"],
        "render": render,
        "realtime_factor": rtf,
        "ratios": ratios,
        "ratios_per_round": per_round,
        "targets": targets,
        "samples": {
            **samples_us,
            **{f"{k} steady": [s["steady_us"] for s in samples[k]] for k, _ in CONTROLLERS},
            "flc_engine": samples["flc_engine"], "flc_skfuzzy": samples["flc_skfuzzy"],
            "render_fps": [s["fps"] for s in renders],
        },
        "wall_s": time.perf_counter() - t_start,
    }


# --------------------------------------------------------------------------- table

def _num(x: float | None, digits: int = 2) -> str:
    if x is None:
        return "n/a"
    if abs(x) >= 1e5:
        return f"{x:,.0f}"
    return f"{x:.{digits}f}"


def format_table(report: dict[str, Any]) -> str:
    """A readable table of a :func:`run_perf` report: every number, ratio and target.

    Args:
        report: the dict :func:`run_perf` returned (or the same read back from JSON).

    Returns:
        Multi-line text: machine line, settings, µs per step (median, min, max over the
        rounds), steady-state costs, render rate, real-time factors, ratios, and each
        target marked ``met`` or ``NOT met``.

    Raises:
        ValueError: ``report`` is not such a dict.
    """
    need = ("machine", "us_per_step", "realtime_factor", "ratios", "targets")
    if not isinstance(report, dict) or any(k not in report for k in need):
        raise ValueError(f"report must be the dict run_perf returned (keys {need}), got "
                         f"{short_repr(report)}")
    m = report["machine"]
    s = report.get("settings", {})
    us = report["us_per_step"]
    samples = report.get("samples", {})
    load0, load1 = m.get("loadavg"), m.get("loadavg_end")
    lines = [
        f"machine: {m.get('cpu')} | {m.get('logical_cores')} logical cores "
        f"({m.get('usable_cores')} usable) | {m.get('os')} | {m.get('python')} | "
        f"MuJoCo {m.get('mujoco')} | NumPy {m.get('numpy')} | fuzzy engine "
        f"{m.get('fuzzy_backend', 'n/a')} | task-space kernel "
        f"{m.get('task_kernel', 'n/a')} | PD-CTC step {m.get('ctc_step', 'n/a')} | "
        f"load average "
        f"{'/'.join(map(str, load0)) if load0 else 'n/a'} at start, "
        f"{'/'.join(map(str, load1)) if load1 else 'n/a'} at end",
    ]
    if s:
        lines.append(
            f"settings: {s.get('repeats')} round-robin rounds, median; {s.get('steps')} "
            f"physics steps per run at {s.get('dt_s', DT_S) * 1e3:g} ms "
            f"({s['controller_run_s'][0]:g} s move + {s['controller_run_s'][1]:g} s hold, "
            f"{s.get('scenario')} scenario); {s.get('engine_calls_per_round')} engine "
            f"calls per round; {report.get('flc_skfuzzy_calls')} scikit-fuzzy calls"
            + ("; quick" if s.get("quick") else ""))
    lines += ["", f"{'µs per step':<13} {'what':<46} {'median':>11} {'min':>11} "
                  f"{'max':>11}"]
    for key in US_PER_STEP_KEYS:
        vals = samples.get(key) or [us[key]]
        note = _DESCRIPTIONS[key]
        if key == "flc_skfuzzy":
            note += f", {report.get('flc_skfuzzy_calls')} calls"
        lines.append(f"{key:<13} {note:<46} {_num(us[key]):>11} {_num(min(vals)):>11} "
                     f"{_num(max(vals)):>11}")
    lines.append("  (pd_ctc, pid_ctc, flc: wall time / steps, setup included; "
                 "engines: per six-joint call = one control step;")
    lines.append(f"   batch_*, pool_*: wall time / (N · steps), N = {report.get('batch_n')}, "
                 f"{s.get('batch_steps')} steps per run, every core, "
                 f"{s.get('batch_rounds')} round(s), setup and metrics included;")
    lines.append(f"   batch_pd_64 and batch_<law>: the same with N = "
                 f"{s.get('torque_batch_n', TORQUE_BATCH_N)}; batch_<law>/batch_pd is "
                 "batch_<law> / batch_pd_64)")
    steady = report.get("steady_us_per_step", {})
    overhead = report.get("overhead_ms", {})
    if steady:
        lines += ["", "steady state (500 steps in to the last 500-step mark) and overhead "
                      "outside that loop (setup + result):"]
        for key in steady:
            lines.append(f"  {key:<9} {_num(steady[key]):>7} µs/step   overhead "
                         f"{_num(overhead.get(key)):>6} ms")
    render = report.get("render", {})
    fps = report.get("render_fps")
    lines.append("")
    if fps is None:
        lines.append(f"render: n/a ({render.get('error') or 'not measured'})")
    else:
        lines.append(
            f"render: {_num(fps, 1)} frames/s at {render.get('width')}x{render.get('height')}"
            f" (shadows, steady state; {_num(render.get('fps_with_setup'), 1)} with the "
            f"OpenGL set-up; {render.get('frames_per_round')} frames x "
            f"{render.get('rounds')} rounds)")
    rtf = report["realtime_factor"]
    lines.append("real-time factor (simulated s / wall s): " + ", ".join(
        f"{k} {_num(v, 1)}x" for k, v in rtf.items()))
    per_round = report.get("ratios_per_round", {})
    lines += ["", f"ratios {'':<20} {'of medians':>12} {'per round':>12}  (median of the ratios of "
                  "samples taken in the same round)"]
    for key, value in report["ratios"].items():
        paired = _num(per_round[key]) if key in per_round else ""
        lines.append(f"  {key:<26} {_num(value):>12} {paired:>12}")
    lines += ["", "targets (the developers' speed goals for this code on a quiet 2-core machine; "
                  "a target NOT met says the code or this machine is slower than they aim for, "
                  "not that a result is wrong — every simulation gives the same numbers at any "
                  "speed):"]
    for key, t in report["targets"].items():
        mark = "met" if t["met"] else "NOT met"
        lines.append(f"  {key:<26} {_num(t['value']):>12} {t.get('op', ''):>2} "
                     f"{_num(t['limit']):<8} {mark}")
    if "wall_s" in report:
        lines.append(f"\n(benchmark wall time {report['wall_s']:.1f} s)")
    return "\n".join(lines)


def show_progress(done: int, total: int) -> None:
    """A one-line ``bench: done/total`` counter on stderr, only when it is a terminal."""
    if sys.stderr.isatty():
        print(f"\rbench: {done}/{total}", end="" if done < total else "\n",
              file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    """``python -m pumactl.perf [--json] [--quick] [--out FILE]`` (see ``scripts/perf.py``).

    Args:
        argv: command-line arguments (default ``sys.argv[1:]``).

    Returns:
        The exit code: 0, or 2 for a bad argument.
    """
    parser = argparse.ArgumentParser(
        prog="bench", description="Time the PUMA 560 step loop, the fuzzy engines and "
        "rendering side by side (medians of round-robin rounds).")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument("--quick", action="store_true", help="a few-second smoke run")
    parser.add_argument("--out", metavar="FILE", help="also write the JSON report to FILE")
    parser.add_argument("--repeats", type=int, default=None, help="round-robin rounds")
    parser.add_argument("--steps", type=int, default=None, help="physics steps per run")
    args = parser.parse_args(argv)

    try:
        report = run_perf(quick=args.quick, repeats=args.repeats, steps=args.steps,
                          progress=show_progress)
    except ValueError as exc:
        print(f"bench: {exc}", file=sys.stderr)
        return 2
    text = json.dumps(report, indent=2)
    if args.out:
        atomic_write_bytes(args.out, (text + "\n").encode())
    print(text if args.json else format_table(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
