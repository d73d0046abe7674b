"""The whole experiment: tune every controller alike, test on held-out scenarios, report.

``study(out_dir)`` answers the question a reviewer asks of the paper's claim: *tuned as well
as each can be, under the same constraints, on scenarios none of them was tuned on, which
controller tracks best, and when?*

1. **Tuning** (:func:`pumactl.tune.tune`): pd, pid, flc, fpid and the reviewer's laws in the
   forms that contain PD-CTC, smc_ctc, adaptive_ctc, pbc_ctc, dob (:data:`STUDY_CONTROLLERS`),
   for each **gain structure**
   asked (``gains``: ``scalar``, ``groups`` (default: arm and wrist each their own values) or
   ``joint``), each with the same budget rule (:func:`pumactl.tune.default_trials`: 40 + 70
   per search parameter; ``--quick``: 6 + 2 per parameter), seed, training set, hardware
   (``puma``) and constraints (:mod:`pumactl.constraints`: no divergence, each joint's chatter
   ≤ 1 % of its torque limit, damping ratio of the linearised loop ≥ 0.3, saturation ≤ 1 %).
   The **training set** defaults to ``random:8``, drawn like the test set (seeds disjoint from
   it); the paper's four scenarios are evaluated apart. A "tight" tuning is the best of the
   same trials that also meets half the chatter bound (no extra search). With several
   structures a law's tunes run poorest first and each richer tune also evaluates the poorer
   ones' tuned parameters after its search (:func:`_law_chain`), so a richer structure's
   training objective is never worse than a poorer one's; likewise a law that contains another
   (its registry entry's ``nests``: dob, smc_ctc, pbc_ctc ⊃ pd, adaptive_ctc ⊃ pbc_ctc) is
   tuned after it and evaluates its tuned parameters, mapped (:func:`_nested_starts`), and
   ``study.json``'s ``nesting`` lists each such pair's two objectives, a broken one flagged.
2. **Held-out test set** (:func:`pumactl.draws.held_out_set`): ``test_size`` scenarios:
   payload 0–10 kg at a random flange offset, per-link nominal-model mass errors ±20 %, a
   constant, step, sine or noise disturbance of 0–50 % of the paper's size in a drawn
   direction scaled to the torque limits, a drawn move (a ``jtraj`` or a tool-space line, start
   and goal in the joint ranges less 10 %, 0.4–1.6 × ``duration_s``), a fresh sensor-noise
   seed; classes by load, disturbance kind, model error, move speed and move family
   (:data:`CLASS_AXES`).
3. **Evaluation**: every controller with its default, tuned and tight parameters on every
   test scenario, **every run checked against the same constraints** (the share of runs
   violating each is reported; ζ is a property of a parameter set).
4. **Statistics** (:mod:`pumactl.stats`): median, 90th percentile, gross failures (> 1°) and
   divergences; pairwise win rates with Wilson intervals, Holm–Bonferroni over the family of
   pairs, the paired median ratio of RMS errors with its BCa interval; results by scenario
   class; a verdict computed from these numbers, per structure and across them.

Each law and structure is one job (:func:`_law_job`: its tune, then its test and
paper-scenario runs), a law's structures one chain (:func:`_law_chain`); with the ``batch``
backend the chains run one per usable core in a process pool, longest first, each on one
thread (:func:`_job_processes` says why), with ``ray`` each chain's tunes a task on a Ray
cluster and the test runs chunks of tasks, every file written here (:mod:`pumactl.study_ray`),
else one after the other; the numbers do not depend on it (tested). Everything is
resumable: each job lives in ``DIR/tune_<controller>_<gains>/`` (its tune,
``test_runs.csv``, ``paper_runs.csv``, keyed by the run's parameters), merged into
``DIR/test_runs.csv`` and ``DIR/paper_runs.csv``; a killed study rerun with the same command
continues where it stopped.

Outputs: ``DIR/study.json``, ``DIR/index.md``, ``DIR/index.html``, ``DIR/leaderboard.html``
(:mod:`pumactl.leaderboard`: the laws ranked by held-out median), ``DIR/pareto_<gains>.png``,
``DIR/test_rms_error_<gains>.png``, ``DIR/profile.json`` (where the time went) and each tune's
files.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pumactl import stats, step_check
from pumactl.config import DEFAULT_DT_S, DEFAULT_DURATION_S, DEFAULT_HOLD_S
from pumactl.constraints import Constraints, check_runs, loop_damping, run_chatter_shares
from pumactl.controllers.registry import (
    BUILTIN,
    file_stem,
    get_controller,
    label,
    nesting_map,
    nesting_pairs,
)
from pumactl.damping import closed_loop_damping
from pumactl.draws import TEST_SEEDS, TRAIN_SEEDS, distribution, held_out_set
from pumactl.draws import scenario_spec as drawn_spec
from pumactl.gain_structure import GAIN_STRUCTURES
from pumactl.io import atomic_write_text, locked_dir, read_regular_text
from pumactl.moves import quintic_speed_ratio, speed_class
from pumactl.params import Q_GOAL_RAD, Q_ZERO_RAD
from pumactl.tune import (
    INFEASIBLE,
    TRAINING_SCENARIOS,
    TRIAL_CAP_FACTOR,
    TRIALS_BASE,
    TRIALS_PER_PARAM,
    default_budget,
    parse_train,
    scenario_spec,
    tune,
)

__all__ = ["FULL", "QUICK", "REVIEWER_LAWS", "STUDY_CONTROLLERS", "damping", "held_out_set",
           "step_cost",
           "study", "verdict"]

MAX_TABLE_BYTES: int = 1 << 30
"""Largest tune table (``runs.csv``) a study reads back for its profile [bytes]."""
REVIEWER_LAWS: tuple[str, ...] = ("smc_ctc", "adaptive_ctc", "pbc_ctc", "dob")
"""The torque laws built for load and disturbance that a study pits against the FLC by
default, each in the form that contains a tuned PD-CTC (issue 28; at one parameter point it
*is* PD-CTC, ζ < 1 included): sliding mode as PD-CTC plus a torque-level switching term,
Slotine–Li adaptive and passivity-based laws with a stiffness, CTC with a disturbance
observer. Their older forms (``smc``, ``adaptive``, ``pbc``: PDs with real poles near zero
error) stay in the registry and can be named in ``controllers``."""
STUDY_CONTROLLERS: tuple[str, ...] = (
    *(k for k, e in BUILTIN.items() if e.kind == "outer"), *REVIEWER_LAWS)
"""The controllers every study tunes and tests by default: the computed-torque family of the
paper's comparison (pd, pid, flc, fpid) and :data:`REVIEWER_LAWS`. pdg (PD + gravity, no model
of the load or the disturbance) and the task-space laws osc and cpd are not studied by default;
``controllers`` adds them."""

FULL: dict[str, Any] = {"trials_base": TRIALS_BASE, "trials_per_param": TRIALS_PER_PARAM,
                        "cap_factor": TRIAL_CAP_FACTOR, "test_size": 400, "train": "random:8",
                        "tune_seeds": 3}
"""Budget of the default study: trials per law ``base + per_param × search parameters``, times
``cap_factor`` as a cap for a search with restarts (the tuner's own default,
:func:`pumactl.tune.default_budget`), held-out test scenarios, training set, tunes per law:
seeds ``seed``, ``seed + 1``, …, each with its own training draw)."""
QUICK: dict[str, Any] = {"trials_base": 4, "trials_per_param": 1, "cap_factor": 1,
                         "test_size": 6, "train": "random:4", "tune_seeds": 1}
"""Budget of ``--quick``, a smoke run (same code path, far too small a budget to mean
anything; one tune per law, since repeated tunes triple the tuning: 93 s quiet on the
2-core machine, docs/tuning.md).
When the moves were first drawn (issue 29, item 6) every test and training scenario was a
lockstep batch of its own (a batch then followed one reference over one duration), and a
training set holds at least four scenarios (every disturbance kind and move family): 6 + 2
trials per search parameter, 12 test scenarios and ``random:2`` took twice as long as before,
so the budget is 4 + 1, 6 and ``random:4``. A batch now holds runs of different moves and
durations (:func:`pumactl.sim.lockstep.simulate_batch`): a generation over the training
scenarios is one batch again, and so is a law's test set."""

GROSS_FAILURE_RAD = math.radians(1.0)
"""A test run whose RMS error exceeds 1° counts as a gross failure."""
TIGHT_FACTOR = 0.5
"""The tight variant meets the chatter bounds multiplied by this."""
VARIANTS = ("default", "tuned", "tight")
VIOLATIONS = ("diverged", "chatter", "saturation", "speed", "damping")
ALPHA = 0.05


CLASS_AXES: tuple[str, ...] = ("load", "disturbance", "model error", "move speed",
                               "move family")
"""The axes of the held-out classes (:func:`_classes`), in the order the tables show them."""


def _classes(scenario: Mapping[str, Any], duration_s: float = DEFAULT_DURATION_S
             ) -> dict[str, str]:
    """A held-out scenario's class on each axis. Model error: the RMS over the six links of
    their mass/inertia errors (a scalar ``mass_error`` is every link's); move speed: the
    drawn move's class (:func:`pumactl.moves.speed_class` of its peak joint speed over the
    limits: slow < 0.3 ≤ medium < 0.6 ≤ fast); a scenario without a drawn move runs the
    paper's (``q0 → qf`` in ``duration_s``: 0.39 at 5 s, medium)."""
    errs = np.asarray(scenario.get("link_mass_errors") or
                      [scenario.get("mass_error", 0.0)] * 6, dtype=np.float64)
    speed = scenario.get("speed_class") or speed_class(quintic_speed_ratio(
        Q_ZERO_RAD, Q_GOAL_RAD, duration_s))
    return {
        "load": "payload ≥ 5 kg" if scenario["payload_kg"] >= 5.0 else "payload < 5 kg",
        "disturbance": f"{scenario['kind']} disturbance",
        "model error": ("mass error ≥ 10 %" if float(np.sqrt(np.mean(errs ** 2))) >= 0.1
                        else "mass error < 10 %"),
        "move speed": f"{speed} move",
        "move family": f"{scenario.get('move_family', 'joint')} move",
    }


def _tight_params(result: Any, constraints: Constraints, gains: str
                  ) -> tuple[dict[str, Any], dict[str, Any]]:
    """The best trial that also meets the tight chatter bound (the defaults if none does)."""
    tight = constraints.tighter(TIGHT_FACTOR)
    best = None
    for row in result.trials:
        ok = row["feasible"] and (tight.chatter_share is None or
                                  (row["chatter_share"] or 0.0) <= tight.chatter_share) and \
            (tight.chatter_nm is None or (row["torque_chatter_nm"] or 0.0) <= tight.chatter_nm)
        if ok and (best is None or row["objective"] < best["objective"]):
            best = row
    if best is None:
        return {}, {"trial": None, "objective": None, "feasible": False}
    # the trial's law keywords as the tune built them (its search coordinates may be natural)
    return (dict(best["law_params"]),
            {"trial": best["trial"], "objective": best["objective"], "feasible": True,
             "chatter_share": best["chatter_share"]})


class _Clock:
    """Wall time per stage [s] (what profile.json reports)."""

    def __init__(self) -> None:
        self.stages: dict[str, float] = {}

    def add(self, stage: str, seconds: float) -> None:
        self.stages[stage] = self.stages.get(stage, 0.0) + seconds


def _check_budget(out: Path, new: Mapping[str, Any]) -> None:
    """A ``study.json`` of another budget or settings is not replaced silently."""
    path = out / "study.json"
    try:
        old = json.loads(read_regular_text(path, "study file", limit=MAX_TABLE_BYTES))["settings"]
    except (ValueError, KeyError, TypeError):
        return
    diff = [f"{k}: {old.get(k)!r} -> {v!r}" for k, v in new.items() if old.get(k) != v]
    if diff:
        raise ValueError(f"{path} holds a study with other settings ({', '.join(diff[:3])}); "
                         "rerun it with the same options to resume, pass --overwrite to "
                         "replace it, or choose another --out")


def study(out_dir: str | Path, *, quick: bool = False, trials: int | None = None,
          test_size: int | None = None, seed: int = 0, gains: Sequence[str] = ("groups",),
          train: str | None = None, controllers: Sequence[str] = STUDY_CONTROLLERS,
          constraints: Constraints | None = None, duration_s: float = DEFAULT_DURATION_S,
          hold_s: float = DEFAULT_HOLD_S, backend: str = "batch", workers: int | None = None,
          address: str | None = None, progress: Callable[[str], None] | None = None,
          overwrite: bool = False, tasks: Sequence[str] = (),
          tie_margin: float = stats.TIE_MARGIN, tune_seeds: int | None = None,
          dt_s: float = DEFAULT_DT_S, step_check_size: int | None = None,
          step_check_factor: int = step_check.FACTOR
          ) -> dict[str, Any]:
    """Run (or resume) the study; write its files to ``out_dir``; return ``study.json``'s data.

    Args:
        out_dir: output folder (resumed if it holds a study with the same settings).
        quick: the smoke-run budget :data:`QUICK` instead of :data:`FULL`.
        trials: trials per law (default: the budget rule of :data:`FULL`/:data:`QUICK`).
        test_size: held-out test scenarios.
        seed: seed of the tunes, the random training set and the test set.
        gains: gain structures to study (each a full set of tunes).
        train: training set (``paper`` or ``random:N[+paper]``; default the budget's).
        controllers: the laws (default :data:`STUDY_CONTROLLERS`; plugins with tunables
            too).
        constraints: the bounds (default :class:`~pumactl.constraints.Constraints()`).
        duration_s, hold_s: the move and hold of every run [s].
        backend, workers: how runs execute (:func:`pumactl.sweep.run_sweep`); ``ray``: each
            chain of tunes a Ray task, the test runs chunks of tasks, every file written
            here (:mod:`pumactl.study_ray`).
        address: the Ray cluster for ``backend="ray"`` (as :func:`pumactl.sweep.run_sweep`'s:
            ``auto``, ``host:port``, ``ray://host:10001``, ``local``; default
            ``$RAY_ADDRESS`` or a local Ray of ``workers`` CPUs).
        progress: called with a short message at each stage.
        overwrite: replace a study (and its tunes) done with other settings or another
            budget; without it such a folder is refused (a rerun of the same study
            resumes).
        tasks: tool-space tasks to evaluate every law on with its default and tuned
            parameters (:mod:`pumactl.tasks`: ``pick-and-place``, ``circle-at-speed``);
            reported under ``tasks`` in study.json, in index.md and on the leaderboard.
            Default none: the study's output is as without them.
        tie_margin: the practical margin (a fraction, default :data:`pumactl.stats.TIE_MARGIN`,
            1 %): two test runs' RMS errors within it are a tie, and it is the equivalence
            test's margin (:func:`pumactl.stats.pairwise`).
        tune_seeds: tunes per law and structure (default the budget's: 3, ``--quick`` 1),
            tune ``k`` from seed ``seed + k`` with its own training draw; tune 0 is the one
            the tables show, the others give the spread and the per-seed decisions
            (:func:`_seed_decisions`).
        dt_s: the physics step of every run [s] (1 ms, or a whole fraction of it: the
            controller still runs every 1 ms; :attr:`pumactl.sweep.RunSpec.dt_s`).
        step_check_size, step_check_factor: the physics-step check
            (:mod:`pumactl.step_check`): the first ``step_check_size`` test scenarios
            (default 40, ``--quick`` 4; 0: no check) again at ``dt_s / step_check_factor``
            (default 4).

    Raises:
        ValueError: bad arguments (naming them), or ``out_dir`` holds a study with another
            budget or settings (and not ``overwrite``).
        ImportError: ``backend="ray"`` without Ray installed (says how to install it).
        RuntimeError: ``address`` does not answer.
    """
    t_start = time.perf_counter()
    _check_execution(backend, address)
    clock = _Clock()
    budget = dict(QUICK if quick else FULL)
    if test_size is not None:
        budget["test_size"] = test_size
    if train is not None:
        budget["train"] = train
    training = parse_train(budget["train"])
    gains = list(gains)
    if not gains:
        raise ValueError("gains must name at least one gain structure")
    for g in gains:
        if g not in GAIN_STRUCTURES:
            raise ValueError(f"gains: {g!r} is not a gain structure; valid: "
                             f"{', '.join(GAIN_STRUCTURES)}")
    controllers = [get_controller(c).name for c in controllers]
    if len(controllers) < 2:
        raise ValueError("a study compares at least two controllers")
    constraints = Constraints() if constraints is None else constraints
    stats.tie_log_margin(tie_margin)
    tie_margin = float(tie_margin)
    if tune_seeds is not None:
        budget["tune_seeds"] = tune_seeds
    n_seeds = budget["tune_seeds"]
    if isinstance(n_seeds, bool) or not isinstance(n_seeds, int) or n_seeds < 1:
        raise ValueError(f"tune_seeds must be an integer >= 1, got {n_seeds!r}")
    task_names = _task_names(tasks)
    from pumactl.sweep.spec import physics_step  # (the sweep: imported where it is used)

    dt_s = physics_step(dt_s)
    check_size, check_factor = step_check.check_settings(
        min(step_check.QUICK_SIZE if quick else step_check.SIZE, budget["test_size"])
        if step_check_size is None else step_check_size, step_check_factor, dt_s,
        budget["test_size"])
    say = progress or (lambda msg: None)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"output directory {str(out)!r} exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    # one study per folder: a second one is refused before any work (exit 2), not when its
    # tunes find their folders locked
    with locked_dir(out, "study"), _cluster(backend, address, workers):
        def n_trials(c: str, g: str) -> int:
            if trials is not None:
                return trials
            return default_budget(c, g, base=budget["trials_base"],
                                  per_param=budget["trials_per_param"],
                                  cap_factor=budget["cap_factor"])

        if not overwrite:
            _check_budget(out, {"trials": {g: {c: n_trials(c, g) for c in controllers}
                                           for g in gains},
                                "test_size": budget["test_size"], "seed": seed,
                                "train": training.label, "gains": gains,
                                "controllers": controllers, "constraints": constraints.to_dict(),
                                "duration_s": duration_s, "hold_s": hold_s,
                                "tie_margin": tie_margin, "tune_seeds": n_seeds,
                                # a 1 ms study's settings as before: its folder still resumes
                                **({"dt_s": dt_s} if dt_s != DEFAULT_DT_S else {})})
        # after the settings check: drawing the default 60 scenarios' moves (their IK and
        # tool-space lines) is seconds of work that a refused rerun does not need
        scenarios = held_out_set(budget["test_size"], seed, duration_s)

        jobs = [{"controller": c, "gains": g, "trials": n_trials(c, g), "seed": seed + k,
                 "tune_index": k, "folder": tune_folder(c, g, k),
                 "variants": VARIANTS if k == 0 else ("tuned",),
                 "train": training, "constraints": constraints, "out": str(out),
                 "scenarios": scenarios, "duration_s": duration_s, "hold_s": hold_s,
                 "dt_s": dt_s, "backend": backend, "overwrite": overwrite,
                 "verbose": progress is not None}
                for k in range(n_seeds) for g in gains for c in controllers]
        n_proc = _job_processes(backend, workers, len(controllers))
        for job in jobs:
            job["workers"] = 1 if n_proc > 1 else workers
        say(f"{len(jobs)} laws x structures x tune seeds to tune ({training.label} training) "
            "and test on "
            f"{len(scenarios)} held-out scenarios x {len(VARIANTS)} parameter sets"
            + (f", {n_proc} at a time in their own processes (one core each)" if n_proc > 1
               else ""))
        t0 = time.perf_counter()
        every = _run_jobs(jobs, n_proc, say, address=address, workers=workers)
        done = {(c, g): d for (c, g, k), d in every.items() if k == 0}
        clock.add("tuning, test and paper-scenario runs", time.perf_counter() - t0)
        for key in ("tuning", "test runs", "paper-scenario runs"):
            clock.add(f"{key} (summed over the laws)",
                      sum(d["seconds"][key] for d in every.values()))

        tuned = {k: d["tuned"] for k, d in done.items()}
        params: dict[tuple[str, str, str], dict[str, Any]] = {}
        tight_info: dict[tuple[str, str], Any] = {}
        test_rows: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
        paper: dict[tuple[str, str, str], dict[str, float]] = {}
        for (c, g), d in done.items():
            tight_info[(c, g)] = d["tight_info"]
            for v in VARIANTS:
                params[(c, g, v)] = d["params"][v]
                test_rows[(c, g, v)] = d["test_rows"][v]
                if v in d["paper"]:
                    paper[(c, g, v)] = d["paper"][v]
        _merge_tables(out, "test_runs.csv", [d["test_csv"] for d in every.values()])
        _merge_tables(out, "paper_runs.csv", [d["paper_csv"] for d in every.values()
                                              if d["paper_csv"]])
        seeds = {key: {"seed": d["tuned"].summary["seed"], "tuned": d["tuned"],
                       "params": d["params"]["tuned"], "test_rows": d["test_rows"]["tuned"],
                       "folder": d["folder"]} for key, d in every.items()}

        t0 = time.perf_counter()
        data = _report(out, tuned, params, tight_info, test_rows, paper, scenarios, controllers,
                       gains, training, constraints, seed, budget, n_trials, duration_s, hold_s,
                       quick, tie_margin, seeds)
        clock.add("statistics and figures", time.perf_counter() - t0)
        data["settings"]["dt_s"] = dt_s
        if check_size:
            t0 = time.perf_counter()
            data["physics_step_check"] = step_check.physics_step_check(
                out, params=params, test_rows=test_rows,
                zeta={(c, g): data["structures"][g]["controllers"][c]["damping"]
                      for c in controllers for g in gains},
                scenarios=scenarios, controllers=controllers, gains=gains,
                constraints=constraints, size=check_size, factor=check_factor, dt_s=dt_s,
                duration_s=duration_s, hold_s=hold_s, alpha=ALPHA, seed=seed,
                margin=tie_margin, backend=backend, workers=workers, broken=_broken, say=say)
            clock.add("physics-step check", time.perf_counter() - t0)
        if task_names:
            _tasks_stage(data, params, task_names, hold_s, clock, say)
        data["wall_time_s"] = time.perf_counter() - t_start
        data["profile"] = _profile(out, clock, data["wall_time_s"],
                                   [d["folder"] for d in every.values()])
        atomic_write_text(out / "profile.json", json.dumps(data["profile"], indent=1))
        atomic_write_text(out / "study.json", json.dumps(data, indent=1))
        md = index_markdown(data)
        atomic_write_text(out / "index.md", md)
        from pumactl.leaderboard import write_leaderboard
        from pumactl.report_html import markdown_report

        write_leaderboard(out, data)  # first: index.html links it
        markdown_report(out, md)
        say(f"wrote {out / 'study.json'}, {out / 'index.md'}, {out / 'index.html'} and "
            f"{out / 'leaderboard.html'}")
        return data


JOB_COST: dict[str, float] = {"outer": 1.0, "torque": 2.5}
"""Relative cost of a law's runs by kind (a torque law's step runs in Python per run,
computed torque's in the batched kernel; measured 0.045 CPU-s per 6 s run of pd against 0.08
(smc) to 0.14 (adaptive), one thread): the order in which :func:`_run_jobs` starts the laws,
longest first, so that the processes finish together."""


def _job_processes(backend: str, workers: int | None, n_jobs: int) -> int:
    """How many laws run at once: one process per usable core (``workers`` if given), each
    running its law's batches on one thread, for the ``batch`` backend; 1 (in this process,
    ``workers`` passed on) for the others, which bring their own parallelism.

    Why processes and not the batch backend's threads: a tuning round is 40–100 runs, too
    few for MuJoCo's threads to pay (on 2 cores 16 runs of flc took 0.063 s a run on two
    threads against 0.047 on one), and a torque law's per-run step holds the GIL (adaptive:
    0.178 against 0.136). Results do not depend on it (a run's numbers never depend on its
    batch, its neighbours or its thread)."""
    from pumactl.sim.lockstep import resolve_nthread

    if backend != "batch":
        return 1
    return max(1, min(resolve_nthread(workers), n_jobs))


def _chains(jobs: list[dict[str, Any]]) -> list[list[dict[str, Any]]]:
    """The jobs of each law and tune seed in one chain, its structures from the poorest to
    the richest (``scalar``, ``groups``, ``joint``): :func:`_law_chain` runs them in that
    order."""
    by_law: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for job in jobs:
        by_law.setdefault((job["controller"], job.get("tune_index", 0)), []).append(job)
    rank = {g: i for i, g in enumerate(GAIN_STRUCTURES)}
    return [sorted(chain, key=lambda j: rank[j["gains"]]) for chain in by_law.values()]


def _law_chain(chain: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One law's :func:`_law_job` per structure, poorest first, each richer structure's tune
    given the tuned parameters of the poorer ones as start points
    (:func:`pumactl.tune.tune`'s ``start_from``: evaluated after its search, which they do
    not steer): every point of a poorer structure is a point of a richer one, so a richer
    structure never reports a worse training objective than a poorer one because its larger
    search found less (the full study's PID-CTC: ``groups`` 0.0497° against ``scalar``
    0.0426°, before). Each job's ``nested_starts`` (the tuned parameters of the laws this one
    contains, mapped onto it: :func:`_nested_starts`) come first. Plain in, plain out, for a
    pool process."""
    done: list[dict[str, Any]] = []
    for job in chain:
        starts = [*job.get("nested_starts", ()), *(d["params"]["tuned"] for d in done)]
        done.append(_law_job({**job, "start_from": starts}))
    return done


def _nested_starts(law: str, done: Mapping[tuple[str, str], Mapping[str, Any]]
                   ) -> list[dict[str, Any]]:
    """The tuned parameters of every finished law that ``law`` contains (its declared
    nestings, :func:`~pumactl.controllers.registry.nesting_map`), mapped onto ``law``: at
    such a point ``law`` *is* the contained law, so its tune never reports a worse training
    objective than the contained law's (every structure's point is offered to each of
    ``law``'s structures, projected onto it)."""
    out = []
    for (c, _g), d in done.items():
        if c != law:
            mapped = nesting_map(law, c, d["params"]["tuned"])
            if mapped is not None:
                out.append(mapped)
    return out


def _check_execution(backend: str, address: str | None) -> None:
    """``backend`` and ``address`` checked before any file is written (Ray: installed, and
    the address well formed and answering, :func:`pumactl.sweep.backends.check_ray_address`).

    Raises:
        ValueError: an unknown backend (lists the valid ones), an address without
            ``backend="ray"`` or malformed.
        ImportError: ``backend="ray"`` without Ray.
        RuntimeError: the address does not answer.
    """
    from pumactl.sweep.backends import BACKENDS, check_ray_address, import_ray

    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if address is not None and backend != "ray":
        raise ValueError(f"address is for backend='ray', not {backend!r}")
    if address is not None and (not isinstance(address, str) or not address):
        raise ValueError(f"address must be a non-empty string or None, got {address!r}")
    if backend == "ray" and not import_ray().is_initialized():
        check_ray_address(address)


def _cluster(backend: str, address: str | None, workers: int | None) -> Any:
    """For ``backend="ray"`` the Ray cluster the whole study runs on, joined once and left
    at the end (:func:`pumactl.sweep.backends.ray_session`), so every run of the study sent
    with the ``ray`` backend (:func:`pumactl.sweep.run_sweep`) goes to it; else nothing."""
    import contextlib

    if backend != "ray":
        return contextlib.nullcontext()
    from pumactl.sweep.backends import ray_session

    return ray_session(address, workers)


def _run_jobs(jobs: list[dict[str, Any]], n_proc: int, say: Callable[[str], None], *,
              address: str | None = None, workers: int | None = None
              ) -> dict[tuple[str, str, int], dict[str, Any]]:
    """Every law's chain of :func:`_law_job` (:func:`_law_chain`), ``n_proc`` laws at a time in
    a process pool (in this process when 1; with the ``ray`` backend each chain's tunes a Ray
    task, :func:`pumactl.study_ray.run_chains`), longest first, a law's chain only once the
    chains of the laws it contains (:func:`~pumactl.controllers.registry.nesting_pairs`) are
    done, so it starts from their tuned parameters (:func:`_nested_starts`); a failed or
    interrupted job stops the others."""
    order = sorted(_chains(jobs), key=lambda ch: -sum(j["trials"] for j in ch) * JOB_COST.get(
        get_controller(ch[0]["controller"]).kind, JOB_COST["torque"]))
    # a chain is one law's tunes of one tune seed; it waits for the chains of the same seed
    # of the laws it contains
    studied = [(ch[0]["controller"], ch[0].get("tune_index", 0)) for ch in order]
    laws = list(dict.fromkeys(c for c, _ in studied))
    needs = {(c, k): {(b, k) for a, b in nesting_pairs(laws) if a == c} for c, k in studied}
    done: dict[tuple[str, str, int], dict[str, Any]] = {}

    def finished(d: dict[str, Any]) -> None:
        c, g, k = d["key"]
        done[(c, g, k)] = d
        r = d["tuned"]
        tag = f", tune {k}" if k else ""
        say(f"done {label(c)} ({g}{tag}) in {sum(d['seconds'].values()):.0f} s "
            f"({len(done)}/{len(jobs)}): training objective {r.objective:.4g} rad (default "
            f"{_objective(r.default_objective, 'rad')}), tuning {d['seconds']['tuning']:.0f} s, "
            f"test runs {d['seconds']['test runs']:.0f} s")

    def names(chain: Sequence[Mapping[str, Any]]) -> str:
        k = chain[0].get("tune_index", 0)
        return (f"{label(chain[0]['controller'])}{f' (tune {k})' if k else ''}, "
                + " then ".join(f"{j['gains']} gains ({j['trials']} trials)" for j in chain))

    dependents = {ck: sum(ck in n for n in needs.values()) for ck in studied}

    def chain_key(ch: Sequence[Mapping[str, Any]]) -> tuple[str, int]:
        return ch[0]["controller"], ch[0].get("tune_index", 0)

    def ready(waiting: list[list[dict[str, Any]]]) -> list[list[dict[str, Any]]]:
        """The chains whose contained laws are all done, those other laws wait for first,
        then longest first, with their nested start points, removed from ``waiting``."""
        finished_laws = {(c, k) for c, _, k in done}
        go = sorted((ch for ch in waiting if needs[chain_key(ch)] <= finished_laws),
                    key=lambda ch: -dependents[chain_key(ch)])
        for ch in go:
            waiting.remove(ch)
        return [[{**j, "nested_starts": _nested_starts(
                    j["controller"], {(c, g): d for (c, g, k), d in done.items()
                                      if k == j.get("tune_index", 0)})} for j in ch]
                for ch in go]

    waiting = list(order)
    if jobs and jobs[0]["backend"] == "ray":
        from pumactl.study_ray import run_chains

        run_chains(lambda: ready(waiting), _tune_chain, _test_job, finished, names, say,
                   address=address, workers=workers)
    elif n_proc <= 1:
        while waiting:
            for chain in ready(waiting):
                say(f"tuning {names(chain)}, each then its test runs")
                for d in _law_chain(chain):
                    finished(d)
    else:
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        from pumactl.sweep.backends import pool_context, worker_init

        ex = ProcessPoolExecutor(max_workers=n_proc, mp_context=pool_context(None),
                                 initializer=worker_init, initargs=(os.getpid(),))
        clean = False
        try:
            pending: dict[Any, list[dict[str, Any]]] = {}

            def submit() -> None:
                for chain in ready(waiting):
                    pending[ex.submit(_law_chain, chain)] = chain
                    say(f"queued {names(chain)}")

            submit()
            while pending:
                fin, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in fin:
                    chain = pending.pop(fut)
                    try:
                        results = fut.result()
                    except Exception as exc:
                        raise RuntimeError(f"{names(chain)} failed: {exc}") from exc
                    for d in results:
                        finished(d)
                submit()
            clean = True
        finally:
            if not clean:
                for proc in list(getattr(ex, "_processes", {}).values()):
                    proc.kill()
            ex.shutdown(wait=True, cancel_futures=True)
    keys = [(j["controller"], j["gains"], j.get("tune_index", 0)) for j in jobs]
    return {key: done[key] for key in keys}


def _tune_progress(name: str, done: int, total: int, best: float) -> None:
    """A tune's progress in a study, to stderr (also from a pool process)."""
    import sys

    print(f"  {name}: {done}/{total} trials, best {best:.4g} rad", file=sys.stderr,
          flush=True)


def _law_job(job: Mapping[str, Any]) -> dict[str, Any]:
    """One law and gain structure of a study: tune it, pick its tight parameters, run its
    default, tuned and tight parameters on the test scenarios (``tune_<c>_<g>/test_runs.csv``)
    and its default and tuned on the paper's four (``tune_<c>_<g>/paper_runs.csv``).
    Resumable: each table keeps what is done. Module-level and plain in, plain out, so that a
    pool process can run it."""
    return _test_job(job, _tune_job(job))


def _tune_chain(chain: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """:func:`_law_chain`'s tunes alone (:func:`_tune_job` per structure, each given the
    poorer ones' tuned parameters): what a Ray task runs (:mod:`pumactl.study_ray`), the
    test runs left to the driver (:func:`_test_job`)."""
    done: list[dict[str, Any]] = []
    for job in chain:
        starts = [*job.get("nested_starts", ()), *(d["params"]["tuned"] for d in done)]
        done.append(_tune_job({**job, "start_from": starts}))
    return done


def _tune_job(job: Mapping[str, Any]) -> dict[str, Any]:
    """The first half of :func:`_law_job`: the tune in ``job``'s folder and its parameter
    sets (default, tuned, tight)."""
    c, g = job["controller"], job["gains"]
    k = job.get("tune_index", 0)
    folder = Path(job["out"]) / job.get("folder", tune_folder(c, g, k))
    every = max(1, job["trials"] // 10)
    last = {"n": 0}

    def tick(done: int, total: int, best: float) -> None:
        if job["verbose"] and (done - last["n"] >= every or done >= total):
            last["n"] = done
            _tune_progress(f"{c} ({g})", done, total, best)

    t0 = time.perf_counter()
    dt_s = job.get("dt_s", DEFAULT_DT_S)
    result = tune(c, trials=job["trials"], seed=job["seed"], gains=g, train=job["train"],
                  constraints=job["constraints"], out_dir=folder,
                  duration_s=job["duration_s"], hold_s=job["hold_s"], dt_s=dt_s,
                  backend=job["backend"], workers=job["workers"],
                  overwrite=job["overwrite"], progress=tick,
                  start_from=job.get("start_from", ()))
    tight, info = _tight_params(result, job["constraints"], g)
    params = {"default": {}, "tuned": result.params, "tight": tight}
    params = {v: p for v, p in params.items() if v in job.get("variants", VARIANTS)}
    return {"tuned": result, "tight_info": info, "params": params,
            "tuning_s": time.perf_counter() - t0}


def _test_job(job: Mapping[str, Any], tuned: Mapping[str, Any]) -> dict[str, Any]:
    """The second half of :func:`_law_job`: the test and paper-scenario runs of the parameter
    sets of ``tuned`` (:func:`_tune_job`'s record) through :func:`pumactl.sweep.run_sweep`
    with ``job``'s backend; the job's record."""
    from pumactl.sweep import run_sweep

    c, g = job["controller"], job["gains"]
    k = job.get("tune_index", 0)
    folder = Path(job["out"]) / job.get("folder", tune_folder(c, g, k))
    result, info, params = tuned["tuned"], tuned["tight_info"], tuned["params"]
    dt_s = job.get("dt_s", DEFAULT_DT_S)
    seconds = {"tuning": tuned["tuning_s"], "test runs": 0.0, "paper-scenario runs": 0.0}
    t0 = time.perf_counter()
    scenarios = job["scenarios"]
    specs = {(v, i): drawn_spec(c, sc, p, hardware="puma", duration_s=job["duration_s"],
                                hold_s=job["hold_s"], dt_s=dt_s)
             for v, p in params.items() for i, sc in enumerate(scenarios)}
    test_csv = folder / "test_runs.csv"
    rows = run_sweep(list(dict.fromkeys(specs.values())), test_csv, backend=job["backend"],
                     workers=job["workers"], progress=False)
    by_key = {r["key"]: r for r in rows}
    test_rows = {v: [by_key[specs[(v, i)].key()] for i in range(len(scenarios))]
                 for v in params}
    seconds["test runs"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    paper_specs = {(v, s): scenario_spec(s, c, hardware="puma", params=p,
                                         duration_s=job["duration_s"], hold_s=job["hold_s"],
                                         dt_s=dt_s)
                   for v, p in params.items() if v != "tight" and k == 0
                   for s in TRAINING_SCENARIOS}
    paper_csv = folder / "paper_runs.csv"
    paper_rows = run_sweep(list(dict.fromkeys(paper_specs.values())), paper_csv,
                           backend=job["backend"], workers=job["workers"],
                           progress=False) if paper_specs else []
    paper_by_key = {r["key"]: r for r in paper_rows}
    paper = {v: {s: float(paper_by_key[sp.key()]["rms_error_rad"])
                 for (vv, s), sp in paper_specs.items() if vv == v}
             for v in params if v != "tight" and k == 0}
    seconds["paper-scenario runs"] = time.perf_counter() - t0
    return {"key": (c, g, k), "tuned": result, "tight_info": info, "params": params,
            "test_rows": test_rows, "paper": paper, "seconds": seconds,
            "test_csv": str(test_csv), "paper_csv": str(paper_csv) if paper_specs else "",
            "folder": str(folder)}


def tune_folder(controller: str, gains: str, tune_index: int = 0) -> str:
    """The folder of one tune in a study: ``tune_<c>_<g>`` for the first tune seed (as a
    study of one tune has it), ``tune_<c>_<g>_s<k>`` for tune ``k``; ``<c>`` is the law's
    :func:`~pumactl.controllers.registry.file_stem` (a plugin's colon as ``-``)."""
    return (f"tune_{file_stem(controller)}_{gains}"
            + (f"_s{tune_index}" if tune_index else ""))


def _merge_tables(out: Path, name: str, parts: Sequence[str]) -> None:
    """``DIR/name``: the laws' own tables (``tune_<c>_<g>/name``) in one, for a reader who
    wants every run of the study in one file (each law's table stays the resumable one);
    written whole, then moved into place."""
    from pumactl.sweep import ResultsWriter, read_results

    tmp = out / f".{name}.part"
    tmp.unlink(missing_ok=True)
    writer = ResultsWriter(tmp)
    seen: set[str] = set()
    try:
        for part in parts:
            for row in read_results(part):
                if row["key"] not in seen:
                    seen.add(row["key"])
                    writer.write(row)
    finally:
        writer.close()
    os.replace(tmp, out / name)


def _task_names(tasks: Sequence[str] | str | None) -> list[str]:
    """``tasks`` checked (:func:`pumactl.tasks.parse_tasks`)."""
    from pumactl.tasks import parse_tasks

    return parse_tasks(tasks)


def _tasks_stage(data: dict[str, Any], params: Mapping[Any, Any], task_names: Sequence[str],
                 hold_s: float, clock: _Clock, say: Callable[[str], None]) -> None:
    """Every law's default and tuned parameters on the tool-space tasks, into
    ``data["tasks"]`` (:func:`pumactl.tasks.evaluate_tasks`)."""
    from pumactl.tasks import evaluate_tasks

    t0 = time.perf_counter()
    say(f"tool-space tasks: {', '.join(task_names)}")
    data["tasks"] = evaluate_tasks(params, task_names, hold_s=hold_s)
    clock.add("tool-space tasks", time.perf_counter() - t0)


def _profile(out: Path, clock: _Clock, wall_s: float, folders: Sequence[str]
             ) -> dict[str, Any]:
    """Where the time went: the stages' wall time and, for the tunes, the simulation time the
    runs' rows record (``wall_s`` of each new run) against the rest (sampler, constraints,
    storage)."""
    sim_s = 0.0
    n_runs = 0
    import csv

    for folder in folders:
        path = Path(folder) / "runs.csv"
        if path.exists():
            text = read_regular_text(path, "tune table", limit=MAX_TABLE_BYTES)
            for r in csv.DictReader(text.splitlines()):
                n_runs += 1
                sim_s += float(r.get("wall_s") or 0.0)
    stages = {k: round(v, 2) for k, v in clock.stages.items()}
    tuning = clock.stages.get("tuning (summed over the laws)", 0.0)
    return {"wall_time_s": round(wall_s, 2), "stages_s": stages,
            "tuning_runs": n_runs, "tuning_simulation_s": round(sim_s, 2),
            "tuning_other_s": round(max(0.0, tuning - sim_s), 2),
            "note": "tuning_simulation_s sums each run's own wall time (in a batch, the "
                    "batch's time shared among its runs); it includes every run in the tune "
                    "folders, also those of an earlier, resumed invocation"}


def _violation_shares(rows: Sequence[Mapping[str, Any]], constraints: Constraints,
                      damping: float) -> dict[str, float]:
    from pumactl.hardware import PUMA_TORQUE_LIMITS_NM

    check = check_runs(rows, constraints, PUMA_TORQUE_LIMITS_NM, damping)
    n = max(len(rows), 1)
    shares = {v: sum(v in b for b in check["per_run"]) / n for v in VIOLATIONS
              if v != "damping"}
    # ζ is a property of the parameter set: every run breaks it or none does
    shares["damping"] = 1.0 if "damping" in check["violations"] else 0.0
    shares["any"] = 1.0 if shares["damping"] else sum(bool(b) for b in check["per_run"]) / n
    return shares


STEP_COST_STEPS = 1500
"""Physics steps of the run :func:`step_cost` times (1 kHz: a 1.5 s move)."""


def step_cost(controller: str, params: Mapping[str, Any], *, repeats: int = 3
              ) -> float | None:
    """Compute time per control step [µs] of one law with its parameters: the steady-state
    cost of the serial closed loop (:func:`pumactl.simulate.simulate`, the paper's nominal
    scenario on puma hardware, a 1.5 s move at 1 kHz), timed between the 500th and the last
    500-step progress mark so model compilation and set-up are left out; the median of
    ``repeats`` runs. It includes the plant's ``mj_step``, the hardware model (noise,
    quantisation, delay), the law's control step (for computed-torque laws the nominal
    model's inverse dynamics too) and the loop's logging; the batch backend the study's test
    runs use costs less per run. ``None`` if the run diverges."""
    from pumactl.sim.guards import SimulationDiverged
    from pumactl.sim.serial import simulate

    costs = []
    for _ in range(repeats):
        marks: dict[int, float] = {}

        def mark(done: int, total: int, marks: dict[int, float] = marks) -> None:
            marks.setdefault(done, time.perf_counter())

        try:
            simulate(controller, "nominal", hardware="puma", gains=dict(params),
                     duration_s=STEP_COST_STEPS / 1000.0, hold_s=0.0, dt_s=1e-3,
                     progress=mark)
        except SimulationDiverged:
            return None
        last = max(m for m in marks if m % 500 == 0)
        costs.append((marks[last] - marks[500]) / (last - 500) * 1e6)
    return float(np.median(costs))


def _rms(rows: Sequence[Mapping[str, Any]]) -> np.ndarray:
    return np.array([float(r["rms_error_rad"]) if r.get("status") == "ok" else math.nan
                     for r in rows])


def _report(out: Path, tuned: Mapping[Any, Any], params: Mapping[Any, Any],
            tight_info: Mapping[Any, Any], test_rows: Mapping[Any, Any],
            paper: Mapping[Any, Any], scenarios: Sequence[Mapping[str, Any]],
            controllers: Sequence[str], gains: Sequence[str], training: Any,
            constraints: Constraints, seed: int, budget: Mapping[str, Any],
            n_trials: Callable[[str, str], int], duration_s: float, hold_s: float,
            quick: bool, tie_margin: float = stats.TIE_MARGIN,
            seeds: Mapping[tuple[str, str, int], Mapping[str, Any]] | None = None
            ) -> dict[str, Any]:
    from pumactl import plots
    from pumactl.hardware import PUMA_TORQUE_LIMITS_NM

    structures: dict[str, Any] = {}
    labels = [_classes(s, duration_s) for s in scenarios]
    for g in gains:
        rms = {(c, v): _rms(test_rows[(c, g, v)]) for c in controllers for v in VARIANTS}
        entries: dict[str, Any] = {}
        broken: dict[tuple[str, str], np.ndarray] = {}
        damp_tuned: dict[str, float] = {}
        for c in controllers:
            r = tuned[(c, g)]
            damp = {v: damping(c, params[(c, g, v)]) for v in VARIANTS}
            damp_tuned[c] = damp["tuned"]["zeta"]
            for v in VARIANTS:
                broken[(c, v)] = _broken(test_rows[(c, g, v)], constraints, damp[v]["zeta"])
            shares = run_chatter_shares(test_rows[(c, g, "tuned")], PUMA_TORQUE_LIMITS_NM)
            entries[c] = {
                "label": label(c), "source": get_controller(c).source,
                "params": params[(c, g, "tuned")],
                "search_params": r.summary["search_params"],
                "trials": r.summary["trials"], "sampler": r.summary["sampler"],
                "converged": r.summary["converged"], "near_bound": r.summary["near_bound"],
                # an IPOP search's evidence: per restart its population, trials and best
                "natural_params": r.summary.get("natural_params"),
                "restarts": (r.summary.get("search") or {}).get("restarts"),
                "trial_cap": r.summary.get("trial_cap"),
                "train_objective": r.objective,
                "default_train_objective": r.default_objective,
                "train_feasible": r.feasible,
                "damping": damp["tuned"]["zeta"],
                "damping_detail": damp["tuned"],
                "tight_params": params[(c, g, "tight")], "tight": tight_info[(c, g)],
                "paper_scenarios_rms_error_rad": paper[(c, g, "tuned")],
                "paper_scenarios_default_rms_error_rad": paper[(c, g, "default")],
                **{key: stats.summary(rms[(c, v)], gross_above=GROSS_FAILURE_RAD)
                   for key, v in (("test", "tuned"), ("test_default", "default"),
                                  ("test_tight", "tight"))},
                "test_violations": {
                    v: _violation_shares(test_rows[(c, g, v)], constraints, damp[v]["zeta"])
                    for v in VARIANTS},
                "test_median_ci_rad": _median_ci(rms[(c, "tuned")]),
                "test_chatter_share": {
                    "median": float(np.median(shares)) if shares else None,
                    "max": float(np.max(shares)) if shares else None},
                "compute_us_per_step": step_cost(c, params[(c, g, "tuned")],
                                                 repeats=1 if quick else 3),
            }
        pairwise = {v: stats.pairwise({c: rms[(c, v)] for c in controllers}, alpha=ALPHA,
                                      seed=seed, margin=tie_margin) for v in VARIANTS}
        constrained = {v: stats.pairwise({c: rms[(c, v)] for c in controllers}, alpha=ALPHA,
                                         seed=seed, margin=tie_margin,
                                         broken={c: broken[(c, v)] for c in controllers})
                       for v in VARIANTS}
        by_class: dict[str, dict[str, Any]] = {}
        others = [c for c in controllers if c != "flc"]
        for axis in CLASS_AXES:
            for cls in sorted({lab[axis] for lab in labels}):
                idx = np.array([lab[axis] == cls for lab in labels])
                row: dict[str, Any] = {"n": int(idx.sum())}
                for c in controllers:
                    row[c] = float(np.median(stats.ranked(rms[(c, "tuned")][idx])))
                if "flc" in controllers:
                    for b in others:
                        w = stats.win_rate(rms[("flc", "tuned")][idx], rms[(b, "tuned")][idx],
                                           confidence=1.0 - ALPHA, margin=tie_margin,
                                           broken_a=broken[("flc", "tuned")][idx],
                                           broken_b=broken[(b, "tuned")][idx])
                        row[f"flc_vs_{b}_win_rate"] = w["win_rate"]
                        row[f"flc_vs_{b}_p"] = w["p"]
                by_class[f"{axis}: {cls}"] = row
        flc_classes = _flc_classes(by_class, others) if "flc" in controllers else None
        points = {}
        for c in controllers:
            xs, ys = [], []
            for row in tuned[(c, g)].trials:
                per = row.get("per_scenario_rms_error_rad") or []
                if per and all(map(math.isfinite, per)) and row["saturation_fraction"] \
                        is not None and row["saturation_fraction"] <= constraints.saturation \
                        and row.get("chatter_share"):
                    xs.append(100.0 * row["chatter_share"])
                    ys.append(float(np.mean(per)))
            points[c] = (xs, ys)
        bounds = () if constraints.chatter_share is None else \
            (100 * TIGHT_FACTOR * constraints.chatter_share, 100 * constraints.chatter_share)
        plots.plot_pareto(points, out / f"pareto_{g}.png",
                          title=f"Tuning trials ({g} gains): objective against torque chatter",
                          bounds=bounds, overwrite=True,
                          xlabel="torque chatter, worst joint and training run [% of the "
                                 "joint's torque limit]", bound_label="chatter bound {:g} %")
        plots.plot_metric_distribution(
            {c: rms[(c, "tuned")] for c in controllers},
            {c: rms[(c, "default")] for c in controllers}, out / f"test_rms_error_{g}.png",
            title=f"Held-out test set ({len(scenarios)} scenarios, {g} gains): RMS error "
                  "per scenario", overwrite=True)
        per_seed = _per_seed(g, controllers, seeds, constraints, tie_margin, seed, entries,
                             constrained["tuned"], {c: damp_tuned[c] for c in controllers})
        structures[g] = {"controllers": entries, "pairwise": pairwise,
                         "pairwise_constrained": constrained, **per_seed, "by_class": by_class,
                         "flc_beats_all_in": flc_classes,
                         "files": {"pareto": f"pareto_{g}.png",
                                   "test_rms_error": f"test_rms_error_{g}.png",
                                   **{f"tune_{c}": f"{tune_folder(c, g)}/best_params.json"
                                      for c in controllers}}}
    data = {
        "structures": structures,
        "settings": {
            "quick": quick, "gains": list(gains), "controllers": list(controllers),
            "trials": {g: {c: n_trials(c, g) for c in controllers} for g in gains},
            "budget_rule": f"{budget['trials_base']} + {budget['trials_per_param']} per search "
                           "parameter" + (f", × {budget['cap_factor']} as the cap of a search "
                                          "with restarts" if budget["cap_factor"] > 1 else ""),
            "start_from_poorer_structures": len(gains) > 1,
            "test_size": budget["test_size"], "seed": seed, "train": training.label,
            "duration_s": duration_s, "hold_s": hold_s, "hardware": "puma",
            "constraints": constraints.to_dict(), "tight_factor": TIGHT_FACTOR,
            "alpha": ALPHA, "gross_failure_rad": GROSS_FAILURE_RAD,
            "tie_margin": tie_margin,
            "tune_seeds": 1 if seeds is None else 1 + max(k for (_, _, k) in seeds),
            "paper_scenarios": list(TRAINING_SCENARIOS),
        },
        "seed_ranges": {"train": list(TRAIN_SEEDS), "test": list(TEST_SEEDS)},
        "distribution": distribution(duration_s),
        "training_scenarios": tuned[(controllers[0], gains[0])].summary["training_scenarios"],
        "test_seeds": {"run_seeds": [int(s["seed"]) for s in scenarios],
                       "noise_seeds": [int(s["noise_seed"]) for s in scenarios]},
        "test_scenarios": list(scenarios),
    }
    data["nesting"] = nesting_table(tuned, controllers, gains)
    for g in gains:
        structures[g]["verdict"] = structure_verdict(data, g)
    data["verdict"] = verdict(data)
    return data


NESTING_RTOL = 1e-9
"""Relative slack of the nesting check: at its nesting point a law's runs equal the contained
law's to round-off (1e-9 rad, tested), so its objective there can exceed the contained one's by
that much without the inequality being broken."""


def nesting_table(tuned: Mapping[tuple[str, str], Any], controllers: Sequence[str],
                  gains: Sequence[str]) -> dict[str, Any]:
    """Per gain structure and pair ``(law, nested)`` of the study in which ``law`` contains
    ``nested``: both training objectives [rad] and whether ``law``'s ≤ ``nested``'s (within
    :data:`NESTING_RTOL`). A broken pair is listed under ``broken``, not dropped."""
    pairs = []
    for g in gains:
        for a, b in nesting_pairs(controllers):
            la, lb = float(tuned[(a, g)].objective), float(tuned[(b, g)].objective)
            pairs.append({"gains": g, "law": a, "nested": b, "law_objective_rad": la,
                          "nested_objective_rad": lb,
                          "holds": bool(la <= lb * (1.0 + NESTING_RTOL))})
    return {"rule": "a law's training objective <= that of every law it contains (the "
                    "contained law's tuned parameters, mapped, are among its start points)",
            "rtol": NESTING_RTOL, "pairs": pairs,
            "broken": [f"{p['law']} > {p['nested']} ({p['gains']})" for p in pairs
                       if not p["holds"]]}


UNSETTLED = "unsettled"
"""A pair's decision in the verdict when its tunes from different seeds disagree."""


def _per_seed(g: str, controllers: Sequence[str],
              seeds: Mapping[tuple[str, str, int], Mapping[str, Any]] | None,
              constraints: Constraints, tie_margin: float, seed: int,
              entries: dict[str, Any], first: Mapping[str, Any],
              first_damping: Mapping[str, float]) -> dict[str, Any]:
    """The repeated tunes of one structure: per law its tunes (seed, training draw,
    objective, converged, held-out median, ζ) and their spread, added to ``entries``; the
    constrained pairwise table of tune ``k`` of every law (``pairwise_per_seed``, tune 0's is
    ``first``) and per pair the per-seed decisions with the one they all agree on, else
    :data:`UNSETTLED` (``seed_decisions``)."""
    n = 1 if seeds is None else 1 + max(k for (_, gg, k) in seeds if gg == g)
    tables = [dict(first)]
    rms_k: dict[int, dict[str, np.ndarray]] = {}
    for k in range(n):
        if seeds is None:
            break
        rms_k[k] = {c: _rms(seeds[(c, g, k)]["test_rows"]) for c in controllers}
        zeta = {c: first_damping[c] if k == 0 else
                damping(c, seeds[(c, g, k)]["params"])["zeta"] for c in controllers}
        for c in controllers:
            t = seeds[(c, g, k)]
            r = t["tuned"]
            entries[c].setdefault("tunes", []).append({
                "tune": k, "seed": t["seed"], "folder": Path(t["folder"]).name,
                "train_objective": r.objective, "train_feasible": r.feasible,
                "converged": r.summary["converged"],
                "training_scenarios": [{key: sc.get(key) for key in ("name", "seed",
                                                                     "noise_seed", "kind")}
                                       for sc in r.summary["training_scenarios"]],
                "test_median_rms_error_rad": float(np.median(stats.ranked(rms_k[k][c]))),
                "damping": zeta[c], "params": t["params"]})
        if k > 0:
            broken = {c: _broken(seeds[(c, g, k)]["test_rows"], constraints, zeta[c])
                      for c in controllers}
            tables.append(stats.pairwise(rms_k[k], alpha=ALPHA, seed=seed, margin=tie_margin,
                                         broken=broken))
    for c in controllers:
        tunes = entries[c].get("tunes") or [{
            "tune": 0, "train_objective": entries[c]["train_objective"],
            "test_median_rms_error_rad": entries[c]["test"]["median_rms_error_rad"]}]
        entries[c]["tunes"] = tunes
        obj = [t["train_objective"] for t in tunes]
        med = [t["test_median_rms_error_rad"] for t in tunes]
        entries[c]["spread"] = {"n": len(tunes), "train_objective_rad": [min(obj), max(obj)],
                                "test_median_rms_error_rad": [min(med), max(med)]}
    decisions = {}
    for key in first:
        per = [t[key]["decision"] for t in tables]
        decisions[key] = {"per_seed": per,
                          "decision": per[0] if len(set(per)) == 1 else UNSETTLED}
    return {"pairwise_per_seed": tables, "seed_decisions": decisions}


def damping(controller: str, params: Mapping[str, Any]) -> dict[str, Any]:
    """The damping ratio of a law with its parameters by the one rule for every law
    (:func:`pumactl.damping.closed_loop_damping`: the closed loop linearised numerically on
    the nominal plant at three points of the paper's move), with ``closed_form`` beside it
    where the law has one (the computed-torque laws, :func:`pumactl.constraints.loop_damping`:
    their check, equal to 1e-6; ``None`` for a torque law)."""
    closed = loop_damping(controller, params)
    if closed is not None and "numeric" in closed:  # a torque law: loop_damping's ζ is the
        return {**closed["numeric"], "closed_form": None}  # numeric rule's, walked once
    d = closed_loop_damping(controller, params)
    return {**d, "closed_form": None if closed is None else closed["zeta"]}


def _broken(rows: Sequence[Mapping[str, Any]], constraints: Constraints, zeta: float
            ) -> np.ndarray:
    """Per test run: whether it breaks a training constraint (diverged, chatter, saturation,
    or the parameter set's ζ below the bound: then every run)."""
    from pumactl.hardware import PUMA_TORQUE_LIMITS_NM

    check = check_runs(rows, constraints, PUMA_TORQUE_LIMITS_NM, zeta)
    low = "damping" in check["violations"]
    return np.array([low or bool(b) for b in check["per_run"]], dtype=bool)


def _median_ci(values: np.ndarray, confidence: float = 0.95) -> list[float] | None:
    """Distribution-free interval of the median [rad] (SciPy's ``quantile_test``: order
    statistics, exact binomial coverage; a diverged run counts as +inf); ``None`` when the
    sample is too small for one (fewer than 6 values at 95 %)."""
    from scipy.stats import quantile_test

    v = stats.ranked(values)
    ci = quantile_test(v, q=float(np.median(v)), p=0.5).confidence_interval(confidence)
    lo, hi = float(ci.low), float(ci.high)
    return None if math.isnan(lo) or math.isnan(hi) else [lo, hi]


def _flc_classes(by_class: dict[str, dict[str, Any]], others: Sequence[str]
                 ) -> dict[str, Any]:
    """The held-out classes in which the tuned FLC beats every other law: per class and law
    the sign test of FLC against it, Holm–Bonferroni over the whole family (classes × laws);
    a class counts when the FLC wins more than half against each law with Holm-adjusted
    p < :data:`ALPHA`. Adds ``flc_vs_<law>_p_holm`` and ``flc_vs_<law>_decision`` to each
    class row."""
    keys = [(cls, b) for cls in by_class for b in others]
    adjusted = stats.holm([by_class[cls][f"flc_vs_{b}_p"] for cls, b in keys])
    for (cls, b), p_adj in zip(keys, adjusted, strict=True):
        row = by_class[cls]
        row[f"flc_vs_{b}_p_holm"] = p_adj
        wr = row[f"flc_vs_{b}_win_rate"]
        row[f"flc_vs_{b}_decision"] = (("flc" if wr > 0.5 else b) if p_adj < ALPHA and
                                       wr != 0.5 else stats.NO_DIFFERENCE)
    classes = [cls for cls in by_class
               if all(by_class[cls][f"flc_vs_{b}_decision"] == "flc" for b in others)]
    return {"classes": classes, "opponents": list(others), "family_size": len(keys),
            "alpha": ALPHA}


def _objective(x: float, unit: str = "deg") -> str:
    """A training objective [rad] for a table, in degrees (or rad); a penalty score (an
    infeasible trial's, ≥ :data:`pumactl.tune.INFEASIBLE`) is not an error and says so."""
    if x >= INFEASIBLE:
        return f"infeasible, score {x:.4g}"
    return f"{math.degrees(x):.4g}" if unit == "deg" else f"{x:.4g} rad"


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.0f} %"


def _deg(x: float) -> str:
    return f"{math.degrees(x):.3g}°" if math.isfinite(x) else "∞"


def _pair(p: Mapping[str, Any], a: str, b: str) -> dict[str, Any]:
    """The pairwise entry of A over B whichever order it is stored in."""
    if f"{a}_vs_{b}" in p:
        return dict(p[f"{a}_vs_{b}"])
    w = p[f"{b}_vs_{a}"]
    mr = w["median_ratio"]
    return {**w, "win_rate": 1.0 - w["win_rate"], "ci_holm": [1.0 - w["ci_holm"][1],
                                                              1.0 - w["ci_holm"][0]],
            "ci": [1.0 - w["ci"][1], 1.0 - w["ci"][0]],
            "median_ratio": {**mr, "median_ratio": 1.0 / mr["median_ratio"],
                             "ci": [1.0 / mr["ci"][1], 1.0 / mr["ci"][0]]}}


def _claim(data: Mapping[str, Any], g: str, variant: str = "tuned") -> bool | None:
    """Whether the FLC beats every computed-torque law (Holm-significant, a test run that
    breaks a training constraint counted as a loss: the stricter of the two tables), or
    ``None`` when the study has no FLC or no CTC."""
    ctrl = data["settings"]["controllers"]
    ctcs = [c for c in ("pd", "pid") if c in ctrl]
    if "flc" not in ctrl or not ctcs:
        return None
    st = data["structures"][g]
    if variant == "tuned" and "seed_decisions" in st:
        return all(_seed_decision(st, "flc", b) == "flc" for b in ctcs)
    p = st["pairwise_constrained"][variant]
    return all(_pair(p, "flc", b)["decision"] == "flc" for b in ctcs)


def _seed_decision(st: Mapping[str, Any], a: str, b: str, per_seed: bool = False) -> Any:
    """The pair's decision all tune seeds agree on (else :data:`UNSETTLED`), or with
    ``per_seed`` the list of each seed's decision."""
    sd = st["seed_decisions"]
    entry = sd[f"{a}_vs_{b}"] if f"{a}_vs_{b}" in sd else sd[f"{b}_vs_{a}"]
    return entry["per_seed"] if per_seed else entry["decision"]


def _decision_word(decision: str, b: str) -> str:
    """A pair's decision against law ``b``, from the FLC's side, in words."""
    if decision == "flc":
        return "the FLC wins"
    if decision == b:
        return f"{label(b)} wins"
    return decision


def structure_verdict(data: Mapping[str, Any], g: str) -> str:
    """The verdict paragraph of one gain structure, computed from its numbers."""
    s = data["settings"]
    st = data["structures"][g]
    c = st["controllers"]
    names = list(c)
    cons = s["constraints"]
    parts = []
    best = min(names, key=lambda n: c[n]["test"]["median_rms_error_rad"])
    parts.append(
        f"With {g} gains — median test RMS error (90th percentile): "
        + ", ".join(f"{label(n)} {_deg(c[n]['test']['median_rms_error_rad'])} "
                    f"({_deg(c[n]['test']['p90_rms_error_rad'])})" for n in names)
        + f"; the best median is {label(best)}'s.")
    if "flc" in names:
        others = [n for n in names if n != "flc"]
        vs = {b: _pair(st["pairwise_constrained"]["tuned"], "flc", b) for b in others}
        by_error = {b: _pair(st["pairwise"]["tuned"], "flc", b)["decision"] for b in others}
        first = {b: vs[b]["decision"] for b in others}
        decision = {b: _seed_decision(st, "flc", b) for b in others}
        bits = []
        for b in others:
            w = vs[b]
            mr = w["median_ratio"]
            bits.append(
                f"{label(b)} in {_pct(w['win_rate'])} of the scenarios (Holm-adjusted "
                f"{100 * w['holm_level']:.1f} % interval {_pct(w['ci_holm'][0])}–"
                f"{_pct(w['ci_holm'][1])}; median error ratio FLC/{label(b)} "
                f"{mr['median_ratio']:.2f}, 95 % BCa {mr['ci'][0]:.2f}–{mr['ci'][1]:.2f})")
        parts.append(
            f"Counting a test run that breaks a training constraint as a loss (two broken runs "
            f"by error) and two RMS errors within {100 * s['tie_margin']:g} % of each other as "
            "a tie, the tuned FLC tracks better than tuned " + "; than ".join(bits) + ".")
        changed = [f"{label(b)} ({_decision_word(by_error[b], b)} by error alone)"
                   for b in others if by_error[b] != first[b]]
        if changed:
            parts.append("Counting constraint breakers as losses changes the decision against "
                         + ", ".join(changed) + "; the verdict uses the stricter table.")
        n_tunes = len(c["flc"]["tunes"])
        if n_tunes > 1:
            unsettled = [f"{label(b)} (per tune: "
                         + ", ".join(_decision_word(d, b)
                                     for d in _seed_decision(st, "flc", b, per_seed=True))
                         + ")" for b in others if decision[b] == UNSETTLED]
            parts.append(f"Each law was tuned {n_tunes} times (seeds "
                         + ", ".join(str(t["seed"]) for t in c["flc"]["tunes"])
                         + ", each its own training draw); a decision below is the one the "
                         "tables of every tune agree on"
                         + (", else unsettled: " + "; ".join(unsettled) if unsettled else
                            " (they agree for every opponent)") + ".")
        claim = _claim(data, g)
        if claim:
            parts.append("So the paper's claim holds here: the FLC beats both computed-torque "
                         "laws, significantly after Holm's correction.")
        else:
            worse = [label(b) for b in ("pd", "pid") if b in names and decision[b] == b]
            parts.append("So the paper's claim does not hold here"
                         + (f": {' and '.join(worse)} beat{'s' if len(worse) == 1 else ''} the "
                            "FLC significantly." if worse else
                            ": the FLC does not beat both computed-torque laws significantly."))
        beaten = [label(b) for b in others if decision[b] == "flc"]
        lost = [label(b) for b in others if decision[b] == b]
        equivalent = [label(b) for b in others if decision[b] == stats.EQUIVALENT]
        tied = [label(b) for b in others if decision[b] == stats.NO_DIFFERENCE]
        unsure = [label(b) for b in others if decision[b] == UNSETTLED]
        fc = st.get("flc_beats_all_in")
        parts.append(
            "Over the whole test set (Holm-significant) the FLC beats "
            + (", ".join(beaten) if beaten else "none of the other laws")
            + (f"; {', '.join(lost)} beat{'s' if len(lost) == 1 else ''} it" if lost else "")
            + (f"; equivalent (two one-sided tests, within ±{100 * s['tie_margin']:g} %, Holm) "
               f"to {', '.join(equivalent)}" if equivalent else "")
            + (f"; no significant difference from {', '.join(tied)} (neither a difference nor "
               "equivalence shown)" if tied else "")
            + (f"; unsettled between tunes against {', '.join(unsure)}" if unsure else "")
            + (" — every other law of the study." if len(beaten) == len(others) else ".")
            + " A held-out class of scenarios in which the FLC beats every one of them "
            f"(sign test per class and law, Holm over the {fc['family_size']} class × law "
            "pairs): " + (", ".join(fc["classes"]) if fc["classes"] else "none") + ".")
        tight = _claim(data, g, "tight")
        parts.append(f"With the chatter bound halved (the best of the same trials that meet "
                     f"it) the claim {'holds' if tight else 'does not hold'}, so the verdict "
                     + ("does not depend on the bound." if tight == claim else
                        "depends on how much chatter is allowed."))
    viol = []
    for n in names:
        v = c[n]["test_violations"]["tuned"]
        viol.append(f"{label(n)} {_pct(v['chatter'])} chatter, {_pct(v['saturation'])} "
                    f"saturation, {_pct(v.get('speed'))} over the speed limits, "
                    f"{c[n]['test']['gross_failures']} gross failures (> 1°), "
                    f"{c[n]['test']['diverged']} diverged"
                    + f", ζ {c[n]['damping']:.2f}"
                    + (" (below the bound: every run breaks it)" if v["damping"] else ""))
    if any(c[n]["spread"]["n"] > 1 for n in names):
        parts.append("Spread over each law's tunes (training objective; held-out median): "
                     + "; ".join(
                         f"{label(n)} {_deg(c[n]['spread']['train_objective_rad'][0])}–"
                         f"{_deg(c[n]['spread']['train_objective_rad'][1])}; "
                         f"{_deg(c[n]['spread']['test_median_rms_error_rad'][0])}–"
                         f"{_deg(c[n]['spread']['test_median_rms_error_rad'][1])}"
                         for n in names) + ".")
    infeasible = [label(n) for n in names if not c[n]["train_feasible"]]
    unconverged = [label(n) for n in names if not c[n]["converged"]]
    if infeasible:
        parts.append("No trial met the constraints for " + ", ".join(infeasible) + " (the "
                     "least-violating trial is tested).")
    if unconverged:
        parts.append("The search had not converged for " + ", ".join(unconverged) + " (its "
                     "last quarter still improved the best by 1 % or more, or, restarted, it "
                     "reached the trial cap before a restart found the best again within 0.5 %).")
    parts.append(
        f"On the test set the tuned laws break the training constraints (chatter ≤ "
        f"{100 * cons['chatter_share']:g} % of each joint's torque limit, saturation ≤ "
        f"{100 * cons['saturation']:g} %{_speed_bound(cons)}) in this share of the runs: "
        + "; ".join(viol) + ".")
    return " ".join(parts)


def _speed_bound(cons: Mapping[str, Any]) -> str:
    """``, joint speeds over the limits ≤ 1 %`` (empty for a study stored before the speed
    bound existed)."""
    return "" if cons.get("speed") is None else \
        f", joint speeds over the limits ≤ {100 * cons['speed']:g} % of the samples"


def verdict(data: Mapping[str, Any]) -> str:
    """The study's verdict: the setting, each structure's verdict, and whether it depends on
    the gain structure."""
    s = data["settings"]
    cons = s["constraints"]
    gains = s["gains"]
    trials = "; ".join(f"{g}: " + ", ".join(f"{label(c)} {n}" for c, n in s["trials"][g].items())
                       for g in gains)
    parts = []
    if s["quick"]:
        parts.append("This is a smoke run (--quick): the budgets are far too small for its "
                     "numbers to mean anything about the controllers; run the full study "
                     "for a result.")
    parts.append(
        f"Each law was tuned with the same budget rule ({s['budget_rule']}; trials — "
        f"{trials}), seed, training set ({s['train']}, drawn like the test set with disjoint "
        f"seeds), puma hardware and constraints (each joint's chatter ≤ "
        f"{100 * cons['chatter_share']:g} % of its torque limit, damping ratio of the "
        f"linearised loop ≥ {cons['damping_min']:g}, saturation ≤ "
        f"{100 * cons['saturation']:g} %{_speed_bound(cons)}), then tested on "
        f"{s['test_size']} held-out scenarios (every run checked against the same constraints).")
    for g in gains:
        parts.append(data["structures"][g]["verdict"])
    claims = {g: _claim(data, g) for g in gains}
    if len(gains) > 1 and None not in claims.values():
        same = len(set(claims.values())) == 1
        parts.append("The verdict on the paper's claim "
                     + ("does not depend on the gain structure." if same else
                        "depends on the gain structure: " + ", ".join(
                            f"{g} {'holds' if v else 'does not hold'}"
                            for g, v in claims.items()) + "."))
    return " ".join(parts)


def _decision_cell(decision: str) -> str:
    """A pair's decision in a table: the winner's label, "equivalent", "unsettled" or
    "none"."""
    if decision == stats.NO_DIFFERENCE:
        return "none"
    return decision if decision in (stats.EQUIVALENT, UNSETTLED) else label(decision)


def _spread_cell(spread: Mapping[str, Any]) -> str:
    """A law's spread over its tunes: ``lo–hi / lo–hi (n tunes)`` [deg]."""
    o, m = spread["train_objective_rad"], spread["test_median_rms_error_rad"]
    return (f"{math.degrees(o[0]):.4g}–{math.degrees(o[1]):.4g} / "
            f"{math.degrees(m[0]):.4g}–{math.degrees(m[1]):.4g} ({spread['n']} "
            f"tune{'s' if spread['n'] != 1 else ''})")


def index_markdown(data: Mapping[str, Any]) -> str:
    """``index.md``: the tables, the verdict and links to every figure and file."""
    deg = 180.0 / math.pi
    s = data["settings"]
    title = ("# pumactl study (smoke run, --quick): not a result" if s["quick"] else
             "# pumactl study: tuned controllers on held-out scenarios")
    lines = [title, ""]
    if s["quick"]:
        lines += ["**This page is a smoke run** (`pumactl study --quick`): it checks that the "
                  "pipeline works end to end. Its budgets are far too small for the numbers "
                  "below to say anything about the controllers. Run `pumactl study` for a "
                  "result.", ""]
    lines += [f"Gain structures: {', '.join(s['gains'])}; training set {s['train']} (seeds "
              f"disjoint from the test set's), budget {s['budget_rule']}, seed {s['seed']}, "
              f"{s['hardware']} hardware, {s['test_size']} held-out test scenarios; "
              f"{s['duration_s']:g} s move + {s['hold_s']:g} s hold. Errors in degrees "
              "(study.json holds radians).", "", "## Verdict", "", data["verdict"], ""]
    check = data.get("physics_step_check")
    if check and check["flagged"]:
        lines += ["**The physics-step check is flagged** (a median moved by more than "
                  f"{100 * check['threshold']:g} % or a decision changed at a "
                  f"{check['factor']}× finer step: see *Physics step checked* below).", ""]
    nest = data.get("nesting") or {}
    if nest.get("pairs"):
        lines += ["## Nesting: no law tunes worse than a law it contains", "",
                  "Each law below contains the other at one parameter point (its registry "
                  "declares the map); the contained law's tuned parameters, mapped, were among "
                  "its start points.", "",
                  "| structure | law | contains | law's training objective [deg] | "
                  "contained law's [deg] | holds |", "|---|---|---|---|---|---|"]
        for p in nest["pairs"]:
            lines.append(f"| {p['gains']} | {label(p['law'])} | {label(p['nested'])} | "
                         f"{_objective(p['law_objective_rad'])} | "
                         f"{_objective(p['nested_objective_rad'])} | "
                         f"{'yes' if p['holds'] else '**BROKEN**'} |")
        lines += ["", ("**Broken: " + "; ".join(nest["broken"]) + ".**") if nest["broken"]
                  else "Every inequality holds.", ""]
    for g, st in data["structures"].items():
        names = list(st["controllers"])
        lines += [f"## {g} gains: per controller", "",
                  "| controller | trials (sampler, converged) | train objective tuned "
                  "(default) [deg] | paper's four, mean [deg] | ζ | test median [deg] | "
                  "test p90 [deg] | gross / diverged | test runs breaking chatter / "
                  "saturation / speed | test median, default [deg] | test median, tight "
                  "[deg] | tunes: training objective / test median, min–max [deg] |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for c in st["controllers"].values():
            v = c["test_violations"]["tuned"]
            paper = c["paper_scenarios_rms_error_rad"]
            zeta = f"{c['damping']:.2f}"
            lines.append(
                f"| {c['label']} | {c['trials']} ({c['sampler']}, "
                f"{'yes' if c['converged'] else 'no'}) | {c['train_objective'] * deg:.4g}"
                f"{'' if c['train_feasible'] else ' (no feasible trial)'} "
                f"({_objective(c['default_train_objective'])}) | "
                f"{np.mean(list(paper.values())) * deg:.4g} | "
                f"{zeta} | "
                f"{c['test']['median_rms_error_rad'] * deg:.4g} | "
                f"{c['test']['p90_rms_error_rad'] * deg:.4g} | "
                f"{c['test']['gross_failures']} / {c['test']['diverged']} | "
                f"{_pct(v['chatter'])} / {_pct(v['saturation'])} / {_pct(v.get('speed'))} | "
                f"{c['test_default']['median_rms_error_rad'] * deg:.4g} | "
                f"{c['test_tight']['median_rms_error_rad'] * deg:.4g} | "
                f"{_spread_cell(c['spread'])} |")
        lines += ["", "Tuned parameters (per joint j1–j6):", ""]
        for n, c in st["controllers"].items():
            ps = ", ".join(f"{k} = " + (f"{v:.4g}" if np.ndim(v) == 0 else
                                        "[" + ", ".join(f"{x:.4g}" for x in v) + "]")
                           for k, v in c["params"].items())
            near = f"; near a bound: {', '.join(c['near_bound'])}" if c["near_bound"] else ""
            lines.append(f"- {c['label']}: {ps}{near} ([best_params.json]"
                         f"({tune_folder(n, g)}/best_params.json), [convergence]"
                         f"({tune_folder(n, g)}/convergence.png))")
        lines += ["", f"## {g} gains: pairwise (A beats B: share of test scenarios where A's "
                  f"RMS error is smaller by more than {100 * s['tie_margin']:g} %; within it a "
                  "tie, one half)", "",
                  "Constrained: a test run that breaks a training constraint loses (two "
                  "broken runs by error); the verdict uses it. Equivalent: two one-sided "
                  f"sign tests on the paired log ratio within ±{100 * s['tie_margin']:g} %, "
                  "Holm.", "",
                  "| A vs B | tuned, constrained: win rate [Holm interval] | decision | "
                  "tuned, by error: win rate | decision | median ratio A/B [95 % BCa] | "
                  "Holm p (difference / equivalence) | default | tight bound | per tune "
                  "(constrained) → verdict |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for key, w in st["pairwise"]["tuned"].items():
            a, b = key.split("_vs_", 1)
            mr = w["median_ratio"]
            k = st["pairwise_constrained"]["tuned"][key]
            d = st["pairwise"]["default"][key]
            t = st["pairwise"]["tight"][key]
            lines.append(
                f"| {label(a)} vs {label(b)} | {_pct(k['win_rate'])} "
                f"[{_pct(k['ci_holm'][0])}, {_pct(k['ci_holm'][1])}] | "
                f"{_decision_cell(k['decision'])} | "
                f"{_pct(w['win_rate'])} [{_pct(w['ci_holm'][0])}, {_pct(w['ci_holm'][1])}] | "
                f"{_decision_cell(w['decision'])} | "
                f"{mr['median_ratio']:.3g} [{mr['ci'][0]:.3g}, {mr['ci'][1]:.3g}] | "
                f"{w['p_holm']:.2g} / {w['p_equivalence_holm']:.2g} | "
                f"{_pct(d['win_rate'])} [{_pct(d['ci_holm'][0])}, {_pct(d['ci_holm'][1])}] | "
                f"{_pct(t['win_rate'])} [{_pct(t['ci_holm'][0])}, {_pct(t['ci_holm'][1])}] | "
                + ", ".join(_decision_cell(x) for x in st["seed_decisions"][key]["per_seed"])
                + f" → {_decision_cell(st['seed_decisions'][key]['decision'])} |")
        others = [n for n in names if n != "flc"]
        lines += ["", f"## {g} gains: by scenario class (median test RMS error [deg], tuned)",
                  "", "| class | n | " + " | ".join(label(n) for n in names)
                  + "".join(f" | FLC beats {label(b)}" for b in others if "flc" in names)
                  + (" | FLC beats every law (Holm)" if "flc" in names else "")
                  + " |", "|---|---|" + "---|" * len(names)
                  + "---|" * (len(others) + 1 if "flc" in names else 0)]
        for cls, row in st["by_class"].items():
            lines.append(f"| {cls} | {row['n']} | "
                         + " | ".join(f"{row[n] * deg:.3g}" for n in names)
                         + "".join(f" | {_pct(row[f'flc_vs_{b}_win_rate'])}" for b in others
                                   if "flc" in names)
                         + ((" | yes" if cls in st["flc_beats_all_in"]["classes"] else " | no")
                            if "flc" in names else "") + " |")
        lines += ["", "The laws ranked by held-out median, with compute time per control "
                  "step: [leaderboard.html](leaderboard.html).", "",
                  f"![Pareto, {g} gains]({st['files']['pareto']})", "",
                  f"![Test RMS, {g} gains]({st['files']['test_rms_error']})", ""]
    if data.get("physics_step_check"):
        lines += step_check.step_check_markdown(data["physics_step_check"])
    if data.get("tasks"):
        from pumactl.tasks import tasks_markdown

        lines += tasks_markdown(data["tasks"])
    prof = data.get("profile")
    if prof:
        lines += ["## Where the time went", "",
                  f"Wall time {prof['wall_time_s']:.0f} s: "
                  + ", ".join(f"{k} {v:.0f} s" for k, v in prof["stages_s"].items())
                  + f"; of the tuning, {prof['tuning_simulation_s']:.0f} s simulating "
                  f"{prof['tuning_runs']} runs (see profile.json).", ""]
    return "\n".join(lines)
