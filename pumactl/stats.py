"""Statistics of a held-out comparison: quantiles, paired win rates, intervals, effect sizes.

A *win* of controller A over B on a test scenario is ``rms_A`` smaller than ``rms_B`` by
more than the **tie margin** ``m`` (:data:`TIE_MARGIN`, default 1 %): a paired comparison
with ``|ln(rms_A/rms_B)| ≤ ln(1 + m)`` is a **tie** and counts one half (``m = 0``: a tie only
at equality). With ``broken`` given (:func:`pairwise`), a run that breaks a training
constraint **loses** to one that does not, whatever its error (both broken, or neither: by
error). For every pair of controllers of a family (:func:`pairwise`):

* **win rate** (the mean of the scores) with its **Wilson score interval**
  (:func:`wilson_interval`; ties count one half of a success). Unlike a percentile bootstrap
  it does not collapse to a point at 0 % or 100 %: 60 wins of 60 give [94, 100] %, not
  [100, 100]. For whole counts it is exactly ``scipy.stats.binomtest(k, n)
  .proportion_ci(method="wilson")``; scipy only takes whole counts, hence the formula here.
* **p-value**: the two-sided sign test of wins against losses, ties dropped
  (``scipy.stats.binomtest``).
* **Holm–Bonferroni** over the family (:func:`holm`; scipy has no Holm): the adjusted
  p-values, and each pair's interval at the level of its Holm step, ``1 − α/(m − r)`` for the
  pair of rank ``r`` (0-based, ascending p) among ``m``. A pair is decided (A or B better
  more often than not) only where its Holm-adjusted p is below α.
* **equivalence** (:func:`equivalence_p`): two one-sided sign tests (TOST) on the paired log
  ratio ``r = ln(rms_A/rms_B)`` against the margin ``±ln(1 + m)``: ``H₀⁻: median(r) ≤ −δ``
  and ``H₀⁺: median(r) ≥ δ``; ``p = max(p⁻, p⁺)``; Holm over the family as for the
  difference. A pair is ``"equivalent"`` where the Holm-adjusted equivalence p is below α —
  a positive finding, said apart from ``"no significant difference"`` (which only says the
  data did not decide).
* **effect size**: the paired median ratio ``median(rms_A / rms_B)`` (< 1: A's errors are
  smaller) with its BCa bootstrap interval (``scipy.stats.bootstrap``, ``method="BCa"``,
  fixed seed) — how much better, not only how often.

A diverged run (NaN) counts as the worst possible result: it loses to any finished run, ties
another diverged one, and its ratio is taken at :data:`DIVERGED_RAD`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["BOOTSTRAP_RESAMPLES", "DIVERGED_RAD", "EQUIVALENT", "NO_DIFFERENCE", "TIE_MARGIN",
           "bootstrap_ci", "equivalence_p", "holm", "holm_levels", "median_ratio", "pairwise",
           "ranked", "summary", "tie_log_margin", "wilson_interval", "win_rate",
           "win_scores"]

BOOTSTRAP_RESAMPLES = 9999
"""Bootstrap resamples of every interval."""
DIVERGED_RAD = 1e3
"""RMS error [rad] a diverged run counts as in ratios and rankings (worse than any run)."""
TIE_MARGIN = 0.01
"""Default practical margin: two RMS errors within 1 % of each other (``|ln(a/b)| ≤
ln 1.01``) are a tie, and the equivalence test's margin."""
EQUIVALENT = "equivalent"
"""A pair's decision when the equivalence test (TOST, Holm) holds."""
NO_DIFFERENCE = "no significant difference"
"""A pair's decision when neither a difference nor equivalence is significant."""


def tie_log_margin(margin: float) -> float:
    """``ln(1 + margin)``, the tie margin on the log ratio.

    Raises:
        ValueError: ``margin`` not a finite number in [0, 1).
    """
    if isinstance(margin, bool) or not isinstance(margin, (int, float, np.floating)) or \
            not (math.isfinite(margin) and 0.0 <= margin < 1.0):
        raise ValueError(f"tie margin must be a number in [0, 1) (a fraction: 0.01 is 1 %), "
                         f"got {margin!r}")
    return math.log1p(float(margin))


def _log_ratio(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.log(np.maximum(x, 1e-300)) - np.log(np.maximum(y, 1e-300))


def ranked(a: ArrayLike) -> NDArray[np.float64]:
    """RMS errors with a diverged run (NaN or inf) at :data:`DIVERGED_RAD`."""
    x = np.asarray(a, dtype=np.float64)
    return np.where(np.isfinite(x), x, DIVERGED_RAD)


def win_scores(a: ArrayLike, b: ArrayLike, margin: float = 0.0,
               broken_a: ArrayLike | None = None, broken_b: ArrayLike | None = None
               ) -> NDArray[np.float64]:
    """Per scenario: 1 where A wins, 0.5 for a tie, 0 where A loses. By error: A wins where
    ``a < b`` and ``|ln(a/b)| > ln(1 + margin)`` (``margin = 0``: ``a < b``), a tie where the
    two are within the margin. With ``broken_a``/``broken_b`` (booleans per scenario: the run
    breaks a training constraint), a broken run loses to an unbroken one whatever the
    errors; two broken runs are compared by error.

    Raises:
        ValueError: different lengths, empty, non-finite values or a bad margin.
    """
    x = np.asarray(a, dtype=np.float64)
    y = np.asarray(b, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1 or x.size == 0:
        raise ValueError(f"a and b must be 1-D of one non-zero length, got {x.shape} and "
                         f"{y.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("a and b must be finite (drop failed runs first)")
    delta = tie_log_margin(margin)
    if delta == 0.0:
        scores = np.where(x < y, 1.0, np.where(x == y, 0.5, 0.0))
    else:
        r = _log_ratio(x, y)
        scores = np.where(np.abs(r) <= delta, 0.5, np.where(r < 0, 1.0, 0.0))
    if broken_a is not None or broken_b is not None:
        ba = np.zeros(x.shape, bool) if broken_a is None else np.asarray(broken_a, bool)
        bb = np.zeros(x.shape, bool) if broken_b is None else np.asarray(broken_b, bool)
        if ba.shape != x.shape or bb.shape != x.shape:
            raise ValueError(f"broken flags must have the shape {x.shape} of the errors")
        scores = np.where(ba & ~bb, 0.0, np.where(bb & ~ba, 1.0, scores))
    return scores


def equivalence_p(a: ArrayLike, b: ArrayLike, margin: float = TIE_MARGIN) -> float:
    """One-sided-test p of equivalence (TOST) of A and B: sign tests on ``r = ln(a/b)``
    (diverged runs at :data:`DIVERGED_RAD`) of ``H₀⁻: median(r) ≤ −δ`` (counting ``r > −δ``
    against ``r < −δ``) and ``H₀⁺: median(r) ≥ δ`` (``r < δ`` against ``r > δ``), ``δ =
    ln(1 + margin)``, values on a bound dropped; ``max(p⁻, p⁺)``. 1 for ``margin = 0``
    (nothing is equivalent within no margin)."""
    from scipy import stats

    delta = tie_log_margin(margin)
    x, y = ranked(a), ranked(b)
    if x.shape != y.shape or x.ndim != 1 or x.size == 0:
        raise ValueError(f"a and b must be 1-D of one non-zero length, got {x.shape} and "
                         f"{y.shape}")
    if delta == 0.0:
        return 1.0
    r = _log_ratio(x, y)
    ps = []
    for above, below in ((np.sum(r > -delta), np.sum(r < -delta)),
                         (np.sum(r < delta), np.sum(r > delta))):
        n = int(above + below)
        ps.append(1.0 if n == 0 else
                  float(stats.binomtest(int(above), n, 0.5, alternative="greater").pvalue))
    return max(ps)


def wilson_interval(successes: float, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a proportion ``successes / n`` (``successes`` may be a
    half-integer: ties count one half).

    ``(p̂ + z²/2n ± z·√(p̂(1−p̂)/n + z²/4n²)) / (1 + z²/n)``, ``z`` the two-sided normal
    quantile of ``confidence``.

    Raises:
        ValueError: ``n < 1``, ``successes`` outside ``[0, n]`` or ``confidence`` outside
            (0, 1).
    """
    from scipy import stats  # SciPy is a slow import: only when statistics are computed

    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    if not 0.0 <= successes <= n:
        raise ValueError(f"successes must be in [0, n], got {successes!r} of {n}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    z = float(stats.norm.ppf(0.5 + confidence / 2.0))
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n)) / denom
    # exactly 0 (n) successes: the bound is exactly 0 (1), not its round-off
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def sign_test_p(scores: ArrayLike) -> float:
    """Two-sided sign-test p-value of wins (score 1) against losses (0), ties dropped."""
    from scipy import stats

    s = np.asarray(scores, dtype=np.float64)
    wins, losses = int(np.sum(s == 1.0)), int(np.sum(s == 0.0))
    if wins + losses == 0:
        return 1.0
    return float(stats.binomtest(wins, wins + losses, 0.5).pvalue)


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm–Bonferroni adjusted p-values: sorted ascending, ``p̃_(r) = max_{i ≤ r}
    min(1, (m − i)·p_(i))`` (0-based ranks), returned in the input order."""
    p = np.asarray(pvalues, dtype=np.float64)
    m = p.size
    order = np.argsort(p, kind="stable")
    adjusted = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adjusted[i] = running
    return adjusted.tolist()


def holm_levels(pvalues: Sequence[float], alpha: float = 0.05) -> list[float]:
    """Each hypothesis's confidence level at its Holm step: ``1 − α/(m − r)`` for rank ``r``
    (0-based, ascending p), in the input order."""
    p = np.asarray(pvalues, dtype=np.float64)
    m = p.size
    levels = np.empty(m)
    for rank, i in enumerate(np.argsort(p, kind="stable")):
        levels[i] = 1.0 - alpha / (m - rank)
    return levels.tolist()


def bootstrap_ci(values: ArrayLike, statistic: Any = np.mean, *, confidence: float = 0.95,
                 seed: int = 0, method: str = "BCa",
                 n_resamples: int = BOOTSTRAP_RESAMPLES) -> tuple[float, float]:
    """Bootstrap interval of ``statistic`` of ``values`` (``scipy.stats.bootstrap``, fixed
    seed). A sample with no spread has the point interval ``(s, s)``; a BCa interval scipy
    cannot form (NaN) falls back to the percentile interval."""
    from scipy import stats

    s = np.asarray(values, dtype=np.float64)
    if s.ndim != 1 or s.size == 0:
        raise ValueError("values must be a non-empty 1-D array")
    if np.all(s == s[0]):
        v = float(statistic(s))
        return v, v
    for m in (method, "percentile"):
        with warnings.catch_warnings():  # a degenerate BCa is NaN: then the percentile one
            warnings.simplefilter("ignore")
            res = stats.bootstrap((s,), statistic, confidence_level=confidence,
                                  n_resamples=n_resamples, method=m, vectorized=True,
                                  rng=np.random.default_rng(seed))
        lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if math.isfinite(lo) and math.isfinite(hi):
            return lo, hi
    return lo, hi


def _median(x: NDArray[np.float64], axis: int = -1) -> NDArray[np.float64]:
    return np.median(x, axis=axis)


def median_ratio(a: ArrayLike, b: ArrayLike, *, confidence: float = 0.95,
                 seed: int = 0) -> dict[str, Any]:
    """The paired median of ``a/b`` (diverged runs at :data:`DIVERGED_RAD`) with its BCa
    interval: ``{"median_ratio", "ci": [lo, hi], "confidence"}``. Computed on ``log(a/b)``
    and mapped back (the median commutes with the log)."""
    x, y = ranked(a), ranked(b)
    if x.shape != y.shape or x.ndim != 1 or x.size == 0:
        raise ValueError(f"a and b must be 1-D of one non-zero length, got {x.shape} and "
                         f"{y.shape}")
    r = _log_ratio(x, y)
    lo, hi = bootstrap_ci(r, _median, confidence=confidence, seed=seed)
    return {"median_ratio": float(np.exp(np.median(r))), "ci": [math.exp(lo), math.exp(hi)],
            "confidence": confidence}


def win_rate(a: ArrayLike, b: ArrayLike, *, confidence: float = 0.95, margin: float = 0.0,
             broken_a: ArrayLike | None = None, broken_b: ArrayLike | None = None
             ) -> dict[str, Any]:
    """``{"win_rate", "ci": [lo, hi] (Wilson), "wins", "ties", "losses", "n", "p"}`` of A
    over B (diverged runs ranked last, ties within ``margin``, broken runs losing: see
    :func:`win_scores`)."""
    scores = win_scores(ranked(a), ranked(b), margin, broken_a, broken_b)
    n = int(scores.size)
    lo, hi = wilson_interval(float(scores.sum()), n, confidence)
    return {"win_rate": float(np.mean(scores)), "ci": [lo, hi], "confidence": confidence,
            "wins": int(np.sum(scores == 1.0)), "ties": int(np.sum(scores == 0.5)),
            "losses": int(np.sum(scores == 0.0)), "n": n, "p": sign_test_p(scores)}


def pairwise(results: Mapping[str, ArrayLike], *, alpha: float = 0.05, seed: int = 0,
             margin: float = TIE_MARGIN, broken: Mapping[str, ArrayLike] | None = None
             ) -> dict[str, dict[str, Any]]:
    """Every pair ``A_vs_B`` (A before B in ``results``' order) of one family: the win rate of
    A over B (ties within ``margin``; with ``broken``, a law's per-scenario flags of runs
    that break a training constraint, such a run loses: :func:`win_scores`) with its Wilson
    interval, sign-test p, Holm-adjusted p and the interval at the pair's Holm level
    (``ci_holm``, ``holm_level``), the equivalence test's p (:func:`equivalence_p`) and its
    Holm-adjusted ``p_equivalence_holm``, the paired median ratio A/B with its BCa interval,
    and ``decision``: ``"A"``/``"B"`` where the Holm-adjusted p is below ``alpha`` and A
    wins more/less than half (and the pair is not equivalent), :data:`EQUIVALENT` where the
    Holm-adjusted equivalence p is below ``alpha``, else :data:`NO_DIFFERENCE`.

    Raises:
        ValueError: a bad margin, or ``broken`` missing a law of ``results``.
    """
    tie_log_margin(margin)
    if broken is not None and set(broken) != set(results):
        raise ValueError(f"broken must flag the runs of every law: {sorted(results)}, got "
                         f"{sorted(broken)}")
    names = list(results)
    out: dict[str, dict[str, Any]] = {}
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            w = win_rate(results[a], results[b], confidence=1.0 - alpha, margin=margin,
                         broken_a=None if broken is None else broken[a],
                         broken_b=None if broken is None else broken[b])
            w["p_equivalence"] = equivalence_p(results[a], results[b], margin)
            w["median_ratio"] = median_ratio(results[a], results[b], seed=seed)
            out[f"{a}_vs_{b}"] = w
    if not out:
        return out
    keys = list(out)
    ps = [out[k]["p"] for k in keys]
    eq = holm([out[k]["p_equivalence"] for k in keys])
    for k, p_adj, level, p_eq in zip(keys, holm(ps), holm_levels(ps, alpha), eq,
                                     strict=True):
        w = out[k]
        w["p_holm"] = p_adj
        w["p_equivalence_holm"] = p_eq
        w["holm_level"] = level
        w["ci_holm"] = list(wilson_interval(w["win_rate"] * w["n"], w["n"], level))
        w["tie_margin"] = margin
        a, b = k.split("_vs_", 1)
        decided = p_adj < alpha and w["win_rate"] != 0.5
        w["decision"] = (EQUIVALENT if p_eq < alpha else
                         (a if w["win_rate"] > 0.5 else b) if decided else NO_DIFFERENCE)
    return out


def summary(values: Sequence[float], *, gross_above: float = math.inf) -> dict[str, Any]:
    """Median, 90th percentile and mean of per-scenario RMS errors [rad] (keys end in
    ``_rms_error_rad``), with ``n``, ``diverged`` (the NaN values, counted as infinitely bad:
    a median or percentile that reaches them is ``inf``) and ``gross_failures`` (values above
    ``gross_above``, diverged runs included)."""
    raw = np.asarray(values, dtype=np.float64)
    v = np.where(np.isfinite(raw), raw, np.inf)
    p90 = float(np.percentile(v, 90)) if np.all(np.isfinite(v)) else \
        float(np.sort(v)[int(math.ceil(0.9 * (v.size - 1)))])
    return {"median_rms_error_rad": float(np.median(v)), "p90_rms_error_rad": p90,
            "mean_rms_error_rad": float(np.mean(v)), "n": int(v.size),
            "diverged": int(np.sum(~np.isfinite(raw))),
            "gross_failures": int(np.sum(v > gross_above))}
