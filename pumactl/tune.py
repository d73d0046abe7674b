"""Fair tuning: each controller's declared parameters tuned by Optuna under one set of limits.

``tune(controller, gains=G, train=T, seed=S, out_dir=DIR)`` searches the parameters the
registry declares tunable for the controller (:attr:`ControllerEntry.tunable`: pd ``kp, kv``;
pid ``+ ki, integral_limit``; flc ``e_scale, de_scale, u_scale``; fpid ``+ ki,
integral_limit``; a user law what it declares), each on a log scale within its declared range,
with the **gain structure** ``G`` (:mod:`pumactl.gain_structure`): ``scalar`` (one value for
all six joints), ``groups`` (arm j1–j3 and wrist j4–j6 each their own) or ``joint`` (one value
per joint). Any law's tunables expand alike.

**Training set** ``T``: ``paper`` (the paper's four scenarios, or the named ``scenarios``, one
sensor-noise seed) or ``random:N`` (``N`` scenarios drawn like the study's held-out set,
:func:`pumactl.draws.random_training_set`: seeds disjoint from the test set's, one sensor-noise
seed each); ``random:N+paper`` adds the paper's four.

**Objective**: the mean over the training scenarios of the run's overall RMS tracking error
[rad] (RMS over all samples and joints of ``e = q_d − q``), on the ``puma`` hardware profile by
default, 5 s move + 1 s hold.

**Constraints** (:class:`pumactl.constraints.Constraints`, the same for every controller and
checked again on every test run of the study): no run diverges; each joint's torque chatter
≤ 1 % of its torque limit; the linearised nominal loop's damping ratio ζ ≥ 0.3; saturation
≤ 1 % of the samples; joint speeds above the hardware's speed limits in ≤ 1 % of the samples
(the ``puma`` profile's 1.92–5.74 rad/s). A trial that breaks one is *infeasible* and can
never be the best. Its objective (:func:`penalty`): simulated, :data:`INFEASIBLE` + its
summed relative excess, so the search learns to avoid it; with a diverged run
:data:`DIVERGED`. A trial whose parameters break the damping bound is not simulated at all
(ζ does not depend on the runs) and records :data:`RULED_OUT` + its damping excess: it
ranks below every simulated trial, because its other constraints are unknown, not met.
(Scored like a simulated infeasible trial, its unknown chatter and saturation counted as
zero, a trial just under the damping bound beat every simulated one that broke a torque
bound: the fuzzy PID's search hugged ζ = 0.297 from below for 640 trials and never simulated
a feasible point.)

**Coordinates** (:func:`search_space`, :mod:`pumactl.controllers.coordinates`): a law whose
small-signal loop is second or third order (pd, pid, flc, fpid, dob, osc) is searched in its
natural coordinates per group, ``wn`` (ωn), ``zeta`` (ζ) and for PID-type laws ``wi`` (ωi,
``(s² + 2ζωn·s + ωn²)(s + ωi)``), the rest of its tunables (the FLC's ``e_scale``, the clamp,
the observer's ``k_o``) as they are; ζ's range starts at the damping bound, so that bound is a
box bound and no trial breaks it. A point whose law keywords fall outside their declared ranges
(possible for the fuzzy scalings) is not simulated and ranks like one the damping bound rules
out (``violation`` ``range``). ``coords="raw"`` searches the declared tunables as before (a law
without natural coordinates always is).

**Search** (:func:`choose_sampler`): Optuna's multivariate TPE for up to
:data:`TPE_MAX_PARAMS` search parameters; above, **IPOP-CMA-ES** (:mod:`pumactl.ipop`: the
``cmaes`` package's CMA, started at the defaults, restarted with a doubled population when a
restart's distribution has concentrated (Hansen's TolHistFun and TolX) and its best has been
**polished** (SciPy's COBYQA on the mean RMS error with each run's and joint's chatter share,
the saturation, speed and damping bounds as constraints: :func:`polish_measure`; its trials
recorded with ``phase`` ``polish``), until a restart after
the first finds the best before it again within 0.5 % and improves it by < 0.5 %:
``converged``) under a trial cap; ``sampler="cmaes"`` is one Optuna CMA-ES run of a fixed
budget. **Budget** (:func:`default_budget`): ``trials`` or, by default, 40 + 70 per search
parameter (:func:`default_trials`), times :data:`TRIAL_CAP_FACTOR` as the IPOP search's cap.
**Convergence** of a TPE or one-run CMA-ES search: the best objective of the last quarter of
the trials improved the best before it by less than 1 % (:func:`converged`);
``best_params.json`` says whether it did, and for IPOP the restarts (population, trials, best
before and after: the evidence) under ``search``.

**Reproducible and resumable**: the record of completed trials lives in ``DIR/study.log``
(Optuna's journal storage) and every closed-loop run in ``DIR/runs.csv`` (the sweep table,
keyed by the run's parameters). Trials are proposed in rounds whose runs go to the backend at
once (TPE: ``batch`` trials, default 8; CMA-ES: trial 0 alone, then one generation per round);
round ``r`` is proposed by an in-memory Optuna study holding only the completed rounds before
it (CMA-ES's state travels in their system attributes), trial ``k`` by a sampler seeded with
``(seed, k)``; an IPOP search replays its restarts from the recorded objectives (restart
``r`` seeded with ``(seed, r)``, its trials tagged with ``r``). So the same command and seed
give the same trials, and a tune killed at any moment and started again with the same command
proposes the interrupted round again, records only its missing trials, and reads every run
already in ``runs.csv`` instead of repeating it.
Trial 0 is the registry's default parameters (a tunable the defaults leave unset, such as
PID-CTC's clamp, at its upper bound: the loosest), so the tuned controller is never worse than
its default on the training objective — the defaults as the structure can hold them: where
they differ between the joints of a group (the Slotine–Li laws' ``kd``), the group's geometric
mean (:func:`pumactl.gain_structure.flatten`), so a ``scalar`` tune's trial 0 may differ from
the default law.

Outputs in ``DIR``: ``best_params.json`` (``{"controller", "params" (per joint unless
scalar), "natural_params", "search_params", "coords", "objective", "constraints", "gains",
"train", "converged", "near_bound", "trial_cap" and "search" (IPOP), ...}``; the
objective is recomputed with the serial loop, so ``pumactl simulate --params
best_params.json`` on a paper training scenario gives its term exactly), ``trials.csv`` (one row
per completed trial) and ``convergence.png`` (best feasible objective against trial).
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

from pumactl import draws
from pumactl.config import DEFAULT_DT_S, DEFAULT_DURATION_S, DEFAULT_HOLD_S
from pumactl.constraints import Constraints, check_runs, joint_chatter_shares, loop_damping
from pumactl.controllers import coordinates
from pumactl.controllers.registry import ControllerEntry, PerJointParamsError, get_controller
from pumactl.gain_structure import GAIN_STRUCTURES, assemble, expand, flatten
from pumactl.io import atomic_write_text, locked_dir, read_regular_text
from pumactl.ipop import IpopSearch
from pumactl.scenarios import PAPER_SCENARIOS

__all__ = [
    "COORDS", "DIVERGED", "INFEASIBLE", "RULED_OUT", "TPE_MAX_PARAMS", "TRAINING_SCENARIOS",
    "TRIAL_CAP_FACTOR", "SearchSpace", "Training", "TuneResult", "choose_sampler", "converged",
    "default_budget", "default_trials", "evaluate_points", "from_unit", "near_bound",
    "parse_train", "penalty", "polish_measure", "probe_law", "to_unit",
    "scenario_spec", "search_space", "training_specs", "tune",
]

INFEASIBLE: float = 10.0
"""Objective [rad] recorded for an infeasible trial, plus its violation (≫ any feasible one)."""
DIVERGED: float = 10.0 * INFEASIBLE
"""Objective [rad] recorded for a trial with a diverged run."""
RULED_OUT: float = 1e9
"""Objective [rad] recorded, plus the damping excess, for a trial the damping bound rules out
before it is simulated: above every simulated trial's (their scores are capped at half of it;
a simulated violation's summed relative excess reaches that only for bounds below ~1e-7)."""
TRAINING_SCENARIOS: tuple[str, ...] = PAPER_SCENARIOS
"""Default training scenarios of ``--train paper``: the paper's four."""
DEFAULT_BATCH = 8
TPE_MAX_PARAMS = 3
"""Most search parameters searched by TPE; more go to CMA-ES."""
TRIALS_BASE, TRIALS_PER_PARAM = 40, 70
"""Default budget: ``TRIALS_BASE + TRIALS_PER_PARAM × (search parameters)`` trials (the
study's too). 70, not 60: pd ``groups`` on the paper's four under the first study's
constraints (the audit's test of the search) needs 309 CMA-ES trials with seed 0 to come within
10 % of the audit's 0.0097° (0.01093° at 280, 0.01019° at 320); more trials never make a
search worse (trial ``k`` does not depend on the budget)."""
NEAR_BOUND = 0.1
"""A tuned value within this share of its range (log space for a log-scale tunable) of a
bound is reported as *near a bound*: the range, not the objective, may have stopped it."""
CONVERGED_GAIN = 0.01
"""A TPE or one-run CMA-ES search has converged when its last quarter improved the best by less
than this (an IPOP search has its own rule, :mod:`pumactl.ipop`)."""
TRIAL_CAP_FACTOR = 10
"""An IPOP search's default trial cap: this many times :func:`default_trials` (it stops
earlier when its stopping rule holds)."""
COORDS: tuple[str, ...] = ("auto", "natural", "raw")
"""``coords`` of :func:`tune`: ``natural`` (:mod:`pumactl.controllers.coordinates`), ``raw``
(the law's declared tunables) or ``auto`` (natural where the law has them)."""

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


def default_trials(n_params: int) -> int:
    """The default budget for ``n_params`` search parameters (see :data:`TRIALS_BASE`)."""
    return TRIALS_BASE + TRIALS_PER_PARAM * int(n_params)


def default_budget(controller: str, gains: str, *, sampler: str = "auto",
                   base: int = TRIALS_BASE, per_param: int = TRIALS_PER_PARAM,
                   cap_factor: int = TRIAL_CAP_FACTOR) -> int:
    """The trials a tune of ``controller`` under ``gains`` runs by default: ``base +
    per_param × (search parameters)``, times ``cap_factor`` for the ``ipop`` sampler (then a
    cap: it stops when its rule holds). Natural coordinates have as many search parameters as
    the raw ones, so the count does not depend on ``coords``. What ``tune(trials=None)``
    uses; the CLI and the study ask it instead of repeating the rule.

    Raises:
        ValueError: an unknown controller, structure or sampler.
    """
    entry = get_controller(controller)
    n = len(expand(entry.tunable, gains))
    kind = choose_sampler(n) if sampler == "auto" else sampler
    if kind not in ("tpe", "cmaes", "ipop"):
        raise ValueError(f"sampler must be auto, tpe, ipop or cmaes, got {sampler!r}")
    return (int(base) + int(per_param) * n) * (int(cap_factor) if kind == "ipop" else 1)


def choose_sampler(n_params: int) -> str:
    """``"tpe"`` for up to :data:`TPE_MAX_PARAMS` search parameters, else ``"ipop"`` (CMA-ES
    with restarts of growing population, :mod:`pumactl.ipop`). ``"cmaes"``, one CMA-ES run of
    a fixed budget (Optuna's sampler), is chosen only by name."""
    return "tpe" if n_params <= TPE_MAX_PARAMS else "ipop"


@dataclass(frozen=True)
class SearchSpace:
    """What a tune searches: ``tunables`` (the law's declared ones for ``coords="raw"``, its
    natural coordinates otherwise) under the gain structure ``gains``."""

    controller: str
    coords: str
    tunables: tuple[Any, ...]
    gains: str

    @property
    def params(self) -> list[Any]:
        """The search parameters (:func:`~pumactl.gain_structure.expand`)."""
        return expand(self.tunables, self.gains)

    def law(self, values: Mapping[str, float]) -> dict[str, Any]:
        """The law's keywords from the search values."""
        per = assemble(values, self.tunables, self.gains)
        return per if self.coords == "raw" else coordinates.to_law(self.controller, per)

    def values(self, law_params: Mapping[str, Any]) -> dict[str, float]:
        """The search values of the law's keywords (a group's joints averaged as
        :func:`~pumactl.gain_structure.flatten` does, in the search's coordinates)."""
        per = law_params if self.coords == "raw" else \
            coordinates.from_law(self.controller, law_params)
        return flatten(per, self.tunables, self.gains)

    def natural(self, law_params: Mapping[str, Any]) -> dict[str, Any] | None:
        """The law's keywords in natural coordinates (``None`` for a law without them)."""
        if coordinates.coordinates_of(self.controller) is None:
            return None
        try:
            return coordinates.from_law(self.controller, law_params)
        except ValueError:
            return None


def search_space(entry: ControllerEntry, gains: str, coords: str = "auto",
                 zeta_min: float | None = None) -> SearchSpace:
    """The :class:`SearchSpace` of ``entry`` (``zeta_min``: the damping bound, ζ's lower edge
    in natural coordinates).

    Raises:
        ValueError: an unknown ``coords``, or ``natural`` for a law without them.
    """
    if coords not in COORDS:
        raise ValueError(f"coords must be one of {', '.join(COORDS)}, got {coords!r}")
    has = coordinates.coordinates_of(entry.name) is not None
    if coords == "natural" and not has:
        raise ValueError(f"coords 'natural': controller {entry.name!r} has none; laws that "
                         f"have them: {', '.join(coordinates.COORDINATES)}")
    if coords == "raw" or not has:
        return SearchSpace(entry.name, "raw", tuple(entry.tunable), gains)
    return SearchSpace(entry.name, "natural",
                       coordinates.natural_tunables(entry.name, zeta_min), gains)


def cma_popsize(n_params: int) -> int:
    """CMA-ES's default population, ``4 + ⌊3·ln n⌋`` (Hansen; the ``cmaes`` package's)."""
    return 4 + int(math.floor(3.0 * math.log(max(int(n_params), 1))))


@dataclass(frozen=True)
class Training:
    """A training set: ``paper`` (named scenarios) or ``random`` (``n`` drawn, optionally
    with the paper's four)."""

    kind: str = "paper"
    n: int = 0
    with_paper: bool = False

    @property
    def label(self) -> str:
        if self.kind == "paper":
            return "paper"
        return f"random:{self.n}" + ("+paper" if self.with_paper else "")


def parse_train(value: Any) -> Training:
    """``"paper"``, ``"random:N"`` or ``"random:N+paper"`` (or a :class:`Training`).

    Raises:
        ValueError: anything else (names the value and the accepted forms).
    """
    if isinstance(value, Training):
        return value
    text = str(value).strip()
    if text == "paper":
        return Training()
    head, _, n_text = text.partition(":")
    with_paper = n_text.endswith("+paper")
    n_text = n_text[: -len("+paper")] if with_paper else n_text
    if head == "random" and n_text.isdigit() and int(n_text) >= 1:
        if int(n_text) < draws.MIN_TRAINING_SIZE:
            raise ValueError(f"train must be 'paper', 'random:N' or 'random:N+paper' with N >= "
                             f"{draws.MIN_TRAINING_SIZE} (every disturbance kind and move family "
                             f"in every training set), got {value!r}")
        return Training("random", int(n_text), with_paper)
    raise ValueError(f"train must be 'paper', 'random:N' or 'random:N+paper' with N >= "
                     f"{draws.MIN_TRAINING_SIZE}, got {value!r}")


def scenario_spec(name: str, controller: str, *, hardware: str = "puma",
                  params: Mapping[str, Any] | None = None,
                  duration_s: float = DEFAULT_DURATION_S, hold_s: float = DEFAULT_HOLD_S,
                  dt_s: float = DEFAULT_DT_S) -> Any:
    """The :class:`~pumactl.sweep.RunSpec` of a named training scenario (``dt_s``: its
    physics step, :attr:`~pumactl.sweep.RunSpec.dt_s`).

    Raises:
        ValueError: a scenario that has no spec form (lists the valid ones).
    """
    from pumactl.sweep import RunSpec

    if name not in _SCENARIO_SPECS:
        raise ValueError(f"scenario {name!r} cannot be a training scenario; valid: "
                         f"{', '.join(_SCENARIO_SPECS)}")
    return RunSpec(controller, **_SCENARIO_SPECS[name], duration_s=duration_s, hold_s=hold_s,
                   hardware=hardware, params=dict(params or {}), dt_s=dt_s)


def training_set(train: Training, scenarios: Sequence[str], seed: int,
                 duration_s: float = DEFAULT_DURATION_S) -> list[dict[str, Any]]:
    """The training scenarios: ``{"name"}`` for a named one, a drawn scenario (with
    ``noise_seed``; its move of ``U(0.4, 1.6)·duration_s``) and ``"name": "random-i"`` for a
    random one."""
    named = [{"name": s} for s in (scenarios if train.kind == "paper" else
                                   (PAPER_SCENARIOS if train.with_paper else ()))]
    drawn = [] if train.kind == "paper" else [
        {"name": f"random-{i}", **sc}
        for i, sc in enumerate(draws.random_training_set(train.n, seed, duration_s))]
    return named + drawn


def _spec(controller: str, scenario: Mapping[str, Any], params: Mapping[str, Any], *,
          hardware: str, duration_s: float, hold_s: float, dt_s: float = DEFAULT_DT_S) -> Any:
    if "noise_seed" in scenario:
        return draws.scenario_spec(controller, scenario, params, hardware=hardware,
                                   duration_s=duration_s, hold_s=hold_s, dt_s=dt_s)
    return scenario_spec(scenario["name"], controller, hardware=hardware, params=params,
                         duration_s=duration_s, hold_s=hold_s, dt_s=dt_s)


def training_specs(controller: str, params: Mapping[str, Any],
                   scenarios: Sequence[str | Mapping[str, Any]], *, hardware: str,
                   duration_s: float, hold_s: float, dt_s: float = DEFAULT_DT_S) -> list[Any]:
    """One spec per training scenario (a name or a :func:`training_set` entry)."""
    return [_spec(controller, {"name": s} if isinstance(s, str) else s, params,
                  hardware=hardware, duration_s=duration_s, hold_s=hold_s, dt_s=dt_s)
            for s in scenarios]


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


def _hardware_name(hardware: Any) -> str:
    from pumactl.sweep import hardware_field

    return hardware_field(hardware)


def _torque_limit(hardware: str) -> Any:
    from pumactl.hardware import get_hardware

    return get_hardware(json.loads(hardware) if hardware.startswith("{") else hardware
                        ).torque_limit_nm


def penalty(violation: float, *, simulated: bool = True, diverged: bool = False) -> float:
    """The objective [rad] recorded for an infeasible trial with summed relative excess
    ``violation`` (≥ 0): ``INFEASIBLE + v`` if it was simulated (at most ``RULED_OUT / 2``),
    ``DIVERGED`` if a run diverged, ``RULED_OUT + v`` if the damping bound ruled it out before
    any run. Feasible objectives (mean RMS errors, rad) lie below ``INFEASIBLE``."""
    if diverged:
        return DIVERGED
    if not simulated:
        return RULED_OUT + violation
    return min(INFEASIBLE + violation, 0.5 * RULED_OUT)


def evaluate(rows: Sequence[Mapping[str, Any]], constraints: Constraints, torque_limit_nm: Any,
             damping: float | None = None) -> dict[str, Any]:
    """Objective and constraints of one trial from its training rows (one per scenario;
    none when the damping bound alone already rules it out)."""
    rms = [float(r["rms_error_rad"]) for r in rows]
    check = check_runs(rows, constraints, torque_limit_nm, damping)
    out = {"per_scenario_rms_error_rad": rms, "torque_chatter_nm": check["chatter_nm"],
           "chatter_share": check["chatter_share"],
           "saturation_fraction": check["saturation_fraction"],
           "speed_limit_fraction": check["speed_limit_fraction"], "damping": damping,
           "diverged": check["diverged"], "violation": ",".join(check["violations"]),
           # per run and joint: what an IPOP polish models (the bound's max has kinks)
           "chatter_shares": joint_chatter_shares(rows, torque_limit_nm)
           if torque_limit_nm is not None and rows else None}
    if check["diverged"]:
        out.update(objective=penalty(check["violation"], diverged=True), feasible=False)
        return out
    if not rows:  # ruled out by its parameters alone (damping): other constraints unknown
        out.update(objective=penalty(check["violation"], simulated=False), feasible=False)
        return out
    mean = float(np.mean(rms))
    feasible = not check["violations"]
    out.update(objective=mean if feasible else penalty(check["violation"]),
               feasible=feasible, mean_rms_error_rad=mean)
    return out


def evaluate_points(entry: ControllerEntry, sspace: SearchSpace,
                    values: Sequence[Mapping[str, float]], *,
                    train_set: Sequence[Mapping[str, Any]], hardware: str,
                    constraints: Constraints, torque_limit_nm: Any, table: Any,
                    duration_s: float, hold_s: float, dt_s: float = DEFAULT_DT_S
                    ) -> list[dict[str, Any]]:
    """:func:`evaluate` of each set of search values, as a tune's trials are: the law built
    as the structure passes it, its declared ranges (natural coordinates map into them or not)
    and its damping checked first, the training runs (on ``table``, a
    :class:`~pumactl.sweep.SweepTable`) only of those they leave."""
    law_params = [sspace.law(v) for v in values]
    excess = [range_excess(entry, p) for p in law_params]
    damping = [None if x else _damping(entry.name, p)
               for p, x in zip(law_params, excess, strict=True)]
    run_now = [i for i, d in enumerate(damping)
               if not excess[i] and not _damping_rules_out(d, constraints)]
    specs = [training_specs(entry.name, law_params[i], train_set, hardware=hardware,
                            duration_s=duration_s, hold_s=hold_s, dt_s=dt_s) for i in run_now]
    flat = [sp for group in specs for sp in group]
    by_key = {r["key"]: r for r in (table.run(flat) if flat else [])}
    results: list[list[dict[str, Any]]] = [[] for _ in values]
    for i, group in zip(run_now, specs, strict=True):
        results[i] = [by_key[sp.key()] for sp in group]
    return [_out_of_range(x) if x else evaluate(rows, constraints, torque_limit_nm, d)
            for rows, d, x in zip(results, damping, excess, strict=True)]


def to_unit(space: Sequence[Any], values: Mapping[str, float]) -> np.ndarray:
    """Search values as a point of the unit box (log space for a log-scale tunable)."""
    return np.array([_unit(float(values[sp.name]), sp.tunable) for sp in space])


def from_unit(space: Sequence[Any], x: np.ndarray) -> dict[str, float]:
    """The search values at unit point ``x`` (the inverse of :func:`to_unit`)."""
    return {sp.name: _from_unit(float(x[k]), sp.tunable) for k, sp in enumerate(space)}


def _distributions(space: Sequence[Any]) -> dict[str, Any]:
    import optuna

    return {sp.name: optuna.distributions.FloatDistribution(sp.tunable.low, sp.tunable.high,
                                                            log=sp.tunable.log)
            for sp in space}


def _sampler(kind: str, seed: int, index: int, popsize: int, x0: Mapping[str, float]) -> Any:
    import optuna

    s = int(np.random.SeedSequence([seed, index]).generate_state(1)[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        if kind == "cmaes":
            # started at the defaults (x0; deprecated in Optuna 4.9, kept until 6, hence
            # optuna<6 in pyproject): from the centre of the wide log box it searched 400 trials
            # of flc groups without finding one that met both the damping and chatter bounds
            warnings.simplefilter("ignore", FutureWarning)
            return optuna.samplers.CmaEsSampler(
                x0=dict(x0), seed=s, n_startup_trials=0, popsize=popsize,
                warn_independent_sampling=False)
        return optuna.samplers.TPESampler(seed=s, n_startup_trials=8, multivariate=True)


def _open_study(out: Path, name: str, overwrite: bool = False) -> Any:
    """The record of completed trials: Optuna's journal storage in ``DIR/study.log`` (an
    append-only JSON-lines file, fsync'd per write, a torn last line ignored on reading).
    Chosen over Optuna's SQLite storage because it writes a trial in ~2 ms instead of ~0.25 s
    (measured on the shared 2-core machine at a load of ~9: 120 trials took 30 s in SQLite,
    a quarter of that tune; 0.25 s in the journal)."""
    import optuna
    from optuna.storages.journal import JournalFileBackend, JournalFileSymlinkLock

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    path = str((out / "study.log").resolve())
    def open_() -> Any:
        # a lock left by a killed tune is taken over after 5 s
        storage = optuna.storages.JournalStorage(JournalFileBackend(
            path, lock_obj=JournalFileSymlinkLock(path, grace_period=5)))
        # the record only: every round is proposed by an in-memory study (see tune)
        return optuna.create_study(study_name=name, storage=storage, load_if_exists=True,
                                   direction="minimize")

    try:
        return open_()
    except Exception as exc:  # a damaged journal: optuna's or json's errors
        if not overwrite:
            raise ValueError(f"{path} is not a readable Optuna study ({type(exc).__name__}: "
                             f"{' '.join(str(exc).split())[:120]}); pass --overwrite to start "
                             "the tune afresh (runs.csv is kept and reused)") from None
    with contextlib.suppress(FileNotFoundError):
        Path(path).unlink()
    return open_()


def _round(index: int, trials: int, kind: str, batch: int) -> tuple[int, int]:
    """The round ``[start, stop)`` holding trial ``index`` (CMA-ES: trial 0 alone, then
    generations of ``batch``)."""
    offset = 1 if kind == "cmaes" else 0
    if index < offset:
        return 0, 1
    start = offset + (index - offset) // batch * batch
    return start, min(start + batch, trials)


def near_bound(values: Mapping[str, float], space: Sequence[Any],
               share: float = NEAR_BOUND) -> list[str]:
    """The search parameters whose value lies within ``share`` of its range of a bound
    (log space for a log-scale tunable)."""
    out = []
    for sp in space:
        t = sp.tunable
        x = float(values[sp.name])
        if t.log:
            pos = (math.log(x) - math.log(t.low)) / (math.log(t.high) - math.log(t.low))
        else:
            pos = (x - t.low) / (t.high - t.low)
        if pos < share or pos > 1.0 - share:
            out.append(sp.name)
    return out


def converged(objectives: Sequence[float], gain: float = CONVERGED_GAIN) -> bool:
    """True when the best of the last quarter of ``objectives`` (in trial order) improved the
    best of the trials before it by less than ``gain`` (relative). Fewer than 4 trials: False.
    """
    n = len(objectives)
    if n < 4:
        return False
    cut = n - n // 4
    before = min(objectives[:cut])
    best = min(objectives)
    return bool(before > 0 and (before - best) / before < gain)


def _settings(entry: ControllerEntry, seed: int, hardware: str, train: Training,
              scenarios: Sequence[str], space: SearchSpace, sampler: str, duration_s: float,
              hold_s: float, constraints: Constraints, batch: int) -> dict[str, Any]:
    out = {"controller": entry.name, "seed": seed, "hardware": hardware,
           "train": train.label, "scenarios": list(scenarios), "gains": space.gains,
           "sampler": sampler, "duration_s": duration_s, "hold_s": hold_s,
           "constraints": constraints.to_dict(), "batch": batch,
           "tunable": [[t.name, t.low, t.high, t.log] for t in space.tunables]}
    if space.coords != "raw":  # a raw tune's settings as before: its folder still resumes
        out["coords"] = space.coords
    return out


def first_params(entry: ControllerEntry, gains: str | SearchSpace) -> dict[str, float]:
    """Trial 0's search values: the registry's defaults (a tunable they leave unset at its
    upper bound), in the search's coordinates, a value outside its range moved to the nearer
    edge (in natural coordinates a default ζ below the damping bound is raised to it)."""
    space = gains if isinstance(gains, SearchSpace) else \
        SearchSpace(entry.name, "raw", tuple(entry.tunable), gains)
    defaults = entry.default_params()
    base = {t.name: (defaults[t.name] if defaults.get(t.name) is not None else t.high)
            for t in entry.tunable}
    values = space.values(base)
    if space.coords == "raw":
        return values
    return {sp.name: min(max(values[sp.name], sp.tunable.low), sp.tunable.high)
            for sp in space.params}


def tune(controller: str, *, trials: int | None = None, seed: int = 0, out_dir: str | Path,
         hardware: Any = "puma", train: Any = "paper",
         scenarios: Sequence[str] = TRAINING_SCENARIOS, gains: str = "scalar",
         constraints: Constraints | None = None, sampler: str = "auto",
         duration_s: float = DEFAULT_DURATION_S, hold_s: float = DEFAULT_HOLD_S,
         backend: str = "batch", workers: int | None = None, batch: int = DEFAULT_BATCH,
         progress: Callable[[int, int, float], None] | None = None,
         overwrite: bool = False,
         start_from: Sequence[Mapping[str, Any]] = (), coords: str = "auto",
         dt_s: float = DEFAULT_DT_S) -> TuneResult:
    """Tune ``controller`` (see the module docstring) and write the outputs to ``out_dir``.

    Args:
        controller: a registry name or ``package.module:ClassName`` with declared tunables.
        trials: number of completed trials, ≥ 1 (trial 0 is the default parameters);
            ``None``: :func:`default_trials` of the search's dimension. For the ``ipop``
            sampler the trial cap (``None``: :data:`TRIAL_CAP_FACTOR` × that); the search
            stops earlier when its stopping rule holds.
        seed: seed of the search and of a random training set, ≥ 0.
        out_dir: output folder; an existing tune there is resumed when the settings match.
        hardware: hardware profile of the training runs (default ``puma``).
        train: ``"paper"``, ``"random:N"`` or ``"random:N+paper"`` (see :func:`parse_train`).
        scenarios: the named training scenarios of ``train="paper"`` (see
            :func:`scenario_spec`).
        gains: gain structure, ``scalar``, ``groups`` or ``joint``.
        constraints: the bounds (default :class:`~pumactl.constraints.Constraints()`).
        sampler: ``auto`` (:func:`choose_sampler`), ``tpe``, ``ipop`` (restarts) or
            ``cmaes`` (one run).
        duration_s, hold_s: the move and hold of each run [s].
        dt_s: the physics step of each run [s] (:attr:`pumactl.sweep.RunSpec.dt_s`: 1 ms or
            a whole fraction of it; the controller still runs every 1 ms).
        backend, workers: how the runs are executed (see :func:`pumactl.sweep.run_sweep`).
        batch: TPE trials proposed per round (their runs execute together); CMA-ES rounds
            are its generations.
        progress: ``progress(done, total, best_objective)`` after each round.
        overwrite: replace the outputs of a finished tune with different settings.
        start_from: law parameters (a ``best_params.json``'s ``params``, e.g. the best of a
            poorer gain structure) evaluated as extra trials after the search, on the same
            training runs and constraints, each projected onto ``gains`` as
            :func:`~pumactl.gain_structure.flatten` does (exact from a poorer structure: a
            ``scalar`` point is a ``groups`` point). They do not steer the search (its trials
            are those of a tune without them) but count for the best: a ``groups`` tune
            started from the ``scalar`` best is never worse than it. Not part of the
            settings: adding one to a finished tune evaluates only it.
        coords: ``auto``, ``natural`` or ``raw`` (:data:`COORDS`): the coordinates searched.

    Returns:
        A :class:`TuneResult`.

    Raises:
        ValueError: bad arguments, a law that cannot be built with the structure's parameters
            (:func:`probe_law`: checked before anything is written), or ``out_dir`` holds a
            tune with other settings (and not ``overwrite``).
        OutputBusyError: another tune is running in ``out_dir``.

    A start that fails (an exception, not a kill) before it records a trial removes the files
    it wrote (settings, study record, runs table) and leaves ``out_dir`` as it found it.
    """
    entry = get_controller(controller)
    if not entry.tunable:
        raise ValueError(f"controller {entry.name!r} declares no tunable parameters; give its "
                         "class a 'tunable' attribute, e.g. [(\"kp\", 1.0, 1e4)]")
    if gains not in GAIN_STRUCTURES:
        raise ValueError(f"gains must be one of {', '.join(GAIN_STRUCTURES)}, got {gains!r}")
    constraints = Constraints() if constraints is None else constraints
    if not isinstance(constraints, Constraints):
        raise ValueError(f"constraints must be a Constraints, got {type(constraints).__name__}")
    sspace = search_space(entry, gains, coords, constraints.damping_min)
    space = sspace.params
    kind = choose_sampler(len(space)) if sampler == "auto" else sampler
    if kind not in ("tpe", "cmaes", "ipop"):
        raise ValueError(f"sampler must be auto, tpe, ipop or cmaes, got {sampler!r}")
    if trials is None:
        trials = default_budget(entry.name, gains, sampler=kind)
    trials = _check_int("trials", trials, 1)
    seed = _check_int("seed", seed, 0)
    batch = _check_int("batch", batch, 1)
    train = parse_train(train)
    scenarios = list(scenarios)
    if train.kind == "paper" and not scenarios:
        raise ValueError("scenarios must name at least one training scenario")
    for s in scenarios:
        scenario_spec(s, entry.name)  # validates the name
    hw = _hardware_name(hardware)
    limit = _torque_limit(hw)
    train_set = training_set(train, scenarios, seed, duration_s)
    starts = start_points(entry, start_from, sspace)
    # the law built once as the trials build it, before anything is written or simulated: a
    # constructor that takes scalars only fails here, with what to do, not inside a run
    probe_law(entry, sspace)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"output directory {str(out)!r} exists and is not a directory")
    made_dir = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    popsize = cma_popsize(len(space))
    round_size = popsize if kind in ("cmaes", "ipop") else batch
    settings = _settings(entry, seed, hw, train, scenarios if train.kind == "paper" else [],
                         sspace, kind, float(duration_s), float(hold_s), constraints,
                         round_size)
    from pumactl.sweep.spec import physics_step  # (the sweep: imported where it is used)

    dt_s = physics_step(dt_s)
    if dt_s != DEFAULT_DT_S:  # a 1 ms tune's settings as before: its folder still resumes
        settings["dt_s"] = dt_s
    # one tune per folder: a second one (an --overwrite above all) must not delete the
    # study.log and runs.csv of a tune that is running
    with locked_dir(out, "tune"):
        created = [n for n in _START_FILES if not (out / n).exists()]
        recorded: list[int] = []  # the trials this start records
        try:
            _check_settings(out, settings, trials, overwrite)
            _check_budget(out, trials, overwrite)
            _open_study(out, f"tune-{entry.name}", overwrite)  # a damaged record: say so now
            return _tune(entry, out, settings, trials, seed, sspace, train_set, hw, limit,
                         constraints, kind, popsize, round_size, duration_s, hold_s, backend,
                         workers, progress, recorded, starts)
        except Exception:
            # a start that failed before its first trial leaves nothing that would refuse
            # the next tune into DIR (its settings) or feed it stale runs; a kill
            # (KeyboardInterrupt, SIGTERM's SystemExit) keeps everything, to resume
            if not recorded:
                _undo_failed_start(out, created, made_dir)
            raise


_START_FILES: tuple[str, ...] = ("tune_settings.json", "study.log", "runs.csv")
"""What a tune writes before its first trial completes (see :func:`_undo_failed_start`)."""


def probe_law(entry: ControllerEntry, gains: str | SearchSpace) -> None:
    """Build ``entry``'s law once from trial 0's parameters as the structure ``gains`` passes
    them (a number per tunable for ``scalar``, six otherwise).

    Raises:
        ValueError: the law cannot be built; for a constructor that rejects per-joint values
            (a plugin taking scalars only) under ``groups`` or ``joint``, a message naming
            the controller, the tunables, the structure, what was passed and what to do.
    """
    space = gains if isinstance(gains, SearchSpace) else \
        SearchSpace(entry.name, "raw", tuple(entry.tunable), gains)
    gains = space.gains
    params = space.law(first_params(entry, space))
    try:
        entry.make(**params)
    except PerJointParamsError as exc:
        names = ", ".join(repr(n) for n in exc.names)
        first = exc.names[0]
        raise ValueError(
            f"controller {entry.name!r} cannot be tuned with --gains {gains}: that structure "
            f"passes each tunable as 6 values, one per joint (trial 0: {first}="
            f"{[float(x) for x in params[first]]}), and its constructor rejects them for "
            f"tunable{'s' if len(exc.names) > 1 else ''} {names} "
            f"({type(exc.cause).__name__}: {' '.join(str(exc.cause).split())}); make the "
            f"constructor accept a scalar or 6 values per tunable, e.g. {first} = "
            f"numpy.broadcast_to(numpy.asarray({first}, dtype=float), (6,)), or tune with "
            "--gains scalar") from None


def _undo_failed_start(out: Path, created: Sequence[str], made_dir: bool) -> None:
    """After a tune into ``out`` failed before recording a trial: remove the files of
    ``created`` (those this start wrote; none that was there before it) and ``out`` itself if
    this start made it and it is empty, so ``out`` is as this start found it."""
    for name in created:
        with contextlib.suppress(FileNotFoundError):
            (out / name).unlink()
    if made_dir:
        with contextlib.suppress(OSError):
            out.rmdir()  # only when empty


def _tune(entry: ControllerEntry, out: Path, settings: dict[str, Any], trials: int, seed: int,
          sspace: SearchSpace, train_set: list[dict[str, Any]], hw: str, limit: Any,
          constraints: Constraints, kind: str, popsize: int, round_size: int,
          duration_s: float, hold_s: float, backend: str, workers: int | None,
          progress: Callable[[int, int, float], None] | None,
          recorded: list[int] | None = None,
          starts: Sequence[Mapping[str, float]] = ()) -> TuneResult:
    """The body of :func:`tune`, under its folder lock (appends to ``recorded`` the index of
    each trial it records; ``starts``: the search values of :func:`start_points`)."""
    from pumactl.sweep import SweepTable

    # runs.csv held open for the whole tune and read once (each round's rows are those
    # run_sweep would read back, from memory: SweepTable), not read through twice a round
    with SweepTable(out / "runs.csv", backend=backend, workers=workers,
                    progress=False) as table:
        return _search(entry, out, settings, trials, seed, sspace, train_set, hw, limit,
                       constraints, kind, popsize, round_size, duration_s, hold_s, table,
                       progress, recorded, starts)


def _search(entry: ControllerEntry, out: Path, settings: dict[str, Any], trials: int,
            seed: int, sspace: SearchSpace, train_set: list[dict[str, Any]], hw: str,
            limit: Any, constraints: Constraints, kind: str, popsize: int, round_size: int,
            duration_s: float, hold_s: float, table: Any,
            progress: Callable[[int, int, float], None] | None,
            recorded: list[int] | None, starts: Sequence[Mapping[str, float]]) -> TuneResult:
    """:func:`_tune`'s search, its runs on ``table`` (a
    :class:`~pumactl.sweep.SweepTable` over ``DIR/runs.csv``)."""
    space = sspace.params
    distributions = _distributions(space)

    first = first_params(entry, sspace)
    study = _open_study(out, f"tune-{entry.name}")

    def evaluated(values: list[dict[str, float]]) -> list[dict[str, Any]]:
        return evaluate_points(entry, sspace, values, train_set=train_set, hardware=hw,
                               constraints=constraints, torque_limit_nm=limit, table=table,
                               duration_s=duration_s, hold_s=hold_s,
                               dt_s=settings.get("dt_s", DEFAULT_DT_S))

    import optuna

    def record_trials(todo: Sequence[tuple[int, dict[str, float], dict[str, Any]]],
                      extra: Mapping[int, dict[str, Any]] | None = None) -> None:
        for (index, params, attrs), ev in zip(todo, evaluated([p for _, p, _ in todo]),
                                              strict=True):
            study.add_trial(optuna.trial.create_trial(
                params=params, distributions=distributions, value=ev["objective"],
                system_attrs=attrs,
                user_attrs={"index": index, **(extra or {}).get(index, {}),
                            "eval": {k: ev.get(k) for k in _EVAL_KEYS}}))
            if recorded is not None:
                recorded.append(index)

    search = None
    if kind == "ipop":
        search = IpopSearch(to_unit(space, first), seed, popsize, trials)
        while True:
            record = _record(study)
            if 0 not in record:
                record_trials([(0, dict(first), {})], {0: {"restart": None}})
                continue
            def check(i: int, x: np.ndarray, record: dict[int, Any] = record) -> None:
                # a record made by another search (rule) must not be replayed into this one
                if record[i].params != from_unit(space, x):
                    raise ValueError(
                        f"{str(out)!r}: recorded trial {i} is not the point this search "
                        f"proposes there (the record was made under another IPOP rule, "
                        f"pumactl.ipop); choose another --out or remove this folder")

            pending = search.advance({i: t.value for i, t in record.items()}, check,
                                     {i: polish_measure(t.user_attrs.get("eval", {}),
                                                        constraints)
                                      for i, t in record.items()})
            if pending is None:
                break
            r, phase = len(search.restarts) - 1, search.phase
            todo = [(i, from_unit(space, x), {}) for i, x in pending if i not in record]
            record_trials(todo, {i: {"restart": r, "phase": phase} for i, _, _ in todo})
            if progress is not None:
                comp = list(_record(study).values())
                progress(len(comp), trials, min(t.value for t in comp))
        trials = search.trials
    while kind != "ipop":
        record = _record(study)  # index -> completed trial, first occurrence
        if len(record) >= trials and all(i in record for i in range(trials)):
            break
        # the next round is the first one with a trial missing: proposed again in full from
        # the completed rounds before it (same history, same seeds: the same parameters), so
        # a round cut short by a kill resumes to exactly what an uninterrupted tune records
        start, stop = _round(min(i for i in range(trials) if i not in record), trials, kind,
                             round_size)
        proposer = optuna.create_study(direction="minimize")
        proposer.add_trials([record[i] for i in range(start)])
        asked = []
        for index in range(start, stop):
            proposer.sampler = _sampler(kind, seed, index, popsize, first)
            if index == 0:
                proposer.enqueue_trial(first, skip_if_exists=False)
            trial = proposer.ask(distributions)
            attrs = proposer._storage.get_trial(trial._trial_id).system_attrs
            asked.append((index, dict(trial.params), dict(attrs)))
        record_trials([a for a in asked if a[0] not in record])
        if progress is not None:
            comp = list(_record(study).values())
            progress(min(len(comp), trials), trials, min(t.value for t in comp))

    # the start points: after the search, which they do not steer (no sampler attributes);
    # one already recorded with the same values is not run again
    done = _start_trials(study)
    todo_starts = [dict(v) for v in starts if not any(t.params == dict(v) for t in done)]
    if todo_starts:
        index = max([trials - 1, *(int(t.user_attrs["index"]) for t in done)]) + 1
        for k, (values, ev) in enumerate(zip(todo_starts, evaluated(todo_starts),
                                             strict=True)):
            study.add_trial(optuna.trial.create_trial(
                params=values, distributions=distributions, value=ev["objective"],
                user_attrs={"index": index + k, "start_point": True, "eval": {k_: ev.get(k_)
                            for k_ in _EVAL_KEYS}}))
    recorded_starts = _start_trials(study)
    chosen = [next(t for t in recorded_starts if t.params == dict(v)) for v in starts]
    return _finish(study, entry, out, settings, trials, first, train_set, sspace, chosen,
                   search)


def _unit(x: float, t: Any) -> float:
    """``x`` in the unit interval of tunable ``t``'s range (log space for a log scale)."""
    if t.log:
        return (math.log(x) - math.log(t.low)) / (math.log(t.high) - math.log(t.low))
    return (x - t.low) / (t.high - t.low)


def _from_unit(u: float, t: Any) -> float:
    """The value of tunable ``t`` at ``u`` ∈ [0, 1] of its range (the inverse of
    :func:`_unit`, kept inside the range against rounding)."""
    x = math.exp(math.log(t.low) + u * (math.log(t.high) - math.log(t.low))) if t.log else \
        t.low + u * (t.high - t.low)
    return min(max(x, t.low), t.high)


def range_excess(entry: ControllerEntry, params: Mapping[str, Any]) -> float:
    """How far the law's keywords lie outside the declared ranges of its tunables: the sum
    over tunables and joints of the distance beyond the bound (in log units, ln(x/bound), for a
    log-scale tunable; relative to the range otherwise); 0 when all lie inside."""
    total = 0.0
    for t in entry.tunable:
        x = np.asarray(params[t.name], dtype=np.float64)
        if t.log:
            lx = np.log(np.maximum(x, 1e-300))
            total += float(np.sum(np.maximum(math.log(t.low) - lx, 0.0)
                                  + np.maximum(lx - math.log(t.high), 0.0)))
        else:
            total += float(np.sum(np.maximum(t.low - x, 0.0) + np.maximum(x - t.high, 0.0))
                           / (t.high - t.low))
    return total


def _out_of_range(excess: float) -> dict[str, Any]:
    """The record of a trial whose natural coordinates map outside a declared range: not
    simulated, ranked like a trial the damping bound rules out (``RULED_OUT`` + excess)."""
    return {"per_scenario_rms_error_rad": [], "torque_chatter_nm": None, "chatter_share": None,
            "saturation_fraction": None, "speed_limit_fraction": None, "damping": None,
            "diverged": False, "violation": "range", "objective": penalty(excess, simulated=False),
            "feasible": False}


def polish_measure(ev: Mapping[str, Any], constraints: Constraints
                   ) -> tuple[float, tuple[float, ...]]:
    """What an IPOP restart's polish (:mod:`pumactl.ipop`) models of a recorded trial
    (its ``eval``, :data:`_EVAL_KEYS`): the mean training RMS error [rad] without any
    penalty, and the margins of the bounds the constraints set, ≥ 0 when met — the chatter
    share of each run and joint (``chatter_shares``; a record without them: the worst),
    chatter [N·m], saturation and speed-limit fractions ``1 − value/bound``, damping
    ``ζ/ζ_min − 1``; NaN where the trial could not measure it (not simulated, diverged)."""
    nan = math.nan
    rms = ev.get("per_scenario_rms_error_rad") or []
    simulated = bool(rms) and not ev.get("diverged") and all(
        isinstance(v, (int, float)) and math.isfinite(v) for v in rms)

    def rel(key: str, bound: float) -> float:
        v = ev.get(key)
        return 1.0 - float(v) / bound if simulated and v is not None else nan

    margins = []
    shares = ev.get("chatter_shares")
    if constraints.chatter_share is not None and simulated and shares:
        # each run's and joint's share, not their maximum (the bound): smooth functions of
        # the parameters where the maximum has a kink wherever the worst run or joint changes
        margins += [1.0 - float(v) / constraints.chatter_share for run in shares for v in run]
    elif constraints.chatter_share is not None:
        margins.append(rel("chatter_share", constraints.chatter_share))
    if constraints.chatter_nm is not None:
        margins.append(rel("torque_chatter_nm", constraints.chatter_nm))
    margins += [rel("saturation_fraction", constraints.saturation),
                rel("speed_limit_fraction", constraints.speed)]
    if constraints.damping_min:
        d = ev.get("damping")
        margins.append(nan if d is None else float(d) / constraints.damping_min - 1.0)
    return (float(np.mean(rms)) if simulated else nan), tuple(margins)


def _damping(controller: str, params: Mapping[str, Any]) -> float | None:
    d = loop_damping(controller, params)
    return None if d is None else d["zeta"]


def _damping_rules_out(damping: float | None, constraints: Constraints) -> bool:
    return constraints.damping_min is not None and damping is not None and \
        damping < constraints.damping_min


_EVAL_KEYS: tuple[str, ...] = ("feasible", "torque_chatter_nm", "chatter_share",
                               "saturation_fraction", "speed_limit_fraction", "damping",
                               "violation",
                               "per_scenario_rms_error_rad", "diverged", "chatter_shares")
"""What a recorded trial keeps of :func:`evaluate` (its ``eval`` user attribute)."""


def start_points(entry: ControllerEntry, start_from: Sequence[Mapping[str, Any]],
                 gains: str | SearchSpace) -> list[dict[str, float]]:
    """The search values of each of ``start_from`` (law keywords) under ``gains`` (a
    structure, raw coordinates, or a :class:`SearchSpace`; :meth:`SearchSpace.values`).

    Raises:
        ValueError: not a list of dicts, a tunable missing or not 1 or 6 finite numbers, or a
            value outside its declared range (names the point, the parameter and the range).
    """
    if isinstance(start_from, (str, bytes, Mapping)) or not isinstance(start_from, Sequence):
        raise ValueError(f"start_from must be a list of parameter dicts, got "
                         f"{type(start_from).__name__}")
    out = []
    sspace = gains if isinstance(gains, SearchSpace) else \
        SearchSpace(entry.name, "raw", tuple(entry.tunable), gains)
    raw = SearchSpace(entry.name, "raw", tuple(entry.tunable), sspace.gains)
    for i, p in enumerate(start_from):
        if not isinstance(p, Mapping):
            raise ValueError(f"start_from[{i}] must be a dict of {entry.name}'s parameters, "
                             f"got {type(p).__name__}")
        # the law's own keywords against their declared ranges first, then (natural
        # coordinates) the point in the search's box, e.g. a ζ below the damping bound
        for space in ((raw, sspace) if sspace.coords != "raw" else (raw,)):
            try:
                values = space.values(p)
            except ValueError as exc:
                raise ValueError(f"start_from[{i}] for {entry.name}: {exc}") from None
            ranges = {sp.name: sp.tunable for sp in space.params}
            for name, x in values.items():
                t = ranges[name]
                if not t.low <= x <= t.high:
                    raise ValueError(f"start_from[{i}] for {entry.name}: {name} = {x!r} lies "
                                     f"outside its {'declared ' if space is raw else ''}range "
                                     f"[{t.low:g}, {t.high:g}]")
        out.append(values)
    return out


def _start_trials(study: Any) -> list[Any]:
    """The completed start-point trials, in the order they were recorded."""
    import optuna

    return [t for t in study.get_trials(deepcopy=False,
                                        states=(optuna.trial.TrialState.COMPLETE,))
            if t.user_attrs.get("start_point")]


def _record(study: Any) -> dict[int, Any]:
    """The completed search trials by their index (the first one recorded for each index;
    start points are not search trials)."""
    import optuna

    out: dict[int, Any] = {}
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)):
        if not t.user_attrs.get("start_point"):
            out.setdefault(int(t.user_attrs.get("index", t.number)), t)
    return dict(sorted(out.items()))


def _complete(study: Any) -> list[Any]:
    return list(_record(study).values())


def _check_settings(out: Path, settings: dict[str, Any], trials: int, overwrite: bool) -> None:
    path = out / "tune_settings.json"
    if path.exists():
        try:
            # a regular file of bounded size; as json.dumps wrote it (NaN and all)
            old = json.loads(read_regular_text(path, "tune settings"))
        except ValueError:
            old = None
        if old != settings:
            if not overwrite:
                raise ValueError(
                    f"{out} holds a tune with other settings ({path.name} differs: "
                    f"{_diff(old, settings)}); rerun with the same settings to resume, choose "
                    "another --out, or pass --overwrite to start afresh")
            for name in ("study.log", "runs.csv", "tune_settings.json", "best_params.json",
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
        data = json.loads(read_regular_text(path, "best parameters"))
        old = data.get("trial_cap", data.get("trials"))
    except (ValueError, AttributeError):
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


def recompute_objective(controller: str, params: Mapping[str, Any],
                        scenarios: Sequence[str | Mapping[str, Any]], *, hardware: str,
                        duration_s: float, hold_s: float, dt_s: float = DEFAULT_DT_S
                        ) -> list[float]:
    """Each training scenario's overall RMS error [rad] from the serial engine: a named
    scenario through ``simulate()`` (what ``pumactl simulate --params`` runs), a drawn one
    through :func:`pumactl.sweep.run_one`."""
    from pumactl.sim.guards import SimulationDiverged
    from pumactl.sim.serial import simulate
    from pumactl.sweep import run_one, spec_hardware
    from pumactl.sweep.spec import spec_control_every

    out = []
    for s in scenarios:
        sc = {"name": s} if isinstance(s, str) else s
        spec = _spec(controller, sc, params, hardware=hardware, duration_s=duration_s,
                     hold_s=hold_s, dt_s=dt_s)
        if "noise_seed" in sc:
            out.append(float(run_one(spec)["rms_error_rad"]))
            continue
        try:
            r = simulate(controller, sc["name"], duration_s=duration_s, hold_s=hold_s,
                         dt_s=spec.dt_s, control_every=spec_control_every(spec),
                         hardware=spec_hardware(spec), gains=dict(params))
        except SimulationDiverged:
            out.append(math.nan)
            continue
        out.append(r.metrics()["overall"]["rms_error_rad"])
    return out


def _finish(study: Any, entry: ControllerEntry, out: Path, settings: dict[str, Any],
            trials: int, first: dict[str, float], train_set: list[dict[str, Any]],
            sspace: SearchSpace, starts: Sequence[Any] = (),
            search: IpopSearch | None = None) -> TuneResult:
    """Best trial (of the search's and the ``starts``' trials), ``best_params.json``,
    ``trials.csv`` and the convergence figure; the run's settings (hardware, scenarios,
    timing, bounds) are those of :func:`_settings`; ``search``: an IPOP search's state (its
    stopping rule decides ``converged``, its restarts are the evidence)."""
    hw, gains = settings["hardware"], settings["gains"]
    space = sspace.params
    duration_s, hold_s = settings["duration_s"], settings["hold_s"]
    search_trials = _complete(study)[:trials]
    comp = [*search_trials, *starts]
    table = []
    best = None
    for t in comp:
        ev = t.user_attrs.get("eval", {})
        row = {"trial": t.user_attrs.get("index", t.number), **dict(t.params),
               "objective": t.value, "feasible": bool(ev.get("feasible")),
               **{k: ev.get(k) for k in ("torque_chatter_nm", "chatter_share",
                                         "saturation_fraction", "speed_limit_fraction",
                                         "damping")},
               "violation": ev.get("violation") or "",
               "per_scenario_rms_error_rad": ev.get("per_scenario_rms_error_rad"),
               "start_point": bool(t.user_attrs.get("start_point")),
               "restart": t.user_attrs.get("restart"), "phase": t.user_attrs.get("phase"),
               "law_params": sspace.law(t.params)}
        table.append(row)
        if row["feasible"] and (best is None or t.value < best[1].value):
            best = (row, t)
    default_row = table[0]
    if best is None:  # nothing feasible: report the least-violating trial, flagged
        t = min(comp, key=lambda t: t.value)
        best = (table[comp.index(t)], t)
    best_row, best_trial = best
    ipop = search
    search = dict(best_trial.params)
    params = sspace.law(search)
    names = [s["name"] for s in train_set]

    def recomputed(law_params: Mapping[str, Any]) -> list[float]:
        return recompute_objective(entry.name, law_params, train_set, hardware=hw,
                                   duration_s=duration_s, hold_s=hold_s,
                                   dt_s=settings.get("dt_s", DEFAULT_DT_S))

    rms = recomputed(params)
    objective = float(np.mean(rms))
    # the defaults' objective on the engine the best's is recomputed on (the serial one, which
    # `simulate --params` reproduces): the trials' engine (the batch backend's lockstep loop)
    # rounds differently in the last bits, and a best that is trial 0 itself scored 1 ulp
    # above "its" defaults; an infeasible trial 0 keeps its penalty
    default_objective = default_row["objective"]
    if default_row["feasible"]:
        default_objective = objective if best_row is default_row else \
            float(np.mean(recomputed(sspace.law(comp[0].params))))
    damping = loop_damping(entry.name, params)
    summary = {
        "controller": entry.name, "params": params, "search_params": search,
        "natural_params": sspace.natural(params), "coords": sspace.coords,
        "objective": objective,
        "objective_unit": "rad (mean over the training scenarios of the overall RMS error)",
        "per_scenario_rms_error_rad": dict(zip(names, rms, strict=True)),
        "constraints": {**settings["constraints"], "feasible": best_row["feasible"],
                        "torque_chatter_nm": best_row["torque_chatter_nm"],
                        "chatter_share": best_row["chatter_share"],
                        "saturation_fraction": best_row["saturation_fraction"],
                        "speed_limit_fraction": best_row["speed_limit_fraction"],
                        "damping": None if damping is None else damping["zeta"],
                        "damping_per_joint": None if damping is None else
                        damping["zeta_per_joint"], "diverged": False},
        "gains": gains, "train": settings["train"], "sampler": settings["sampler"],
        "trials": len(search_trials), "best_trial": best_row["trial"],
        "seed": settings["seed"],
        "converged": ipop.summary()["converged"] if ipop is not None else
        converged([r["objective"] for r in table[:len(search_trials)]]),
        **({"trial_cap": ipop.cap, "search": ipop.summary()} if ipop is not None else {}),
        "start_points": [{"trial": r["trial"], "search_params": dict(t.params),
                          "objective": r["objective"], "feasible": r["feasible"]}
                         for r, t in zip(table[len(search_trials):], starts, strict=True)],
        "best_is_start_point": best_row["start_point"],
        "near_bound": near_bound(search, space),
        "hardware": hw, "scenarios": [s["name"] for s in train_set if "noise_seed" not in s],
        "training_scenarios": train_set, "duration_s": duration_s, "hold_s": hold_s,
        "default_params": first, "default_objective": default_objective,
        "default_feasible": default_row["feasible"], "tunable": settings["tunable"],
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
        title=f"pumactl tune {entry.name} ({gains} gains, {settings['sampler']}): best "
              f"feasible objective ({hw} hardware, {settings['train']} training)",
        overwrite=True)
    return TuneResult(controller=entry.name, params=params, objective=objective,
                      default_objective=default_objective,
                      feasible=best_row["feasible"], trials=table, files=files,
                      summary=summary)


def _trials_csv(table: list[dict[str, Any]], names: list[str]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    # an IPOP search's trials say their restart and phase (cma or polish; trial 0 and start
    # points: empty); other tunes' tables are as before
    restarts = any(r.get("restart") is not None for r in table)
    header = ["trial", *names, "objective_rad", "feasible", "torque_chatter_nm",
              "chatter_share", "saturation_fraction", "speed_limit_fraction", "damping",
              "violation", "per_scenario_rms_error_rad", "start_point",
              *(["restart", "phase"] if restarts else [])]
    w.writerow(header)
    for r in table:
        w.writerow([r["trial"], *[repr(float(r[n])) for n in names], repr(float(r["objective"])),
                    int(r["feasible"]), repr(r["torque_chatter_nm"]), repr(r["chatter_share"]),
                    repr(r["saturation_fraction"]), repr(r["speed_limit_fraction"]),
                    repr(r["damping"]), r["violation"],
                    json.dumps(r["per_scenario_rms_error_rad"]), int(r["start_point"]),
                    *([("" if r.get("restart") is None else r["restart"]),
                       r.get("phase") or ("" if r.get("restart") is None else "cma")]
                      if restarts else [])])
    return buf.getvalue()
