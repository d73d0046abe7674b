"""Time the fuzzy engines: closed-form FuzzyEngine vs scikit-fuzzy's compute().

Usage::

    .venv/bin/python scripts/perf_fuzzy_engine.py [--repeats 20] [--calls 2000]
        [--skfuzzy-calls 20] [--no-memoized]

Prints the median (and best) µs per six-joint ``FuzzyEngine.evaluate`` call over
``--repeats`` runs of ``--calls`` calls, the ms per six-joint ``SkfuzzyEngine.evaluate``
call over a short run (scikit-fuzzy as shipped, and with the rule order memoised), and the
ratios. Inputs are random normalised errors in [-1.2, 1.2] (some clipped), fixed seed.
The machine is shared: the best-of-repeats figure is the least disturbed one.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings

import numpy as np

from pumactl.controllers.fuzzy import PAPER_RULE_TABLE, FuzzyEngine, SkfuzzyEngine


def _time_fast(repeats: int, calls: int, e: np.ndarray, de: np.ndarray) -> list[float]:
    engine = FuzzyEngine(PAPER_RULE_TABLE)
    out = np.empty(6)
    n_inputs = len(e)
    per_call_us = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k in range(calls):
            engine.evaluate(e[k % n_inputs], de[k % n_inputs], out)
        per_call_us.append((time.perf_counter() - t0) / calls * 1e6)
    return per_call_us


def _time_skfuzzy(calls: int, e: np.ndarray, de: np.ndarray, memoized: bool) -> float:
    engine = SkfuzzyEngine(PAPER_RULE_TABLE, memoize_rule_order=memoized)
    out = np.empty(6)
    engine.evaluate(e[0], de[0], out)  # warm-up (first compute resolves lazy state)
    t0 = time.perf_counter()
    for k in range(calls):
        engine.evaluate(e[k % len(e)], de[k % len(e)], out)
    return (time.perf_counter() - t0) / calls * 1e3


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=20, help="fast-engine runs (20)")
    parser.add_argument("--calls", type=int, default=2000, help="calls per fast run (2000)")
    parser.add_argument("--skfuzzy-calls", type=int, default=20,
                        help="six-joint skfuzzy calls (20)")
    parser.add_argument("--no-memoized", action="store_true",
                        help="skip the memoised-rule-order skfuzzy run")
    args = parser.parse_args(argv)
    if min(args.repeats, args.calls, args.skfuzzy_calls) < 1:
        parser.error("--repeats, --calls and --skfuzzy-calls must be >= 1")
    # scikit-fuzzy 0.5 calls np.maximum with a positional out (deprecated in NumPy 2.4)
    warnings.filterwarnings("ignore", "Passing more than 2 positional", DeprecationWarning)

    rng = np.random.default_rng(0)
    e = rng.uniform(-1.2, 1.2, (256, 6))
    de = rng.uniform(-1.2, 1.2, (256, 6))

    fast = _time_fast(args.repeats, args.calls, e, de)
    fast_med, fast_best = statistics.median(fast), min(fast)
    print(f"FuzzyEngine.evaluate (6 joints): median {fast_med:.2f} µs, best {fast_best:.2f} µs"
          f"  ({args.repeats} x {args.calls} calls)")

    plain = _time_skfuzzy(args.skfuzzy_calls, e, de, memoized=False)
    print(f"SkfuzzyEngine.evaluate (6 joints, scikit-fuzzy as shipped): {plain:.1f} ms"
          f"  ({args.skfuzzy_calls} calls = {6 * args.skfuzzy_calls} compute())")
    print(f"ratio skfuzzy / fast (median): {plain * 1e3 / fast_med:,.0f}")
    if not args.no_memoized:
        memo = _time_skfuzzy(args.skfuzzy_calls, e, de, memoized=True)
        print(f"SkfuzzyEngine.evaluate (6 joints, rule order memoised): {memo:.2f} ms"
              f"  ({args.skfuzzy_calls} calls)")
        print(f"ratio memoised skfuzzy / fast (median): {memo * 1e3 / fast_med:,.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
