"""The IPOP stopping rule (``pumactl.ipop``) run on a surrogate of a recorded tune's landscape.

A real pd ``groups`` tune costs ~1 s CPU a trial (1280–3200 trials), so the stopping rule
was chosen on a surrogate: radial-basis interpolants (SciPy's ``RBFInterpolator``, thin-
plate spline) fitted to a finished tune's ``trials.csv`` in the unit box of its search
coordinates (``tune_settings.json``'s ``tunable``: log or linear): the mean RMS error over
the training scenarios [rad] and the chatter share (both log-interpolated, thin-plate
spline), the saturation and speed-limit fractions (linear kernel, 30 neighbours); a point
over a bound scores ``INFEASIBLE`` + its summed relative excess, as in ``pumactl.tune``.
:class:`pumactl.ipop.IpopSearch` then runs from the tune's trial 0 with ``--seeds`` seeds;
per restart it prints the population, its trials, the trials it took to come within 0.5 % of
its own best, how it ended and its best. The surrogate is only as good as the record's
coverage (dense near the optima the tune found, coarse elsewhere): it shows what the rule
costs on that landscape, not the real tune's numbers.

    python scripts/ipop_surrogate.py /tmp/pdtune0 --seeds 4 --cap 6000
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np
from scipy.interpolate import RBFInterpolator

from pumactl.ipop import IpopSearch
from pumactl.tune import INFEASIBLE, cma_popsize

csv.field_size_limit(10**9)


def _unit(value: float, low: float, high: float, log: bool) -> float:
    if log:
        return (math.log(value) - math.log(low)) / (math.log(high) - math.log(low))
    return (value - low) / (high - low)


def surrogate(folder: Path):
    """``(f, names, x0)``: the surrogate objective of the unit point, the search parameters'
    names and trial 0's unit point."""
    settings = json.loads((folder / "tune_settings.json").read_text())
    best = json.loads((folder / "best_params.json").read_text())
    tun = {t[0]: t[1:] for t in settings["tunable"]}
    names = list(best["search_params"])

    def unit(point):
        return [_unit(float(point[k]), *tun[k.split("__")[0]]) for k in names]

    rows = [r for r in csv.DictReader((folder / "trials.csv").open())
            if r.get("start_point") in ("0", "", "False")]
    x = np.array([unit(r) for r in rows])
    err = np.array([np.mean(json.loads(r["per_scenario_rms_error_rad"])) for r in rows])
    metrics = {k: np.array([float(r[k] or "nan") for r in rows])
               for k in ("chatter_share", "saturation_fraction", "speed_limit_fraction")}
    keep = np.isfinite(err) & (err < 1.0) & np.all([np.isfinite(v) for v in metrics.values()],
                                                   axis=0)
    _, first = np.unique(np.round(x[keep], 12), axis=0, return_index=True)
    sel = np.flatnonzero(keep)[first]
    fit = {"err": RBFInterpolator(x[sel], np.log(err[sel]), kernel="thin_plate_spline",
                                  smoothing=1e-6),
           "chatter_share": RBFInterpolator(x[sel], np.log(metrics["chatter_share"][sel] + 1e-6),
                                            kernel="thin_plate_spline", smoothing=1e-6)}
    for k in ("saturation_fraction", "speed_limit_fraction"):
        fit[k] = RBFInterpolator(x[sel], metrics[k][sel], kernel="linear", smoothing=1e-6,
                                 neighbors=30)

    def value(k: str, p: np.ndarray) -> float:
        v = float(fit[k](p)[0])
        return math.exp(v) - 1e-6 if k == "chatter_share" else v
    c = settings["constraints"]
    bounds = {"chatter_share": c["chatter_share"], "saturation_fraction": c["saturation"],
              "speed_limit_fraction": c["speed"]}

    def f(u: np.ndarray) -> float:
        p = np.asarray(u, dtype=float)[None]
        excess = sum(max(0.0, value(k, p) / b - 1.0) for k, b in bounds.items()
                     if b is not None)
        return INFEASIBLE + excess if excess > 0 else math.exp(float(fit["err"](p)[0]))

    return f, names, np.array(unit(best["default_params"]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path, help="a finished tune's folder (trials.csv, "
                                              "tune_settings.json, best_params.json)")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--cap", type=int, default=6000)
    args = ap.parse_args()
    f, names, x0 = surrogate(args.folder)
    totals = []
    for seed in range(args.seeds):
        s = IpopSearch(x0, seed=seed, popsize=cma_popsize(len(names)), cap=args.cap)
        values = {0: f(x0)}
        while (pending := s.advance(values)) is not None:
            values.update({i: f(x) for i, x in pending if i not in values})
        summ = s.summary()
        totals.append(s.trials)
        parts = []
        for r in summ["restarts"]:
            own = [values[i] for i in range(r["first_trial"], r["last_trial"] + 1)]
            within = int(np.argmax(np.minimum.accumulate(own) <= r["best"] * 1.005)) + 1
            parts.append(f"λ={r['popsize']}: {len(own)} trials (within 0.5 % at {within}), "
                         f"{r['end']}, {r['best']:.6g}")
        print(f"seed {seed}: {summ['stop']} at {s.trials} trials, best {s.best:.6g} rad; "
              + "; ".join(parts), flush=True)
    print(f"trials: median {np.median(totals):g}, max {max(totals)}")


if __name__ == "__main__":
    main()
