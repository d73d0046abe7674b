"""Statistics of a held-out comparison: quantiles, paired win rates, bootstrap intervals.

A *win* of controller A over B on a test scenario is ``rms_A < rms_B`` (a tie counts one
half). The win rate is the mean of those scores over the scenarios; its 95 % confidence
interval is the percentile bootstrap over scenarios (paired: each resample draws whole
scenarios, both controllers' results together), computed by ``scipy.stats.bootstrap`` with a
fixed seed so that the numbers are reproducible.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["BOOTSTRAP_RESAMPLES", "bootstrap_ci", "summary", "win_scores", "win_rate"]

BOOTSTRAP_RESAMPLES = 9999
"""Bootstrap resamples of every interval."""


def win_scores(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Per scenario: 1 where ``a < b``, 0.5 where equal, 0 where ``a > b``.

    Raises:
        ValueError: different lengths, empty, or non-finite values.
    """
    x = np.asarray(a, dtype=np.float64)
    y = np.asarray(b, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1 or x.size == 0:
        raise ValueError(f"a and b must be 1-D of one non-zero length, got {x.shape} and "
                         f"{y.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("a and b must be finite (drop failed runs first)")
    return np.where(x < y, 1.0, np.where(x == y, 0.5, 0.0))


def bootstrap_ci(scores: ArrayLike, *, confidence: float = 0.95, seed: int = 0,
                 n_resamples: int = BOOTSTRAP_RESAMPLES) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``scores``.

    A sample with no spread (every score equal) has the degenerate interval ``(m, m)``.
    """
    from scipy import stats  # SciPy is a slow import: only when statistics are computed

    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 1 or s.size == 0:
        raise ValueError("scores must be a non-empty 1-D array")
    if np.all(s == s[0]):
        return float(s[0]), float(s[0])
    res = stats.bootstrap((s,), np.mean, confidence_level=confidence, n_resamples=n_resamples,
                          method="percentile", vectorized=True,
                          rng=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def win_rate(a: ArrayLike, b: ArrayLike, *, seed: int = 0) -> dict[str, Any]:
    """``{"win_rate", "ci95": [lo, hi], "n"}`` of A over B (see the module docstring)."""
    scores = win_scores(a, b)
    lo, hi = bootstrap_ci(scores, seed=seed)
    return {"win_rate": float(np.mean(scores)), "ci95": [lo, hi], "n": int(scores.size)}


def summary(values: Sequence[float], *, gross_above: float = math.inf) -> dict[str, Any]:
    """Median, 90th percentile and mean of per-scenario RMS errors [rad] (keys end in
    ``_rms_error_rad``), with ``n``, ``diverged`` (the NaN values, counted as infinitely bad:
    a median or percentile that reaches them is ``inf``) and ``gross_failures`` (values above
    ``gross_above``)."""
    raw = np.asarray(values, dtype=np.float64)
    v = np.where(np.isfinite(raw), raw, np.inf)
    p90 = float(np.percentile(v, 90)) if np.all(np.isfinite(v)) else \
        float(np.sort(v)[int(math.ceil(0.9 * (v.size - 1)))])
    return {"median_rms_error_rad": float(np.median(v)), "p90_rms_error_rad": p90,
            "mean_rms_error_rad": float(np.mean(v)), "n": int(v.size),
            "diverged": int(np.sum(~np.isfinite(raw))),
            "gross_failures": int(np.sum(v > gross_above))}
