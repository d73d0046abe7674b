"""Error and effort figures of a run, with named keys and units.

Per joint (lists of 6, in joint order ``j1..j6``):

* ``rms_error_rad``: RMS of ``e = q_d − q`` over the whole run (move and hold);
* ``max_abs_error_rad``: largest ``|e|``;
* ``iae_rad_s``: integral of ``|e|`` over time (trapezoidal rule);
* ``steady_state_error_rad``: signed mean of ``e`` over the last 0.5 s of the run (the end
  of the hold; the whole hold if it is shorter, the last sample if there is no hold);
* ``final_error_rad``: signed ``e`` at the last sample;
* ``rms_torque_nm``, ``peak_torque_nm``: RMS and largest magnitude of the torque applied to
  the plant (after delay and saturation, on a hardware profile that has them);
* ``saturation_fraction``: the fraction of samples in which the plant clipped the torque:
  the applied torque sits at the hardware profile's limit, ``|tau| ≥ (1 − 1e-12)·limit``
  (a command beyond the limit arrives there, after the profile's delay); 0 on hardware
  without limits;
* ``torque_chatter_nm``: RMS of the high-frequency part of the applied torque, ``tau −
  LP(tau)`` with ``LP`` a zero-phase (forward-backward) 2nd-order Butterworth low-pass at
  :data:`CHATTER_CUTOFF_HZ` = 20 Hz: torque chatter from measurement noise and quantisation
  (the move's own torque lies below ~2 Hz). 0 for runs too short to filter (< 16 samples)
  or sampled too slowly (cut-off above the Nyquist rate);
* ``speed_limit_fraction``: the fraction of samples in which the plant's joint speed
  exceeds the hardware profile's speed limit, ``|qd| > limit`` (the ``puma`` profile's
  1.92–5.74 rad/s, :data:`pumactl.params.JOINT_SPEED_LIMIT_RAD_S`); 0 on hardware without
  speed limits. The limit is checked, not enforced.

Overall (one number each): RMS error, RMS torque and torque chatter over all joints (root of
the mean of the per-joint mean squares), the largest ``|e|``, peak torque and saturation
fraction, the largest speed-limit fraction (the worst joint's, see
:func:`worst_joint`), the sum of the IAEs, and the largest magnitude of the steady-state and final
errors.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pumactl.params import JOINT_NAMES

STEADY_WINDOW_S = 0.5
"""Length of the window at the end of the run for the steady-state error [s]."""

CHATTER_CUTOFF_HZ = 20.0
"""Cut-off of the low-pass whose residue is the torque chatter [Hz]."""

METRIC_KEYS: tuple[str, ...] = (
    "rms_error_rad", "max_abs_error_rad", "iae_rad_s", "steady_state_error_rad",
    "final_error_rad", "rms_torque_nm", "peak_torque_nm", "saturation_fraction",
    "torque_chatter_nm", "speed_limit_fraction",
)


TOOL_METRIC_KEYS: tuple[str, ...] = (
    "rms_position_error_mm", "max_position_error_mm", "final_position_error_mm",
    "rms_orientation_error_deg", "max_orientation_error_deg", "final_orientation_error_deg",
)
"""Keys of :func:`tool_metrics`: the errors at the tool over the whole run."""


def tool_metrics(position_error_mm: np.ndarray, orientation_error_deg: np.ndarray
                 ) -> dict[str, float]:
    """RMS, largest and final tool errors from per-sample position errors ``|p_d − p|`` [mm]
    and orientation errors (angle of ``R_d·Rᵀ``) [deg] (see
    :func:`pumactl.kinematics.tool_errors`)."""
    p = np.asarray(position_error_mm, dtype=np.float64)
    o = np.asarray(orientation_error_deg, dtype=np.float64)
    return {
        "rms_position_error_mm": float(np.sqrt(np.mean(p**2))),
        "max_position_error_mm": float(np.max(p)),
        "final_position_error_mm": float(p[-1]),
        "rms_orientation_error_deg": float(np.sqrt(np.mean(o**2))),
        "max_orientation_error_deg": float(np.max(o)),
        "final_orientation_error_deg": float(o[-1]),
    }


def torque_chatter(tau: np.ndarray, dt_s: float,
                   cutoff_hz: float = CHATTER_CUTOFF_HZ) -> np.ndarray:
    """Per-column RMS of ``tau − LP(tau)`` [same unit as ``tau``] (see the module docstring).

    Args:
        tau: (n, k) torque samples at spacing ``dt_s`` [s].
        dt_s: sample spacing [s], > 0.
        cutoff_hz: low-pass cut-off [Hz].
    """
    tau = np.asarray(tau, dtype=np.float64)
    n = tau.shape[0]
    nyquist = 0.5 / dt_s
    if n < 16 or cutoff_hz >= nyquist:
        return np.zeros(tau.shape[1])
    from scipy import signal  # SciPy is a slow import: only when metrics are computed

    sos = signal.butter(2, cutoff_hz / nyquist, output="sos")
    low = signal.sosfiltfilt(sos, tau, axis=0, padlen=min(n - 1, 3 * 6))  # scipy's default
    return np.sqrt(np.mean((tau - low) ** 2, axis=0))


def saturation_fraction(tau: np.ndarray, limit: Any) -> np.ndarray:
    """Per-column fraction of samples with the applied ``|tau|`` at ``limit`` (see above;
    zeros without a limit)."""
    tau = np.asarray(tau, dtype=np.float64)
    if limit is None:
        return np.zeros(tau.shape[1])
    lim = np.asarray(limit, dtype=np.float64)[None, :]
    return np.mean(np.abs(tau) >= (1.0 - 1e-12) * lim, axis=0)


def speed_limit_fraction(qd: np.ndarray, limit: Any) -> np.ndarray:
    """Per-column fraction of samples with the plant's ``|qd|`` [rad/s] above ``limit``
    [rad/s] (zeros without a limit)."""
    qd = np.asarray(qd, dtype=np.float64)
    if limit is None:
        return np.zeros(qd.shape[1])
    return np.mean(np.abs(qd) > np.asarray(limit, dtype=np.float64)[None, :], axis=0)


def worst_joint(metrics: dict[str, Any], key: str) -> str | None:
    """The joint (``j1``..``j6``) with the largest per-joint ``key`` in a metrics dict of
    :func:`compute_metrics`, or ``None`` when every joint's value is 0 (or the key is
    missing, as in results saved before it existed)."""
    values = (metrics.get("metrics") or {}).get(key)
    if not values or not any(v > 0 for v in values):
        return None
    return metrics.get("joints", list(JOINT_NAMES))[int(np.argmax(values))]


def compute_metrics(result: Any) -> dict[str, Any]:
    """Metrics of a :class:`~pumactl.simulate.SimResult`.

    Returns:
        ``{"joints": [...], "metrics": {key: [6 floats]}, "overall": {key: float}}``.
    """
    t = result.time_s
    e = result.q_d - result.q
    tau = result.tau
    hardware = getattr(result, "hardware", None) or {}
    speed_limit = hardware.get("speed_limit_rad_s")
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
        "saturation_fraction": saturation_fraction(tau, hardware.get("torque_limit_nm")),
        "torque_chatter_nm": torque_chatter(tau, float(t[1] - t[0]) if len(t) > 1 else 1.0),
        "speed_limit_fraction": np.zeros(tau.shape[1]) if speed_limit is None
        else speed_limit_fraction(result.qd, speed_limit),
    }
    return summarise(per)


def summarise(per: dict[str, Any]) -> dict[str, Any]:
    """The metrics dict of :func:`compute_metrics` from the per-joint arrays ``per``
    (one (6,) array per key of :data:`METRIC_KEYS`): adds the overall numbers."""
    overall = {
        "rms_error_rad": float(np.sqrt(np.mean(per["rms_error_rad"] ** 2))),
        "max_abs_error_rad": float(np.max(per["max_abs_error_rad"])),
        "iae_rad_s": float(np.sum(per["iae_rad_s"])),
        "steady_state_error_rad": float(np.max(np.abs(per["steady_state_error_rad"]))),
        "final_error_rad": float(np.max(np.abs(per["final_error_rad"]))),
        "rms_torque_nm": float(np.sqrt(np.mean(per["rms_torque_nm"] ** 2))),
        "peak_torque_nm": float(np.max(per["peak_torque_nm"])),
        "saturation_fraction": float(np.max(per["saturation_fraction"])),
        "torque_chatter_nm": float(np.sqrt(np.mean(per["torque_chatter_nm"] ** 2))),
        "speed_limit_fraction": float(np.max(per["speed_limit_fraction"])),
    }

    return {
        "joints": list(JOINT_NAMES),
        "metrics": {k: [float(x) for x in per[k]] for k in METRIC_KEYS},
        "overall": overall,
    }
