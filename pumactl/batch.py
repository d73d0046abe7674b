"""The public API of runs in lockstep: ``from pumactl.batch import simulate_batch, run_batch``.

The code lives in :mod:`pumactl.sim.lockstep` (the lockstep loop, :func:`simulate_batch`:
N closed loops of one physics step, each on its own move, stepped together on
``mujoco.batch``) and
:mod:`pumactl.sweep.batched` (sweep specs in, rows out: :func:`run_batch`, the sweep's
``"batch"`` and Ray backends); this module names what a user calls.
"""

from pumactl.sim.lockstep import (
    LAW_BATCHED,
    LAW_PER_RUN,
    BatchOutcome,
    BatchRun,
    simulate_batch,
)
from pumactl.sweep.batched import (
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
    "DEFAULT_MAX_BATCH", "LAW_BATCHED", "LAW_PER_RUN", "PER_RUN_LAW_NOTE",
    "SERIAL_FRICTION_NOTE", "BatchOutcome", "BatchRun", "batch_inputs", "ray_chunks",
    "run_batch", "run_batch_chunk", "simulate_batch", "sweep_backend",
]
