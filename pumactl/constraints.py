"""The constraints every tuned controller must meet, on its training runs and on every test run.

A control engineer accepts a tuning only if the loop is not noisy, not ringing and not
leaning on the actuators. :class:`Constraints` says how much of each is allowed; the same
definitions are applied by the tuner (a trial that breaks one is infeasible) and by the study
(every held-out run is checked and the share that violates each is reported):

* **chatter** (per joint): ``torque_chatter_nm`` of joint ``j`` (RMS of the applied torque
  above 20 Hz, :func:`pumactl.metrics.torque_chatter`) divided by that joint's torque limit
  must be ≤ ``chatter_share`` (default 1 %). A fraction of the limit, not one number in N·m
  for all joints: the wrist motors are an eighth of the arm's (limits 97.6, 186.4, 89.4,
  24.2, 20.1, 21.3 N·m), so one N·m bound lets the wrist chatter at 5 % of its authority
  while it barely constrains the arm. The default controllers on the ``puma`` profile use
  at most 0.66 % (joint 1) and 0.15 % on the wrist. ``chatter_nm`` optionally bounds the
  overall RMS chatter over the joints [N·m] as the first study did (1.0); default off.
* **damping**: the damping ratio ζ of the linearised nominal loop (:func:`loop_damping`;
  for a torque law the numeric rule of :mod:`pumactl.damping`) must be ≥ ``damping_min``
  (default 0.3, a step overshoot ≤ 37 %). The first study's tuned
  PD had ζ = 0.076 (poles −7.0 ± 91.8j): it rang, and a slightly better-scoring trial failed
  a held-out scenario at 1.5°. ζ is a property of the parameters, not of a run, so on the
  test set it is the same for every run of one parameter set.
* **saturation**: ``saturation_fraction`` (share of samples with any joint at its torque
  limit) ≤ ``saturation`` (default 1 %).
* **speed**: ``speed_limit_fraction`` (share of samples with a joint faster than the
  hardware's speed limit, the ``puma`` profile's 1.92–5.74 rad/s) ≤ ``speed`` (default 1 %,
  as saturation). Rows without the figure (stored before it existed) count as 0; on
  hardware without speed limits it is 0.
* **divergence**: no run may diverge.

On hardware without torque limits (``ideal``) the chatter share is not defined (and the
chatter is zero: no noise); that check is then skipped.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = ["CHATTER_SHARE", "DAMPING_MIN", "SATURATION_BOUND", "SPEED_BOUND", "Constraints",
           "check_runs",
           "joint_chatter_shares", "linearised_gains", "loop_damping", "run_chatter_shares"]

CHATTER_SHARE: float = 0.01
"""Default bound on each joint's torque chatter as a fraction of its torque limit."""
DAMPING_MIN: float = 0.3
"""Default lower bound on the linearised nominal loop's damping ratio."""
SATURATION_BOUND: float = 0.01
"""Default bound on the share of samples with any joint at its torque limit."""
SPEED_BOUND: float = 0.01
"""Default bound on the share of samples with any joint above its speed limit."""
PROBE_RAD: float = 1e-8
"""Size of the error and error-rate steps that probe a law's small-signal gains [rad, rad/s]."""


def _bound(name: str, value: Any, *, optional: bool) -> float | None:
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} must be a finite number > 0{' or None' if optional else ''}, "
                         f"got {value!r}")
    x = float(value)
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return x


@dataclass(frozen=True)
class Constraints:
    """The bounds (see the module docstring); ``None`` switches a bound off."""

    chatter_share: float | None = CHATTER_SHARE
    damping_min: float | None = DAMPING_MIN
    saturation: float = SATURATION_BOUND
    chatter_nm: float | None = None
    speed: float = SPEED_BOUND

    def __post_init__(self) -> None:
        _bound("chatter_share", self.chatter_share, optional=True)
        _bound("saturation", self.saturation, optional=False)
        _bound("speed", self.speed, optional=False)
        _bound("chatter_nm", self.chatter_nm, optional=True)
        if self.damping_min is not None:
            d = self.damping_min
            if isinstance(d, bool) or not isinstance(d, (int, float)) or not \
                    (math.isfinite(d) and d >= 0):
                raise ValueError(f"damping_min must be a finite number >= 0 or None, got {d!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def tighter(self, factor: float) -> Constraints:
        """The same constraints with the chatter bounds multiplied by ``factor``."""
        return Constraints(
            chatter_share=None if self.chatter_share is None else self.chatter_share * factor,
            damping_min=self.damping_min, saturation=self.saturation,
            chatter_nm=None if self.chatter_nm is None else self.chatter_nm * factor,
            speed=self.speed)


def _joint_chatter(row: Mapping[str, Any]) -> np.ndarray:
    return np.array([float(row[f"torque_chatter_nm_j{j}"]) for j in range(1, 7)])


def run_chatter_shares(rows: Sequence[Mapping[str, Any]], torque_limit_nm: Any) -> list[float]:
    """Each run's torque chatter as a share of the torque limit, worst joint (what the
    ``chatter_share`` bound checks), for the runs that finished; diverged runs are left out."""
    return [float(np.max(shares)) for shares in joint_chatter_shares(rows, torque_limit_nm)]


def joint_chatter_shares(rows: Sequence[Mapping[str, Any]], torque_limit_nm: Any
                         ) -> list[list[float]]:
    """Each finished run's torque chatter per joint as a share of that joint's torque limit
    (the ``chatter_share`` bound checks their maximum); diverged runs are left out."""
    lim = np.asarray(torque_limit_nm, dtype=np.float64)
    return [[float(v) for v in _joint_chatter(r) / lim] for r in rows
            if r.get("status") == "ok" and math.isfinite(float(r["rms_error_rad"]))]


def check_runs(rows: Sequence[Mapping[str, Any]], constraints: Constraints,
               torque_limit_nm: Any, damping: float | None = None) -> dict[str, Any]:
    """Check runs of one parameter set (sweep rows, see :data:`pumactl.sweep.COLUMNS`).

    Args:
        rows: the runs' rows.
        constraints: the bounds.
        torque_limit_nm: the (6,) torque limits of the runs' hardware [N·m], or ``None``.
        damping: the parameter set's ζ (:func:`loop_damping`), or ``None`` if not known.

    Returns:
        ``{"diverged", "chatter_share" (worst joint share, worst run), "chatter_nm" (overall
        RMS, worst run), "saturation_fraction" (worst run), "speed_limit_fraction" (worst
        run), "damping", "violations" (names of the broken bounds: diverged, chatter,
        saturation, speed, damping), "violation" (their summed
        relative excess, 0 when feasible), "per_run" (each run's broken bounds)}``.
    """
    lim = None if torque_limit_nm is None else np.asarray(torque_limit_nm, dtype=np.float64)
    per_run: list[list[str]] = []
    worst_share = worst_nm = worst_sat = worst_speed = 0.0
    excess = 0.0
    n_diverged = 0
    for r in rows:
        broken = []
        if r.get("status") != "ok" or not math.isfinite(float(r["rms_error_rad"])):
            n_diverged += 1
            per_run.append(["diverged"])
            continue
        sat = float(r["saturation_fraction"])
        worst_sat = max(worst_sat, sat)
        if sat > constraints.saturation:
            broken.append("saturation")
            excess += (sat - constraints.saturation) / constraints.saturation
        speed = float(r.get("speed_limit_fraction") or 0.0)
        worst_speed = max(worst_speed, speed)
        if speed > constraints.speed:
            broken.append("speed")
            excess += (speed - constraints.speed) / constraints.speed
        chatter_broken = False
        if lim is not None and constraints.chatter_share is not None:
            share = float(np.max(_joint_chatter(r) / lim))
            worst_share = max(worst_share, share)
            if share > constraints.chatter_share:
                chatter_broken = True
                excess += (share - constraints.chatter_share) / constraints.chatter_share
        nm = float(r["torque_chatter_nm"])
        worst_nm = max(worst_nm, nm)
        if constraints.chatter_nm is not None and nm > constraints.chatter_nm:
            chatter_broken = True
            excess += (nm - constraints.chatter_nm) / constraints.chatter_nm
        if chatter_broken:
            broken.append("chatter")
        per_run.append(broken)
    violations = sorted({v for b in per_run for v in b})
    if constraints.damping_min is not None and damping is not None and \
            damping < constraints.damping_min:
        violations.append("damping")
        excess += (constraints.damping_min - damping) / max(constraints.damping_min, 1e-12)
    return {"diverged": n_diverged, "chatter_share": worst_share, "chatter_nm": worst_nm,
            "saturation_fraction": worst_sat, "speed_limit_fraction": worst_speed,
            "damping": damping, "violations": violations,
            "violation": excess, "per_run": per_run}


def linearised_gains(law: Any, dt: float = 0.001) -> dict[str, np.ndarray] | None:
    """Small-signal gains of an outer-loop law per joint, probed at the origin.

    From a reset law: ``u₁ = compute(e = h, ė = 0)`` and a second step ``u₂`` with the same
    input give ``Ki = (u₂ − u₁)/(h·dt)`` and ``Kp = u₁/h − Ki·dt`` (the integral is updated
    before it is used, as in pumactl's integral laws); from a reset law ``compute(e = 0,
    ė = h)`` gives ``Kv``. ``h`` = :data:`PROBE_RAD`. Works for any law with the outer-loop
    interface (``reset``, ``compute(e, de, dt, out)``); ``None`` for one without it.

    Returns:
        ``{"kp" [1/s²], "kv" [1/s], "ki" [1/s³]}``, (6,) arrays, or ``None``.
    """
    if not (callable(getattr(law, "compute", None)) and callable(getattr(law, "reset", None))):
        return None
    h = PROBE_RAD
    zero, step = np.zeros(6), np.full(6, h)
    out = np.zeros(6)
    law.reset()
    u1 = np.array(law.compute(step, zero, dt, out), dtype=np.float64)
    u2 = np.array(law.compute(step, zero, dt, out), dtype=np.float64)
    law.reset()
    uv = np.array(law.compute(zero, step, dt, out), dtype=np.float64)
    law.reset()
    ki = (u2 - u1) / (h * dt)
    ki = np.where(np.abs(ki) < 1e-6 * np.maximum(np.abs(u1 / h), 1.0), 0.0, ki)
    return {"kp": u1 / h - ki * dt, "kv": uv / h, "ki": ki}


def _damping_of(kp: float, kv: float, ki: float) -> float:
    """Smallest ``−Re(s)/|s|`` over the roots of ``s² + Kv·s + Kp`` (``s³ + Kv·s² + Kp·s +
    Ki`` with integral action): 1 for real stable roots, < 0 for an unstable loop."""
    coeffs = [1.0, kv, kp, ki] if ki != 0.0 else [1.0, kv, kp]
    roots = np.roots(coeffs)
    roots = roots[np.abs(roots) > 0]
    if roots.size == 0:
        return 0.0
    return float(np.min(-roots.real / np.abs(roots)))


def loop_damping(controller: str, params: Mapping[str, Any] | None = None,
                 dt: float = 0.001) -> dict[str, Any] | None:
    """The damping ratio of the linearised nominal loop of ``controller`` with ``params``.

    With an exact model, computed torque makes every joint ``ë + Kv·ė + Kp·e = 0`` (and
    ``e⃛ + Kv·ë + Kp·ė + Ki·e = 0`` with integral action), ``Kp, Kv, Ki`` the law's
    small-signal gains (:func:`linearised_gains`; for the fuzzy laws ``S_u·f_x/S_e`` and
    ``S_u·f_y/S_de``). Per joint, ζ is the smallest ``−Re(s)/|s|`` over the loop's poles
    (``Kv/(2·√Kp)`` for a PD joint with complex poles, 1 for real stable poles, negative if
    unstable).

    A law without the outer-loop interface (a torque law: SMC, PBC, the adaptive law, the
    observer, the task-space laws, a torque-law plugin) has no such closed form: its ζ is the
    numeric rule's (:func:`pumactl.damping.closed_loop_damping`: the closed loop with the
    law's own states on the nominal plant, linearised at three points of the move), which for
    the computed-torque laws equals this closed form to 1e-6 (tested).

    Returns:
        ``{"zeta": min over joints, "zeta_per_joint": [6], "gains": {...}}``, or for a
        torque law ``{"zeta", "zeta_per_joint": None (its loop couples the joints),
        "numeric": closed_loop_damping's result}``.
    """
    from pumactl.controllers.registry import get_controller

    law = get_controller(controller).make(**dict(params or {}))
    gains = linearised_gains(law, dt)
    if gains is None:
        from pumactl.damping import closed_loop_damping  # it builds and walks the loop

        numeric = closed_loop_damping(controller, params)
        return {"zeta": numeric["zeta"], "zeta_per_joint": None, "numeric": numeric}
    zetas = [_damping_of(float(gains["kp"][j]), float(gains["kv"][j]), float(gains["ki"][j]))
             for j in range(6)]
    return {"zeta": float(min(zetas)), "zeta_per_joint": zetas,
            "gains": {k: v.tolist() for k, v in gains.items()}}
