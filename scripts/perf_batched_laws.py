"""Each torque law on its batched form against the same law per run, and PD-CTC alongside.

Usage::

    .venv/bin/python scripts/perf_batched_laws.py [ROUNDS]

For each law, ``run_batch`` on 64 specs of the nominal scenario (default gains, 1000 steps),
once with the built-in batched forms (:data:`pumactl.controllers.batched_laws.BUILTIN_FORMS`)
and once without them (every torque law per run, as before issue 27), interleaved in one
process; prints the medians over ``ROUNDS`` (default 1) of the wall and CPU time per
robot-step [µs] and their ratio to batched PD-CTC. The numbers are the same either way
(``tests/test_batched_laws.py``); only the time differs.
"""

from __future__ import annotations

import statistics
import sys
import time

import pumactl.controllers.batched_laws as forms
from pumactl.sweep import RunSpec
from pumactl.sweep.batched import run_batch

LAWS = ("pd", "pdg", "smc", "osc", "cpd", "pbc", "dob", "adaptive", "adaptive_ctc")
N_RUNS, STEPS = 64, 1000


def main(argv: list[str]) -> int:
    try:
        rounds = int(argv[0]) if argv else 1
        if rounds < 1:
            raise ValueError
    except ValueError:
        print(f"ROUNDS must be an integer >= 1, got {argv[0]!r}", file=sys.stderr)
        return 2
    hold = (STEPS // 6) * 0.001
    spec = RunSpec("pd", duration_s=round(STEPS * 0.001 - hold, 9), hold_s=hold)
    builtin = dict(forms.BUILTIN_FORMS)
    run_batch([spec] * 8)  # imports and first-call caches
    res: dict[tuple[str, str], list[tuple[float, float]]] = {}
    try:
        for _ in range(rounds):
            for mode in ("batched", "per-run"):
                forms.BUILTIN_FORMS.clear()
                if mode == "batched":
                    forms.BUILTIN_FORMS.update(builtin)
                for law in LAWS:
                    if law == "pd" and mode == "per-run":
                        continue
                    specs = [RunSpec(law, duration_s=spec.duration_s, hold_s=hold)] * N_RUNS
                    t0, c0 = time.perf_counter(), time.process_time()
                    rows = run_batch(specs)
                    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                    if any(r["status"] != "ok" for r in rows):
                        raise RuntimeError(f"{law}: {rows[0]['message']}")
                    per = 1e6 / (N_RUNS * STEPS)
                    res.setdefault((law, mode), []).append((wall * per, cpu * per))
    finally:
        forms.BUILTIN_FORMS.clear()
        forms.BUILTIN_FORMS.update(builtin)
    pd_wall = statistics.median(w for w, _ in res[("pd", "batched")])
    pd_cpu = statistics.median(c for _, c in res[("pd", "batched")])
    for (law, mode), v in res.items():
        wall = statistics.median(w for w, _ in v)
        cpu = statistics.median(c for _, c in v)
        print(f"{law:9s} {mode:8s} wall {wall:8.2f} µs ({wall / pd_wall:5.2f} × pd)  "
              f"cpu {cpu:8.2f} µs ({cpu / pd_cpu:5.2f} × pd)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
