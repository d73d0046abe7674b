"""The CPU time of each batched torque law's ``torque`` call alone: what a law adds to a
lockstep step, without MuJoCo's step or the machine's other load in the figure.

Usage::

    .venv/bin/python scripts/perf_batched_forms.py [N] [LAW,LAW,...]

For each law (default: every law of ``pumactl perf``'s ``batch_<law>`` figures, and
``adaptive_ctc``), its batched form on ``N`` runs (default 32: one part of ``perf``'s 64-run
batch, which is stepped as two parts) of the law's default gains, at one state of the
paper's move near its start (``q`` 0.1 s in, ``q̇`` its reference velocity, a small tracking
error) on the nominal model; prints the minimum over 9 rounds of 100 calls of the CPU time
[µs] per call (every quantity the form asks the batch for is computed afresh each call, as at
every control step) and per run. Two parts of 32 take the GIL in turn, so on two cores a
form's call adds about ``2 × per call / 64`` µs to ``batch_<law>`` per robot-step.
"""

from __future__ import annotations

import sys
import time

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from pumactl.config import RunConfig
from pumactl.controllers.batched_laws import builtin_form
from pumactl.controllers.nominal_batch import BATCH_FIELDS, NominalBatch
from pumactl.controllers.registry import make_law
from pumactl.controllers.torque import Reference
from pumactl.sim.setup import reference_of
from pumactl.sweep.runs import spec_nominal
from pumactl.sweep.spec import RunSpec

LAWS = ("smc", "pdg", "pbc", "dob", "osc", "cpd", "adaptive", "adaptive_ctc")


def main(argv: list[str]) -> int:
    try:
        n = int(argv[0]) if argv else 32
        if n < 1:
            raise ValueError
    except ValueError:
        print(f"N must be an integer >= 1, got {argv[0]!r}", file=sys.stderr)
        return 2
    laws = argv[1].split(",") if len(argv) > 1 else list(LAWS)
    model = spec_nominal(RunSpec(), visual=False)
    cfg = RunConfig()
    q_d, qd_d, qdd_d, _, _ = reference_of(cfg, cfg.time_s, with_qdd=True)
    k = 100                                                   # 0.1 s into the move
    q = np.tile(q_d[k] - 1e-3, (n, 1))
    qd = np.tile(qd_d[k], (n, 1))
    sims = mjbatch.Batch(model, n, 1)
    sims.set_models(model)
    bound = {name: sims.bind(name) for name in BATCH_FIELDS}
    sims.bind("qpos")[...] = q
    sims.bind("qvel")[...] = qd
    sims.forward(None, int(mujoco.mjtStage.mjSTAGE_VEL))
    data = mujoco.MjData(model)                               # M and the bias of the state
    data.qpos[:], data.qvel[:] = q[0], qd[0]
    mujoco.mj_forward(model, data)
    full = np.empty((6, 6))
    mujoco.mj_fullM(model, data, full)
    m3 = np.tile(full, (n, 1, 1))
    bias = np.tile(data.qfrc_bias, (n, 1))
    ref = Reference(q_d[k], qd_d[k], qdd_d[k], float(cfg.time_s[k]))
    for name in laws:
        try:
            batch = [make_law(name) for _ in range(n)]
        except ValueError as exc:
            print(f"LAW {name!r}: {exc}", file=sys.stderr)
            return 2
        hit = builtin_form(batch[0])
        if hit is None:
            print(f"LAW {name!r} has no built-in batched form (a torque law of "
                  f"{', '.join(LAWS)} was expected)", file=sys.stderr)
            return 2
        nb = NominalBatch([model] * n, cfg.ctrl_dt_s, m3, bias, lambda f: bound[f],
                          np.zeros((n, 6)))
        form = hit[1](batch, nb)
        out = np.empty((n, 6))
        best = float("inf")
        for _ in range(9):
            c0 = time.process_time()
            for _ in range(100):
                nb.begin(q, qd)
                form.torque(ref.t, q, qd, ref, nb, out)
            best = min(best, (time.process_time() - c0) / 100 * 1e6)
        print(f"{name:13s} {best:8.1f} µs per call ({best / n:6.2f} per run), N = {n}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
