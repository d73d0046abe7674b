"""IPOP-CMA-ES in the unit box with a stopping rule, replayed from its record to resume.

Restart ``r`` runs the ``cmaes`` package's :class:`cmaes.CMA` with population
``λ_r = λ_0·2^r`` (Auger & Hansen 2005, "A restart CMA evolution strategy with increasing
population size"), started at ``x0`` (trial 0, the defaults) with step ``sigma0``, seeded with
``(seed, r)``. A restart ends when ``CMA.should_stop()`` holds or it **stalls**: its best
improved by less than :data:`STALL_GAIN` (relative) over its last ``W`` generations,
``W = max(STALL_MIN_GENERATIONS, ⌈STALL_TRIALS_PER_PARAM·n/λ_r⌉)`` (about
``STALL_TRIALS_PER_PARAM·n`` trials). The search **converges** when a restart after the
first ends having found the best of all trials before it again (its own best within
:data:`RESTART_GAIN`, relative, of that best) and improved it by less than
:data:`RESTART_GAIN`; a restart that stalls far above the best confirms nothing. It stops
unconverged at the trial cap.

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
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["RESTART_GAIN", "SIGMA0", "STALL_GAIN", "STALL_MIN_GENERATIONS",
           "STALL_TRIALS_PER_PARAM", "IpopSearch"]

RESTART_GAIN: float = 0.005
"""Converged when the last restart came within this (0.5 %) of the best before it and
improved it by less than this."""
STALL_GAIN: float = 0.001
"""A restart stalls when its best improved by less than this (0.1 %) over its window."""
STALL_TRIALS_PER_PARAM: int = 20
"""A restart's stall window, in trials per search parameter (rounded up to generations)."""
STALL_MIN_GENERATIONS: int = 3
"""The stall window's least number of generations."""
SIGMA0: float = 1.0 / 6.0
"""Initial step in the unit box (Optuna's CMA-ES default: a sixth of the range)."""


@dataclass
class _Restart:
    number: int
    popsize: int
    first_trial: int
    best_before: float
    cma: Any
    generation_bests: list[float] = field(default_factory=list)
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
        """A restart's stall window in generations for population ``popsize``."""
        return max(STALL_MIN_GENERATIONS,
                   math.ceil(STALL_TRIALS_PER_PARAM * self.n / popsize))

    def advance(self, values: Mapping[int, float]) -> list[tuple[int, np.ndarray]] | None:
        """The next generation with a trial whose value is not in ``values`` (index →
        objective; trial 0's must be there), as ``(index, unit point)`` pairs (its trials
        already known included: the caller evaluates the missing ones); ``None`` once the
        search has stopped (:attr:`stopped`)."""
        if 0 not in values:
            raise ValueError("trial 0's objective is needed before the search starts")
        if not self.restarts:
            self.best = float(values[0])
            self._new_restart(self.best)
        while not self.stopped:
            if self.pending is None:
                rs = self.restarts[-1]
                size = min(rs.popsize, self.cap - self.next_index)
                self.pending = [(self.next_index + k, rs.cma.ask()) for k in range(size)]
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
        rs.generation_bests.append(rs.best)
        if len(gen) < rs.popsize:  # cut by the cap: not a generation CMA can be told
            rs.end = self.stopped = "cap"
            return
        rs.cma.tell([(x, v) for _, x, v in gen])
        w = self.window(rs.popsize)
        g = rs.generation_bests
        stalled = len(g) > w and g[-1 - w] > 0 and (g[-1 - w] - g[-1]) / g[-1 - w] < STALL_GAIN
        if stalled or rs.cma.should_stop():
            rs.end = "stall" if stalled else "should_stop"
            # converged: a restart after the first found the best again (its own best within
            # RESTART_GAIN of the best before it) without improving it by RESTART_GAIN; a
            # restart that stalled far above the best confirms nothing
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
                "rule": {"restart_gain": RESTART_GAIN, "stall_gain": STALL_GAIN,
                         "stall_trials_per_param": STALL_TRIALS_PER_PARAM,
                         "stall_min_generations": STALL_MIN_GENERATIONS, "sigma0": SIGMA0,
                         "popsize0": self.popsize0, "cap": self.cap}}
