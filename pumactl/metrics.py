"""Error and effort figures of a run, with named keys and units.

Per joint (lists of 6, in joint order ``j1..j6``):

* ``rms_error_rad``: RMS of ``e = q_d − q`` over the whole run (move and hold);
* ``max_abs_error_rad``: largest ``|e|``;
* ``iae_rad_s``: integral of ``|e|`` over time (trapezoidal rule);
* ``steady_state_error_rad``: signed mean of ``e`` over the last 0.5 s of the run (the end
  of the hold; the whole hold if it is shorter, the last sample if there is no hold);
* ``final_error_rad``: signed ``e`` at the last sample;
* ``rms_torque_nm``, ``peak_torque_nm``: RMS and largest magnitude of the commanded torque.

Overall (one number each): RMS error and RMS torque over all joints (root of the mean of the
per-joint mean squares), the largest ``|e|`` and peak torque, the sum of the IAEs, and the
largest magnitude of the steady-state and final errors.
"""

from __future__ import annotations

from typing import Any

import numpy as np

STEADY_WINDOW_S = 0.5
"""Length of the window at the end of the run for the steady-state error [s]."""

METRIC_KEYS: tuple[str, ...] = (
    "rms_error_rad", "max_abs_error_rad", "iae_rad_s", "steady_state_error_rad",
    "final_error_rad", "rms_torque_nm", "peak_torque_nm",
)


def compute_metrics(result: Any) -> dict[str, Any]:
    """Metrics of a :class:`~pumactl.simulate.SimResult`.

    Returns:
        ``{"joints": [...], "metrics": {key: [6 floats]}, "overall": {key: float}}``.
    """
    t = result.time_s
    e = result.q_d - result.q
    tau = result.tau
    hold_s = float(result.hold_s)
    window = min(STEADY_WINDOW_S, hold_s)
    steady_mask = t >= t[-1] - window - 1e-12 if window > 0 else np.arange(len(t)) == len(t) - 1
    dt = np.diff(t)
    abs_e = np.abs(e)
    per = {
        "rms_error_rad": np.sqrt(np.mean(e**2, axis=0)),
        "max_abs_error_rad": np.max(abs_e, axis=0),
        "iae_rad_s": np.sum(0.5 * (abs_e[1:] + abs_e[:-1]) * dt[:, None], axis=0),
        "steady_state_error_rad": np.mean(e[steady_mask], axis=0),
        "final_error_rad": e[-1],
        "rms_torque_nm": np.sqrt(np.mean(tau**2, axis=0)),
        "peak_torque_nm": np.max(np.abs(tau), axis=0),
    }
    overall = {
        "rms_error_rad": float(np.sqrt(np.mean(per["rms_error_rad"] ** 2))),
        "max_abs_error_rad": float(np.max(per["max_abs_error_rad"])),
        "iae_rad_s": float(np.sum(per["iae_rad_s"])),
        "steady_state_error_rad": float(np.max(np.abs(per["steady_state_error_rad"]))),
        "final_error_rad": float(np.max(np.abs(per["final_error_rad"]))),
        "rms_torque_nm": float(np.sqrt(np.mean(per["rms_torque_nm"] ** 2))),
        "peak_torque_nm": float(np.max(per["peak_torque_nm"])),
    }
    from pumactl.params import JOINT_NAMES

    return {
        "joints": list(JOINT_NAMES),
        "metrics": {k: [float(x) for x in per[k]] for k in METRIC_KEYS},
        "overall": overall,
    }
