"""What replaying a polish costs: COBYQA's own time, run again from its start for every trial
as :class:`pumactl.ipop.IpopSearch` does, on a cheap analytic function of 4 unit coordinates
with 51 constraint margins (pd ``groups`` on ``random:8``: 48 chatter shares, saturation,
speed, damping), so that only COBYQA's work is timed.

    python scripts/polish_cost.py
"""

from __future__ import annotations

import time

import numpy as np

from pumactl import ipop


def _measure(x: np.ndarray) -> tuple[float, tuple[float, ...]]:
    f = float(np.sum((x - 0.3) ** 2) + 0.01 + 0.1 * np.sum(np.sin(5 * x)))
    return f, tuple(1 - (x[0] + 0.01 * k * x[1]) / 0.9 for k in range(48)) + (1.0, 1.0, 0.5)


def main() -> None:
    x0 = np.full(4, 0.6)
    start = _measure(x0)
    t0 = time.perf_counter()
    points, end = ipop.polish(x0, start, _measure)  # replayed for every trial, as in a tune
    dt = time.perf_counter() - t0
    print(f"{len(points)} trials ({end}): COBYQA, replayed from its start for every trial, "
          f"{dt:.1f} s in all ({dt / len(points):.2f} s per trial)")

if __name__ == "__main__":
    main()
