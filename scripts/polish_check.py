"""Polish recorded trials of an IPOP tune on the tune's own training draw, as the search's
polish (:func:`pumactl.ipop.polish`) does after a restart: do they reach the same point?

    python scripts/polish_check.py /tmp/conv_pd_0 1253 2945 [--work /tmp/cv2/pc]

For each trial: COBYQA from its point with the tune's settings (training draw, constraints,
hardware, and what the polish models of a trial: :func:`pumactl.tune.polish_measure`), every
trial run on the batch backend with one worker as ``pumactl tune --workers 1`` does; prints the
start (recorded and recomputed), the polished best, its search values and chatter share, and
the relative gap between the polished bests. ``--radius0``, ``--radius-end`` and ``--budget``
try other settings than :mod:`pumactl.ipop`'s. The runs are cached in ``WORK/runs.csv``.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from pumactl import ipop
from pumactl.constraints import Constraints
from pumactl.controllers.registry import get_controller
from pumactl.hardware import get_hardware
from pumactl.sweep import SweepTable
from pumactl.tune import (
    evaluate_points,
    from_unit,
    parse_train,
    polish_measure,
    search_space,
    to_unit,
    training_set,
)

csv.field_size_limit(10**9)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folder", type=Path, help="an IPOP tune's folder (tune_settings.json, "
                    "trials.csv)")
    ap.add_argument("trials", type=int, nargs="+", help="the recorded trials to polish from")
    ap.add_argument("--work", type=Path, default=Path("/tmp/polish_check"))
    ap.add_argument("--radius0", type=float, default=ipop.POLISH_RADIUS0)
    ap.add_argument("--radius-end", type=float, default=ipop.POLISH_RADIUS_END)
    ap.add_argument("--budget", type=int, default=None, help="trials per polish")
    a = ap.parse_args()
    ipop.POLISH_RADIUS0, ipop.POLISH_RADIUS_END = a.radius0, a.radius_end
    st = json.loads((a.folder / "tune_settings.json").read_text())
    entry = get_controller(st["controller"])
    cons = Constraints(**st["constraints"])
    space = (sspace := search_space(entry, st["gains"], st["coords"], cons.damping_min)).params
    train = training_set(parse_train(st["train"]), st["scenarios"], st["seed"],
                         st["duration_s"])
    hw = st["hardware"]
    limit = get_hardware(json.loads(hw) if hw.startswith("{") else hw).torque_limit_nm
    rows = {int(r["trial"]): r for r in csv.DictReader((a.folder / "trials.csv").open())}
    budget = ipop.POLISH_TRIALS_PER_PARAM * len(space) if a.budget is None else a.budget
    print(f"COBYQA: initial_tr_radius {a.radius0:g}, final_tr_radius {a.radius_end:g}, "
          f"budget {budget}")
    a.work.mkdir(parents=True, exist_ok=True)
    with SweepTable(a.work / "runs.csv", backend="batch", workers=1, progress=False) as table:

        def ev_of(x):
            return evaluate_points(entry, sspace, [from_unit(space, x)], train_set=train,
                                   hardware=hw, constraints=cons, torque_limit_nm=limit,
                                   table=table, duration_s=st["duration_s"],
                                   hold_s=st["hold_s"], dt_s=st.get("dt_s", 0.001))[0]

        results = []
        for t in a.trials:
            r = rows[t]
            x0 = to_unit(space, {sp.name: float(r[sp.name]) for sp in space})
            ev0 = ev_of(x0)
            print(f"trial {t}: recorded {float(r['objective_rad'])!r}, recomputed "
                  f"{ev0['objective']!r}")
            start = polish_measure(ev0, cons)
            print(f"  {len(start[1])} constraint margins, least {min(start[1]):.6g}")
            evs = []

            def measure(x, evs=evs):
                evs.append((x.copy(), ev_of(x)))
                return polish_measure(evs[-1][1], cons)

            points, end = ipop.polish(x0, start, measure, budget)
            bx, bev = min([(x0, ev0), *evs], key=lambda e: e[1]["objective"])
            print(f"  polish: {len(points)} trials, end {end!r}; best {bev['objective']!r} "
                  f"({(bev['objective'] / ev0['objective'] - 1) * 100:+.3f} %), chatter share "
                  f"{bev['chatter_share']!r}")
            print("  at " + ", ".join(f"{k} {v:.6g}" for k, v in from_unit(space, bx).items()))
            results.append(bev["objective"])
        if len(results) > 1:
            lo = min(results)
            print("polished bests:", ", ".join(f"{v:.7g}" for v in results),
                  "; largest gap to the lowest:", f"{(max(results) / lo - 1) * 100:.3f} %")


if __name__ == "__main__":
    main()
