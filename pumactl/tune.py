"""Fair tuning: each controller's declared parameters tuned by Optuna under one set of limits.

``tune(controller, trials=N, seed=S, out_dir=DIR)`` searches the parameters the registry
declares tunable for the controller (:attr:`ControllerEntry.tunable`: pd ``kp, kv``; pid ``+ ki``;
flc ``e_scale, de_scale, u_scale``; fpid ``+ ki``; a user law what it declares), one value
shared by all six joints, on a log scale within the declared bounds.

**Objective**: the mean over the training scenarios (default the paper's four: nominal,
disturbance, 6 kg payload, both) of the run's overall RMS tracking error [rad] (RMS over all
samples and joints of ``e = q_d − q``), on the ``puma`` hardware profile by default, 5 s move
+ 1 s hold.

**Constraints**, the same for every controller (a trial that breaks one is *infeasible*: its
objective is recorded as :data:`INFEASIBLE` + the violation, so the search learns to avoid it,
and it can never be the best):

* no training run diverges (non-finite state or a MuJoCo warning);
* torque chatter (``torque_chatter_nm``: RMS of the applied torque above 20 Hz, the worst
  training scenario) ≤ ``chatter_bound_nm`` (default 1.0 N·m). On the ``puma`` profile every
  default controller makes 0.3–0.5 N·m from encoder quantisation and noise; chatter grows
  with the gains that see the noise (Kv above all), and what a real drive tolerates is a
  matter of heating and gear wear, not a sharp limit — so the bound allows about twice the
  defaults' chatter, and the study states its verdict for a second, tighter bound (0.5 N·m);
* saturation (``saturation_fraction``: the share of samples in which any joint sits at its
  torque limit, the worst training scenario) ≤ ``saturation_bound`` (default 0.01): a law
  that leans on the torque limits most of the time is not the computed-torque design the
  comparison is about.

With ``hardware="ideal"`` there is no noise, hence no chatter, and no torque limit: the
search is then bounded only by the declared parameter ranges (gains up to 1e4 s⁻²), which
keep the problem well posed; expect the tuned gains at the top of the ranges.

**Reproducible and resumable**: the record of completed trials lives in ``DIR/study.db``
(Optuna's SQLite storage) and every closed-loop run in ``DIR/runs.csv`` (the sweep table,
keyed by the run's parameters). Trials are proposed in rounds of ``batch`` (default 8) whose
runs go to the backend at once; round ``r`` is proposed by an in-memory Optuna study holding
only the completed rounds before it, trial ``k`` by a TPE sampler seeded with ``(seed, k)``.
So the same command and seed give the same trials, and a tune killed at any moment and
started again with the same command proposes the interrupted round again (same history,
same seeds: the same parameters), records only its missing trials, and reads every run
already in ``runs.csv`` instead of repeating it: it ends with exactly ``N`` completed trials
and the same best as an uninterrupted tune. Trial 0 is the registry's default parameters, so
the tuned controller is never worse than its default on the training objective.

Outputs in ``DIR``: ``best_params.json`` (``{"controller", "params", "objective",
"constraints", "trials", "seed", "hardware", "scenarios", ...}``; the objective is recomputed
with the serial loop, so ``pumactl simulate --params best_params.json`` on the training
scenarios gives it exactly), ``trials.csv`` (one row per completed trial) and
``convergence.png`` (best feasible objective against trial).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pumactl.config import DEFAULT_DURATION_S, DEFAULT_HOLD_S
from pumactl.controllers.registry import ControllerEntry, get_controller
from pumactl.io import atomic_write_text, locked_dir
from pumactl.scenarios import PAPER_SCENARIOS

__all__ = [
    "CHATTER_BOUND_NM", "INFEASIBLE", "SATURATION_BOUND", "TRAINING_SCENARIOS", "TuneResult",
    "scenario_spec", "training_specs", "tune",
]

CHATTER_BOUND_NM: float = 1.0
"""Default bound on the worst training run's torque chatter [N·m]."""
TIGHT_CHATTER_BOUND_NM: float = 0.5
"""The second, tighter chatter bound the study reports [N·m]."""
SATURATION_BOUND: float = 0.01
"""Default bound on the worst training run's saturation fraction."""
INFEASIBLE: float = 10.0
"""Objective [rad] recorded for an infeasible trial, plus its violation (≫ any feasible one)."""
TRAINING_SCENARIOS: tuple[str, ...] = PAPER_SCENARIOS
"""Default training scenarios: the paper's four."""
DEFAULT_BATCH = 8

_SCENARIO_SPECS: dict[str, dict[str, Any]] = {
    "nominal": {},
    "disturbance": {"disturbance_scale": 0.1},
    "payload": {"payload_kg": 6.0},
    "disturbance+payload": {"payload_kg": 6.0, "disturbance_scale": 0.1},
    "step": {"disturbance_scale": 0.1, "disturbance_kind": "step"},
    "sine": {"disturbance_scale": 0.1, "disturbance_kind": "sine"},
}
"""Named scenarios as sweep specs: ``disturbance_scale`` 0.1 is exactly the paper's ``tau_d``
and ``payload_kg`` 6 sits at the paper's ``[0, 0, 0.1]`` m (the step switches on at half the
move, 2.5 s, as the named ``step`` scenario does)."""


def scenario_spec(name: str, controller: str, *, hardware: str = "puma",
                  params: Mapping[str, Any] | None = None, duration_s: float = DEFAULT_DURATION_S,
                  hold_s: float = DEFAULT_HOLD_S) -> Any:
    """The :class:`~pumactl.sweep.RunSpec` of a named training scenario.

    Raises:
        ValueError: a scenario that has no spec form (lists the valid ones).
    """
    from pumactl.sweep import RunSpec

    if name not in _SCENARIO_SPECS:
        raise ValueError(f"scenario {name!r} cannot be a training scenario; valid: "
                         f"{', '.join(_SCENARIO_SPECS)}")
    return RunSpec(controller, **_SCENARIO_SPECS[name], duration_s=duration_s, hold_s=hold_s,
                   hardware=hardware, params=dict(params or {}))


def training_specs(controller: str, params: Mapping[str, Any], scenarios: Sequence[str], *,
                   hardware: str, duration_s: float, hold_s: float) -> list[Any]:
    """One spec per training scenario for ``params``."""
    return [scenario_spec(s, controller, hardware=hardware, params=params,
                          duration_s=duration_s, hold_s=hold_s) for s in scenarios]


@dataclass
class TuneResult:
    """What :func:`tune` found (also written to ``DIR/best_params.json``)."""

    controller: str
    params: dict[str, Any]
    objective: float
    default_objective: float
    feasible: bool
    trials: list[dict[str, Any]] = field(default_factory=list)
    files: dict[str, Path] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)


def _check_int(name: str, value: Any, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")
    return int(value)


def _check_bound(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number > 0, got {value!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return x


def _hardware_name(hardware: Any) -> str:
    from pumactl.sweep import hardware_field

    return hardware_field(hardware)


def evaluate(rows: Sequence[Mapping[str, Any]], *, chatter_bound_nm: float,
             saturation_bound: float) -> dict[str, Any]:
    """Objective and constraints of one trial from its training rows (one per scenario)."""
    rms = [float(r["rms_error_rad"]) for r in rows]
    diverged = [r for r in rows if r.get("status") != "ok" or not all(map(math.isfinite, rms))]
    chatter = max((float(r["torque_chatter_nm"]) for r in rows), default=math.nan)
    saturation = max((float(r["saturation_fraction"]) for r in rows), default=math.nan)
    out = {"per_scenario_rms_error_rad": rms, "torque_chatter_nm": chatter,
           "saturation_fraction": saturation, "diverged": len(diverged)}
    if diverged:
        out.update(objective=INFEASIBLE * 10.0, feasible=False, violation="diverged")
        return out
    mean = float(np.mean(rms))
    violation = max(0.0, chatter - chatter_bound_nm) / chatter_bound_nm + \
        max(0.0, saturation - saturation_bound) / saturation_bound
    feasible = violation == 0.0
    out.update(objective=mean if feasible else INFEASIBLE + violation, feasible=feasible,
               mean_rms_error_rad=mean,
               violation="" if feasible else
               ("chatter" if chatter > chatter_bound_nm else "saturation"))
    return out


def _distributions(entry: ControllerEntry) -> dict[str, Any]:
    import optuna

    if not entry.tunable:
        raise ValueError(f"controller {entry.name!r} declares no tunable parameters; give its "
                         "class a 'tunable' attribute, e.g. [(\"kp\", 1.0, 1e4)]")
    return {t.name: optuna.distributions.FloatDistribution(t.low, t.high, log=t.log)
            for t in entry.tunable}


def _sampler(seed: int, index: int) -> Any:
    import optuna

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.samplers.TPESampler(
            seed=int(np.random.SeedSequence([seed, index]).generate_state(1)[0]),
            n_startup_trials=8, multivariate=True)


def _open_study(out: Path, name: str, overwrite: bool = False) -> Any:
    """The study record ``out/study.db``; a damaged one is a ``ValueError`` naming it, or,
    with ``overwrite``, removed and started afresh."""
    import sqlite3

    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    path = (out / "study.db").resolve()

    def connect() -> sqlite3.Connection:
        # WAL with synchronous=NORMAL: a commit survives a killed process (what resuming
        # needs) without an fsync per commit (17 ms each here; a trial makes several).
        conn = sqlite3.connect(str(path), timeout=60.0)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=NORMAL")
        return conn

    def open_() -> Any:
        storage = optuna.storages.RDBStorage(f"sqlite:///{path}",
                                             engine_kwargs={"creator": connect})
        # the record only: every round is proposed by an in-memory study (see tune)
        return optuna.create_study(study_name=name, storage=storage, load_if_exists=True,
                                   direction="minimize")

    try:
        return open_()
    except Exception as exc:  # sqlite3.DatabaseError, sqlalchemy's, optuna's
        if not overwrite:
            raise ValueError(f"{path} is not a readable Optuna study ({type(exc).__name__}: "
                             f"{' '.join(str(exc).split())[:120]}); pass --overwrite to start "
                             "the tune afresh (runs.csv is kept and reused)") from None
    for suffix in ("", "-wal", "-shm", "-journal"):
        with contextlib.suppress(FileNotFoundError):
            Path(f"{path}{suffix}").unlink()
    return open_()


def _settings(entry: ControllerEntry, seed: int, hardware: str, scenarios: Sequence[str],
              duration_s: float, hold_s: float, chatter_bound_nm: float,
              saturation_bound: float, batch: int) -> dict[str, Any]:
    return {"controller": entry.name, "seed": seed, "hardware": hardware,
            "scenarios": list(scenarios), "duration_s": duration_s, "hold_s": hold_s,
            "chatter_bound_nm": chatter_bound_nm, "saturation_bound": saturation_bound,
            "batch": batch,
            "tunable": [[t.name, t.low, t.high, t.log] for t in entry.tunable]}


def tune(controller: str, *, trials: int, seed: int = 0, out_dir: str | Path,
         hardware: Any = "puma", scenarios: Sequence[str] = TRAINING_SCENARIOS,
         duration_s: float = DEFAULT_DURATION_S,
         hold_s: float = DEFAULT_HOLD_S,
         chatter_bound_nm: float = CHATTER_BOUND_NM, saturation_bound: float = SATURATION_BOUND,
         backend: str = "batch", workers: int | None = None, batch: int = DEFAULT_BATCH,
         progress: Callable[[int, int, float], None] | None = None,
         overwrite: bool = False) -> TuneResult:
    """Tune ``controller`` (see the module docstring) and write the outputs to ``out_dir``.

    Args:
        controller: a registry name or ``package.module:ClassName`` with declared tunables.
        trials: number of completed trials, ≥ 1 (trial 0 is the default parameters).
        seed: seed of the search, ≥ 0.
        out_dir: output folder; an existing tune there is resumed when the settings match.
        hardware: hardware profile of the training runs (default ``puma``).
        scenarios: training scenarios (named; see :func:`scenario_spec`).
        duration_s, hold_s: the move and hold of each run [s].
        chatter_bound_nm, saturation_bound: the constraints.
        backend, workers: how the runs are executed (see :func:`pumactl.sweep.run_sweep`).
        batch: trials proposed per round (their runs execute together).
        progress: ``progress(done, total, best_objective)`` after each round.
        overwrite: replace the outputs of a finished tune with different settings.

    Returns:
        A :class:`TuneResult`.

    Raises:
        ValueError: bad arguments, or ``out_dir`` holds a tune with other settings (and not
            ``overwrite``).
        OutputBusyError: another tune is running in ``out_dir``.
    """
    entry = get_controller(controller)
    trials = _check_int("trials", trials, 1)
    seed = _check_int("seed", seed, 0)
    batch = _check_int("batch", batch, 1)
    chatter_bound_nm = _check_bound("chatter_bound_nm", chatter_bound_nm)
    saturation_bound = _check_bound("saturation_bound", saturation_bound)
    scenarios = list(scenarios)
    if not scenarios:
        raise ValueError("scenarios must name at least one training scenario")
    for s in scenarios:
        scenario_spec(s, entry.name)  # validates the name
    hw = _hardware_name(hardware)
    distributions = _distributions(entry)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"output directory {str(out)!r} exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    settings = _settings(entry, seed, hw, scenarios, float(duration_s), float(hold_s),
                         chatter_bound_nm, saturation_bound, batch)
    # one tune per folder: a second one (an --overwrite above all) must not delete the
    # study.db and runs.csv of a tune that is running
    with locked_dir(out, "tune"):
        _check_settings(out, settings, trials, overwrite)
        _check_budget(out, trials, overwrite)
        _open_study(out, f"tune-{entry.name}", overwrite)  # a damaged record: say so now
        return _tune(entry, out, settings, trials, seed, batch, scenarios, hw, duration_s,
                     hold_s, chatter_bound_nm, saturation_bound, backend, workers,
                     distributions, progress)


def _tune(entry: ControllerEntry, out: Path, settings: dict[str, Any], trials: int, seed: int,
          batch: int, scenarios: list[str], hw: str, duration_s: float, hold_s: float,
          chatter_bound_nm: float, saturation_bound: float, backend: str,
          workers: int | None, distributions: dict[str, Any],
          progress: Callable[[int, int, float], None] | None) -> TuneResult:
    """The body of :func:`tune`, under its folder lock."""
    from pumactl.sweep import run_sweep

    defaults = entry.default_params()
    first = {n: float(np.mean(defaults[n])) for n in distributions}
    study = _open_study(out, f"tune-{entry.name}")
    runs_csv = out / "runs.csv"

    def rows_for(param_sets: list[dict[str, Any]]) -> list[list[dict[str, Any]]]:
        specs = [training_specs(entry.name, p, scenarios, hardware=hw, duration_s=duration_s,
                                hold_s=hold_s) for p in param_sets]
        flat = [s for group in specs for s in group]
        rows = run_sweep(flat, runs_csv, backend=backend, workers=workers, progress=False)
        by_key = {r["key"]: r for r in rows}
        return [[by_key[s.key()] for s in group] for group in specs]

    import optuna

    while True:
        record = _record(study)  # index -> completed trial, first occurrence
        if len(record) >= trials and all(i in record for i in range(trials)):
            break
        # the next round is the first one with a trial missing: proposed again in full from
        # the completed rounds before it (same history, same seeds: the same parameters), so
        # a round cut short by a kill resumes to exactly what an uninterrupted tune records
        start = min(i for i in range(trials) if i not in record) // batch * batch
        stop = min(start + batch, trials)
        proposer = optuna.create_study(direction="minimize")
        proposer.add_trials([record[i] for i in range(start)])
        asked = []
        for index in range(start, stop):
            proposer.sampler = _sampler(seed, index)
            if index == 0:
                proposer.enqueue_trial(first, skip_if_exists=False)
            asked.append((index, proposer.ask(distributions)))
        todo = [(index, t) for index, t in asked if index not in record]
        results = rows_for([dict(t.params) for _, t in todo])
        for (index, trial), rows in zip(todo, results, strict=True):
            ev = evaluate(rows, chatter_bound_nm=chatter_bound_nm,
                          saturation_bound=saturation_bound)
            study.add_trial(optuna.trial.create_trial(
                params=dict(trial.params), distributions=distributions,
                value=ev["objective"], user_attrs={"index": index, "eval": {k: ev.get(k) for k in (
                    "feasible", "torque_chatter_nm", "saturation_fraction", "violation",
                    "per_scenario_rms_error_rad", "diverged")}}))
        if progress is not None:
            comp = list(_record(study).values())
            progress(min(len(comp), trials), trials, min(t.value for t in comp))

    return _finish(study, entry, out, settings, trials, first)


def _record(study: Any) -> dict[int, Any]:
    """The completed trials by their index (the first one recorded for each index)."""
    import optuna

    out: dict[int, Any] = {}
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)):
        out.setdefault(int(t.user_attrs.get("index", t.number)), t)
    return dict(sorted(out.items()))


def _complete(study: Any) -> list[Any]:
    return list(_record(study).values())


def _check_settings(out: Path, settings: dict[str, Any], trials: int, overwrite: bool) -> None:
    path = out / "tune_settings.json"
    if path.exists():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            old = None
        if old != settings:
            if not overwrite:
                raise ValueError(
                    f"{out} holds a tune with other settings ({path.name} differs: "
                    f"{_diff(old, settings)}); rerun with the same settings to resume, choose "
                    "another --out, or pass --overwrite to start afresh")
            for name in ("study.db", "runs.csv", "tune_settings.json", "best_params.json",
                         "trials.csv", "convergence.png"):
                with contextlib.suppress(FileNotFoundError):
                    (out / name).unlink()
    atomic_write_text(path, json.dumps(settings, indent=1, sort_keys=True))


def _check_budget(out: Path, trials: int, overwrite: bool) -> None:
    """A ``best_params.json`` of another number of trials is not replaced silently."""
    path = out / "best_params.json"
    if overwrite or not path.is_file():
        return
    try:
        old = json.loads(path.read_text(encoding="utf-8")).get("trials")
    except (OSError, ValueError, AttributeError):
        return
    if isinstance(old, int) and old != trials:
        raise ValueError(f"{path} holds the best of {old} trials, this tune asks for {trials}; "
                         f"rerun with --trials {old}, pass --overwrite to replace it (the "
                         "trials done are kept and resumed), or choose another --out")


def _diff(old: Any, new: dict[str, Any]) -> str:
    if not isinstance(old, dict):
        return "unreadable"
    keys = [k for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
    return ", ".join(f"{k}: {old.get(k)!r} -> {new.get(k)!r}" for k in keys[:3])


def recompute_objective(controller: str, params: Mapping[str, Any], scenarios: Sequence[str],
                        *, hardware: str, duration_s: float, hold_s: float) -> list[float]:
    """Each training scenario's overall RMS error [rad] from the serial ``simulate()``."""
    from pumactl.sim.guards import SimulationDiverged
    from pumactl.sim.serial import simulate
    from pumactl.sweep import spec_hardware

    out = []
    for s in scenarios:
        spec = scenario_spec(s, controller, hardware=hardware, params=params,
                             duration_s=duration_s, hold_s=hold_s)
        try:
            r = simulate(controller, s, duration_s=duration_s, hold_s=hold_s,
                         hardware=spec_hardware(spec), gains=dict(params))
        except SimulationDiverged:
            out.append(math.nan)
            continue
        out.append(r.metrics()["overall"]["rms_error_rad"])
    return out


def _finish(study: Any, entry: ControllerEntry, out: Path, settings: dict[str, Any],
            trials: int, first: dict[str, float]) -> TuneResult:
    """Best trial, ``best_params.json``, ``trials.csv`` and the convergence figure; the run's
    settings (hardware, scenarios, timing, bounds) are those of :func:`_settings`."""
    hw, scenarios = settings["hardware"], settings["scenarios"]
    duration_s, hold_s = settings["duration_s"], settings["hold_s"]
    comp = _complete(study)[:trials]
    table = []
    best = None
    for t in comp:
        ev = t.user_attrs.get("eval", {})
        row = {"trial": t.user_attrs.get("index", t.number), **dict(t.params),
               "objective": t.value, "feasible": bool(ev.get("feasible")),
               "torque_chatter_nm": ev.get("torque_chatter_nm"),
               "saturation_fraction": ev.get("saturation_fraction"),
               "violation": ev.get("violation") or "",
               "per_scenario_rms_error_rad": ev.get("per_scenario_rms_error_rad")}
        table.append(row)
        if row["feasible"] and (best is None or t.value < best[1].value):
            best = (row, t)
    default_row = table[0]
    if best is None:  # nothing feasible: report the least-violating trial, flagged
        t = min(comp, key=lambda t: t.value)
        best = (table[comp.index(t)], t)
    best_row, best_trial = best
    params = dict(best_trial.params)
    rms = recompute_objective(entry.name, params, scenarios, hardware=hw,
                              duration_s=duration_s, hold_s=hold_s)
    objective = float(np.mean(rms))
    summary = {
        "controller": entry.name, "params": params, "objective": objective,
        "objective_unit": "rad (mean over the training scenarios of the overall RMS error)",
        "per_scenario_rms_error_rad": dict(zip(scenarios, rms, strict=True)),
        "constraints": {"chatter_bound_nm": settings["chatter_bound_nm"],
                        "saturation_bound": settings["saturation_bound"],
                        "feasible": best_row["feasible"],
                        "torque_chatter_nm": best_row["torque_chatter_nm"],
                        "saturation_fraction": best_row["saturation_fraction"],
                        "diverged": False},
        "trials": len(comp), "best_trial": best_row["trial"], "seed": settings["seed"],
        "hardware": hw, "scenarios": list(scenarios), "duration_s": duration_s,
        "hold_s": hold_s, "default_params": first,
        "default_objective": default_row["objective"], "default_feasible":
            default_row["feasible"],
        "tunable": settings["tunable"],
    }
    files = {
        "best_params": atomic_write_text(out / "best_params.json",
                                         json.dumps(summary, indent=1)),
        "trials": atomic_write_text(out / "trials.csv", _trials_csv(table, list(first))),
    }
    from pumactl.plots import plot_convergence

    files["convergence"] = plot_convergence(
        [r["trial"] for r in table], [r["objective"] for r in table],
        [r["feasible"] for r in table], out / "convergence.png",
        title=f"pumactl tune {entry.name}: best feasible objective ({hw} hardware, "
              f"{len(scenarios)} training scenarios)", overwrite=True)
    return TuneResult(controller=entry.name, params=params, objective=objective,
                      default_objective=default_row["objective"],
                      feasible=best_row["feasible"], trials=table, files=files,
                      summary=summary)


def _trials_csv(table: list[dict[str, Any]], names: list[str]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    header = ["trial", *names, "objective_rad", "feasible", "torque_chatter_nm",
              "saturation_fraction", "violation", "per_scenario_rms_error_rad"]
    w.writerow(header)
    for r in table:
        w.writerow([r["trial"], *[repr(float(r[n])) for n in names], repr(float(r["objective"])),
                    int(r["feasible"]), repr(r["torque_chatter_nm"]),
                    repr(r["saturation_fraction"]), r["violation"],
                    json.dumps(r["per_scenario_rms_error_rad"])])
    return buf.getvalue()
