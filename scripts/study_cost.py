"""The full study's cost model (docs/speed.md, "What the full study costs"): measure, per law,
the seconds per tuning trial and per held-out test run on this machine, then project.

    .venv/bin/python scripts/study_cost.py measure pd pid flc fpid smc_ctc pbc_ctc dob \
        adaptive_ctc >> costs.jsonl    # one JSON line per law, a few minutes each under load
    .venv/bin/python scripts/study_cost.py model costs.jsonl --floor-now 3.71
    .venv/bin/python scripts/study_cost.py batch    # CPU s per run against batch size

``measure``: one thread, as a study's job runs (``workers=1``). A trial's cost is the
marginal cost of the first CMA-ES generation of a ``groups`` tune on ``random:8`` under the
study's constraints (``λ0`` trials, ``8·λ0`` runs in one batch, the ζ of each trial and its
record included; timed between two :meth:`pumactl.ipop.IpopSearch.advance` calls), a test
run's the cost of 64 of the study's held-out scenarios with the default parameters in one
batch. CPU = this process's time (``time.process_time``), wall = ``time.perf_counter``.

``model``: the full default study (``pumactl study``: 3 tune seeds, each search to its trial
cap, 400 test scenarios: 1200 test runs for seed 0, default, tuned and tight, 400 for each
other seed) as CPU seconds, divided by the load's inflation of CPU time (``--floor-now``: a
bare ``mj_step`` now [µs], against ``--floor-quiet`` 3.37 µs measured quiet on the 2-core
machine) and by 2 cores.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

SEEDS = 3
TEST_RUNS = 400 * 3 + 400 * 2


def measure(law: str, n_test: int = 64) -> dict:
    import pumactl.ipop
    from pumactl.constraints import Constraints
    from pumactl.controllers.registry import get_controller
    from pumactl.draws import held_out_set
    from pumactl.draws import scenario_spec as drawn_spec
    from pumactl.sweep import run_sweep
    from pumactl.tune import cma_popsize, default_budget, search_space, tune

    entry = get_controller(law)
    n = len(search_space(entry, "groups", "auto", Constraints().damping_min).params)
    lam = cma_popsize(n)
    tmp = Path(tempfile.mkdtemp(prefix="study_cost_"))
    marks: list[tuple[int, float, float]] = []
    real = pumactl.ipop.IpopSearch.advance

    def advance(self, values, *args, **kwargs):  # before each generation: after trial 0,
        marks.append((len(values), time.process_time(), time.perf_counter()))  # after gen. 1
        return real(self, values, *args, **kwargs)

    pumactl.ipop.IpopSearch.advance = advance
    try:
        tune(law, gains="groups", train="random:8", trials=1 + lam, seed=0,
             out_dir=tmp / "tune", workers=1)
    finally:
        pumactl.ipop.IpopSearch.advance = real
    (d0, c1, w1), (d1, c2, w2) = marks[0], marks[-1]
    runs = sum(1 for _ in open(tmp / "tune" / "runs.csv")) - 1 - 8  # less trial 0's
    specs = [drawn_spec(law, sc, {}, hardware="puma", duration_s=5.0, hold_s=1.0)
             for sc in held_out_set(400, 0)[:n_test]]
    c3, w3 = time.process_time(), time.perf_counter()
    run_sweep(specs, tmp / "test.csv", backend="batch", workers=1, progress=False)
    c4, w4 = time.process_time(), time.perf_counter()
    shutil.rmtree(tmp)
    return {"law": law, "search_params": n, "popsize0": lam,
            "cap": default_budget(law, "groups"),
            "trial_cpu_s": round((c2 - c1) / (d1 - d0), 3),
            "trial_wall_s": round((w2 - w1) / (d1 - d0), 3), "gen1_runs": runs,
            "test_run_cpu_s": round((c4 - c3) / len(specs), 4),
            "test_run_wall_s": round((w4 - w3) / len(specs), 4)}


def batch_sizes(sizes: tuple[int, ...] = (1, 3, 10, 64)) -> None:
    """CPU s per run of pd (default gains, the first 64 held-out scenarios, one thread) in
    batches of each size (alone: the first 10 runs only)."""
    from pumactl.draws import held_out_set
    from pumactl.draws import scenario_spec as drawn_spec
    from pumactl.sweep.batched import run_batch

    specs = [drawn_spec("pd", sc, {}, hardware="puma", duration_s=5.0, hold_s=1.0)
             for sc in held_out_set(400, 0)[:64]]
    run_batch(specs[:2], nthread=1)  # imports and caches
    for n in sizes:
        todo = [specs[a:a + n] for a in range(0, 64 - 64 % n, n)][:max(1, 10 // n)]
        c = time.process_time()
        for part in todo:
            run_batch(part, nthread=1, max_batch=n)
        runs = sum(len(p) for p in todo)
        print(f"batch {n}: {(time.process_time() - c) / runs:.4f} CPU s per run", flush=True)


def model(path: Path, floor_now: float, floor_quiet: float) -> None:
    rows = [json.loads(line) for line in path.read_text().splitlines()
            if line.strip().startswith("{")]
    infl = floor_now / floor_quiet
    parts = [(r, SEEDS * r["cap"] * r["trial_cpu_s"], TEST_RUNS * r["test_run_cpu_s"])
             for r in rows]
    total = sum(t + x for _, t, x in parts)
    print("| law | search params | λ0 | trial cap | CPU s / trial | CPU s / test run | "
          "tuning CPU s (3 × cap) | test CPU s | share |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r, t, x in parts:
        print(f"| {r['law']} | {r['search_params']} | {r['popsize0']} | {r['cap']} | "
              f"{r['trial_cpu_s']:.3f} | {r['test_run_cpu_s']:.3f} | {t:,.0f} | {x:,.0f} | "
              f"{100 * (t + x) / total:.0f} % |")
    tuning = sum(t for _, t, _ in parts)
    quiet = total / infl
    print(f"\nCPU under load {total:,.0f} s (tuning {100 * tuning / total:.0f} %); quiet "
          f"(/ {infl:.2f}) {quiet:,.0f} s; on 2 cores {quiet / 2 / 3600:.2f} h")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("measure")
    m.add_argument("laws", nargs="+")
    m.add_argument("--test-runs", type=int, default=64)
    mo = sub.add_parser("model")
    mo.add_argument("costs", type=Path)
    mo.add_argument("--floor-now", type=float, required=True)
    mo.add_argument("--floor-quiet", type=float, default=3.37)
    sub.add_parser("batch")
    a = p.parse_args()
    if a.cmd == "batch":
        batch_sizes()
    elif a.cmd == "measure":
        for law in a.laws:
            print(json.dumps(measure(law, a.test_runs)), flush=True)
    else:
        model(a.costs, a.floor_now, a.floor_quiet)


if __name__ == "__main__":
    sys.exit(main())
