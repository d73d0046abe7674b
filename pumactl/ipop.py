"""IPOP-CMA-ES in the unit box with a stopping rule, replayed from its record to resume.

Restart ``r`` runs the ``cmaes`` package's :class:`cmaes.CMA` with population
``λ_r = λ_0·2^r`` (Auger & Hansen 2005, "A restart CMA evolution strategy with increasing
population size"), started at ``x0`` (trial 0, the defaults) with step ``sigma0``, seeded with
``(seed, r)``. A restart ends when its distribution has **concentrated**, by Hansen's
termination criteria ("The CMA Evolution Strategy: A Tutorial", arXiv:1604.00772, section
B.3) with tolerances relative to the objective's scale, which varies from law to law:

- **TolHistFun**: the range of the *generation bests* (each generation's best value, not
  the best so far) over the last ``10 + ⌈30·n/λ_r⌉`` generations is at most
  :data:`TOL_HIST_FUN` × |the restart's best|. While the distribution is wide its samples
  scatter, so the generation bests do too, however long the best so far has stood still;
- **TolX**: ``σ·max_i √C_ii`` (the largest standard deviation, in the unit box) is below
  :data:`TOL_X`;
- or ``CMA.should_stop()`` (the ``cmaes`` package's own tests: absolute 1e-12 tolerances,
  no-effect axis/coordinate, condition of C above 1e14, divergence).

An earlier rule ended a restart when its best so far had improved < 0.1 % over ~20 trials
per parameter ("stall"): one lucky early sample then ended a restart whose distribution was
still wide (pd ``groups``, seed 0: restart 0 after 19 generations).

When a restart's distribution has concentrated, a **polish** follows from the restart's best
point (:class:`_Polish`): SciPy's COBYQA (Ragonneau & Zhang, a derivative-free trust-region
method with quadratic models, bounds kept exactly and nonlinear constraints as functions), in
the same unit box, on the objective relative to the restart's best and the constraints'
margins of the same trials (``measures`` of :meth:`IpopSearch.advance`), for at most
:data:`POLISH_TRIALS_PER_PARAM` trials per search parameter, its first step
:data:`POLISH_RADIUS0` and its last :data:`POLISH_RADIUS_END`. CMA-ES ranks an infeasible
trial below every feasible one (a death penalty), so where the optimum is a corner of box
bounds and a constraint (pd ``groups``: both ζ on their lower edge and the chatter bound),
its samples creep along the corner and TolHistFun ends the restart while it creeps; the
polish models the constraint itself and walks along it. The restart's best is its best
after the polish; the polish's trials belong to the restart.

The search **converges** when a restart after the first ends having found the best of all
trials before it again (its own best within :data:`RESTART_GAIN`, relative, of that best)
and improved it by less than :data:`RESTART_GAIN`; a restart that ends far above the best
confirms nothing. It stops unconverged at the trial cap.

Optuna's own ``CmaEsSampler(restart_strategy="ipop")`` is not used: Optuna 4.4 made the
argument fall back to ``None`` (restarts moved to OptunaHub), and it restarted only on
``should_stop()``, whose tolerances (1e-12 on the objective's spread) a deterministic,
slowly improving objective seldom meets.

Nothing here is stored: :meth:`IpopSearch.advance` is given every objective known so far, by
trial index, and replays the restarts from them (``ask`` draws the same points from the same
seeds, ``tell`` gets the recorded values), so a search resumed from its record proposes
exactly the trials an uninterrupted one does.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["POLISH_RADIUS0", "POLISH_RADIUS_END", "POLISH_TRIALS_PER_PARAM", "RESTART_GAIN",
           "SIGMA0", "TOL_HIST_FUN", "TOL_X", "IpopSearch", "history_length", "polish"]

RESTART_GAIN: float = 0.005
"""Converged when the last restart came within this (0.5 %) of the best before it and
improved it by less than this."""
TOL_HIST_FUN: float = 1e-3
"""TolHistFun, relative: a restart ends when its generation bests of the last
:func:`history_length` generations lie within this (0.1 %, a fifth of :data:`RESTART_GAIN`)
of its best."""
TOL_X: float = 1e-4
"""TolX in the unit box: a restart ends when its largest standard deviation
``σ·max √diag C`` is below this."""
SIGMA0: float = 1.0 / 6.0
"""Initial step in the unit box (Optuna's CMA-ES default: a sixth of the range)."""
POLISH_TRIALS_PER_PARAM: int = 25
"""A restart's polish: at most this many trials per search parameter (pd ``groups``: 100)."""
POLISH_RADIUS0: float = 0.01
"""The polish's first trust-region radius in the unit box (COBYQA's ``initial_tr_radius``): a
hundredth of each range, ~50 × the spread σ·max √C_ii of a restart TolHistFun ends."""
POLISH_RADIUS_END: float = 1e-6
"""The polish's last trust-region radius (COBYQA's ``final_tr_radius``), in the unit box: with
:data:`TOL_X` (1e-4) restart 0 of the pd ``groups`` tune (seed 0) stopped at ζ_wrist 0.327,
0.4 % above where restart 1's polish went (docs/tuning.md)."""
UNKNOWN_MARGIN: float = -1.0
"""The polish's margin for a constraint a trial could not measure (not simulated, diverged):
as far on the wrong side as a bound at twice its value."""
UNKNOWN_OBJECTIVE: float = 2.0
"""The polish's relative objective of a trial without one (not simulated, diverged): twice the
polish's start."""


@dataclass
class _Restart:
    number: int
    popsize: int
    first_trial: int
    best_before: float
    cma: Any
    generation_bests: list[float] = field(default_factory=list)  # each generation's own best
    best: float = math.inf
    best_trial: int = -1
    best_x: np.ndarray | None = None
    last_trial: int = -1
    end: str = ""  # how its CMA-ES phase ended
    polish: _Polish | None = None

    def summary(self) -> dict[str, Any]:
        return {"restart": self.number, "popsize": self.popsize,
                "first_trial": self.first_trial, "last_trial": self.last_trial,
                "generations": len(self.generation_bests), "best": self.best,
                "best_trial": self.best_trial, "best_before": self.best_before,
                "end": self.end, **({"polish": self.polish.summary()} if self.polish else {})}


class _Pending(Exception):
    """Raised inside the polish's objective at a point whose trial is not known yet."""

    def __init__(self, x: np.ndarray) -> None:
        super().__init__("pending")
        self.x = x


class _Budget(Exception):
    """Raised inside the polish's objective when its trial budget is spent."""


@dataclass
class _Polish:
    """A restart's polish: COBYQA from ``x0`` (the restart's best, measured ``f0``, margins
    ``g0``), its trials ``first_trial, first_trial + 1, ...`` in the order COBYQA first asks
    for their points. Nothing is kept between calls: :meth:`step` runs COBYQA again from
    ``x0`` with the trials known so far and stops it at the first point without one
    (COBYQA is deterministic: the same values, the same points), so a resumed polish
    proposes what an uninterrupted one does. (Kept running in a thread that waits for each
    trial instead, an abandoned polish holds SciPy's COBYQA lock, ``_cobyqa_py.COBYQA_LOCK``,
    and every later COBYQA in the process waits for ever.)"""

    first_trial: int
    budget: int
    start_trial: int  # the restart's best trial, the polish's start
    x0: np.ndarray
    start_best: float  # the restart's best before the polish (its CMA-ES phase's)
    f0: float = math.nan  # set when the polish first steps (from the caller's measures)
    g0: tuple[float, ...] = ()
    points: list[np.ndarray] = field(default_factory=list)
    best: float = math.inf
    best_trial: int = -1
    end: str = ""  # "converged" (COBYQA's last radius), "budget", "cap", or COBYQA's message

    @property
    def last_trial(self) -> int:
        return self.first_trial + len(self.points) - 1

    def step(self, measured: Callable[[int, np.ndarray], tuple[float, tuple[float, ...]]],
             known: Callable[[int], bool], room: int) -> np.ndarray | None:
        """The next point without a known trial, or ``None`` when the polish has ended
        (:attr:`end`). ``measured(index, x)``: a known trial's relative objective and
        margins (the caller checks its record there); ``room``: trials the cap leaves."""
        from scipy.optimize import minimize  # COBYQA: scipy >= 1.14; only for tune

        if self.end:
            return None
        cache: dict[bytes, tuple[float, tuple[float, ...]]] = {self.x0.tobytes():
                                                                 (self.f0, self.g0)}
        points: list[np.ndarray] = []
        limit = min(self.budget, room)

        def measure(x: np.ndarray) -> tuple[float, tuple[float, ...]]:
            x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
            key = x.tobytes()
            if key not in cache:
                if len(points) >= limit:
                    raise _Budget
                index = self.first_trial + len(points)
                if not known(index):
                    raise _Pending(x)
                cache[key] = measured(index, x)
                points.append(x.copy())
            return cache[key]

        try:
            res = minimize(lambda x: measure(x)[0], self.x0.copy(), method="COBYQA",
                           bounds=[(0.0, 1.0)] * self.x0.size,
                           constraints=[{"type": "ineq",
                                         "fun": lambda x: np.asarray(measure(x)[1])}]
                           if self.g0 else (),
                           options={"initial_tr_radius": POLISH_RADIUS0,
                                    "final_tr_radius": POLISH_RADIUS_END,
                                    "maxfev": 100 * (self.budget + 1), "disp": False})
        except _Pending as p:
            self.points = points
            return p.x
        except _Budget:
            self.points = points
            self.end = "budget" if len(points) >= self.budget else "cap"
            return None
        self.points = points
        self.end = "converged" if res.status == 0 else str(res.message)
        return None

    def summary(self) -> dict[str, Any]:
        return {"method": "COBYQA", "first_trial": self.first_trial,
                "last_trial": self.last_trial, "trials": len(self.points),
                "budget": self.budget, "start_trial": self.start_trial,
                "best_before": self.start_best, "best": self.best,
                "best_trial": self.best_trial, "end": self.end}


class IpopSearch:
    """The search's state, advanced by :meth:`advance` from the objectives recorded so far.

    Args:
        x0: trial 0's point in the unit box ``[0, 1]^n`` (the restarts' mean).
        seed: the tune's seed.
        popsize: ``λ_0``, the first restart's population.
        cap: the most trials, trial 0 included.
        polish_trials: each restart's polish budget; ``None``: :data:`POLISH_TRIALS_PER_PARAM`
            per search parameter; 0: no polish.
    """

    def __init__(self, x0: np.ndarray, seed: int, popsize: int, cap: int,
                 polish_trials: int | None = None) -> None:
        self.x0 = np.clip(np.asarray(x0, dtype=np.float64), 0.0, 1.0)
        self.n = int(self.x0.size)
        self.seed, self.popsize0, self.cap = int(seed), int(popsize), int(cap)
        self.polish_trials = POLISH_TRIALS_PER_PARAM * self.n if polish_trials is None else \
            int(polish_trials)
        self.restarts: list[_Restart] = []
        self.next_index = 1
        self.pending: list[tuple[int, np.ndarray]] | None = None
        self.stopped = ""  # "converged" or "cap" once stopped
        self.best = math.inf
        self.best_trial = 0

    def _new_restart(self, best_before: float) -> None:
        from cmaes import CMA  # the cmaes package: with Optuna, only for tune

        r = len(self.restarts)
        lam = self.popsize0 * 2 ** r
        s = int(np.random.SeedSequence([self.seed, r]).generate_state(1)[0])
        cma = CMA(mean=self.x0.copy(), sigma=SIGMA0, bounds=np.array([[0.0, 1.0]] * self.n),
                  seed=s, population_size=lam)
        self.restarts.append(_Restart(r, lam, self.next_index, best_before, cma))

    def window(self, popsize: int) -> int:
        """TolHistFun's history in generations for population ``popsize``."""
        return history_length(self.n, popsize)

    def advance(self, values: Mapping[int, float],
                check: Callable[[int, np.ndarray], None] | None = None,
                measures: Mapping[int, tuple[float, Sequence[float]]] | None = None
                ) -> list[tuple[int, np.ndarray]] | None:
        """The next generation with a trial whose value is not in ``values`` (index →
        objective; trial 0's must be there), as ``(index, unit point)`` pairs (its trials
        already known included: the caller evaluates the missing ones); in a polish
        (:attr:`phase`) one trial at a time; ``None`` once the search has stopped
        (:attr:`stopped`). ``check(index, unit point)`` is called for every trial whose
        value is taken from ``values``, before it is told (the caller raises there if its
        record holds another point at that index). ``measures`` (index → (objective without
        penalty, constraint margins ≥ 0 when met; NaN where unknown), for every index in
        ``values``) is what the polish models; ``None``: the polish minimises ``values``
        unconstrained."""
        if 0 not in values:
            raise ValueError("trial 0's objective is needed before the search starts")
        if not self.restarts:
            self.best = float(values[0])
            self._new_restart(self.best)
        while not self.stopped:
            rs = self.restarts[-1]
            pol = rs.polish
            if pol is not None and not pol.end:
                x = self._polish_step(pol, values, check, measures)
                self.next_index = pol.first_trial + len(pol.points)
                if x is not None:
                    return [(self.next_index, x)]
                self._polished(rs, values)
                continue
            if self.pending is None:
                if self.next_index >= self.cap:  # a cap of 1: trial 0 is all there is
                    rs.end = self.stopped = "cap"
                    break
                size = min(rs.popsize, self.cap - self.next_index)
                self.pending = [(self.next_index + k, rs.cma.ask()) for k in range(size)]
            if check is not None:
                for i, x in self.pending:
                    if i in values:
                        check(i, x)
            if any(i not in values for i, _ in self.pending):
                return self.pending
            self._told([(i, x, float(values[i])) for i, x in self.pending])
            self.pending = None
        return None

    @property
    def phase(self) -> str:
        """``"polish"`` while the latest restart polishes, else ``"cma"``."""
        pol = self.restarts[-1].polish if self.restarts else None
        return "polish" if pol is not None and not pol.end else "cma"

    def _polish_step(self, pol: _Polish, values: Mapping[int, float],
                     check: Callable[[int, np.ndarray], None] | None,
                     measures: Mapping[int, tuple[float, Sequence[float]]] | None
                     ) -> np.ndarray | None:
        def raw(i: int) -> tuple[float, tuple[float, ...]]:
            if measures is None:
                return float(values[i]), ()
            f, g = measures[i]
            return float(f), tuple(float(m) for m in g)

        start = raw(pol.start_trial)
        pol.f0, pol.g0 = _relative(start, start)

        def measured(i: int, x: np.ndarray) -> tuple[float, tuple[float, ...]]:
            if check is not None:
                check(i, x)
            return _relative(raw(i), start)

        return pol.step(measured, lambda i: i in values, self.cap - pol.first_trial)

    def _polished(self, rs: _Restart, values: Mapping[int, float]) -> None:
        pol = rs.polish
        assert pol is not None
        for k in range(len(pol.points)):
            i = pol.first_trial + k
            v = float(values[i])
            if v < pol.best:
                pol.best, pol.best_trial = v, i
            if v < rs.best:
                rs.best, rs.best_trial, rs.best_x = v, i, pol.points[k].copy()
            if v < self.best:
                self.best, self.best_trial = v, i
        rs.last_trial = self.next_index - 1
        if pol.end == "cap" or self.next_index >= self.cap:
            self.stopped = "cap"
            return
        self._restart_ended(rs)

    def _told(self, gen: list[tuple[int, np.ndarray, float]]) -> None:
        rs = self.restarts[-1]
        self.next_index += len(gen)
        rs.last_trial = self.next_index - 1
        for i, x, v in gen:
            if v < rs.best:
                rs.best, rs.best_trial, rs.best_x = v, i, x.copy()
            if v < self.best:
                self.best, self.best_trial = v, i
        rs.generation_bests.append(min(v for _, _, v in gen))
        if len(gen) < rs.popsize:  # cut by the cap: not a generation CMA can be told
            rs.end = self.stopped = "cap"
            return
        rs.cma.tell([(x, v) for _, x, v in gen])
        end = _concentrated(rs, self.window(rs.popsize))
        if end:
            rs.end = end
            if self.polish_trials > 0 and rs.best_x is not None and self.next_index < self.cap:
                # the restart's best polished before the restart counts (see _Polish)
                rs.polish = _Polish(self.next_index, self.polish_trials, rs.best_trial,
                                    rs.best_x.copy(), rs.best)
                return
            self._restart_ended(rs)
            return
        if self.next_index >= self.cap:
            rs.end = rs.end or "cap"
            self.stopped = "cap"

    def _restart_ended(self, rs: _Restart) -> None:
        # converged: a restart after the first found the best again (its own best within
        # RESTART_GAIN of the best before it) without improving it by RESTART_GAIN; a restart
        # that ended far above the best confirms nothing
        if rs.number >= 1 and rs.best_before > 0 and \
                (rs.best_before - self.best) / rs.best_before < RESTART_GAIN and \
                rs.best <= rs.best_before * (1.0 + RESTART_GAIN):
            self.stopped = "converged"
            return
        if self.next_index < self.cap:
            self._new_restart(self.best)
            return
        self.stopped = "cap"

    @property
    def trials(self) -> int:
        """Trials the search has used so far (trial 0 included)."""
        return self.next_index

    def summary(self) -> dict[str, Any]:
        """``{"converged", "stop", "restarts": [per restart: popsize, trials, best,
        best_before, end]}`` (the evidence of the stopping rule)."""
        return {"converged": self.stopped == "converged", "stop": self.stopped or "running",
                "restarts": [r.summary() for r in self.restarts],
                "rule": {"restart_gain": RESTART_GAIN, "tol_hist_fun": TOL_HIST_FUN,
                         "tol_x": TOL_X, "history": "10 + ceil(30 n / popsize) generations",
                         "sigma0": SIGMA0, "popsize0": self.popsize0, "cap": self.cap,
                         "polish": {"method": "COBYQA (scipy.optimize.minimize)",
                                    "trials": self.polish_trials,
                                    "initial_tr_radius": POLISH_RADIUS0,
                                    "final_tr_radius": POLISH_RADIUS_END,
                                    "objective": "relative to the restart's best",
                                    "constraints": "margins of the tune's bounds"}}}


def _relative(fg: tuple[float, tuple[float, ...]], start: tuple[float, tuple[float, ...]]
              ) -> tuple[float, tuple[float, ...]]:
    """What the polish sees of a trial's ``(objective, margins)``: the objective relative to
    its start's (:data:`UNKNOWN_OBJECTIVE` where unknown), the margins as they are
    (:data:`UNKNOWN_MARGIN` where unknown; all of them where it measured fewer than the
    start, as a trial with a diverged run does)."""
    f, g = fg
    f0, g0 = start
    scale = abs(f0) if math.isfinite(f0) and f0 != 0 else 1.0
    if len(g) != len(g0):
        g = (math.nan,) * len(g0)
    return (f / scale if math.isfinite(f) else UNKNOWN_OBJECTIVE,
            tuple(m if math.isfinite(m) else UNKNOWN_MARGIN for m in g))


def polish(x0: np.ndarray, start: tuple[float, Sequence[float]],
           measure: Callable[[np.ndarray], tuple[float, Sequence[float]]],
           budget: int | None = None) -> tuple[list[np.ndarray], str]:
    """A restart's polish run on its own (``scripts/polish_check.py``): COBYQA from unit point
    ``x0``, whose ``(objective, margins)`` are ``start``, calling ``measure(x)`` for each
    new point; at most ``budget`` points (``None``: :data:`POLISH_TRIALS_PER_PARAM` per
    coordinate). Returns the points in the order asked and how it ended."""
    x0 = np.clip(np.asarray(x0, dtype=np.float64), 0.0, 1.0)
    budget = POLISH_TRIALS_PER_PARAM * x0.size if budget is None else int(budget)
    first = (float(start[0]), tuple(float(m) for m in start[1]))
    pol = _Polish(1, budget, 0, x0, first[0])
    pol.f0, pol.g0 = _relative(first, first)
    known: dict[int, tuple[float, tuple[float, ...]]] = {}
    while (x := pol.step(lambda i, _x: known[i], known.__contains__, budget)) is not None:
        f, g = measure(x)
        known[pol.first_trial + len(pol.points)] = _relative(
            (float(f), tuple(float(m) for m in g)), first)
    return pol.points, pol.end


def history_length(n: int, popsize: int) -> int:
    """TolHistFun's history, ``10 + ⌈30·n/λ⌉`` generations (Hansen's tutorial, B.3)."""
    return 10 + math.ceil(30 * int(n) / int(popsize))


def _spread(cma: Any) -> float:
    """``σ·max_i √C_ii``, the distribution's largest standard deviation (unit box). The
    ``cmaes`` package keeps σ and C private (``_sigma``, ``_C``: cmaes 0.10–0.13)."""
    return float(cma._sigma * math.sqrt(float(np.max(np.diag(cma._C)))))


def _concentrated(rs: _Restart, history: int) -> str:
    """How restart ``rs`` ends after its latest generation (already told): ``"tolhistfun"``,
    ``"tolx"``, ``"should_stop"``, or ``""`` while its distribution has not concentrated."""
    g = rs.generation_bests[-history:]
    if len(rs.generation_bests) >= history and math.isfinite(rs.best) and \
            max(g) - min(g) <= TOL_HIST_FUN * abs(rs.best):
        return "tolhistfun"
    if _spread(rs.cma) < TOL_X:
        return "tolx"
    return "should_stop" if rs.cma.should_stop() else ""
