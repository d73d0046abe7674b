"""Polish recorded trials of an IPOP tune on the tune's own training draw, as the search's
polish (:class:`pumactl.ipop._Polish`) would: does each reach the same point?

    python scripts/polish_check.py /tmp/conv_pd_0 1253 2945 [--work /tmp/cv2]

For each trial: COBYQA from its point with the tune's settings (training draw, constraints,
hardware), every trial run on the batch backend with one worker as ``pumactl tune --workers
1`` does; prints the start, the polished best, its natural coordinates and the chatter share,
and the relative gap between the polished bests. The runs are cached in ``WORK/runs.csv``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np

from pumactl import ipop
from pumactl.constraints import Constraints
from pumactl.controllers.registry import get_controller
from pumactl.ipop import IpopSearch, _Polish
from pumactl.sweep import SweepTable
from pumactl.tune import (
    _damping,
    _damping_rules_out,
    _from_unit,
    _out_of_range,
    _torque_limit,
    _unit,
    evaluate,
    parse_train,
    polish_measure,
    range_excess,
    search_space,
    training_set,
    training_specs,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("trials", type=int, nargs="+")
    ap.add_argument("--work", type=Path, default=Path("/tmp/polish_check"))
    ap.add_argument("--radius0", type=float, default=ipop.POLISH_RADIUS0)
    ap.add_argument("--radius-end", type=float, default=ipop.POLISH_RADIUS_END)
    ap.add_argument("--budget", type=int, default=None, help="trials per polish")
    a = ap.parse_args()
    ipop.POLISH_RADIUS0, ipop.POLISH_RADIUS_END = a.radius0, a.radius_end
    st = json.loads((a.folder / "tune_settings.json").read_text())
    entry = get_controller(st["controller"])
    cons = Constraints(**st["constraints"])
    sspace = search_space(entry, st["gains"], st["coords"], cons.damping_min)
    space = sspace.params
    train = training_set(parse_train(st["train"]), st["scenarios"], st["seed"],
                         st["duration_s"])
    limit = _torque_limit(st["hardware"])
    rows = {int(r["trial"]): r for r in csv.DictReader((a.folder / "trials.csv").open())}
    a.work.mkdir(parents=True, exist_ok=True)
    n = len(space)
    budget = IpopSearch(np.zeros(n), 0, 1, 1).polish_trials if a.budget is None else a.budget
    print(f"COBYQA: initial_tr_radius {a.radius0:g}, final_tr_radius {a.radius_end:g}, "
          f"budget {budget}")
    with SweepTable(a.work / "runs.csv", backend="batch", workers=1, progress=False) as table:

        def ev_of(x: np.ndarray) -> dict:
            values = {sp.name: _from_unit(float(x[k]), sp.tunable) for k, sp in enumerate(space)}
            p = sspace.law(values)
            xs = range_excess(entry, p)
            if xs:
                return _out_of_range(xs)
            d = _damping(entry.name, p)
            if _damping_rules_out(d, cons):
                return evaluate([], cons, limit, d)
            specs = training_specs(entry.name, p, train, hardware=st["hardware"],
                                   duration_s=st["duration_s"], hold_s=st["hold_s"])
            got = {r["key"]: r for r in table.run(specs)}
            return evaluate([got[s.key()] for s in specs], cons, limit, d)

        results = []
        for t in a.trials:
            r = rows[t]
            x0 = np.array([_unit(float(r[sp.name]), sp.tunable) for sp in space])
            ev0 = ev_of(x0)
            print(f"trial {t}: recorded {float(r['objective_rad'])!r}, recomputed "
                  f"{ev0['objective']!r}")
            f0, g0 = polish_measure(ev0, cons)
            print(f"  {len(g0)} constraint margins, least {min(g0):.6g}")
            scale = abs(f0)
            evs = {}
            pol = _Polish(1, budget, 0, x0, ev0["objective"])
            pol.f0, pol.g0 = f0 / scale, tuple(g0)

            def measured(i: int, x: np.ndarray, evs=evs, scale=scale):
                f, g = polish_measure(evs[i][1], cons)
                return (f / scale if math.isfinite(f) else 2.0,
                        tuple(m if math.isfinite(m) else -1.0 for m in g))

            while True:
                x = pol.step(measured, lambda i, evs=evs: i in evs, 10 ** 9)
                if x is None:
                    break
                i = 1 + len(pol.points)
                evs[i] = (x.copy(), ev_of(x))
            best_i = min(evs, key=lambda i: evs[i][1]["objective"]) if evs else None
            bx, bev = (x0, ev0) if best_i is None or \
                evs[best_i][1]["objective"] >= ev0["objective"] else evs[best_i]
            nat = {sp.name: _from_unit(float(bx[k]), sp.tunable) for k, sp in enumerate(space)}
            print(f"  polish: {len(pol.points)} trials, end {pol.end!r}; best "
                  f"{bev['objective']!r} ({(bev['objective'] / ev0['objective'] - 1) * 100:+.3f} %"
                  f"), chatter share {bev['chatter_share']!r}")
            print("  at " + ", ".join(f"{k} {v:.6g}" for k, v in nat.items()))
            results.append(bev["objective"])
        if len(results) > 1:
            lo = min(results)
            print("polished bests:", ", ".join(f"{v:.7g}" for v in results),
                  "; largest gap to the lowest:", f"{(max(results) / lo - 1) * 100:.3f} %")


if __name__ == "__main__":
    main()
