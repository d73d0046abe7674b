"""The payload estimate of ``adaptive_ctc`` (link 6 and its load adapted, normalised and
projected update) on the paper's move and on random moves (issue 28 item 5).

Each random move goes from the paper's start ``q0`` to ``q0 + U(−0.8, 0.8)`` rad per joint
(seeded by ``numpy.random.default_rng(seed)``) in 2 s and holds 3 s, with the paper's 6 kg
payload; the estimate ``â_m6 − m6_nominal`` [kg] at the end of each run is printed, with the
band (min–max) over the seeds. ``--hardware`` picks ideal or puma hardware.

    python scripts/adaptive_payload.py --seeds 10 --hardware puma
"""

from __future__ import annotations

import argparse

import numpy as np

from pumactl.config import RunConfig
from pumactl.sim.serial import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--hardware", default="puma", choices=("ideal", "puma"))
    args = ap.parse_args()
    q0 = np.asarray(RunConfig().q0, dtype=float)
    r = simulate("adaptive_ctc", "payload", hardware=args.hardware)
    print(f"paper's move (5 s + 1 s hold): {float(r.signals['payload_kg'][-1, 0]):.3f} kg")
    ests = []
    for seed in range(args.seeds):
        qf = q0 + np.random.default_rng(seed).uniform(-0.8, 0.8, 6)
        r = simulate("adaptive_ctc", "payload", hardware=args.hardware, qf=qf,
                     duration_s=2.0, hold_s=3.0)
        pl = r.signals["payload_kg"][:, 0]
        ests.append(float(pl[-1]))
        print(f"seed {seed}: {ests[-1]:.3f} kg (at the end of the move {pl[2000]:.3f} kg)")
    print(f"band over {args.seeds} random moves: {min(ests):.3f}–{max(ests):.3f} kg, median "
          f"{float(np.median(ests)):.3f} kg (true 6 kg)")


if __name__ == "__main__":
    main()
