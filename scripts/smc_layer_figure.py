"""Figure: the sliding mode that switches, ``smc_ctc``, error against chatter over the boundary
layer width φ (issue 28 item 4).

On the paper's payload scenario on ``puma`` hardware, at underdamped PD-CTC gains of the size
the study tunes to (:data:`GAINS`), ``smc_ctc`` = PD-CTC + ``K·sat(s/φ)`` with ``K`` in N·m,
for φ from 1e-3 to 10 rad/s and two switching torques: the RMS tracking error [deg], the
torque chatter (worst joint, 20 Hz high-pass RMS of the commanded torque, % of the joint's
torque limit, what the study's chatter bound checks) and the share of control steps outside
the layer (``|s| > φ`` on some joint: the term switches). PD-CTC (``K = 0``, the nesting
point) is the dashed line.

    python scripts/smc_layer_figure.py            # writes docs/figures/smc_layer_width.png
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from pumactl.hardware import PUMA_TORQUE_LIMITS_NM
from pumactl.metrics import torque_chatter
from pumactl.sim.serial import simulate

GAINS = {"kp": [3000.0] * 3 + [20000.0] * 3, "kv": [40.0] * 3 + [100.0] * 3}
"""PD-CTC gains (groups, ζ = 0.37 arm, 0.35 wrist), as in tests/test_nesting.py."""
PHIS = np.logspace(-3, 1, 13)
KS_NM = (2.0, 10.0)


def measure(k: float, phi: float) -> tuple[float, float, float]:
    r = simulate("smc_ctc", "payload", hardware="puma",
                 gains={**GAINS, "lam": 10.0, "k": k, "phi": phi})
    rms = math.degrees(float(np.sqrt(np.mean((r.q_d - r.q) ** 2))))
    chatter = float(np.max(torque_chatter(r.commanded_torque, r.dt_s) / PUMA_TORQUE_LIMITS_NM))
    s = r.signals["s"]
    outside = float(np.mean(np.any(np.abs(s) > phi, axis=1)))
    return rms, 100.0 * chatter, 100.0 * outside


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/figures/smc_layer_width.png")
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")  # files only
    import matplotlib.pyplot as plt

    base = measure(0.0, 1.0)
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    for k in KS_NM:
        rows = np.array([measure(k, phi) for phi in PHIS])
        for i in range(3):
            ax[i].semilogx(PHIS, rows[:, i], "o-", label=f"K = {k:g} N·m")
        print(f"K = {k:g} N·m: " + "; ".join(
            f"φ={phi:.3g}: {a:.4g}°, chatter {b:.3g} %, outside {c:.0f} %"
            for phi, (a, b, c) in zip(PHIS, rows, strict=True)))
    print(f"PD-CTC (K = 0): {base[0]:.4g}°, chatter {base[1]:.3g} %")
    for i, (name, y) in enumerate((("RMS error [deg]", base[0]),
                                   ("torque chatter, worst joint [% of limit]", base[1]))):
        ax[i].axhline(y, ls="--", c="k", label="PD-CTC (K = 0)")
        ax[i].set_ylabel(name)
    ax[1].axhline(1.0, ls=":", c="r", label="study's chatter bound (1 %)")
    ax[1].set_yscale("log")
    ax[2].set_ylabel("control steps outside the layer [%]")
    for a in ax:
        a.set_xlabel("boundary-layer width φ [rad/s]")
        a.grid(True, which="both", alpha=0.3)
    ax[1].legend(fontsize=8)
    fig.suptitle("smc_ctc = PD-CTC + K·sat(s/φ) on the payload scenario, puma hardware")
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
