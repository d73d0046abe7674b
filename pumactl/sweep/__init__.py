"""Parameter sweeps: gain sweeps, payload/disturbance robustness maps, Monte-Carlo runs.

A sweep is a list of :class:`RunSpec` (from :func:`grid`, :func:`random_sample` or by hand)
run by :func:`run_sweep` on one of four backends:

* ``"batch"`` (default): the lockstep loop of :mod:`pumactl.sim.lockstep` in this process, many
  runs per ``mujoco.batch`` call on every core (rows equal the serial ones to round-off:
  ≤ 1e-9 rad on every sample, metrics ≤ 1e-9 relative); rows are written as each batch of
  up to :data:`pumactl.sweep.batched.DEFAULT_MAX_BATCH` runs finishes;
* ``"serial"``: in this process, one run after the other;
* ``"process"``: a local :class:`concurrent.futures.ProcessPoolExecutor`, every core by
  default (``forkserver`` start method where the platform has it, with
  :mod:`pumactl.sim.serial` preloaded in the server, so a worker starts by a cheap fork);
* ``"ray"``: `Ray <https://www.ray.io>`_, a local one (``address=None``) or a cluster
  (``address="auto"`` or ``"ray://host:10001"``); Ray is optional and imported only then
  (``pip install ray``). On a cluster every node needs pumactl installed (or pass a
  ``runtime_env`` through ``ray_init``). Each Ray task is a chunk of specs run as one
  batch (:func:`pumactl.sweep.batched.ray_chunks`), so its rows equal the ``"batch"`` backend's.

A run is deterministic: its result depends only on its :class:`RunSpec` (the ``seed`` drives
the optional band-limited noise disturbance), never on the backend, the worker or the order.

**Results** go to a CSV file, one row per finished run, appended and flushed as each run
finishes (the header is written once). A row holds every spec field, the run's ``key``
(:meth:`RunSpec.key`), its ``status`` (``"ok"`` or ``"diverged"``, with the ``message``),
the wall time ``wall_s`` [s] of the run in its worker, the overall metrics under their
:data:`pumactl.metrics.METRIC_KEYS` names and the per-joint metrics as ``<metric>_j1`` ..
``<metric>_j6`` (units in the names: rad, rad·s, N·m). A diverged run is a row with empty
metrics, not a crash. Floats are written with ``repr`` so they read back bit for bit.

**Resume**: a sweep started on an existing CSV skips the keys already in it; a trailing line
cut short by an interruption is truncated away first, and any other line that is not a row
:func:`run_one` could have written (see :func:`pumactl.sweep.store._check_row`) is moved to
``NAME.csv.rejected`` and its run redone. A lock (``fcntl.flock``, where the platform has
it) stops two sweeps from appending to the same file at once. Pool workers exit when the
sweep that started them dies; SIGTERM raises :class:`~pumactl.sweep.backends.SweepTerminated`
after the pool is shut down.

**Ray clusters are trusted**: rows come back as pickles, and unpickling runs code; join
only clusters you control.

**Scenario of a run** (what :func:`simulation_inputs` builds):

* the plant carries ``payload_kg`` as a point mass at the paper's ``[0, 0, 0.1]`` m in the
  link-6 frame (none when 0);
* the plant gets the constant joint torque ``disturbance_scale / 0.1 · tau_d``, with
  ``tau_d`` = :data:`pumactl.params.PAPER_DISTURBANCE_NM`, the paper's disturbance, which is
  10 % of the paper's move's peak torque per joint; so ``disturbance_scale`` is the
  disturbance as a fraction of the peak torque (0.1: the paper's);
* ``noise_scale`` adds seeded 5 Hz band-limited Gaussian noise whose RMS per joint is
  ``noise_scale / 0.1 · |tau_d|`` (seed: the run's ``seed``);
* the *nominal* model (the controller's) has every link's mass and inertia scaled by
  ``1 + mass_error``, the plant never; the rotor inertia (``armature``) is not scaled;
* the controller's default gains (``Kp``, ``Kv``, and ``Ki`` for ``pid``; for ``flc`` the
  slopes ``kp``, ``kv`` its surface is matched to) are multiplied by ``gain_scale``.

The subpackage: :mod:`~pumactl.sweep.spec` (what a run is), :mod:`~pumactl.sweep.runs`
(building and running one), :mod:`~pumactl.sweep.store` (the results table),
:mod:`~pumactl.sweep.backends` (where runs execute; :func:`run_sweep`) and
:mod:`~pumactl.sweep.heatmaps`.
"""

from __future__ import annotations

from pumactl import params  # noqa: F401  (re-exported: sweep.params)
from pumactl.sweep.backends import BACKENDS, SweepTable, run_sweep
from pumactl.sweep.heatmaps import (
    heatmap,
    heatmap_path,
    scatter_path,
    write_heatmaps,
    write_scatters,
)
from pumactl.sweep.runs import (  # noqa: F401
    check_laws,
    disturbance_amplitude,
    run_one,
    simulation_inputs,
    spec_hardware,
    spec_nominal,
    spec_reference,
    spec_scenario,
)
from pumactl.sweep.spec import (  # noqa: F401
    COLUMNS,
    DISTURBANCE_KINDS,
    DT_S,
    MAX_RANDOM_SAMPLES,
    NOISE_BANDWIDTH_HZ,
    PAPER_DISTURBANCE_SCALE,
    RANGES,
    SAMPLE_FIELDS,
    SEED_MAX,
    SINE_FREQUENCY_HZ,
    SPEC_FIELDS,
    RunSpec,
    grid,
    hardware_field,
    params_field,
    random_sample,
)
from pumactl.sweep.store import ResultsWriter, read_results  # noqa: F401

__all__ = [
    "BACKENDS", "COLUMNS", "RANGES", "SAMPLE_FIELDS", "RunSpec", "SweepTable", "grid",
    "heatmap",
    "heatmap_path",
    "check_laws", "random_sample", "read_results", "run_one", "run_sweep", "simulation_inputs",
    "write_heatmaps", "write_scatters", "scatter_path",
]
