"""The study's plant step checked: its held-out numbers recomputed at a finer physics step.

MuJoCo integrates the plant at the study's physics step (``dt_s``, 1 ms by default, the
controller's period too). Whether that step is fine enough for the conclusions is checked
here, as part of every study (:func:`physics_step_check`):

* the first :data:`SIZE` held-out test scenarios (``--step-check-size``; ``--quick``:
  :data:`QUICK_SIZE`) are run again with every law's tuned parameters (tune 0, the ones the
  tables show) at the physics step ``dt_s / factor`` (``--step-check-factor``, default
  :data:`FACTOR`), the **control period unchanged** (the controller still runs every 1 ms:
  ``control_every = factor``) and the disturbance the 1 ms grid's, held over the finer steps
  (:class:`~pumactl.sweep.runs.HeldDisturbance`): only the plant's integration changes;
* per law and gain structure: the median RMS error over those scenarios at both steps and
  its relative change ``(fine − study) / study``;
* the study's pairwise tables (plain and constrained: a run that breaks a training
  constraint loses) recomputed at both steps on those scenarios with the same statistics
  (:func:`pumactl.stats.pairwise`: the tie margin, Holm, the seed), and per pair whether the
  decision changes;
* **flagged**: a median that moves by more than :data:`THRESHOLD` (1 %), or a decision that
  changes. Then the study's physics step is too coarse for its conclusions: rerun with a
  finer ``--physics-step-ms`` (0.5, 0.25, ...) until neither happens.

The runs go through the sweep (``DIR/step_check_runs.csv``, resumable as the test runs);
``study.json`` holds the result under ``physics_step_check``, ``index.md`` a section
(:func:`step_check_markdown`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pumactl import stats
from pumactl.controllers.registry import label
from pumactl.draws import scenario_spec

__all__ = ["FACTOR", "QUICK_SIZE", "SIZE", "THRESHOLD", "check_settings", "compare",
           "physics_step_check", "step_check_markdown"]

SIZE: int = 40
"""Held-out test scenarios the check reruns (the first ones of the test set)."""
QUICK_SIZE: int = 4
"""The check's size in ``--quick`` (a smoke run: the check's code path, little time)."""
FACTOR: int = 4
"""The check's physics step is the study's divided by this."""
THRESHOLD: float = 0.01
"""A median that moves by more than this fraction is flagged."""
TABLES: tuple[str, ...] = ("pairwise", "pairwise_constrained")
"""The pairwise tables compared: plain, and a run that breaks a constraint loses."""


def check_settings(size: Any, factor: Any, dt_s: float, test_size: int) -> tuple[int, int]:
    """``(size, factor)`` checked: ``size`` an integer in ``[0, test_size]`` (0: no check),
    ``factor`` an integer ≥ 2 whose finer step ``dt_s / factor`` still divides the control
    period (:func:`pumactl.sweep.spec.physics_step`).

    Raises:
        ValueError: naming the argument, its value and what was expected.
    """
    from pumactl.sweep.spec import physics_step  # (the sweep: imported where it is used)

    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 0:
        raise ValueError(f"step_check_size must be an integer >= 0, got {size!r}")
    if size > test_size:
        raise ValueError(f"step_check_size = {size} is more than the {test_size} held-out "
                         "test scenarios; give at most test_size (or 0: no check)")
    if isinstance(factor, bool) or not isinstance(factor, (int, np.integer)) or factor < 2:
        raise ValueError(f"step_check_factor must be an integer >= 2, got {factor!r}")
    physics_step(dt_s / factor, f"the check's physics step dt_s / step_check_factor = "
                                f"{dt_s:g} s / {factor}")
    return int(size), int(factor)


def _median(values: np.ndarray) -> float:
    return float(np.median(stats.ranked(values)))


def compare(rms_study: Mapping[str, np.ndarray], rms_fine: Mapping[str, np.ndarray],
            broken_study: Mapping[str, np.ndarray], broken_fine: Mapping[str, np.ndarray],
            *, alpha: float, seed: int, margin: float, threshold: float = THRESHOLD
            ) -> dict[str, Any]:
    """One gain structure's comparison: per law (in ``rms_study``'s order) the medians [rad]
    at both steps and the relative change; per table of :data:`TABLES` and pair the decision
    at both steps; what is flagged.

    Args:
        rms_study, rms_fine: per law the RMS errors [rad] of the same scenarios at the
            study's and the finer step (NaN: diverged).
        broken_study, broken_fine: per law which of those runs break a training constraint.
        alpha, seed, margin: the study's pairwise settings (:func:`pumactl.stats.pairwise`).
        threshold: a relative change of a median above it is flagged.
    """
    laws = {}
    flagged = []
    for c in rms_study:
        a, b = _median(rms_study[c]), _median(rms_fine[c])
        rel = (b - a) / a if a > 0 and math.isfinite(a) and math.isfinite(b) else math.inf
        over = not abs(rel) <= threshold
        laws[c] = {"median_rms_error_rad": a, "median_rms_error_rad_fine": b,
                   "relative_change": rel, "over_threshold": over}
        if over:
            flagged.append(f"{label(c)}: median {'+' if rel >= 0 else ''}{100 * rel:.3g} %")
    decisions = []
    for table in TABLES:
        bs = broken_study if table == "pairwise_constrained" else None
        bf = broken_fine if table == "pairwise_constrained" else None
        t0 = stats.pairwise(rms_study, alpha=alpha, seed=seed, margin=margin, broken=bs)
        t1 = stats.pairwise(rms_fine, alpha=alpha, seed=seed, margin=margin, broken=bf)
        for key in t0:
            d0, d1 = t0[key]["decision"], t1[key]["decision"]
            decisions.append({"table": table, "pair": key, "decision": d0,
                              "decision_fine": d1, "win_rate": t0[key]["win_rate"],
                              "win_rate_fine": t1[key]["win_rate"], "changed": d0 != d1})
            if d0 != d1:
                flagged.append(f"{key.replace('_vs_', ' vs ')} ({table}): {d0} -> {d1}")
    return {"laws": laws, "decisions": decisions, "flagged": flagged}


def physics_step_check(out: Path, *, params: Mapping[tuple[str, str, str], Any],
                       test_rows: Mapping[tuple[str, str, str], Sequence[Mapping[str, Any]]],
                       zeta: Mapping[tuple[str, str], float],
                       scenarios: Sequence[Mapping[str, Any]], controllers: Sequence[str],
                       gains: Sequence[str], constraints: Any, size: int, factor: int,
                       dt_s: float, duration_s: float, hold_s: float, alpha: float, seed: int,
                       margin: float, backend: str, workers: int | None,
                       broken: Callable[[Sequence[Mapping[str, Any]], Any, float], np.ndarray],
                       say: Callable[[str], None] = lambda msg: None) -> dict[str, Any]:
    """The check (see the module): the first ``size`` scenarios of the test set run again
    with every law's tuned parameters at ``dt_s / factor``, into
    ``out/step_check_runs.csv``; compared (:func:`compare`) with the study's own rows of
    them (``test_rows[(c, g, "tuned")][:size]``).

    Args:
        params: ``(law, structure, variant)`` → parameters (the study's).
        test_rows: ``(law, structure, variant)`` → the study's test rows.
        zeta: ``(law, structure)`` → the tuned parameters' ζ (a constraint).
        broken: the study's per-run constraint check ``broken(rows, constraints, zeta)``.
        the rest: the study's settings.
    """
    from pumactl.sweep import run_sweep
    from pumactl.sweep.spec import physics_step

    t0 = time.perf_counter()
    fine = physics_step(dt_s / factor)
    chosen = list(scenarios[:size])
    specs = {(c, g, i): scenario_spec(c, sc, params[(c, g, "tuned")], hardware="puma",
                                      duration_s=duration_s, hold_s=hold_s, dt_s=fine)
             for g in gains for c in controllers for i, sc in enumerate(chosen)}
    say(f"physics-step check: {len(specs)} runs of {size} test scenarios at "
        f"{1000 * fine:g} ms (the study's {1000 * dt_s:g} ms / {factor})")
    rows = run_sweep(list(dict.fromkeys(specs.values())), out / "step_check_runs.csv",
                     backend=backend, workers=workers, progress=False)
    by_key = {r["key"]: r for r in rows}
    structures = {}
    flagged = []
    for g in gains:
        study_rows = {c: list(test_rows[(c, g, "tuned")][:size]) for c in controllers}
        fine_rows = {c: [by_key[specs[(c, g, i)].key()] for i in range(size)]
                     for c in controllers}
        st = compare(
            {c: _rms(study_rows[c]) for c in controllers},
            {c: _rms(fine_rows[c]) for c in controllers},
            {c: broken(study_rows[c], constraints, zeta[(c, g)]) for c in controllers},
            {c: broken(fine_rows[c], constraints, zeta[(c, g)]) for c in controllers},
            alpha=alpha, seed=seed, margin=margin)
        structures[g] = st
        flagged += [f"{g}: {f}" for f in st["flagged"]]
    return {"size": size, "factor": factor, "physics_step_s": dt_s,
            "check_physics_step_s": fine, "control_period_s": _control_period(),
            "threshold": THRESHOLD, "scenarios": [int(s["seed"]) for s in chosen],
            "structures": structures, "flagged": flagged, "passed": not flagged,
            "runs": len(specs), "seconds": time.perf_counter() - t0,
            "runs_file": "step_check_runs.csv"}


def _control_period() -> float:
    from pumactl.sweep.spec import DT_S

    return DT_S


def _rms(rows: Sequence[Mapping[str, Any]]) -> np.ndarray:
    return np.array([float(r["rms_error_rad"]) if r.get("status") == "ok" else math.nan
                     for r in rows])


def step_check_markdown(check: Mapping[str, Any]) -> list[str]:
    """Lines of ``index.md``'s physics-step section."""
    deg = 180.0 / math.pi
    lines = ["## Physics step checked", "",
             f"The first {check['size']} held-out test scenarios again with every law's tuned "
             f"parameters at a {check['factor']}× finer physics step "
             f"({1000 * check['check_physics_step_s']:g} ms against the study's "
             f"{1000 * check['physics_step_s']:g} ms; the controller still runs every "
             f"{1000 * check['control_period_s']:g} ms, the disturbances are the same), "
             f"{check['runs']} runs in {check['seconds']:.0f} s "
             f"([{check['runs_file']}]({check['runs_file']})). Flagged: a median that moves "
             f"by more than {100 * check['threshold']:g} %, or a pairwise decision that "
             "changes.", ""]
    if check["flagged"]:
        lines += ["**FLAGGED: the physics step is too coarse for these conclusions** — "
                  + "; ".join(check["flagged"]) + ". Rerun the study with a finer "
                  "`--physics-step-ms` until neither happens.", ""]
    else:
        lines += [f"Neither happens: every median within {100 * check['threshold']:g} %, "
                  "every pairwise decision the same.", ""]
    for g, st in check["structures"].items():
        lines += [f"| {g} gains: controller | median, study's step [deg] | median, finer "
                  "[deg] | change |", "|---|---|---|---|"]
        for c, r in st["laws"].items():
            mark = " **> threshold**" if r["over_threshold"] else ""
            lines.append(f"| {label(c)} | {r['median_rms_error_rad'] * deg:.5g} | "
                         f"{r['median_rms_error_rad_fine'] * deg:.5g} | "
                         f"{100 * r['relative_change']:+.3f} %{mark} |")
        changed = [d for d in st["decisions"] if d["changed"]]
        n = len(st["decisions"])
        lines += ["", f"Pairwise decisions ({n // len(TABLES)} pairs × plain and "
                  f"constrained): {len(changed)} changed"
                  + ("" if not changed else ": " + "; ".join(
                      f"{d['pair'].replace('_vs_', ' vs ')} ({d['table']}) {d['decision']} → "
                      f"{d['decision_fine']}" for d in changed)) + ".", ""]
    return lines
