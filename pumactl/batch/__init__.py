"""N closed-loop runs in lockstep on ``mujoco.batch``: sweeps, tuning and studies in bulk.

Two modules: :mod:`pumactl.batch.engine` (the lockstep engine, :func:`simulate_batch`) and
:mod:`pumactl.batch.specs` (sweep specs in, rows out: :func:`run_batch`, the sweep's
``"batch"`` and Ray backends).

:func:`simulate_batch` runs many closed loops of one timing (:class:`~pumactl.config.RunConfig`)
side by side, one physics step of all of them per Python iteration:

* the **plants** are :class:`mujoco.batch.Batch` simulations, each on its own model
  (``set_models``: payload, friction), one batch per model layout (a payload adds a body);
  their state is stepped on MuJoCo's thread pool, bit-identical to one ``MjData`` per run;
* the **nominal** models (the controllers', e.g. with a mass error) are a second batch that
  only ever sees the plants' ``qpos``/``qvel`` (or their measured versions): after
  ``forward(stage=mjSTAGE_VEL)`` it holds ``M(q)`` (sparse lower triangle: ``M_rownnz``,
  ``M_rowadr``, ``M_colind``, made dense as ``mj_fullM`` does) and ``qfrc_bias(q, qd)``, and
  the computed torque is ``tau = M·(qdd_d + u) + qfrc_bias`` per run — algebraically what
  ``mj_inverse`` returns for a nominal model without damping or friction loss, so a batched
  run equals the serial :func:`~pumactl.simulate.simulate` up to round-off (tested: ≤ 1e-9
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
  other law runs per run through its ``kernel`` (slower; its outcome says so);
* the **hardware** profile (shared by the batch) goes through the same
  :class:`~pumactl.hardware.Sensor` and :class:`~pumactl.hardware.TorquePath` as the serial
  loop, on ``(N, 6)`` arrays (the profile's noise seed for every run, as serially);
* the **metrics** stream: error sums, maxima and the trapezoidal IAE are accumulated per
  block of :data:`~pumactl.simulate.CHECK_EVERY` steps, so no ``(steps, N, 6)`` state log is
  kept; only the applied torque log is (the torque chatter is a zero-phase filter over the
  whole signal), ``8·(steps+1)·6`` bytes per run (288 kB for 6 s at 1 kHz). The keys and
  definitions are those of :mod:`pumactl.metrics` (agreement ≤ 1e-9 relative, tested).
  Full logs (a :class:`~pumactl.simulate.SimResult`) only for the runs asked for (``keep``).

A run that diverges (non-finite state or a MuJoCo warning, checked every
:data:`~pumactl.simulate.CHECK_EVERY` steps as serially) is marked ``"diverged"`` with the
time, joint and state in its message and stops being stepped; the others go on unchanged.

:func:`run_batch` is the sweep's entry point: :class:`~pumactl.sweep.RunSpec` in, rows with
the columns of :func:`pumactl.sweep.run_one` out, in the order given. Specs that cannot share
a batch (different duration, hold or hardware profile) are split into separate batches
automatically (never mixed); a batch holds at most ``max_batch`` runs. A spec whose nominal
model has friction runs on the serial engine (``mj_inverse``'s friction loss is a soft
constraint that ``qfrc_bias`` lacks) and its row's ``message`` says so.
"""

from pumactl.batch.engine import (
    ENGINE_BATCH,
    ENGINE_PER_RUN_LAW,
    BatchOutcome,
    BatchRun,
    simulate_batch,
)
from pumactl.batch.specs import (
    DEFAULT_MAX_BATCH,
    PER_RUN_LAW_NOTE,
    SERIAL_FRICTION_NOTE,
    batch_inputs,
    ray_chunks,
    run_batch,
    run_batch_chunk,
    sweep_backend,
)

__all__ = [
    "DEFAULT_MAX_BATCH", "ENGINE_BATCH", "ENGINE_PER_RUN_LAW", "PER_RUN_LAW_NOTE",
    "SERIAL_FRICTION_NOTE", "BatchOutcome", "BatchRun", "batch_inputs", "ray_chunks",
    "run_batch", "run_batch_chunk", "simulate_batch", "sweep_backend",
]
