"""Sliding-mode computed torque with a boundary layer (Slotine & Li, *Applied Nonlinear
Control*, Prentice Hall 1991, ch. 7.1-7.2 and 9.2).

Per joint, with ``e = q_d − q`` [rad] and ``ė = qd_d − qd`` [rad/s],

    s = ė + Λ·e                                         [rad/s]
    τ = M̂(q)·(q̈_d + Λ·ė + K·sat(s/φ)) + N̂(q, q̇)        [N·m]

with ``sat(x) = clip(x, −1, 1)``; ``M̂``, ``N̂`` the nominal model's inertia (with the
reflected motor inertia) and bias (Coriolis, gravity, nominal friction), evaluated as one
``mj_inverse`` at ``q̈ = q̈_d + Λ·ė + K·sat(s/φ)``.

**Sign of the sliding variable**: ``s`` is built from ``e = q_d − q``, so ``s > 0`` when the
joint lags the reference (the book writes ``s = q̃̇ + Λq̃`` with ``q̃ = q − q_d``, which is
``−s`` here; its law ``−K·sat(s/φ)`` is ``+K·sat(s/φ)`` here). With an exact model the loop is
``ṡ = −K·sat(s/φ)``: outside the layer ``|s|`` falls at ``K`` [rad/s²] (reaching it in at
most ``|s(0)|/K`` s); inside, ``ṡ = −(K/φ)·s``. A matched acceleration error ``Δ`` (a payload,
a disturbance, ``|M̂⁻¹·Δτ| ≤ Δ``) is rejected outside the layer whenever ``K > Δ``; inside, the
law is the linear ``u = (Λ + K/φ)·ė + (K/φ)·Λ·e``, whose steady error is ``e = Δ/(Λ·K/φ)``:
the boundary layer trades the chattering of ``sign(s)`` for a PD's steady error.

Defaults: ``Λ = 10 s⁻¹``, ``K = 50 rad/s²``, ``φ = 5 rad/s`` (``K/φ = 10 s⁻¹``): inside the
layer the law is exactly PD-CTC's default (``Kp = Λ·K/φ = 100 s⁻²``, ``Kv = Λ + K/φ =
20 s⁻¹``), so at small errors it matches PD-CTC and the FLC; ``K`` covers the largest
acceleration error of the paper's scenarios (about 32 rad/s² on joint 5 to hold the 6 kg
payload, see :data:`~pumactl.controllers.fuzzy.law.DEFAULT_E_SCALE_RAD`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl._validate import vector
from pumactl.controllers.torque import NominalModel, Reference, TorqueLaw

__all__ = ["DEFAULT_SMC_K", "DEFAULT_SMC_LAMBDA", "DEFAULT_SMC_PHI", "SlidingModeLaw"]

DEFAULT_SMC_LAMBDA: float = 10.0
"""Default sliding-surface slope Λ [1/s]."""
DEFAULT_SMC_K: float = 50.0
"""Default switching gain K [rad/s²]."""
DEFAULT_SMC_PHI: float = 5.0
"""Default boundary-layer width φ [rad/s]."""


class SlidingModeLaw(TorqueLaw):
    """``τ = M̂(q)(q̈_d + Λė + K·sat(s/φ)) + N̂(q, q̇)``, ``s = ė + Λe`` (see the module).

    Args:
        lam: ``Λ`` [1/s], scalar or 6 values, > 0.
        k: ``K`` [rad/s²], scalar or 6 values, ≥ 0.
        phi: ``φ`` [rad/s], scalar or 6 values, > 0.

    Raises:
        ValueError: a value that is not finite, of the wrong sign or length (names it).
    """

    name = "smc"
    label = "SMC"

    def __init__(self, lam: ArrayLike = DEFAULT_SMC_LAMBDA, k: ArrayLike = DEFAULT_SMC_K,
                 phi: ArrayLike = DEFAULT_SMC_PHI) -> None:
        self.lam = vector("lam", lam, positive=True)
        self.k = vector("k", k, nonnegative=True)
        self.phi = vector("phi", phi, positive=True)
        self.s = np.zeros(6)
        """Last sliding variable ``s = ė + Λe`` [rad/s]."""
        self._e = np.zeros(6)
        self._de = np.zeros(6)
        self._acc = np.zeros(6)

    def reset(self, model: NominalModel) -> None:
        self.s[:] = 0.0

    def torque(self, t: float, q: NDArray[np.float64], qd: NDArray[np.float64],
               ref: Reference, model: NominalModel,
               out: NDArray[np.float64]) -> NDArray[np.float64]:
        e, de, s, acc = self._e, self._de, self.s, self._acc
        np.subtract(ref.q, q, out=e)
        np.subtract(ref.qd, qd, out=de)
        np.multiply(self.lam, e, out=s)
        s += de                                   # s = ė + Λe
        np.divide(s, self.phi, out=acc)
        np.clip(acc, -1.0, 1.0, out=acc)          # sat(s/φ)
        acc *= self.k
        np.multiply(self.lam, de, out=e)          # (e reused as Λė)
        acc += e
        acc += ref.qdd                            # q̈_d + Λė + K·sat(s/φ)
        out[:] = model.inverse(q, qd, acc)        # M̂·acc + N̂
        return out

    def params(self) -> dict[str, Any]:
        return {"lam": self.lam.tolist(), "k": self.k.tolist(), "phi": self.phi.tolist()}

    def info(self) -> dict[str, Any]:
        """The linear law inside the boundary layer: ``Kp = Λ·K/φ``, ``Kv = Λ + K/φ``."""
        inner = self.k / self.phi
        return {"Kp_inside_layer_per_s2": (self.lam * inner).tolist(),
                "Kv_inside_layer_per_s": (self.lam + inner).tolist()}

    def signals(self) -> dict[str, Any]:
        return {"s": self.s.copy()}
