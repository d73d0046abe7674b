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
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["RESTART_GAIN", "SIGMA0", "TOL_HIST_FUN", "TOL_X", "IpopSearch", "history_length"]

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
    last_trial: int = -1
    end: str = ""

    def summary(self) -> dict[str, Any]:
        return {"restart": self.number, "popsize": self.popsize,
                "first_trial": self.first_trial, "last_trial": self.last_trial,
                "generations": len(self.generation_bests), "best": self.best,
                "best_trial": self.best_trial, "best_before": self.best_before,
                "end": self.end}


class IpopSearch:
    """The search's state, advanced by :meth:`advance` from the objectives recorded so far.

    Args:
        x0: trial 0's point in the unit box ``[0, 1]^n`` (the restarts' mean).
        seed: the tune's seed.
        popsize: ``λ_0``, the first restart's population.
        cap: the most trials, trial 0 included.
    """

    def __init__(self, x0: np.ndarray, seed: int, popsize: int, cap: int) -> None:
        self.x0 = np.clip(np.asarray(x0, dtype=np.float64), 0.0, 1.0)
        self.n = int(self.x0.size)
        self.seed, self.popsize0, self.cap = int(seed), int(popsize), int(cap)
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
                check: Callable[[int, np.ndarray], None] | None = None
                ) -> list[tuple[int, np.ndarray]] | None:
        """The next generation with a trial whose value is not in ``values`` (index →
        objective; trial 0's must be there), as ``(index, unit point)`` pairs (its trials
        already known included: the caller evaluates the missing ones); ``None`` once the
        search has stopped (:attr:`stopped`). ``check(index, unit point)`` is called for
        every trial whose value is taken from ``values``, before it is told (the caller
        raises there if its record holds another point at that index)."""
        if 0 not in values:
            raise ValueError("trial 0's objective is needed before the search starts")
        if not self.restarts:
            self.best = float(values[0])
            self._new_restart(self.best)
        while not self.stopped:
            if self.pending is None:
                rs = self.restarts[-1]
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

    def _told(self, gen: list[tuple[int, np.ndarray, float]]) -> None:
        rs = self.restarts[-1]
        self.next_index += len(gen)
        rs.last_trial = self.next_index - 1
        for i, _, v in gen:
            if v < rs.best:
                rs.best, rs.best_trial = v, i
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
            # converged: a restart after the first found the best again (its own best within
            # RESTART_GAIN of the best before it) without improving it by RESTART_GAIN; a
            # restart that ended far above the best confirms nothing
            if rs.number >= 1 and rs.best_before > 0 and \
                    (rs.best_before - self.best) / rs.best_before < RESTART_GAIN and \
                    rs.best <= rs.best_before * (1.0 + RESTART_GAIN):
                self.stopped = "converged"
                return
            if self.next_index < self.cap:
                self._new_restart(self.best)
                return
        if self.next_index >= self.cap:
            rs.end = rs.end or "cap"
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
                         "sigma0": SIGMA0, "popsize0": self.popsize0, "cap": self.cap}}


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
