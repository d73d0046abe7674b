"""Sliding mode that contains PD-CTC: computed torque plus a torque-level switching term
(J.-J. E. Slotine and W. Li, *Applied Nonlinear Control*, Prentice Hall 1991, §7.1-7.2: the
control is the model-based "equivalent" part ``û`` plus ``−k·sat(s/φ)`` applied as a force;
§7.2's boundary layer; the PD-CTC part as in §9.1).

Per joint, with ``e = q_d − q`` [rad] and ``ė = qd_d − qd`` [rad/s],

    s = ė + Λ·e                                                        [rad/s]
    τ = M̂(q)·(q̈_d + K_p·e + K_v·ė) + N̂(q, q̇) + K ⊙ sat(s/φ)              [N·m]

``sat(x) = clip(x, −1, 1)``; ``M̂``, ``N̂`` the nominal model's inertia (with the reflected
motor inertia) and bias (Coriolis, gravity, nominal friction), one ``mj_inverse`` as PD-CTC
computes it. ``K`` [N·m] is a *torque* (per joint), not an acceleration inside ``M̂``: it
acts on the joint as a matched disturbance of up to ``K`` N·m would, whatever the arm's
inertia.

**Sign of the sliding variable**: ``s`` is built from ``e = q_d − q``, so ``s > 0`` when the
joint lags; the book's ``s = q̃̇ + λq̃`` with ``q̃ = q − q_d`` is ``−s`` here, and its
``−k·sat(s/φ)`` is ``+K·sat(s/φ)`` here.

**What it contains**: ``K = 0`` is PD-CTC with the same ``K_p``, ``K_v`` (any, ζ < 1
included; ``Λ`` and ``φ`` then do nothing): the nesting point (tested to 1e-9 rad, ideal and
``puma`` hardware). Unlike :mod:`pumactl.controllers.smc` (``smc``), whose inner law is a PD
with ``Kp = Λ·K/φ``, ``Kv = Λ + K/φ`` (real poles only, ζ ≥ 1), the stiffness here is free and
the switching term is added on top of it. With an exact model and a matched torque error
``Δ`` (a payload), ``M·(ë + K_v·ė + K_p·e) = −Δ − K·sat(s/φ)``: outside the layer
(``|s| > φ``) the full ``K`` opposes ``Δ`` (the reaching condition ``K > |Δ|`` per joint), so
a small ``φ`` leaves the layer on every transient and switches; inside, the term is the extra
PD ``(K/φ)·(ė + Λe)`` [N·m].

Defaults: PD-CTC's ``K_p = 100 s⁻²``, ``K_v = 20 s⁻¹``; ``Λ = 10 s⁻¹``, ``K = 5 N·m``,
``φ = 0.05 rad/s``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl._validate import vector
from pumactl.controllers.linear import DEFAULT_KP, DEFAULT_KV
from pumactl.controllers.torque import NominalModel, Reference, TorqueLaw

__all__ = ["DEFAULT_SW_K_NM", "DEFAULT_SW_LAMBDA", "DEFAULT_SW_PHI", "SwitchingCTCLaw",
           "pd_ctc_acceleration"]

DEFAULT_SW_LAMBDA: float = 10.0
"""Default sliding-surface slope Λ [1/s]."""
DEFAULT_SW_K_NM: float = 5.0
"""Default switching torque K [N·m] per joint."""
DEFAULT_SW_PHI: float = 0.05
"""Default boundary-layer width φ [rad/s]."""


def pd_ctc_acceleration(q: NDArray[np.float64], qd: NDArray[np.float64], ref: Reference,
                        kp: NDArray[np.float64], kv: NDArray[np.float64],
                        lam: NDArray[np.float64], e: NDArray[np.float64],
                        de: NDArray[np.float64], acc: NDArray[np.float64],
                        s: NDArray[np.float64]) -> None:
    """What the laws that contain PD-CTC share, into the given buffers: ``e = q_d − q``,
    ``ė = q̇_d − q̇``, PD-CTC's acceleration ``acc = q̈_d + Kp·e + Kv·ė`` (its torque is then
    ``M̂·acc + N̂``) and the sliding variable ``s = ė + Λe``. Elementwise, so one run's (6,)
    arrays and a batch's (n, 6) give the same numbers run by run (smc_ctc and pbc_ctc, per run
    and batched)."""
    np.subtract(ref.q, q, out=e)
    np.subtract(ref.qd, qd, out=de)
    np.multiply(kp, e, out=acc)
    np.multiply(kv, de, out=s)                    # (s reused as Kv·ė)
    acc += s
    acc += ref.qdd                                # q̈_d + Kp·e + Kv·ė
    np.multiply(lam, e, out=s)
    s += de                                       # s = ė + Λe


class SwitchingCTCLaw(TorqueLaw):
    """``τ = M̂(q)(q̈_d + K_p·e + K_v·ė) + N̂(q, q̇) + K·sat(s/φ)``, ``s = ė + Λe`` (see the
    module).

    Args:
        kp: ``K_p`` [1/s²], scalar or 6 values, ≥ 0.
        kv: ``K_v`` [1/s], scalar or 6 values, ≥ 0.
        lam: ``Λ`` [1/s], scalar or 6 values, ≥ 0.
        k: ``K`` [N·m], scalar or 6 values, ≥ 0 (0: PD-CTC).
        phi: ``φ`` [rad/s], scalar or 6 values, > 0.

    Raises:
        ValueError: a value that is not finite, of the wrong sign or length (names it).
    """

    name = "smc_ctc"
    label = "SMC (CTC + switching)"

    def __init__(self, kp: ArrayLike = DEFAULT_KP, kv: ArrayLike = DEFAULT_KV,
                 lam: ArrayLike = DEFAULT_SW_LAMBDA, k: ArrayLike = DEFAULT_SW_K_NM,
                 phi: ArrayLike = DEFAULT_SW_PHI) -> None:
        self.kp = vector("kp", kp, nonnegative=True)
        self.kv = vector("kv", kv, nonnegative=True)
        self.lam = vector("lam", lam, nonnegative=True)
        self.k = vector("k", k, nonnegative=True)
        self.phi = vector("phi", phi, positive=True)
        self.s = np.zeros(6)
        """Last sliding variable ``s = ė + Λe`` [rad/s]."""
        self.switching = np.zeros(6)
        """Last switching torque ``K·sat(s/φ)`` [N·m]."""
        self._e = np.zeros(6)
        self._de = np.zeros(6)
        self._acc = np.zeros(6)

    def reset(self, model: NominalModel) -> None:
        self.s[:] = 0.0
        self.switching[:] = 0.0

    def torque(self, t: float, q: NDArray[np.float64], qd: NDArray[np.float64],
               ref: Reference, model: NominalModel,
               out: NDArray[np.float64]) -> NDArray[np.float64]:
        s, acc, sw = self.s, self._acc, self.switching
        pd_ctc_acceleration(q, qd, ref, self.kp, self.kv, self.lam, self._e, self._de, acc, s)
        out[:] = model.inverse(q, qd, acc)            # M̂·acc + N̂: PD-CTC
        np.divide(s, self.phi, out=sw)
        np.clip(sw, -1.0, 1.0, out=sw)
        sw *= self.k                                  # K·sat(s/φ) [N·m]
        out += sw
        return out

    def params(self) -> dict[str, Any]:
        return {"kp": self.kp.tolist(), "kv": self.kv.tolist(), "lam": self.lam.tolist(),
                "k": self.k.tolist(), "phi": self.phi.tolist()}

    def info(self) -> dict[str, Any]:
        """Inside the layer the switching term is the torque PD ``(K/φ)·(ė + Λe)``."""
        inner = self.k / self.phi
        return {"layer_kd_nm_s_per_rad": inner.tolist(),
                "layer_kp_nm_per_rad": (inner * self.lam).tolist()}

    def signals(self) -> dict[str, Any]:
        return {"s": self.s.copy(), "switching_nm": self.switching.copy()}
