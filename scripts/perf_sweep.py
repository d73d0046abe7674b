"""Benchmark the sweep backends: the same runs serially, on a process pool, as lockstep
batches (and on Ray).

Usage::

    python scripts/perf_sweep.py                       # 16 runs of 5 s + 1 s, pd
    python scripts/perf_sweep.py --grid                # the default 108-run sweep grid
    python scripts/perf_sweep.py --runs 64 --json perf_sweep.json
    python scripts/perf_sweep.py --start-methods forkserver,fork,spawn --ray

``--grid`` runs what ``pumactl sweep`` runs by default: pd, pid and flc on payload 0, 2, …,
10 kg × disturbance 0, 0.1, …, 0.5 (108 runs of 5 s + 1 s). The batch backend's rows equal
the serial ones to round-off (column ``agree``: largest relative difference of any metric,
≤ 1e-9 expected); the process pool's are bit-identical (``same``).

Every backend runs the same specs (``pd``, payloads spread over 0–6 kg so each run has its
own key) into a fresh CSV, so nothing is resumed. Reported per backend: total wall time [s]
(everything :func:`pumactl.sweep.run_sweep` does, pool or Ray start-up included), median
wall time of one run inside its worker [s], runs per second and the speed-up over serial.

The machine may be shared, so every backend runs ``--repeat`` times, round after round (the
load hits them alike), and both the median and the best of the rounds are reported. The
first pool sweep of the process is reported on its own (``-first``): it starts the
forkserver's server (pumactl preloaded), which outlives a sweep, so later sweeps only fork
their workers from it; ``fork`` and ``spawn`` start new workers every sweep.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def machine() -> dict[str, Any]:
    """CPU model, core counts, load, Python, MuJoCo and NumPy versions."""
    import mujoco

    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = os.cpu_count() or 1
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "usable_cores": usable,
        "load_average": [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg")
        else None,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
    }


def measure(label: str, specs: list, out: Path, **kwargs: Any) -> dict[str, Any]:
    """Run the sweep into a fresh CSV and time it."""
    from pumactl.sweep import run_sweep

    path = out / f"{label}.csv"
    path.unlink(missing_ok=True)
    t0 = time.perf_counter()
    rows = run_sweep(specs, path, progress=False, **kwargs)
    total = time.perf_counter() - t0
    walls = [r["wall_s"] for r in rows]
    bad = sum(r["status"] != "ok" for r in rows)
    return {
        "label": label, "runs": len(rows), "diverged": bad, "total_s": total,
        "runs_per_s": len(rows) / total, "median_run_s": statistics.median(walls),
        "rows": rows,
    }


def same_metrics(a: list[dict], b: list[dict]) -> bool:
    strip = [[{k: v for k, v in r.items() if k != "wall_s"} for r in rows] for rows in (a, b)]
    return strip[0] == strip[1]


def max_rel_diff(a: list[dict], b: list[dict]) -> float:
    """Largest relative difference of any metric column between two row lists."""
    from pumactl.metrics import METRIC_KEYS

    worst = 0.0
    for ra, rb in zip(a, b, strict=True):
        for k, v in ra.items():
            if not any(k.startswith(m) for m in METRIC_KEYS):
                continue
            w = rb[k]
            if v != w:
                worst = max(worst, abs(v - w) / max(abs(w), 1e-300))
    return worst


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=16, help="number of runs (default 16)")
    parser.add_argument("--duration", type=float, default=5.0, help="move length [s]")
    parser.add_argument("--hold", type=float, default=1.0, help="hold after the move [s]")
    parser.add_argument("--controller", default="pd", help="pd, pid or flc (default pd)")
    parser.add_argument("--workers", type=int, default=None,
                        help="pool processes (default: every core)")
    parser.add_argument("--start-methods", default="default",
                        help="comma-separated pool start methods to time: default (what "
                             "run_sweep picks), forkserver, fork, spawn")
    parser.add_argument("--repeat", type=int, default=3,
                        help="rounds of every backend (default 3)")
    parser.add_argument("--ray", action="store_true", help="also time a local Ray (cold)")
    parser.add_argument("--grid", action="store_true",
                        help="the default 108-run sweep grid instead of --runs/--controller")
    parser.add_argument("--no-serial", action="store_true",
                        help="skip the serial backend (then rows are compared with batch)")
    parser.add_argument("--json", type=Path, default=None, help="write the results as JSON")
    args = parser.parse_args(argv)

    from pumactl.sweep import RunSpec

    if args.runs < 1:
        parser.error("--runs must be >= 1")
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")
    if args.grid:
        from pumactl.controllers.registry import PAPER_CONTROLLERS
        from pumactl.sweep import grid

        specs = grid(list(PAPER_CONTROLLERS), payload_kg=[0, 2, 4, 6, 8, 10],
                     disturbance_scale=[0, 0.1, 0.2, 0.3, 0.4, 0.5],
                     duration_s=args.duration, hold_s=args.hold)
        args.runs, args.controller = len(specs), ",".join(PAPER_CONTROLLERS)
    else:
        payloads = np.round(np.linspace(0.0, 6.0, args.runs), 6)
        specs = [RunSpec(args.controller, payload_kg=float(m), duration_s=args.duration,
                         hold_s=args.hold) for m in payloads]
    workers = args.workers or os.cpu_count() or 1
    info = machine()
    print(f"machine: {info['cpu']}, {info['cores']} cores ({info['usable_cores']} usable), "
          f"load {info['load_average']}, Python {info['python']}, MuJoCo {info['mujoco']}, "
          f"NumPy {info['numpy']}")
    print(f"sweep: {args.runs} runs of {args.duration:g} s + {args.hold:g} s, "
          f"{args.controller}, {workers} workers\n")

    methods = [m.strip() for m in args.start_methods.split(",") if m.strip()]
    backends: list[tuple[str, dict[str, Any]]] = \
        [] if args.no_serial else [("serial", {"backend": "serial"})]
    backends += [(f"process-{m}", {"backend": "process", "workers": workers,
                                   "start_method": None if m == "default" else m})
                 for m in methods]
    backends.append(("batch", {"backend": "batch", "workers": workers}))
    samples: dict[str, list[dict[str, Any]]] = {label: [] for label, _ in backends}
    with tempfile.TemporaryDirectory(prefix="perf_sweep.") as tmp:
        out = Path(tmp)
        # The first pool sweep of this process: the forkserver's server starts here.
        pool = [kw for label, kw in backends if label.startswith("process")]
        first = measure(f"process-{methods[0]}-first" if pool else "batch-first", specs,
                        out, **(pool[0] if pool else backends[-1][1]))
        # Then every backend in turn, round after round, so the machine's load (other
        # users) hits them alike; the best and the median of the rounds are reported.
        for _ in range(args.repeat):
            for label, kwargs in backends:
                samples[label].append(measure(label, specs, out, **kwargs))
        ray_cold = (measure("ray-cold", specs, out, backend="ray", workers=workers)
                    if args.ray else None)

    ref_rows = samples["serial" if "serial" in samples else "batch"][0]["rows"]
    results = []
    for label, runs in samples.items():
        totals = [r["total_s"] for r in runs]
        results.append({
            "label": label, "runs": runs[0]["runs"], "rounds": len(runs),
            "total_s_median": statistics.median(totals), "total_s_best": min(totals),
            "total_s_all": totals,
            "median_run_s": statistics.median(r["median_run_s"] for r in runs),
            "same_metrics_as_serial": all(same_metrics(r["rows"], ref_rows) for r in runs),
            "max_rel_diff_to_serial": max(max_rel_diff(r["rows"], ref_rows) for r in runs),
        })
    for extra in (first, ray_cold):
        if extra is not None:
            results.insert(1 if extra is first else len(results), {
                "label": extra["label"], "runs": extra["runs"], "rounds": 1,
                "total_s_median": extra["total_s"], "total_s_best": extra["total_s"],
                "total_s_all": [extra["total_s"]], "median_run_s": extra["median_run_s"],
                "same_metrics_as_serial": same_metrics(extra["rows"], ref_rows),
                "max_rel_diff_to_serial": max_rel_diff(extra["rows"], ref_rows)})
    serial = results[0]
    print(f"{'backend':26s} {'total [s]':>16s} {'run [s]':>8s} {'runs/s':>7s} "
          f"{'speed-up':>15s}  same  agree")
    print(f"{'':26s} {'median   best':>16s} {'':8s} {'':7s} {'median   best':>15s}")
    for r in results:
        r["runs_per_s"] = r["runs"] / r["total_s_median"]
        r["speedup_median"] = serial["total_s_median"] / r["total_s_median"]
        r["speedup_best"] = serial["total_s_best"] / r["total_s_best"]
        print(f"{r['label']:26s} {r['total_s_median']:8.3f} {r['total_s_best']:7.3f} "
              f"{r['median_run_s']:8.4f} {r['runs_per_s']:7.2f} "
              f"{r['speedup_median']:6.2f}x {r['speedup_best']:6.2f}x  "
              f"{str(r['same_metrics_as_serial']):5s} {r['max_rel_diff_to_serial']:.1e}")
    info["load_average_after"] = ([round(x, 2) for x in os.getloadavg()]
                                  if hasattr(os, "getloadavg") else None)
    print(f"\nrun [s]: median wall time of one run in its worker; totals include pool "
          f"start-up; {args.repeat} rounds; load after: {info['load_average_after']}.")

    if args.json is not None:
        from pumactl.io import atomic_write_text

        doc = {
            "machine": info,
            "sweep": {"runs": args.runs, "duration_s": args.duration, "hold_s": args.hold,
                      "controller": args.controller, "workers": workers},
            "results": results,
        }
        atomic_write_text(args.json, json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0 if all(r["max_rel_diff_to_serial"] <= 1e-9 for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
