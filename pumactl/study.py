"""The whole experiment: tune every controller alike, test on held-out scenarios, report.

``study(out_dir)`` answers the question a reviewer asks of the paper's claim: *tuned as well
as each can be, under the same constraints, on scenarios none of them was tuned on, which
controller tracks best, and when?*

1. **Tuning** (:func:`pumactl.tune.tune`): pd, pid, flc and fpid, each with the same budget
   (``trials``), seed, training scenarios (the paper's four), hardware (``puma``) and
   constraints (no divergence, torque chatter ≤ 1.0 N·m, saturation ≤ 1 %). A second,
   tighter chatter bound (0.5 N·m) is applied to the *same* trials: the best trial that also
   meets it is that controller's "tight" tuning (no extra search, same budget).
2. **Held-out test set**: ``test_size`` scenarios drawn with their own seeds (disjoint from
   the training runs', which are all 0): payload 0–10 kg at a random flange offset
   (x, y in ±5 cm, z in 0–20 cm of the link-6 frame), nominal-model mass/inertia error
   ±20 %, a constant, step, sine or band-limited noise disturbance of 0–50 % of the move's
   peak torque, and a fresh sensor-noise seed of the ``puma`` profile.
3. **Evaluation**: every controller with its default, tuned and tight-tuned parameters on
   every test scenario (the default is the slope-matched baseline of the paper
   reproduction).
4. **Statistics** (:mod:`pumactl.stats`): median, 90th percentile and mean of the test RMS
   error; pairwise win rates with percentile-bootstrap 95 % intervals; results by scenario
   class; a verdict computed from these numbers.

Everything is resumable: the tunes live in ``DIR/tune_<controller>/``, the test runs in
``DIR/test_runs.csv`` (keyed by the run's parameters); a killed study rerun with the same
command continues where it stopped.

Outputs: ``DIR/study.json``, ``DIR/index.md``, ``DIR/index.html``, ``DIR/pareto.png``,
``DIR/test_rms_error.png`` and each tune's files.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pumactl import stats
from pumactl.config import DEFAULT_DURATION_S, DEFAULT_HOLD_S
from pumactl.controllers.registry import BUILTIN, get_controller, label
from pumactl.io import atomic_write_text
from pumactl.tune import (
    CHATTER_BOUND_NM,
    SATURATION_BOUND,
    TIGHT_CHATTER_BOUND_NM,
    TRAINING_SCENARIOS,
    tune,
)

__all__ = ["FULL", "QUICK", "STUDY_CONTROLLERS", "study", "held_out_set"]

STUDY_CONTROLLERS: tuple[str, ...] = tuple(k for k, e in BUILTIN.items() if e.kind == "outer")
"""The controllers every study tunes and tests: the computed-torque family of the paper's
comparison, pd, pid, flc, fpid (the built-in torque laws such as pdg are not studied)."""

FULL: dict[str, int] = {"trials": 200, "test_size": 400}
"""Budget of the default study: trials per controller, held-out test scenarios."""
QUICK: dict[str, int] = {"trials": 16, "test_size": 60}
"""Budget of ``--quick`` (same code path, fewer trials and scenarios)."""

TRAINING_SEEDS: dict[str, int] = {"run_seed": 0, "noise_seed": 0}
"""Seeds of every training run: the RunSpec seed and the puma profile's sensor-noise seed."""

DISTURBANCE_KINDS = ("constant", "step", "sine", "noise")
GROSS_FAILURE_RAD = math.radians(1.0)
"""A test run whose RMS error exceeds 1° counts as a gross failure in the verdict."""
VARIANTS = ("default", "tuned", "tight")


def held_out_set(n: int, seed: int = 0) -> list[dict[str, Any]]:
    """``n`` held-out scenarios (plain dicts of :class:`~pumactl.sweep.RunSpec` fields plus
    ``noise_seed`` and ``kind``), drawn from ``SeedSequence([seed, 7919, i])``.

    Every scenario's run seed and sensor-noise seed is ≥ 1 and unique, so none equals a
    training seed (0).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"test_size must be an integer >= 1, got {n!r}")
    out = []
    used: set[int] = set(TRAINING_SEEDS.values())
    for i in range(int(n)):
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7919, i]))
        kind = DISTURBANCE_KINDS[int(rng.integers(0, len(DISTURBANCE_KINDS)))]
        amp = float(rng.uniform(0.0, 0.5))
        seeds = []
        while len(seeds) < 2:
            s = int(rng.integers(1, 2**62))
            if s not in used:
                used.add(s)
                seeds.append(s)
        out.append({
            "kind": kind,
            "payload_kg": float(rng.uniform(0.0, 10.0)),
            "payload_x_m": float(rng.uniform(-0.05, 0.05)),
            "payload_y_m": float(rng.uniform(-0.05, 0.05)),
            "payload_z_m": float(rng.uniform(0.0, 0.2)),
            "mass_error": float(rng.uniform(-0.2, 0.2)),
            "disturbance_scale": 0.0 if kind == "noise" else amp,
            "disturbance_kind": "constant" if kind == "noise" else kind,
            "noise_scale": amp if kind == "noise" else 0.0,
            "seed": seeds[0], "noise_seed": seeds[1],
        })
    return out


def _hardware_for(noise_seed: int) -> str:
    from pumactl.hardware import HARDWARE, HardwareProfile
    from pumactl.sweep import hardware_field

    base = HARDWARE["puma"].to_dict()
    base.pop("resolution_rad")
    return hardware_field(HardwareProfile.from_dict({**base, "noise_seed": noise_seed}))


def _spec(controller: str, scenario: Mapping[str, Any], params: Mapping[str, Any],
          duration_s: float, hold_s: float) -> Any:
    from pumactl.sweep import RunSpec

    fields = {k: v for k, v in scenario.items() if k not in ("kind", "noise_seed")}
    return RunSpec(controller, **fields, duration_s=duration_s, hold_s=hold_s,
                   hardware=_hardware_for(int(scenario["noise_seed"])), params=dict(params))


def _classes(scenario: Mapping[str, Any]) -> dict[str, str]:
    return {
        "load": "payload ≥ 5 kg" if scenario["payload_kg"] >= 5.0 else "payload < 5 kg",
        "disturbance": f"{scenario['kind']} disturbance",
        "model error": ("mass error ≥ 10 %" if abs(scenario["mass_error"]) >= 0.1
                        else "mass error < 10 %"),
    }


def _tight_params(result: Any, bound: float) -> tuple[dict[str, Any], dict[str, Any]]:
    """The best trial that also meets the tight chatter bound (the defaults if none does)."""
    best = None
    for row in result.trials:
        if row["feasible"] and row["torque_chatter_nm"] <= bound and \
                (best is None or row["objective"] < best["objective"]):
            best = row
    names = [t.name for t in get_controller(result.controller).tunable]
    if best is None:
        return {}, {"trial": None, "objective": None, "feasible": False}
    return ({n: float(best[n]) for n in names},
            {"trial": best["trial"], "objective": best["objective"], "feasible": True,
             "torque_chatter_nm": best["torque_chatter_nm"]})


def _check_budget(out: Path, budget: Mapping[str, int], seed: int, duration_s: float,
                  hold_s: float) -> None:
    """A ``study.json`` of another budget or settings is not replaced silently."""
    path = out / "study.json"
    try:
        old = json.loads(path.read_text(encoding="utf-8"))["settings"]
    except (OSError, ValueError, KeyError, TypeError):
        return
    new = {"trials": budget["trials"], "test_size": budget["test_size"], "seed": seed,
           "duration_s": duration_s, "hold_s": hold_s}
    diff = [f"{k}: {old.get(k)!r} -> {v!r}" for k, v in new.items() if old.get(k) != v]
    if diff:
        raise ValueError(f"{path} holds a study with other settings ({', '.join(diff[:3])}); "
                         "rerun it with the same options to resume, pass --overwrite to "
                         "replace it, or choose another --out")


def study(out_dir: str | Path, *, quick: bool = False, trials: int | None = None,
          test_size: int | None = None, seed: int = 0, duration_s: float = DEFAULT_DURATION_S,
          hold_s: float = DEFAULT_HOLD_S, backend: str = "batch", workers: int | None = None,
          progress: Callable[[str], None] | None = None,
          overwrite: bool = False) -> dict[str, Any]:
    """Run (or resume) the study; write its files to ``out_dir``; return ``study.json``'s data.

    Args:
        out_dir: output folder (resumed if it holds a study with the same settings).
        quick: the small budget :data:`QUICK` instead of :data:`FULL`.
        trials, test_size: override the budget.
        seed: seed of the tunes and of the test set.
        duration_s, hold_s: the move and hold of every run [s].
        backend, workers: how runs execute (:func:`pumactl.sweep.run_sweep`).
        progress: called with a short message at each stage.
        overwrite: replace a study (and its tunes) done with other settings or another
            budget; without it such a folder is refused (a rerun of the same study
            resumes).

    Raises:
        ValueError: bad arguments (naming them), or ``out_dir`` holds a study with another
            budget or settings (and not ``overwrite``).
    """
    from pumactl.sweep import run_sweep

    t_start = time.perf_counter()
    budget = dict(QUICK if quick else FULL)
    if trials is not None:
        budget["trials"] = trials
    if test_size is not None:
        budget["test_size"] = test_size
    say = progress or (lambda msg: None)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"output directory {str(out)!r} exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    if not overwrite:
        _check_budget(out, budget, seed, duration_s, hold_s)
    scenarios = held_out_set(budget["test_size"], seed)

    tuned: dict[str, Any] = {}
    for c in STUDY_CONTROLLERS:
        t0 = time.perf_counter()
        say(f"tuning {label(c)} ({budget['trials']} trials)")
        tuned[c] = tune(c, trials=budget["trials"], seed=seed, out_dir=out / f"tune_{c}",
                        duration_s=duration_s, hold_s=hold_s, backend=backend,
                        workers=workers, overwrite=overwrite)
        say(f"tuned {label(c)} in {time.perf_counter() - t0:.0f} s: objective "
            f"{tuned[c].objective:.4g} rad (default {tuned[c].default_objective:.4g})")

    variants: dict[str, dict[str, dict[str, Any]]] = {}
    tight_info: dict[str, Any] = {}
    for c in STUDY_CONTROLLERS:
        tight, info = _tight_params(tuned[c], TIGHT_CHATTER_BOUND_NM)
        tight_info[c] = info
        variants[c] = {"default": {}, "tuned": tuned[c].params, "tight": tight}

    say(f"testing {len(STUDY_CONTROLLERS)} controllers x {len(VARIANTS)} parameter sets on "
        f"{len(scenarios)} held-out scenarios")
    specs = {(c, v, i): _spec(c, sc, variants[c][v], duration_s, hold_s)
             for c in STUDY_CONTROLLERS for v in VARIANTS for i, sc in enumerate(scenarios)}
    rows = run_sweep(list(specs.values()), out / "test_runs.csv", backend=backend,
                     workers=workers, progress=progress is not None)
    by_key = {r["key"]: r for r in rows}
    rms = {(c, v): np.array([float(by_key[specs[(c, v, i)].key()]["rms_error_rad"])
                             for i in range(len(scenarios))])
           for c in STUDY_CONTROLLERS for v in VARIANTS}
    failed = {k: int(np.sum(~np.isfinite(x))) for k, x in rms.items()}

    data = _report(out, tuned, variants, tight_info, scenarios, rms, failed, seed, budget,
                   duration_s, hold_s)
    data["wall_time_s"] = time.perf_counter() - t_start
    atomic_write_text(out / "study.json", json.dumps(data, indent=1))
    md = index_markdown(data)
    atomic_write_text(out / "index.md", md)
    from pumactl.report_html import markdown_report

    markdown_report(out, md)
    say(f"wrote {out / 'study.json'}, {out / 'index.md'} and {out / 'index.html'}")
    return data


def _ranked(a: np.ndarray) -> np.ndarray:
    """RMS errors with a diverged run (NaN) as the worst possible value (finite, as
    :func:`pumactl.stats.win_scores` needs): it loses to any finished run, ties another."""
    return np.where(np.isfinite(a), a, 1e300)


def _wins(a: np.ndarray, b: np.ndarray, seed: int) -> dict[str, Any]:
    return stats.win_rate(_ranked(a), _ranked(b), seed=seed)


def _report(out: Path, tuned: Mapping[str, Any], variants: Mapping[str, Any],
            tight_info: Mapping[str, Any], scenarios: Sequence[Mapping[str, Any]],
            rms: Mapping[tuple[str, str], np.ndarray], failed: Mapping[Any, int], seed: int,
            budget: Mapping[str, int], duration_s: float, hold_s: float) -> dict[str, Any]:
    from pumactl import plots

    controllers: dict[str, Any] = {}
    for c in STUDY_CONTROLLERS:
        controllers[c] = {
            "label": label(c),
            "params": variants[c]["tuned"],
            "train_objective": tuned[c].objective,
            "default_train_objective": tuned[c].default_objective,
            "tight_params": variants[c]["tight"], "tight": tight_info[c],
            **{key: stats.summary(rms[(c, v)], gross_above=GROSS_FAILURE_RAD)
               for key, v in (("test", "tuned"), ("test_default", "default"),
                              ("test_tight", "tight"))},
            "failed_test_runs": {v: failed[(c, v)] for v in VARIANTS},
        }
    pairwise: dict[str, Any] = {}
    for v, suffix in (("tuned", ""), ("default", "__default"), ("tight", "__tight")):
        for i, a in enumerate(STUDY_CONTROLLERS):
            for b in STUDY_CONTROLLERS[i + 1:]:
                pairwise[f"{a}_vs_{b}{suffix}"] = _wins(rms[(a, v)], rms[(b, v)], seed)
    by_class: dict[str, dict[str, dict[str, float]]] = {}
    labels = [_classes(s) for s in scenarios]
    for axis in ("load", "disturbance", "model error"):
        for cls in sorted({lab[axis] for lab in labels}):
            idx = np.array([lab[axis] == cls for lab in labels])
            by_class[f"{axis}: {cls}"] = {
                "n": int(idx.sum()),
                **{c: float(np.nanmedian(rms[(c, "tuned")][idx])) for c in STUDY_CONTROLLERS},
                **{f"{c}_default": float(np.nanmedian(rms[(c, "default")][idx]))
                   for c in STUDY_CONTROLLERS},
                **{f"flc_vs_{b}_win_rate": float(np.mean(stats.win_scores(
                    _ranked(rms[("flc", "tuned")][idx]), _ranked(rms[(b, "tuned")][idx]))))
                   for b in ("pd", "pid")},
            }
    points = {}
    for c in STUDY_CONTROLLERS:
        xs, ys = [], []
        for row in tuned[c].trials:
            per = row.get("per_scenario_rms_error_rad") or []
            if per and all(map(math.isfinite, per)) and row["saturation_fraction"] is not None \
                    and row["saturation_fraction"] <= SATURATION_BOUND:
                xs.append(row["torque_chatter_nm"])
                ys.append(float(np.mean(per)))
        points[c] = (xs, ys)
    plots.plot_pareto(points, out / "pareto.png",
                      title="Tuning trials: objective against torque chatter (puma hardware)",
                      bounds=(TIGHT_CHATTER_BOUND_NM, CHATTER_BOUND_NM), overwrite=True)
    plots.plot_metric_distribution(
        {c: rms[(c, "tuned")] for c in STUDY_CONTROLLERS},
        {c: rms[(c, "default")] for c in STUDY_CONTROLLERS}, out / "test_rms_error.png",
        title=f"Held-out test set ({len(scenarios)} scenarios): RMS error per scenario",
        overwrite=True)
    data = {
        "controllers": controllers, "pairwise": pairwise, "by_class": by_class,
        "settings": {
            "trials": budget["trials"], "test_size": budget["test_size"], "seed": seed,
            "duration_s": duration_s, "hold_s": hold_s, "hardware": "puma",
            "training_scenarios": list(TRAINING_SCENARIOS),
            "chatter_bound_nm": CHATTER_BOUND_NM,
            "tight_chatter_bound_nm": TIGHT_CHATTER_BOUND_NM,
            "saturation_bound": SATURATION_BOUND,
        },
        "training_seeds": dict(TRAINING_SEEDS),
        "test_seeds": {"run_seeds": [int(s["seed"]) for s in scenarios],
                       "noise_seeds": [int(s["noise_seed"]) for s in scenarios]},
        "test_scenarios": list(scenarios),
        "files": {"pareto": "pareto.png", "test_rms_error": "test_rms_error.png",
                  **{f"tune_{c}": f"tune_{c}/best_params.json" for c in STUDY_CONTROLLERS}},
    }
    data["verdict"] = verdict(data)
    return data


def _pct(x: float) -> str:
    return f"{100 * x:.0f} %"


def _ci(w: Mapping[str, Any]) -> str:
    lo, hi = w["ci95"]
    return f"{_pct(w['win_rate'])} (95 % CI {_pct(lo)}–{_pct(hi)})"


def verdict(data: Mapping[str, Any]) -> str:
    """The verdict paragraph, computed from the study's numbers."""
    c = data["controllers"]
    p = data["pairwise"]
    s = data["settings"]
    deg = 180.0 / math.pi

    def med(name: str, key: str = "test") -> str:
        return f"{c[name][key]['median_rms_error_rad'] * deg:.3g}°"

    best = min(STUDY_CONTROLLERS, key=lambda n: c[n]["test"]["median_rms_error_rad"])
    beats = []
    for b in ("pd", "pid"):
        w = p[f"{b}_vs_flc"]  # share where b beats flc
        flc_wins = 1.0 - w["win_rate"]
        lo, hi = 1.0 - w["ci95"][1], 1.0 - w["ci95"][0]
        beats.append((b, flc_wins, lo, hi))
    claim = all(lo > 0.5 for _, _, lo, _ in beats)
    parts = [
        f"Each controller was tuned with the same budget ({s['trials']} trials), seed, training "
        f"scenarios (the paper's four) and constraints (puma hardware, torque chatter ≤ "
        f"{s['chatter_bound_nm']:g} N·m, saturation ≤ {100 * s['saturation_bound']:g} %), then "
        f"tested on {s['test_size']} held-out scenarios. Median test RMS error: PD-CTC "
        f"{med('pd')}, PID-CTC {med('pid')}, FLC {med('flc')}, fuzzy PID {med('fpid')} "
        f"(defaults: {med('pd', 'test_default')}, {med('pid', 'test_default')}, "
        f"{med('flc', 'test_default')}, {med('fpid', 'test_default')}); the best is "
        f"{label(best)}.",
    ]
    flc_pd, flc_pid = beats
    parts.append(
        f"The tuned FLC tracks better than tuned PD-CTC in {_pct(flc_pd[1])} of the test "
        f"scenarios (95 % CI {_pct(flc_pd[2])}–{_pct(flc_pd[3])}) and better than tuned "
        f"PID-CTC in {_pct(flc_pid[1])} ({_pct(flc_pid[2])}–{_pct(flc_pid[3])}).")
    classes = []
    for name, row in data["by_class"].items():
        if row["n"] >= 5 and row["flc_vs_pd_win_rate"] > 0.5 and row["flc_vs_pid_win_rate"] > 0.5:
            classes.append(f"{name} (n = {row['n']}: {_pct(row['flc_vs_pd_win_rate'])} vs "
                           f"PD-CTC, {_pct(row['flc_vs_pid_win_rate'])} vs PID-CTC)")
    if claim:
        parts.append("So the paper's claim holds on this test set: the FLC beats both "
                     "computed-torque controllers with confidence.")
    elif classes:
        parts.append("The paper's claim does not hold overall; the FLC beats both CTCs in a "
                     "majority of the scenarios only in these classes: " + "; ".join(classes)
                     + ".")
    else:
        parts.append("The paper's claim does not hold: in no scenario class (load, "
                     "disturbance kind, model error) does the tuned FLC beat both tuned "
                     "CTCs in a majority of the scenarios.")
    tight = [(b, 1.0 - p[f"{b}_vs_flc__tight"]["win_rate"]) for b in ("pd", "pid")]
    parts.append(
        f"With the tighter chatter bound ({s['tight_chatter_bound_nm']:g} N·m, the best of "
        f"the same trials that meet it) the FLC beats PD-CTC in {_pct(tight[0][1])} and "
        f"PID-CTC in {_pct(tight[1][1])} of the scenarios (median test RMS: PD-CTC "
        f"{med('pd', 'test_tight')}, PID-CTC {med('pid', 'test_tight')}, FLC "
        f"{med('flc', 'test_tight')}, fuzzy PID {med('fpid', 'test_tight')}), so the verdict "
        + ("does not change with the bound." if (all(w > 0.5 for _, w in tight) == claim)
           else "changes with the bound: it is sensitive to how much chatter is allowed."))
    fp = p["pid_vs_fpid"]
    parts.append(f"Of the two laws with integral action, tuned PID-CTC beats the tuned fuzzy "
                 f"PID in {_ci(fp)} of the scenarios.")
    gross = {n: c[n]["test"].get("gross_failures", 0) for n in STUDY_CONTROLLERS}
    if any(gross.values()):
        parts.append(
            "Tails matter as well as medians: test scenarios with an RMS error above 1° — "
            + ", ".join(f"{label(n)} {gross[n]}" for n in STUDY_CONTROLLERS)
            + f" of {s['test_size']} (90th percentiles: "
            + ", ".join(f"{label(n)} {c[n]['test']['p90_rms_error_rad'] * deg:.3g}°"
                        for n in STUDY_CONTROLLERS) + ").")
    return " ".join(parts)


def index_markdown(data: Mapping[str, Any]) -> str:
    """``index.md``: the tables, the verdict and links to every figure and file."""
    deg = 180.0 / math.pi
    s = data["settings"]
    lines = ["# pumactl study: tuned controllers on held-out scenarios", "",
             f"{s['trials']} tuning trials per controller (seed {s['seed']}, "
             f"{s['hardware']} hardware, training scenarios: "
             f"{', '.join(s['training_scenarios'])}), {s['test_size']} held-out test "
             f"scenarios; {s['duration_s']:g} s move + {s['hold_s']:g} s hold. Errors in "
             "degrees (study.json holds radians).", "", "## Verdict", "", data["verdict"], "",
             "## Per controller", "",
             "| controller | train objective tuned (default) [deg] | test median [deg] | "
             "test p90 [deg] | test median, default [deg] | test median, tight bound [deg] |",
             "|---|---|---|---|---|---|"]
    for c in data["controllers"].values():
        lines.append(
            f"| {c['label']} | {c['train_objective'] * deg:.4g} "
            f"({c['default_train_objective'] * deg:.4g}) | "
            f"{c['test']['median_rms_error_rad'] * deg:.4g} | "
            f"{c['test']['p90_rms_error_rad'] * deg:.4g} | "
            f"{c['test_default']['median_rms_error_rad'] * deg:.4g} | "
            f"{c['test_tight']['median_rms_error_rad'] * deg:.4g} |")
    lines += ["", "Tuned parameters:", ""]
    for name, c in data["controllers"].items():
        ps = ", ".join(f"{k} = {v:.4g}" for k, v in c["params"].items())
        lines.append(f"- {c['label']}: {ps} ([best_params.json](tune_{name}/best_params.json),"
                     f" [convergence](tune_{name}/convergence.png))")
    lines += ["", "## Pairwise win rates (share of test scenarios where A tracks better than B)",
              "", "| A vs B | tuned | default (slope-matched baseline) | tight chatter bound |",
              "|---|---|---|---|"]
    p = data["pairwise"]
    names = list(data["controllers"])
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            key = f"{a}_vs_{b}"
            lines.append(f"| {label(a)} vs {label(b)} | {_ci(p[key])} | "
                         f"{_ci(p[key + '__default'])} | {_ci(p[key + '__tight'])} |")
    lines += ["", "## By scenario class (median test RMS error [deg], tuned)", "",
              "| class | n | " + " | ".join(label(n) for n in names)
              + " | FLC beats PD-CTC | FLC beats PID-CTC |",
              "|---|---|" + "---|" * len(names) + "---|---|"]
    for cls, row in data["by_class"].items():
        lines.append(f"| {cls} | {row['n']} | "
                     + " | ".join(f"{row[n] * deg:.3g}" for n in names)
                     + f" | {_pct(row['flc_vs_pd_win_rate'])} | "
                     f"{_pct(row['flc_vs_pid_win_rate'])} |")
    lines += ["", "## Figures", "",
              "- [Pareto: objective against torque chatter, tuning trials](pareto.png)",
              "- [Test-set RMS error per scenario](test_rms_error.png)", "",
              "![Pareto](pareto.png)", "", "![Test RMS](test_rms_error.png)", ""]
    return "\n".join(lines)
